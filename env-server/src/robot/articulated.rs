//! cpggym's own articulated-body engine: the robot as one kinematic tree in reduced
//! coordinates, standing on a flat ground.
//!
//! Why our own: rapier's multibody builds its mass matrix densely, every link's
//! Jacobian over all 24 DoF, and that alone was half of every step (docs/benchmarks.md).
//! Here a link's Jacobian has only the columns of its ancestors' joints and the root,
//! and everything the Bioloid needs is all there is: revolute joints with armature and
//! an implicit AX-12A servo, joint limits, and point contacts of boxes and rod tips
//! against the plane z = 0 with Coulomb friction.
//!
//! One step (semi-implicit Euler, velocity-level constraints):
//! 1. forward kinematics, link Jacobians and the joint-space mass matrix M;
//! 2. bias forces h (gravity, Coriolis, centrifugal) by a recursion down the tree;
//! 3. the servo as an implicit spring-damper: `k·dt² + d·dt` on M's diagonal, so the
//!    stiff servo is stable at any step; a joint whose drive would exceed the torque
//!    limit gets the limit as an explicit torque instead;
//! 4. free velocities `ν* = ν + dt·M̃⁻¹(τ − h)` by a Cholesky factorisation;
//! 5. projected Gauss–Seidel over the contact and limit rows, each unilateral with a
//!    speculative margin (a gap closes exactly at the step that reaches it, so nothing
//!    overshoots) and Baumgarte push-out of any residual penetration; friction in a
//!    circular cone;
//! 6. positions from the new velocities.
//!
//! Everything is plain sequential f64 arithmetic: the same inputs give the same bits.

use rapier3d::glamx::{DMat3, DQuat, DVec3};

/// Push-out rate of a residual penetration, per step (Baumgarte).
const BAUMGARTE: f64 = 0.2;
/// Penetration left alone (m): pushing it out too would make resting contact jitter.
const SLOP: f64 = 0.0005;
/// Fastest push-out (m/s), so a deep penetration is corrected without a kick.
const MAX_PUSH_OUT: f64 = 0.5;
/// Gap (m) below which a point gets a contact row even at rest.
const CONTACT_MARGIN: f64 = 0.002;
/// Gauss–Seidel sweeps per step. Each costs about 2·rows·DoF flops, a few per cent of
/// the step; 16 settle a standing robot's contacts (tested).
const SWEEPS: usize = 16;

/// How the root (the torso) moves relative to the world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RootJoint {
    /// Six DoF: free-floating.
    Free,
    /// The support arm: x, z and pitch (about world y through the torso origin).
    Sagittal,
    /// Fixed in the world.
    Fixed,
}

impl RootJoint {
    /// World axes of the root's linear and angular DoF, in ν order.
    fn axes(self) -> (Vec<DVec3>, Vec<DVec3>) {
        match self {
            RootJoint::Free => (vec![DVec3::X, DVec3::Y, DVec3::Z], vec![DVec3::X, DVec3::Y, DVec3::Z]),
            RootJoint::Sagittal => (vec![DVec3::X, DVec3::Z], vec![DVec3::Y]),
            RootJoint::Fixed => (Vec::new(), Vec::new()),
        }
    }
}

/// A point that can touch the ground: a box corner, or the centre of a rod tip's sphere.
#[derive(Debug, Clone, Copy)]
pub struct ContactPoint {
    /// Position in the body frame (m).
    pub local: DVec3,
    /// Radius of the sphere around it (0 for a box corner).
    pub radius: f64,
    /// Friction coefficient with the ground.
    pub friction: f64,
}

/// One rigid body of the tree.
#[derive(Debug, Clone)]
pub struct Body {
    /// Parent body (`None` for the root, which must be body 0).
    pub parent: Option<usize>,
    /// Frame of the joint in the parent's frame: the child's frame at angle 0.
    pub origin: (DVec3, DQuat),
    /// The joint's DoF, as an index into the joint coordinates; `None`: welded.
    pub dof: Option<usize>,
    /// Unit joint axis in the joint frame.
    pub axis: DVec3,
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the body frame.
    pub com: DVec3,
    /// Principal moments of inertia about the centre of mass, in the body frame's axes.
    pub inertia: DVec3,
    /// Points that meet the ground.
    pub points: Vec<ContactPoint>,
}

