//! cpggym's native optimisers: a genetic algorithm that evolves CPG gaits on the
//! environment core, in this process or through `cpggym-server`s; the human-data
//! pipeline and pre-evolution that can seed it; experiments over many runs.
#![warn(missing_docs)]

pub mod evaluate;
pub mod experiment;
pub mod fidelity;
pub mod ga;
pub mod gaitdata;
pub mod preevolve;
pub mod python;
pub mod remote;
pub mod replay;
pub mod robust;
pub mod run;
pub mod stats;
pub mod trajectory;
