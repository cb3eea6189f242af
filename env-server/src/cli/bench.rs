//! `cpggym-server sim-bench`: simulation speed and fidelity, side by side with other
//! engines when a Python with mujoco or pybullet is at hand.
//!
//! The comparison with other engines ("anchors") runs in interleaved rounds: each round
//! times a motion in rapier and in the tree, then asks `bench/compare_engines.py` to time
//! the same motion in each anchor, so that a slow spell of the machine hits every engine
//! alike. Figures are medians with the range over rounds. There are two motions: the
//! `sine` (the stand pose plus a small sinusoid, free-standing) and a CPG gait (an evolved
//! free 18-DoF gait's goals, replayed open-loop: the controller's cost is left out on
//! both sides, so the figures compare physics with physics).

use anyhow::{Context, Result};
use cpggym_env::cpg::{CpgParams, Network};
use cpggym_env::fidelity::corpus;
use cpggym_env::robot::{Engine, JointModel, Support};
use cpggym_env::{Env, EnvConfig};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

/// Options of `sim-bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Print one JSON document instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Simulated seconds per scenario.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Physics step to benchmark (default: the configured default).
    #[arg(long)]
    pub dt: Option<f32>,
    /// Solver iterations to benchmark (default: the configured default).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Joint formulation of the scenarios (the sweep always covers both).
    #[arg(long, value_enum, default_value_t = JointModel::Multibody, hide_possible_values = true)]
    pub joints: JointModel,
    /// Engine of the scenarios: `rapier`, `tree`, or `both` (each scenario in both,
    /// interleaved, with the tree-over-rapier ratio).
    #[arg(long, value_enum, default_value_t = Engines::Rapier, hide_possible_values = true)]
    pub engine: Engines,
    /// Also sweep time steps × solver iterations, with fidelity against a 1 kHz reference.
    #[arg(long)]
    pub sweep: bool,
    /// Python interpreter for the MuJoCo/PyBullet comparison (default: $CPGGYM_PYTHON,
    /// then python3). `none` skips it.
    #[arg(long)]
    pub python: Option<String>,
    /// The comparison script (default: bench/compare_engines.py beside the workspace).
    #[arg(long)]
    pub compare_script: Option<PathBuf>,
    /// Interleaved rounds of our engines and the anchors on each motion.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
    pub rounds: u32,
    /// The recorded best (`best.json`) whose CPG gait is the second motion the anchors
    /// are timed on (default: the free 18-DoF gait of docs/runs/free18-three.toml, which
    /// stands in the tree, rapier and MuJoCo). `none` skips that motion.
    #[arg(long)]
    pub gait: Option<PathBuf>,
}

/// The second motion's default gait, beside the workspace.
const GAIT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/corpus/evolved/free18-tree-seeded-long-g0.15-s2.json");

/// The engines the scenarios run in, as `--engine` takes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Engines {
    /// rapier only.
    Rapier,
    /// The tree engine only.
    Tree,
    /// Each scenario in both, interleaved.
    Both,
}

impl Engines {
    /// The engines, in the order their scenarios run.
    fn list(self) -> &'static [Engine] {
        match self {
            Engines::Rapier => &[Engine::Rapier],
            Engines::Tree => &[Engine::Tree],
            Engines::Both => &[Engine::Rapier, Engine::Tree],
        }
    }
}

#[derive(Debug, Serialize)]
struct Scenario {
    name: String,
    engine: String,
    dof: usize,
    support: String,
    dt: f32,
    iterations: usize,
    sim_seconds: f64,
    wall_seconds: f64,
    sim_per_wall: f64,
    fell: bool,
}

#[derive(Debug, Serialize)]
struct Fidelity {
    /// rapier's joint formulation, or `tree` for the tree engine.
    joints: String,
    dt: f32,
    iterations: usize,
    sim_per_wall: f64,
    /// RMS joint-angle difference against the 1 kHz, 8-iteration reference (rad).
    tracking_rms_vs_reference: f64,
    /// RMS of commanded minus measured joint angle (rad).
    tracking_rms_vs_command: f64,
    /// Standing 10 s, no support: final torso height over start height.
    stand_height_ratio: f64,
    /// Standing 10 s: final tilt (degrees).
    stand_tilt_deg: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    machine: String,
    scenarios: Vec<Scenario>,
    parallel: ParallelReport,
    cpg_steps_per_second: f64,
    sweep: Vec<Fidelity>,
    /// The `sine` motion.
    anchors: Anchors,
    /// The CPG gait's goals; absent with `--gait none`.
    #[serde(skip_serializing_if = "Option::is_none")]
    gait_anchors: Option<Anchors>,
}

