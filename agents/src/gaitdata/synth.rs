//! A generator of realistic walking recordings in the Sensor Fusion format, so the
//! pipeline runs on a fresh machine with nothing downloaded.
//!
//! It builds one sagittal-plane walker from published normal-gait facts (facts sheet:
//! cadence 100–120 steps/min; hip 20–30° flexion at heel strike and ~10° extension at
//! 50 %; knee 15–20° in stance, ~40° at toe off, 60–70° peak in swing; ankle ~25°
//! plantarflexion at toe off). Arm swing, which the sheet does not give, is taken as the
//! common textbook figure: about ±12° shoulder flexion, opposite the same side's hip.
//! Each phone is strapped to a segment (upper arm, thigh, shank, foot); its reading is
//! the segment's specific force (acceleration minus gravity) in the phone's frame, by
//! twice differentiating the segment's position, plus the segment's angular rate for
//! GYR. On top: white noise, a constant bias per phone and axis, each phone's own clock
//! origin and start, stride-to-stride cadence variation, and a jump before every bout
//! (push-off, a free-fall flight, a landing spike), as the report's recordings had.

use anyhow::{Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

const G: f64 = 9.81;

/// What to generate. Every field has a documented default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SynthConfig {
    /// Random seed (noise, biases, clocks, cadence variation). Default 0.
    pub seed: u64,
    /// Walking bouts, each after a jump. Default 2.
    pub bouts: usize,
    /// Strides per bout. Default 10.
    pub strides: usize,
    /// Cadence (steps per minute; a stride is two steps). Default 110.
    pub cadence: f64,
    /// Stride-to-stride standard deviation of the cadence (fraction). Default 0.02.
    pub cadence_jitter: f64,
    /// Sample rate of every phone (Hz). Default 100.
    pub rate_hz: f64,
    /// Accelerometer white noise (m/s²). Default 0.3.
    pub acc_noise: f64,
    /// Largest accelerometer bias per axis (m/s²). Default 0.4.
    pub acc_bias: f64,
    /// Gyroscope white noise (rad/s). Default 0.03.
    pub gyr_noise: f64,
    /// Write GYR lines as well as ACC. Default true.
    pub gyro: bool,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self { seed: 0, bouts: 2, strides: 10, cadence: 110.0, cadence_jitter: 0.02, rate_hz: 100.0, acc_noise: 0.3, acc_bias: 0.4, gyr_noise: 0.03, gyro: true }
    }
}

/// Smooth periodic curve through key points `(cycle %, degrees)`: a Catmull-Rom loop,
/// reduced to its first harmonics so its second derivative (the acceleration) is smooth.
struct Curve {
    mean: f64,
    harmonics: Vec<(f64, f64)>,
}

impl Curve {
    fn new(keys: &[(f64, f64)]) -> Self {
        let n = keys.len();
        let cr = |phase: f64| -> f64 {
            let p = phase.rem_euclid(1.0) * 100.0;
            let i = keys.iter().rposition(|k| k.0 <= p).unwrap_or(n - 1);
            let at = |k: isize| {
                let m = k.rem_euclid(n as isize) as usize;
                let wrap = k.div_euclid(n as isize) as f64 * 100.0;
                (keys[m].0 + wrap, keys[m].1)
            };
            let (x0, y0) = at(i as isize - 1);
            let (x1, y1) = at(i as isize);
            let (x2, y2) = at(i as isize + 1);
            let (x3, y3) = at(i as isize + 2);
            let p = if p < x1 { p + 100.0 } else { p };
            let s = (p - x1) / (x2 - x1);
            let m1 = (y2 - y0) / (x2 - x0) * (x2 - x1);
            let m2 = (y3 - y1) / (x3 - x1) * (x2 - x1);
            let (s2, s3) = (s * s, s * s * s);
            (2.0 * s3 - 3.0 * s2 + 1.0) * y1 + (s3 - 2.0 * s2 + s) * m1 + (-2.0 * s3 + 3.0 * s2) * y2 + (s3 - s2) * m2
        };
        let m = 400;
        let samples: Vec<f64> = (0..m).map(|k| cr(k as f64 / m as f64)).collect();
        let mean = samples.iter().sum::<f64>() / m as f64;
        let harmonics = (1..=6)
            .map(|h| {
                let (mut a, mut b) = (0.0, 0.0);
                for (k, y) in samples.iter().enumerate() {
                    let w = TAU * h as f64 * k as f64 / m as f64;
                    a += y * w.cos();
                    b += y * w.sin();
                }
                (2.0 * a / m as f64, 2.0 * b / m as f64)
            })
            .collect();
        Self { mean, harmonics }
    }

