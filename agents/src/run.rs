//! A run folder: its config, checkpoint, history, best genome, its improvements and plot.
//!
//! Every file is written to a temporary name and renamed, so a run killed at any moment
//! leaves either the previous generation's files or the new ones, never a torn file.

use crate::evaluate::{Evaluator, InProcess, WorldEvaluator};
use crate::remote::{BudgetSpent, RemoteConfig, Servers};
use crate::ga::{GaConfig, GaState, GenerationStats};
use crate::robust::mujoco::Mujoco;
use crate::robust::{Robust, RobustEngine};
use anyhow::{bail, Context, Result};
use cpggym_env::{EnvConfig, Mode};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The whole configuration of a GA run (`config.toml` in the run folder).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Environment preset. Default `bioloid8-arm`.
    pub preset: String,
    /// Overrides of the preset's config keys (as `make` kwargs).
    pub env: toml::Table,
    /// GA hyperparameters.
    pub ga: GaConfig,
    /// Worker threads for in-process evaluation; 0 means every core. Default 0.
    pub threads: usize,
    /// Evaluate through these servers instead of in-process.
    pub endpoints: Vec<String>,
    /// Waits and the endpoints file of remote evaluation (`[remote]`).
    pub remote: RemoteConfig,
    /// Genome files (`best.json` of earlier runs) that seed the initial population.
    pub seed_genomes: Vec<PathBuf>,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self { preset: "bioloid8-arm".into(), env: toml::Table::new(), ga: GaConfig::default(), threads: 0, endpoints: Vec::new(), remote: RemoteConfig::default(), seed_genomes: Vec::new() }
    }
}

impl RunConfig {
    /// Reads and validates a TOML file; errors name the key.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let cfg: Self = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        cfg.validate().with_context(|| format!("in {}", path.display()))?;
        Ok(cfg)
    }

    /// The environment config this run evaluates on (gait mode).
    pub fn env_config(&self) -> Result<EnvConfig> {
        self.env_config_with(&self.env)
    }

    /// The preset with `env` (this run's overrides, or a variant of them) over it.
    fn env_config_with(&self, env: &toml::Table) -> Result<EnvConfig> {
        let base = EnvConfig::preset(&self.preset)?;
        let mut cfg = base.with_overrides(env).map_err(|e| anyhow::anyhow!("env: {e}"))?;
        cfg.mode = Mode::Gait;
        Ok(cfg)
    }

    /// Pins the settings whose default has changed since `recorded` (the whole env config
    /// a run wrote out with its best) was written ([`EnvConfig::recorded_defaults`]), so
    /// that a run started before the change resumes in the world it started in: a config
    /// that leaves such a setting to the default would otherwise continue under the new
    /// one.
    pub fn keep_recorded_defaults(&mut self, recorded: &str) -> Result<()> {
        EnvConfig::from_recorded_toml(recorded).map_err(|e| anyhow::anyhow!("{e}"))?;
        for (key, then) in EnvConfig::recorded_defaults(recorded).map_err(|e| anyhow::anyhow!("{e}"))? {
            self.env.insert(key.into(), then);
        }
        Ok(())
    }

    /// Checks the GA and env sections, the env in every engine robust scoring runs.
    pub fn validate(&self) -> Result<()> {
        self.ga.validate()?;
        self.remote.validate()?;
        self.env_config()?;
        for &e in &self.ga.robust.engines {
            let context = || format!("ga.robust.engines: in engine {}", e.name());
            match e.ours() {
                Some(ours) => {
                    let mut env = self.env.clone();
                    env.insert("sim.engine".into(), toml::Value::try_from(ours)?);
                    self.env_config_with(&env).with_context(context)?;
                }
                None => {
                    cpggym_env::fidelity::corpus::mujoco_support(&self.env_config()?).map_err(|m| anyhow::anyhow!("{m}")).with_context(context)?;
                }
            }
        }
        Ok(())
    }

    /// The evaluator this config asks for: in this process or through the endpoints, in
    /// each engine of `[ga.robust]` (the env's own when it lists none), over its worlds.
    pub fn evaluator(&self) -> Result<Box<dyn Evaluator>> {
        let robust = &self.ga.robust;
        let engines: Vec<Option<RobustEngine>> = if robust.engines.is_empty() { vec![None] } else { robust.engines.iter().copied().map(Some).collect() };
        let mut evaluators: Vec<Box<dyn WorldEvaluator>> = Vec::new();
        for engine in engines {
            // Only a robust run's engine is worth naming: an empty context would print as a
            // bare ": " before the error.
            let context = |r: anyhow::Error| match engine {
                Some(e) => r.context(format!("ga.robust.engines: in engine {}", e.name())),
                None => r,
            };
            let mut env = self.env.clone();
            match engine.map(|e| e.ours()) {
                Some(Some(e)) => {
                    env.insert("sim.engine".into(), toml::Value::try_from(e)?);
                }
                Some(None) => {
                    // MuJoCo runs here, through Python, whether or not the others are remote.
                    let cfg = self.env_config_with(&env).map_err(context)?;
                    evaluators.push(Box::new(Mujoco::new(cfg, crate::python::interpreter(), self.threads).map_err(context)?));
                    continue;
                }
                None => {}
            }
            if self.endpoints.is_empty() && self.remote.endpoints_file.is_none() {
                let cfg = self.env_config_with(&env).map_err(context)?;
                evaluators.push(Box::new(InProcess::new(cfg, self.ga.eval_seed, self.threads).map_err(context)?));
            } else {
                // One batch per server and generation: each batch is a round trip and a
                // straggler wait.
                let episodes = self.ga.population * robust.worlds;
                let per = episodes.div_ceil(self.endpoints.len().max(1)).clamp(1, 64);
                evaluators.push(Box::new(Servers::connect(&self.endpoints, &self.preset, &env, per, &self.remote).map_err(context)?));
            }
        }
        Ok(Box::new(Robust::new(evaluators, robust.seeds(self.ga.eval_seed), robust.score)?))
    }
}

