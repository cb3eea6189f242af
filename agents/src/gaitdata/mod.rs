//! Recorded human walking data: reading it, aligning several devices on their start
//! jump, cutting it into walking bouts, and turning it into per-joint reference signals
//! for the pre-evolution.
//!
//! The pipeline is [`load`] (files → [`Recording`]s, by the [`Mapping`]'s format), then
//! [`reference::prepare`] (jumps → alignment → bouts → stride period → filtering,
//! resampling, normalisation → a [`reference::Reference`]). [`synth`] writes realistic
//! data in the Sensor Fusion format, so the pipeline runs with nothing downloaded.

pub mod formats;
pub mod mapping;
pub mod reference;
pub mod signal;
pub mod synth;

pub use mapping::{Format, JointRef, Mapping, PitchParams};
pub use reference::{prepare, Reference};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A problem with a data or mapping file, naming the file, the line where there is one,
/// and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A line of the file is malformed.
    #[error("{path}:{line}: {msg}")]
    Line {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// The data as a whole cannot be used.
    #[error("{0}")]
    Invalid(String),
    /// The mapping names a bad value.
    #[error("mapping: {0}")]
    Mapping(#[from] cpggym_env::ConfigError),
}

/// One sampled channel: times (s, on the device's clock) and values.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    /// Sample times (s), non-decreasing.
    pub t: Vec<f64>,
    /// Values, one per time.
    pub v: Vec<f64>,
}

/// Everything one device recorded: channels by name, such as `ACC.x` or a CSV column.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// Device name (the file's stem, or the name given with `NAME=PATH`).
    pub device: String,
    /// Channels by name.
    pub channels: BTreeMap<String, Series>,
}

impl Recording {
    /// Shifts the device's clock by `dt` seconds.
    pub fn shift(&mut self, dt: f64) {
        for s in self.channels.values_mut() {
            for t in &mut s.t {
                *t += dt;
            }
        }
    }

    /// The acceleration magnitude (m/s²) from the `ACC.x/y/z` channels, if the device
    /// has all three on a common clock.
    pub fn acc_magnitude(&self) -> Option<Series> {
        let [x, y, z] = ["ACC.x", "ACC.y", "ACC.z"].map(|k| self.channels.get(k));
        let (x, y, z) = (x?, y?, z?);
        if x.t.len() != y.t.len() || x.t.len() != z.t.len() {
            return None;
        }
        let v = (0..x.v.len()).map(|i| (x.v[i] * x.v[i] + y.v[i] * y.v[i] + z.v[i] * z.v[i]).sqrt()).collect();
        Some(Series { t: x.t.clone(), v })
    }
}

impl Recording {
    /// Adds the derived `PITCH` channel (rad) on the forward channel's clock: the rate
    /// integrated, pulled towards `atan2(forward, up)` with the given time constant.
    pub fn derive_pitch(&mut self, p: &PitchParams) -> Result<(), DataError> {
        let get = |k: &str| {
            self.channels.get(k).ok_or_else(|| {
                DataError::Invalid(format!("device '{}': PITCH needs channels {}, {} and {} (mapping [pitch]); it has {}", self.device, p.forward, p.up, p.rate, self.channels.keys().cloned().collect::<Vec<_>>().join(", ")))
            })
        };
        let (f, u, w) = (get(&p.forward)?, get(&p.up)?, get(&p.rate)?);
        if f.t.len() != u.t.len() || f.t.is_empty() {
            return Err(DataError::Invalid(format!("device '{}': {} and {} are not sampled together", self.device, p.forward, p.up)));
        }
        let mut v = Vec::with_capacity(f.t.len());
        let mut th = f.v[0].atan2(u.v[0]);
        v.push(th);
        for i in 1..f.t.len() {
            let dt = f.t[i] - f.t[i - 1];
            let a = p.time_constant_s / (p.time_constant_s + dt);
            let rate = signal::interp(w, f.t[i]);
            th = a * (th + rate * dt) + (1.0 - a) * f.v[i].atan2(u.v[i]);
            v.push(th);
        }
        let t = f.t.clone();
        self.channels.insert("PITCH".into(), Series { t, v });
        Ok(())
    }
}

/// A data argument: `PATH` (a file, or a folder whose `.txt`/`.csv`/`.log` files are
/// each a device) or `NAME=PATH` for a file under a chosen device name.
pub fn expand_data_args(args: &[String]) -> Result<Vec<(Option<String>, PathBuf)>, DataError> {
    let mut out = Vec::new();
    for a in args {
        let (name, path) = match a.split_once('=') {
            Some((n, p)) if !n.is_empty() && !n.contains('/') => (Some(n.to_string()), PathBuf::from(p)),
            _ => (None, PathBuf::from(a)),
        };
        if path.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(&path)
                .map_err(|e| DataError::Io { path: path.clone(), source: e })?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file() && matches!(p.extension().and_then(|e| e.to_str()), Some("txt" | "csv" | "log")))
                .collect();
            files.sort();
            if files.is_empty() {
                return Err(DataError::Invalid(format!("{}: no .txt, .csv or .log files in this folder", path.display())));
            }
            out.extend(files.into_iter().map(|f| (None, f)));
        } else {
            out.push((name, path));
        }
    }
    if out.is_empty() {
        return Err(DataError::Invalid("no data files given".into()));
    }
    Ok(out)
}

fn stem(path: &Path) -> String {
    path.file_stem().and_then(|s| s.to_str()).unwrap_or("device").to_string()
}

/// Reads every data file in the mapping's format. A table file may hold several devices
/// (its channel names are `device:channel`); other files are one device each.
pub fn load(args: &[String], mapping: &Mapping) -> Result<Vec<Recording>, DataError> {
    let mut recs: Vec<Recording> = Vec::new();
    for (name, path) in expand_data_args(args)? {
        let text = std::fs::read_to_string(&path).map_err(|e| DataError::Io { path: path.clone(), source: e })?;
        let device = name.unwrap_or_else(|| stem(&path));
        let got = match &mapping.format {
            Format::SensorFusion => vec![formats::sensor_fusion(&text, &path, &device)?],
            Format::Csv { time_column, time_scale } => vec![formats::csv_table(&text, &path, &device, time_column, *time_scale)?],
            Format::Table { rate_hz, columns } => formats::whitespace_table(&text, &path, &device, *rate_hz, columns)?,
        };
        for r in got {
            if recs.iter().any(|o| o.device == r.device) {
                return Err(DataError::Invalid(format!("device '{}' appears twice (from {})", r.device, path.display())));
            }
            recs.push(r);
        }
    }
    Ok(recs)
}
