//! The gait corpus: many open-loop gaits replayed in every engine, and how often the
//! engines agree on whether a gait falls and how far it goes.
//!
//! A gait here is a genome and the environment it runs in. The CPG has no sensory
//! feedback, so the goals it commands are the same whatever engine carries the robot:
//! replaying them is the same experiment in each. Ours run the environment itself; MuJoCo
//! gets the goals, step by step, through `bench/corpus_mujoco.py`, read from a run of the
//! tree with the torso held (one that cannot fall, so the goals cover the whole episode).
//!
//! The corpus is described by a manifest (`data/corpus/corpus.toml`): recorded bests
//! (`best.json` files, as `cpggym-ga` writes them) and sets of random genomes, each drawn
//! from a seed, so the corpus is the same on every machine.

use super::mujoco::run_script;
use super::{FidelityError, SuiteEngine};
use crate::env::{Env, EnvConfig, EpisodeSummary, EpisodeWorld, Mode, Randomisation};
use crate::robot::engine::ContactParams;
use crate::robot::support::Support;
use crate::robot::Engine;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::path::{Path, PathBuf};

/// Distance agreement: within this fraction of the larger distance…
pub const DISTANCE_FRACTION: f64 = 0.25;
/// …or within this many metres, whichever is looser (short distances are noise).
pub const DISTANCE_FLOOR: f64 = 0.1;

/// The corpus manifest.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Recorded bests (paths relative to the manifest).
    #[serde(default)]
    pub bests: Vec<PathBuf>,
    /// Sets of random genomes.
    #[serde(default)]
    pub random: Vec<RandomSet>,
}

/// Random genomes in one environment: `count` per gain, uniform in the GA's gene range.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomSet {
    /// Preset the environment starts from (e.g. `bioloid18-free`).
    pub preset: String,
    /// Genomes per gain.
    pub count: usize,
    /// Seed of the genomes.
    pub seed: u64,
    /// CPG gains to run them at.
    pub gains: Vec<f64>,
    /// Further env settings (as `cpggym-ga --set`), e.g. `genome = "full"`.
    #[serde(default)]
    pub env: toml::Table,
}

/// One gait of the corpus.
#[derive(Debug, Clone)]
pub struct Gait {
    /// Where it came from: a file name, or the random set and index.
    pub name: String,
    /// Its environment (cpg mode, one control period per physics step).
    pub cfg: EnvConfig,
    /// Its genome, the base network of the replay.
    pub genome: Vec<f64>,
}

/// The part of a `best.json` a replay needs.
#[derive(Debug, Deserialize)]
struct Best {
    genome: Vec<f64>,
    env_config: String,
}

fn corpus_error(what: impl std::fmt::Display) -> FidelityError {
    FidelityError::Corpus(what.to_string())
}

/// The environment of a replay: cpg mode with the genome as the base network and zero
/// modulation, one control period per physics step (as `cpggym-ga replay` runs it).
fn replay_config(mut cfg: EnvConfig, genome: &[f64]) -> EnvConfig {
    cfg.mode = Mode::Cpg;
    // Evaluation sends genes as float32 (the protocol's arrays); round the same way.
    cfg.base_genome = genome.iter().map(|&g| g as f32 as f64).collect();
    cfg.control_hz = 1.0 / cfg.sim.dt as f64;
    cfg
}

impl Gait {
    /// The gait of `genome` in the gait-mode (or cpg-mode) environment `cfg`, replayed as
    /// [`replay`] and [`goals`] run it: the genome as the base network, no modulation.
    pub fn new(name: impl Into<String>, cfg: EnvConfig, genome: &[f64]) -> Self {
        Self { name: name.into(), cfg: replay_config(cfg, genome), genome: genome.to_vec() }
    }
}

/// Reads one recorded best (a `best.json` of `cpggym-ga`) as a gait called `name`.
pub fn load_best(file: &Path, name: &str) -> Result<Gait, FidelityError> {
    let text = std::fs::read_to_string(file)
        .map_err(|e| corpus_error(format!("reading {}: {e}", file.display())))?;
    let best: Best = serde_json::from_str(&text)
        .map_err(|e| corpus_error(format!("{}: not a best.json: {e}", file.display())))?;
    let cfg = EnvConfig::from_recorded_toml(&best.env_config)
        .map_err(|e| corpus_error(format!("{}: env config: {e}", file.display())))?;
    Ok(Gait {
        name: name.to_string(),
        cfg: replay_config(cfg, &best.genome),
        genome: best.genome,
    })
}

