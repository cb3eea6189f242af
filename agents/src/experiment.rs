//! Experiments over many GA runs. `seeding` answers the report's question: does a
//! population seeded with a pre-evolved network evolve faster and better than a random
//! one? N runs each, same budgets, independent seeds; every run is an ordinary run folder
//! (so an interrupted experiment resumes where it stopped).

use crate::ga::GenerationStats;
use crate::run::{read_best, Run, RunConfig};
use cpggym_env::EnvConfig;
use crate::stats::{mann_whitney, summary, MannWhitney, Summary};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The seeding experiment's settings (`experiment.toml` in its folder).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeedingConfig {
    /// The run config both groups share; run k of either group uses GA seed
    /// `base.ga.seed + k`.
    pub base: RunConfig,
    /// Runs per group.
    pub runs: usize,
    /// The pre-evolved genome (`best.json` of `cpggym-ga preevolve`).
    pub seed_genome: PathBuf,
    /// Share of the seeded group's initial population that is the seed and its mutants
    /// (the rest is random, like the other group's). Default 0.5.
    pub seeded_fraction: f64,
    /// Fitness threshold for "generations to reach"; `None`: the pooled median of the
    /// runs' final best fitness, fixed after all runs.
    pub threshold: Option<f64>,
}

/// The settings that say what a gene means: a seed genome is only the same network
/// where these agree.
const GENOME_KEYS: [&str; 7] = ["dof", "genome", "genome_ranges", "input_model", "tonic", "gain", "cpg_dt"];

fn seed_env(path: &Path) -> Result<toml::Table> {
    let b = read_best(path)?;
    let env = EnvConfig::from_recorded_toml(&b.env_config).map_err(|e| anyhow::anyhow!("env config in {}: {e}", path.display()))?;
    Ok(toml::Table::try_from(&env)?)
}

impl SeedingConfig {
    /// Takes the genome settings (dof, genome kind and ranges, input model, tonic, gain,
    /// CPG step) from the seed genome wherever the base config does not set them, so
    /// that both groups search the space the seed lives in.
    pub fn adopt_seed_genome_settings(&mut self) -> Result<()> {
        let seed = seed_env(&self.seed_genome)?;
        for k in GENOME_KEYS {
            let set = self.base.env.keys().any(|o| o == k || o.starts_with(&format!("{k}.")));
            if !set {
                if let Some(v) = seed.get(k) {
                    self.base.env.insert(k.to_string(), v.clone());
                }
            }
        }
        Ok(())
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        self.base.validate()?;
        let ours = toml::Table::try_from(&self.base.env_config()?)?;
        let seed = seed_env(&self.seed_genome)?;
        let differ: Vec<&str> = GENOME_KEYS.iter().copied().filter(|k| ours.get(*k) != seed.get(*k)).collect();
        if !differ.is_empty() {
            bail!(
                "the seed genome {} was made for other genome settings ({}): its genes would mean another network here",
                self.seed_genome.display(),
                differ.join(", ")
            );
        }
        if self.runs < 2 || self.runs > 200 {
            bail!("runs must be in 2..=200, got {}", self.runs);
        }
        if !(self.seeded_fraction > 0.0 && self.seeded_fraction <= 1.0) {
            bail!("seeded_fraction must be in (0, 1], got {}", self.seeded_fraction);
        }
        Ok(())
    }

    fn run_config(&self, seeded: bool, k: usize) -> RunConfig {
        let mut c = self.base.clone();
        c.ga.seed = self.base.ga.seed.wrapping_add(k as u64);
        if seeded {
            c.seed_genomes = vec![self.seed_genome.clone()];
            let share = ((c.ga.population as f64 * self.seeded_fraction).round() as usize).clamp(1, c.ga.population);
            c.ga.seed_mutants = share - 1;
        } else {
            c.seed_genomes.clear();
            c.ga.seed_mutants = 0;
        }
        c
    }
}

/// One run's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct RunOutcome {
    /// `random` or `seeded`.
    pub group: String,
    /// Run index.
    pub index: usize,
    /// GA seed.
    pub ga_seed: u64,
    /// Best fitness at the end.
    pub final_best: f64,
    /// Best fitness of the initial population.
    pub initial_best: f64,
    /// First generation whose best reached the threshold.
    pub generations_to_threshold: Option<usize>,
    /// Simulated seconds spent until then.
    pub sim_seconds_to_threshold: Option<f64>,
}

/// One group's statistics.
#[derive(Debug, Clone, Serialize)]
pub struct GroupStats {
    /// Final best fitness.
    pub final_best: Summary,
    /// Initial best fitness.
    pub initial_best: Summary,
    /// Runs that reached the threshold.
    pub reached: usize,
    /// Generations to the threshold, a run that never reached it counted as budget + 1.
    pub generations_to_threshold: Summary,
    /// Simulated seconds to the threshold, of the runs that reached it.
    pub sim_seconds_to_threshold: Summary,
}

