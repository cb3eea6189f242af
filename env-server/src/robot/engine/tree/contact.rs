//! Contact and limit rows: unilateral constraints on the velocities, built for the points
//! near the ground and the joints near a limit, and solved by projected Gauss–Seidel
//! with friction in a circular cone.
//!
//! A contact point's three rows (normal z, friction x and y) are kept together: they
//! share the body's columns, J's three rows per column are the point's velocity per unit
//! rate, and one solve down the path gives all three.
//!
//! The solver works in the mass matrix factor's coordinates. With M̃ = Lᵀ D L, a row's
//! velocity under impulses λ is J ν* + ŷᵀ W with y = L⁻ᵀ Jᵀ, ŷ = D⁻¹ y and W = Σ y λ; y is
//! zero off the DoF path of the row's body, so a row costs two short loops over that path
//! (at most 12 entries on the Bioloid) instead of a dense M̃⁻¹ Jᵀ over every DoF, and the
//! velocities are recovered once at the end, ν = ν* + L⁻¹ D⁻¹ W.

use super::workspace::{Contact, Limit, Pool, Workspace};
use super::world::World;
use crate::robot::engine::contact::{rectangle_mean_radius, TreeContact, TreeFriction};
use rapier3d::glamx::{DMat3, DVec3};

/// Runs of consecutive items on the same body, as (first, past the last).
fn runs_of(bodies: impl Iterator<Item = usize>, runs: &mut Vec<(usize, usize)>) {
    runs.clear();
    let mut last = None;
    for (k, b) in bodies.enumerate() {
        match (last, runs.last_mut()) {
            (Some(l), Some(run)) if l == b => run.1 = k + 1,
            _ => runs.push((k, k + 1)),
        }
        last = Some(b);
    }
}