/// Reads the manifest at `path` and every gait it names.
pub fn load(path: &Path) -> Result<Vec<Gait>, FidelityError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| corpus_error(format!("reading {}: {e}", path.display())))?;
    let manifest: Manifest =
        toml::from_str(&text).map_err(|e| corpus_error(format!("{}: {e}", path.display())))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut gaits = Vec::new();
    for rel in &manifest.bests {
        gaits.push(load_best(&dir.join(rel), &rel.display().to_string())?);
    }
    for set in &manifest.random {
        let base = EnvConfig::preset(&set.preset)
            .map_err(|e| corpus_error(format!("random set {}: {e}", set.preset)))?;
        let base = base
            .with_overrides(&set.env)
            .map_err(|e| corpus_error(format!("random set {}: {e}", set.preset)))?;
        let mut rng = ChaCha8Rng::seed_from_u64(set.seed);
        for &gain in &set.gains {
            let cfg = EnvConfig {
                gain,
                ..base.clone()
            };
            let len = Env::new(cfg.clone())
                .map_err(|e| corpus_error(format!("random set {}: {e}", set.preset)))?
                .genome_layout()
                .len();
            for k in 0..set.count {
                let genome: Vec<f64> = (0..len).map(|_| rng.random_range(-1.0..=1.0)).collect();
                let name = format!("random/{}/seed{}/gain{gain}/{k}", set.preset, set.seed);
                gaits.push(Gait {
                    name,
                    cfg: replay_config(cfg.clone(), &genome),
                    genome,
                });
            }
        }
    }
    if gaits.is_empty() {
        return Err(corpus_error(format!("{}: names no gait", path.display())));
    }
    // The same gait twice would count twice in every agreement (a GA that found nothing
    // better than its seed writes its seed again as its best). The engine and our contact
    // settings do not make another gait: every engine replays every gait, with the suite's.
    let replayed_as = |g: &Gait| {
        let mut cfg = g.cfg.clone();
        cfg.sim.engine = Engine::Tree;
        cfg.sim.contact = ContactParams::default();
        cfg
    };
    for (i, later) in gaits.iter().enumerate() {
        if let Some(first) =
            gaits[..i].iter().find(|g| g.genome == later.genome && replayed_as(g) == replayed_as(later))
        {
            return Err(corpus_error(format!(
                "{}: {} is the same gait as {} (same genome and environment); list it once",
                path.display(),
                later.name,
                first.name
            )));
        }
    }
    Ok(gaits)
}

/// How a gait fared in one engine.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// Whether it fell (by the environment's rule).
    pub fell: bool,
    /// When it fell (s), if it did.
    pub fell_at: Option<f64>,
    /// Forward torso travel at the end (m).
    pub distance: f64,
}

/// The goals a gait commanded, every physics step, for an outside engine to replay.
#[derive(Debug, Clone, Serialize)]
pub struct Goals {
    /// The gait's name.
    pub name: String,
    /// Physics step (s).
    pub dt: f64,
    /// Episode length (s).
    pub seconds: f64,
    /// `none` or `arm`: the supports MuJoCo can model.
    pub support: &'static str,
    /// Ground friction (the world's).
    pub friction: f64,
    /// Whether the robot's links collide with each other (`sim.self_collision`): MuJoCo
    /// then keeps its robot-robot contacts, as rapier does.
    pub self_collision: bool,
    /// The world the goals were recorded in (the reset seed's); MuJoCo is given only its
    /// friction, above.
    #[serde(skip)]
    pub world: EpisodeWorld,
    /// Fall rule: torso below this fraction of its start height…
    pub fall_height_fraction: f64,
    /// …or tilted past this (deg).
    pub fall_tilt_deg: f64,
    /// Every model joint with its start angle (rad); the driven ones first, in order.
    pub joints: Vec<(String, f64)>,
    /// How many of `joints` are driven; the others are held at their start angle.
    pub driven: usize,
    /// Goal angles of the driven joints after each step (rad).
    pub goals: Vec<Vec<f32>>,
}

/// Replays a gait in one of our engines, to its end or its fall.
/// At most `steps` steps: as long as its recorded goals last.
pub fn replay(gait: &Gait, engine: Engine, contact: &ContactParams, steps: usize) -> Result<Outcome, FidelityError> {
    replay_from(gait, engine, contact, steps, 0)
}

/// [`replay`] from reset `seed` (its world, and its start perturbation if the gait's
/// config has `reset_noise`): the start [`goals_in`] records for the same seed.
pub fn replay_from(
    gait: &Gait,
    engine: Engine,
    contact: &ContactParams,
    steps: usize,
    seed: u64,
) -> Result<Outcome, FidelityError> {
    let mut cfg = gait.cfg.clone();
    cfg.sim.engine = engine;
    cfg.sim.contact = *contact;
    let fail = |e: &dyn std::fmt::Display| {
        corpus_error(format!(
            "{} in {}: {e}",
            gait.name,
            SuiteEngine::from(engine).name()
        ))
    };
    let mut env = Env::new(cfg).map_err(|e| fail(&e))?;
    env.reset(Some(seed)).map_err(|e| fail(&e))?;
    let zeros = vec![0.0f32; env.action_space().len()];
    loop {
        let r = env.step(&zeros).map_err(|e| fail(&e))?;
        if let Some(e) = &r.info.error {
            return Err(fail(e));
        }
        if r.terminated || r.truncated || r.info.sim_steps as usize >= steps {
            let s = &r.info.summary;
            return Ok(Outcome {
                fell: s.fell,
                fell_at: s.fell.then_some(r.info.time),
                distance: s.final_forward,
            });
        }
    }
}

