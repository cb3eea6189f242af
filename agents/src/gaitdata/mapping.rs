//! The mapping file (TOML): the data's format, which recorded channel is the reference
//! of which joint, and the processing parameters, each with a documented default.

use super::DataError;
use cpggym_env::ConfigError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// How the data files are laid out.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Format {
    /// The Sensor Fusion app's log: lines `time_ms TAG x y z` (ACC, GYR, MAG; other tags
    /// ignored), one file per device. Channels are `ACC.x`, `GYR.z`, …. The default.
    #[default]
    SensorFusion,
    /// A CSV file with a header; every numeric column but the time is a channel named by
    /// its header.
    Csv {
        /// Header of the time column. Default `time`.
        #[serde(default = "default_time_column")]
        time_column: String,
        /// Seconds per unit of the time column (0.001 for milliseconds). Default 1.
        #[serde(default = "one")]
        time_scale: f64,
    },
    /// Whitespace-separated columns without a time column (HuGaDB and the like); lines
    /// starting with `#` and a header row of names are skipped.
    Table {
        /// Sample rate (Hz).
        rate_hz: f64,
        /// Channel name → 0-based column. Names `device:channel` split one file into
        /// several devices; `ACC.x/y/z` names make the jump detectable.
        columns: BTreeMap<String, usize>,
    },
}

fn default_time_column() -> String {
    "time".into()
}
fn one() -> f64 {
    1.0
}

/// The reference of one joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointRef {
    /// Joint name, as in `models/bioloid_joints.toml` (`r_hip_pitch`, …).
    pub name: String,
    /// Channel, `device:channel` (`thigh_r:ACC.x`), or `device:PITCH` for the segment
    /// pitch derived from the device's accelerometer and gyroscope (see [`PitchParams`]).
    pub channel: String,
    /// +1 or −1: the sign that makes the channel rise with the joint's positive motion.
    #[serde(default = "one")]
    pub sign: f64,
}

/// How the start jump is found: the flight of a jump is the only time every device is
/// in free fall, so it is a run of low acceleration magnitude, ended by the landing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JumpParams {
    /// Magnitude below which a device counts as in free fall (in g). Default 0.35.
    pub free_fall_g: f64,
    /// Shortest flight (s); a 3 cm hop flies 0.16 s. Default 0.1.
    pub min_flight_s: f64,
    /// Time skipped after a landing and before the next take-off (s). Default 1.0.
    pub margin_s: f64,
}

impl Default for JumpParams {
    fn default() -> Self {
        Self { free_fall_g: 0.35, min_flight_s: 0.1, margin_s: 1.0 }
    }
}

/// The derived channel `PITCH`: a segment's pitch angle (rad) from its phone's
/// accelerometer and gyroscope by a complementary filter. Raw forward acceleration is a
/// poor stand-in for a joint angle: on a swinging segment the tangential acceleration
/// nearly cancels gravity's share at the stride frequency, leaving mostly harmonics;
/// the integrated rate, pulled slowly towards the gravity direction, is the angle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PitchParams {
    /// Accelerometer channel along the segment's forward direction. Default `ACC.x`.
    pub forward: String,
    /// Accelerometer channel along the segment, upwards. Default `ACC.y`.
    pub up: String,
    /// Gyroscope channel about the pitch axis (rad/s, positive pitching the distal end
    /// forward). Default `GYR.z`.
    pub rate: String,
    /// Time constant (s) of the pull towards the accelerometer's tilt. Default 2.
    pub time_constant_s: f64,
}

impl Default for PitchParams {
    fn default() -> Self {
        Self { forward: "ACC.x".into(), up: "ACC.y".into(), rate: "GYR.z".into(), time_constant_s: 2.0 }
    }
}

