//! Pre-evolution: fit the CPG network's oscillator outputs to human reference signals,
//! with no physics, so that a later GA run on the robot can start from it.
//!
//! Each mapped joint's oscillator output `o_j(t)` (after a transient) is compared with
//! its reference. The gain and offset genes map the output to radians on the robot,
//! which an accelerometer cannot tell, so they are not fitted: the result carries them
//! at zero (the environment's default gain, no offset). Amplitude is fitted in closed
//! form where a fitness needs it (`nrmse`).

use crate::gaitdata::signal::{dominant_period, mean_std};
use crate::gaitdata::Reference;
use crate::ga::{Evaluation, GaConfig, GaState};
use anyhow::{bail, Context, Result};
use cpggym_env::cpg::{CpgParams, GenomeKind, GenomeLayout, Network};
use cpggym_env::EnvConfig;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How well a network fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
#[value(rename_all = "snake_case")]
pub enum PreFitness {
    /// The report's: the lowest absolute correlation over joints, at zero lag. Blind to
    /// sign, so an anti-phase joint scores as well as an in-phase one.
    MinAbsCorr,
    /// Mean correlation over joints, at zero lag.
    MeanCorr,
    /// Mean correlation at the best common time shift (up to one stride): the CPG's
    /// start phase is arbitrary, the joints' phases relative to each other are not.
    #[default]
    PhaseFree,
    /// 1 − mean normalised RMS error after a closed-form non-negative gain and offset per
    /// joint, at the best common shift: amplitude is matched, and a joint that is out of
    /// phase cannot be rescued by a negative gain.
    Nrmse,
}

/// How the genome is searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
#[value(rename_all = "snake_case")]
pub enum Strategy {
    /// One GA over the whole genome.
    #[default]
    Joint,
    /// The report's suggestion: first each joint's own oscillator alone (phase-free,
    /// uncoupled), then the whole network seeded with those oscillators and zero
    /// coupling. Needs the `full` genome.
    Independent,
}

/// Pre-evolution settings (`config.toml` of a pre-evolution run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PreConfig {
    /// Environment preset whose network is fitted. Default `bioloid8-arm`.
    pub preset: String,
    /// Overrides of the preset (as `make` kwargs). Default `genome = "full"` and
    /// `genome_ranges.tau_octaves = 2`: human strides (0.8–1.2 s) are about half the
    /// Table 1 oscillator's frequency, at the very edge of a one-octave range.
    pub env: toml::Table,
    /// Fitness. Default `phase_free`.
    pub fitness: PreFitness,
    /// Search strategy. Default `joint`.
    pub strategy: Strategy,
    /// GA settings. Defaults: population 40, 150 generations, tournaments of 3, two
    /// elites, 5 % of genes mutated with σ 0.2.
    pub ga: GaConfig,
    /// Generations of each per-joint search in the `independent` strategy. Default 150.
    pub joint_generations: usize,
    /// Generations of a final fine-grained search around the best (σ / 4, every gene
    /// mutated with probability 0.1, seeded with the best and its mutants). Default 150.
    pub polish_generations: usize,
    /// Independent restarts of the network search (main search and polish), the best
    /// kept. Default 4: the coupled search is multimodal, and one run's result depends
    /// on its seed far more than on its length (measured on the shipped data with one
    /// restart: mean correlation 0.84–0.92 over seeds 1–3; session 2 found runs 5×
    /// longer no better).
    pub restarts: usize,
    /// CPG time run before the comparison starts (s). Default 3.
    pub transient_s: f64,
    /// Longest stretch of each bout compared (s). Default 12.
    pub window_s: f64,
}

impl Default for PreConfig {
    fn default() -> Self {
        let mut env = toml::Table::new();
        env.insert("genome".into(), toml::Value::String("full".into()));
        env.insert("genome_ranges.tau_octaves".into(), toml::Value::Float(2.0));
        let ga = GaConfig { population: 40, generations: 150, tournament_size: 3, elitism: 2, mutation_prob: 0.05, mutation_sigma: 0.2, ..GaConfig::default() };
        Self { preset: "bioloid8-arm".into(), env, fitness: PreFitness::default(), strategy: Strategy::default(), ga, joint_generations: 150, polish_generations: 150, restarts: 4, transient_s: 3.0, window_s: 12.0 }
    }
}

