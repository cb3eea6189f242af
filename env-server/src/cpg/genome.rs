//! Genomes: flat vectors in [−1, 1] that decode to CPG parameters.
//!
//! A gene of 0 decodes to the report's Table 1 value (or the configured default), so an
//! all-zero genome is the report's uncoupled network. Time constants map on a log scale,
//! since what matters to the gait is their ratio to the stride period.

use super::network::{CpgParams, InputModel};
use super::oscillator::OscillatorParams;
use super::tonic::Tonic;
use serde::{Deserialize, Serialize};

/// A genome that does not fit its layout.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GenomeError {
    /// Too many or too few genes.
    #[error("genome has {genes} genes, the {kind:?} layout over {oscillators} oscillators needs {needed}")]
    Length {
        /// Genes given.
        genes: usize,
        /// The layout's kind.
        kind: GenomeKind,
        /// Oscillators in the network.
        oscillators: usize,
        /// Genes the layout needs.
        needed: usize,
    },
    /// A gene is NaN or infinite.
    #[error("gene {gene} is not finite")]
    NotFinite {
        /// Its index.
        gene: usize,
    },
}

/// Which parameters the genome carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum GenomeKind {
    /// Only the coupling weights a_ij (i ≠ j): `n·(n−1)` genes.
    #[default]
    Weights,
    /// The weights, then per oscillator τu, τv, β, u0, gain and offset: `n·(n−1) + 6n`.
    Full,
}

/// Ranges a gene in [−1, 1] is mapped onto. Defaults are documented per field.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GenomeRanges {
    /// |a_ij| at a gene of ±1. Default 1.0.
    pub coupling: f64,
    /// τu = default · 2^(gene · octaves). Default 1 octave: 0.0125…0.05 s.
    pub tau_octaves: f64,
    /// β = 2.5 + gene · this. Default 1.5: β ∈ [1, 4].
    pub beta: f64,
    /// u0 = level · (1 + gene · this). Default 0.8: u0 ∈ [0.2, 1.8].
    pub u0: f64,
    /// gain = default · (1 + gene). Default gain doubled at +1, zero at −1.
    pub gain: f64,
    /// offset = gene · this (rad). Default 0.4.
    pub offset: f64,
}

impl Default for GenomeRanges {
    fn default() -> Self {
        Self { coupling: 1.0, tau_octaves: 1.0, beta: 1.5, u0: 0.8, gain: 1.0, offset: 0.4 }
    }
}

/// The widest time-constant range a genome may span: ±4 octaves keeps τu at 1.6 ms or
/// more, so that a network step of up to 0.05 s takes at most 32 Euler substeps.
pub const MAX_TAU_OCTAVES: f64 = 4.0;

impl GenomeRanges {
    /// Checks every range; errors name the key (`genome_ranges.…`).
    pub fn validate(&self) -> Result<(), crate::error::ConfigError> {
        let fields = [
            ("coupling", self.coupling),
            ("tau_octaves", self.tau_octaves),
            ("beta", self.beta),
            ("u0", self.u0),
            ("gain", self.gain),
            ("offset", self.offset),
        ];
        for (name, v) in fields {
            if !(v.is_finite() && v >= 0.0) {
                return Err(crate::error::ConfigError::new(format!("genome_ranges.{name}"), format!("must be finite and >= 0, got {v}")));
            }
        }
        if self.tau_octaves > MAX_TAU_OCTAVES {
            return Err(crate::error::ConfigError::new(
                "genome_ranges.tau_octaves",
                format!("must be at most {MAX_TAU_OCTAVES}, got {}", self.tau_octaves),
            ));
        }
        Ok(())
    }
}

/// The defaults that a zero gene stands for, and the layout of the genome.
#[derive(Debug, Clone, PartialEq)]
pub struct GenomeLayout {
    /// Genome kind.
    pub kind: GenomeKind,
    /// Number of oscillators.
    pub n: usize,
    /// Gene ranges.
    pub ranges: GenomeRanges,
    /// Parameters decoded from an all-zero genome (and used as-is for the genes a
    /// `weights` genome does not carry).
    pub base: CpgParams,
}

const PER_OSC: [&str; 6] = ["tau_u", "tau_v", "beta", "u0", "gain", "offset"];

impl GenomeLayout {
    /// A layout over `n` oscillators with the report's defaults, the given default gain,
    /// input model and tonic oscillation.
    pub fn new(kind: GenomeKind, n: usize, gain: f64, input_model: InputModel, tonic: Tonic) -> Self {
        let mut base = CpgParams::uncoupled(n, gain);
        base.input_model = input_model;
        base.tonic = vec![tonic; n];
        Self { kind, n, ranges: GenomeRanges::default(), base }
    }

    /// Number of genes.
    pub fn len(&self) -> usize {
        let w = self.n * self.n.saturating_sub(1);
        match self.kind {
            GenomeKind::Weights => w,
            GenomeKind::Full => w + PER_OSC.len() * self.n,
        }
    }

    /// Whether the genome has no gene.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Human-readable gene names, in genome order: `a[i][j]`, then `tau_u[i]`, ….
    pub fn names(&self) -> Vec<String> {
        let mut names = Vec::with_capacity(self.len());
        for i in 0..self.n {
            for j in 0..self.n {
                if i != j {
                    names.push(format!("a[{i}][{j}]"));
                }
            }
        }
        if self.kind == GenomeKind::Full {
            for i in 0..self.n {
                for p in PER_OSC {
                    names.push(format!("{p}[{i}]"));
                }
            }
        }
        names
    }

    /// Decodes a genome. Genes outside [−1, 1] are clamped; a wrong length or a
    /// non-finite gene is an error.
    pub fn decode(&self, genes: &[f64]) -> Result<CpgParams, GenomeError> {
        if genes.len() != self.len() {
            return Err(GenomeError::Length { genes: genes.len(), kind: self.kind, oscillators: self.n, needed: self.len() });
        }
        if let Some(k) = genes.iter().position(|g| !g.is_finite()) {
            return Err(GenomeError::NotFinite { gene: k });
        }
        let g = |k: usize| genes[k].clamp(-1.0, 1.0);
        let r = &self.ranges;
        let mut p = self.base.clone();
        let mut k = 0;
        for i in 0..self.n {
            for j in 0..self.n {
                if i != j {
                    p.coupling[i * self.n + j] = g(k) * r.coupling;
                    k += 1;
                }
            }
        }
        if self.kind == GenomeKind::Full {
            for i in 0..self.n {
                let d = OscillatorParams::default();
                let base = &self.base;
                p.oscillators[i] = OscillatorParams {
                    tau_u: d.tau_u * 2f64.powf(g(k) * r.tau_octaves),
                    tau_v: d.tau_v * 2f64.powf(g(k + 1) * r.tau_octaves),
                    beta: d.beta + g(k + 2) * r.beta,
                    w: base.oscillators[i].w,
                };
                p.tonic[i].level = base.tonic[i].level * (1.0 + g(k + 3) * r.u0);
                p.gain[i] = base.gain[i] * (1.0 + g(k + 4) * r.gain);
                p.offset[i] = base.offset[i] + g(k + 5) * r.offset;
                k += PER_OSC.len();
            }
        }
        Ok(p)
    }
}
