//! How each engine makes contact: the `[sim.contact]` table. Its defaults are the
//! measured choice of the contact-fidelity suite and the gait corpus (docs/benchmarks.md,
//! "Contact calibration"); every field can be set to try another.

use crate::error::ConfigError;
use serde::{Deserialize, Serialize};

/// Contact parameters of both engines.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ContactParams {
    /// rapier's contact settings.
    pub rapier: RapierContact,
    /// The tree engine's contact settings.
    pub tree: TreeContact,
}

/// How two friction coefficients combine (rapier's rule; the ground is one side).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum FrictionCombine {
    /// The mean of the two: rapier's default.
    #[default]
    Average,
    /// The smaller.
    Min,
    /// The product.
    Multiply,
    /// The larger: MuJoCo's rule.
    Max,
}

/// rapier's friction constraints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum FrictionModel {
    /// One friction constraint per manifold of up to 4 points, plus a twist constraint:
    /// rapier's default, cheaper.
    #[default]
    Simplified,
    /// One Coulomb friction constraint per contact point.
    Coulomb,
}

/// rapier's `IntegrationParameters` that decide contact. Lengths are in metres here (rapier
/// holds most of them normalised by `length_unit`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RapierContact {
    /// The size of a typical body (m), which scales rapier's internal tolerances. Default 1.
    pub length_unit: f32,
    /// Contact softness between moving bodies: natural frequency (Hz). Default 30.
    pub natural_frequency: f32,
    /// Contact softness between moving bodies: damping ratio. Default 10.
    pub damping_ratio: f32,
    /// Contact softness against fixed bodies (the ground): natural frequency (Hz). Default 60.
    pub static_natural_frequency: f32,
    /// Contact softness against fixed bodies: damping ratio. Default 10.
    pub static_damping_ratio: f32,
    /// Gap (m) under which speculative contacts are made. Default 0.02.
    pub prediction_distance: f32,
    /// Geometric slop (m), e.g. the stand-off kept by continuous collision detection. Default 0.005.
    pub allowed_error: f32,
    /// How the ground's and a link's friction combine. Default `average`.
    pub friction_combine: FrictionCombine,
    /// Friction constraints per manifold or per point. Default `simplified`.
    pub friction_model: FrictionModel,
    /// Whether a contact pair that moved less than `recycle_distance` keeps its old points
    /// instead of being recomputed. Default true.
    pub recycling: bool,
    /// Largest drift (m) of a recycled contact pair. Default 0.05.
    pub recycle_distance: f32,
}

impl Default for RapierContact {
    fn default() -> Self {
        Self {
            length_unit: 1.0,
            natural_frequency: 30.0,
            damping_ratio: 10.0,
            static_natural_frequency: 60.0,
            static_damping_ratio: 10.0,
            prediction_distance: 0.02,
            allowed_error: 0.005,
            friction_combine: FrictionCombine::Average,
            friction_model: FrictionModel::Simplified,
            recycling: true,
            recycle_distance: 0.05,
        }
    }
}

/// How the tree engine's friction acts on a body's points on the ground.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum TreeFriction {
    /// A Coulomb cone at every point (the default until session 14, and what every gait
    /// recorded before then ran on). A face flat on its four corners then holds μN times
    /// its half-diagonal of twist, 1.87× the uniformly pressed 6 × 10 cm sole's, and fails
    /// the suite's `twist/stop-angle`.
    Points,
    /// One friction patch per body (the default), at the centre of pressure of its points
    /// on the ground: a force and a twist in one elliptic limit surface,
    /// |f|² + (τ/r)² ≤ (μN)², with N the points' normal impulses summed and r the twist
    /// lever of a uniformly pressed rectangle of the points' spread
    /// ([`rectangle_mean_radius`] of the square roots of their horizontal covariance's
    /// eigenvalues: exact for a rectangle's evenly loaded corners, a quarter of the length
    /// for an edge's two, none for a single point). The centre and the covariance weight
    /// each point by its normal impulse of the step before.
    #[default]
    Patch,
}

/// Mean distance (m) from the centre of a uniform rectangle with half sides `a` and `b`:
/// the lever of its torsional friction, μN times this, when it spins flat about its centre
/// under uniform pressure. The integral of √(x² + y²) over the quarter [0, a] × [0, b] is
/// ⅓[a b d + ½a³ ln((b + d)/a) + ½b³ ln((a + d)/b)], d = √(a² + b²); with a side of zero
/// it is a segment, whose mean distance is a quarter of its length.
pub fn rectangle_mean_radius(a: f64, b: f64) -> f64 {
    let (a, b) = (a.abs(), b.abs());
    if a == 0.0 || b == 0.0 {
        return a.max(b) / 2.0;
    }
    let d = (a * a + b * b).sqrt();
    (a * b * d + 0.5 * a.powi(3) * ((b + d) / a).ln() + 0.5 * b.powi(3) * ((a + d) / b).ln()) / (3.0 * a * b)
}