/// The support MuJoCo models a config's with (`none` or `arm`), or why MuJoCo cannot
/// replay it: another support, or a randomised world beyond its ground friction (the
/// only part of a world MuJoCo is given; anything else would run a world other than
/// ours).
pub fn mujoco_support(cfg: &EnvConfig) -> Result<&'static str, String> {
    // Every range but friction's, read from what serialises (an unset range does not), so
    // that a range added to `Randomisation` is refused here until MuJoCo models it.
    let rest = Randomisation { friction: None, ..cfg.randomise.clone() };
    if rest != Randomisation::default() {
        let keys = match toml::Value::try_from(&rest) {
            Ok(toml::Value::Table(t)) => t.keys().map(|k| format!("randomise.{k}")).collect::<Vec<_>>().join(", "),
            _ => "randomise".to_string(),
        };
        return Err(format!("{keys}: no MuJoCo model (only randomise.friction has)"));
    }
    match cfg.sim.support {
        Support::None => Ok("none"),
        Support::Arm => Ok("arm"),
        other => Err(format!("support {other:?} has no MuJoCo model")),
    }
}

/// The goals a gait commands over its whole episode, in the world of reset seed 0 (the
/// one our engines replay it in: [`replay`]). See [`goals_in`].
pub fn goals(gait: &Gait) -> Result<Goals, FidelityError> {
    goals_in(gait, 0)
}

/// The goals a gait commands over its whole episode from reset `seed`. They do not
/// depend on how the robot moves (the CPG has no feedback, and a goal is only clamped
/// to its joint's range), so they are read from the tree with the torso held fixed: a
/// run that cannot fall and end early. The ground friction is that of the seed's world
/// (see [`mujoco_support`] for what MuJoCo cannot replay).
pub fn goals_in(gait: &Gait, seed: u64) -> Result<Goals, FidelityError> {
    let support = mujoco_support(&gait.cfg).map_err(|e| corpus_error(format!("{}: {e}", gait.name)))?;
    let mut cfg = gait.cfg.clone();
    cfg.sim.engine = Engine::Tree;
    cfg.sim.support = Support::Fixed;
    // The held tree has no self-collision, and the goals do not depend on it.
    cfg.sim.self_collision = false;
    let fail = |e: &dyn std::fmt::Display| {
        corpus_error(format!("{}: recording its goals: {e}", gait.name))
    };
    let mut env = Env::new(cfg.clone()).map_err(|e| fail(&e))?;
    env.reset(Some(seed)).map_err(|e| fail(&e))?;
    let world = *env.world();
    let names = env.joint_names();
    // The held joints where this start holds them (with `reset_noise`, perturbed as the
    // driven ones are), so that MuJoCo starts where our engines do.
    let (model, held, driven) = (env.model(), env.held_pose(), env.controlled());
    let mut q = vec![0.0f32; names.len()];
    let mut qd = q.clone();
    if let Some(robot) = env.backend() {
        robot.joint_state(&mut q, &mut qd);
    }
    let mut joints: Vec<(String, f64)> = names
        .iter()
        .cloned()
        .zip(q.iter().map(|&a| a as f64))
        .collect();
    joints.extend(
        model
            .joints
            .iter()
            .enumerate()
            .filter(|(j, _)| !driven.contains(j))
            .map(|(j, joint)| (joint.name.clone(), held[j] as f64)),
    );
    let mut out = Goals {
        name: gait.name.clone(),
        dt: cfg.sim.dt as f64,
        seconds: cfg.episode_seconds,
        support,
        friction: world.friction,
        self_collision: gait.cfg.sim.self_collision,
        world,
        fall_height_fraction: cfg.fall_height_fraction,
        fall_tilt_deg: cfg.fall_tilt_deg,
        joints,
        driven: names.len(),
        goals: Vec::new(),
    };
    let zeros = vec![0.0f32; env.action_space().len()];
    let mut cmd = vec![0.0f32; names.len()];
    loop {
        let r = env.step(&zeros).map_err(|e| fail(&e))?;
        if r.info.error.is_some() {
            // The network itself left the finite numbers (a random genome can): the gait
            // ends here, in every engine alike.
            out.seconds = out.goals.len() as f64 * out.dt;
            return Ok(out);
        }
        if let Some(robot) = env.backend() {
            robot.commanded(&mut cmd);
        }
        out.goals.push(cmd.clone());
        if r.terminated || r.truncated {
            return Ok(out);
        }
    }
}

