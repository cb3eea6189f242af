//! The real Bioloid on a Dynamixel bus, as a [`Robot`] backend.
//!
//! Safety first: goals are clamped to the joints' safe limits, the servos run under a
//! moving-speed and a torque limit, every start ramps slowly from the present pose, an
//! overload or overheating bit stops the motion, and torque is switched off whenever
//! the backend is dropped (exit, error, Ctrl-C handled by the caller, client gone).

use super::bus::{ftdi_latency_ms, latency_warning, Bus, BusConfig, BusError};
use super::control_table as ct;
use crate::error::ConfigError;
use crate::robot::{Robot, RobotError, RobotModel, TorsoState};
use rapier3d::math::{Rotation, Vector};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Settings of the hardware backend. Every field has a documented default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DxlConfig {
    /// Serial port (`/dev/ttyUSB0`). Default empty: must be given.
    pub port: String,
    /// Bus settings.
    pub bus: BusConfig,
    /// Control rate (Hz): one SYNC_WRITE of goals and one READ per driven servo each
    /// period. Default 40: 18 reads at 1 Mbps and the default 0.5 ms return delay take
    /// about 13 ms, and 40 Hz divides the environment's default 20 Hz control rate.
    pub control_hz: f64,
    /// Moving Speed limit of every servo (rad/s). Default 3.0 (about half the no-load
    /// speed).
    pub max_speed: f64,
    /// Torque limit as a fraction of stall torque. Default 0.5.
    pub torque_limit: f64,
    /// Duration of the ramp from the present pose to the first goals (s). Default 2.
    pub soft_start_s: f64,
    /// Keep real time: sleep out each control period. Default true.
    pub realtime: bool,
}

impl Default for DxlConfig {
    fn default() -> Self {
        Self { port: String::new(), bus: BusConfig::default(), control_hz: 40.0, max_speed: 3.0, torque_limit: 0.5, soft_start_s: 2.0, realtime: true }
    }
}

impl DxlConfig {
    /// Reads a TOML file of these settings; errors name the file and the key.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ConfigError> {
        let source = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::document(format!("reading {source}: {e}")))?;
        let cfg: Self = toml::from_str(&text).map_err(|e| ConfigError::from(e).from_source(&source))?;
        cfg.validate().map_err(|e| e.from_source(&source))?;
        Ok(cfg)
    }

    /// Checks ranges; errors name the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.control_hz.is_finite() && self.control_hz > 0.0 && self.control_hz <= 500.0) {
            return Err(ConfigError::new("control_hz", format!("must be in (0, 500], got {}", self.control_hz)));
        }
        if !(self.max_speed > 0.0 && self.max_speed <= 12.0) {
            return Err(ConfigError::new("max_speed", format!("must be in (0, 12] rad/s, got {}", self.max_speed)));
        }
        if !(self.torque_limit > 0.0 && self.torque_limit <= 1.0) {
            return Err(ConfigError::new("torque_limit", format!("must be in (0, 1], got {}", self.torque_limit)));
        }
        if !(self.soft_start_s >= 0.0 && self.soft_start_s <= 30.0) {
            return Err(ConfigError::new("soft_start_s", format!("must be in [0, 30], got {}", self.soft_start_s)));
        }
        if self.bus.timeout_ms == 0 || self.bus.timeout_ms > 1000 {
            return Err(ConfigError::new("bus.timeout_ms", format!("must be in 1..=1000, got {}", self.bus.timeout_ms)));
        }
        Ok(())
    }
}

/// Joint angle (rad, model convention) to goal ticks through the calibration table:
/// `tick = 512 + sign·(θ + offset)/0.005117`, clamped to the servo's range.
pub fn angle_to_tick(angle: f32, sign: i8, offset: f32) -> u16 {
    let t = ct::CENTER_TICK as f64 + sign as f64 * (angle as f64 + offset as f64) / ct::RAD_PER_TICK;
    t.round().clamp(0.0, ct::MAX_TICK as f64) as u16
}

