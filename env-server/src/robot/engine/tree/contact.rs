//! Contact and limit rows: unilateral constraints on the velocities, built for the points
//! near the ground and the joints near a limit, and solved by projected Gauss–Seidel
//! with friction in a circular cone.
//!
//! The solver works in the mass matrix factor's coordinates. With M̃ = Lᵀ D L, a row's
//! velocity under impulses λ is J ν* + ŷᵀ W with y = L⁻ᵀ Jᵀ, ŷ = D⁻¹ y and W = Σ y λ; y is
//! zero off the DoF path of the row's body, so a row costs two short loops over that path
//! (at most 12 entries on the Bioloid) instead of a dense M̃⁻¹ Jᵀ over every DoF, and the
//! velocities are recovered once at the end, ν = ν* + L⁻¹ D⁻¹ W.

use super::workspace::{Row, RowKind, Workspace};
use super::world::World;
use crate::robot::engine::contact::TreeContact;
use rapier3d::glamx::DVec3;

/// The next free row of `rows`, reusing a kept one (the workspace holds as many as a
/// step can need, so the push is only a safeguard).
fn next_row<'a>(rows: &'a mut Vec<Row>, num_rows: &mut usize, body: usize, target: f64, kind: RowKind) -> &'a mut Row {
    if *num_rows == rows.len() {
        rows.push(Row::with_capacity(0));
    }
    let r = &mut rows[*num_rows];
    *num_rows += 1;
    r.reset(body, target, kind);
    r
}

impl World {
    /// Contact rows for points near the ground and limit rows for joints that would reach
    /// a limit within the step, at the free velocities `ws.nu`.
    #[inline(never)]
    pub(super) fn build_rows(&self, ws: &mut Workspace) {
        let dt = self.params.dt;
        let (v, w, nu_free) = (&ws.v, &ws.w, &ws.nu);
        let (rows, num_rows) = (&mut ws.rows, &mut ws.num_rows);
        *num_rows = 0;
        for i in 0..self.bodies.len() {
            // Most bodies are far from the ground: skip one whose every point is, judged by
            // a sphere round its origin holding them all, moving at most as fast as the
            // origin plus |ω| times the sphere's radius. Each point's own test below is
            // implied, so the skip changes no result.
            let reach = self.reach[i];
            if reach.is_finite() {
                let origin_speed = (v[i] + w[i].cross(self.pos[i] - self.com[i])).length();
                if self.pos[i].z - reach > self.params.contact.margin + dt * (origin_speed + w[i].length() * reach) + 1e-9 {
                    continue;
                }
            }
            for pt in &self.bodies[i].points {
                let p = self.pos[i] + self.rot[i] * pt.local;
                let r = p - self.com[i];
                let vp = v[i] + w[i].cross(r);
                let gap = p.z - pt.radius;
                if gap > self.params.contact.margin + dt * (-vp.z).max(0.0) {
                    continue;
                }
                // The contact point is the sphere's lowest point; DoF c moves it at
                // v_c + ω_c × u, so J_c = dir·v_c + ω_c·(u × dir).
                let u = p - DVec3::Z * pt.radius - self.root_pos;
                let normal = *num_rows;
                for (dir, kind) in [
                    (DVec3::Z, RowKind::Unilateral { body: i }),
                    (DVec3::X, RowKind::FrictionX { normal, mu: pt.friction }),
                    (DVec3::Y, RowKind::FrictionY),
                ] {
                    let target = if dir == DVec3::Z { normal_target(&self.params.contact, gap, vp.z, dt, self.params.restitution, self.params.contact_stiffness_scale) } else { 0.0 };
                    let arm = u.cross(dir);
                    let row = next_row(rows, num_rows, i, target, kind);
                    row.y.extend(self.cols[i].iter().map(|&c| {
                        let (om, vc) = self.motion[c];
                        dir.dot(vc) + om.dot(arm)
                    }));
                }
            }
        }
        for (d, dr) in self.drives.iter().enumerate() {
            let k = self.nr + d;
            let body = self.dof_body[d];
            let (q, qd) = (self.q[d], nu_free[k]);
            for (sign, gap) in [(1.0, q - dr.limits[0]), (-1.0, dr.limits[1] - q)] {
                let closing = -sign * qd;
                if gap > dt * closing.max(0.0) {
                    continue;
                }
                let target = normal_target(&self.params.contact, gap, sign * qd, dt, 0.0, 1.0);
                // The body's columns end with its own DoF, k.
                let row = next_row(rows, num_rows, body, target, RowKind::Unilateral { body: usize::MAX });
                let m = self.cols[body].len();
                row.y.resize(m, 0.0);
                row.y[m - 1] = sign;
            }
        }
        for r in &mut rows[..*num_rows] {
            let cols = &self.cols[r.body];
            r.free = r.y.iter().zip(cols).map(|(&j, &c)| j * nu_free[c]).sum();
            ws.mass.solve_lt_on_path(cols, &mut r.y);
            r.y_hat.extend(r.y.iter().zip(cols).map(|(&y, &c)| y * ws.mass.inv_d(c)));
            let d: f64 = r.y.iter().zip(&r.y_hat).map(|(a, b)| a * b).sum();
            r.inv_diag = if d > 1e-12 { 1.0 / d } else { 0.0 };
        }
    }

