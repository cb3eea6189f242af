//! A network of coupled Matsuoka oscillators, one per controlled joint.
//!
//! Oscillator `i` receives network inputs `z_i1`, `z_i2` from the others through the
//! coupling matrix `a_ij` (row `i` listens to column `j`), by one of the report's two
//! input models (eqs 7–12). The inputs enter the neurons' `u` equations next to u0.

use super::oscillator::{OscillatorParams, OscillatorState};
use super::tonic::Tonic;
use crate::error::ConfigError;
use serde::{Deserialize, Serialize};

/// How oscillators feed each other (report §2.1.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
#[value(rename_all = "lowercase")]
pub enum InputModel {
    /// Liu et al.: `z1 = Σ a_ij u_j`, `z2 = 0` (eqs 7–8). An oscillator has two inner
    /// states, so `u_j` is read as its net inner state `u_j2 − u_j1`, the unrectified
    /// counterpart of its output. Only neuron 1 is driven, linearly.
    #[default]
    Liu,
    /// Shan et al.: `z1 = Σ a_ij [y_j]+`, `z2 = Σ a_ij [y_j]−` (eqs 9–12). Neuron outputs
    /// are never negative, so `[y]−` would vanish; `y_j` is read as oscillator `j`'s
    /// output `o_j`, whose positive half drives neuron 1 and negative half neuron 2.
    Shan,
}

/// Every parameter of a CPG network and its mapping to joint targets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CpgParams {
    /// Per-oscillator Matsuoka parameters.
    pub oscillators: Vec<OscillatorParams>,
    /// Per-oscillator tonic input u0(t).
    pub tonic: Vec<Tonic>,
    /// Coupling matrix, row-major `n × n`; entry `(i, j)` is `a_ij`, the weight with which
    /// oscillator `i` hears oscillator `j`. The diagonal is ignored.
    pub coupling: Vec<f64>,
    /// Joint amplitude per unit of oscillator output (rad).
    pub gain: Vec<f64>,
    /// Joint offset added to the neutral pose (rad).
    pub offset: Vec<f64>,
    /// Input model for the coupling.
    pub input_model: InputModel,
    /// Bound on each neuron's network input, `|z| ≤ input_limit`. Default
    /// [`DEFAULT_INPUT_LIMIT`]; `f64::INFINITY` turns it off.
    ///
    /// Without it the network is not bounded: Liu's input is linear in the unrectified
    /// inner states, so any coupling matrix whose loop gain exceeds the neurons' own decay
    /// grows exponentially, and Shan's excitatory weights do the same through the outputs.
    /// Uniform random weights in [−1, 1] over 8 or 18 oscillators do this almost always
    /// (inner states past 1e30 within seconds). With the input bounded every oscillator is
    /// a Matsuoka oscillator under a bounded drive, whose states stay bounded. Networks
    /// whose inputs stay inside the bound are untouched, bit for bit.
    #[serde(default = "default_input_limit")]
    pub input_limit: f64,
}

/// The default bound on a neuron's network input: twice the report's tonic input
/// u0 = 1. Evolved networks that oscillate without running away stay below 1.5.
pub const DEFAULT_INPUT_LIMIT: f64 = 2.0;

fn default_input_limit() -> f64 {
    DEFAULT_INPUT_LIMIT
}

/// The shortest time constant a network accepts (s). It bounds the Euler substeps one
/// network step may take (see [`Network::step`]).
pub const MIN_TIME_CONSTANT: f64 = 1e-4;

impl CpgParams {
    /// `n` uncoupled oscillators with the report's defaults, the given gain and no offset.
    pub fn uncoupled(n: usize, gain: f64) -> Self {
        Self {
            oscillators: vec![OscillatorParams::default(); n],
            tonic: vec![Tonic::default(); n],
            coupling: vec![0.0; n * n],
            gain: vec![gain; n],
            offset: vec![0.0; n],
            input_model: InputModel::Liu,
            input_limit: DEFAULT_INPUT_LIMIT,
        }
    }

    /// Number of oscillators.
    pub fn len(&self) -> usize {
        self.oscillators.len()
    }

    /// Whether the network has no oscillator.
    pub fn is_empty(&self) -> bool {
        self.oscillators.is_empty()
    }

    /// Checks that every per-oscillator vector has length `n` and the matrix `n × n`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let n = self.len();
        let lens = [self.tonic.len(), self.gain.len(), self.offset.len()];
        if lens.iter().any(|&l| l != n) || self.coupling.len() != n * n {
            return Err(ConfigError::new(
                "cpg",
                format!(
                    "inconsistent sizes: {n} oscillators, {} tonics, {} gains, {} offsets, {} coupling entries (need {})",
                    lens[0],
                    lens[1],
                    lens[2],
                    self.coupling.len(),
                    n * n
                ),
            ));
        }
        for (i, p) in self.oscillators.iter().enumerate() {
            if !(p.tau_u >= MIN_TIME_CONSTANT && p.tau_v >= MIN_TIME_CONSTANT && p.tau_u.is_finite() && p.tau_v.is_finite()) {
                return Err(ConfigError::new(
                    format!("cpg.oscillators[{i}]"),
                    format!("time constants must be finite and at least {MIN_TIME_CONSTANT} s, got tau_u {} and tau_v {}", p.tau_u, p.tau_v),
                ));
            }
        }
        if self.input_limit.is_nan() || self.input_limit <= 0.0 {
            return Err(ConfigError::new("cpg.input_limit", format!("must be positive (or infinite), got {}", self.input_limit)));
        }
        Ok(())
    }
}

