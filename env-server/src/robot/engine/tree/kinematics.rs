//! Kinematics of the tree: poses and Jacobians from the coordinates, velocities and bias
//! accelerations down the tree, and positions from velocities.

use super::workspace::Workspace;
use super::world::World;
use rapier3d::glamx::{DQuat, DVec3};

impl World {
    /// Poses, centres of mass, joint axes and Jacobians of the current coordinates.
    pub(super) fn kinematics(&mut self) {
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

    /// Each body's velocity and the accelerations ν would give it if ν̇ were zero (the
    /// centripetal and Coriolis parts), parents before children.
    pub(super) fn bias_accelerations(&self, ws: &mut Workspace) {
        let (w, v, alpha, acc) = (&mut ws.w, &mut ws.v, &mut ws.alpha, &mut ws.acc);
        for i in 0..self.bodies.len() {
            let (vi, wi) = self.body_velocity(i);
            v[i] = vi;
            w[i] = wi;
            match self.bodies[i].parent {
                None => {
                    let r = self.com[i] - self.root_pos;
                    alpha[i] = DVec3::ZERO;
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
    }

    /// Moves the root and the joints by one step of the current velocities.
    pub(super) fn integrate_positions(&mut self) {
        let dt = self.params.dt;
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
    }
}
