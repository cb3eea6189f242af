//! One typed configuration describes an environment. TOML presets, the protocol's
//! `make` kwargs, the Python kwargs and the GA's config all land here.

use super::fitness::{Fitness, GaitWeights};
use super::randomise::Randomisation;
use crate::cpg::{GenomeKind, GenomeRanges, InputModel, Tonic};
use crate::error::ConfigError;
use crate::robot::{PoseName, SimConfig};
use serde::{Deserialize, Serialize};

/// What one `step` means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Episodic: the action is a whole genome; one step runs the whole episode and
    /// returns its fitness. The GA's native problem.
    #[default]
    Gait,
    /// Modulated: one step is one control period; the action sets each oscillator's
    /// amplitude, frequency and offset. PPO's native problem.
    Cpg,
}

/// The environment configuration. Every field has a documented default; a TOML file
/// need only name what differs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// Mode. Default `gait`.
    pub mode: Mode,
    /// Driven joints: 18 (all) or 8 (shoulder, hip and ankle pitch and knee, each side).
    /// Default 18.
    pub dof: usize,
    /// Fitness function. Default `distance_x_min_height` (the report's).
    pub fitness: Fitness,
    /// Weights of the `gait` fitness and of cpg-mode reward shaping.
    pub gait_weights: GaitWeights,
    /// Genome kind in gait mode (and of `base_genome`). Default `weights`.
    pub genome: GenomeKind,
    /// Gene ranges.
    pub genome_ranges: GenomeRanges,
    /// The network that cpg-mode actions modulate, as a genome (empty: all zeros, the
    /// report's uncoupled Table 1 network).
    pub base_genome: Vec<f64>,
    /// CPG input model. Default `liu`.
    pub input_model: InputModel,
    /// Tonic input u0(t). Default constant 1.0.
    pub tonic: Tonic,
    /// CPG integration step (s). Default 0.01 (the report's).
    pub cpg_dt: f64,
    /// Bound on each CPG neuron's network input |z| (see `CpgParams::input_limit`).
    /// Default 2.0, twice the tonic input. `inf` turns it off, which is how a gait
    /// recorded before the bound existed replays as it was recorded.
    pub cpg_input_limit: f64,
    /// Joint amplitude per unit of oscillator output (rad). Default 0.25.
    pub gain: f64,
    /// The pose the CPG oscillates around. Default `stand`.
    pub neutral_pose: PoseName,
    /// Episode length (s). Default 20 (the report's).
    pub episode_seconds: f64,
    /// Control rate in cpg mode (Hz). Default 20 (0.05 s periods).
    pub control_hz: f64,
    /// A fall: torso origin below this fraction of its start height. Default 0.6.
    pub fall_height_fraction: f64,
    /// A fall: torso tilted past this angle (degrees). Default 50.
    pub fall_tilt_deg: f64,
    /// Stop a gait-mode episode at a fall instead of running out the clock. Default true.
    pub stop_on_fall: bool,
    /// Standard deviation of Gaussian noise on the start joint angles (rad), drawn from
    /// the env's seeded RNG. Default 0 (every reset identical).
    pub reset_noise: f64,
    /// Physics, servo and support.
    pub sim: SimConfig,
    /// Ranges of physical parameters drawn at every reset, from the reset seed.
    /// Default none: every episode runs `sim` as configured.
    pub randomise: Randomisation,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Gait,
            dof: 18,
            fitness: Fitness::default(),
            gait_weights: GaitWeights::default(),
            genome: GenomeKind::Weights,
            genome_ranges: GenomeRanges::default(),
            base_genome: Vec::new(),
            input_model: InputModel::Liu,
            tonic: Tonic::default(),
            cpg_dt: 0.01,
            cpg_input_limit: crate::cpg::DEFAULT_INPUT_LIMIT,
            gain: 0.25,
            neutral_pose: PoseName::Stand,
            episode_seconds: 20.0,
            control_hz: 20.0,
            fall_height_fraction: 0.6,
            fall_tilt_deg: 50.0,
            stop_on_fall: true,
            reset_noise: 0.0,
            sim: SimConfig::default(),
            randomise: Randomisation::default(),
        }
    }
}

