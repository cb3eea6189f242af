//! Dynamics of the tree: the joint-space mass matrix, the generalized forces, the servo
//! drives folded in implicitly, and the free velocities they give.
//!
//! M is assembled from each body's Jacobian, which has only the columns of the root and
//! the body's ancestors' joints: that sparsity is why this engine is fast.

use super::workspace::Workspace;
use super::world::World;
use rapier3d::glamx::{DMat3, DQuat, DVec3};

fn world_inertia(rot: DQuat, diag: DVec3) -> DMat3 {
    let r = DMat3::from_quat(rot);
    r * DMat3::from_diagonal(diag) * r.transpose()
}

impl World {
    /// The mass matrix with the drives on its diagonal (lower triangle mirrored), and the
    /// generalized forces f = τ − h + external, into `ws.mass` and `ws.f`. Consumes the
    /// external forces.
    pub(super) fn assemble(&mut self, ws: &mut Workspace, targets: &[f64]) {
        let dt = self.params.dt;
        let n = self.n;
        let (m, f) = (&mut ws.mass, &mut ws.f);
        m.iter_mut().for_each(|x| *x = 0.0);
        f.iter_mut().for_each(|x| *x = 0.0);
        for i in 0..self.bodies.len() {
            let b = &self.bodies[i];
            let inertia = world_inertia(self.rot[i], b.inertia);
            let lin = b.mass * (ws.acc[i] - self.params.gravity)
                - self.external.iter().filter(|e| e.0 == i).fold(DVec3::ZERO, |s, e| s + e.1);
            let ang = inertia * ws.alpha[i] + ws.w[i].cross(inertia * ws.w[i]);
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
        for a in 0..n {
            for b in 0..a {
                m[b * n + a] = m[a * n + b];
            }
        }
    }

    /// Factorises M and takes the unconstrained step: `ws.nu = ν + dt·M⁻¹f`. False when M
    /// is not positive definite (non-finite state).
    pub(super) fn free_velocities(&self, ws: &mut Workspace) -> bool {
        let n = self.n;
        if !cholesky(&mut ws.mass, n) {
            return false;
        }
        cholesky_solve(&ws.mass, n, &mut ws.f);
        let dt = self.params.dt;
        for ((next, v), a) in ws.nu.iter_mut().zip(&self.nu).zip(&ws.f) {
            *next = v + dt * a;
        }
        true
    }
}

/// In-place Cholesky factorisation of the symmetric n×n row-major `m` (lower factor
/// written over the lower triangle). False if not positive definite.
pub(super) fn cholesky(m: &mut [f64], n: usize) -> bool {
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
pub(super) fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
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