impl PreConfig {
    /// The environment config whose network is fitted.
    pub fn env_config(&self) -> Result<EnvConfig> {
        let base = EnvConfig::preset(&self.preset)?;
        base.with_overrides(&self.env).map_err(|e| anyhow::anyhow!("env: {e}"))
    }

    /// Checks every section.
    pub fn validate(&self) -> Result<()> {
        self.ga.validate()?;
        let env = self.env_config()?;
        if self.strategy == Strategy::Independent && env.genome != GenomeKind::Full {
            bail!("the independent strategy fits each oscillator's own parameters: set env genome = \"full\"");
        }
        if !(1..=100).contains(&self.restarts) {
            bail!("restarts must be in [1, 100], got {}", self.restarts);
        }
        if !(self.transient_s >= 0.0 && self.transient_s <= 60.0) {
            bail!("transient_s must be in [0, 60], got {}", self.transient_s);
        }
        if !(self.window_s >= 1.0 && self.window_s <= 600.0) {
            bail!("window_s must be in [1, 600], got {}", self.window_s);
        }
        Ok(())
    }
}

/// A network's fit, joint by joint.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Fit {
    /// The fitness value.
    pub fitness: f64,
    /// Mean over joints of the correlation at the best common shift, averaged over bouts.
    pub mean_corr: f64,
    /// Lowest joint correlation at that shift.
    pub min_corr: f64,
    /// Per-joint correlation (reference order), averaged over bouts.
    pub corr: Vec<f64>,
    /// Per-joint normalised RMS error after the closed-form gain and offset.
    pub nrmse: Vec<f64>,
    /// Per-joint closed-form gain (reference units per unit of oscillator output), first bout.
    pub gain: Vec<f64>,
    /// Best common shift per bout (s).
    pub shift: Vec<f64>,
    /// Whether the network's state stayed finite.
    pub finite: bool,
}

/// Scores networks against a reference.
pub struct Fitter {
    layout: GenomeLayout,
    reference: Reference,
    /// Oscillator of each reference joint.
    osc: Vec<usize>,
    fitness: PreFitness,
    dt: f64,
    transient: usize,
    /// Compared length of each bout.
    lens: Vec<usize>,
    max_shift: usize,
}

fn layout_of(env: &EnvConfig) -> Result<(GenomeLayout, Vec<String>)> {
    let e = cpggym_env::Env::new(env.clone())?;
    Ok((e.genome_layout().clone(), e.joint_names()))
}

impl Fitter {
    /// A fitter of `layout`'s networks (oscillators named `joints`) to `reference`.
    pub fn new(layout: GenomeLayout, joints: &[String], reference: Reference, fitness: PreFitness, cpg_dt: f64, transient_s: f64, window_s: f64) -> Result<Self> {
        if (reference.dt - cpg_dt).abs() > 1e-12 {
            bail!("reference sampled every {} s, the CPG steps {} s", reference.dt, cpg_dt);
        }
        let osc = reference
            .joints
            .iter()
            .map(|j| joints.iter().position(|n| n == j).with_context(|| format!("mapped joint {j} is not driven here (driven: {})", joints.join(", "))))
            .collect::<Result<Vec<_>>>()?;
        let window = (window_s / cpg_dt).round() as usize;
        let lens = reference.bouts.iter().map(|b| b.signals[0].len().min(window)).collect();
        let max_shift = match fitness {
            PreFitness::MinAbsCorr | PreFitness::MeanCorr => 0,
            PreFitness::PhaseFree | PreFitness::Nrmse => (reference.stride_period() * 1.1 / cpg_dt).ceil() as usize,
        };
        Ok(Self { layout, reference, osc, fitness, dt: cpg_dt, transient: (transient_s / cpg_dt).round() as usize, lens, max_shift })
    }

