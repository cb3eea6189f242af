//! Dynamics of the tree: the joint-space mass matrix by composite rigid bodies, the
//! generalized forces, the servo drives folded in implicitly, and the free velocities
//! they give.
//!
//! Everything is in world axes about one reference point, the root's origin: a
//! subtree's inertia about it is then a plain sum of its bodies' (mass, first moment,
//! rotational inertia), and M[k][j] = s_jᵀ I_k s_k for DoF j on DoF k's path, with I_k the
//! inertia of DoF k's subtree and s the DoFs' motion axes. That costs one 6-vector per DoF
//! and one dot product per ancestor, where projecting every body's Jacobian (the first
//! version) cost a product per pair of its columns.

use super::workspace::{Composite, Workspace};
use super::world::World;
use rapier3d::glamx::{DMat3, DQuat, DVec3};

/// R diag(d) Rᵀ as Σ_k d_k r_k r_kᵀ over R's columns: a third of two matrix products.
fn world_inertia(rot: DQuat, diag: DVec3) -> DMat3 {
    let r = DMat3::from_quat(rot);
    let (a, b, e) = (r.x_axis * diag.x, r.y_axis * diag.y, r.z_axis * diag.z);
    let col = |k: usize| a * r.x_axis[k] + b * r.y_axis[k] + e * r.z_axis[k];
    DMat3::from_cols(col(0), col(1), col(2))
}

/// `inertia` (about the centre of mass) moved to a point `c` away: + m (|c|² 1 − c cᵀ).
fn shifted(inertia: DMat3, mass: f64, c: DVec3) -> DMat3 {
    let (mcc, mc) = (mass * c.length_squared(), c * mass);
    DMat3::from_cols(inertia.x_axis + DVec3::X * mcc - mc * c.x, inertia.y_axis + DVec3::Y * mcc - mc * c.y, inertia.z_axis + DVec3::Z * mcc - mc * c.z)
}

impl World {
    /// The mass matrix with the drives on its diagonal and the generalized forces
    /// f = τ − h + external, into `ws.mass` and `ws.f`. Consumes the external forces.
    #[inline(never)]
    pub(super) fn assemble(&mut self, ws: &mut Workspace, targets: &[f64]) {
        let dt = self.params.dt;
        let r0 = self.root_pos;
        // Each body's inertia and bias wrench about the root origin, then summed up the
        // tree so that each body holds its subtree's.
        for i in 0..self.bodies.len() {
            let b = &self.bodies[i];
            let c = self.com[i] - r0;
            let inertia = world_inertia(self.rot[i], b.inertia);
            let lin = b.mass * (ws.acc[i] - self.params.gravity) - self.external.iter().filter(|e| e.0 == i).fold(DVec3::ZERO, |s, e| s + e.1);
            let ang = inertia * ws.alpha[i] + ws.w[i].cross(inertia * ws.w[i]);
            ws.composite[i] = Composite { mass: b.mass, moment: c * b.mass, inertia: shifted(inertia, b.mass, c), force: lin, torque: ang + c.cross(lin) };
        }
        self.external.clear();
        for i in (1..self.bodies.len()).rev() {
            if let Some(p) = self.bodies[i].parent {
                let ci = ws.composite[i];
                let cp = &mut ws.composite[p];
                cp.mass += ci.mass;
                cp.moment += ci.moment;
                cp.inertia += ci.inertia;
                cp.force += ci.force;
                cp.torque += ci.torque;
            }
        }
        let m = &mut ws.mass;
        for k in 0..self.n {
            let c = &ws.composite[self.dof_owner[k]];
            let (om, v) = self.motion[k];
            // The momentum of the subtree moving along s_k: angular about r0, and linear.
            let ang = c.inertia * om + c.moment.cross(v);
            let lin = v * c.mass + om.cross(c.moment);
            ws.f[k] = -(om.dot(c.torque) + v.dot(c.force));
            let (path, lower, diag) = m.row_with_path_mut(k);
            *diag = om.dot(ang) + v.dot(lin);
            for (x, &j) in lower.iter_mut().zip(path) {
                let (oj, vj) = self.motion[j];
                *x = oj.dot(ang) + vj.dot(lin);
            }
        }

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
            ws.f[k] += tau;
            *ws.mass.row_mut(k).1 += diag;
        }
    }

    /// Factorises M and takes the unconstrained step: `ws.nu = ν + dt·M⁻¹f`. False when M
    /// is not positive definite (non-finite state).
    #[inline(never)]
    pub(super) fn free_velocities(&self, ws: &mut Workspace) -> bool {
        if !ws.mass.factor() {
            return false;
        }
        ws.mass.solve(&mut ws.f);
        let dt = self.params.dt;
        for ((next, v), a) in ws.nu.iter_mut().zip(&self.nu).zip(&ws.f) {
            *next = v + dt * a;
        }
        true
    }
}
