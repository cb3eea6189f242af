//! Central pattern generators: the Matsuoka oscillator, networks of them, their tonic
//! input and the genomes that parameterise them. Pure maths: no physics in here.

pub mod genome;
pub mod network;
pub mod oscillator;
pub mod tonic;

pub use genome::{GenomeError, GenomeKind, GenomeLayout, GenomeRanges};
pub use network::{CpgParams, InputModel, Network, DEFAULT_INPUT_LIMIT, MIN_TIME_CONSTANT};
pub use oscillator::{OscillatorParams, OscillatorState};
pub use tonic::Tonic;