    /// Projected Gauss–Seidel over this step's rows, then `ws.nu` updated by their
    /// impulses.
    #[inline(never)]
    pub(super) fn solve_rows(&self, ws: &mut Workspace) {
        let rows = &mut ws.rows[..ws.num_rows];
        let acc = &mut ws.impulse_lt[..];
        acc.iter_mut().for_each(|x| *x = 0.0);
        if rows.is_empty() {
            return;
        }
        let cols = &self.cols;
        let vel = |r: &Row, acc: &[f64]| r.free + r.y_hat.iter().zip(&cols[r.body]).map(|(&h, &c)| h * acc[c]).sum::<f64>();
        let push = |r: &Row, delta: f64, acc: &mut [f64]| {
            if delta != 0.0 {
                for (&y, &c) in r.y.iter().zip(&cols[r.body]) {
                    acc[c] += delta * y;
                }
            }
        };
        for _ in 0..self.params.contact.sweeps {
            let mut k = 0;
            while k < rows.len() {
                match rows[k].kind {
                    RowKind::Unilateral { .. } => {
                        let r = &mut rows[k];
                        let new = (r.impulse + (r.target - vel(r, acc)) * r.inv_diag).max(0.0);
                        let delta = new - r.impulse;
                        r.impulse = new;
                        push(r, delta, acc);
                        k += 1;
                    }
                    RowKind::FrictionX { normal, mu } => {
                        let limit = mu * rows[normal].impulse;
                        let (rx, ry) = rows.split_at_mut(k + 1);
                        let (rx, ry) = (&mut rx[k], &mut ry[0]);
                        let (vx, vy) = (vel(rx, acc), vel(ry, acc));
                        let mut ix = rx.impulse - vx * rx.inv_diag;
                        let mut iy = ry.impulse - vy * ry.inv_diag;
                        let norm = (ix * ix + iy * iy).sqrt();
                        if norm > limit {
                            let s = if norm > 0.0 { limit / norm } else { 0.0 };
                            ix *= s;
                            iy *= s;
                        }
                        push(rx, ix - rx.impulse, acc);
                        push(ry, iy - ry.impulse, acc);
                        rx.impulse = ix;
                        ry.impulse = iy;
                        k += 2;
                    }
                    RowKind::FrictionY => k += 1,
                }
            }
        }
        ws.mass.solve_dl(acc);
        for (v, dv) in ws.nu.iter_mut().zip(acc.iter()) {
            *v += dv;
        }
    }
}

/// The least normal velocity allowed at a gap: close a positive gap exactly within the
/// step, push a penetration out gently (faster by `stiffness_scale`, never more than the
/// whole penetration in one step), and bounce back a fast impact by `restitution`. The
/// push-out leaves `c.slop` alone, so resting contact does not jitter, and is capped at
/// `c.max_push_out`, so a deep penetration is corrected without a kick.
fn normal_target(c: &TreeContact, gap: f64, normal_velocity: f64, dt: f64, restitution: f64, stiffness_scale: f64) -> f64 {
    let rate = (c.baumgarte * stiffness_scale).min(1.0);
    let t = if gap > 0.0 { -gap / dt } else { (rate * (-gap - c.slop).max(0.0) / dt).min(c.max_push_out) };
    if restitution > 0.0 && normal_velocity < -0.1 {
        t.max(-restitution * normal_velocity)
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stiffer_contact_pushes_a_penetration_out_faster_but_never_past_it_in_a_step() {
        let (gap, dt, c) = (-0.002, 0.005, TreeContact::default());
        let nominal = normal_target(&c, gap, 0.0, dt, 0.0, 1.0);
        assert!((normal_target(&c, gap, 0.0, dt, 0.0, 2.0) - 2.0 * nominal).abs() < 1e-12);
        // A factor past 1 / baumgarte pushes out all of the penetration beyond the slop.
        assert_eq!(normal_target(&c, gap, 0.0, dt, 0.0, 50.0), (-gap - c.slop) / dt);
        // Within the slop and at a positive gap the factor changes nothing.
        assert_eq!(normal_target(&c, -0.0002, 0.0, dt, 0.0, 3.0), 0.0);
        assert_eq!(normal_target(&c, 0.001, 0.0, dt, 0.0, 3.0), normal_target(&c, 0.001, 0.0, dt, 0.0, 1.0));
    }
}