/// A joint coordinate's drive and limits.
#[derive(Debug, Clone, Copy)]
pub struct JointDrive {
    /// Lower and upper limit (rad).
    pub limits: [f64; 2],
    /// Reflected rotor inertia (kg·m²).
    pub armature: f64,
    /// Viscous damping outside the torque limit (N·m·s/rad): the back-EMF.
    pub damping: f64,
    /// Position stiffness (N·m/rad); 0: unservoed.
    pub stiffness: f64,
    /// Largest drive torque (N·m).
    pub torque_limit: f64,
}

/// World parameters.
#[derive(Debug, Clone, Copy)]
pub struct WorldParams {
    /// Time step (s).
    pub dt: f64,
    /// Gravity (m/s²).
    pub gravity: DVec3,
    /// Ground restitution (0: plastic impacts).
    pub restitution: f64,
}

/// A unilateral constraint row: `J·ν ≥ target`, impulse `λ ≥ 0`, or a friction row tied
/// to the normal before it.
#[derive(Debug, Clone)]
struct Row {
    /// Columns of ν this row touches and its coefficients there.
    cols: Vec<(usize, f64)>,
    /// M̃⁻¹ Jᵀ, dense.
    minv_jt: Vec<f64>,
    /// J M̃⁻¹ Jᵀ.
    inv_diag: f64,
    target: f64,
    impulse: f64,
    kind: RowKind,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum RowKind {
    /// A normal or a joint limit; `body` is the body whose point it is (for contact
    /// reports), `usize::MAX` for a limit.
    Unilateral { body: usize },
    /// The first of two friction rows after the normal at `normal`.
    FrictionX { normal: usize, mu: f64 },
    /// The second.
    FrictionY,
}

/// The articulated robot and its state.
#[derive(Debug, Clone)]
pub struct ArticulatedWorld {
    bodies: Vec<Body>,
    drives: Vec<JointDrive>,
    params: WorldParams,
    root_lin: Vec<DVec3>,
    root_ang: Vec<DVec3>,
    /// Root DoF count.
    nr: usize,
    /// Total DoF count (root + joints).
    n: usize,
    /// Columns of ν each body's velocity depends on, ascending.
    cols: Vec<Vec<usize>>,
    /// The body whose joint each joint coordinate is.
    dof_body: Vec<usize>,
    // State.
    root_pos: DVec3,
    root_rot: DQuat,
    /// Joint angles (rad).
    q: Vec<f64>,
    /// Generalized velocities: root DoF (world axes; linear is the torso origin's), then joint rates.
    nu: Vec<f64>,
    // Kinematics of the current state (valid after `kinematics`).
    pos: Vec<DVec3>,
    rot: Vec<DQuat>,
    com: Vec<DVec3>,
    /// Each body's Jacobian columns (linear velocity of its centre of mass, angular velocity), parallel to `cols`.
    jac: Vec<Vec<(DVec3, DVec3)>>,
    /// Joint anchor and world axis of each body's joint.
    anchor: Vec<DVec3>,
    axis: Vec<DVec3>,
    // Scratch.
    mass: Vec<f64>,
    rows: Vec<Row>,
    /// Normal impulse carried by each body's ground contacts in the last step (N·s).
    contact_impulse: Vec<f64>,
    external: Vec<(usize, DVec3)>,
}

fn world_inertia(rot: DQuat, diag: DVec3) -> DMat3 {
    let r = DMat3::from_quat(rot);
    r * DMat3::from_diagonal(diag) * r.transpose()
}

impl ArticulatedWorld {
    /// A tree of `bodies` (parents before children, body 0 the root) with `drives` for
    /// its joint coordinates, the root at `root_pos`, `root_rot`, joints at `q`, at rest.
    pub fn new(bodies: Vec<Body>, drives: Vec<JointDrive>, root: RootJoint, params: WorldParams, root_pos: DVec3, root_rot: DQuat, q: Vec<f64>) -> Result<Self, String> {
        if bodies.first().is_none_or(|b| b.parent.is_some()) {
            return Err("body 0 must be the root".into());
        }
        for (i, b) in bodies.iter().enumerate().skip(1) {
            match b.parent {
                Some(p) if p < i => {}
                _ => return Err(format!("body {i}'s parent must come before it")),
            }
            if let Some(d) = b.dof {
                if d >= drives.len() {
                    return Err(format!("body {i}: DoF {d} has no drive"));
                }
            }
        }
        if q.len() != drives.len() {
            return Err(format!("{} joint angles for {} drives", q.len(), drives.len()));
        }
        let (root_lin, root_ang) = root.axes();
        let nr = root_lin.len() + root_ang.len();
        let n = nr + drives.len();
        let mut cols: Vec<Vec<usize>> = Vec::with_capacity(bodies.len());
        for b in &bodies {
            let mut c = match b.parent {
                None => (0..nr).collect(),
                Some(p) => cols[p].clone(),
            };
            if let Some(d) = b.dof {
                c.push(nr + d);
            }
            c.sort_unstable();
            cols.push(c);
        }
        let nb = bodies.len();
        let mut dof_body = vec![0; drives.len()];
        for (i, b) in bodies.iter().enumerate() {
            if let Some(d) = b.dof {
                dof_body[d] = i;
            }
        }
        let mut w = Self {
            dof_body,
            jac: cols.iter().map(|c| vec![(DVec3::ZERO, DVec3::ZERO); c.len()]).collect(),
            cols,
            drives,
            params,
            root_lin,
            root_ang,
            nr,
            n,
            root_pos,
            root_rot,
            q,
            nu: vec![0.0; n],
            pos: vec![DVec3::ZERO; nb],
            rot: vec![DQuat::IDENTITY; nb],
            com: vec![DVec3::ZERO; nb],
            anchor: vec![DVec3::ZERO; nb],
            axis: vec![DVec3::ZERO; nb],
            mass: vec![0.0; n * n],
            rows: Vec::new(),
            contact_impulse: vec![0.0; nb],
            external: Vec::new(),
            bodies,
        };
        w.kinematics();
        Ok(w)
    }

