//! The environment core: `reset` and `step` over a CPG-driven robot, in gait or cpg mode.
//!
//! Data flow of one physics substep: the CPG integrates at its own dt, its outputs map
//! to joint goals (`neutral + gain·o + offset`, clamped to the limits), the goals go
//! through the servo model, and rapier steps. Observation, reward and info are built
//! once per control period (cpg mode) or once per episode (gait mode).

pub mod config;
pub mod fitness;
pub mod observation;
pub mod randomise;

pub use config::{EnvConfig, Mode, EIGHT_DOF, PRESETS};
pub use randomise::{EpisodeWorld, Randomisation};
pub use fitness::{EpisodeSummary, Fitness, GaitWeights};
pub use observation::ObservationLayout;

use crate::cpg::{CpgParams, GenomeLayout, Network};
use crate::error::ConfigError;
use crate::robot::{Robot, RobotError, RobotModel, SimRobot, Support};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::sync::Arc;

/// Reach of a cpg-mode amplitude action: u0 = base · (1 + 0.9·a).
pub const AMPLITUDE_RANGE: f64 = 0.9;
/// Reach of a cpg-mode frequency action in octaves: τ = base / 2^(f).
pub const FREQUENCY_OCTAVES: f64 = 1.0;
/// Reach of a cpg-mode offset action (rad): offset = base + 0.4·o.
pub const OFFSET_RANGE: f64 = 0.4;

/// The randomised worlds' random stream for a reset seed: the seed's own ChaCha8, on
/// a stream of its own so that it never repeats the reset noise's numbers.
fn world_stream(seed: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    rng
}

/// Errors of the environment API. None of them leaves the environment unusable.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// Invalid configuration.
    #[error("invalid config: {0}")]
    Config(#[from] ConfigError),
    /// `step` before the first `reset`.
    #[error("step before reset: call reset first")]
    NotReset,
    /// `step` after the episode ended.
    #[error("the episode is over (terminated or truncated): call reset")]
    EpisodeOver,
    /// The action has the wrong length or non-finite values.
    #[error("bad action: {0}")]
    BadAction(String),
    /// The robot backend failed to build.
    #[error(transparent)]
    Robot(#[from] RobotError),
}

/// A box space: shape `[len]`, float32 bounds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BoxSpace {
    /// Lower bounds.
    pub low: Vec<f32>,
    /// Upper bounds.
    pub high: Vec<f32>,
}

impl BoxSpace {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.low.len()
    }
    /// Whether the space has no element.
    pub fn is_empty(&self) -> bool {
        self.low.is_empty()
    }
}

/// Extra information of a step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Info {
    /// Simulated time since reset (s).
    pub time: f64,
    /// Physics substeps since reset.
    pub sim_steps: u64,
    /// The episode so far.
    pub summary: EpisodeSummary,
    /// Name of the configured fitness function.
    pub fitness_name: &'static str,
    /// The episode's fitness under the configured function, set when the episode ends.
    pub fitness: Option<f64>,
    /// Whether the robot fell.
    pub fell: bool,
    /// What went wrong, if the episode ended on an error (e.g. a physics blow-up).
    pub error: Option<String>,
    /// Quantities this backend cannot measure (the real robot has no torso pose or foot
    /// contact sensor): listed here, left at placeholder values, never invented.
    pub unavailable: Vec<&'static str>,
}

/// What the real robot cannot measure, so cannot report or reward.
pub const UNMEASURED: [&str; 5] = ["torso_pose", "torso_velocity", "foot_contacts", "fitness", "reward"];

/// The result of a step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    /// Observation after the step.
    pub obs: Vec<f32>,
    /// Reward: the fitness in gait mode; in cpg mode what the fitness grew by in the
    /// control period (an episode's rewards add up to its fitness).
    pub reward: f64,
    /// The episode ended in a terminal state (fall, error, or gait mode's one step).
    pub terminated: bool,
    /// The episode hit its time limit.
    pub truncated: bool,
    /// Details.
    pub info: Info,
}

/// What an episode drives: a simulation built for it, or hardware that outlives it.
enum Driven {
    Sim(Box<SimRobot>),
    Hardware(Box<dyn Robot>),
}

impl std::ops::Deref for Driven {
    type Target = dyn Robot;
    fn deref(&self) -> &(dyn Robot + 'static) {
        match self {
            Driven::Sim(s) => s.as_ref(),
            Driven::Hardware(h) => h.as_ref(),
        }
    }
}