/// Median and range of one figure over the rounds.
#[derive(Debug, Serialize)]
struct Spread {
    median: f64,
    min: f64,
    max: f64,
    /// Every round's figure, in round order.
    rounds: Vec<f64>,
}

impl Spread {
    fn of(rounds: Vec<f64>) -> Spread {
        let mut sorted = rounds.clone();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let median = match n {
            0 => f64::NAN,
            _ if n % 2 == 1 => sorted[n / 2],
            _ => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
        };
        let (min, max) = (sorted.first().copied().unwrap_or(f64::NAN), sorted.last().copied().unwrap_or(f64::NAN));
        Spread { median, min, max, rounds }
    }
}

/// One of our engines on the comparison motion.
#[derive(Debug, Serialize)]
struct OurFigure {
    engine: String,
    /// Simulated seconds per wall second.
    sim_per_wall: Spread,
    /// Whether the robot fell in any round (a fallen robot is cheaper to simulate).
    fell: bool,
    /// Median over median of the best MuJoCo anchor (`against`); absent without one.
    #[serde(skip_serializing_if = "Option::is_none")]
    ratio: Option<f64>,
    /// The same ratio round by round, as min and max.
    #[serde(skip_serializing_if = "Option::is_none")]
    ratio_range: Option<[f64; 2]>,
    /// The anchor `ratio` is against.
    #[serde(skip_serializing_if = "Option::is_none")]
    against: Option<String>,
}

/// Another engine on the comparison motion, as the script timed it.
#[derive(Debug, Serialize)]
struct AnchorFigure {
    sim_per_wall: Spread,
    /// The script's last report for it (step, sizes, version, final torso height).
    last: serde_json::Value,
}

/// Our engines against the anchors, in interleaved rounds.
#[derive(Debug, Serialize)]
struct Anchors {
    scenario: String,
    dt: f32,
    iterations: usize,
    seconds: f64,
    rounds: u32,
    ours: Vec<OurFigure>,
    anchors: BTreeMap<String, AnchorFigure>,
    /// Why an anchor or a ratio is missing.
    notes: Vec<String>,
}

/// The MuJoCo anchors a ratio may be against: those without Python in the loop.
const FAIR_MUJOCO: [&str; 2] = ["mujoco_vector", "mujoco_rollout"];

#[derive(Debug, Serialize)]
struct ParallelReport {
    threads: usize,
    envs: usize,
    aggregate_sim_per_wall: f64,
}

fn config(dof: usize, support: Support, gain: f64, a: &BenchArgs) -> EnvConfig {
    let mut c = EnvConfig { dof, gain, stop_on_fall: false, ..Default::default() };
    c.sim.support = support;
    if let Some(dt) = a.dt {
        c.sim.dt = dt;
    }
    if let Some(it) = a.iterations {
        c.sim.solver_iterations = it;
    }
    c.sim.joints = a.joints;
    c
}

fn run_episode(cfg: EnvConfig, seconds: f64) -> Result<(f64, f64, bool)> {
    let mut cfg = cfg;
    cfg.episode_seconds = seconds;
    let mut env = Env::new(cfg).context("building the env")?;
    env.reset(Some(0))?;
    let genome = vec![0.0f32; env.action_space().len()];
    let t0 = Instant::now();
    let r = env.step(&genome)?;
    let wall = t0.elapsed().as_secs_f64();
    Ok((r.info.time, wall, r.info.fell))
}

fn scenario(name: &str, cfg: EnvConfig, seconds: f64) -> Result<Scenario> {
    let (dof, support, dt, it) = (cfg.dof, format!("{:?}", cfg.sim.support).to_lowercase(), cfg.sim.dt, cfg.sim.solver_iterations);
    let engine = format!("{:?}", cfg.sim.engine).to_lowercase();
    let (sim, wall, fell) = run_episode(cfg, seconds)?;
    Ok(Scenario { name: name.into(), engine, dof, support, dt, iterations: it, sim_seconds: sim, wall_seconds: wall, sim_per_wall: sim / wall, fell })
}

