//! `cpggym-ga curriculum`: the report's curriculum, one GA run per support, each
//! seeded by the previous stage's best.

use super::evolve::report;
use super::overrides::Overrides;
use anyhow::{bail, Result};
use clap::ValueEnum;
use cpggym_agents::run::Run;
use cpggym_env::robot::Support;
use std::path::PathBuf;

/// Options of `curriculum`.
#[derive(clap::Args)]
pub struct CurriculumArgs {
    /// Supports in order, e.g. `rods4,rods2,none`.
    stages: String,
    /// Run config shared by the stages.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Folder for the stage runs.
    #[arg(long)]
    out: PathBuf,
    /// Generations per stage (default: the config's).
    #[arg(long)]
    stage_generations: Option<usize>,
    #[command(flatten)]
    o: Overrides,
}

/// Runs the stages in order; a stage with a checkpoint is resumed, so an interrupted
/// curriculum picks up where it stopped.
pub fn run(a: CurriculumArgs) -> Result<()> {
    let base = a.o.run_config(a.config.as_deref())?;
    let supports: Vec<&str> = a.stages.split(',').map(str::trim).filter(|s| !s.is_empty()).collect();
    if supports.is_empty() {
        bail!("no stages given (e.g. rods4,rods2,none)");
    }
    let mut seed: Option<PathBuf> = None;
    for (k, support) in supports.iter().enumerate() {
        // Checked stage by stage: the stages before a misspelt one still run.
        check_support(support)?;
        let mut cfg = base.clone();
        cfg.env.insert("support".into(), toml::Value::String(support.to_string()));
        if let Some(g) = a.stage_generations {
            cfg.ga.generations = g;
        }
        if let Some(s) = &seed {
            cfg.seed_genomes = vec![s.clone()];
        }
        let dir = a.out.join(format!("stage{}-{support}", k + 1));
        let mut run = if dir.join("checkpoint.json").exists() { Run::open(&dir)? } else { Run::create(&dir, cfg)? };
        run.run_to_end()?;
        report(&run);
        seed = Some(dir.join("best.json"));
    }
    Ok(())
}

/// An error naming the supports there are, unless `name` is one.
fn check_support(name: &str) -> Result<()> {
    if <Support as ValueEnum>::from_str(name, false).is_ok() {
        return Ok(());
    }
    let names: Vec<String> = Support::value_variants().iter().filter_map(|s| s.to_possible_value()).map(|v| v.get_name().to_string()).collect();
    let expected = match names.split_last() {
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
        None => String::new(),
    };
    bail!("unknown support `{name}` (expected {expected})")
}