    /// Genome layout being fitted.
    pub fn layout(&self) -> &GenomeLayout {
        &self.layout
    }

    /// The reference.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// Oscillator outputs of `params` for the fitted joints, from the transient on, or
    /// `None` if the network diverges.
    pub fn outputs(&self, params: &CpgParams) -> Option<Vec<Vec<f64>>> {
        let mut net = Network::new(params.clone()).ok()?;
        let len = self.lens.iter().copied().max().unwrap_or(0) + self.max_shift;
        let mut out = vec![Vec::with_capacity(len); self.osc.len()];
        for k in 0..self.transient + len {
            net.step(self.dt);
            if k >= self.transient {
                for (o, &i) in out.iter_mut().zip(&self.osc) {
                    o.push(net.output(i));
                }
            }
        }
        // A network whose outputs run away is diverging even while its state is still
        // finite; its sums of squares would overflow into NaN correlations.
        let bounded = out.iter().all(|o| o.iter().all(|v| v.abs() < 1e6));
        (net.is_finite() && bounded).then_some(out)
    }

    /// The fit of a genome.
    pub fn score(&self, genes: &[f64]) -> Fit {
        let Ok(params) = self.layout.decode(genes) else { return Fit::default() };
        let Some(y) = self.outputs(&params) else { return Fit { fitness: -1.0, ..Fit::default() } };
        let fit = self.score_outputs(&y);
        if fit.fitness.is_finite() {
            fit
        } else {
            Fit { fitness: -1.0, finite: false, ..fit }
        }
    }

    /// The fit of given outputs (fitted joints × samples from the transient on).
    pub fn score_outputs(&self, y: &[Vec<f64>]) -> Fit {
        let nj = self.osc.len();
        let mut fit = Fit { corr: vec![0.0; nj], nrmse: vec![0.0; nj], gain: vec![0.0; nj], finite: true, ..Fit::default() };
        let mut fitness = 0.0;
        for (b, bout) in self.reference.bouts.iter().enumerate() {
            let l = self.lens[b];
            // corr[s][j]
            let mut best: Option<(usize, Vec<f64>, f64)> = None;
            for s in 0..=self.max_shift {
                let c: Vec<f64> = (0..nj).map(|j| corr_normalised_ref(&bout.signals[j][..l], &y[j][s..s + l])).collect();
                let m = c.iter().sum::<f64>() / nj as f64;
                if best.as_ref().is_none_or(|(_, _, bm)| m > *bm) {
                    best = Some((s, c, m));
                }
            }
            let (s, c, m) = best.expect("at least one shift");
            let nrmse: Vec<f64> = c.iter().map(|&r| (1.0 - r.max(0.0).powi(2)).sqrt()).collect();
            fitness += match self.fitness {
                PreFitness::MinAbsCorr => c.iter().map(|r| r.abs()).fold(f64::INFINITY, f64::min),
                PreFitness::MeanCorr | PreFitness::PhaseFree => m,
                PreFitness::Nrmse => 1.0 - nrmse.iter().sum::<f64>() / nj as f64,
            };
            for j in 0..nj {
                fit.corr[j] += c[j];
                fit.nrmse[j] += nrmse[j];
            }
            if b == 0 {
                for j in 0..nj {
                    let (_, sy) = mean_std(&y[j][s..s + l]);
                    fit.gain[j] = if sy > 1e-12 { c[j].max(0.0) / sy } else { 0.0 };
                }
            }
            fit.shift.push(s as f64 * self.dt);
        }
        let nb = self.reference.bouts.len() as f64;
        for j in 0..nj {
            fit.corr[j] /= nb;
            fit.nrmse[j] /= nb;
        }
        fit.fitness = fitness / nb;
        fit.mean_corr = fit.corr.iter().sum::<f64>() / nj as f64;
        fit.min_corr = fit.corr.iter().cloned().fold(f64::INFINITY, f64::min);
        fit
    }

