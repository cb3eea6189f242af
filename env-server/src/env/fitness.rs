//! Fitness functions. They read an [`EpisodeSummary`], never the world, so each can be
//! tested on numbers alone and means the same for the GA, PPO and any other agent.

use serde::{Deserialize, Serialize};

/// What an episode did, accumulated by the environment as it runs.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    /// Simulated time (s).
    pub duration: f64,
    /// Greatest forward (x) displacement of the torso reached (m).
    pub max_forward: f64,
    /// Final forward (x) displacement (m).
    pub final_forward: f64,
    /// Final lateral (y) displacement (m).
    pub final_lateral: f64,
    /// Lowest torso height seen (m).
    pub min_height: f64,
    /// Torso height at the start (m).
    pub start_height: f64,
    /// Time integral of the torso's tilt from vertical (rad·s).
    pub tilt_integral: f64,
    /// Estimated mechanical work of the servos, ∫ Σ|τ·q̇| dt (J).
    pub energy: f64,
    /// Time with the right sole on the ground (s).
    pub contact_right: f64,
    /// Time with the left sole on the ground (s).
    pub contact_left: f64,
    /// Whether the episode ended in a fall.
    pub fell: bool,
}

impl EpisodeSummary {
    /// Left/right asymmetry in [0, 1]: the difference of the two soles' ground-contact
    /// times over their sum. A gait that favours one leg scores high.
    pub fn asymmetry(&self) -> f64 {
        let total = self.contact_right + self.contact_left;
        if total <= 0.0 {
            0.0
        } else {
            (self.contact_right - self.contact_left).abs() / total
        }
    }
}

/// Weights of the `gait` fitness's penalty terms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaitWeights {
    /// Per rad·s of integrated torso tilt. Default 0.02 (a steady 10° tilt over 20 s costs 0.07 m).
    pub tilt: f64,
    /// Per unit of asymmetry. Default 0.2.
    pub asymmetry: f64,
    /// Per joule of servo work. Default 0.005.
    pub energy: f64,
    /// For a fall. Default 0.5.
    pub fall: f64,
}

impl Default for GaitWeights {
    fn default() -> Self {
        Self { tilt: 0.02, asymmetry: 0.2, energy: 0.005, fall: 0.5 }
    }
}

/// A named fitness function.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Fitness {
    /// The report's choice: greatest forward distance (m) times lowest torso height (m).
    #[default]
    DistanceXMinHeight,
    /// Final forward displacement (m).
    ForwardDistance,
    /// Forward displacement minus penalties for tilt, one-legged gaits, energy and falls:
    /// the bad-gait punishment the report asked for.
    Gait,
}

impl Fitness {
    /// The fitness of an episode.
    pub fn evaluate(&self, s: &EpisodeSummary, w: &GaitWeights) -> f64 {
        match self {
            Fitness::DistanceXMinHeight => s.max_forward * s.min_height,
            Fitness::ForwardDistance => s.final_forward,
            Fitness::Gait => {
                s.final_forward
                    - w.tilt * s.tilt_integral
                    - w.asymmetry * s.asymmetry()
                    - w.energy * s.energy
                    - if s.fell { w.fall } else { 0.0 }
            }
        }
    }

    /// Name as used in configs and on the wire.
    pub fn name(&self) -> &'static str {
        match self {
            Fitness::DistanceXMinHeight => "distance_x_min_height",
            Fitness::ForwardDistance => "forward_distance",
            Fitness::Gait => "gait",
        }
    }
}