/// Joint trajectories of a CPG-driven 18-DoF robot on the fixed stand, sampled every 50 ms.
fn trajectory(dt: f32, iterations: usize, joints: JointModel, engine: Engine, seconds: f64) -> Result<(Vec<Vec<f32>>, f64, f64)> {
    let mut cfg = EnvConfig { dof: 18, gain: 0.4, stop_on_fall: false, mode: cpggym_env::Mode::Cpg, control_hz: 20.0, ..Default::default() };
    cfg.sim.support = Support::Fixed;
    cfg.sim.joints = joints;
    cfg.sim.engine = engine;
    cfg.sim.dt = dt;
    cfg.sim.solver_iterations = iterations;
    cfg.episode_seconds = seconds;
    let mut env = Env::new(cfg)?;
    env.reset(Some(0))?;
    let action = vec![0.0f32; env.action_space().len()];
    let n = env.joint_names().len();
    let mut traj = Vec::new();
    let (mut err2, mut count) = (0.0, 0usize);
    let t0 = Instant::now();
    loop {
        let r = env.step(&action)?;
        let q = r.obs[..n].to_vec();
        if let Some(net) = env.network() {
            let neutral: Vec<f32> = env.model().joints.iter().map(|j| j.stand).collect();
            for ((qi, d), ne) in q.iter().zip(net.joint_offsets()).zip(&neutral) {
                err2 += ((ne + d as f32) - qi).powi(2) as f64;
                count += 1;
            }
        }
        traj.push(q);
        if r.terminated || r.truncated {
            break;
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    Ok((traj, seconds / wall, (err2 / count.max(1) as f64).sqrt()))
}

fn stand(dt: f32, iterations: usize, joints: JointModel, engine: Engine) -> Result<(f64, f64)> {
    let mut cfg = EnvConfig { gain: 0.0, stop_on_fall: false, episode_seconds: 10.0, ..Default::default() };
    cfg.sim.joints = joints;
    cfg.sim.engine = engine;
    cfg.sim.dt = dt;
    cfg.sim.solver_iterations = iterations;
    let mut env = Env::new(cfg)?;
    env.reset(Some(0))?;
    let h0 = env.robot().map(|r| r.start_height() as f64).unwrap_or(1.0);
    let r = env.step(&vec![0.0; env.action_space().len()])?;
    let obs_h = r.obs[2 * 18 + 9] as f64;
    let g = &r.obs[2 * 18..2 * 18 + 3];
    let tilt = (-g[2] as f64).clamp(-1.0, 1.0).acos().to_degrees();
    Ok((obs_h / h0, tilt))
}

/// The comparison motion, on the robot directly: the stand pose plus a 1 Hz, 0.1 rad
/// sinusoid on all 18 joints, free-standing. `bench/compare_engines.py` runs the same.
fn sine(dt: f32, iterations: usize, seconds: f64, engine: Engine) -> Result<Scenario> {
    use cpggym_env::robot::{Robot, RobotModel, SimConfig, SimRobot};
    let model = std::sync::Arc::new(RobotModel::bioloid()?);
    let neutral: Vec<f32> = model.joints.iter().map(|j| j.stand).collect();
    let all: Vec<usize> = (0..neutral.len()).collect();
    let cfg = SimConfig { dt, solver_iterations: iterations, engine, ..Default::default() };
    let mut robot = SimRobot::new(model, cfg, &all, &neutral)?;
    let steps = (seconds / dt as f64).round() as u64;
    let mut targets = neutral.clone();
    let t0 = Instant::now();
    for k in 0..steps {
        let t = k as f64 * dt as f64;
        let d = 0.1 * (std::f64::consts::TAU * t).sin() as f32;
        for (x, n) in targets.iter_mut().zip(&neutral) {
            *x = n + d;
        }
        robot.set_targets(&targets)?;
        robot.step()?;
    }
    let wall = t0.elapsed().as_secs_f64();
    let fell = robot.torso().position.z < 0.6 * robot.start_height();
    Ok(Scenario {
        name: format!("sine-18dof-free@{:.0}Hz", 1.0 / dt),
        engine: format!("{engine:?}").to_lowercase(),
        dof: 18,
        support: "none".into(),
        dt,
        iterations,
        sim_seconds: seconds,
        wall_seconds: wall,
        sim_per_wall: seconds / wall,
        fell,
    })
}

/// A recorded gait's goals for the anchors: its robot and every physics step's goals.
struct GaitMotion {
    /// The gait's file, for the report.
    name: String,
    /// Its environment (the robot, support and contact settings).
    cfg: EnvConfig,
    /// The goals, as the corpus records them for MuJoCo.
    goals: corpus::Goals,
    /// The goals as the JSON the script reads.
    file: PathBuf,
}

impl GaitMotion {
    /// Records the goals of the gait in `file` at step `dt` (they are the same in every
    /// engine: the CPG has no feedback) and writes them where the script can read them.
    fn record(file: &std::path::Path, dt: f32) -> Result<GaitMotion> {
        let mut gait = corpus::load_best(file, &file.display().to_string()).with_context(|| format!("--gait {}", file.display()))?;
        gait.cfg.sim.dt = dt;
        gait.cfg.control_hz = 1.0 / dt as f64;
        let goals = corpus::goals(&gait).with_context(|| format!("--gait {}: recording its goals", file.display()))?;
        let path = std::env::temp_dir().join(format!("cpggym-sim-bench-goals-{}.json", std::process::id()));
        std::fs::write(&path, serde_json::to_vec(&goals)?).with_context(|| format!("writing {}", path.display()))?;
        Ok(GaitMotion { name: file.file_name().map_or_else(|| file.display().to_string(), |n| n.to_string_lossy().into_owned()), cfg: gait.cfg, goals, file: path })
    }

    /// The gait replayed open-loop in one of our engines for `seconds` at most, timed.
    fn replay(&self, iterations: usize, seconds: f64, engine: Engine) -> Result<Scenario> {
        use cpggym_env::robot::{Robot, SimRobot};
        // The env builds the gait's robot exactly as a replay does: its model, neutral pose
        // and driven joints.
        let env = Env::new(self.cfg.clone()).context("building the gait's env")?;
        let mut sim = self.cfg.sim.clone();
        sim.engine = engine;
        sim.solver_iterations = iterations;
        let dt = sim.dt;
        let mut robot = SimRobot::new(std::sync::Arc::new(env.model().clone()), sim, env.controlled(), env.neutral_pose())?;
        let steps = self.goals.goals.len().min((seconds / dt as f64).round() as usize);
        let t0 = Instant::now();
        for goal in &self.goals.goals[..steps] {
            robot.set_targets(goal)?;
            robot.step()?;
        }
        let wall = t0.elapsed().as_secs_f64();
        let sim_seconds = steps as f64 * dt as f64;
        Ok(Scenario {
            name: self.scenario(dt),
            engine: format!("{engine:?}").to_lowercase(),
            dof: self.goals.driven,
            support: self.goals.support.into(),
            dt,
            iterations,
            sim_seconds,
            wall_seconds: wall,
            sim_per_wall: sim_seconds / wall,
            fell: robot.torso().position.z < self.cfg.fall_height_fraction as f32 * robot.start_height(),
        })
    }

    fn scenario(&self, dt: f32) -> String {
        format!("gait-{}dof-{}@{:.0}Hz ({})", self.goals.driven, self.goals.support, 1.0 / dt, self.name)
    }
}

impl Drop for GaitMotion {
    fn drop(&mut self) {
        std::fs::remove_file(&self.file).ok();
    }
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string()))
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    format!("{cpu}, {cores} cores")
}