/// Ticks back to the joint angle (rad).
pub fn tick_to_angle(tick: u16, sign: i8, offset: f32) -> f32 {
    (sign as f64 * (tick as f64 - ct::CENTER_TICK as f64) * ct::RAD_PER_TICK - offset as f64) as f32
}

/// What `connect` found at start-up.
#[derive(Debug, Clone)]
pub struct StartupReport {
    /// FTDI latency timer (ms), where readable.
    pub latency_ms: Option<u32>,
    /// Warnings to show the user.
    pub warnings: Vec<String>,
}

/// The real robot.
pub struct DxlRobot {
    bus: Bus,
    model: Arc<RobotModel>,
    controlled: Vec<usize>,
    cfg: DxlConfig,
    /// Goals of all joints (rad), driven ones from `set_targets`.
    goals: Vec<f32>,
    /// Where the ramp starts (rad, all joints) and when (s), until it ends.
    ramp: Option<(Vec<f32>, f64)>,
    q: Vec<f32>,
    qd: Vec<f32>,
    load: Vec<f32>,
    commanded: Vec<f32>,
    time: f64,
    next_tick: Option<Instant>,
    torque_on: bool,
    report: StartupReport,
    release: Option<Arc<std::sync::atomic::AtomicBool>>,
}

fn hw(e: BusError) -> RobotError {
    RobotError::Hardware(e.to_string())
}

impl DxlRobot {
    /// Connects: pings every servo of the model (all must answer), sets speed and torque
    /// limits, reads the present pose and switches torque on. The first goals are reached
    /// by a ramp from that pose.
    pub fn connect(bus: Bus, model: Arc<RobotModel>, controlled: &[usize], neutral_all: &[f32], cfg: DxlConfig) -> Result<Self, RobotError> {
        cfg.validate().map_err(RobotError::Config)?;
        let mut warnings = Vec::new();
        let latency_ms = ftdi_latency_ms(bus.port());
        warnings.extend(latency_warning(bus.port(), latency_ms));
        for j in &model.joints {
            for (what, a) in [("lower", j.lower), ("upper", j.upper)] {
                let t = ct::CENTER_TICK as f64 + j.sign as f64 * (a as f64 + j.offset as f64) / ct::RAD_PER_TICK;
                if !(0.0..=ct::MAX_TICK as f64).contains(&t.round()) {
                    let reach = tick_to_angle(angle_to_tick(a, j.sign, j.offset), j.sign, j.offset);
                    warnings.push(format!(
                        "{} (servo {}): its {what} limit {a:.3} rad maps to tick {t:.0}, outside 0-1023; it stops at {reach:.3} rad (check the calibration in models/bioloid_joints.toml)",
                        j.name, j.servo_id
                    ));
                }
            }
        }
        let mut r = Self {
            bus,
            controlled: controlled.to_vec(),
            goals: neutral_all.to_vec(),
            ramp: None,
            q: vec![0.0; controlled.len()],
            qd: vec![0.0; controlled.len()],
            load: vec![0.0; controlled.len()],
            commanded: vec![0.0; controlled.len()],
            time: 0.0,
            next_tick: None,
            torque_on: false,
            report: StartupReport { latency_ms, warnings },
            release: None,
            cfg,
            model,
        };
        let mut missing = Vec::new();
        for j in &r.model.joints {
            match r.bus.ping(j.servo_id) {
                Ok(_) => {}
                Err(BusError::Timeout { .. }) => missing.push(j.servo_id),
                Err(e) => return Err(hw(e)),
            }
        }
        if !missing.is_empty() {
            return Err(RobotError::Hardware(format!(
                "servos missing on {}: {} (of {}): check cabling, power and IDs (`cpggym-server dxl scan --port {}`)",
                r.bus.port(),
                missing.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(", "),
                r.model.joints.len(),
                r.bus.port()
            )));
        }
        let ids: Vec<u8> = r.model.joints.iter().map(|j| j.servo_id).collect();
        let torque = (r.cfg.torque_limit * 1023.0).round() as u16;
        let speed = ct::rad_s_to_speed(r.cfg.max_speed);
        r.bus.sync_write(ct::TORQUE_LIMIT, &ids.iter().map(|&i| (i, torque)).collect::<Vec<_>>()).map_err(hw)?;
        r.bus.sync_write(ct::MOVING_SPEED, &ids.iter().map(|&i| (i, speed)).collect::<Vec<_>>()).map_err(hw)?;
        // Goal = present before torque comes on, so nothing jumps.
        let present = r.read_all_positions()?;
        let goals: Vec<(u8, u16)> = r.model.joints.iter().zip(&present).map(|(j, &a)| (j.servo_id, angle_to_tick(a, j.sign, j.offset))).collect();
        r.bus.sync_write(ct::GOAL_POSITION, &goals).map_err(hw)?;
        r.bus.sync_write(ct::TORQUE_ENABLE, &ids.iter().map(|&i| (i, 1)).collect::<Vec<_>>()).map_err(hw)?;
        r.torque_on = true;
        r.ramp = Some((present, 0.0));
        Ok(r)
    }