    /// Number of generalized velocities.
    pub fn ndofs(&self) -> usize {
        self.n
    }

    /// Joint angles (rad).
    pub fn joint_angles(&self) -> &[f64] {
        &self.q
    }

    /// Joint rates (rad/s).
    pub fn joint_rates(&self) -> &[f64] {
        &self.nu[self.nr..]
    }

    /// World pose of a body (origin, orientation).
    pub fn body_pose(&self, body: usize) -> (DVec3, DQuat) {
        (self.pos[body], self.rot[body])
    }

    /// Linear velocity of a body's centre of mass and its angular velocity (world).
    pub fn body_velocity(&self, body: usize) -> (DVec3, DVec3) {
        let mut v = DVec3::ZERO;
        let mut w = DVec3::ZERO;
        for (&c, &(jv, jw)) in self.cols[body].iter().zip(&self.jac[body]) {
            v += jv * self.nu[c];
            w += jw * self.nu[c];
        }
        (v, w)
    }

    /// World centre of mass of a body.
    pub fn body_com(&self, body: usize) -> DVec3 {
        self.com[body]
    }

    /// Normal impulse the body's ground contacts carried in the last step (N·s).
    pub fn contact_impulse(&self, body: usize) -> f64 {
        self.contact_impulse[body]
    }

    /// Applies a force (N) at a body's centre of mass during the next step only.
    pub fn apply_force(&mut self, body: usize, force: DVec3) {
        self.external.push((body, force));
    }

    /// Whether every coordinate and velocity is finite.
    pub fn is_finite(&self) -> bool {
        self.root_pos.is_finite() && self.root_rot.is_finite() && self.q.iter().chain(&self.nu).all(|x| x.is_finite())
    }