    /// The period (s) of the first fitted oscillator's output.
    pub fn cpg_period(&self, genes: &[f64]) -> Option<f64> {
        let params = self.layout.decode(genes).ok()?;
        let y = self.outputs(&params)?;
        dominant_period(&y[..1], self.dt, 0.2, 4.0)
    }
}

/// Pearson correlation of a reference window with a signal, clamped to [−1, 1]; 0 when
/// the signal is flat (a dead oscillator must not score by round-off).
fn corr_normalised_ref(r: &[f64], y: &[f64]) -> f64 {
    let n = r.len() as f64;
    let (mut sr, mut srr, mut sy, mut syy, mut sry) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (a, b) in r.iter().zip(y) {
        sr += a;
        srr += a * a;
        sy += b;
        syy += b * b;
        sry += a * b;
    }
    let (mr, my) = (sr / n, sy / n);
    let var_r = srr / n - mr * mr;
    let var_y = syy / n - my * my;
    if var_r <= 1e-12 || var_y <= 1e-9 * (1.0 + my * my) {
        return 0.0;
    }
    ((sry / n - mr * my) / (var_r * var_y).sqrt()).clamp(-1.0, 1.0)
}

/// The genes a pre-evolution leaves at zero: gain and offset of each oscillator.
fn zero_amplitude_genes(layout: &GenomeLayout, genes: &mut [f64]) {
    if layout.kind == GenomeKind::Full {
        let w = layout.n * (layout.n - 1);
        for i in 0..layout.n {
            genes[w + 6 * i + 4] = 0.0;
            genes[w + 6 * i + 5] = 0.0;
        }
    }
}

/// A finished pre-evolution.
pub struct PreResult {
    /// The best genome (gain and offset genes at zero).
    pub genome: Vec<f64>,
    /// Its fit.
    pub fit: Fit,
    /// History of the final GA.
    pub history: Vec<crate::ga::GenerationStats>,
    /// The environment config it is a genome of.
    pub env: EnvConfig,
    /// Gene names.
    pub names: Vec<String>,
    /// Period of the fitted network (s).
    pub cpg_period: Option<f64>,
    /// Phase-free correlation each joint's oscillator reached alone (`independent`).
    pub joint_alone: Vec<f64>,
    /// Best fitness of each restart of the network search (the result is the best).
    pub restart_fitness: Vec<f64>,
    /// Network evaluations in all: per-joint searches and every restart (the history
    /// counts the winning restart's only).
    pub evaluations: u64,
}

fn evolve(cfg: &GaConfig, fitter: &Fitter, seeds: &[Vec<f64>]) -> GaState {
    evolve_with(cfg, fitter.layout().len(), seeds, |x| fitter.score(x).fitness)
}

fn evolve_with(cfg: &GaConfig, len: usize, seeds: &[Vec<f64>], score: impl Fn(&[f64]) -> f64 + Sync) -> GaState {
    let mut eval = |g: &[Vec<f64>]| -> Vec<Evaluation> { g.par_iter().map(|x| Evaluation { fitness: score(x), sim_seconds: 0.0 }).collect() };
    let mut st = GaState::initial(cfg, len, seeds, &mut eval, 0.0);
    while st.generation < cfg.generations {
        st.next_generation(cfg, &mut eval);
    }
    st
}