/// The experiment's report (`summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct SeedingReport {
    /// Threshold used.
    pub threshold: f64,
    /// Generations of every run.
    pub generations: usize,
    /// Every run.
    pub runs: Vec<RunOutcome>,
    /// Random-start group.
    pub random: GroupStats,
    /// Seeded group.
    pub seeded: GroupStats,
    /// Seeded vs random on final best fitness (effect > 0.5: seeded better).
    pub test_final_best: MannWhitney,
    /// Seeded vs random on generations to threshold (effect < 0.5: seeded faster).
    pub test_generations: MannWhitney,
}

fn group_stats(outs: &[&RunOutcome], generations: usize) -> GroupStats {
    let fin: Vec<f64> = outs.iter().map(|o| o.final_best).collect();
    let ini: Vec<f64> = outs.iter().map(|o| o.initial_best).collect();
    let gens: Vec<f64> = outs.iter().map(|o| o.generations_to_threshold.map_or(generations as f64 + 1.0, |g| g as f64)).collect();
    let sims: Vec<f64> = outs.iter().filter_map(|o| o.sim_seconds_to_threshold).collect();
    GroupStats {
        final_best: summary(&fin),
        initial_best: summary(&ini),
        reached: outs.iter().filter(|o| o.generations_to_threshold.is_some()).count(),
        generations_to_threshold: summary(&gens),
        sim_seconds_to_threshold: summary(&sims),
    }
}

/// Runs (or resumes) the experiment in `dir` and writes `summary.json`, `summary.md` and
/// `curves.svg`.
pub fn seeding(cfg: &SeedingConfig, dir: &Path) -> Result<SeedingReport> {
    cfg.validate()?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let cfg_path = dir.join("experiment.toml");
    if cfg_path.exists() {
        let old: SeedingConfig = toml::from_str(&std::fs::read_to_string(&cfg_path)?).with_context(|| format!("reading {}", cfg_path.display()))?;
        if &old != cfg {
            bail!("{} holds an experiment with other settings: pick another --out", dir.display());
        }
    } else {
        std::fs::write(&cfg_path, toml::to_string(cfg)?).with_context(|| format!("writing {}", cfg_path.display()))?;
    }
    // Interleaved, so that a stopped experiment has balanced groups so far.
    let mut histories: Vec<(bool, usize, u64, Vec<GenerationStats>)> = Vec::new();
    for k in 0..cfg.runs {
        for seeded in [false, true] {
            let name = format!("{}-{k:02}", if seeded { "seeded" } else { "random" });
            let rd = dir.join(&name);
            let rc = cfg.run_config(seeded, k);
            let mut run = if rd.join("checkpoint.json").exists() { Run::open(&rd)? } else { Run::create(&rd, rc.clone())? };
            if run.cfg != rc {
                bail!("{} was started with other settings", rd.display());
            }
            run.run_to_end().with_context(|| format!("run {name}"))?;
            let last = run.state.history.last().cloned();
            eprintln!(
                "{name}: best {:.5} after {} generations",
                last.as_ref().map_or(f64::NAN, |r| r.best),
                run.state.generation
            );
            histories.push((seeded, k, rc.ga.seed, run.state.history.clone()));
        }
    }
    let generations = cfg.base.ga.generations;
    let threshold = cfg.threshold.unwrap_or_else(|| {
        let finals: Vec<f64> = histories.iter().filter_map(|h| h.3.last().map(|r| r.best)).collect();
        summary(&finals).median
    });
    let runs: Vec<RunOutcome> = histories
        .iter()
        .map(|(seeded, k, seed, h)| {
            let hit = h.iter().find(|r| r.best >= threshold);
            RunOutcome {
                group: if *seeded { "seeded" } else { "random" }.into(),
                index: *k,
                ga_seed: *seed,
                final_best: h.last().map_or(f64::NAN, |r| r.best),
                initial_best: h.first().map_or(f64::NAN, |r| r.best),
                generations_to_threshold: hit.map(|r| r.generation),
                sim_seconds_to_threshold: hit.map(|r| r.sim_seconds),
            }
        })
        .collect();
    let r: Vec<&RunOutcome> = runs.iter().filter(|o| o.group == "random").collect();
    let s: Vec<&RunOutcome> = runs.iter().filter(|o| o.group == "seeded").collect();
    let val = |v: &[&RunOutcome], f: &dyn Fn(&RunOutcome) -> f64| v.iter().map(|o| f(o)).collect::<Vec<f64>>();
    let gens = |o: &RunOutcome| o.generations_to_threshold.map_or(generations as f64 + 1.0, |g| g as f64);
    let report = SeedingReport {
        threshold,
        generations,
        random: group_stats(&r, generations),
        seeded: group_stats(&s, generations),
        test_final_best: mann_whitney(&val(&s, &|o| o.final_best), &val(&r, &|o| o.final_best)),
        test_generations: mann_whitney(&val(&s, &gens), &val(&r, &gens)),
        runs,
    };
    std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&report)?)?;
    std::fs::write(dir.join("summary.md"), markdown(&report))?;
    plot_curves(&dir.join("curves.svg"), &histories)?;
    Ok(report)
}