    /// Poses, centres of mass, joint axes and Jacobians of the current coordinates.
    fn kinematics(&mut self) {
        for i in 0..self.bodies.len() {
            let b = &self.bodies[i];
            let (p, r) = match b.parent {
                None => (self.root_pos, self.root_rot),
                Some(pa) => {
                    let (pp, pr) = (self.pos[pa], self.rot[pa]);
                    let jr = pr * b.origin.1;
                    let anchor = pp + pr * b.origin.0;
                    let angle = b.dof.map_or(0.0, |d| self.q[d]);
                    self.anchor[i] = anchor;
                    self.axis[i] = jr * b.axis;
                    (anchor, jr * DQuat::from_axis_angle(b.axis, angle))
                }
            };
            self.pos[i] = p;
            self.rot[i] = r;
            self.com[i] = p + r * b.com;
        }
        // Jacobian columns of each body's centre of mass.
        for i in 0..self.bodies.len() {
            let c = self.com[i];
            for (k, &col) in self.cols[i].iter().enumerate() {
                self.jac[i][k] = if col < self.root_lin.len() {
                    (self.root_lin[col], DVec3::ZERO)
                } else if col < self.nr {
                    let a = self.root_ang[col - self.root_lin.len()];
                    (a.cross(c - self.root_pos), a)
                } else {
                    let j = self.dof_body[col - self.nr];
                    let a = self.axis[j];
                    (a.cross(c - self.anchor[j]), a)
                };
            }
        }
    }

    /// Advances one step with servo `targets` (rad), one per joint coordinate (ignored
    /// where the stiffness is 0; a missing one holds the joint where it is).
    pub fn step(&mut self, targets: &[f64]) {
        let dt = self.params.dt;
        let n = self.n;
        let nb = self.bodies.len();

        // Velocities and bias accelerations down the tree.
        let mut w = vec![DVec3::ZERO; nb];
        let mut v = vec![DVec3::ZERO; nb];
        let mut alpha = vec![DVec3::ZERO; nb];
        let mut acc = vec![DVec3::ZERO; nb];
        for i in 0..nb {
            let (vi, wi) = self.body_velocity(i);
            v[i] = vi;
            w[i] = wi;
            match self.bodies[i].parent {
                None => {
                    let r = self.com[i] - self.root_pos;
                    acc[i] = wi.cross(wi.cross(r));
                }
                Some(p) => {
                    let o = self.anchor[i];
                    let rp = o - self.com[p];
                    let a_o = acc[p] + alpha[p].cross(rp) + w[p].cross(w[p].cross(rp));
                    let qd = self.bodies[i].dof.map_or(0.0, |d| self.nu[self.nr + d]);
                    alpha[i] = alpha[p] + w[p].cross(self.axis[i] * qd);
                    let rc = self.com[i] - o;
                    acc[i] = a_o + alpha[i].cross(rc) + wi.cross(wi.cross(rc));
                }
            }
        }

        // Mass matrix and generalized forces f = −h + external.
        let m = &mut self.mass;
        m.iter_mut().for_each(|x| *x = 0.0);
        let mut f = vec![0.0; n];
        for i in 0..nb {
            let b = &self.bodies[i];
            let inertia = world_inertia(self.rot[i], b.inertia);
            let lin = b.mass * (acc[i] - self.params.gravity)
                - self.external.iter().filter(|e| e.0 == i).fold(DVec3::ZERO, |s, e| s + e.1);
            let ang = inertia * alpha[i] + w[i].cross(inertia * w[i]);
            let cols = &self.cols[i];
            let jac = &self.jac[i];
            for (a, &ca) in cols.iter().enumerate() {
                let (va, wa) = jac[a];
                f[ca] -= va.dot(lin) + wa.dot(ang);
                let mva = va * b.mass;
                let iwa = inertia * wa;
                for (bb, &cb) in cols.iter().enumerate().take(a + 1) {
                    let (vb, wb) = jac[bb];
                    m[ca * n + cb] += mva.dot(vb) + iwa.dot(wb);
                }
            }
        }
        self.external.clear();

        // Joint drives: armature, implicit servo spring and back-EMF damping.
        for (d, dr) in self.drives.iter().enumerate() {
            let k = self.nr + d;
            let (q, qd) = (self.q[d], self.nu[k]);
            let mut diag = dr.armature + dr.damping * dt;
            let mut tau = -dr.damping * qd;
            if dr.stiffness > 0.0 {
                let target = targets.get(d).copied().unwrap_or(q);
                let drive = dr.stiffness * (target - q - dt * qd);
                if drive.abs() <= dr.torque_limit {
                    tau += dr.stiffness * (target - q) - dr.stiffness * dt * qd;
                    diag += dr.stiffness * dt * dt;
                } else {
                    tau += dr.torque_limit.copysign(drive);
                }
            }
            f[k] += tau;
            m[k * n + k] += diag;
        }
        // Mirror the lower triangle and factorise.
        for a in 0..n {
            for b in 0..a {
                m[b * n + a] = m[a * n + b];
            }
        }
        if !cholesky(m, n) {
            // Not positive definite: only non-finite inputs get here. Poison the state so
            // the caller reports a blow-up instead of stepping on.
            self.nu.iter_mut().for_each(|x| *x = f64::NAN);
            return;
        }
        cholesky_solve(m, n, &mut f);
        let mut nu: Vec<f64> = self.nu.iter().zip(&f).map(|(v, a)| v + dt * a).collect();

        self.build_rows(&v, &w, &nu);
        self.solve_rows(&mut nu);
        self.contact_impulse.iter_mut().for_each(|x| *x = 0.0);
        for r in &self.rows {
            if let RowKind::Unilateral { body } = r.kind {
                if body != usize::MAX {
                    self.contact_impulse[body] += r.impulse;
                }
            }
        }
        self.nu = nu;

        // Positions.
        for (k, a) in self.root_lin.iter().enumerate() {
            self.root_pos += *a * (self.nu[k] * dt);
        }
        let mut omega = DVec3::ZERO;
        for (k, a) in self.root_ang.iter().enumerate() {
            omega += *a * self.nu[self.root_lin.len() + k];
        }
        if omega != DVec3::ZERO {
            self.root_rot = (DQuat::from_scaled_axis(omega * dt) * self.root_rot).normalize();
        }
        for d in 0..self.q.len() {
            self.q[d] += dt * self.nu[self.nr + d];
        }
        self.kinematics();
    }