/// Runs the benchmark.
pub fn run(a: BenchArgs) -> Result<()> {
    let s = a.seconds;
    let mut scenarios = Vec::new();
    for (name, dof, support, gain) in [
        ("stand-18dof-free", 18, Support::None, 0.0),
        ("gait-18dof-rods4", 18, Support::Rods4, 0.25),
        ("stand-8dof-arm", 8, Support::Arm, 0.0),
        ("gait-8dof-arm", 8, Support::Arm, 0.25),
    ] {
        for &e in a.engine.list() {
            let mut c = config(dof, support, gain, &a);
            c.sim.engine = e;
            scenarios.push(scenario(name, c, s)?);
        }
    }
    let default_sim = cpggym_env::robot::SimConfig::default();
    let (dt, it) = (a.dt.unwrap_or(default_sim.dt), a.iterations.unwrap_or(default_sim.solver_iterations));
    let mut servoed = config(8, Support::Arm, 0.25, &a);
    servoed.sim.weld_uncontrolled = false;
    scenarios.push(scenario("gait-8dof-arm-unwelded", servoed, s)?);

    // Many environments on all cores: one world per thread.
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let envs = threads * 2;
    let t0 = Instant::now();
    let handles: Vec<_> = (0..threads)
        .map(|_| {
            let cfg = config(18, Support::Rods4, 0.25, &a);
            std::thread::spawn(move || -> Result<f64> {
                let mut total = 0.0;
                for _ in 0..2 {
                    total += run_episode(cfg.clone(), s)?.0;
                }
                Ok(total)
            })
        })
        .collect();
    let mut sim_total = 0.0;
    for h in handles {
        sim_total += h.join().map_err(|_| anyhow::anyhow!("benchmark thread panicked"))??;
    }
    let parallel = ParallelReport { threads, envs, aggregate_sim_per_wall: sim_total / t0.elapsed().as_secs_f64() };

    let mut net = Network::new(CpgParams::uncoupled(18, 0.25))?;
    let steps = 200_000;
    let t0 = Instant::now();
    for _ in 0..steps {
        net.step(0.01);
    }
    std::hint::black_box(net.output(0));
    let cpg_steps_per_second = steps as f64 / t0.elapsed().as_secs_f64();

    let mut sweep = Vec::new();
    if a.sweep {
        let secs = 3.0;
        let (reference, _, _) = trajectory(0.001, 8, JointModel::Multibody, Engine::Rapier, secs)?;
        let (mb, imp, r, t) = (JointModel::Multibody, JointModel::Impulse, Engine::Rapier, Engine::Tree);
        let rows = [
            (1.0 / 100.0, 1, mb, r),
            (1.0 / 100.0, 2, mb, r),
            (1.0 / 200.0, 1, mb, r),
            (1.0 / 200.0, 2, mb, r),
            (1.0 / 200.0, 4, mb, r),
            (1.0 / 240.0, 4, mb, r),
            (1.0 / 400.0, 2, mb, r),
            (1.0 / 200.0, 8, imp, r),
            (1.0 / 1000.0, 4, imp, r),
            (1.0 / 2000.0, 4, imp, r),
            (1.0 / 100.0, 1, mb, t),
            (1.0 / 200.0, 1, mb, t),
            (1.0 / 1000.0, 1, mb, t),
        ];
        for (dt, it, joints, engine) in rows {
            let dt = dt as f32;
            let (traj, speed, vs_cmd) = trajectory(dt, it, joints, engine, secs)?;
            let mut e2 = 0.0;
            let mut c = 0usize;
            for (a, b) in traj.iter().zip(&reference) {
                for (x, y) in a.iter().zip(b) {
                    e2 += ((x - y) as f64).powi(2);
                    c += 1;
                }
            }
            let (h, tilt) = stand(dt, it, joints, engine)?;
            sweep.push(Fidelity {
                joints: if engine == Engine::Tree { "tree".into() } else { format!("{joints:?}").to_lowercase() },
                dt,
                iterations: it,
                sim_per_wall: speed,
                tracking_rms_vs_reference: (e2 / c.max(1) as f64).sqrt(),
                tracking_rms_vs_command: vs_cmd,
                stand_height_ratio: h,
                stand_tilt_deg: tilt,
            });
        }
    }

    let sine_anchors = anchors(&a, dt, it, None)?;
    let gait = match &a.gait {
        Some(p) if p.as_os_str() == "none" => None,
        Some(p) => Some(p.clone()),
        None => Some(PathBuf::from(GAIT)),
    };
    let gait_anchors = match gait {
        Some(file) => Some(anchors(&a, dt, it, Some(&GaitMotion::record(&file, dt)?))?),
        None => None,
    };
    let report = Report { machine: machine(), scenarios, parallel, cpg_steps_per_second, sweep, anchors: sine_anchors, gait_anchors };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report);
    }
    Ok(())
}