/// `best.json`: a genome with everything needed to replay it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BestGenome {
    /// Genes in [−1, 1].
    pub genome: Vec<f64>,
    /// Gene names (`a[i][j]`, `tau_u[i]`, …).
    pub names: Vec<String>,
    /// Fitness.
    pub fitness: f64,
    /// Name of the fitness function.
    pub fitness_name: String,
    /// Generation it was found in.
    pub generation: usize,
    /// The episode's details.
    pub summary: cpggym_env::env::EpisodeSummary,
    /// The environment config, as TOML.
    pub env_config: String,
    /// Scored robustly ([`crate::robust`]): the genome in each engine and world, whose
    /// min or quantile is `fitness`. Empty (and left out) otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub worlds: Vec<WorldFitness>,
}

/// One episode of a robustly scored genome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldFitness {
    /// The engine.
    pub engine: RobustEngine,
    /// The reset seed, which names the world.
    pub seed: u64,
    /// The world's physical parameters.
    pub world: cpggym_env::env::EpisodeWorld,
    /// The fitness there.
    pub fitness: f64,
    /// Whether the robot fell.
    pub fell: bool,
}

/// Writes `bytes` to a temporary name beside `path`, then renames it into place.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

/// Reads the genome of a `best.json`.
pub fn read_best(path: &Path) -> Result<BestGenome> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not a best.json", path.display()))
}

/// A run in a folder.
pub struct Run {
    /// The folder.
    pub dir: PathBuf,
    /// Its config.
    pub cfg: RunConfig,
    /// Its state.
    pub state: GaState,
    evaluator: Box<dyn Evaluator>,
    last_best: Option<BestGenome>,
    /// Set when the servers' simulated-time budget ended the run before its last
    /// generation: the servers' message.
    pub budget_spent: Option<String>,
}

fn progress_bar(total: u64, done: u64) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(total);
    pb.set_position(done);
    pb.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} gen {pos}/{len} [{elapsed_precise} < {eta_precise}] {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    pb
}

impl Run {
    /// Starts a new run in `dir` (which must not hold a run already).
    pub fn create(dir: &Path, cfg: RunConfig) -> Result<Self> {
        cfg.validate()?;
        if dir.join("checkpoint.json").exists() {
            bail!("{} already holds a run: resume it with `cpggym-ga resume {}`, or pick another --out", dir.display(), dir.display());
        }
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        write_atomic(&dir.join("config.toml"), toml::to_string(&cfg)?.as_bytes())?;
        let mut evaluator = cfg.evaluator()?;
        let len = evaluator.genome_len();
        let mut seeds = Vec::new();
        for p in &cfg.seed_genomes {
            let b = read_best(p)?;
            if b.genome.len() != len {
                bail!("seed genome {} has {} genes, this run's genome {len}", p.display(), b.genome.len());
            }
            seeds.push(b.genome);
        }
        let mut err = None;
        let mut eval = |g: &[Vec<f64>]| match evaluator.evaluate(g) {
            Ok(v) => v,
            Err(e) => {
                err = Some(e);
                vec![crate::ga::Evaluation { fitness: f64::NEG_INFINITY, sim_seconds: 0.0 }; g.len()]
            }
        };
        let state = GaState::initial(&cfg.ga, len, &seeds, &mut eval, 0.0);
        if let Some(e) = err {
            return Err(e);
        }
        let mut run = Self { dir: dir.to_path_buf(), cfg, state, evaluator, last_best: None, budget_spent: None };
        run.save()?;
        Ok(run)
    }