/// One gait's outcome in each engine that ran it.
#[derive(Debug, Clone, Serialize)]
pub struct GaitResult {
    /// The gait.
    pub name: String,
    /// By engine name.
    pub outcomes: Vec<(SuiteEngine, Outcome)>,
}

/// Agreement between two engines over the corpus.
#[derive(Debug, Clone, Serialize)]
pub struct Pair {
    /// First engine.
    pub a: SuiteEngine,
    /// Second engine.
    pub b: SuiteEngine,
    /// Gaits both ran.
    pub n: usize,
    /// Fraction of them on which the two agree about falling.
    pub fall_agreement: f64,
    /// Gaits that stood in both.
    pub standing: usize,
    /// Fraction of those whose distances agree (within 25 % or 0.1 m); null when none stood.
    pub distance_agreement: Option<f64>,
}

/// Whether two distances agree.
pub fn distances_agree(a: f64, b: f64) -> bool {
    (a - b).abs() <= (DISTANCE_FRACTION * a.abs().max(b.abs())).max(DISTANCE_FLOOR)
}

/// Agreement over outcomes paired gait by gait: (n, fall agreement, standing in both,
/// distance agreement of those).
fn tally(both: &[(Outcome, Outcome)]) -> (usize, f64, usize, Option<f64>) {
    let n = both.len();
    let agree = both.iter().filter(|(x, y)| x.fell == y.fell).count();
    let stood: Vec<_> = both.iter().filter(|(x, y)| !x.fell && !y.fell).collect();
    let close = stood
        .iter()
        .filter(|(x, y)| distances_agree(x.distance, y.distance))
        .count();
    let falls = if n > 0 { agree as f64 / n as f64 } else { f64::NAN };
    (n, falls, stood.len(), (!stood.is_empty()).then(|| close as f64 / stood.len() as f64))
}

/// Agreement of every pair of engines in `engines`.
pub fn pairs(results: &[GaitResult], engines: &[SuiteEngine]) -> Vec<Pair> {
    let mut out = Vec::new();
    for (i, &a) in engines.iter().enumerate() {
        for &b in &engines[i + 1..] {
            let both: Vec<(Outcome, Outcome)> = results
                .iter()
                .filter_map(|g| {
                    let find = |e| g.outcomes.iter().find(|(x, _)| *x == e).map(|(_, o)| *o);
                    Some((find(a)?, find(b)?))
                })
                .collect();
            let (n, fall_agreement, standing, distance_agreement) = tally(&both);
            out.push(Pair { a, b, n, fall_agreement, standing, distance_agreement });
        }
    }
    out
}

/// One engine against itself: the corpus replayed again with the same physical model
/// computed more finely. How often an engine agrees with itself so is as much as any
/// pair of engines can be expected to agree on these gaits.
#[derive(Debug, Clone, Serialize)]
pub struct SelfPair {
    /// The engine.
    pub engine: SuiteEngine,
    /// What was computed more finely, e.g. `tree.sweeps 8 -> 16`.
    pub change: String,
    /// Gaits replayed both ways.
    pub n: usize,
    /// Fraction on which the two replays agree about falling.
    pub fall_agreement: f64,
    /// Gaits that stood in both replays.
    pub standing: usize,
    /// Fraction of those whose distances agree (within 25 % or 0.1 m); null when none stood.
    pub distance_agreement: Option<f64>,
}

impl SelfPair {
    fn new(engine: SuiteEngine, change: String, both: &[(Outcome, Outcome)]) -> Self {
        let (n, fall_agreement, standing, distance_agreement) = tally(both);
        Self { engine, change, n, fall_agreement, standing, distance_agreement }
    }
}

/// The finer computation of an engine of ours for [`SelfPair`]: the tree with twice its
/// solver sweeps, rapier with twice its solver iterations. Neither changes what is being
/// modelled (contacts, friction, servo), only how closely the step's equations are solved.
fn refined(engine: Engine, gait: &Gait, contact: &ContactParams) -> (Gait, ContactParams, String) {
    let (mut gait, mut contact) = (gait.clone(), *contact);
    let change = match engine {
        Engine::Tree => {
            let before = contact.tree.sweeps;
            contact.tree.sweeps = before * 2;
            format!("tree.sweeps {before} -> {}", contact.tree.sweeps)
        }
        Engine::Rapier => {
            let before = gait.cfg.sim.solver_iterations;
            gait.cfg.sim.solver_iterations = before * 2;
            format!("sim.solver_iterations {before} -> {}", before * 2)
        }
    };
    (gait, contact, change)
}