/// Our engines and the anchors on the `sine` motion, or on `gait`'s goals, round after
/// round.
fn anchors(a: &BenchArgs, dt: f32, iterations: usize, gait: Option<&GaitMotion>) -> Result<Anchors> {
    let engines = [Engine::Rapier, Engine::Tree];
    let mut ours: Vec<(Vec<f64>, bool)> = vec![(Vec::new(), false); engines.len()];
    let mut theirs: BTreeMap<String, (Vec<f64>, serde_json::Value)> = BTreeMap::new();
    let mut notes: Vec<String> = Vec::new();
    let mut script = Script::find(a, dt, gait.map(|g| g.file.clone()));
    let mut seconds = a.seconds;
    for _ in 0..a.rounds {
        for (e, (figures, fell)) in engines.iter().zip(ours.iter_mut()) {
            let s = match gait {
                None => sine(dt, iterations, a.seconds, *e)?,
                Some(g) => g.replay(iterations, a.seconds, *e)?,
            };
            seconds = s.sim_seconds;
            figures.push(s.sim_per_wall);
            *fell |= s.fell;
        }
        let Ok(runner) = &script else { continue };
        match runner.run() {
            Ok(report) => {
                for (name, figure) in report.engines {
                    let entry = theirs.entry(name).or_insert_with(|| (Vec::new(), serde_json::Value::Null));
                    if let Some(x) = figure.get("sim_per_wall").and_then(|x| x.as_f64()) {
                        entry.0.push(x);
                    }
                    entry.1 = figure;
                }
                for m in report.missing {
                    note(&mut notes, m);
                }
            }
            // A script that fails once fails every round: say why once and stop asking.
            Err(e) => script = Err(e),
        }
    }
    if let Err(why) = &script {
        note(&mut notes, why.clone());
    }
    let best = FAIR_MUJOCO
        .iter()
        .filter_map(|name| theirs.get(*name).filter(|(f, _)| f.len() == a.rounds as usize).map(|(f, _)| (*name, f)))
        .max_by(|x, y| Spread::of(x.1.clone()).median.total_cmp(&Spread::of(y.1.clone()).median));
    if best.is_none() {
        note(&mut notes, format!("no ratio: neither {} ran in every round", FAIR_MUJOCO.join(" nor ")));
    }
    let ours = engines
        .iter()
        .zip(ours)
        .map(|(e, (figures, fell))| {
            let (mut ratio, mut ratio_range, mut against) = (None, None, None);
            if let Some((name, anchor)) = best {
                let per_round: Vec<f64> = figures.iter().zip(anchor).map(|(x, y)| x / y).collect();
                let r = Spread::of(per_round);
                ratio = Some(Spread::of(figures.clone()).median / Spread::of(anchor.clone()).median);
                ratio_range = Some([r.min, r.max]);
                against = Some(name.to_string());
            }
            OurFigure { engine: format!("{e:?}").to_lowercase(), sim_per_wall: Spread::of(figures), fell, ratio, ratio_range, against }
        })
        .collect();
    let anchors = theirs.into_iter().map(|(name, (figures, last))| (name, AnchorFigure { sim_per_wall: Spread::of(figures), last })).collect();
    Ok(Anchors {
        scenario: gait.map_or_else(|| format!("sine-18dof-free@{:.0}Hz", 1.0 / dt), |g| g.scenario(dt)),
        dt,
        iterations,
        seconds,
        rounds: a.rounds,
        ours,
        anchors,
        notes,
    })
}