    /// Contact rows for points near the ground and limit rows for joints that would reach
    /// a limit within the step.
    fn build_rows(&mut self, v: &[DVec3], w: &[DVec3], nu_free: &[f64]) {
        let dt = self.params.dt;
        let n = self.n;
        self.rows.clear();
        for i in 0..self.bodies.len() {
            for pt in &self.bodies[i].points {
                let p = self.pos[i] + self.rot[i] * pt.local;
                let r = p - self.com[i];
                let vp = v[i] + w[i].cross(r);
                let gap = p.z - pt.radius;
                if gap > CONTACT_MARGIN + dt * (-vp.z).max(0.0) {
                    continue;
                }
                // The contact point is the sphere's lowest point.
                let pc = p - DVec3::Z * pt.radius;
                let rc = pc - self.com[i];
                let normal = self.rows.len();
                for (dir, kind) in [
                    (DVec3::Z, RowKind::Unilateral { body: i }),
                    (DVec3::X, RowKind::FrictionX { normal, mu: pt.friction }),
                    (DVec3::Y, RowKind::FrictionY),
                ] {
                    let cols: Vec<(usize, f64)> = self.cols[i]
                        .iter()
                        .zip(&self.jac[i])
                        .map(|(&c, &(jv, jw))| (c, (jv + jw.cross(rc)).dot(dir)))
                        .collect();
                    let target = if dir == DVec3::Z { normal_target(gap, vp.z, dt, self.params.restitution) } else { 0.0 };
                    self.rows.push(Row { cols, minv_jt: Vec::new(), inv_diag: 0.0, target, impulse: 0.0, kind });
                }
            }
        }
        for (d, dr) in self.drives.iter().enumerate() {
            let k = self.nr + d;
            let (q, qd) = (self.q[d], nu_free[k]);
            for (sign, gap) in [(1.0, q - dr.limits[0]), (-1.0, dr.limits[1] - q)] {
                let closing = -sign * qd;
                if gap > dt * closing.max(0.0) {
                    continue;
                }
                let target = normal_target(gap, sign * qd, dt, 0.0);
                self.rows.push(Row { cols: vec![(k, sign)], minv_jt: Vec::new(), inv_diag: 0.0, target, impulse: 0.0, kind: RowKind::Unilateral { body: usize::MAX } });
            }
        }
        for r in &mut self.rows {
            let mut x = vec![0.0; n];
            for &(c, j) in &r.cols {
                x[c] = j;
            }
            cholesky_solve(&self.mass, n, &mut x);
            let d: f64 = r.cols.iter().map(|&(c, j)| j * x[c]).sum();
            r.inv_diag = if d > 1e-12 { 1.0 / d } else { 0.0 };
            r.minv_jt = x;
        }
    }