/// Settings whose default has changed, each with the value every config recorded before
/// the change ran on: `sim.contact.tree.friction` was `points` until session 14 made the
/// patch the default.
pub const CHANGED_DEFAULTS: [(&str, &str); 1] = [("sim.contact.tree.friction", "points")];

/// Sets `value` at `leaf` of `t`, `key` its dotted name for errors. A table into a table
/// goes key by key, each checked as a dotted key would be, so that a partial table
/// (`[env.sim.contact.tree]` in a run config) keeps the rest of what it lands in; anything
/// else replaces the old value, an integer widened where a float was.
fn set_key(t: &mut toml::Table, leaf: &str, value: toml::Value, key: &str) -> Result<(), ConfigError> {
    if let (Some(toml::Value::Table(old)), toml::Value::Table(new)) = (t.get_mut(leaf), &value) {
        for (k, v) in new {
            let path = format!("{key}.{k}");
            // An unset range is left out of the serialised table, but is a key all the same.
            let unset_range = key == "randomise" && Randomisation::KEYS.contains(&k.as_str());
            if !old.contains_key(k) && !unset_range {
                return Err(ConfigError::new(path.as_str(), "unknown config key"));
            }
            set_key(old, k, v.clone(), &path)?;
        }
        return Ok(());
    }
    // Integers where floats are expected are what users type; widen them.
    let value = match (t.get(leaf), value) {
        (Some(toml::Value::Float(_)), toml::Value::Integer(i)) => toml::Value::Float(i as f64),
        (_, v) => v,
    };
    t.insert(leaf.to_string(), value);
    Ok(())
}

/// The bundled presets, by name.
pub const PRESETS: &[(&str, &str)] = &[
    ("bioloid18-free", include_str!("../../../models/presets/bioloid18-free.toml")),
    ("bioloid18-rods4", include_str!("../../../models/presets/bioloid18-rods4.toml")),
    ("bioloid18-rods2", include_str!("../../../models/presets/bioloid18-rods2.toml")),
    ("bioloid8-arm", include_str!("../../../models/presets/bioloid8-arm.toml")),
    ("bioloid18-arm", include_str!("../../../models/presets/bioloid18-arm.toml")),
];

/// Joints driven in the 8-DoF set (report: robot on the side arm, sagittal walking).
pub const EIGHT_DOF: [&str; 8] =
    ["r_shoulder_pitch", "l_shoulder_pitch", "r_hip_pitch", "l_hip_pitch", "r_knee", "l_knee", "r_ankle_pitch", "l_ankle_pitch"];

impl EnvConfig {
    /// Parses a TOML document. Unknown keys are errors that name the key.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parses the config a run recorded with its result (a `best.json`'s `env_config`,
    /// the whole config written out), so that it replays as it ran: the changed defaults
    /// it lacks ([`EnvConfig::recorded_defaults`]) are set to the values it ran on. A config
    /// a user writes (a run config, a preset) is read by [`EnvConfig::from_toml`], where an
    /// unset key takes today's default.
    pub fn from_recorded_toml(text: &str) -> Result<Self, ConfigError> {
        let pins: toml::Table = Self::recorded_defaults(text)?.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        Self::from_toml(text)?.with_overrides(&pins)
    }

    /// The settings a recorded config (the whole config written out) ran on that today's
    /// defaults would change: every key of [`CHANGED_DEFAULTS`] it lacks, which it must then
    /// predate, as (dotted key, the value it ran on).
    pub fn recorded_defaults(text: &str) -> Result<Vec<(&'static str, toml::Value)>, ConfigError> {
        let doc: toml::Table = toml::from_str(text)?;
        let has = |dotted: &str| {
            let mut parts = dotted.split('.');
            let first = parts.next().and_then(|k| doc.get(k));
            parts.try_fold(first, |v, k| Some(v?.get(k))).flatten().is_some()
        };
        Ok(CHANGED_DEFAULTS.iter().filter(|(key, _)| !has(key)).map(|(key, then)| (*key, toml::Value::String(then.to_string()))).collect())
    }

