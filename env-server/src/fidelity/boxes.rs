//! The box scenarios: a free box on the ground under the robot's contact settings
//! (friction 1, restitution 0, the robot's step), incline, drop and tipping.
//!
//! The incline is a tilted gravity on the flat ground, which is all the tree engine
//! has: in the box's frame of the plane the physics is the same, and every engine gets
//! it the same way.

use super::closed_form::{box_on_edge, incline_acceleration, pendulum_fall_time, rectangle_mean_radius, spin_stop_angle};
use super::{Case, Sample, SuiteEngine};
use crate::robot::engine::ContactParams;
use crate::robot::SimConfig;
use rapier3d::glamx::{DQuat, DVec3};
use serde::Serialize;

/// Gravity (m/s²), as every engine of ours has it.
pub const G: f64 = 9.81;

/// A free box and its world, as every engine builds it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoxRun {
    /// Scenario name.
    pub name: &'static str,
    /// Half extents (m).
    pub half: [f64; 3],
    /// Mass (kg).
    pub mass: f64,
    /// Start position of the centre (m).
    pub pos: [f64; 3],
    /// Start orientation (x, y, z, w).
    pub quat: [f64; 4],
    /// Start yaw rate (rad/s, about the world's z through the centre); 0 starts at rest.
    pub spin: f64,
    /// Gravity (m/s²).
    pub gravity: [f64; 3],
    /// Coulomb friction with the ground.
    pub friction: f64,
    /// Restitution with the ground.
    pub restitution: f64,
    /// Time step (s).
    pub dt: f64,
    /// Simulated time (s).
    pub seconds: f64,
    /// Our engines' contact settings (MuJoCo keeps its own).
    #[serde(skip)]
    pub contact: ContactParams,
    /// Built as two halves (lower and upper, each half the height and mass) welded
    /// together in each engine's articulation: the same rigid box, another code path. The
    /// trajectory is the lower half's.
    pub welded: bool,
}

impl BoxRun {
    /// Height of the box's lowest corner in a sample (m; negative: penetration).
    pub fn lowest_corner(&self, s: &Sample) -> f64 {
        let r = s.rotation();
        box_corners(self.half).map(|c| s.pos[2] + (r * c).z).fold(f64::INFINITY, f64::min)
    }

    /// Height of the highest corner of the box's bottom face (its own −z face) in a
    /// sample (m): zero for a box resting flat, and the larger of its hop and its rocking
    /// otherwise; a box turned over has that face on top.
    pub fn bottom_face_lift(&self, s: &Sample) -> f64 {
        let r = s.rotation();
        box_corners(self.half).filter(|c| c.z < 0.0).map(|c| s.pos[2] + (r * c).z).fold(f64::NEG_INFINITY, f64::max)
    }
}

/// The eight corners of a centred box with these half extents, in its own frame.
pub fn box_corners(half: [f64; 3]) -> impl Iterator<Item = DVec3> {
    let [hx, hy, hz] = half;
    (0..8).map(move |c| DVec3::new(if c & 1 == 0 { -hx } else { hx }, if c & 2 == 0 { -hy } else { hy }, if c & 4 == 0 { -hz } else { hz }))
}