    /// Clears `flag` when this robot is dropped (after torque is off): how a server
    /// knows the robot is free for the next client.
    pub fn release_on_drop(&mut self, flag: Arc<std::sync::atomic::AtomicBool>) {
        self.release = Some(flag);
    }

    /// Start-up findings (latency timer, warnings).
    pub fn startup(&self) -> &StartupReport {
        &self.report
    }

    /// Whether torque is on.
    pub fn torque_on(&self) -> bool {
        self.torque_on
    }

    fn read_all_positions(&mut self) -> Result<Vec<f32>, RobotError> {
        let mut out = Vec::with_capacity(self.model.joints.len());
        for k in 0..self.model.joints.len() {
            let j = &self.model.joints[k];
            let (id, sign, offset) = (j.servo_id, j.sign, j.offset);
            let (tick, err) = self.bus.read_reg(id, ct::PRESENT_POSITION).map_err(hw)?;
            if err.is_protective() {
                self.stop();
                return Err(RobotError::Hardware(format!("servo {id} reports {err}: motion stopped, torque off")));
            }
            out.push(tick_to_angle(tick, sign, offset));
        }
        Ok(out)
    }

    /// Switches torque off on every servo (broadcast, then each by SYNC_WRITE). Safe to
    /// call more than once.
    pub fn stop(&mut self) {
        let ids: Vec<(u8, u16)> = self.model.joints.iter().map(|j| (j.servo_id, 0)).collect();
        let _ = self.bus.write(super::protocol::BROADCAST_ID, ct::TORQUE_ENABLE.addr, &[0]);
        let _ = self.bus.sync_write(ct::TORQUE_ENABLE, &ids);
        self.torque_on = false;
    }

    fn fail(&mut self, e: RobotError) -> RobotError {
        self.stop();
        e
    }
}

impl Drop for DxlRobot {
    fn drop(&mut self) {
        self.stop();
        if let Some(f) = &self.release {
            f.store(false, std::sync::atomic::Ordering::SeqCst);
        }
    }
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

impl Robot for DxlRobot {
    fn num_joints(&self) -> usize {
        self.controlled.len()
    }

    fn set_targets(&mut self, targets: &[f32]) -> Result<(), RobotError> {
        if targets.len() != self.controlled.len() {
            return Err(RobotError::config("targets", format!("{} targets for {} joints", targets.len(), self.controlled.len())));
        }
        if let Some(i) = targets.iter().position(|t| !t.is_finite()) {
            return Err(RobotError::config("targets", format!("target {i} is not finite")));
        }
        for (&k, &t) in self.controlled.iter().zip(targets) {
            self.goals[k] = self.model.joints[k].clamp(t);
        }
        Ok(())
    }