/// One network search: the GA from `seeds`, then the polish around its best, as one
/// history.
fn network_search(cfg: &PreConfig, ga: &GaConfig, fitter: &Fitter, seeds: &[Vec<f64>], lock_oscillators: bool) -> GaState {
    let mut st = match (lock_oscillators, seeds.first()) {
        (true, Some(seed)) => {
            // The couplings alone first, each oscillator held as fitted: mutating an
            // oscillator's own genes moves it off a waveform its own search found in a
            // narrow region, so a joint search over everything mostly loses it again.
            let w = fitter.layout().n * (fitter.layout().n - 1);
            let compose = |c: &[f64]| -> Vec<f64> {
                let mut g = seed.clone();
                g[..w].copy_from_slice(c);
                g
            };
            let mut st = evolve_with(&GaConfig { seed_mutants: 0, ..ga.clone() }, w, &[vec![0.0; w]], |c| fitter.score(&compose(c)).fitness);
            st.population = st.population.iter().map(|c| compose(c)).collect();
            st
        }
        _ => evolve(ga, fitter, seeds),
    };
    if cfg.polish_generations > 0 {
        let best = st.best().0.to_vec();
        let polish = GaConfig {
            generations: cfg.polish_generations,
            mutation_sigma: ga.mutation_sigma / 4.0,
            mutation_prob: 0.1,
            seed_mutants: ga.population / 2,
            seed: ga.seed.wrapping_add(1000),
            ..ga.clone()
        };
        let p = evolve(&polish, fitter, &[best]);
        // One history: the polish's generations continue the main search's.
        let (g0, e0) = (st.generation, st.evaluations);
        for mut row in p.history.into_iter().skip(1) {
            row.generation += g0;
            row.evaluations += e0;
            st.history.push(row);
        }
        st.population = p.population;
        st.fitness = p.fitness;
        st.generation += p.generation;
        st.evaluations += p.evaluations;
    }
    st
}

/// Runs the pre-evolution of `cfg` against `reference`.
pub fn run(cfg: &PreConfig, reference: &Reference) -> Result<PreResult> {
    cfg.validate()?;
    let env = cfg.env_config()?;
    let (layout, joints) = layout_of(&env)?;
    let fitter = Fitter::new(layout.clone(), &joints, reference.clone(), cfg.fitness, env.cpg_dt, cfg.transient_s, cfg.window_s)?;
    let mut seeds = Vec::new();
    let mut joint_alone = Vec::new();
    let mut joint_evaluations: u64 = 0;
    let mut ga = cfg.ga.clone();
    if cfg.strategy == Strategy::Independent {
        // Each joint alone: one oscillator with the same ranges and tonic, phase-free.
        let mut seed = vec![0.0; layout.len()];
        let w = layout.n * (layout.n - 1);
        let mut alone = Vec::with_capacity(reference.joints.len());
        for (k, jname) in reference.joints.iter().enumerate() {
            let mut one = GenomeLayout::new(GenomeKind::Full, 1, layout.base.gain[0], layout.base.input_model, layout.base.tonic[0]);
            one.ranges = layout.ranges;
            let mut single = reference.clone();
            single.joints = vec![jname.clone()];
            for b in &mut single.bouts {
                b.signals = vec![b.signals[k].clone()];
            }
            let f1 = Fitter::new(one, std::slice::from_ref(jname), single, PreFitness::PhaseFree, env.cpg_dt, cfg.transient_s, cfg.window_s)?;
            let st = evolve(&GaConfig { generations: cfg.joint_generations, seed: cfg.ga.seed.wrapping_add(k as u64 + 1), ..cfg.ga.clone() }, &f1, &[]);
            joint_evaluations += st.evaluations;
            alone.push((f1, st.best().0.to_vec()));
        }
        // Exchange: the fit is phase-free, so an oscillator found for one joint is a
        // candidate for every other (left and right limbs move alike, half a stride
        // apart). A single search per joint often stalls on a poorer waveform than its
        // mirror's (measured: left shoulder 0.85 alone, 0.93 with the right's oscillator).
        let winners: Vec<Vec<f64>> = alone.iter().map(|(_, g)| g.clone()).collect();
        for (k, (f1, _)) in alone.iter().enumerate() {
            let (g, f) = winners
                .iter()
                .map(|g| (g, f1.score(g).fitness))
                .fold((&winners[k], f64::NEG_INFINITY), |best, c| if c.1 > best.1 { c } else { best });
            joint_alone.push(f);
            let i = fitter.osc[k];
            seed[w + 6 * i..w + 6 * i + 6].copy_from_slice(g);
        }
        zero_amplitude_genes(&layout, &mut seed);
        seeds.push(seed);
        ga.seed_mutants = ga.seed_mutants.max(ga.population / 2);
    }
    let mut best: Option<GaState> = None;
    let mut restart_fitness = Vec::with_capacity(cfg.restarts);
    let mut evaluations = joint_evaluations;
    for r in 0..cfg.restarts as u64 {
        // Restart 0 keeps the configured seeds; the others are far from the per-joint
        // searches' seeds (seed + joint + 1).
        let seed = cfg.ga.seed.wrapping_add(10_000 * r);
        let st = network_search(cfg, &GaConfig { seed, ..ga.clone() }, &fitter, &seeds, cfg.strategy == Strategy::Independent);
        let f = st.best().1;
        restart_fitness.push(f);
        evaluations += st.evaluations;
        if best.as_ref().is_none_or(|b| f > b.best().1) {
            best = Some(st);
        }
    }
    let st = best.context("at least one restart")?;
    let (g, _) = st.best();
    let mut genome = g.to_vec();
    zero_amplitude_genes(&layout, &mut genome);
    let fit = fitter.score(&genome);
    let cpg_period = fitter.cpg_period(&genome);
    Ok(PreResult { genome, fit, history: st.history, env, names: layout.names(), cpg_period, joint_alone, restart_fitness, evaluations })
}

