//! From recordings to per-joint reference signals: find each device's jumps, align the
//! devices on them, cut the walking bouts between jumps, trim the standing, detect the
//! stride period, then low-pass, resample to the CPG step and normalise.

use super::signal::{dominant_period, lowpass_zero_phase, mean_std, normalise, resample, sample_interval};
use super::{DataError, Mapping, Recording, Series};
use serde::Serialize;

const G: f64 = 9.81;

/// What was found on one device.
#[derive(Debug, Clone, Serialize)]
pub struct DeviceInfo {
    /// Device name.
    pub name: String,
    /// Landing times of its jumps (s, on the aligned clock).
    pub landings: Vec<f64>,
    /// Shift applied to its clock (s).
    pub shift: f64,
    /// Largest disagreement of a later landing with the reference device's (s): clock
    /// drift or a misdetected jump shows here.
    pub drift: f64,
}

/// One walking bout: a stretch between two jumps, trimmed to the walking.
#[derive(Debug, Clone, Serialize)]
pub struct Bout {
    /// Start (s, aligned clock).
    pub t0: f64,
    /// Per-joint signals, in [`Reference::joints`] order, normalised, `dt` apart.
    pub signals: Vec<Vec<f64>>,
    /// Stride period detected in this bout (s).
    pub stride_period: f64,
}

/// The reference the CPG is fitted to.
#[derive(Debug, Clone, Serialize)]
pub struct Reference {
    /// Sample step (s): the CPG's step.
    pub dt: f64,
    /// Joint names, in signal order.
    pub joints: Vec<String>,
    /// The walking bouts, in time order.
    pub bouts: Vec<Bout>,
    /// Devices and their jumps.
    pub devices: Vec<DeviceInfo>,
}

impl Reference {
    /// The mean stride period over bouts, weighted by their length (s).
    pub fn stride_period(&self) -> f64 {
        let w: f64 = self.bouts.iter().map(|b| b.signals[0].len() as f64).sum();
        self.bouts.iter().map(|b| b.stride_period * b.signals[0].len() as f64).sum::<f64>() / w.max(1.0)
    }

    /// Seconds of walking in all bouts.
    pub fn seconds(&self) -> f64 {
        self.bouts.iter().map(|b| b.signals[0].len() as f64 * self.dt).sum()
    }
}

/// Flights `(take-off, landing)` of a device: runs of smoothed acceleration magnitude
/// below the free-fall threshold lasting at least `min_flight` s.
pub fn find_jumps(acc: &Series, free_fall_g: f64, min_flight: f64) -> Vec<(f64, f64)> {
    let Some(dt) = sample_interval(acc) else { return Vec::new() };
    // 50 ms centred moving average: one noisy sample neither makes nor breaks a flight.
    let half = ((0.025 / dt).round() as usize).max(1);
    let n = acc.v.len();
    let mut prefix = vec![0.0; n + 1];
    for i in 0..n {
        prefix[i + 1] = prefix[i] + acc.v[i];
    }
    let smooth = |i: usize| {
        let (a, b) = (i.saturating_sub(half), (i + half + 1).min(n));
        (prefix[b] - prefix[a]) / (b - a) as f64
    };
    let thr = free_fall_g * G;
    let mut out = Vec::new();
    let mut start: Option<usize> = None;
    for i in 0..=n {
        let low = i < n && smooth(i) < thr;
        match (low, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                let (t0, t1) = (acc.t[s], acc.t[i - 1]);
                if t1 - t0 >= min_flight {
                    out.push((t0, t1));
                }
                start = None;
            }
            _ => {}
        }
    }
    out
}

fn channel<'a>(recs: &'a [Recording], addr: &str) -> Result<&'a Series, DataError> {
    let (dev, ch) = addr.split_once(':').ok_or_else(|| DataError::Invalid(format!("channel '{addr}' is not device:channel")))?;
    let rec = recs.iter().find(|r| r.device == dev).ok_or_else(|| {
        DataError::Invalid(format!("no device '{dev}' (for {addr}); devices read: {}", recs.iter().map(|r| r.device.as_str()).collect::<Vec<_>>().join(", ")))
    })?;
    rec.channels.get(ch).ok_or_else(|| {
        DataError::Invalid(format!("device '{dev}' has no channel '{ch}'; it has {}", rec.channels.keys().cloned().collect::<Vec<_>>().join(", ")))
    })
}