    /// Opens a run folder to continue it.
    pub fn open(dir: &Path) -> Result<Self> {
        Self::open_with(dir, |_| {})
    }

    /// Opens a run folder to continue it, with `adjust` applied to its config first: for
    /// what the folder does not keep, such as where the servers are now and their token.
    pub fn open_with(dir: &Path, adjust: impl FnOnce(&mut RunConfig)) -> Result<Self> {
        let mut cfg = RunConfig::from_file(&dir.join("config.toml"))?;
        adjust(&mut cfg);
        let text = std::fs::read_to_string(dir.join("checkpoint.json")).with_context(|| format!("no checkpoint in {}", dir.display()))?;
        let state: GaState = serde_json::from_str(&text).context("checkpoint.json is damaged")?;
        let last_best = read_best(&dir.join("best.json")).ok();
        if let Some(b) = &last_best {
            cfg.keep_recorded_defaults(&b.env_config).with_context(|| format!("the env config in {}", dir.join("best.json").display()))?;
        }
        let evaluator = cfg.evaluator()?;
        Ok(Self { dir: dir.to_path_buf(), cfg, state, evaluator, last_best, budget_spent: None })
    }

    /// Runs generations until the configured number is reached, saving after each, or
    /// until the servers' simulated-time budget is spent (see [`Run::budget_spent`]):
    /// the generation the budget ran out in is dropped, and the run stands at the last
    /// whole one.
    pub fn run_to_end(&mut self) -> Result<()> {
        let total = self.cfg.ga.generations as u64;
        let pb = progress_bar(total, self.state.generation as u64);
        while self.state.generation < self.cfg.ga.generations {
            let mut err = None;
            let ev = &mut self.evaluator;
            let mut eval = |g: &[Vec<f64>]| match ev.evaluate(g) {
                Ok(v) => v,
                Err(e) => {
                    err = Some(e);
                    Vec::new()
                }
            };
            let before = self.state.clone();
            self.state.next_generation(&self.cfg.ga, &mut eval);
            if let Some(e) = err {
                let g = before.generation + 1;
                self.state = before;
                if let Some(b) = e.downcast_ref::<BudgetSpent>() {
                    self.budget_spent = Some(format!("budget spent in generation {g}: {b}"));
                    break;
                }
                return Err(e.context(format!("evaluating generation {g}")));
            }
            self.save()?;
            let row = self.state.history.last().cloned();
            if let Some(r) = row {
                let eps = r.evaluations as f64 / r.wall_seconds.max(1e-9);
                pb.set_message(format!("best {:.4}  {:.1} eval/s", r.best, eps));
            }
            pb.inc(1);
        }
        pb.finish_and_clear();
        Ok(())
    }

    /// Writes checkpoint, history, best genome and plot.
    pub fn save(&mut self) -> Result<()> {
        // best.json first: a kill between the two writes leaves a checkpoint that resume
        // redoes, never a checkpoint ahead of its outputs.
        self.write_best()?;
        write_atomic(&self.dir.join("history.csv"), history_csv(&self.state.history).as_bytes())?;
        plot(&self.dir.join("fitness.svg"), &self.state.history)?;
        write_atomic(&self.dir.join("checkpoint.json"), serde_json::to_string(&self.state)?.as_bytes())?;
        Ok(())
    }

    /// The best genome's episode in every engine and world of a robust score, so that
    /// best.json shows where it holds and where it fails; nothing for a plain score.
    fn world_fitness(&self, genome: &[f64], env_cfg: &EnvConfig) -> Result<Vec<WorldFitness>> {
        let robust = &self.cfg.ga.robust;
        if *robust == crate::robust::RobustConfig::default() {
            return Ok(Vec::new());
        }
        let engines = if robust.engines.is_empty() { vec![env_cfg.sim.engine.into()] } else { robust.engines.clone() };
        let seeds = robust.seeds(self.cfg.ga.eval_seed);
        let mut out = Vec::new();
        for engine in engines {
            let mut cfg = env_cfg.clone();
            match engine.ours() {
                Some(ours) => {
                    cfg.sim.engine = ours;
                    let eval = InProcess::new(cfg, self.cfg.ga.eval_seed, self.cfg.threads)?;
                    for ((r, world), &seed) in eval.episodes(genome, &seeds)?.into_iter().zip(&seeds) {
                        out.push(WorldFitness { engine, seed, world, fitness: r.reward, fell: r.info.fell });
                    }
                }
                None => {
                    let eval = Mujoco::new(cfg, crate::python::interpreter(), self.cfg.threads)?;
                    for (e, &seed) in eval.episodes(&[genome.to_vec()], &seeds)?.into_iter().zip(&seeds) {
                        out.push(WorldFitness { engine, seed, world: e.world, fitness: e.fitness, fell: e.outcome.fell });
                    }
                }
            }
        }
        Ok(out)
    }