/// Plots reference against fitted CPG output, one panel per joint, over the first
/// bout's first `seconds` (the CPG output scaled by the closed-form gain and offset).
pub fn plot_fit(path: &std::path::Path, fitter: &Fitter, genome: &[f64], fit: &Fit, seconds: f64) -> Result<()> {
    use plotters::prelude::*;
    let params = fitter.layout().decode(genome)?;
    let y = fitter.outputs(&params).context("the fitted network diverges")?;
    let r = fitter.reference();
    let bout = &r.bouts[0];
    let s = (fit.shift[0] / r.dt).round() as usize;
    let n = ((seconds / r.dt) as usize).min(bout.signals[0].len());
    let nj = r.joints.len();
    let tmp = path.with_extension("svg.tmp");
    {
        let rows = nj.div_ceil(2);
        let root = SVGBackend::new(&tmp, (1000, 180 * rows as u32 + 40)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        let (title, body) = root.split_vertically(40);
        title
            .draw_text(
                &format!("reference (black) vs CPG output (red): mean corr {:.3}, lowest {:.3}", fit.mean_corr, fit.min_corr),
                &("sans-serif", 18).into_text_style(&title),
                (10, 10),
            )
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        let panels = body.split_evenly((rows, 2));
        for (j, area) in panels.iter().enumerate().take(nj) {
            let yr: Vec<f64> = bout.signals[j][..n].to_vec();
            let (my, sy) = mean_std(&y[j][s..s + n]);
            let g = if sy > 1e-12 { fit.corr[j].max(0.0) / sy } else { 0.0 };
            let yc: Vec<f64> = y[j][s..s + n].iter().map(|v| (v - my) * g).collect();
            let lim = yr.iter().chain(&yc).fold(1.0f64, |a, v| a.max(v.abs())) * 1.1;
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{}  r = {:.3}", r.joints[j], fit.corr[j]), ("sans-serif", 14))
                .margin(6)
                .x_label_area_size(20)
                .y_label_area_size(30)
                .build_cartesian_2d(0f64..n as f64 * r.dt, -lim..lim)
                .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
            chart.configure_mesh().light_line_style(WHITE).draw().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
            chart.draw_series(LineSeries::new(yr.iter().enumerate().map(|(k, v)| (k as f64 * r.dt, *v)), &BLACK)).map_err(|e| anyhow::anyhow!("plot: {e}"))?;
            chart.draw_series(LineSeries::new(yc.iter().enumerate().map(|(k, v)| (k as f64 * r.dt, *v)), &RED)).map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        }
        root.present().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    }
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Builds the fitter of a finished result again (for plots and reports).
pub fn fitter_for(cfg: &PreConfig, reference: &Reference) -> Result<Fitter> {
    let env = cfg.env_config()?;
    let (layout, joints) = layout_of(&env)?;
    Fitter::new(layout, &joints, reference.clone(), cfg.fitness, env.cpg_dt, cfg.transient_s, cfg.window_s)
}
