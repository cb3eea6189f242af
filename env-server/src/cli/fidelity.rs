//! `cpggym-server fidelity`: the contact-fidelity suite's table (see
//! `cpggym_env::fidelity` and docs/benchmarks.md, "Contact fidelity").

use anyhow::{Context, Result};
use cpggym_env::fidelity::{self, SuiteEngine};

/// Arguments of `fidelity`.
#[derive(clap::Args)]
pub struct FidelityArgs {
    /// Engines to run, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [SuiteEngine::Rapier, SuiteEngine::Tree, SuiteEngine::Mujoco])]
    engines: Vec<SuiteEngine>,
    /// Print JSON (`{"cases": [...], "corpus": null}`) instead of the table.
    #[arg(long)]
    json: bool,
    /// Python with `mujoco` installed (default $CPGGYM_PYTHON, then python3).
    #[arg(long)]
    python: Option<String>,
}

/// Runs the suite and prints its table or JSON; notes (what could not be run) go to
/// stderr, so the JSON stays clean.
pub fn run(a: FidelityArgs) -> Result<()> {
    let python = a.python.or_else(|| std::env::var("CPGGYM_PYTHON").ok()).unwrap_or_else(|| "python3".into());
    // Each engine once, in the order asked: a repeat would count twice in the push judge.
    let mut engines = a.engines;
    let mut seen = Vec::new();
    engines.retain(|e| if seen.contains(e) { false } else { seen.push(*e); true });
    let report = fidelity::run(&engines, &python);
    for note in &report.notes {
        eprintln!("fidelity: {note}");
    }
    if a.json {
        // The gait corpus (issue 13, part 3) is not built yet: its place is kept, null.
        let out = serde_json::json!({"cases": report.cases, "corpus": null});
        println!("{}", serde_json::to_string_pretty(&out).context("writing the JSON")?);
    } else {
        println!("{:<24} {:<7} {:>10} {:>10} {:>10} {:<5} result", "case", "engine", "value", "expected", "tolerance", "unit");
        for c in &report.cases {
            println!(
                "{:<24} {:<7} {:>10.4} {:>10.4} {:>10.4} {:<5} {}",
                c.name,
                c.engine.name(),
                c.value,
                c.expected,
                c.tolerance,
                c.unit,
                if c.pass { "pass" } else { "FAIL" }
            );
        }
        let passed = report.cases.iter().filter(|c| c.pass).count();
        println!("{passed} of {} cases pass", report.cases.len());
    }
    Ok(())
}