    fn solve_rows(&mut self, nu: &mut [f64]) {
        let rows = &mut self.rows;
        for _ in 0..SWEEPS {
            let mut k = 0;
            while k < rows.len() {
                match rows[k].kind {
                    RowKind::Unilateral { .. } => {
                        let r = &mut rows[k];
                        let vel: f64 = r.cols.iter().map(|&(c, j)| j * nu[c]).sum();
                        let new = (r.impulse + (r.target - vel) * r.inv_diag).max(0.0);
                        let delta = new - r.impulse;
                        r.impulse = new;
                        axpy(delta, &r.minv_jt, nu);
                        k += 1;
                    }
                    RowKind::FrictionX { normal, mu } => {
                        let limit = mu * rows[normal].impulse;
                        let (rx, ry) = rows.split_at_mut(k + 1);
                        let (rx, ry) = (&mut rx[k], &mut ry[0]);
                        let vx: f64 = rx.cols.iter().map(|&(c, j)| j * nu[c]).sum();
                        let vy: f64 = ry.cols.iter().map(|&(c, j)| j * nu[c]).sum();
                        let mut ix = rx.impulse - vx * rx.inv_diag;
                        let mut iy = ry.impulse - vy * ry.inv_diag;
                        let norm = (ix * ix + iy * iy).sqrt();
                        if norm > limit {
                            let s = if norm > 0.0 { limit / norm } else { 0.0 };
                            ix *= s;
                            iy *= s;
                        }
                        axpy(ix - rx.impulse, &rx.minv_jt, nu);
                        axpy(iy - ry.impulse, &ry.minv_jt, nu);
                        rx.impulse = ix;
                        ry.impulse = iy;
                        k += 2;
                    }
                    RowKind::FrictionY => k += 1,
                }
            }
        }
    }
}

/// The least normal velocity allowed at a gap: close a positive gap exactly within the
/// step, push a penetration out gently, and bounce back a fast impact by `restitution`.
fn normal_target(gap: f64, normal_velocity: f64, dt: f64, restitution: f64) -> f64 {
    let t = if gap > 0.0 { -gap / dt } else { (BAUMGARTE * (-gap - SLOP).max(0.0) / dt).min(MAX_PUSH_OUT) };
    if restitution > 0.0 && normal_velocity < -0.1 {
        t.max(-restitution * normal_velocity)
    } else {
        t
    }
}

fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    if a != 0.0 {
        for (yi, xi) in y.iter_mut().zip(x) {
            *yi += a * xi;
        }
    }
}

/// In-place Cholesky factorisation of the symmetric n×n row-major `m` (lower factor
/// written over the lower triangle). False if not positive definite.
fn cholesky(m: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = m[j * n + j];
        for k in 0..j {
            d -= m[j * n + k] * m[j * n + k];
        }
        // NaN fails this test too, as it must.
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let d = d.sqrt();
        m[j * n + j] = d;
        for i in j + 1..n {
            let mut s = m[i * n + j];
            for k in 0..j {
                s -= m[i * n + k] * m[j * n + k];
            }
            m[i * n + j] = s / d;
        }
    }
    true
}