impl std::ops::DerefMut for Driven {
    fn deref_mut(&mut self) -> &mut (dyn Robot + 'static) {
        match self {
            Driven::Sim(s) => s.as_mut(),
            Driven::Hardware(h) => h.as_mut(),
        }
    }
}

struct Episode {
    robot: Driven,
    network: Network,
    summary: EpisodeSummary,
    start_x: f64,
    start_y: f64,
    done: bool,
    error: Option<String>,
    sim_steps: u64,
    cpg_steps: u64,
    /// The fitness paid out in cpg-mode rewards so far: each reward is the configured
    /// fitness's growth since, so an episode's rewards add up to its fitness.
    credited: f64,
    q: Vec<f32>,
    qd: Vec<f32>,
    tau: Vec<f32>,
    /// Joint goals, reused every substep (the hot path allocates nothing).
    targets: Vec<f32>,
}

/// A Bioloid CPG environment.
pub struct Env {
    cfg: EnvConfig,
    model: Arc<RobotModel>,
    controlled: Vec<usize>,
    neutral: Vec<f32>,
    neutral_all: Vec<f32>,
    /// `neutral_all` as this episode holds it (see [`Env::held_pose`]).
    held_all: Vec<f32>,
    layout: GenomeLayout,
    base: CpgParams,
    obs_layout: ObservationLayout,
    rng: ChaCha8Rng,
    /// The randomised worlds' stream: seeded with `rng`, apart from it (see
    /// [`randomise`]).
    world_rng: ChaCha8Rng,
    /// The world of the current (or next) episode.
    world: EpisodeWorld,
    episode: Option<Episode>,
    sim_per_control: usize,
    /// A hardware robot between episodes (during one it lives in the episode).
    hardware: Option<Box<dyn Robot>>,
}

impl Env {
    /// An environment over the bundled Bioloid model.
    pub fn new(cfg: EnvConfig) -> Result<Self, EnvError> {
        let model = RobotModel::bioloid().map_err(|e| ConfigError::new("model", e.to_string()))?;
        Self::with_model(cfg, Arc::new(model))
    }

    /// An environment over a given robot model.
    pub fn with_model(cfg: EnvConfig, model: Arc<RobotModel>) -> Result<Self, EnvError> {
        cfg.validate()?;
        let controlled: Vec<usize> = if cfg.dof == 18 {
            (0..model.joints.len()).collect()
        } else {
            EIGHT_DOF
                .iter()
                .map(|n| model.joint_index(n).ok_or_else(|| EnvError::Config(ConfigError::new("dof", format!("the model lacks joint {n}")))))
                .collect::<Result<_, _>>()?
        };
        let neutral_all: Vec<f32> = model.joints.iter().map(|j| j.pose(cfg.neutral_pose)).collect();
        let neutral: Vec<f32> = controlled.iter().map(|&k| neutral_all[k]).collect();
        let n = controlled.len();
        let mut layout = GenomeLayout::new(cfg.genome, n, cfg.gain, cfg.input_model, cfg.tonic);
        layout.ranges = cfg.genome_ranges;
        layout.base.input_limit = cfg.cpg_input_limit;
        let base = if cfg.base_genome.is_empty() {
            layout.base.clone()
        } else {
            layout.decode(&cfg.base_genome).map_err(|e| ConfigError::new("base_genome", e.to_string()))?
        };
        let joints: Vec<(String, f32, f32)> =
            controlled.iter().map(|&k| (model.joints[k].name.clone(), model.joints[k].lower, model.joints[k].upper)).collect();
        let obs_layout = ObservationLayout::new(&joints);
        let sim_dt = cfg.sim.dt as f64;
        let sim_per_control = config::ratio(1.0 / cfg.control_hz, sim_dt).unwrap_or(1);
        let world = EpisodeWorld::of(&cfg.sim);
        Ok(Self {
            cfg,
            model,
            controlled,
            neutral,
            held_all: neutral_all.clone(),
            neutral_all,
            layout,
            base,
            obs_layout,
            rng: ChaCha8Rng::seed_from_u64(0),
            world_rng: world_stream(0),
            world,
            episode: None,
            sim_per_control,
            hardware: None,
        })
    }