    /// Reads a TOML file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::document(format!("reading {}: {e}", path.display())))?;
        Self::from_toml(&text).map_err(|e| e.from_source(&path.display().to_string()))
    }

    /// A bundled preset by name.
    pub fn preset(name: &str) -> Result<Self, ConfigError> {
        let (_, text) = PRESETS.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            let names: Vec<&str> = PRESETS.iter().map(|p| p.0).collect();
            ConfigError::new("preset", format!("unknown preset `{name}` (known: {})", names.join(", ")))
        })?;
        Self::from_toml(text).map_err(|e| e.from_source(&format!("preset {name}")))
    }

    /// A copy with `overrides` applied. Keys are config keys (`dof`, `sim.dt`, or a
    /// nested table, merged key by key into the one it lands in), plus shorthands: `support`, `friction`, `restitution`,
    /// `self_collision`, `engine` and `servo` (a preset name or a table) go to `sim`, and `preset` names the starting preset. A range of
    /// `randomise` may be set by its dotted key (`randomise.friction`) though an unset
    /// one is absent from the serialised table. A bad key or value is an error naming it.
    pub fn with_overrides(&self, overrides: &toml::Table) -> Result<Self, ConfigError> {
        let mut base = match overrides.get("preset") {
            Some(toml::Value::String(p)) => Self::preset(p)?,
            Some(other) => return Err(ConfigError::new("preset", format!("expected a preset name, got {other}"))),
            None => self.clone(),
        };
        let mut tree = toml::Value::try_from(&base).map_err(|e| ConfigError::document(e.to_string()))?;
        let root = tree.as_table_mut().ok_or_else(|| ConfigError::document("config is not a table"))?;
        for (key, value) in overrides {
            if key == "preset" {
                continue;
            }
            let (table_path, leaf, value): (Vec<&str>, &str, toml::Value) = match key.as_str() {
                "support" | "friction" | "restitution" | "self_collision" | "engine" => (vec!["sim"], key.as_str(), value.clone()),
                // A number is a constant u0; a list is [level, amplitude, frequency].
                "tonic" => match value {
                    toml::Value::Integer(_) | toml::Value::Float(_) => {
                        let level = value.as_float().or(value.as_integer().map(|i| i as f64)).unwrap_or(1.0);
                        (vec![], "tonic", toml::Value::try_from(Tonic::constant(level)).map_err(|e| ConfigError::new("tonic", e.to_string()))?)
                    }
                    toml::Value::Array(a) => {
                        let f: Vec<f64> = a.iter().filter_map(|x| x.as_float().or(x.as_integer().map(|i| i as f64))).collect();
                        let [l, amp, hz] = f.as_slice() else {
                            return Err(ConfigError::new("tonic", "a list must be [level, amplitude, frequency]"));
                        };
                        (vec![], "tonic", toml::Value::try_from(Tonic::oscillating(*l, *amp, *hz)).map_err(|e| ConfigError::new("tonic", e.to_string()))?)
                    }
                    other => (vec![], "tonic", other.clone()),
                },
                "servo" => match value {
                    toml::Value::String(name) => {
                        let p = crate::robot::ServoParams::preset(name)?;
                        (vec!["sim"], "servo", toml::Value::try_from(p).map_err(|e| ConfigError::new("servo", e.to_string()))?)
                    }
                    other => (vec!["sim"], "servo", other.clone()),
                },
                dotted => {
                    let mut parts: Vec<&str> = dotted.split('.').collect();
                    let leaf = parts.pop().unwrap_or(dotted);
                    (parts, leaf, value.clone())
                }
            };
            let mut t: &mut toml::Table = root;
            for p in &table_path {
                t = t
                    .get_mut(*p)
                    .and_then(|v| v.as_table_mut())
                    .ok_or_else(|| ConfigError::new(key.as_str(), "unknown config key"))?;
            }
            // An unset range is left out of the serialised table, but is a key all the same.
            let unset_range = table_path == ["randomise"] && Randomisation::KEYS.contains(&leaf);
            if !t.contains_key(leaf) && !unset_range {
                return Err(ConfigError::new(key.as_str(), "unknown config key"));
            }
            set_key(t, leaf, value, key)?;
        }
        base = tree.try_into()?;
        base.validate()?;
        Ok(base)
    }

    /// Checks every range. Errors name the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.dof != 18 && self.dof != 8 {
            return Err(ConfigError::new("dof", format!("must be 18 or 8, got {}", self.dof)));
        }
        if !(self.cpg_dt.is_finite() && self.cpg_dt > 0.0 && self.cpg_dt <= 0.05) {
            return Err(ConfigError::new("cpg_dt", format!("must be in (0, 0.05] s, got {}", self.cpg_dt)));
        }
        if self.cpg_input_limit.is_nan() || self.cpg_input_limit <= 0.0 {
            return Err(ConfigError::new("cpg_input_limit", format!("must be positive (inf: no bound), got {}", self.cpg_input_limit)));
        }
        self.genome_ranges.validate()?;
        if !(self.episode_seconds.is_finite() && self.episode_seconds > 0.0 && self.episode_seconds <= 3600.0) {
            return Err(ConfigError::new("episode_seconds", format!("must be in (0, 3600], got {}", self.episode_seconds)));
        }
        if !(self.control_hz.is_finite() && self.control_hz > 0.0 && self.control_hz <= 1000.0) {
            return Err(ConfigError::new("control_hz", format!("must be in (0, 1000], got {}", self.control_hz)));
        }
        if !(self.gain.is_finite() && self.gain >= 0.0 && self.gain <= 2.0) {
            return Err(ConfigError::new("gain", format!("must be in [0, 2] rad, got {}", self.gain)));
        }
        if !(self.fall_height_fraction.is_finite() && (0.0..1.0).contains(&self.fall_height_fraction)) {
            return Err(ConfigError::new("fall_height_fraction", format!("must be in [0, 1), got {}", self.fall_height_fraction)));
        }
        if !(self.fall_tilt_deg.is_finite() && self.fall_tilt_deg > 0.0 && self.fall_tilt_deg <= 180.0) {
            return Err(ConfigError::new("fall_tilt_deg", format!("must be in (0, 180], got {}", self.fall_tilt_deg)));
        }
        if !(self.reset_noise.is_finite() && (0.0..=0.5).contains(&self.reset_noise)) {
            return Err(ConfigError::new("reset_noise", format!("must be in [0, 0.5] rad, got {}", self.reset_noise)));
        }
        let t = &self.tonic;
        if ![t.level, t.amplitude, t.frequency].iter().all(|v| v.is_finite()) || t.frequency < 0.0 {
            return Err(ConfigError::new("tonic", "level, amplitude and frequency must be finite, frequency >= 0"));
        }
        if self.base_genome.iter().any(|g| !g.is_finite()) {
            return Err(ConfigError::new("base_genome", "every gene must be finite"));
        }
        self.sim.validate()?;
        self.randomise.validate()?;
        let sim_dt = self.sim.dt as f64;
        // Bounds the work one request can ask of the server (a gait-mode step runs the
        // whole episode).
        if self.episode_seconds / sim_dt > 2.0e6 {
            return Err(ConfigError::new("episode_seconds", format!("episode_seconds / sim.dt = {:.0} physics steps per episode, at most 2000000", self.episode_seconds / sim_dt)));
        }
        if self.mode == Mode::Cpg && ratio(1.0 / self.control_hz, sim_dt).is_none() {
            return Err(ConfigError::new("control_hz", format!("the control period 1/control_hz ({}) must be a whole multiple of sim.dt ({sim_dt})", 1.0 / self.control_hz)));
        }
        Ok(())
    }
}

/// `a / b` when it is a whole number ≥ 1 (within float tolerance).
pub(crate) fn ratio(a: f64, b: f64) -> Option<usize> {
    let r = a / b;
    let n = r.round();
    (n >= 1.0 && (r - n).abs() < 1e-4).then_some(n as usize)
}

/// Parses command-line overrides `KEY=VALUE` (TOML values; a bare word is a string) into
/// a table for [`EnvConfig::with_overrides`]. Errors name the offending argument.
pub fn parse_overrides(items: &[String]) -> Result<toml::Table, ConfigError> {
    let mut t = toml::Table::new();
    for item in items {
        let (k, v) = item.split_once('=').ok_or_else(|| ConfigError::new(item.as_str(), "expected KEY=VALUE"))?;
        let doc: toml::Table = toml::from_str(&format!("v = {v}"))
            .or_else(|_| toml::from_str(&format!("v = {}", toml::Value::String(v.to_string()))))
            .map_err(|e| ConfigError::new(k.trim(), format!("value is not TOML: {e}")))?;
        let value = doc.get("v").cloned().ok_or_else(|| ConfigError::new(k.trim(), "no value"))?;
        t.insert(k.trim().to_string(), value);
    }
    Ok(t)
}