/// A sole-sized box (6 × 10 × 2 cm, 0.1 kg) for the incline and the drop.
const SOLE: [f64; 3] = [0.03, 0.05, 0.01];
const SOLE_MASS: f64 = 0.1;
/// A leg-like tall box (4 cm wide along the tilt, 6 cm deep, 12 cm high, 0.2 kg) for
/// tipping: its balance tilt is atan(4/12) = 18.4°.
const TALL: [f64; 3] = [0.02, 0.03, 0.06];
const TALL_MASS: f64 = 0.2;
/// Tilt on either side of the balance angle for the tipping cases (rad).
const TIP_MARGIN: f64 = 5.0 * std::f64::consts::PI / 180.0;
/// Further tilt at which a falling box's fall time is read (rad); it meets the ground
/// with its side only at 90°.
const TIP_READ: f64 = 40.0 * std::f64::consts::PI / 180.0;
/// Incline angles either side of the friction angle (rad).
const STICK_MARGIN: f64 = 5.0 * std::f64::consts::PI / 180.0;
const SLIDE_MARGIN: f64 = 10.0 * std::f64::consts::PI / 180.0;
/// Drop height of the bottom face (m).
const DROP: f64 = 0.05;
/// Start yaw rate of the spinning sole (rad/s): its corners at 2.3 m/s. Fast enough that
/// the spin lasts 30 of the robot's steps, so the step's own error (about half a step's
/// turn) stays near 3 % of the angle.
const SPIN: f64 = 40.0;
/// Largest accepted lift of the sliding box's bottom face off the ground (m).
///
/// The closed form is a box sliding flat on its bottom face, and it does here: the
/// friction μN acts hz below the centre, and its moment is held by the normal force's
/// centre moving μ·hz = 1 cm down the slope, inside the sole's 3 cm half-length, so the
/// box tips only for μ > hx/hz = 3 (and sticks below atan μ either way). So the exact
/// lift is zero; 1 mm, the drop case's rebound tolerance, is the box tilted 1° along its
/// 6 cm (0.6° across its 10 cm) or hopping 1 mm clear, against a resting penetration
/// of 0.5 mm at most: more is a box rocking on an edge or in the air, whose friction is
/// not μ·m·g·cos θ, so its acceleration measures nothing.
const SLIDE_LIFT: f64 = 1e-3;

/// The box scenarios.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxScenario {
    /// 5° below the friction angle: the box must not move.
    InclineStick,
    /// 10° above it: it slides at g(sin θ − μ cos θ), flat on its bottom face.
    InclineSlide,
    /// `InclineStick` with the slope running diagonally, at 45° to the world's axes and
    /// the box's: Coulomb friction is the same in every direction, so it must not move
    /// either. A friction cone built from the two axis directions is not: a pyramid on
    /// four edges gives only μ/√2 along the diagonal (the box slides), independent
    /// clamps on the two axes √2·μ.
    DiagonalStick,
    /// `InclineSlide` along the diagonal: the same acceleration.
    DiagonalSlide,
    /// Dropped from 5 cm: no bounce, resting penetration ≤ 0.5 mm.
    Drop,
    /// Tilted on an edge 5° inside its balance angle: it rights itself.
    TipInside,
    /// 5° past it: it falls, in the inverted-pendulum time.
    TipPast,
    /// The same as `TipPast`, the box made of two welded halves: an articulated body
    /// must tip as the rigid one does.
    TipWelded,
    /// The sole flat on the ground, spinning about its centre at 40 rad/s: friction stops
    /// it after the angle a uniformly pressed 6 × 10 cm face gives, its torsional lever
    /// μN × 0.0312 m. Four corner points hold μN × 0.0583 m, 1.87× as much, and stop it in
    /// 0.53 of the angle: this is the case that measures how much yaw a loaded sole holds.
    Twist,
}

impl BoxScenario {
    /// Every box scenario.
    pub const ALL: [BoxScenario; 9] = [
        BoxScenario::InclineStick,
        BoxScenario::InclineSlide,
        BoxScenario::DiagonalStick,
        BoxScenario::DiagonalSlide,
        BoxScenario::Drop,
        BoxScenario::TipInside,
        BoxScenario::TipPast,
        BoxScenario::TipWelded,
        BoxScenario::Twist,
    ];

    fn friction() -> f64 {
        SimConfig::default().friction as f64
    }

    fn incline(self) -> f64 {
        let angle = Self::friction().atan();
        match self {
            BoxScenario::InclineStick | BoxScenario::DiagonalStick => angle - STICK_MARGIN,
            _ => angle + SLIDE_MARGIN,
        }
    }

    /// The downhill direction on the ground (a unit vector in x–y).
    fn downhill(self) -> [f64; 2] {
        match self {
            BoxScenario::DiagonalStick | BoxScenario::DiagonalSlide => [std::f64::consts::FRAC_1_SQRT_2; 2],
            _ => [1.0, 0.0],
        }
    }