/// The running network: parameters, states and its own clock.
#[derive(Debug, Clone)]
pub struct Network {
    params: CpgParams,
    states: Vec<OscillatorState>,
    t: f64,
    z1: Vec<f64>,
    z2: Vec<f64>,
    /// What each oscillator feeds the others in a step (scratch, kept to not allocate).
    src: (Vec<f64>, Vec<f64>),
}

impl Network {
    /// A network at the Table 1 initial state, or why `params` are inconsistent.
    pub fn new(params: CpgParams) -> Result<Self, ConfigError> {
        params.validate()?;
        let n = params.len();
        Ok(Self { params, states: vec![OscillatorState::default(); n], t: 0.0, z1: vec![0.0; n], z2: vec![0.0; n], src: (vec![0.0; n], vec![0.0; n]) })
    }

    /// Returns to the initial state and time zero. Every evaluation starts from here, so
    /// the same parameters always give the same trajectory (the report's elitism bug).
    pub fn reset(&mut self) {
        self.states.iter_mut().for_each(|s| *s = OscillatorState::default());
        self.t = 0.0;
    }

    /// Parameters in use.
    pub fn params(&self) -> &CpgParams {
        &self.params
    }

    /// Mutable parameters, for modulation between steps (cpg mode).
    pub fn params_mut(&mut self) -> &mut CpgParams {
        &mut self.params
    }

    /// Oscillator states.
    pub fn states(&self) -> &[OscillatorState] {
        &self.states
    }

    /// Network time (s).
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Number of oscillators.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Whether the network has no oscillator.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// The network inputs `(z1, z2)` of every oscillator at the current state.
    pub fn inputs(&self) -> (Vec<f64>, Vec<f64>) {
        let mut z1 = vec![0.0; self.len()];
        let mut z2 = vec![0.0; self.len()];
        let mut src = (z1.clone(), z2.clone());
        self.compute_inputs(&mut src, &mut z1, &mut z2);
        (z1, z2)
    }

    fn compute_inputs(&self, src: &mut (Vec<f64>, Vec<f64>), z1: &mut [f64], z2: &mut [f64]) {
        let n = self.len();
        // What each oscillator feeds the others, once per step rather than once per pair:
        // Liu's signed inner state, or Shan's output split by sign.
        let (src1, src2) = (&mut src.0, &mut src.1);
        for (j, s) in self.states.iter().enumerate() {
            match self.params.input_model {
                InputModel::Liu => (src1[j], src2[j]) = (s.u2 - s.u1, 0.0),
                InputModel::Shan => {
                    let o = s.output();
                    (src1[j], src2[j]) = (o.max(0.0), o.min(0.0));
                }
            }
        }
        let shan = self.params.input_model == InputModel::Shan;
        for i in 0..n {
            let row = &self.params.coupling[i * n..(i + 1) * n];
            let (mut a1, mut a2) = (0.0, 0.0);
            for (j, &a) in row.iter().enumerate() {
                if j == i || a == 0.0 {
                    continue;
                }
                a1 += a * src1[j];
                if shan {
                    a2 += a * src2[j];
                }
            }
            // `clamp` leaves a value inside the bound exactly as it is, so a network that
            // never reaches the bound runs as if there were none.
            let lim = self.params.input_limit;
            z1[i] = a1.clamp(-lim, lim);
            z2[i] = a2.clamp(-lim, lim);
        }
    }

    /// Advances the network by `dt`. Inputs are computed from the old states of all
    /// oscillators first, so the result does not depend on their order.
    ///
    /// An oscillator whose τu is shorter than `dt` takes `⌈dt/τu⌉` equal Euler substeps
    /// under the same inputs. Explicit Euler of these equations diverges once the step
    /// nears 1.5 τu (random networks with τu down to dt/1.6 ran to infinity in a third
    /// of the cases); at most one τu per substep it stays bounded. The report's dt/τu of
    /// 0.4 takes a single step, exactly its eqs (5)–(6).
    pub fn step(&mut self, dt: f64) {
        let (mut z1, mut z2) = (std::mem::take(&mut self.z1), std::mem::take(&mut self.z2));
        let mut src = std::mem::take(&mut self.src);
        self.compute_inputs(&mut src, &mut z1, &mut z2);
        self.src = src;
        for (i, s) in self.states.iter_mut().enumerate() {
            let u0 = self.params.tonic[i].at(self.t);
            let p = &self.params.oscillators[i];
            let substeps = (dt / p.tau_u).ceil().max(1.0) as u32;
            let h = dt / f64::from(substeps);
            for _ in 0..substeps {
                s.step(p, u0, z1[i], z2[i], h);
            }
        }
        self.z1 = z1;
        self.z2 = z2;
        self.t += dt;
    }

    /// Output `o_i` of oscillator `i`.
    pub fn output(&self, i: usize) -> f64 {
        self.states[i].output()
    }

    /// Outputs of all oscillators.
    pub fn outputs(&self) -> impl Iterator<Item = f64> + '_ {
        self.states.iter().map(|s| s.output())
    }

    /// Joint offsets from neutral: `gain_i · o_i + offset_i`.
    pub fn joint_offsets(&self) -> impl Iterator<Item = f64> + '_ {
        self.states
            .iter()
            .zip(self.params.gain.iter().zip(&self.params.offset))
            .map(|(s, (g, o))| g * s.output() + o)
    }

    /// Whether every state is finite.
    pub fn is_finite(&self) -> bool {
        self.states.iter().all(|s| s.is_finite())
    }
}