    /// Radians at a cycle phase in [0, 1).
    fn at(&self, phase: f64) -> f64 {
        let d: f64 = self.harmonics.iter().enumerate().map(|(h, (a, b))| {
            let w = TAU * (h + 1) as f64 * phase;
            a * w.cos() + b * w.sin()
        }).sum();
        (self.mean + d).to_radians()
    }

    fn mean(&self) -> f64 {
        self.mean.to_radians()
    }
}

/// The phones, their segment and the joint each is the reference of.
pub const DEVICES: [(&str, &str); 8] = [
    ("arm_r", "r_shoulder_pitch"),
    ("arm_l", "l_shoulder_pitch"),
    ("thigh_r", "r_hip_pitch"),
    ("thigh_l", "l_hip_pitch"),
    ("shank_r", "r_knee"),
    ("shank_l", "l_knee"),
    ("foot_r", "r_ankle_pitch"),
    ("foot_l", "l_ankle_pitch"),
];

/// The mapping file that goes with the generated data (`channel` = `"ACC.x"` gives the
/// report's raw-accelerometer references). Each joint's reference is the pitch of the
/// segment below it, derived from its phone's ACC and GYR; the shank pitches backward
/// as the knee flexes, hence its sign.
pub fn mapping_toml(channel: &str) -> String {
    let mut s = String::from(
        "# Which phone channel is the reference of which joint (cpggym-ga preevolve --mapping).\n\
         # Generated by `cpggym-ga gaitdata synth`. Phones: x forward, y up along the\n\
         # segment, z lateral; PITCH is the segment's pitch from ACC.x/ACC.y and GYR.z.\n\
         # sign +1 where the channel rises with the joint's positive (flexion, toe-up)\n\
         # motion; the shank pitches backward as the knee flexes, so its sign is -1.\n\
         format = { kind = \"sensor_fusion\" }\n\
         reference_device = \"thigh_r\"\n\
         lowpass_hz = 5.0\n\n",
    );
    for (dev, joint) in DEVICES {
        let sign = if joint.ends_with("knee") { -1 } else { 1 };
        let _ = writeln!(s, "[[joint]]\nname = \"{joint}\"\nchannel = \"{dev}:{channel}\"\nsign = {sign}\n");
    }
    s
}

struct Walker {
    hip: Curve,
    knee: Curve,
    ankle: Curve,
    shoulder: Curve,
}

/// Segment lengths of an adult (m).
const THIGH: f64 = 0.45;
const SHANK: f64 = 0.43;
const FOOT: f64 = 0.20;
const TRUNK: f64 = 0.50;
const UPPER_ARM: f64 = 0.30;

/// Where a phone sits and how it is turned, at one instant: position (x forward,
/// z up) and pitch of its x axis above the horizontal.
type Pose = ((f64, f64), f64);

impl Walker {
    fn new() -> Self {
        Self {
            hip: Curve::new(&[(0.0, 25.0), (12.0, 22.0), (30.0, 8.0), (50.0, -10.0), (60.0, -5.0), (75.0, 18.0), (88.0, 27.0)]),
            knee: Curve::new(&[(0.0, 5.0), (15.0, 18.0), (40.0, 5.0), (60.0, 40.0), (73.0, 65.0), (87.0, 30.0), (97.0, 4.0)]),
            ankle: Curve::new(&[(0.0, 0.0), (8.0, -5.0), (45.0, 10.0), (62.0, -25.0), (75.0, -3.0), (90.0, 0.0)]),
            shoulder: Curve::new(&[(0.0, -12.0), (25.0, 0.0), (50.0, 12.0), (75.0, 0.0)]),
        }
    }