    /// What the incline cases' names say of their slope: nothing along x, `diagonal-`.
    fn slope(self) -> &'static str {
        match self {
            BoxScenario::DiagonalStick | BoxScenario::DiagonalSlide => "diagonal-",
            _ => "",
        }
    }

    fn tip_start(self) -> f64 {
        let (_, balance) = box_on_edge(2.0 * TALL[0], 2.0 * TALL[2], G);
        match self {
            BoxScenario::TipInside => balance - TIP_MARGIN,
            _ => balance + TIP_MARGIN,
        }
    }

    /// The box and world of this scenario.
    pub fn run(self, contact: &ContactParams) -> BoxRun {
        let sim = SimConfig::default();
        let flat = BoxRun {
            name: "",
            half: SOLE,
            mass: SOLE_MASS,
            pos: [0.0, 0.0, SOLE[2]],
            quat: [0.0, 0.0, 0.0, 1.0],
            spin: 0.0,
            gravity: [0.0, 0.0, -G],
            friction: sim.friction as f64,
            restitution: sim.restitution as f64,
            dt: sim.dt as f64,
            seconds: 1.5,
            contact: *contact,
            welded: false,
        };
        match self {
            BoxScenario::InclineStick | BoxScenario::InclineSlide | BoxScenario::DiagonalStick | BoxScenario::DiagonalSlide => {
                let th = self.incline();
                let name = match self {
                    BoxScenario::InclineStick => "incline-stick",
                    BoxScenario::InclineSlide => "incline-slide",
                    BoxScenario::DiagonalStick => "diagonal-stick",
                    _ => "diagonal-slide",
                };
                let [dx, dy] = self.downhill();
                BoxRun { name, gravity: [G * th.sin() * dx, G * th.sin() * dy, -G * th.cos()], ..flat }
            }
            BoxScenario::Drop => BoxRun { name: "drop", pos: [0.0, 0.0, SOLE[2] + DROP], seconds: 2.0, ..flat },
            BoxScenario::Twist => BoxRun { name: "twist", spin: SPIN, seconds: 0.5, ..flat },
            BoxScenario::TipInside | BoxScenario::TipPast | BoxScenario::TipWelded => {
                let phi = self.tip_start();
                let q = DQuat::from_rotation_y(phi);
                // The +x bottom edge on the ground: its height below the centre is
                // hx·sin φ + hz·cos φ.
                let z = TALL[0] * phi.sin() + TALL[2] * phi.cos();
                let name = match self {
                    BoxScenario::TipInside => "tip-inside",
                    BoxScenario::TipPast => "tip-past",
                    _ => "tip-welded",
                };
                let welded = self == BoxScenario::TipWelded;
                BoxRun { name, half: TALL, mass: TALL_MASS, pos: [0.0, 0.0, z], quat: [q.x, q.y, q.z, q.w], seconds: 2.0, welded, ..flat }
            }
        }
    }

    /// Judges a trajectory of this scenario's box (its first sample the start state).
    pub fn judge(self, traj: &[Sample], engine: SuiteEngine) -> Vec<Case> {
        let run = self.run(&ContactParams::default());
        let (Some(first), Some(last)) = (traj.first(), traj.last()) else {
            return Vec::new();
        };
        match self {
            BoxScenario::InclineStick | BoxScenario::DiagonalStick => {
                // Along the slope: x, or the diagonal (the gravity is tilted that way).
                let [dx, dy] = self.downhill();
                let moved = ((last.pos[0] - first.pos[0]) * dx + (last.pos[1] - first.pos[1]) * dy).abs() * 1e3;
                vec![Case::judge(format!("incline/{}stick-travel", self.slope()), engine, moved, 0.0, 1.0, "mm")]
            }
            BoxScenario::InclineSlide | BoxScenario::DiagonalSlide => {
                // The second half, past any start transient: the acceleration is the
                // slope of a line fitted to every sample's velocity along the slope, not
                // two samples', which a box that rocks or hops can land anywhere; and the
                // box must stay flat on its face all the while (SLIDE_LIFT), or there is
                // no sliding to measure.
                let window: Vec<&Sample> = traj.iter().filter(|s| s.t >= run.seconds / 2.0).collect();
                let [dx, dy] = self.downhill();
                let a = least_squares_slope(window.iter().map(|s| (s.t, s.vel[0] * dx + s.vel[1] * dy)));
                let lift = window.iter().map(|s| run.bottom_face_lift(s)).fold(f64::NEG_INFINITY, f64::max);
                let expected = incline_acceleration(self.incline(), run.friction, G);
                vec![
                    Case::judge(format!("incline/{}slide-accel", self.slope()), engine, a, expected, 0.05 * expected, "m/s2"),
                    Case::judge(format!("incline/{}slide-lift", self.slope()), engine, lift * 1e3, 0.0, SLIDE_LIFT * 1e3, "mm"),
                ]
            }
            BoxScenario::Drop => {
                // The impact: the first sample, once falling, whose downward speed is gone.
                let falling = traj.iter().position(|s| s.vel[2] < -0.1);
                let stopped = falling.and_then(|k| traj[k..].iter().position(|s| s.vel[2] >= 0.0).map(|j| k + j));
                let rebound = stopped.map_or(f64::NAN, |k| traj[k..].iter().map(|s| run.lowest_corner(s)).fold(f64::NEG_INFINITY, f64::max));
                // Rebound: the lowest corner's highest point after the impact, above
                // where it comes to rest.
                let rest = run.lowest_corner(last);
                vec![
                    Case::judge("drop/rebound", engine, (rebound - rest) * 1e3, 0.0, 1.0, "mm"),
                    Case::judge("drop/penetration", engine, -rest * 1e3, 0.0, 0.5, "mm"),
                ]
            }
            BoxScenario::TipInside => {
                vec![Case::judge("tip/inside-final-tilt", engine, last.tilt().to_degrees(), 0.0, 1.0, "deg")]
            }
            BoxScenario::Twist => {
                // A box's yaw inertia over its mass: (w² + d²)/12 for its full sides.
                let [hx, hy, _] = run.half;
                let k2 = 4.0 * (hx * hx + hy * hy) / 12.0;
                let expected = spin_stop_angle(run.spin, run.friction, G, rectangle_mean_radius(hx, hy), k2);
                vec![Case::judge("twist/stop-angle", engine, yaw_turned(traj).to_degrees(), expected.to_degrees(), 0.1 * expected.to_degrees(), "deg")]
            }
            BoxScenario::TipPast | BoxScenario::TipWelded => {
                let start = self.tip_start();
                let (omega2, balance) = box_on_edge(2.0 * TALL[0], 2.0 * TALL[2], G);
                let expected = pendulum_fall_time(omega2, start - balance, start + TIP_READ - balance);
                let t = fall_time(traj, start + TIP_READ);
                let name = if self == BoxScenario::TipPast { "tip/past-fall-time" } else { "tip/welded-fall-time" };
                vec![Case::judge(name, engine, t, expected, 0.1 * expected, "s")]
            }
        }
    }
}