    /// An environment that drives a hardware robot (driven joints as `cfg.dof` says)
    /// instead of a simulation. Every reset brings it back to the neutral pose.
    pub fn with_hardware(mut cfg: EnvConfig, model: Arc<RobotModel>, robot: Box<dyn Robot>) -> Result<Self, EnvError> {
        // The control loop's period is the substep: episode lengths and control periods
        // are counted in it.
        cfg.sim.dt = robot.dt() as f32;
        let mut env = Self::with_model(cfg, model)?;
        if robot.num_joints() != env.controlled.len() {
            return Err(EnvError::Config(ConfigError::new("dof", format!("the robot drives {} joints, dof {} needs {}", robot.num_joints(), env.cfg.dof, env.controlled.len()))));
        }
        env.hardware = Some(robot);
        Ok(env)
    }

    /// Whether this env drives a hardware robot.
    pub fn is_hardware(&self) -> bool {
        self.hardware.is_some() || self.episode.as_ref().is_some_and(|e| matches!(e.robot, Driven::Hardware(_)))
    }

    /// Indices (in model order) of the driven joints.
    pub fn controlled(&self) -> &[usize] {
        &self.controlled
    }

    /// Neutral angles of all the model's joints.
    pub fn neutral_pose(&self) -> &[f32] {
        &self.neutral_all
    }

