//! `cpggym-server fidelity`: the contact-fidelity suite's table (see
//! `cpggym_env::fidelity` and docs/benchmarks.md, "Contact fidelity").

use anyhow::{Context, Result};
use cpggym_env::fidelity::corpus::{self, CorpusReport};
use cpggym_env::fidelity::{self, SuiteEngine};
use cpggym_env::robot::engine::ContactParams;

/// Arguments of `fidelity`.
#[derive(clap::Args)]
pub struct FidelityArgs {
    /// Engines to run, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [SuiteEngine::Rapier, SuiteEngine::Tree, SuiteEngine::Mujoco])]
    engines: Vec<SuiteEngine>,
    /// Print JSON (`{"cases": [...], "corpus": {...}}`) instead of the table.
    #[arg(long)]
    json: bool,
    /// Python with `mujoco` installed (default $CPGGYM_PYTHON, then python3).
    #[arg(long)]
    python: Option<String>,
    /// Our engines' contact settings: a TOML file with `[rapier]` and `[tree]` tables, as
    /// `[sim.contact]` of an env config (default: the built-in ones).
    #[arg(long)]
    contact: Option<std::path::PathBuf>,
    /// Also replay the gait corpus of this manifest in every engine and report how often
    /// each pair agrees (e.g. `data/corpus/corpus.toml`).
    #[arg(long)]
    corpus: Option<std::path::PathBuf>,
    /// Only the gait corpus, not the scenarios.
    #[arg(long, requires = "corpus")]
    corpus_only: bool,
    /// Also replay the corpus in each engine computed more finely (the tree's sweeps and
    /// rapier's iterations doubled, MuJoCo's step halved) and report how often each agrees
    /// with itself: the most any pair can be expected to agree on these gaits.
    #[arg(long, requires = "corpus")]
    corpus_self: bool,
    /// Replay each gait of the corpus from this many starts (reset seeds 0..N, start joint
    /// angles perturbed by --corpus-noise, the same in every engine) and compare engines
    /// by each gait's consensus: whether it falls from most starts, and its median distance.
    #[arg(long, requires = "corpus", default_value_t = 1)]
    corpus_worlds: usize,
    /// Start perturbation of --corpus-worlds (rad, standard deviation; default 0.002). A
    /// gait whose config randomises friction also draws each start's world.
    #[arg(long, requires = "corpus")]
    corpus_noise: Option<f64>,
}

/// Runs the suite and prints its table or JSON; notes (what could not be run) go to
/// stderr, so the JSON stays clean.
pub fn run(a: FidelityArgs) -> Result<()> {
    let python = a.python.or_else(|| std::env::var("CPGGYM_PYTHON").ok()).unwrap_or_else(|| "python3".into());
    // Each engine once, in the order asked: a repeat would count twice in the push judge.
    let mut engines = a.engines;
    let mut seen = Vec::new();
    engines.retain(|e| {
        if seen.contains(e) {
            false
        } else {
            seen.push(*e);
            true
        }
    });
    let contact = match &a.contact {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let c: ContactParams = toml::from_str(&text)
                .with_context(|| format!("{}: not a contact table", path.display()))?;
            c.validate().with_context(|| path.display().to_string())?;
            c
        }
        None => ContactParams::default(),
    };
    if a.corpus_worlds <= 1 && a.corpus_noise.is_some() {
        anyhow::bail!("--corpus-noise perturbs the starts of --corpus-worlds: give --corpus-worlds 2 or more");
    }
    let corpus_opts = corpus::CorpusOptions {
        self_check: a.corpus_self,
        worlds: a.corpus_worlds,
        reset_noise: a.corpus_noise.unwrap_or(corpus::DEFAULT_RESET_NOISE),
    };
    // Before the scenarios run, not after.
    corpus_opts.validate().map_err(|e| anyhow::anyhow!("--corpus-worlds/--corpus-noise: {e}"))?;
    let mut report = if a.corpus_only {
        fidelity::Report::default()
    } else {
        fidelity::run(&engines, &python, &contact)
    };
    let corpus = match &a.corpus {
        Some(manifest) => Some(corpus::run_with(
            manifest,
            &engines,
            &python,
            &contact,
            &corpus_opts,
            &mut report.notes,
        )?),
        None => None,
    };
    for note in &report.notes {
        eprintln!("fidelity: {note}");
    }
    if a.json {
        // Our engines' contact settings: the tree's friction model is part of what a
        // figure was measured in.
        let out = serde_json::json!({"contact": contact, "cases": report.cases, "corpus": corpus});
        println!(
            "{}",
            serde_json::to_string_pretty(&out).context("writing the JSON")?
        );
        return Ok(());
    }
    println!(
        "contact: tree friction {}, rapier friction {} (sim.contact)",
        format!("{:?}", contact.tree.friction).to_lowercase(),
        format!("{:?}", contact.rapier.friction_model).to_lowercase()
    );
    if !a.corpus_only {
        println!(
            "{:<24} {:<7} {:>10} {:>10} {:>10} {:<5} result",
            "case", "engine", "value", "expected", "tolerance", "unit"
        );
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
    if let Some(c) = corpus {
        print_corpus(&c);
    }
    Ok(())
}

/// The corpus as a table: each gait's outcome per engine, then each pair's agreement.
fn print_corpus(c: &CorpusReport) {
    println!();
    println!(
        "gait corpus: {} gaits from {}",
        c.gaits.len(),
        c.manifest.display()
    );
    if c.worlds > 1 {
        println!(
            "  each from {} starts (joint angles perturbed by {} rad): falls if it falls from most, its median distance",
            c.worlds, c.reset_noise
        );
    }
    for g in &c.gaits {
        let cells: Vec<String> = g
            .outcomes
            .iter()
            .map(|(e, o)| match o.fell_at {
                Some(t) => format!("{}: fell {t:.2} s", e.name()),
                None => format!("{}: {:.2} m", e.name(), o.distance),
            })
            .collect();
        println!("  {:<40} {}", g.name, cells.join("  "));
    }
    println!(
        "{:<16} {:>4} {:>15} {:>9} {:>19}",
        "pair", "n", "fall agreement", "standing", "distance agreement"
    );
    let percent = |d: Option<f64>| d.map_or("-".to_string(), |d| format!("{:.0} %", 100.0 * d));
    for p in &c.pairs {
        println!(
            "{:<16} {:>4} {:>13.0} % {:>9} {:>19}",
            format!("{}-{}", p.a.name(), p.b.name()),
            p.n,
            100.0 * p.fall_agreement,
            p.standing,
            percent(p.distance_agreement)
        );
    }
    for p in &c.self_pairs {
        println!(
            "{:<16} {:>4} {:>13.0} % {:>9} {:>19}  ({})",
            format!("{}-itself", p.engine.name()),
            p.n,
            100.0 * p.fall_agreement,
            p.standing,
            percent(p.distance_agreement),
            p.change
        );
    }
}