impl World {
    /// Contacts for points near the ground and limit rows for joints that would reach a
    /// limit within the step, at the free velocities `ws.nu`.
    #[inline(never)]
    pub(super) fn build_rows(&self, ws: &mut Workspace) {
        let dt = self.params.dt;
        let warm = self.params.contact.warm_start;
        let (v, w, nu_free) = (&ws.v, &ws.w, &ws.nu);
        let contacts = &mut ws.contacts;
        contacts.clear();
        let patches = &mut ws.patches;
        patches.clear();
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
            for (j, pt) in self.bodies[i].points.iter().enumerate() {
                let p = self.pos[i] + self.rot[i] * pt.local;
                let r = p - self.com[i];
                let vp = v[i] + w[i].cross(r);
                let gap = p.z - pt.radius;
                if gap > self.params.contact.margin + dt * (-vp.z).max(0.0) {
                    continue;
                }
                // The contact point is the sphere's lowest point; DoF c moves it at
                // v_c + ω_c × u: J's three rows (x, y, z) per column.
                let u = p - DVec3::Z * pt.radius - self.root_pos;
                let target = normal_target(&self.params.contact, gap, vp.z, dt, self.params.restitution, self.params.contact_stiffness_scale);
                let point = self.point_base[i] + j;
                let c = contacts.next(i, point, target, pt.friction, if warm { self.warm[point] } else { DVec3::ZERO });
                c.at = u + self.root_pos;
                // A box corner's friction goes to its body's patch; a rod tip keeps its own.
                c.in_patch = self.params.contact.friction == TreeFriction::Patch && pt.radius == 0.0;
                c.y.extend(self.cols[i].iter().map(|&k| {
                    let (om, vk) = self.motion[k];
                    vk + om.cross(u)
                }));
            }
        }
        if self.params.contact.friction == TreeFriction::Patch {
            runs_of(contacts.as_slice().iter().map(|c| c.body), &mut ws.runs);
            for &(start, end) in &ws.runs {
                self.build_patch(&mut contacts.as_mut_slice()[start..end], patches, warm);
            }
        }
        let limits = &mut ws.limits;
        limits.clear();
        for (d, dr) in self.drives.iter().enumerate() {
            let k = self.nr + d;
            let body = self.dof_body[d];
            let (q, qd) = (self.q[d], nu_free[k]);
            for (side, (sign, gap)) in [(1.0, q - dr.limits[0]), (-1.0, dr.limits[1] - q)].into_iter().enumerate() {
                let closing = -sign * qd;
                if gap > dt * closing.max(0.0) {
                    continue;
                }
                let target = normal_target(&self.params.contact, gap, sign * qd, dt, 0.0, 1.0);
                // The body's columns end with its own DoF, k.
                let slot = 2 * d + side;
                let row = limits.next(body, slot, target, if warm { self.warm_limit[slot] } else { 0.0 });
                let m = self.cols[body].len();
                row.y.resize(m, 0.0);
                row.y[m - 1] = sign;
            }
        }
        let mass = &ws.mass;
        let inv = |d: f64| if d > 1e-12 { 1.0 / d } else { 0.0 };
        for c in contacts.iter_mut().chain(patches.iter_mut()) {
            let cols = &self.cols[c.body];
            c.free = c.y.iter().zip(cols).fold(DVec3::ZERO, |s, (&j, &k)| s + j * nu_free[k]);
            mass.solve_lt_on_path(cols, &mut c.y);
            c.y_hat.extend(c.y.iter().zip(cols).map(|(&y, &k)| y * mass.inv_d(k)));
            let d = c.y.iter().zip(&c.y_hat).fold(DVec3::ZERO, |s, (&a, &b)| s + a * b);
            c.inv_diag = DVec3::new(inv(d.x), inv(d.y), inv(d.z));
        }
        for p in patches.iter_mut() {
            let block = p.y.iter().zip(&p.y_hat).fold(DMat3::ZERO, |m, (y, h)| m + DMat3::from_cols(*y * h.x, *y * h.y, *y * h.z));
            p.inv_block = patch_inverse(block, p.lever > 0.0, p.inv_diag);
        }
        for r in limits.iter_mut() {
            let cols = &self.cols[r.body];
            r.free = r.y.iter().zip(cols).map(|(&j, &k)| j * nu_free[k]).sum();
            mass.solve_lt_on_path(cols, &mut r.y);
            r.y_hat.extend(r.y.iter().zip(cols).map(|(&y, &k)| y * mass.inv_d(k)));
            r.inv_diag = inv(r.y.iter().zip(&r.y_hat).map(|(a, b)| a * b).sum());
        }
    }

    /// The friction patch of one body's run of contacts: a force at the centre of
    /// pressure of its box corners on the ground and a twist about the vertical, their
    /// bound the corners' normals summed ([`TreeFriction::Patch`]). The corners' own cones
    /// are emptied; a run without corners (rod tips only) gets no patch.
    ///
    /// Friction acts where the sole is pressed, so the centre and the spread are weighted
    /// by each corner's normal impulse of the step before (the warm start's; equal weights
    /// when none was loaded, or without a warm start). Unweighted, a sole rolling onto its
    /// toes, its heel corners still within the margin but carrying nothing, kept a centre
    /// mid-sole and the whole face's lever: it held twist about a point it no longer stood
    /// on, and the uncoupled Table 1 network turned on its soles for 7 s where it tips
    /// over its toes in 0.8 s on the corners, in rapier and in MuJoCo.
    fn build_patch(&self, run: &mut [Contact], patches: &mut Pool<Contact>, warm: bool) {
        let corners = || run.iter().filter(|c| c.in_patch);
        let Some((body, mu)) = corners().next().map(|c| (c.body, c.mu)) else { return };
        let n = corners().count();
        let loaded: f64 = corners().map(|c| c.impulse.z.max(0.0)).sum();
        let weight = |c: &Contact| if loaded > 0.0 { c.impulse.z.max(0.0) / loaded } else { 1.0 / n as f64 };
        let centre = corners().fold(DVec3::ZERO, |s, c| s + c.at * weight(c));
        // The spread's principal half-extents: for a rectangle's corners the eigenvalues
        // of their horizontal covariance are the squared half sides, in any orientation.
        let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
        for c in corners() {
            let (d, w) = (c.at - centre, weight(c));
            sxx += w * d.x * d.x;
            syy += w * d.y * d.y;
            sxy += w * d.x * d.y;
        }
        let (mean, dev) = (0.5 * (sxx + syy), (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt());
        let lever = rectangle_mean_radius((mean + dev).max(0.0).sqrt(), (mean - dev).max(0.0).sqrt());
        for c in run.iter_mut().filter(|c| c.in_patch) {
            c.mu = 0.0;
        }
        let p = patches.next(body, body, 0.0, mu, if warm { self.warm_patch[body] } else { DVec3::ZERO });
        p.at = DVec3::new(centre.x, centre.y, 0.0);
        p.lever = lever;
        let u = p.at - self.root_pos;
        p.y.extend(self.cols[body].iter().map(|&k| {
            let (om, vk) = self.motion[k];
            let v = vk + om.cross(u);
            DVec3::new(v.x, v.y, om.z)
        }));
    }

    /// Projected Gauss–Seidel over this step's contacts and limits, then `ws.nu` updated
    /// by their impulses.
    ///
    /// Contacts come in runs on one body, and a run touches only that body's columns:
    /// each sweep gathers them into a short contiguous buffer, solves the run there and
    /// scatters them back.
    #[inline(never)]
    pub(super) fn solve_rows(&self, ws: &mut Workspace) {
        let acc = &mut ws.impulse_lt[..];
        acc.iter_mut().for_each(|x| *x = 0.0);
        let (contacts, limits, patches) = (ws.contacts.as_mut_slice(), ws.limits.as_mut_slice(), ws.patches.as_mut_slice());
        if contacts.is_empty() && limits.is_empty() {
            return;
        }
        let (contact_runs, limit_runs) = (&mut ws.runs, &mut ws.limit_runs);
        runs_of(contacts.iter().map(|c| c.body), contact_runs);
        runs_of(limits.iter().map(|r| r.body), limit_runs);
        // Warm-started impulses already act: start the sum from them.
        for c in contacts.iter().chain(patches.iter()) {
            if c.impulse != DVec3::ZERO {
                for (&k, y) in self.cols[c.body].iter().zip(&c.y) {
                    acc[k] += c.impulse.z * y.z;
                    acc[k] += c.impulse.x * y.x;
                    acc[k] += c.impulse.y * y.y;
                }
            }
        }
        for r in limits.iter() {
            if r.impulse != 0.0 {
                for (&k, &y) in self.cols[r.body].iter().zip(&r.y) {
                    acc[k] += r.impulse * y;
                }
            }
        }
        let local = &mut ws.local;
        for _ in 0..self.params.contact.sweeps {
            // Each run's points (their normals, and the friction of any point outside a
            // patch), then its body's patch, if it has one, in the bound those normals now
            // give. Runs and patches are both in body order.
            let mut next = 0;
            sweep_runs(contact_runs, contacts, |c| c.body, &self.cols, acc, local, |run, local| {
                for c in run.iter_mut() {
                    solve_contact(c, local);
                }
                if let Some(p) = patches.get_mut(next).filter(|p| p.body == run[0].body) {
                    let normal = run.iter().filter(|c| c.in_patch).map(|c| c.impulse.z).sum();
                    solve_patch(p, local, normal);
                    next += 1;
                }
            });
            sweep_runs(limit_runs, limits, |r| r.body, &self.cols, acc, local, |run, local| {
                for r in run.iter_mut() {
                    solve_limit(r, local);
                }
            });
        }
        ws.mass.solve_dl(acc);
        for (v, dv) in ws.nu.iter_mut().zip(acc.iter()) {
            *v += dv;
        }
    }
}