/// The corpus part of the suite's report.
#[derive(Debug, Clone, Serialize)]
pub struct CorpusReport {
    /// The manifest it came from.
    pub manifest: PathBuf,
    /// Starts per gait ([`CorpusOptions::worlds`]); each outcome is their [`consensus`].
    pub worlds: usize,
    /// Their start perturbation (rad; 0 with one start).
    pub reset_noise: f64,
    /// Agreement per pair of engines.
    pub pairs: Vec<Pair>,
    /// Each engine against itself computed more finely (`--corpus-self`); empty unless
    /// asked.
    pub self_pairs: Vec<SelfPair>,
    /// Every gait's outcomes.
    pub gaits: Vec<GaitResult>,
}

/// What the MuJoCo script answers: one outcome per gait, in order.
#[derive(Debug, Deserialize)]
struct MujocoAnswer {
    /// The step MuJoCo ran at (s).
    step: f64,
    outcomes: Vec<MujocoOutcome>,
}

/// A gait's outcome in MuJoCo, with its episode summary.
#[derive(Debug, Deserialize)]
struct MujocoOutcome {
    #[serde(flatten)]
    outcome: Outcome,
    summary: EpisodeSummary,
}

/// Replays recorded goals in MuJoCo through `python` (`bench/corpus_mujoco.py`): each
/// gait's outcome, and its episode summary as our environment would have accumulated
/// it, in order. One Python process for all of them.
pub fn replay_mujoco(python: &str, goals: &[Goals]) -> Result<Vec<(Outcome, EpisodeSummary)>, FidelityError> {
    Ok(ask_mujoco(python, goals, None)?.1)
}

/// [`replay_mujoco`] at MuJoCo step `step` (s; `None`: the script's own,
/// `bench/compare_engines.py`'s `MUJOCO_DT`), with the step it ran at.
fn ask_mujoco(
    python: &str,
    goals: &[Goals],
    step: Option<f64>,
) -> Result<(f64, Vec<(Outcome, EpisodeSummary)>), FidelityError> {
    let request = serde_json::json!({ "urdf": super::mujoco::urdf(), "gaits": goals, "mujoco_dt": step });
    let out = run_script(python, &script(), &request)?;
    let answer: MujocoAnswer = serde_json::from_slice(&out)
        .map_err(|e| FidelityError::Mujoco(format!("reading the corpus script's JSON: {e}")))?;
    if answer.outcomes.len() != goals.len() {
        return Err(FidelityError::Mujoco(format!(
            "answered {} outcomes for {} gaits",
            answer.outcomes.len(),
            goals.len()
        )));
    }
    Ok((answer.step, answer.outcomes.into_iter().map(|o| (o.outcome, o.summary)).collect()))
}

/// The script that replays goals in MuJoCo.
pub fn script() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../bench/corpus_mujoco.py"
    ))
}

/// Replays every gait of `manifest` in `engines` (ours with `contact`, MuJoCo through
/// `python`). An engine that cannot run becomes a note, and the rest still report.
pub fn run(
    manifest: &Path,
    engines: &[SuiteEngine],
    python: &str,
    contact: &ContactParams,
    notes: &mut Vec<String>,
) -> Result<CorpusReport, FidelityError> {
    run_with(manifest, engines, python, contact, &CorpusOptions::default(), notes)
}

/// How [`run_with`] replays the corpus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorpusOptions {
    /// Also replay each engine computed more finely ([`SelfPair`]: the tree's sweeps and
    /// rapier's iterations doubled, MuJoCo's step halved), a second pass over the corpus.
    pub self_check: bool,
    /// Starts per gait. With more than one, each gait is replayed from the reset seeds
    /// `0..worlds` with its start joint angles perturbed by `reset_noise`, the same starts
    /// in every engine, and an engine's outcome for the gait is their [`consensus`]. A gait
    /// whose config randomises the ground friction also draws each seed's world, the same
    /// in every engine (MuJoCo is given each world's friction).
    pub worlds: usize,
    /// Standard deviation of the start perturbation (rad), when `worlds > 1`.
    pub reset_noise: f64,
}

impl CorpusOptions {
    /// An error naming the option out of range.
    pub fn validate(&self) -> Result<(), FidelityError> {
        if self.worlds == 0 || self.worlds > 1000 {
            return Err(corpus_error(format!("worlds: must be 1..=1000, got {}", self.worlds)));
        }
        if self.worlds > 1 && !(self.reset_noise.is_finite() && (0.0..=0.5).contains(&self.reset_noise)) {
            return Err(corpus_error(format!("reset_noise: must be in [0, 0.5] rad, got {}", self.reset_noise)));
        }
        Ok(())
    }
}

impl Default for CorpusOptions {
    /// One start, the gait's own (today's figures): no self check.
    fn default() -> Self {
        Self { self_check: false, worlds: 1, reset_noise: 0.0 }
    }
}

