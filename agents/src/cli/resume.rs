//! `cpggym-ga resume`: continue a run from its last checkpoint.

use super::evolve::report;
use anyhow::Result;
use cpggym_agents::run::Run;
use std::path::PathBuf;

/// Options of `resume`.
#[derive(clap::Args)]
pub struct ResumeArgs {
    /// Run folder.
    dir: PathBuf,
}

/// Reopens the run and evolves it to its last generation.
pub fn run(a: ResumeArgs) -> Result<()> {
    let mut run = Run::open(&a.dir)?;
    run.run_to_end()?;
    report(&run);
    Ok(())
}
