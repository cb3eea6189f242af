//! The flags that the GA-running subcommands share: a run config's values, overridden.

use anyhow::{Context, Result};
use cpggym_agents::ga::GaConfig;
use cpggym_agents::robust::{RobustEngine, Score};
use cpggym_agents::run::RunConfig;
use cpggym_env::robot::Engine;
use std::path::{Path, PathBuf};

/// Overrides of a run config's preset, GA, evaluation and environment settings.
#[derive(clap::Args, Clone)]
pub struct Overrides {
    /// Environment preset (config key `preset`).
    #[arg(long)]
    pub preset: Option<String>,
    /// Population size (`ga.population`).
    #[arg(long)]
    pub population: Option<usize>,
    /// Generations (`ga.generations`).
    #[arg(long)]
    pub generations: Option<usize>,
    /// GA seed (`ga.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Evaluation threads (`threads`, 0 = all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Evaluate through running cpggym-servers (repeat or comma-separate).
    #[arg(long, value_delimiter = ',')]
    pub endpoint: Vec<String>,
    /// A file of server endpoints, one a line, read again before every generation
    /// (`remote.endpoints_file`): servers listed there join the run. A line
    /// `ENDPOINT curve=KEY` names that server's CURVE public key (as `cpggym.ray serve
    /// --curve` writes them).
    #[arg(long)]
    pub endpoints_file: Option<PathBuf>,
    /// The servers' CURVE public key (`remote.server_key`): the `server.key` file of
    /// `cpggym-server keygen`, or its 40 Z85 characters, for servers run with
    /// `serve --curve-keys`.
    #[arg(long, value_name = "FILE|Z85")]
    pub server_key: Option<String>,
    /// This client's secret certificate (`NAME.key_secret`), for servers that admit only
    /// listed clients (`serve --curve-clients`); `remote.client_key`.
    #[arg(long, value_name = "FILE")]
    pub client_key: Option<PathBuf>,
    /// Longest wait for a server's reply before its episodes go to the other servers,
    /// in seconds (`remote.timeout_seconds`).
    #[arg(long)]
    pub remote_timeout: Option<f64>,
    /// Environment overrides `key=value` (TOML values), e.g. `episode_seconds=10`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Physics engine, `rapier` or `tree` (config key `sim.engine`).
    #[arg(long, value_enum, hide_possible_values = true)]
    pub engine: Option<Engine>,
    /// Seed the initial population with these best.json files.
    #[arg(long = "seed-genome")]
    pub seed_genome: Vec<PathBuf>,
    /// Score every genome in each of these engines (`ga.robust.engines`, comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', hide_possible_values = true)]
    pub robust_engines: Vec<RobustEngine>,
    /// Worlds (reset seeds) per engine (`ga.robust.worlds`).
    #[arg(long)]
    pub robust_worlds: Option<usize>,
    /// `min`, or a quantile in [0, 1], of the fitnesses over engines × worlds
    /// (`ga.robust.score`).
    #[arg(long)]
    pub robust_score: Option<Score>,
}

impl Overrides {
    /// The preset and GA flags, over a config's values.
    pub fn apply(&self, preset: &mut String, ga: &mut GaConfig) {
        if let Some(p) = &self.preset {
            *preset = p.clone();
        }
        if let Some(v) = self.population {
            ga.population = v;
        }
        if let Some(v) = self.generations {
            ga.generations = v;
        }
        if let Some(v) = self.seed {
            ga.seed = v;
        }
        if !self.robust_engines.is_empty() {
            ga.robust.engines = self.robust_engines.clone();
        }
        if let Some(v) = self.robust_worlds {
            ga.robust.worlds = v;
        }
        if let Some(v) = self.robust_score {
            ga.robust.score = v;
        }
    }

    /// The `--set` overrides as a TOML table of dotted keys.
    pub fn env_overrides(&self) -> Result<toml::Table> {
        cpggym_env::env::config::parse_overrides(&self.set).map_err(|e| anyhow::anyhow!("--set {e}"))
    }

    /// The run config in `config` (the defaults if none), with every flag over it,
    /// validated.
    pub fn run_config(&self, config: Option<&Path>) -> Result<RunConfig> {
        let mut cfg = match config {
            Some(p) => RunConfig::from_file(p)?,
            None => RunConfig::default(),
        };
        self.apply(&mut cfg.preset, &mut cfg.ga);
        if let Some(v) = self.threads {
            cfg.threads = v;
        }
        if !self.endpoint.is_empty() {
            cfg.endpoints = self.endpoint.clone();
        }
        if let Some(f) = &self.endpoints_file {
            cfg.remote.endpoints_file = Some(f.clone());
        }
        if let Some(k) = &self.server_key {
            // A file is kept by its absolute path: `resume` may run from another folder.
            let file = Path::new(k);
            cfg.remote.server_key = Some(match file.exists() {
                true => std::fs::canonicalize(file).with_context(|| format!("--server-key {k}"))?.display().to_string(),
                false => k.clone(),
            });
        }
        if let Some(k) = &self.client_key {
            cfg.remote.client_key = Some(std::fs::canonicalize(k).with_context(|| format!("--client-key {}", k.display()))?);
        }
        if let Some(t) = self.remote_timeout {
            cfg.remote.timeout_seconds = t;
        }
        for (k, v) in self.env_overrides()? {
            cfg.env.insert(k, v);
        }
        if let Some(e) = self.engine {
            // The config key takes the engine as the config files spell it.
            cfg.env.insert("sim.engine".into(), toml::Value::try_from(e)?);
        }
        cfg.seed_genomes.extend(self.seed_genome.iter().cloned());
        cfg.validate()?;
        Ok(cfg)
    }
}