/// One sweep over `runs` of `items`: each run's body columns gathered from `acc` into
/// `local`, the run solved there by `solve_run`, and the columns scattered back.
fn sweep_runs<T>(runs: &[(usize, usize)], items: &mut [T], body: impl Fn(&T) -> usize, cols: &[Vec<usize>], acc: &mut [f64], local: &mut Vec<f64>, mut solve_run: impl FnMut(&mut [T], &mut [f64])) {
    for &(start, end) in runs {
        let cols = &cols[body(&items[start])];
        local.clear();
        local.extend(cols.iter().map(|&c| acc[c]));
        solve_run(&mut items[start..end], local);
        for (&c, &x) in cols.iter().zip(local.iter()) {
            acc[c] = x;
        }
    }
}

/// The inverse of a patch's block of J M̃⁻¹ Jᵀ (force x, y and twist), or of its force
/// rows alone when it holds no twist. A patch's three rows act on one body, and unless
/// that body's centre of mass is over the patch a force there also turns it: solved one
/// by one (a diagonal), the rows undo each other's work, and with the sweeps' budget the
/// sole slips and turns where the closed form holds it. A block too ill-conditioned to
/// invert (a degenerate body path) keeps the diagonal.
fn patch_inverse(block: DMat3, twist: bool, diagonal: DVec3) -> DMat3 {
    let scale = block.x_axis.x.abs().max(block.y_axis.y.abs()).max(block.z_axis.z.abs());
    if twist {
        let det = block.determinant();
        if det.is_finite() && det.abs() > 1e-9 * scale.powi(3) {
            return block.inverse();
        }
        return DMat3::from_diagonal(diagonal);
    }
    let (a, b, c) = (block.x_axis.x, block.y_axis.x, block.y_axis.y);
    let det = a * c - b * b;
    if det.is_finite() && det.abs() > 1e-9 * scale * scale {
        DMat3::from_cols(DVec3::new(c, -b, 0.0) / det, DVec3::new(-b, a, 0.0) / det, DVec3::ZERO)
    } else {
        DMat3::from_diagonal(DVec3::new(diagonal.x, diagonal.y, 0.0))
    }
}