    fn write_best(&mut self) -> Result<()> {
        let (genome, fitness) = self.state.best();
        if self.last_best.as_ref().is_some_and(|b| b.genome == genome && b.fitness == fitness) {
            return Ok(());
        }
        let env_cfg = self.cfg.env_config()?;
        let eval = InProcess::new(env_cfg.clone(), self.cfg.ga.eval_seed, 1)?;
        let r = eval.evaluate_one(genome)?;
        let env = cpggym_env::Env::new(env_cfg.clone())?;
        let generation = self
            .state
            .history
            .iter()
            .find(|h| h.best >= fitness)
            .map_or(self.state.generation, |h| h.generation);
        let best = BestGenome {
            genome: genome.to_vec(),
            names: env.genome_layout().names(),
            fitness,
            fitness_name: r.info.fitness_name.to_string(),
            generation,
            summary: r.info.summary,
            env_config: toml::to_string(&env_cfg)?,
            worlds: self.world_fitness(genome, &env_cfg)?,
        };
        self.log_improvement(&best)?;
        write_atomic(&self.dir.join("best.json"), serde_json::to_string_pretty(&best)?.as_bytes())?;
        self.last_best = Some(best);
        Ok(())
    }
}

/// The header of `improvements.csv`.
const IMPROVEMENTS_HEADER: &str = "generation,sim_seconds,fitness,max_forward,final_forward,min_height,fell\n";

impl Run {
    /// Appends a new best genome's row to `improvements.csv`: what each improvement
    /// covered and when (simulated seconds so far), which the generation history, with
    /// fitness alone, cannot tell. Written before `best.json`, so that a kill between
    /// the two repeats the row on resume, which is skipped, rather than losing it.
    fn log_improvement(&self, best: &BestGenome) -> Result<()> {
        let path = self.dir.join("improvements.csv");
        let mut text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => IMPROVEMENTS_HEADER.to_string(),
            Err(e) => return Err(anyhow::Error::new(e).context(format!("reading {}", path.display()))),
        };
        let s = &best.summary;
        let row = format!(
            "{},{},{},{},{},{},{}\n",
            self.state.generation, self.state.sim_seconds, best.fitness, s.max_forward, s.final_forward, s.min_height, s.fell
        );
        if text.lines().last() == Some(row.trim_end()) {
            return Ok(());
        }
        text.push_str(&row);
        write_atomic(&path, text.as_bytes())
    }
}

/// The history as CSV.
pub fn history_csv(h: &[GenerationStats]) -> String {
    let mut s = String::from("generation,best,mean,worst,diversity,evaluations,sim_seconds,wall_seconds\n");
    for r in h {
        s.push_str(&format!("{},{},{},{},{},{},{},{}\n", r.generation, r.best, r.mean, r.worst, r.diversity, r.evaluations, r.sim_seconds, r.wall_seconds));
    }
    s
}

/// Best and mean fitness against the generation, as SVG.
pub fn plot(path: &Path, h: &[GenerationStats]) -> Result<()> {
    use plotters::prelude::*;
    let tmp = path.with_extension("svg.tmp");
    {
        let root = SVGBackend::new(&tmp, (800, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        let gmax = h.last().map_or(1, |r| r.generation.max(1)) as f64;
        // Generations whose values are not finite (every genome diverged) are left out.
        let lo = h.iter().flat_map(|r| [r.mean, r.best]).filter(|v| v.is_finite()).fold(f64::INFINITY, f64::min);
        let hi = h.iter().map(|r| r.best).filter(|v| v.is_finite()).fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = if lo.is_finite() && hi.is_finite() && hi > lo { (lo, hi) } else { (lo.min(0.0) - 1.0, hi.max(0.0) + 1.0) };
        let pad = (hi - lo) * 0.05;
        let mut chart = ChartBuilder::on(&root)
            .caption("GA fitness", ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..gmax, (lo - pad)..(hi + pad))
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        chart.configure_mesh().x_desc("generation").y_desc("fitness").draw().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        chart
            .draw_series(LineSeries::new(h.iter().filter(|r| r.best.is_finite()).map(|r| (r.generation as f64, r.best)), &RED))
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?
            .label("best")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
        chart
            .draw_series(LineSeries::new(h.iter().filter(|r| r.mean.is_finite()).map(|r| (r.generation as f64, r.mean)), &BLUE))
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?
            .label("mean")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
        chart.configure_series_labels().border_style(BLACK).draw().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        root.present().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    }
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
