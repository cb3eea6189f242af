//! Parsers of the supported data formats. Every error names the file and the line.

use super::{DataError, Recording};
use std::collections::BTreeMap;
use std::path::Path;

fn line_err(path: &Path, line: usize, msg: impl Into<String>) -> DataError {
    DataError::Line { path: path.to_path_buf(), line, msg: msg.into() }
}

fn number(path: &Path, line: usize, field: &str, what: &str) -> Result<f64, DataError> {
    let v: f64 = field.parse().map_err(|_| line_err(path, line, format!("{what}: '{field}' is not a number")))?;
    if !v.is_finite() {
        return Err(line_err(path, line, format!("{what}: '{field}' is not finite")));
    }
    Ok(v)
}

fn push(rec: &mut Recording, name: String, t: f64, v: f64, path: &Path, line: usize) -> Result<(), DataError> {
    let s = rec.channels.entry(name.clone()).or_default();
    if let Some(&last) = s.t.last() {
        if t < last {
            return Err(line_err(path, line, format!("{name}: time goes backwards ({t} s after {last} s)")));
        }
    }
    s.t.push(t);
    s.v.push(v);
    Ok(())
}

/// The Sensor Fusion app's log: `time_ms TAG x y z` per line, fields separated by
/// whitespace or commas. ACC, GYR and MAG become channels `TAG.x/y/z`; other tags are
/// skipped whatever their fields; empty lines and `#` comments are skipped.
pub fn sensor_fusion(text: &str, path: &Path, device: &str) -> Result<Recording, DataError> {
    let mut rec = Recording { device: device.to_string(), channels: BTreeMap::new() };
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = l.split(|c: char| c.is_whitespace() || c == ',').filter(|s| !s.is_empty()).collect();
        if f.len() < 2 {
            return Err(line_err(path, line, format!("expected `time_ms TAG values…`, got '{l}'")));
        }
        let tag = f[1];
        if !matches!(tag, "ACC" | "GYR" | "MAG") {
            continue;
        }
        let t = number(path, line, f[0], "time_ms")? / 1000.0;
        if f.len() != 5 {
            return Err(line_err(path, line, format!("{tag} needs 3 values (x y z), got {}", f.len() - 2)));
        }
        for (axis, field) in ["x", "y", "z"].iter().zip(&f[2..5]) {
            let v = number(path, line, field, &format!("{tag} {axis}"))?;
            push(&mut rec, format!("{tag}.{axis}"), t, v, path, line)?;
        }
    }
    if rec.channels.is_empty() {
        return Err(DataError::Invalid(format!("{}: no ACC, GYR or MAG lines: is this a Sensor Fusion log?", path.display())));
    }
    Ok(rec)
}

/// A CSV file with a header row. The time column is scaled by `time_scale` to seconds;
/// every other column is a channel; an empty cell is an error.
pub fn csv_table(text: &str, path: &Path, device: &str, time_column: &str, time_scale: f64) -> Result<Recording, DataError> {
    let mut rdr = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes());
    let headers = rdr.headers().map_err(|e| line_err(path, 1, format!("header: {e}")))?.clone();
    let tcol = headers
        .iter()
        .position(|h| h == time_column)
        .ok_or_else(|| line_err(path, 1, format!("no time column '{time_column}' in the header ({})", headers.iter().collect::<Vec<_>>().join(", "))))?;
    let mut rec = Recording { device: device.to_string(), channels: BTreeMap::new() };
    for (k, row) in rdr.records().enumerate() {
        let line = k + 2;
        let row = row.map_err(|e| line_err(path, line, e.to_string()))?;
        if row.len() != headers.len() {
            return Err(line_err(path, line, format!("{} fields, the header has {}", row.len(), headers.len())));
        }
        let t = number(path, line, &row[tcol], time_column)? * time_scale;
        for (c, h) in headers.iter().enumerate() {
            if c != tcol {
                let v = number(path, line, &row[c], h)?;
                push(&mut rec, h.to_string(), t, v, path, line)?;
            }
        }
    }
    if rec.channels.values().all(|s| s.t.is_empty()) {
        return Err(DataError::Invalid(format!("{}: no data rows", path.display())));
    }
    Ok(rec)
}

/// Whitespace columns at a fixed rate. `columns` maps channel names to 0-based columns;
/// a name `device:channel` puts the channel on that device, a plain name on `device`.
pub fn whitespace_table(text: &str, path: &Path, device: &str, rate_hz: f64, columns: &BTreeMap<String, usize>) -> Result<Vec<Recording>, DataError> {
    let mut recs: BTreeMap<String, Recording> = BTreeMap::new();
    let mut sample = 0usize;
    let mut seen_data = false;
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = l.split_whitespace().collect();
        if !seen_data && f.iter().any(|s| s.parse::<f64>().is_err()) {
            // A header row of column names.
            seen_data = true;
            continue;
        }
        seen_data = true;
        let t = sample as f64 / rate_hz;
        for (name, &c) in columns {
            let field = f.get(c).ok_or_else(|| line_err(path, line, format!("column {c} ({name}) missing: the row has {} columns", f.len())))?;
            let v = number(path, line, field, name)?;
            let (dev, ch) = name.split_once(':').unwrap_or((device, name.as_str()));
            let rec = recs.entry(dev.to_string()).or_insert_with(|| Recording { device: dev.to_string(), channels: BTreeMap::new() });
            push(rec, ch.to_string(), t, v, path, line)?;
        }
        sample += 1;
    }
    if sample == 0 {
        return Err(DataError::Invalid(format!("{}: no data rows", path.display())));
    }
    Ok(recs.into_values().collect())
}