/// The whole mapping file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Mapping {
    /// Data format. Default `{ kind = "sensor_fusion" }`.
    pub format: Format,
    /// Device whose clock the others are aligned to. Default: the first by name.
    pub reference_device: Option<String>,
    /// Zero-phase low-pass cut-off applied before resampling (Hz); 0 disables it.
    /// Default 5 Hz: a walking stride's content is below it, heel-strike spikes above.
    pub lowpass_hz: f64,
    /// Jump detection.
    pub jump: JumpParams,
    /// Stride periods searched (s). Default 0.6 … 2.5.
    pub stride_range: [f64; 2],
    /// Part of a bout's peak activity that counts as walking (trims standing). Default 0.25.
    pub activity_fraction: f64,
    /// How the derived `PITCH` channel is computed.
    pub pitch: PitchParams,
    /// Per-joint references, in any order.
    #[serde(rename = "joint")]
    pub joints: Vec<JointRef>,
}

impl Default for Mapping {
    fn default() -> Self {
        Self {
            format: Format::default(),
            reference_device: None,
            lowpass_hz: 5.0,
            jump: JumpParams::default(),
            stride_range: [0.6, 2.5],
            activity_fraction: 0.25,
            pitch: PitchParams::default(),
            joints: Vec::new(),
        }
    }
}

impl Mapping {
    /// Reads and checks a mapping file.
    pub fn from_file(path: &Path) -> Result<Self, DataError> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::Io { path: path.to_path_buf(), source: e })?;
        let m: Mapping = toml::from_str(&text).map_err(|e| DataError::Invalid(format!("{}: {e}", path.display())))?;
        m.validate().map_err(|e| e.from_source(&path.display().to_string()))?;
        Ok(m)
    }

    /// Checks values; errors name the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.joints.is_empty() {
            return Err(ConfigError::new("joint", "no [[joint]] entries: say which channel is the reference of which joint"));
        }
        for j in &self.joints {
            if !j.channel.contains(':') {
                return Err(ConfigError::new(format!("joint.{}.channel", j.name), format!("'{}' must be device:channel", j.channel)));
            }
            if j.sign != 1.0 && j.sign != -1.0 {
                return Err(ConfigError::new(format!("joint.{}.sign", j.name), format!("must be 1 or -1, got {}", j.sign)));
            }
            if self.joints.iter().filter(|o| o.name == j.name).count() > 1 {
                return Err(ConfigError::new(format!("joint.{}", j.name), "is mapped twice"));
            }
        }
        if !(self.lowpass_hz.is_finite() && self.lowpass_hz >= 0.0) {
            return Err(ConfigError::new("lowpass_hz", format!("must be >= 0, got {}", self.lowpass_hz)));
        }
        let [a, b] = self.stride_range;
        if !(a.is_finite() && b.is_finite() && a > 0.0 && b > a) {
            return Err(ConfigError::new("stride_range", format!("must be [min, max] with 0 < min < max, got [{a}, {b}]")));
        }
        if !(self.activity_fraction >= 0.0 && self.activity_fraction < 1.0) {
            return Err(ConfigError::new("activity_fraction", format!("must be in [0, 1), got {}", self.activity_fraction)));
        }
        if !(self.pitch.time_constant_s.is_finite() && self.pitch.time_constant_s > 0.0) {
            return Err(ConfigError::new("pitch.time_constant_s", format!("must be > 0, got {}", self.pitch.time_constant_s)));
        }
        let j = &self.jump;
        if !(j.free_fall_g > 0.0 && j.free_fall_g < 1.0 && j.min_flight_s > 0.0 && j.margin_s >= 0.0) {
            return Err(ConfigError::new("jump", "free_fall_g in (0, 1), min_flight_s > 0, margin_s >= 0"));
        }
        match &self.format {
            Format::Csv { time_scale, .. } if !(time_scale.is_finite() && *time_scale > 0.0) => {
                return Err(ConfigError::new("format.time_scale", format!("must be > 0, got {time_scale}")));
            }
            Format::Table { rate_hz, columns } => {
                if !(rate_hz.is_finite() && *rate_hz > 0.0) {
                    return Err(ConfigError::new("format.rate_hz", format!("must be > 0, got {rate_hz}")));
                }
                if columns.is_empty() {
                    return Err(ConfigError::new("format.columns", "is empty"));
                }
            }
            _ => {}
        }
        Ok(())
    }
}
