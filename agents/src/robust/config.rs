//! The `[ga.robust]` table: which engines and how many worlds a genome is scored over,
//! and how its fitnesses there become one score. Apart from the scoring itself
//! ([`super::Robust`]), so that the GA's config can hold it without the evaluators.

use anyhow::Result;
use cpggym_env::robot::Engine;
use cpggym_env::ConfigError;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Most worlds per engine: each is a whole episode per genome and generation.
pub const MAX_WORLDS: usize = 64;

/// An engine robust scoring runs a genome in: one of the environment's own, or MuJoCo,
/// which replays the genome's goals through Python ([`super::mujoco`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum RobustEngine {
    /// rapier3d (`sim.engine = "rapier"`).
    Rapier,
    /// cpggym's tree (`sim.engine = "tree"`).
    Tree,
    /// MuJoCo through `bench/corpus_mujoco.py`, with the contact options the fidelity
    /// suite chose; needs a Python with `mujoco` (`$CPGGYM_PYTHON`).
    Mujoco,
}

impl RobustEngine {
    /// The environment's engine, or `None` for MuJoCo.
    pub fn ours(self) -> Option<Engine> {
        match self {
            RobustEngine::Rapier => Some(Engine::Rapier),
            RobustEngine::Tree => Some(Engine::Tree),
            RobustEngine::Mujoco => None,
        }
    }

    /// The name configs spell it with.
    pub fn name(self) -> &'static str {
        match self {
            RobustEngine::Rapier => "rapier",
            RobustEngine::Tree => "tree",
            RobustEngine::Mujoco => "mujoco",
        }
    }
}

impl From<Engine> for RobustEngine {
    fn from(e: Engine) -> Self {
        match e {
            Engine::Rapier => RobustEngine::Rapier,
            Engine::Tree => RobustEngine::Tree,
        }
    }
}

/// How a genome's fitnesses over its worlds become one score.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Score {
    /// The worst of them (`score = "min"`). The default.
    #[default]
    Min,
    /// The `q` quantile, `q` in [0, 1], interpolated linearly between the sorted
    /// fitnesses (`score = { quantile = 0.25 }`). 0 is the minimum.
    Quantile(f64),
}

impl std::str::FromStr for Score {
    type Err = ConfigError;

    /// `min`, or a quantile as a number in [0, 1].
    fn from_str(s: &str) -> Result<Self, ConfigError> {
        if s == "min" {
            return Ok(Score::Min);
        }
        let q: f64 = s.parse().map_err(|_| ConfigError::new("ga.robust.score", format!("`{s}` is neither `min` nor a quantile in [0, 1]")))?;
        let score = Score::Quantile(q);
        score.validate()?;
        Ok(score)
    }
}

impl Score {
    /// Checks the quantile; the error names `ga.robust.score`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        match *self {
            Score::Quantile(q) if !(q.is_finite() && (0.0..=1.0).contains(&q)) => {
                Err(ConfigError::new("ga.robust.score", format!("the quantile must be in [0, 1], got {q}")))
            }
            _ => Ok(()),
        }
    }

    /// The score of a genome's fitnesses (at least one). A NaN fitness (a failed
    /// episode) counts as the worst possible, as everywhere in the GA.
    pub fn of(&self, fitness: &[f64]) -> f64 {
        let mut v: Vec<f64> = fitness.iter().map(|&f| if f.is_nan() { f64::NEG_INFINITY } else { f }).collect();
        v.sort_by(f64::total_cmp);
        let Some(&lowest) = v.first() else { return f64::NEG_INFINITY };
        match *self {
            Score::Min => lowest,
            Score::Quantile(q) => {
                let h = q * (v.len() - 1) as f64;
                let (k, frac) = (h.floor() as usize, h - h.floor());
                let (a, b) = (v[k], v[(k + 1).min(v.len() - 1)]);
                // Between -inf and a number the worse one stands (a blend would be NaN).
                if frac == 0.0 || !a.is_finite() {
                    a
                } else {
                    a + frac * (b - a)
                }
            }
        }
    }
}

/// The `[ga.robust]` table. The default (no engines listed, one world) scores each
/// genome by its plain fitness, as a run without the table does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobustConfig {
    /// Engines every genome runs in (`tree`, `rapier`, `mujoco`); empty means the env
    /// config's own. Default empty.
    pub engines: Vec<RobustEngine>,
    /// Worlds (reset seeds) per engine, 1..=64. Default 1: the evaluation seed alone.
    /// More worlds only differ where the env randomises (`[env.randomise]`) or has reset
    /// noise.
    pub worlds: usize,
    /// How the fitnesses over engines × worlds become the genome's score. Default `min`.
    pub score: Score,
}

impl Default for RobustConfig {
    fn default() -> Self {
        Self { engines: Vec::new(), worlds: 1, score: Score::Min }
    }
}

impl RobustConfig {
    /// Checks ranges; errors name the key (`ga.robust.worlds`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(1..=MAX_WORLDS).contains(&self.worlds) {
            return Err(ConfigError::new("ga.robust.worlds", format!("must be 1..={MAX_WORLDS}, got {}", self.worlds)));
        }
        if let Some((i, e)) = self.engines.iter().enumerate().find(|(i, e)| self.engines[..*i].contains(e)) {
            return Err(ConfigError::new("ga.robust.engines", format!("{e:?} is listed twice (entries {} and {i})", self.engines.iter().position(|x| x == e).unwrap_or(0))));
        }
        self.score.validate()
    }

    /// The reset seed of each world, from the evaluation seed.
    pub fn seeds(&self, eval_seed: u64) -> Vec<u64> {
        let mut rng = ChaCha8Rng::seed_from_u64(eval_seed);
        std::iter::once(eval_seed).chain(std::iter::repeat_with(|| rng.next_u64())).take(self.worlds).collect()
    }
}