/// Default start perturbation of [`CorpusOptions::reset_noise`] for several starts (rad):
/// a tenth of a degree, well inside the AX-12A's resolution (0.29°), so the starts are
/// the same gait as far as the robot could tell.
pub const DEFAULT_RESET_NOISE: f64 = 0.002;

fn median(mut xs: Vec<f64>) -> Option<f64> {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(xs[n / 2]),
        _ => Some(0.5 * (xs[n / 2 - 1] + xs[n / 2])),
    }
}

/// One outcome for a gait replayed from several starts: it falls if it falls from more
/// than half of them, and its fall time or distance is the median over the starts that
/// agree with that verdict. An open-loop shuffle is chaotic (an engine solved more finely
/// moves 29–41 % of the corpus's distances past its tolerance), so what can be
/// compared between engines is where a gait's distances lie, not any one of them.
pub fn consensus(outcomes: &[Outcome]) -> Option<Outcome> {
    if outcomes.is_empty() {
        return None;
    }
    let fell = 2 * outcomes.iter().filter(|o| o.fell).count() > outcomes.len();
    let agreeing: Vec<&Outcome> = outcomes.iter().filter(|o| o.fell == fell).collect();
    Some(Outcome {
        fell,
        fell_at: if fell { median(agreeing.iter().filter_map(|o| o.fell_at).collect()) } else { None },
        // Never empty: the verdict is that of at least one start.
        distance: median(agreeing.iter().map(|o| o.distance).collect()).unwrap_or(f64::NAN),
    })
}

/// A gait of the corpus with the goals of each of its starts.
struct Replayed {
    gait: Gait,
    starts: Vec<Goals>,
}

/// Each gait's consensus in one engine of ours, or why it could not be replayed.
fn replay_ours(
    replayed: &[Replayed],
    engine: Engine,
    contact: &ContactParams,
    refine: bool,
) -> (Vec<Result<Outcome, FidelityError>>, String) {
    let mut change = String::new();
    let outcomes = replayed
        .iter()
        .map(|r| {
            let (gait, contact) = if refine {
                let (g, c, what) = refined(engine, &r.gait, contact);
                if change.is_empty() {
                    change = what;
                }
                (Cow::Owned(g), c)
            } else {
                (Cow::Borrowed(&r.gait), *contact)
            };
            let each = r
                .starts
                .iter()
                .enumerate()
                .map(|(seed, goals)| replay_from(&gait, engine, &contact, goals.goals.len(), seed as u64))
                .collect::<Result<Vec<_>, _>>()?;
            consensus(&each).ok_or_else(|| corpus_error(format!("{}: no start", r.gait.name)))
        })
        .collect();
    (outcomes, change)
}

/// Each gait's consensus in MuJoCo at `step` (one Python process for every start), with
/// the step it ran at.
fn replay_theirs(python: &str, replayed: &[Replayed], step: Option<f64>) -> Result<(f64, Vec<Outcome>), FidelityError> {
    let flat: Vec<Goals> = replayed.iter().flat_map(|r| r.starts.iter().cloned()).collect();
    let (ran_at, answers) = ask_mujoco(python, &flat, step)?;
    let mut answers = answers.into_iter().map(|(o, _)| o);
    let outcomes = replayed
        .iter()
        .map(|r| {
            let each: Vec<Outcome> = answers.by_ref().take(r.starts.len()).collect();
            consensus(&each).ok_or_else(|| corpus_error(format!("{}: no start", r.gait.name)))
        })
        .collect::<Result<_, _>>()?;
    Ok((ran_at, outcomes))
}