/// The tree engine's velocity-level contact rows against the ground plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TreeContact {
    /// Fraction of a penetration pushed out per step (Baumgarte). Default 0.2.
    pub baumgarte: f64,
    /// Penetration left alone (m), so that resting contact does not jitter. Default 0.0005.
    pub slop: f64,
    /// Fastest push-out (m/s). Default 0.5.
    pub max_push_out: f64,
    /// Gap (m) under which a point gets a contact row even at rest. Default 0.002.
    pub margin: f64,
    /// Projected Gauss–Seidel sweeps per step. Default 8.
    pub sweeps: usize,
    /// Start each step's sweeps from the impulses the same contact points and limits
    /// carried in the step before. Default true.
    pub warm_start: bool,
    /// One friction patch per body, or friction at every point. Default `patch`, the one
    /// model of ours or MuJoCo's that passes every closed-form case of the suite. A
    /// recorded config without the key (a `best.json` from before it existed) replays on
    /// `points`, as it ran: see [`crate::env::EnvConfig::from_recorded_toml`].
    pub friction: TreeFriction,
}

impl Default for TreeContact {
    fn default() -> Self {
        Self {
            baumgarte: 0.2,
            slop: 0.0005,
            max_push_out: 0.5,
            margin: 0.002,
            sweeps: 8,
            warm_start: true,
            friction: TreeFriction::Patch,
        }
    }
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            key,
            format!("must be finite and > 0, got {v}"),
        ))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            key,
            format!("must be finite and >= 0, got {v}"),
        ))
    }
}

impl ContactParams {
    /// Checks ranges; keys are named from `sim.contact`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let r = &self.rapier;
        positive("sim.contact.rapier.length_unit", r.length_unit as f64)?;
        positive(
            "sim.contact.rapier.natural_frequency",
            r.natural_frequency as f64,
        )?;
        positive("sim.contact.rapier.damping_ratio", r.damping_ratio as f64)?;
        positive(
            "sim.contact.rapier.static_natural_frequency",
            r.static_natural_frequency as f64,
        )?;
        positive(
            "sim.contact.rapier.static_damping_ratio",
            r.static_damping_ratio as f64,
        )?;
        non_negative(
            "sim.contact.rapier.prediction_distance",
            r.prediction_distance as f64,
        )?;
        non_negative("sim.contact.rapier.allowed_error", r.allowed_error as f64)?;
        non_negative(
            "sim.contact.rapier.recycle_distance",
            r.recycle_distance as f64,
        )?;
        let t = &self.tree;
        if !(t.baumgarte.is_finite() && (0.0..=1.0).contains(&t.baumgarte)) {
            return Err(ConfigError::new(
                "sim.contact.tree.baumgarte",
                format!("must be in [0, 1], got {}", t.baumgarte),
            ));
        }
        non_negative("sim.contact.tree.slop", t.slop)?;
        non_negative("sim.contact.tree.max_push_out", t.max_push_out)?;
        non_negative("sim.contact.tree.margin", t.margin)?;
        if t.sweeps == 0 || t.sweeps > 1000 {
            return Err(ConfigError::new(
                "sim.contact.tree.sweeps",
                format!("must be 1..=1000, got {}", t.sweeps),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tree_friction_reads_from_toml_and_defaults_to_the_patch() {
        let points: ContactParams = toml::from_str("[tree]\nfriction = \"points\"\n").expect("points");
        assert_eq!(points.tree.friction, TreeFriction::Points);
        let unset: ContactParams = toml::from_str("[tree]\nsweeps = 16\n").expect("unset");
        assert_eq!(unset.tree.friction, TreeFriction::Patch);
        assert_eq!(ContactParams::default().tree.friction, TreeFriction::Patch);
        let err = toml::from_str::<ContactParams>("[tree]\nfriction = \"patches\"\n").unwrap_err().to_string();
        assert!(err.contains("patches") && err.contains("points"), "{err}");
    }

    #[test]
    fn a_rectangles_mean_radius_lies_between_its_inscribed_and_its_corners() {
        for (a, b) in [(0.03f64, 0.05f64), (0.02, 0.02), (0.001, 0.08)] {
            let r = rectangle_mean_radius(a, b);
            assert!(r > a.min(b) / 2.0 && r < (a * a + b * b).sqrt() * 0.55, "{a} {b}: {r}");
        }
    }
}
