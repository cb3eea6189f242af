//! Kinematics of the tree: poses and motion axes from the coordinates, velocities and bias
//! accelerations down the tree, and positions from velocities.

use super::workspace::Workspace;
use super::world::World;
use rapier3d::glamx::{DQuat, DVec3};

impl World {
    /// Poses, centres of mass, joint axes and every DoF's motion axis of the current
    /// coordinates.
    #[inline(never)]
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
        // A joint turns its subtree about its axis through its anchor: the body-fixed point
        // at the root origin then moves at axis × (root origin − anchor). The root's own
        // axes do not depend on the coordinates (set in `World::new`).
        for d in 0..self.q.len() {
            let b = self.dof_body[d];
            let a = self.axis[b];
            self.motion[self.nr + d] = (a, a.cross(self.root_pos - self.anchor[b]));
        }
    }

    /// Each body's velocity and the accelerations ν would give it if ν̇ were zero (the
    /// centripetal and Coriolis parts), parents before children.
    #[inline(never)]
    pub(super) fn bias_accelerations(&self, ws: &mut Workspace) {
        let (w, v, alpha, acc) = (&mut ws.w, &mut ws.v, &mut ws.alpha, &mut ws.acc);
        let nl = self.root_lin.len();
        for i in 0..self.bodies.len() {
            match self.bodies[i].parent {
                None => {
                    let mut wi = DVec3::ZERO;
                    for (k, a) in self.root_ang.iter().enumerate() {
                        wi += *a * self.nu[nl + k];
                    }
                    let mut vo = DVec3::ZERO;
                    for (k, a) in self.root_lin.iter().enumerate() {
                        vo += *a * self.nu[k];
                    }
                    let r = self.com[i] - self.root_pos;
                    w[i] = wi;
                    v[i] = vo + wi.cross(r);
                    alpha[i] = DVec3::ZERO;
                    acc[i] = wi.cross(wi.cross(r));
                }
                Some(p) => {
                    let o = self.anchor[i];
                    let rp = o - self.com[p];
                    let qd = self.bodies[i].dof.map_or(0.0, |d| self.nu[self.nr + d]);
                    let wi = w[p] + self.axis[i] * qd;
                    let rc = self.com[i] - o;
                    w[i] = wi;
                    v[i] = v[p] + w[p].cross(rp) + wi.cross(rc);
                    let a_o = acc[p] + alpha[p].cross(rp) + w[p].cross(w[p].cross(rp));
                    alpha[i] = alpha[p] + w[p].cross(self.axis[i] * qd);
                    acc[i] = a_o + alpha[i].cross(rc) + wi.cross(wi.cross(rc));
                }
            }
        }
    }

    /// Moves the root and the joints by one step of the current velocities.
    #[inline(never)]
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