/// The report as a Markdown table.
pub fn markdown(r: &SeedingReport) -> String {
    let f = |s: &Summary| format!("{:.4} ± {:.4} (median {:.4})", s.mean, s.ci95, s.median);
    let g = |s: &Summary| format!("{:.1} ± {:.1} (median {:.1})", s.mean, s.ci95, s.median);
    let mut out = String::new();
    out.push_str(&format!("Threshold: best fitness ≥ {:.4}. Budget: {} generations. Mean ± 95 % CI.\n\n", r.threshold, r.generations));
    out.push_str("| | random start | seeded with the pre-evolved network |\n|---|---|---|\n");
    out.push_str(&format!("| runs | {} | {} |\n", r.random.final_best.n, r.seeded.final_best.n));
    out.push_str(&format!("| initial best fitness | {} | {} |\n", f(&r.random.initial_best), f(&r.seeded.initial_best)));
    out.push_str(&format!("| final best fitness | {} | {} |\n", f(&r.random.final_best), f(&r.seeded.final_best)));
    out.push_str(&format!("| runs reaching the threshold | {} | {} |\n", r.random.reached, r.seeded.reached));
    out.push_str(&format!(
        "| generations to threshold (not reached = {}) | {} | {} |\n",
        r.generations + 1,
        g(&r.random.generations_to_threshold),
        g(&r.seeded.generations_to_threshold)
    ));
    out.push_str(&format!(
        "| simulated s to threshold (runs that reached it) | {} | {} |\n\n",
        g(&r.random.sim_seconds_to_threshold),
        g(&r.seeded.sim_seconds_to_threshold)
    ));
    let t = |m: &MannWhitney| format!("U = {:.1}, p = {:.4} ({}), P(seeded > random) = {:.2}", m.u, m.p, if m.exact { "exact" } else { "normal approx." }, m.effect);
    out.push_str(&format!("Mann–Whitney, final best fitness: {}.\n\n", t(&r.test_final_best)));
    out.push_str(&format!("Mann–Whitney, generations to threshold: {}.\n", t(&r.test_generations)));
    out
}

/// Mean best fitness per generation of each group, with a 95 % CI band.
fn plot_curves(path: &Path, h: &[(bool, usize, u64, Vec<GenerationStats>)]) -> Result<()> {
    use plotters::prelude::*;
    let gens = h.iter().map(|x| x.3.len()).min().unwrap_or(0);
    if gens == 0 {
        return Ok(());
    }
    let band = |seeded: bool| -> Vec<(f64, f64, f64)> {
        (0..gens)
            .map(|g| {
                let v: Vec<f64> = h.iter().filter(|x| x.0 == seeded).map(|x| x.3[g].best).collect();
                let s = summary(&v);
                (s.mean, s.mean - s.ci95, s.mean + s.ci95)
            })
            .collect()
    };
    let (r, s) = (band(false), band(true));
    // Non-finite values (a run whose every genome diverged) would break the axes.
    let finite = |x: &&(f64, f64, f64)| x.0.is_finite() && x.1.is_finite() && x.2.is_finite();
    let lo = r.iter().chain(&s).filter(finite).map(|x| x.1).fold(f64::INFINITY, f64::min);
    let hi = r.iter().chain(&s).filter(finite).map(|x| x.2).fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if lo.is_finite() && hi.is_finite() && hi > lo { (lo, hi) } else { (0.0, 1.0) };
    let r: Vec<(f64, f64, f64)> = r.into_iter().map(|x| if finite(&&x) { x } else { (lo, lo, lo) }).collect();
    let s: Vec<(f64, f64, f64)> = s.into_iter().map(|x| if finite(&&x) { x } else { (lo, lo, lo) }).collect();
    let tmp = path.with_extension("svg.tmp");
    {
        let root = SVGBackend::new(&tmp, (800, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        let mut chart = ChartBuilder::on(&root)
            .caption("best fitness per generation: mean and 95 % CI", ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..(gens - 1).max(1) as f64, lo..hi + (hi - lo) * 0.05)
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        chart.configure_mesh().x_desc("generation").y_desc("best fitness").draw().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        for (data, color, label) in [(&r, BLUE, "random start"), (&s, RED, "seeded")] {
            let mut poly: Vec<(f64, f64)> = data.iter().enumerate().map(|(g, x)| (g as f64, x.2)).collect();
            poly.extend(data.iter().enumerate().rev().map(|(g, x)| (g as f64, x.1)));
            chart.draw_series(std::iter::once(Polygon::new(poly, color.mix(0.2)))).map_err(|e| anyhow::anyhow!("plot: {e}"))?;
            chart
                .draw_series(LineSeries::new(data.iter().enumerate().map(|(g, x)| (g as f64, x.0)), color))
                .map_err(|e| anyhow::anyhow!("plot: {e}"))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        chart.configure_series_labels().border_style(BLACK).position(SeriesLabelPosition::LowerRight).draw().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        root.present().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    }
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
