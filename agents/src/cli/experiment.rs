//! `cpggym-ga experiment`: experiments over many GA runs or many genomes.

use super::overrides::Overrides;
use anyhow::{bail, Context, Result};
use clap::Subcommand;
use cpggym_agents::{experiment, fidelity};
use cpggym_env::robot::Engine;
use std::path::PathBuf;

/// The `experiment` subcommands.
#[derive(Subcommand)]
pub enum ExperimentCommand {
    /// Random vs pre-evolved seeding: N GA runs each, same budgets, independent seeds.
    Seeding {
        /// Runs per group.
        #[arg(long, default_value_t = 10)]
        runs: usize,
        /// The pre-evolved genome (best.json of `cpggym-ga preevolve`).
        #[arg(long = "preevolved", value_name = "BEST_JSON")]
        seed_genome_file: PathBuf,
        /// Share of the seeded population that is the seed and its mutants.
        #[arg(long, default_value_t = 0.5)]
        seeded_fraction: f64,
        /// Fitness threshold for "generations to reach" (default: pooled median of the
        /// final best fitness).
        #[arg(long)]
        threshold: Option<f64>,
        /// Run config shared by both groups.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        o: Overrides,
    },
    /// The same genomes at several physics time steps: does the step change which gaits win?
    Timestep {
        /// Time steps (s), comma-separated.
        #[arg(long, value_delimiter = ',', default_values_t = [0.001, 0.005, 0.01])]
        dts: Vec<f64>,
        /// Engines (`rapier`, `tree`), comma-separated; the first at the smallest step is
        /// the reference. Default: the config's.
        #[arg(long, value_delimiter = ',', value_enum, hide_possible_values = true)]
        engines: Vec<Engine>,
        /// Uniform random genomes to include.
        #[arg(long, default_value_t = 0)]
        random: usize,
        /// Evolved genomes (best.json) to include.
        #[arg(long = "genome")]
        genome_files: Vec<PathBuf>,
        /// Run folders whose current population to include.
        #[arg(long = "population-of")]
        populations: Vec<PathBuf>,
        /// Run config (preset, env overrides, evaluation seed).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Also write the report (summary.md, timestep.json) to this folder.
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        o: Overrides,
    },
}

/// Runs an experiment and prints its report.
pub fn run(command: ExperimentCommand) -> Result<()> {
    match command {
        ExperimentCommand::Seeding { runs, seed_genome_file, seeded_fraction, threshold, config, out, o } => {
            let base = o.run_config(config.as_deref())?;
            if !seed_genome_file.is_file() {
                bail!("pre-evolved genome {} not found: run `cpggym-ga preevolve` first", seed_genome_file.display());
            }
            let mut cfg = experiment::SeedingConfig { base, runs, seed_genome: seed_genome_file, seeded_fraction, threshold };
            cfg.adopt_seed_genome_settings()?;
            let r = experiment::seeding(&cfg, &out)?;
            println!("{}", experiment::markdown(&r));
            println!("written to {}/summary.md, summary.json, curves.svg", out.display());
        }
        ExperimentCommand::Timestep { dts, engines, random, genome_files, populations, config, out, o } => {
            let base = o.run_config(config.as_deref())?;
            let seed = base.ga.seed;
            let cfg = fidelity::TimestepConfig { base, dts, engines, random, seed, genome_files, populations };
            let r = fidelity::compare(&cfg)?;
            let md = fidelity::markdown(&r);
            println!("{md}");
            if let Some(dir) = out {
                std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
                std::fs::write(dir.join("summary.md"), &md)?;
                std::fs::write(dir.join("timestep.json"), serde_json::to_string_pretty(&r)?)?;
                println!("written to {}/summary.md, timestep.json", dir.display());
            }
        }
    }
    Ok(())
}