/// One Gauss–Seidel update of a friction patch under the normal impulse `normal` of its
/// points: force (x, y) and twist (z) each towards zero velocity, then projected into the
/// elliptic limit surface |f|² + (τ/r)² ≤ (μN)² (a patch of no spread holds no twist).
fn solve_patch(p: &mut Contact, acc: &mut [f64], normal: f64) {
    let s = p.y_hat.iter().zip(acc.iter()).fold(DVec3::ZERO, |s, (h, &a)| s + *h * a);
    let vel = p.free + s;
    let mut i = p.impulse - p.inv_block * vel;
    let limit = p.mu * normal;
    let twist = if p.lever > 0.0 { i.z / p.lever } else { 0.0 };
    let norm = (i.x * i.x + i.y * i.y + twist * twist).sqrt();
    if norm > limit {
        let k = if norm > 0.0 { limit / norm } else { 0.0 };
        i *= k;
    }
    if p.lever <= 0.0 {
        i.z = 0.0;
    }
    let d = i - p.impulse;
    p.impulse = i;
    if d != DVec3::ZERO {
        for (a, y) in acc.iter_mut().zip(&p.y) {
            *a += d.x * y.x + d.y * y.y + d.z * y.z;
        }
    }
}

/// One Gauss–Seidel update of a contact: its normal, then its friction in the cone the
/// new normal impulse allows. `acc` is L⁻ᵀJᵀλ on the contact body's columns.
///
/// The sums over columns are split over alternating columns into two partial sums each:
/// the sweeps are bound by the latency of one long chain of additions, and two chains
/// halve it. The order is fixed, so the result is still the same bits every run.
fn solve_contact(c: &mut Contact, acc: &mut [f64]) {
    let mut s = [0.0; 2];
    for (k, (h, &a)) in c.y_hat.iter().zip(acc.iter()).enumerate() {
        s[k & 1] += h.z * a;
    }
    let vn = c.free.z + (s[0] + s[1]);
    let normal = (c.impulse.z + (c.target - vn) * c.inv_diag.z).max(0.0);
    let dn = normal - c.impulse.z;
    c.impulse.z = normal;
    if c.mu == 0.0 {
        // No friction of its own (a corner whose friction is its body's patch, or a
        // frictionless world): the friction rows could only hold zero, so skip them. The
        // result is the same bits as solving them: a zero bound scales them to (signed)
        // zero, which pushes nothing.
        let (ix, iy) = (c.impulse.x, c.impulse.y);
        c.impulse.x = 0.0;
        c.impulse.y = 0.0;
        for (a, y) in acc.iter_mut().zip(&c.y) {
            if dn != 0.0 {
                *a += dn * y.z;
            }
            if ix != 0.0 || iy != 0.0 {
                *a -= ix * y.x;
                *a -= iy * y.y;
            }
        }
        return;
    }
    // The normal's push and the friction rows' velocities in one pass: each column is
    // pushed before it is read, as two passes would.
    let (mut sx, mut sy) = ([0.0; 2], [0.0; 2]);
    for (k, ((a, y), h)) in acc.iter_mut().zip(&c.y).zip(&c.y_hat).enumerate() {
        if dn != 0.0 {
            *a += dn * y.z;
        }
        sx[k & 1] += h.x * *a;
        sy[k & 1] += h.y * *a;
    }
    let (sx, sy) = (sx[0] + sx[1], sy[0] + sy[1]);
    let limit = c.mu * normal;
    let mut ix = c.impulse.x - (c.free.x + sx) * c.inv_diag.x;
    let mut iy = c.impulse.y - (c.free.y + sy) * c.inv_diag.y;
    let norm = (ix * ix + iy * iy).sqrt();
    if norm > limit {
        let s = if norm > 0.0 { limit / norm } else { 0.0 };
        ix *= s;
        iy *= s;
    }
    let (dx, dy) = (ix - c.impulse.x, iy - c.impulse.y);
    c.impulse.x = ix;
    c.impulse.y = iy;
    if dx != 0.0 || dy != 0.0 {
        for (a, y) in acc.iter_mut().zip(&c.y) {
            *a += dx * y.x;
            *a += dy * y.y;
        }
    }
}

/// One Gauss–Seidel update of a joint limit.
fn solve_limit(r: &mut Limit, acc: &mut [f64]) {
    let vel = r.free + r.y_hat.iter().zip(acc.iter()).fold(0.0, |s, (&h, &a)| s + h * a);
    let new = (r.impulse + (r.target - vel) * r.inv_diag).max(0.0);
    let delta = new - r.impulse;
    r.impulse = new;
    if delta != 0.0 {
        for (a, &y) in acc.iter_mut().zip(&r.y) {
            *a += delta * y;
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