/// Adds a note unless it is already there (the same message from every round).
fn note(notes: &mut Vec<String>, message: String) {
    if !notes.contains(&message) {
        notes.push(message);
    }
}

/// What `bench/compare_engines.py` prints.
#[derive(Debug, serde::Deserialize)]
struct ScriptReport {
    engines: BTreeMap<String, serde_json::Value>,
    missing: Vec<String>,
}

/// How to run the comparison script for one round.
struct Script {
    python: String,
    script: PathBuf,
    urdf: PathBuf,
    seconds: f64,
    dt: f32,
    /// The goals to replay instead of the sine.
    goals: Option<PathBuf>,
}

impl Script {
    /// The interpreter and script, or why there is none to run.
    fn find(a: &BenchArgs, dt: f32, goals: Option<PathBuf>) -> Result<Script, String> {
        let python = a.python.clone().or_else(|| std::env::var("CPGGYM_PYTHON").ok()).unwrap_or_else(|| "python3".into());
        if python == "none" {
            return Err("anchors skipped: --python none".into());
        }
        let script = a.compare_script.clone().unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../bench/compare_engines.py")));
        if !script.exists() {
            return Err(format!("anchors skipped: {} not found", script.display()));
        }
        let urdf = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/bioloid_typea.urdf"));
        Ok(Script { python, script, urdf, seconds: a.seconds, dt, goals })
    }