    /// Every model joint's hold angle in the current episode: the neutral pose, except
    /// that with `reset_noise` the joints the env does not drive are held where the noise
    /// put them at the reset (before the first reset, the neutral pose).
    pub fn held_pose(&self) -> &[f32] {
        &self.held_all
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// Names of the driven joints, in action and observation order.
    pub fn joint_names(&self) -> Vec<String> {
        self.controlled.iter().map(|&k| self.model.joints[k].name.clone()).collect()
    }

    /// The genome layout (gait-mode actions).
    pub fn genome_layout(&self) -> &GenomeLayout {
        &self.layout
    }

    /// The observation layout.
    pub fn observation_layout(&self) -> &ObservationLayout {
        &self.obs_layout
    }

    /// The observation space.
    pub fn observation_space(&self) -> BoxSpace {
        BoxSpace { low: self.obs_layout.low.clone(), high: self.obs_layout.high.clone() }
    }

    /// The action space: the genome in gait mode, `3n` modulations in cpg mode, all
    /// in [−1, 1].
    pub fn action_space(&self) -> BoxSpace {
        let n = match self.cfg.mode {
            Mode::Gait => self.layout.len(),
            Mode::Cpg => 3 * self.controlled.len(),
        };
        BoxSpace { low: vec![-1.0; n], high: vec![1.0; n] }
    }

    /// Names of the action elements.
    pub fn action_names(&self) -> Vec<String> {
        match self.cfg.mode {
            Mode::Gait => self.layout.names(),
            Mode::Cpg => {
                let mut v = Vec::new();
                for name in self.joint_names() {
                    for what in ["amplitude", "frequency", "offset"] {
                        v.push(format!("{what}.{name}"));
                    }
                }
                v
            }
        }
    }

    /// Time of one `step` (s): the episode in gait mode, the control period in cpg mode.
    pub fn step_seconds(&self) -> f64 {
        match self.cfg.mode {
            Mode::Gait => self.cfg.episode_seconds,
            Mode::Cpg => self.sim_per_control as f64 * self.cfg.sim.dt as f64,
        }
    }

    /// Starts an episode. `seed` reseeds the env's RNG (Gymnasium semantics: `None`
    /// continues the current stream). Returns the first observation.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
            self.world_rng = world_stream(s);
        }
        let mut sim_cfg = self.cfg.sim.clone();
        self.world = self.cfg.randomise.sample(&sim_cfg, &mut self.world_rng);
        self.world.apply(&mut sim_cfg);
        let mut neutral_all = self.neutral_all.clone();
        if self.cfg.reset_noise > 0.0 {
            let noise = Normal::new(0.0, self.cfg.reset_noise).map_err(|e| ConfigError::new("reset_noise", e.to_string()))?;
            let mut start: Vec<f32> = self.model.joints.iter().map(|j| j.pose(sim_cfg.start_pose)).collect();
            for (k, q) in start.iter_mut().enumerate() {
                *q = self.model.joints[k].clamp(*q + noise.sample(&mut self.rng) as f32);
            }
            // Held joints start (and stay) where the noise put them too.
            for (k, q) in neutral_all.iter_mut().enumerate() {
                if !self.controlled.contains(&k) {
                    *q = start[k];
                }
            }
            sim_cfg.start_angles = Some(start);
        }
        self.held_all.clone_from(&neutral_all);
        if let Some(Episode { robot: Driven::Hardware(hw), .. }) = self.episode.take() {
            self.hardware = Some(hw);
        }
        let robot = match self.hardware.take() {
            Some(mut hw) => match hw.restart(&self.neutral) {
                Ok(()) => Driven::Hardware(hw),
                Err(e) => {
                    // Kept, so that close() (or drop) still switches its torque off.
                    self.hardware = Some(hw);
                    return Err(e.into());
                }
            },
            None => Driven::Sim(Box::new(SimRobot::new(self.model.clone(), sim_cfg, &self.controlled, &neutral_all)?)),
        };
        let network = Network::new(self.base.clone())?;
        let torso = robot.torso();
        let n = self.controlled.len();
        let summary = EpisodeSummary {
            min_height: torso.position.z as f64,
            start_height: robot.start_height() as f64,
            ..Default::default()
        };
        self.episode = Some(Episode {
            start_x: torso.position.x as f64,
            start_y: torso.position.y as f64,
            robot,
            network,
            summary,
            done: false,
            error: None,
            sim_steps: 0,
            cpg_steps: 0,
            credited: 0.0,
            q: vec![0.0; n],
            qd: vec![0.0; n],
            tau: vec![0.0; n],
            targets: vec![0.0; n],
        });
        Ok(self.observe())
    }

    fn observe(&mut self) -> Vec<f32> {
        let Some(ep) = self.episode.as_mut() else { return vec![0.0; self.obs_layout.len()] };
        ep.robot.joint_state(&mut ep.q, &mut ep.qd);
        let t = ep.robot.torso();
        let inv = t.rotation.inverse();
        let g = t.gravity_in_body();
        let w = inv * t.angvel;
        let v = inv * t.linvel;
        let c = ep.robot.foot_contacts();
        let mut obs = Vec::with_capacity(self.obs_layout.len());
        obs.extend_from_slice(&ep.q);
        obs.extend_from_slice(&ep.qd);
        obs.extend_from_slice(&[g.x, g.y, g.z, w.x, w.y, w.z, v.x, v.y, v.z, t.position.z]);
        obs.extend_from_slice(&[c[0] as u8 as f32, c[1] as u8 as f32]);
        for s in ep.network.states() {
            obs.extend_from_slice(&[s.u1 as f32, s.u2 as f32, s.v1 as f32, s.v2 as f32]);
        }
        self.obs_layout.clip(&mut obs);
        obs
    }

    /// One physics substep with the CPG ahead of it. Returns false when the episode ends.
    fn substep(&mut self) -> bool {
        let Some(ep) = self.episode.as_mut() else { return false };
        // The CPG runs on its own clock: it catches up to the end of this substep, and
        // its output is held between its steps (any ratio of the two time steps works).
        let until = (ep.sim_steps + 1) as f64 * self.cfg.sim.dt as f64;
        let cpg_steps = ((until + 1e-9) / self.cfg.cpg_dt).floor() as u64;
        while ep.cpg_steps < cpg_steps {
            ep.network.step(self.cfg.cpg_dt);
            ep.cpg_steps += 1;
        }
        if !ep.network.is_finite() {
            ep.error = Some(format!("CPG state became non-finite at t = {:.3} s", ep.robot.time()));
            ep.done = true;
            return false;
        }
        for ((t, d), &n) in ep.targets.iter_mut().zip(ep.network.joint_offsets()).zip(&self.neutral) {
            *t = n + d as f32;
        }
        if let Err(e) = ep.robot.set_targets(&ep.targets) {
            ep.error = Some(e.to_string());
            ep.done = true;
            return false;
        }
        if let Err(e) = ep.robot.step() {
            ep.error = Some(e.to_string());
            ep.done = true;
            return false;
        }
        ep.sim_steps += 1;
        let dt = ep.robot.dt();
        let t = ep.robot.torso();
        ep.robot.joint_state(&mut ep.q, &mut ep.qd);
        if !ep.robot.measures_torso() {
            let s = &mut ep.summary;
            s.duration = ep.robot.time();
            ep.robot.torques(&mut ep.tau);
            s.energy += ep.tau.iter().zip(&ep.qd).map(|(t, w)| (t * w).abs() as f64).sum::<f64>() * dt;
            return ep.q.iter().chain(&ep.qd).all(|x| x.is_finite());
        }
        let finite = t.position.is_finite() && t.rotation.is_finite() && t.linvel.is_finite() && t.angvel.is_finite()
            && ep.q.iter().chain(&ep.qd).all(|x| x.is_finite());
        if !finite {
            // Caught before it reaches the summary, the reward or the fitness.
            ep.error = Some(RobotError::PhysicsBlowUp { time: ep.robot.time() }.to_string());
            ep.done = true;
            return false;
        }
        let s = &mut ep.summary;
        s.duration = ep.robot.time();
        let x = t.position.x as f64 - ep.start_x;
        s.final_forward = x;
        s.final_lateral = t.position.y as f64 - ep.start_y;
        s.max_forward = s.max_forward.max(x);
        s.min_height = s.min_height.min(t.position.z as f64);
        let tilt = t.tilt() as f64;
        s.tilt_integral += tilt * dt;
        let c = ep.robot.foot_contacts();
        s.contact_right += if c[0] { dt } else { 0.0 };
        s.contact_left += if c[1] { dt } else { 0.0 };
        ep.robot.torques(&mut ep.tau);
        s.energy += ep.tau.iter().zip(&ep.qd).map(|(t, w)| (t * w).abs() as f64).sum::<f64>() * dt;
        let fell = (t.position.z as f64) < self.cfg.fall_height_fraction * s.start_height
            || tilt > self.cfg.fall_tilt_deg.to_radians();
        if fell && self.cfg.sim.support != Support::Fixed {
            s.fell = true;
            return false;
        }
        true
    }

    fn info(&self, finished: bool) -> Info {
        let ep = self.episode.as_ref();
        let summary = ep.map(|e| e.summary.clone()).unwrap_or_default();
        let errored = ep.is_some_and(|e| e.error.is_some());
        // An episode cut short by a blow-up or a diverging CPG scores at most 0: an
        // optimiser must not find its best gaits in numerical failure.
        let measured = ep.is_none_or(|e| e.robot.measures_torso());
        let fitness = (finished && measured).then(|| {
            let f = self.cfg.fitness.evaluate(&summary, &self.cfg.gait_weights);
            if errored { f.min(0.0) } else { f }
        });
        Info {
            time: summary.duration,
            sim_steps: ep.map_or(0, |e| e.sim_steps),
            fell: summary.fell,
            fitness_name: self.cfg.fitness.name(),
            fitness,
            error: ep.and_then(|e| e.error.clone()),
            unavailable: if measured { Vec::new() } else { UNMEASURED.to_vec() },
            summary,
        }
    }

    fn check_action(&self, action: &[f32]) -> Result<(), EnvError> {
        let want = self.action_space().len();
        if action.len() != want {
            return Err(EnvError::BadAction(format!("expected {want} values, got {}", action.len())));
        }
        if let Some(i) = action.iter().position(|a| !a.is_finite()) {
            return Err(EnvError::BadAction(format!("element {i} is not finite ({})", action[i])));
        }
        match &self.episode {
            None => Err(EnvError::NotReset),
            Some(ep) if ep.done => Err(EnvError::EpisodeOver),
            Some(_) => Ok(()),
        }
    }

    /// One step: the whole episode (gait mode) or one control period (cpg mode).
    pub fn step(&mut self, action: &[f32]) -> Result<StepResult, EnvError> {
        self.check_action(action)?;
        match self.cfg.mode {
            Mode::Gait => self.step_gait(action),
            Mode::Cpg => self.step_cpg(action),
        }
    }

    /// Runs a whole episode with the network decoded from `genome`.
    fn step_gait(&mut self, action: &[f32]) -> Result<StepResult, EnvError> {
        let genes: Vec<f64> = action.iter().map(|&a| a as f64).collect();
        let params = self.layout.decode(&genes).map_err(|e| EnvError::BadAction(e.to_string()))?;
        if let Some(ep) = self.episode.as_mut() {
            *ep.network.params_mut() = params;
        }
        let steps = self.episode_sim_steps();
        let mut k = 0;
        while k < steps {
            let alive = self.substep();
            k += 1;
            if !alive && (self.cfg.stop_on_fall || self.errored()) {
                break;
            }
        }
        let info = self.info(true);
        if let Some(ep) = self.episode.as_mut() {
            ep.done = true;
        }
        let obs = self.observe();
        Ok(StepResult { obs, reward: info.fitness.unwrap_or(0.0), terminated: true, truncated: false, info })
    }

    /// Physics steps in a whole episode. Counting steps, not summing times, keeps the
    /// episode length exact whatever the rounding of dt.
    fn episode_sim_steps(&self) -> u64 {
        (self.cfg.episode_seconds / self.cfg.sim.dt as f64).round() as u64
    }

    fn errored(&self) -> bool {
        self.episode.as_ref().is_some_and(|e| e.error.is_some())
    }

    /// Applies a modulation and runs one control period.
    fn step_cpg(&mut self, action: &[f32]) -> Result<StepResult, EnvError> {
        let base = &self.base;
        if let Some(ep) = self.episode.as_mut() {
            let p = ep.network.params_mut();
            for i in 0..self.controlled.len() {
                let a = action[3 * i].clamp(-1.0, 1.0) as f64;
                let f = action[3 * i + 1].clamp(-1.0, 1.0) as f64;
                let o = action[3 * i + 2].clamp(-1.0, 1.0) as f64;
                p.tonic[i].level = base.tonic[i].level * (1.0 + AMPLITUDE_RANGE * a);
                let scale = 2f64.powf(f * FREQUENCY_OCTAVES);
                p.oscillators[i].tau_u = base.oscillators[i].tau_u / scale;
                p.oscillators[i].tau_v = base.oscillators[i].tau_v / scale;
                p.offset[i] = base.offset[i] + OFFSET_RANGE * o;
            }
        }
        let mut alive = true;
        for _ in 0..self.sim_per_control {
            alive = self.substep();
            if !alive {
                break;
            }
        }
        let time_up = self.episode.as_ref().is_some_and(|e| e.sim_steps >= self.episode_sim_steps());
        let terminated = !alive;
        let truncated = alive && time_up;
        let finished = terminated || truncated;
        let info = self.info(finished);
        // The reward is what the configured fitness (the one that scores the episode)
        // grew by in this period: the episode's rewards then add up to its fitness, for
        // every fitness function, so a learner maximises what it is scored on. At the
        // end the scored fitness itself closes the sum (it caps a blown-up episode at 0).
        let scored = info.fitness.unwrap_or_else(|| self.cfg.fitness.evaluate(&info.summary, &self.cfg.gait_weights));
        let mut reward = 0.0;
        if let Some(ep) = self.episode.as_mut() {
            reward = scored - ep.credited;
            ep.credited = scored;
            ep.done = finished;
        }
        if !info.unavailable.is_empty() {
            reward = 0.0;
        }
        let obs = self.observe();
        Ok(StepResult { obs, reward, terminated, truncated, info })
    }

    /// The physical parameters of the current episode (after `reset`; before it, the
    /// configured ones): what `[randomise]` drew, the rest as configured.
    pub fn world(&self) -> &EpisodeWorld {
        &self.world
    }

    /// The simulated robot of the current episode, for inspection and replay tools.
    pub fn robot(&self) -> Option<&SimRobot> {
        match self.episode.as_ref().map(|e| &e.robot) {
            Some(Driven::Sim(s)) => Some(s),
            _ => None,
        }
    }

    /// Mutable access to the simulated robot (e.g. to push it).
    pub fn robot_mut(&mut self) -> Option<&mut SimRobot> {
        match self.episode.as_mut().map(|e| &mut e.robot) {
            Some(Driven::Sim(s)) => Some(s),
            _ => None,
        }
    }

    /// The robot of the current episode, whatever the backend.
    pub fn backend(&self) -> Option<&dyn Robot> {
        self.episode.as_ref().map(|e| &*e.robot)
    }

    /// The CPG network of the current episode.
    pub fn network(&self) -> Option<&Network> {
        self.episode.as_ref().map(|e| &e.network)
    }

    /// Ends the episode and frees the world (a hardware robot is released: torque
    /// off). `step` afterwards needs a new `reset`.
    pub fn close(&mut self) {
        self.episode = None;
        self.hardware = None;
    }
}