/// [`run`] with [`CorpusOptions`]: several starts per gait, and each engine against
/// itself computed more finely.
pub fn run_with(
    manifest: &Path,
    engines: &[SuiteEngine],
    python: &str,
    contact: &ContactParams,
    opts: &CorpusOptions,
    notes: &mut Vec<String>,
) -> Result<CorpusReport, FidelityError> {
    opts.validate()?;
    // The goals come first: every engine replays the same ones, for as long as they last.
    let mut replayed = Vec::new();
    for mut gait in load(manifest)? {
        if opts.worlds > 1 {
            gait.cfg.reset_noise = opts.reset_noise;
        }
        match (0..opts.worlds as u64).map(|seed| goals_in(&gait, seed)).collect::<Result<Vec<_>, _>>() {
            Ok(starts) => replayed.push(Replayed { gait, starts }),
            Err(e) => notes.push(format!("corpus: left out: {e}")),
        }
    }
    let mut results: Vec<GaitResult> = replayed
        .iter()
        .map(|r| GaitResult {
            name: r.gait.name.clone(),
            outcomes: Vec::new(),
        })
        .collect();
    let mut ran = Vec::new();
    for &engine in engines {
        let Some(ours) = engine.ours() else { continue };
        // A gait one engine cannot run (a self-colliding robot in the tree) is left out of
        // that engine's pairs only: the pairs count the gaits both engines replayed.
        let mut replayed_any = false;
        for (res, outcome) in results.iter_mut().zip(replay_ours(&replayed, ours, contact, false).0) {
            match outcome {
                Ok(o) => {
                    res.outcomes.push((engine, o));
                    replayed_any = true;
                }
                Err(e) => notes.push(format!("corpus: {}: {} not replayed: {e}", engine.name(), res.name)),
            }
        }
        if replayed_any {
            ran.push(engine);
        } else {
            notes.push(format!("corpus: {}: not run: no gait replayed", engine.name()));
        }
    }
    // MuJoCo's own step, which its replay against itself halves.
    let mut mujoco_step = None;
    if engines.contains(&SuiteEngine::Mujoco) {
        match replay_theirs(python, &replayed, None) {
            Ok((step, outcomes)) => {
                mujoco_step = Some(step);
                for (res, o) in results.iter_mut().zip(outcomes) {
                    res.outcomes.push((SuiteEngine::Mujoco, o));
                }
                ran.push(SuiteEngine::Mujoco);
            }
            Err(e) => notes.push(format!("corpus: mujoco: not run: {e}")),
        }
    }
    let mut self_pairs = Vec::new();
    if opts.self_check {
        for &engine in &ran {
            let base = |res: &GaitResult| res.outcomes.iter().find(|(e, _)| *e == engine).map(|(_, o)| *o);
            let (again, change): (Vec<Option<Outcome>>, String) = match engine.ours() {
                Some(ours) => {
                    let (outcomes, change) = replay_ours(&replayed, ours, contact, true);
                    let outcomes = outcomes
                        .into_iter()
                        .zip(&results)
                        .map(|(o, res)| match o {
                            Ok(o) => Some(o),
                            Err(e) => {
                                if base(res).is_some() {
                                    notes.push(format!("corpus: {} refined: {} not replayed: {e}", engine.name(), res.name));
                                }
                                None
                            }
                        })
                        .collect();
                    (outcomes, change)
                }
                None => match mujoco_step.map(|step| (step, replay_theirs(python, &replayed, Some(step / 2.0)))) {
                    None => continue,
                    Some((step, Ok((fine, outcomes)))) => {
                        (outcomes.into_iter().map(Some).collect(), format!("mujoco step {step} -> {fine} s"))
                    }
                    Some((_, Err(e))) => {
                        notes.push(format!("corpus: mujoco refined: not run: {e}"));
                        continue;
                    }
                },
            };
            let both: Vec<(Outcome, Outcome)> =
                results.iter().zip(again).filter_map(|(res, again)| Some((base(res)?, again?))).collect();
            if !both.is_empty() {
                self_pairs.push(SelfPair::new(engine, change, &both));
            }
        }
    }
    Ok(CorpusReport {
        manifest: manifest.to_path_buf(),
        worlds: opts.worlds,
        reset_noise: if opts.worlds > 1 { opts.reset_noise } else { 0.0 },
        pairs: pairs(&results, &ran),
        self_pairs,
        gaits: results,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(fell: bool, distance: f64) -> Outcome {
        Outcome {
            fell,
            fell_at: fell.then_some(1.0),
            distance,
        }
    }

    #[test]
    fn a_self_colliding_gaits_goals_are_recorded_and_say_so() {
        // The held tree that records the goals has no self-collision; MuJoCo is told to keep
        // the robot's own contacts, as rapier would.
        let mut cfg = EnvConfig::preset("bioloid18-free").expect("preset");
        cfg.sim.engine = Engine::Rapier;
        cfg.sim.self_collision = true;
        cfg.episode_seconds = 0.5;
        // No genome: the base network, as `base_genome = []` means.
        let genome: Vec<f64> = Vec::new();
        let goals = goals_in(&Gait::new("self", cfg.clone(), &genome), 0).expect("goals");
        assert!(goals.self_collision && !goals.goals.is_empty());
        let json = serde_json::to_value(&goals).expect("json");
        assert_eq!(json["self_collision"], serde_json::Value::Bool(true));
        cfg.sim.self_collision = false;
        assert!(!goals_in(&Gait::new("off", cfg, &genome), 0).expect("goals").self_collision);
    }

    #[test]
    fn a_gait_listed_twice_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("cpggym-corpus-dup-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let best = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/runs/zero-weights-18dof.json");
        std::fs::copy(&best, dir.join("a.json")).expect("copy");
        std::fs::copy(&best, dir.join("b.json")).expect("copy");
        let manifest = dir.join("corpus.toml");
        std::fs::write(&manifest, "bests = [\"a.json\"]\n").expect("write");
        assert_eq!(load(&manifest).expect("one gait").len(), 1);
        std::fs::write(&manifest, "bests = [\"a.json\", \"b.json\"]\n").expect("write");
        let err = load(&manifest).expect_err("the same gait twice").to_string();
        assert!(err.contains("b.json is the same gait as a.json"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_consensus_of_several_starts_is_the_majority_and_its_median() {
        assert_eq!(consensus(&[]), None);
        let one = outcome(false, 0.7);
        assert_eq!(consensus(&[one]), Some(one));
        // Three of four stand: it stands, at the median of those three.
        let c = consensus(&[outcome(false, 0.4), outcome(true, 2.0), outcome(false, 0.6), outcome(false, 0.5)]).unwrap();
        assert_eq!((c.fell, c.fell_at, c.distance), (false, None, 0.5));
        // Two of three fall: it falls, at the median of their times and distances.
        let early = Outcome { fell: true, fell_at: Some(1.0), distance: 0.1 };
        let late = Outcome { fell: true, fell_at: Some(2.0), distance: 0.3 };
        let c = consensus(&[early, outcome(false, 1.0), late]).unwrap();
        assert_eq!((c.fell, c.fell_at, c.distance), (true, Some(1.5), 0.2));
        // Half falling is not most.
        assert!(!consensus(&[outcome(true, 0.0), outcome(false, 0.3)]).unwrap().fell);
    }

    fn arm_gait(noise: f64) -> Gait {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/corpus/evolved/arm8-tree-g0.15-s1.json");
        let mut gait = load_best(&file, "arm").expect("arm gait");
        gait.cfg.episode_seconds = 0.2;
        gait.cfg.reset_noise = noise;
        gait
    }

    #[test]
    fn a_perturbed_start_is_the_same_in_the_goals_as_in_our_replay() {
        // An 8-DoF gait holds ten joints; with reset noise they are held where the noise
        // put them, and MuJoCo must be told so.
        let gait = arm_gait(0.01);
        let goals = goals_in(&gait, 3).expect("goals");
        let mut cfg = gait.cfg.clone();
        cfg.sim.engine = Engine::Tree;
        let mut env = Env::new(cfg).expect("env");
        env.reset(Some(3)).expect("reset");
        let held = env.held_pose();
        let mut checked = 0;
        for (name, angle) in &goals.joints[goals.driven..] {
            let k = env.model().joints.iter().position(|j| &j.name == name).expect("joint");
            assert_eq!(*angle, held[k] as f64, "{name}");
            assert_ne!(held[k], env.neutral_pose()[k], "{name} is perturbed");
            checked += 1;
        }
        assert_eq!(checked, 10);
    }

    #[test]
    fn several_starts_are_the_consensus_of_each_seed_replayed() {
        let gait = arm_gait(0.01);
        let replayed = [Replayed {
            starts: (0..3).map(|seed| goals_in(&gait, seed).expect("goals")).collect(),
            gait: gait.clone(),
        }];
        let contact = ContactParams::default();
        let by_hand: Vec<Outcome> = (0..3)
            .map(|seed| replay_from(&gait, Engine::Tree, &contact, replayed[0].starts[seed as usize].goals.len(), seed).expect("replay"))
            .collect();
        // The starts differ, so the seeds were used.
        assert!(by_hand[0] != by_hand[1] && by_hand[1] != by_hand[2], "{by_hand:?}");
        let (ours, _) = replay_ours(&replayed, Engine::Tree, &contact, false);
        assert_eq!(*ours[0].as_ref().expect("outcome"), consensus(&by_hand).expect("consensus"));
        // Solved more finely, the same starts go otherwise.
        let (fine, change) = replay_ours(&replayed, Engine::Tree, &contact, true);
        assert_eq!(change, "tree.sweeps 8 -> 16");
        assert_ne!(fine[0].as_ref().expect("outcome"), ours[0].as_ref().expect("outcome"));
    }

    #[test]
    fn distance_agreement_is_relative_with_a_floor() {
        assert!(distances_agree(1.0, 0.8));
        assert!(!distances_agree(1.0, 0.7));
        assert!(distances_agree(0.05, 0.14));
        assert!(!distances_agree(0.0, 0.11));
    }

    #[test]
    fn pairs_count_falls_and_distances_of_gaits_that_stand() {
        let (r, t) = (SuiteEngine::Rapier, SuiteEngine::Tree);
        let g = |a: Outcome, b: Outcome| GaitResult {
            name: "g".into(),
            outcomes: vec![(r, a), (t, b)],
        };
        let results = [
            g(outcome(true, 0.0), outcome(true, 0.3)),
            g(outcome(false, 1.0), outcome(false, 0.9)),
            g(outcome(false, 1.0), outcome(false, 0.2)),
            g(outcome(false, 1.0), outcome(true, 0.2)),
        ];
        let p = &pairs(&results, &[r, t])[0];
        assert_eq!((p.n, p.standing), (4, 2));
        assert_eq!(p.fall_agreement, 0.75);
        assert_eq!(p.distance_agreement, Some(0.5));
    }
}