    /// One round of every anchor the script can run.
    fn run(&self) -> Result<ScriptReport, String> {
        let out = std::process::Command::new(&self.python)
            .arg(&self.script)
            .arg("--urdf")
            .arg(&self.urdf)
            .arg("--seconds")
            .arg(self.seconds.to_string())
            .arg("--dt")
            .arg(self.dt.to_string())
            .args(self.goals.iter().flat_map(|g| [std::ffi::OsStr::new("--goals"), g.as_os_str()]))
            .output()
            .map_err(|e| format!("anchors skipped: could not run {}: {e}", self.python))?;
        if !out.status.success() {
            return Err(format!("anchors skipped: {} failed: {}", self.script.display(), String::from_utf8_lossy(&out.stderr).trim()));
        }
        serde_json::from_slice(&out.stdout).map_err(|e| format!("anchors skipped: {}'s JSON: {e}", self.script.display()))
    }
}

fn print_table(r: &Report) {
    println!("machine: {}", r.machine);
    println!("{:<26} {:>6} {:>4} {:>7} {:>8} {:>4} {:>12}", "scenario", "engine", "dof", "support", "dt", "it", "sim-s/wall-s");
    for s in &r.scenarios {
        println!("{:<26} {:>6} {:>4} {:>7} {:>8.5} {:>4} {:>12.1}", s.name, s.engine, s.dof, s.support, s.dt, s.iterations, s.sim_per_wall);
    }
    for t in r.scenarios.iter().filter(|s| s.engine == "tree") {
        if let Some(ra) = r.scenarios.iter().find(|s| s.engine == "rapier" && s.name == t.name) {
            println!("{}: tree / rapier = {:.2}", t.name, t.sim_per_wall / ra.sim_per_wall);
        }
    }
    println!("parallel: {} envs on {} threads: {:.1} sim-s/wall-s in aggregate", r.parallel.envs, r.parallel.threads, r.parallel.aggregate_sim_per_wall);
    println!("CPG network (18 oscillators): {:.0} steps/s", r.cpg_steps_per_second);
    if !r.sweep.is_empty() {
        println!("{:>10} {:>8} {:>4} {:>12} {:>14} {:>14} {:>8} {:>8}", "joints", "dt", "it", "sim-s/wall-s", "rms vs 1kHz", "rms vs cmd", "stand h", "tilt°");
        for f in &r.sweep {
            println!(
                "{:>10} {:>8.5} {:>4} {:>12.1} {:>14.4} {:>14.4} {:>8.3} {:>8.2}",
                f.joints, f.dt, f.iterations, f.sim_per_wall, f.tracking_rms_vs_reference, f.tracking_rms_vs_command, f.stand_height_ratio, f.stand_tilt_deg
            );
        }
    }
    for an in std::iter::once(&r.anchors).chain(&r.gait_anchors) {
        print_anchors(an);
    }
}

fn print_anchors(an: &Anchors) {
    println!("{} ({:.2} s, {} iteration(s) in ours), {} interleaved rounds: sim-s/wall-s median [min-max]", an.scenario, an.seconds, an.iterations, an.rounds);
    for o in &an.ours {
        let s = &o.sim_per_wall;
        print!("{:<16} {:>8.1} [{:.1}-{:.1}]", o.engine, s.median, s.min, s.max);
        if let (Some(ratio), Some([lo, hi]), Some(against)) = (o.ratio, o.ratio_range, &o.against) {
            print!("  {ratio:.2}x {against} [{lo:.2}-{hi:.2}]");
        }
        println!("{}", if o.fell { "  (fell)" } else { "" });
    }
    for (name, f) in &an.anchors {
        let s = &f.sim_per_wall;
        println!("{:<16} {:>8.1} [{:.1}-{:.1}]", name, s.median, s.min, s.max);
    }
    for n in &an.notes {
        println!("note: {n}");
    }
}