    fn step(&mut self) -> Result<(), RobotError> {
        if !self.torque_on {
            return Err(RobotError::Hardware("torque is off (the robot was stopped): reconnect".into()));
        }
        let dt = self.dt();
        let mut goals = self.goals.clone();
        if let Some((from, t0)) = &self.ramp {
            let s = if self.cfg.soft_start_s > 0.0 { smoothstep((self.time - t0) / self.cfg.soft_start_s) } else { 1.0 };
            for (g, f) in goals.iter_mut().zip(from) {
                *g = f + (*g - f) * s as f32;
            }
            if s >= 1.0 {
                self.ramp = None;
            }
        }
        // Targets are clamped to the safe limits already. The ramp is not: a joint found
        // outside its limits at start-up is led back slowly from where it is, not
        // snapped to the limit.
        let ticks: Vec<(u8, u16)> = self.model.joints.iter().zip(&goals).map(|(j, &g)| (j.servo_id, angle_to_tick(g, j.sign, j.offset))).collect();
        if let Err(e) = self.bus.sync_write(ct::GOAL_POSITION, &ticks) {
            return Err(self.fail(hw(e)));
        }
        for (i, &k) in self.controlled.clone().iter().enumerate() {
            let j = &self.model.joints[k];
            let (id, sign, offset) = (j.servo_id, j.sign, j.offset);
            self.commanded[i] = tick_to_angle(ticks[k].1, sign, offset);
            // Protocol 1.0 has no SYNC_READ: one READ of position, speed and load each.
            let r = match self.bus.read(id, ct::PRESENT_POSITION.addr, 6) {
                Ok(r) => r,
                Err(e) => return Err(self.fail(hw(e))),
            };
            if r.error.is_protective() {
                let e = RobotError::Hardware(format!("servo {id} ({}) reports {}: motion stopped, torque off", j.name, r.error));
                return Err(self.fail(e));
            }
            if r.data.len() < 6 {
                let e = RobotError::Hardware(format!("servo {id} ({}) answered {} of 6 bytes ({}): motion stopped, torque off", j.name, r.data.len(), r.error));
                return Err(self.fail(e));
            }
            let s = sign as f32;
            self.q[i] = tick_to_angle(ct::u16_le(&r.data[0..2]), sign, offset);
            self.qd[i] = s * ct::speed_to_rad_s(ct::u16_le(&r.data[2..4])) as f32;
            self.load[i] = s * ct::load_to_fraction(ct::u16_le(&r.data[4..6])) as f32;
        }
        if self.cfg.realtime {
            let period = Duration::from_secs_f64(dt);
            let next = self.next_tick.map_or_else(|| Instant::now() + period, |t| t + period);
            let now = Instant::now();
            if next > now {
                std::thread::sleep(next - now);
                self.next_tick = Some(next);
            } else {
                // Overran the period: resynchronise instead of bursting to catch up.
                self.next_tick = Some(now);
            }
        }
        self.time += dt;
        Ok(())
    }

    fn dt(&self) -> f64 {
        1.0 / self.cfg.control_hz
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn joint_state(&self, q: &mut [f32], qd: &mut [f32]) {
        q.copy_from_slice(&self.q);
        qd.copy_from_slice(&self.qd);
    }

    fn torso(&self) -> TorsoState {
        TorsoState { position: Vector::ZERO, rotation: Rotation::IDENTITY, linvel: Vector::ZERO, angvel: Vector::ZERO }
    }

    fn foot_contacts(&self) -> [bool; 2] {
        [false, false]
    }

    fn torques(&self, out: &mut [f32]) {
        for (o, l) in out.iter_mut().zip(&self.load) {
            *o = l * ct::STALL_TORQUE as f32;
        }
    }

    fn start_height(&self) -> f32 {
        0.0
    }

    fn commanded(&self, out: &mut [f32]) {
        out.copy_from_slice(&self.commanded);
    }

    fn measures_torso(&self) -> bool {
        false
    }

    fn restart(&mut self, neutral: &[f32]) -> Result<(), RobotError> {
        if !self.torque_on {
            return Err(RobotError::Hardware("torque is off (the robot was stopped): reconnect".into()));
        }
        let present = self.read_all_positions()?;
        self.set_targets(neutral)?;
        self.time = 0.0;
        self.next_tick = None;
        self.ramp = Some((present, 0.0));
        Ok(())
    }
}