/// Slope of the least-squares line through `(x, y)` points; NaN for fewer than two
/// distinct x.
pub fn least_squares_slope(points: impl Iterator<Item = (f64, f64)> + Clone) -> f64 {
    let (n, sx, sy) = points.clone().fold((0.0, 0.0, 0.0), |(n, sx, sy), (x, y)| (n + 1.0, sx + x, sy + y));
    let (mx, my) = (sx / n, sy / n);
    let (sxy, sxx) = points.fold((0.0, 0.0), |(sxy, sxx), (x, y)| (sxy + (x - mx) * (y - my), sxx + (x - mx) * (x - mx)));
    if sxx > 0.0 { sxy / sxx } else { f64::NAN }
}

/// The yaw a trajectory turns through (rad, counterclockwise positive): the sum of its
/// steps' yaw changes, each the smaller way round, so a spin past half a turn counts
/// whole.
pub fn yaw_turned(traj: &[Sample]) -> f64 {
    let yaw = |s: &Sample| {
        let x = s.rotation() * DVec3::X;
        x.y.atan2(x.x)
    };
    traj.windows(2)
        .map(|w| {
            let d = yaw(&w[1]) - yaw(&w[0]);
            (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
        })
        .sum()
}

/// First time the tilt reaches `tilt` (rad); NaN if it never does.
pub fn fall_time(traj: &[Sample], tilt: f64) -> f64 {
    let t0 = traj.first().map_or(0.0, |s| s.t);
    traj.iter().find(|s| s.tilt() >= tilt).map_or(f64::NAN, |s| s.t - t0)
}