/// Runs the pipeline: recordings and mapping in, reference signals at `dt` out.
pub fn prepare(mut recs: Vec<Recording>, mapping: &Mapping, dt: f64) -> Result<Reference, DataError> {
    mapping.validate()?;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(DataError::Invalid(format!("resampling step must be > 0, got {dt}")));
    }
    // The devices the mapping uses, by name.
    let mut used: Vec<String> = mapping.joints.iter().filter_map(|j| j.channel.split_once(':').map(|(d, _)| d.to_string())).collect();
    used.sort();
    used.dedup();
    for j in &mapping.joints {
        if let Some((dev, "PITCH")) = j.channel.split_once(':') {
            if let Some(rec) = recs.iter_mut().find(|r| r.device == dev && !r.channels.contains_key("PITCH")) {
                rec.derive_pitch(&mapping.pitch)?;
            }
        }
        channel(&recs, &j.channel)?;
    }
    let reference = mapping.reference_device.clone().unwrap_or_else(|| used[0].clone());
    if !recs.iter().any(|r| r.device == reference) {
        return Err(DataError::Invalid(format!("reference_device '{reference}' was not read")));
    }

    // Jumps of every used device, on its own clock.
    let mut flights: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for d in &used {
        let rec = recs.iter().find(|r| &r.device == d).expect("checked above");
        let f = match rec.acc_magnitude() {
            Some(acc) => find_jumps(&acc, mapping.jump.free_fall_g, mapping.jump.min_flight_s),
            None if used.len() > 1 => {
                return Err(DataError::Invalid(format!("device '{d}' has no ACC.x/y/z channels, so its start jump cannot be found to align it")));
            }
            None => Vec::new(),
        };
        flights.push((d.clone(), f));
    }
    let ref_flights = flights.iter().find(|(d, _)| *d == reference).map(|(_, f)| f.clone()).unwrap_or_default();
    let mut devices = Vec::new();
    if used.len() > 1 {
        if ref_flights.is_empty() {
            return Err(DataError::Invalid(format!("no jump found on the reference device '{reference}': each recording must start with a jump")));
        }
        for (d, f) in &flights {
            if f.len() != ref_flights.len() {
                return Err(DataError::Invalid(format!(
                    "device '{d}' shows {} jumps, the reference device '{reference}' {}: the devices do not cover the same session",
                    f.len(),
                    ref_flights.len()
                )));
            }
        }
    }
    for (d, f) in &flights {
        // The aligned clock reads zero at the first landing.
        let shift = if used.len() > 1 { -f[0].1 } else { f.first().map_or(0.0, |x| -x.1) };
        let r0 = ref_flights.first().map_or(0.0, |x| x.1);
        let drift = f.iter().zip(&ref_flights).map(|(a, b)| (a.1 + shift - (b.1 - r0)).abs()).fold(0.0, f64::max);
        if let Some(rec) = recs.iter_mut().find(|r| &r.device == d) {
            rec.shift(shift);
        }
        devices.push(DeviceInfo { name: d.clone(), landings: f.iter().map(|x| x.1 + shift).collect(), shift, drift });
    }

    // The span every mapped channel covers.
    let mut span = (f64::NEG_INFINITY, f64::INFINITY);
    for j in &mapping.joints {
        let s = channel(&recs, &j.channel)?;
        match (s.t.first(), s.t.last()) {
            (Some(&a), Some(&b)) => span = (span.0.max(a), span.1.min(b)),
            _ => return Err(DataError::Invalid(format!("channel {} is empty", j.channel))),
        }
    }
    // Bouts: landing + margin to the next take-off − margin.
    let m = mapping.jump.margin_s;
    let ref_shift = devices.iter().find(|d| d.name == reference).map_or(0.0, |d| d.shift);
    let flights_aligned: Vec<(f64, f64)> = ref_flights.iter().map(|(a, b)| (a + ref_shift, b + ref_shift)).collect();
    let mut windows = Vec::new();
    if flights_aligned.is_empty() {
        windows.push(span);
    } else {
        for (k, f) in flights_aligned.iter().enumerate() {
            let end = flights_aligned.get(k + 1).map_or(span.1, |n| n.0 - m);
            windows.push((f.1 + m, end));
        }
    }
    let [pmin, pmax] = mapping.stride_range;
    let mut bouts = Vec::new();
    for (a, b) in windows {
        let (a, b) = (a.max(span.0), b.min(span.1));
        let n = ((b - a) / dt).floor() as usize;
        if (n as f64) * dt < 2.0 * pmax {
            continue;
        }
        let mut raw: Vec<Vec<f64>> = Vec::new();
        for j in &mapping.joints {
            let s = channel(&recs, &j.channel)?;
            let x = resample(s, a, dt, n);
            raw.push(lowpass_zero_phase(&x, dt, mapping.lowpass_hz).into_iter().map(|v| v * j.sign).collect());
        }
        let (lo, hi) = active_range(&raw, dt, pmin, mapping.activity_fraction);
        if ((hi - lo) as f64) * dt < 2.0 * pmax {
            continue;
        }
        let signals: Vec<Vec<f64>> = raw.iter().map(|x| normalise(&x[lo..hi])).collect();
        let Some(period) = dominant_period(&signals, dt, pmin, pmax) else { continue };
        bouts.push(Bout { t0: a + lo as f64 * dt, signals, stride_period: period });
    }
    if bouts.is_empty() {
        return Err(DataError::Invalid(format!(
            "no walking bout of at least {:.1} s found between the jumps ({} jumps on '{reference}')",
            2.0 * pmax,
            ref_flights.len()
        )));
    }
    Ok(Reference { dt, joints: mapping.joints.iter().map(|j| j.name.clone()).collect(), bouts, devices })
}

/// The index range where the signals move: their summed moving standard deviation (one
/// shortest stride wide, so standing next to walking stays out) above `fraction` of its
/// peak.
fn active_range(x: &[Vec<f64>], dt: f64, window: f64, fraction: f64) -> (usize, usize) {
    let n = x[0].len();
    let w = ((window / dt) as usize).clamp(2, n);
    let mut act = vec![0.0; n];
    for s in x {
        let (_, total) = mean_std(s);
        if total <= 1e-12 {
            continue;
        }
        for (i, a) in act.iter_mut().enumerate() {
            let lo = i.saturating_sub(w / 2);
            let hi = (lo + w).min(n);
            *a += mean_std(&s[lo..hi]).1 / total;
        }
    }
    let peak = act.iter().cloned().fold(0.0, f64::max);
    let thr = fraction * peak;
    let lo = act.iter().position(|&a| a > thr).unwrap_or(0);
    let hi = act.iter().rposition(|&a| a > thr).map_or(n, |i| i + 1);
    (lo, hi)
}
