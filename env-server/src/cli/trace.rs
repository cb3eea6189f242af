//! `cpggym-server cpg-trace`: a CSV trace of a CPG network, no physics.

use anyhow::{bail, Context, Result};
use cpggym_env::cpg::{CpgParams, InputModel, Network, Tonic};
use std::io::Write;
use std::path::PathBuf;

/// Options of `cpg-trace`.
#[derive(Debug, clap::Args)]
pub struct TraceArgs {
    /// Number of oscillators.
    #[arg(long, default_value_t = 1)]
    pub oscillators: usize,
    /// Simulated seconds.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Euler step (s).
    #[arg(long, default_value_t = 0.01)]
    pub dt: f64,
    /// Coupling input model.
    #[arg(long, value_enum, default_value_t = InputModel::Liu, hide_possible_values = true)]
    pub input_model: InputModel,
    /// CSV file with the n × n coupling matrix a_ij (row i hears column j); zero if absent.
    #[arg(long)]
    pub coupling: Option<PathBuf>,
    /// Constant tonic input u0.
    #[arg(long, default_value_t = 1.0)]
    pub tonic: f64,
    /// Oscillating tonic input: amplitude and frequency (Hz), e.g. `0.5,1.5`.
    #[arg(long, value_name = "AMP,HZ")]
    pub tonic_osc: Option<String>,
    /// Output file (default: standard output).
    #[arg(long, short)]
    pub out: Option<PathBuf>,
}

/// Parses an `n × n` CSV matrix; errors name the line.
pub fn read_matrix(text: &str, n: usize) -> Result<Vec<f64>> {
    let mut m = Vec::with_capacity(n * n);
    let mut rows = 0;
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let row: Vec<f64> = line
            .split(',')
            .map(|c| c.trim().parse::<f64>().with_context(|| format!("line {}: `{}` is not a number", i + 1, c.trim())))
            .collect::<Result<_>>()?;
        if row.len() != n {
            bail!("line {}: {} columns, expected {n}", i + 1, row.len());
        }
        if let Some(v) = row.iter().find(|v| !v.is_finite()) {
            bail!("line {}: {v} is not finite", i + 1);
        }
        m.extend(row);
        rows += 1;
    }
    if rows != n {
        bail!("{rows} rows, expected {n}");
    }
    Ok(m)
}

/// Runs the command.
pub fn run(a: TraceArgs) -> Result<()> {
    if a.oscillators == 0 || a.oscillators > 1000 {
        bail!("--oscillators must be 1..=1000");
    }
    if !(a.dt > 0.0 && a.dt.is_finite() && a.seconds >= 0.0 && a.seconds.is_finite()) {
        bail!("--dt must be positive and --seconds non-negative");
    }
    let n = a.oscillators;
    let mut params = CpgParams::uncoupled(n, 1.0);
    params.input_model = a.input_model;
    let tonic = match &a.tonic_osc {
        None => Tonic::constant(a.tonic),
        Some(s) => {
            let parts: Vec<&str> = s.split(',').collect();
            let [amp, hz] = parts.as_slice() else { bail!("--tonic-osc wants AMP,HZ, got `{s}`") };
            let amp: f64 = amp.trim().parse().with_context(|| format!("--tonic-osc amplitude `{amp}`"))?;
            let hz: f64 = hz.trim().parse().with_context(|| format!("--tonic-osc frequency `{hz}`"))?;
            Tonic::oscillating(a.tonic, amp, hz)
        }
    };
    params.tonic = vec![tonic; n];
    if let Some(path) = &a.coupling {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        params.coupling = read_matrix(&text, n).with_context(|| format!("coupling matrix {}", path.display()))?;
    }
    let mut net = Network::new(params)?;
    let mut out: Box<dyn Write> = match &a.out {
        Some(p) => Box::new(std::io::BufWriter::new(std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?)),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    };
    let header: Vec<String> = std::iter::once("t".to_string()).chain((0..n).map(|i| format!("o{i}"))).collect();
    writeln!(out, "{}", header.join(","))?;
    let steps = (a.seconds / a.dt).round() as u64;
    // Row k is the state after k Euler steps (row 0: the initial state).
    for k in 0..=steps {
        let mut line = format!("{}", k as f64 * a.dt);
        for o in net.outputs() {
            line.push(',');
            line.push_str(&o.to_string());
        }
        writeln!(out, "{line}")?;
        if k < steps {
            net.step(a.dt);
        }
    }
    out.flush()?;
    Ok(())
}