/// Solves `L Lᵀ x = b` in place with the factor from [`cholesky`].
fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pendulum(root: RootJoint) -> ArticulatedWorld {
        // A 1 kg point-ish bob 0.5 m below a revolute joint about y on a fixed root.
        let bodies = vec![
            Body { parent: None, origin: (DVec3::ZERO, DQuat::IDENTITY), dof: None, axis: DVec3::Y, mass: 1.0, com: DVec3::ZERO, inertia: DVec3::splat(0.01), points: vec![] },
            Body { parent: Some(0), origin: (DVec3::ZERO, DQuat::IDENTITY), dof: Some(0), axis: DVec3::Y, mass: 1.0, com: DVec3::new(0.0, 0.0, -0.5), inertia: DVec3::splat(1e-4), points: vec![] },
        ];
        let drives = vec![JointDrive { limits: [-10.0, 10.0], armature: 0.0, damping: 0.0, stiffness: 0.0, torque_limit: 0.0 }];
        let params = WorldParams { dt: 1e-4, gravity: DVec3::new(0.0, 0.0, -9.81), restitution: 0.0 };
        ArticulatedWorld::new(bodies, drives, root, params, DVec3::new(0.0, 0.0, 2.0), DQuat::IDENTITY, vec![0.3]).unwrap()
    }

    #[test]
    fn a_pendulum_swings_at_its_small_angle_period_and_keeps_its_energy() {
        let mut w = pendulum(RootJoint::Fixed);
        // Period of a compound pendulum: 2π √(I_pivot / (m g l)).
        let i_pivot: f64 = 1e-4 + 0.25;
        let period = std::f64::consts::TAU * (i_pivot / (9.81 * 0.5)).sqrt();
        let energy = |w: &ArticulatedWorld| {
            let q = w.joint_angles()[0];
            let qd = w.joint_rates()[0];
            0.5 * i_pivot * qd * qd + 9.81 * 0.5 * (1.0 - q.cos())
        };
        let e0 = energy(&w);
        let mut crossings = Vec::new();
        let mut last = w.joint_angles()[0];
        for k in 0..40_000 {
            w.step(&[0.0]);
            let q = w.joint_angles()[0];
            if last > 0.0 && q <= 0.0 {
                crossings.push(k as f64 * 1e-4);
            }
            last = q;
        }
        let measured = crossings[2] - crossings[1];
        // 0.3 rad amplitude lengthens the period by about 0.6 %.
        assert!((measured / period - 1.0).abs() < 0.01, "period {measured} against {period}");
        assert!((energy(&w) / e0 - 1.0).abs() < 0.01, "energy {} against {e0}", energy(&w));
    }

    #[test]
    fn a_free_floating_pendulum_keeps_its_momentum_to_first_order() {
        // No gravity, no ground: linear momentum is conserved, so the integrator's drift
        // must shrink in proportion to the step (a wrong bias term would not).
        let drift = |dt: f64| {
            let mut w = pendulum(RootJoint::Free);
            w.params.gravity = DVec3::ZERO;
            w.params.dt = dt;
            w.nu[0] = 0.1;
            w.nu[4] = -0.5;
            w.nu[6] = 2.0;
            let momentum = |w: &ArticulatedWorld| w.body_velocity(0).0 + w.body_velocity(1).0;
            let p0 = momentum(&w);
            for _ in 0..(1.0 / dt).round() as usize {
                w.step(&[0.0]);
            }
            (momentum(&w) - p0).length() / p0.length()
        };
        let (coarse, fine) = (drift(1e-3), drift(1e-4));
        assert!(fine < 1e-3 && fine < coarse / 5.0, "relative drift {coarse} at 1 ms, {fine} at 0.1 ms");
    }

    #[test]
    fn a_box_comes_to_rest_on_the_ground_without_sinking() {
        let corners: Vec<ContactPoint> = [-1.0, 1.0]
            .iter()
            .flat_map(|&x: &f64| [-1.0, 1.0].map(move |y| (x, y)))
            .flat_map(|(x, y)| [-1.0, 1.0].map(move |z| ContactPoint { local: DVec3::new(0.05 * x, 0.05 * y, 0.02 * z), radius: 0.0, friction: 1.0 }))
            .collect();
        let bodies = vec![Body { parent: None, origin: (DVec3::ZERO, DQuat::IDENTITY), dof: None, axis: DVec3::Z, mass: 0.5, com: DVec3::ZERO, inertia: DVec3::new(4e-4, 4e-4, 8e-4), points: corners }];
        let params = WorldParams { dt: 0.005, gravity: DVec3::new(0.0, 0.0, -9.81), restitution: 0.0 };
        let mut w = ArticulatedWorld::new(bodies, vec![], RootJoint::Free, params, DVec3::new(0.0, 0.0, 0.1), DQuat::from_rotation_x(0.2), vec![]).unwrap();
        w.nu[0] = 0.5;
        for _ in 0..600 {
            w.step(&[]);
        }
        let (p, r) = w.body_pose(0);
        let (v, om) = w.body_velocity(0);
        assert!((p.z - 0.02).abs() < 0.002, "rests at z = {}", p.z);
        assert!((r * DVec3::Z).z > 0.9999, "tilted {:?}", r);
        assert!(v.length() < 1e-3 && om.length() < 1e-2, "still moving: {v} {om}");
        // Friction stopped the slide.
        assert!(p.x < 0.2, "slid to {}", p.x);
        assert!(w.contact_impulse(0) > 0.0);
    }
}