    /// Poses of the eight phones (DEVICES order) given hip position, leg phases and how
    /// much of the gait is expressed (0 standing, 1 walking).
    fn poses(&self, hip: (f64, f64), phase: f64, amount: f64) -> [Pose; 8] {
        let mut out = [((0.0, 0.0), 0.0); 8];
        for side in 0..2 {
            let p = (phase + 0.5 * side as f64).rem_euclid(1.0);
            let blend = |c: &Curve| amount * (c.at(p) - c.mean()) + amount * c.mean();
            let (h, k, a, s) = (blend(&self.hip), blend(&self.knee), blend(&self.ankle), blend(&self.shoulder));
            // Segment pitch: the angle its distal direction is turned forward from down.
            let thigh = h;
            let shank = h - k;
            let foot = shank + a;
            let down = |th: f64, l: f64| (l * th.sin(), -l * th.cos());
            let kn = down(thigh, THIGH);
            let knee = (hip.0 + kn.0, hip.1 + kn.1);
            let an = down(shank, SHANK);
            let ankle = (knee.0 + an.0, knee.1 + an.1);
            let shoulder = (hip.0, hip.1 + TRUNK);
            let ar = down(s, UPPER_ARM * 0.5);
            out[side] = ((shoulder.0 + ar.0, shoulder.1 + ar.1), s);
            out[2 + side] = ((hip.0 + 0.5 * kn.0, hip.1 + 0.5 * kn.1), thigh);
            out[4 + side] = ((knee.0 + 0.5 * an.0, knee.1 + 0.5 * an.1), shank);
            out[6 + side] = ((ankle.0 + 0.4 * FOOT * foot.cos(), ankle.1 + 0.4 * FOOT * foot.sin() + 0.03), foot);
        }
        out
    }
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Writes one `<device>.txt` per phone, `mapping.toml` (segment pitch references when
/// GYR is written) and `mapping-acc.toml` (raw ACC.x) into `dir`; returns the files.
pub fn write(dir: &Path, cfg: &SynthConfig) -> Result<Vec<PathBuf>> {
    anyhow::ensure!(cfg.bouts >= 1 && cfg.strides >= 3, "bouts >= 1 and strides >= 3");
    anyhow::ensure!(cfg.cadence >= 40.0 && cfg.cadence <= 200.0, "cadence must be 40..200 steps/min");
    anyhow::ensure!(cfg.rate_hz >= 20.0 && cfg.rate_hz <= 1000.0, "rate_hz must be 20..1000");
    anyhow::ensure!(cfg.acc_noise >= 0.0 && cfg.acc_bias >= 0.0 && cfg.gyr_noise >= 0.0 && cfg.cadence_jitter >= 0.0, "noise figures must be >= 0");
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let walker = Walker::new();
    let stride = 120.0 / cfg.cadence;
    let speed = 1.25 * (cfg.cadence / 110.0);

    // The session on a fine grid: (time, hip position, phase, gait amount).
    let h = 1e-3;
    let stand_z = THIGH + SHANK + 0.08;
    let (flight, push, land) = (0.35, 0.3, 0.15);
    let v0 = G * flight / 2.0;
    // The landing is quicker than the push-off, so the body would end higher than it
    // started; a countermovement crouch before the push takes that height back.
    let crouch = 0.5;
    let vc = v0 * (push - land) / 2.0 * PI / (2.0 * crouch);
    let mut t_events = Vec::new();
    let mut t = 2.0;
    for _ in 0..cfg.bouts {
        let takeoff = t + push;
        let walk_start = takeoff + flight + land + 2.0;
        let freqs: Vec<f64> = (0..cfg.strides).map(|_| {
            let j = Normal::new(0.0, cfg.cadence_jitter.max(1e-12)).map_or(0.0, |n| n.sample(&mut rng));
            (1.0 + j).max(0.5) / stride
        }).collect();
        let dur: f64 = freqs.iter().map(|f| 1.0 / f).sum();
        t_events.push((takeoff, walk_start, freqs));
        t = walk_start + dur + 2.5;
    }
    let total = t;
    let n = (total / h) as usize + 1;
    let mut hip = vec![(0.0, 0.0); n];
    let mut phase = vec![0.0; n];
    let mut amount = vec![0.0; n];
    let (mut x, mut z_jump, mut vz) = (0.0, 0.0, 0.0);
    for k in 0..n {
        let t = k as f64 * h;
        let mut az = 0.0;
        let mut walking = None;
        for (takeoff, walk_start, freqs) in &t_events {
            let (to, td) = (*takeoff, takeoff + flight);
            if t >= to - push - crouch && t < to - push {
                let target = -vc * (PI * (t - (to - push - crouch)) / crouch).sin();
                az = (target - vz) / h;
            } else if t >= to - push && t < to {
                // Push-off: upward velocity grows smoothly to v0.
                let target = v0 * smoothstep((t - (to - push)) / push);
                az = (target - vz) / h;
            } else if t >= to && t < td {
                az = -G;
            } else if t >= td && t < td + land {
                let target = -v0 * (1.0 - smoothstep((t - td) / land));
                az = (target - vz) / h;
            } else if t >= td + land && t < td + land + 0.05 {
                az = -vz / h;
            }
            let mut tw = *walk_start;
            for (i, f) in freqs.iter().enumerate() {
                let len = 1.0 / f;
                if t >= tw && t < tw + len {
                    let first_or_last = if i == 0 { smoothstep((t - tw) / len) } else if i + 1 == freqs.len() { 1.0 - smoothstep((t - tw) / len) } else { 1.0 };
                    walking = Some((i as f64 + (t - tw) / len, first_or_last));
                }
                tw += len;
            }
        }
        vz += az * h;
        z_jump += vz * h;
        let (ph, am) = walking.unwrap_or((0.0, 0.0));
        x += speed * am * h;
        // The pelvis dips at each double support, twice a stride.
        let bob = -0.02 * am * (2.0 * TAU * ph).cos();
        hip[k] = (x, stand_z + z_jump + bob);
        phase[k] = ph.rem_euclid(1.0);
        amount[k] = am;
    }

    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let noise_a = Normal::new(0.0, cfg.acc_noise.max(1e-12)).context("noise")?;
    let noise_g = Normal::new(0.0, cfg.gyr_noise.max(1e-12)).context("noise")?;
    let mut files = Vec::new();
    let poses: Vec<[Pose; 8]> = (0..n).map(|k| walker.poses(hip[k], phase[k], amount[k])).collect();
    for (d, (dev, _)) in DEVICES.iter().enumerate() {
        let clock0: f64 = rng.random_range(1.0e5..5.0e6);
        let start: f64 = rng.random_range(0.0..1.5);
        let bias: [f64; 3] = std::array::from_fn(|_| rng.random_range(-cfg.acc_bias..=cfg.acc_bias));
        let gbias: [f64; 3] = std::array::from_fn(|_| rng.random_range(-0.02..=0.02));
        let mut text = String::new();
        let dt = 1.0 / cfg.rate_hz;
        let mut ts = start;
        while ts < total - 2.0 * h {
            let k = ((ts / h) as usize).clamp(1, n - 2);
            let (p0, p1, p2) = (poses[k - 1][d], poses[k][d], poses[k + 1][d]);
            let ax = (p2.0 .0 - 2.0 * p1.0 .0 + p0.0 .0) / (h * h);
            let az = (p2.0 .1 - 2.0 * p1.0 .1 + p0.0 .1) / (h * h);
            let (fx, fz) = (ax, az + G);
            let th = p1.1;
            // Phone frame: x along the segment's forward direction, y along it upward.
            let (c, s) = (th.cos(), th.sin());
            let (px, py) = (fx * c + fz * s, -fx * s + fz * c);
            let lateral = 0.3 * amount[k] * (TAU * phase[k] + PI * (d % 2) as f64).sin();
            let acc = [px + bias[0] + noise_a.sample(&mut rng), py + bias[1] + noise_a.sample(&mut rng), lateral + bias[2] + noise_a.sample(&mut rng)];
            let ms = (clock0 + ts * 1000.0).round() as i64;
            let _ = writeln!(text, "{ms} ACC {:.4} {:.4} {:.4}", acc[0], acc[1], acc[2]);
            if cfg.gyro {
                let rate = (p2.1 - p0.1) / (2.0 * h);
                let gyr = [gbias[0] + noise_g.sample(&mut rng), gbias[1] + noise_g.sample(&mut rng), rate + gbias[2] + noise_g.sample(&mut rng)];
                let _ = writeln!(text, "{ms} GYR {:.4} {:.4} {:.4}", gyr[0], gyr[1], gyr[2]);
            }
            // Phones sample with a little jitter.
            ts += dt * (1.0 + rng.random_range(-0.05..0.05));
        }
        let path = dir.join(format!("{dev}.txt"));
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        files.push(path);
    }
    let m = dir.join("mapping.toml");
    std::fs::write(&m, mapping_toml(if cfg.gyro { "PITCH" } else { "ACC.x" })).with_context(|| format!("writing {}", m.display()))?;
    files.push(m);
    if cfg.gyro {
        // The report's way, raw forward acceleration, for comparison.
        let m = dir.join("mapping-acc.toml");
        std::fs::write(&m, mapping_toml("ACC.x")).with_context(|| format!("writing {}", m.display()))?;
        files.push(m);
    }
    Ok(files)
}
