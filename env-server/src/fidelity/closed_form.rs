//! The textbook answers the suite checks the engines against.

/// Acceleration (m/s²) down a plane inclined at `theta` (rad) with Coulomb friction `mu`
/// under gravity `g`: g(sin θ − μ cos θ) once it slides, 0 while it sticks (below
/// atan μ the static friction holds it).
pub fn incline_acceleration(theta: f64, mu: f64, g: f64) -> f64 {
    (g * (theta.sin() - mu * theta.cos())).max(0.0)
}

/// A rigid body pivoting about a fixed, non-slipping edge: the inverted pendulum. `omega2`
/// is m·g·r / I_edge (1/s²), with r the distance from the edge to the centre of mass and
/// I_edge the moment of inertia about the edge.
///
/// With θ the angle of the edge-to-centre line from the vertical, energy gives
/// ½θ̇² = ω²(cos θ₀ − cos θ) from rest at θ₀, so the time from θ₀ to θ₁ is
/// t = ∫ dθ / √(2ω²(cos θ₀ − cos θ)). The integrand is singular (as 1/√(θ − θ₀)) at the
/// start; with θ = θ₀ + u² it becomes smooth, and Simpson's rule on u is exact to far
/// below any engine's error. Small angles give back t = acosh(θ₁/θ₀)/ω (tested).
pub fn pendulum_fall_time(omega2: f64, theta0: f64, theta1: f64) -> f64 {
    if !(omega2 > 0.0 && theta0 > 0.0 && theta1 > theta0) {
        return f64::NAN;
    }
    let integrand = |u: f64| {
        if u == 0.0 {
            // The limit of 2u / √(2ω²(cos θ₀ − cos(θ₀ + u²))) as u → 0.
            2.0 / (2.0 * omega2 * theta0.sin()).sqrt()
        } else {
            2.0 * u / (2.0 * omega2 * (theta0.cos() - (theta0 + u * u).cos())).sqrt()
        }
    };
    let n = 2000;
    let top = (theta1 - theta0).sqrt();
    let h = top / n as f64;
    let inner: f64 = (1..n).map(|k| integrand(k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 }).sum();
    h / 3.0 * (integrand(0.0) + inner + integrand(top))
}

/// A uniform box of width `w` (along the tilt) and height `h` on one bottom edge:
/// ω² = m g r / I_edge with r = ½√(w² + h²) and I_edge = m(w² + h²)/3, and its balance
/// tilt atan(w / h), where the centre of mass is straight above the edge.
pub fn box_on_edge(w: f64, h: f64, g: f64) -> (f64, f64) {
    let d = (w * w + h * h).sqrt();
    (3.0 * g / (2.0 * d), (w / h).atan())
}

/// Mean distance from the centre of a uniform rectangle with half sides `a` and `b`: the
/// torsional lever of a flat face spinning under uniform pressure. The tree engine's
/// friction patch uses the same closed form, so it is tested here against a direct
/// integration.
pub use crate::robot::engine::contact::rectangle_mean_radius;

/// Angle (rad) a body turns through when it spins flat on the ground from `omega0`
/// (rad/s) until friction stops it: the friction torque μ m g r is constant while it
/// spins, so ω falls linearly at α = μ g r / k² and the angle is ω₀² / 2α. `r` is the
/// torsional lever ([`rectangle_mean_radius`] for a flat rectangular face under uniform
/// pressure), `k2` the body's yaw moment of inertia over its mass (m²).
pub fn spin_stop_angle(omega0: f64, mu: f64, g: f64, r: f64, k2: f64) -> f64 {
    let alpha = mu * g * r / k2;
    omega0 * omega0 / (2.0 * alpha)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mean_radius_of_a_square_and_of_a_segment() {
        // A square of half side a: a(√2 + ln(1 + √2))/3.
        let a = 0.04;
        let square = a * (2f64.sqrt() + (1.0 + 2f64.sqrt()).ln()) / 3.0;
        assert!((rectangle_mean_radius(a, a) - square).abs() < 1e-12);
        // Thin rectangles tend to the segment's quarter length, continuously.
        assert!((rectangle_mean_radius(1e-9, 0.05) - 0.025).abs() < 1e-8);
        assert_eq!(rectangle_mean_radius(0.0, 0.05), 0.025);
        // The sole (6 x 10 cm): 0.0312 m, against 0.0583 m to its corners.
        let sole = rectangle_mean_radius(0.03, 0.05);
        assert!((sole - 0.03119).abs() < 1e-5, "{sole}");
        // By Monte Carlo's cousin, the midpoint rule on a fine grid.
        let n = 400;
        let mut sum = 0.0;
        for i in 0..n {
            for j in 0..n {
                let (x, y) = ((i as f64 + 0.5) / n as f64 * 0.03, (j as f64 + 0.5) / n as f64 * 0.05);
                sum += (x * x + y * y).sqrt();
            }
        }
        assert!((sum / (n * n) as f64 - sole).abs() < 1e-6);
    }

    #[test]
    fn a_spin_stops_in_the_angle_its_constant_deceleration_gives() {
        // Stepping ω down at the constant α gives back ω₀²/2α.
        let (omega0, mu, g, r, k2): (f64, f64, f64, f64, f64) = (40.0, 1.0, 9.81, 0.0312, 0.001133);
        let alpha = mu * g * r / k2;
        let (mut w, mut angle, dt): (f64, f64, f64) = (omega0, 0.0, 1e-6);
        while w > 0.0 {
            angle += (w - 0.5 * alpha * dt).max(0.0) * dt;
            w -= alpha * dt;
        }
        assert!((angle / spin_stop_angle(omega0, mu, g, r, k2) - 1.0).abs() < 1e-4);
    }

    #[test]
    fn small_tilts_give_the_linear_pendulum_time() {
        let omega2: f64 = 40.0;
        let (t0, t1): (f64, f64) = (1e-4, 1e-2);
        let linear = (t1 / t0).acosh() / omega2.sqrt();
        let t = pendulum_fall_time(omega2, t0, t1);
        assert!((t / linear - 1.0).abs() < 1e-3, "{t} against {linear}");
    }

    #[test]
    fn large_tilts_fall_more_slowly_than_the_linear_pendulum_says() {
        // sin θ < θ: the true torque is smaller than the linearised one.
        let omega2: f64 = 40.0;
        let (t0, t1): (f64, f64) = (0.1, 1.2);
        let linear = (t1 / t0).acosh() / omega2.sqrt();
        assert!(pendulum_fall_time(omega2, t0, t1) > linear);
    }

    #[test]
    fn the_incline_sticks_up_to_the_friction_angle() {
        assert_eq!(incline_acceleration(0.7, 1.0, 9.81), 0.0);
        let a = incline_acceleration(1.0, 1.0, 9.81);
        assert!((a - 9.81 * (1f64.sin() - 1f64.cos())).abs() < 1e-12);
    }
}
