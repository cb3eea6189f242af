//! The tree world: bodies in reduced coordinates, their drives, their state, and one
//! time step.
//!
//! One step (semi-implicit Euler, velocity-level constraints):
//! 1. velocities and bias accelerations down the tree (`kinematics`);
//! 2. the joint-space mass matrix M by composite rigid bodies, and the generalized
//!    forces: gravity, Coriolis, centrifugal and external (`dynamics`);
//! 3. the servo as an implicit spring-damper: `k·dt² + d·dt` on M's diagonal, so the
//!    stiff servo is stable at any step; a joint whose drive would exceed the torque
//!    limit gets the limit as an explicit torque instead (`dynamics`);
//! 4. free velocities `ν* = ν + dt·M̃⁻¹(τ − h)` by an LᵀDL factorisation that keeps the
//!    tree's sparsity (`factor`);
//! 5. projected Gauss–Seidel over the contact and limit rows, each unilateral with a
//!    speculative margin (a gap closes exactly at the step that reaches it, so nothing
//!    overshoots) and Baumgarte push-out of any residual penetration; friction in a
//!    circular cone; solved in the factor's coordinates (`contact`);
//! 6. positions from the new velocities, and the kinematics of the new state.
//!
//! The stages are kept out of line (`#[inline(never)]`) so that a profile of a step names
//! them; seven calls a step cost nothing measurable.
//!
//! Everything is plain sequential f64 arithmetic: the same inputs give the same bits.
//! Every buffer a step needs is allocated when the world is built ([`Workspace`]), so a
//! step allocates nothing once its contact rows have been seen once.

use super::factor::TreeMatrix;
use super::workspace::Workspace;
use crate::error::ConfigError;
use crate::robot::engine::contact::TreeContact;
use rapier3d::glamx::{DQuat, DVec3};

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
    pub(super) fn axes(self) -> (Vec<DVec3>, Vec<DVec3>) {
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
    /// Contact rows: push-out, margin, sweeps.
    pub contact: TreeContact,
    /// Factor on the contacts' penetration push-out rate ([`SimConfig::contact_stiffness_scale`]).
    ///
    /// [`SimConfig::contact_stiffness_scale`]: crate::robot::SimConfig::contact_stiffness_scale
    pub contact_stiffness_scale: f64,
}


/// The articulated robot and its state.
#[derive(Debug, Clone)]
pub struct World {
    pub(super) bodies: Vec<Body>,
    pub(super) drives: Vec<JointDrive>,
    pub(super) params: WorldParams,
    pub(super) root_lin: Vec<DVec3>,
    pub(super) root_ang: Vec<DVec3>,
    /// Root DoF count.
    pub(super) nr: usize,
    /// Total DoF count (root + joints).
    pub(super) n: usize,
    /// Columns of ν each body's velocity depends on, ascending.
    pub(super) cols: Vec<Vec<usize>>,
    /// The body whose joint each joint coordinate is.
    pub(super) dof_body: Vec<usize>,
    /// The body each generalized velocity moves with its subtree: the root for the root's
    /// DoF, then `dof_body`.
    pub(super) dof_owner: Vec<usize>,
    // State.
    pub(super) root_pos: DVec3,
    pub(super) root_rot: DQuat,
    /// Joint angles (rad).
    pub(super) q: Vec<f64>,
    /// Generalized velocities: root DoF (world axes; linear is the torso origin's), then joint rates.
    pub(super) nu: Vec<f64>,
    // Kinematics of the current state (valid after `kinematics`).
    pub(super) pos: Vec<DVec3>,
    pub(super) rot: Vec<DQuat>,
    pub(super) com: Vec<DVec3>,
    /// Each generalized velocity's motion axis in world axes: (angular velocity, velocity
    /// of the body-fixed point at the root origin) per unit rate.
    pub(super) motion: Vec<(DVec3, DVec3)>,
    /// Joint anchor and world axis of each body's joint.
    pub(super) anchor: Vec<DVec3>,
    pub(super) axis: Vec<DVec3>,
    /// Radius round each body's origin that holds all its contact points with their
    /// spheres (`-inf` for a body with none): the contact rows' cull.
    pub(super) reach: Vec<f64>,
    /// Index of each body's first contact point among all the world's points.
    pub(super) point_base: Vec<usize>,
    /// The impulse (friction x, y, normal z; N·s) each point carried in the last step,
    /// zero where it did not touch: the next step's warm start.
    pub(super) warm: Vec<DVec3>,
    /// The same for each joint limit (2 × DoF, + 1 for the upper).
    pub(super) warm_limit: Vec<f64>,
    /// The same for each body's friction patch (force x, y, twist z).
    pub(super) warm_patch: Vec<DVec3>,
    /// Normal impulse carried by each body's ground contacts in the last step (N·s).
    pub(super) contact_impulse: Vec<f64>,
    /// Forces (N) at bodies' centres of mass for the next step.
    pub(super) external: Vec<(usize, DVec3)>,
    /// Scratch of one step.
    ws: Workspace,
}

impl World {
    /// A tree of `bodies` (parents before children, body 0 the root) with `drives` for
    /// its joint coordinates, the root at `root_pos`, `root_rot`, joints at `q`, at rest.
    pub fn new(bodies: Vec<Body>, drives: Vec<JointDrive>, root: RootJoint, params: WorldParams, root_pos: DVec3, root_rot: DQuat, q: Vec<f64>) -> Result<Self, ConfigError> {
        if bodies.first().is_none_or(|b| b.parent.is_some()) {
            return Err(ConfigError::new("model", "body 0 must be the root"));
        }
        for (i, b) in bodies.iter().enumerate().skip(1) {
            match b.parent {
                Some(p) if p < i => {}
                _ => return Err(ConfigError::new("model", format!("body {i}'s parent must come before it"))),
            }
            if let Some(d) = b.dof {
                if d >= drives.len() {
                    return Err(ConfigError::new("model", format!("body {i}: DoF {d} has no drive")));
                }
            }
        }
        if q.len() != drives.len() {
            return Err(ConfigError::new("model", format!("{} joint angles for {} drives", q.len(), drives.len())));
        }
        let (root_lin, root_ang) = root.axes();
        let nr = root_lin.len() + root_ang.len();
        let n = nr + drives.len();
        // A body's columns are its deepest DoF's path then that DoF, root first: DoF
        // numbers must grow down the tree, which is what the factor's packing needs.
        let mut cols: Vec<Vec<usize>> = Vec::with_capacity(bodies.len());
        let mut dof_parent: Vec<Option<usize>> = (0..nr).map(|k| k.checked_sub(1)).collect();
        dof_parent.resize(n, None);
        for (i, b) in bodies.iter().enumerate() {
            let mut c: Vec<usize> = match b.parent {
                None => (0..nr).collect(),
                Some(p) => cols[p].clone(),
            };
            if let Some(d) = b.dof {
                if c.last().is_some_and(|&last| last >= nr + d) {
                    return Err(ConfigError::new("model", format!("body {i}: DoF {d} must come after its ancestors' DoF")));
                }
                dof_parent[nr + d] = c.last().copied();
                c.push(nr + d);
            }
            cols.push(c);
        }
        let mass = TreeMatrix::new(&dof_parent)?;
        let nb = bodies.len();
        let mut dof_body = vec![usize::MAX; drives.len()];
        for (i, b) in bodies.iter().enumerate() {
            if let Some(d) = b.dof {
                if dof_body[d] != usize::MAX {
                    return Err(ConfigError::new("model", format!("DoF {d} belongs to two bodies")));
                }
                dof_body[d] = i;
            }
        }
        if let Some(d) = dof_body.iter().position(|&b| b == usize::MAX) {
            return Err(ConfigError::new("model", format!("DoF {d} has no body")));
        }
        let dof_owner: Vec<usize> = std::iter::repeat_n(0, nr).chain(dof_body.iter().copied()).collect();
        // The root's motion axes do not change: linear ones move the root origin, angular
        // ones turn about it.
        let motion: Vec<(DVec3, DVec3)> = root_lin.iter().map(|&a| (DVec3::ZERO, a)).chain(root_ang.iter().map(|&a| (a, DVec3::ZERO))).chain(std::iter::repeat_n((DVec3::ZERO, DVec3::ZERO), drives.len())).collect();
        let (max_contacts, max_limits) = (bodies.iter().map(|b| b.points.len()).sum::<usize>(), 2 * drives.len());
        let mut w = Self {
            dof_body,
            dof_owner,
            motion,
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
            ws: Workspace::new(nb, mass, max_contacts, max_limits),
            point_base: bodies.iter().scan(0, |next, b| { let first = *next; *next += b.points.len(); Some(first) }).collect(),
            warm: vec![DVec3::ZERO; max_contacts],
            warm_limit: vec![0.0; max_limits],
            warm_patch: vec![DVec3::ZERO; nb],
            reach: bodies.iter().map(|b| b.points.iter().map(|p| p.local.length() + p.radius).fold(f64::NEG_INFINITY, f64::max)).collect(),
            contact_impulse: vec![0.0; nb],
            // Room for the pushes of a step, so that the first one does not allocate.
            external: Vec::with_capacity(4),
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
        let r = self.com[body] - self.root_pos;
        let mut v = DVec3::ZERO;
        let mut w = DVec3::ZERO;
        for &c in &self.cols[body] {
            let (om, vc) = self.motion[c];
            v += (vc + om.cross(r)) * self.nu[c];
            w += om * self.nu[c];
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

    /// Sets the root's velocity, world axes: its origin's linear velocity and its angular
    /// velocity, each on the root DoF it has (a sagittal root keeps x, z and the pitch
    /// rate; a fixed root none). Joint rates are untouched. A start state, for a scenario
    /// that begins in motion.
    pub fn set_root_velocity(&mut self, linear: DVec3, angular: DVec3) {
        let lin = self.root_lin.len();
        for (k, axis) in self.root_lin.iter().enumerate() {
            self.nu[k] = axis.dot(linear);
        }
        for (k, axis) in self.root_ang.iter().enumerate() {
            self.nu[lin + k] = axis.dot(angular);
        }
    }

    /// Whether every coordinate and velocity is finite.
    pub fn is_finite(&self) -> bool {
        self.root_pos.is_finite() && self.root_rot.is_finite() && self.q.iter().chain(&self.nu).all(|x| x.is_finite())
    }

    /// Advances one step with servo `targets` (rad), one per joint coordinate (ignored
    /// where the stiffness is 0; a missing one holds the joint where it is).
    pub fn step(&mut self, targets: &[f64]) {
        // Taken out so that the stages can borrow the world and the scratch apart.
        let mut ws = std::mem::take(&mut self.ws);
        self.bias_accelerations(&mut ws);
        self.assemble(&mut ws, targets);
        if self.free_velocities(&mut ws) {
            self.build_rows(&mut ws);
            self.solve_rows(&mut ws);
            self.contact_impulse.iter_mut().for_each(|x| *x = 0.0);
            self.warm.iter_mut().for_each(|x| *x = DVec3::ZERO);
            self.warm_limit.iter_mut().for_each(|x| *x = 0.0);
            self.warm_patch.iter_mut().for_each(|x| *x = DVec3::ZERO);
            for c in ws.contacts.as_slice() {
                self.contact_impulse[c.body] += c.impulse.z;
                self.warm[c.point] = c.impulse;
            }
            for p in ws.patches.as_slice() {
                self.warm_patch[p.point] = p.impulse;
            }
            for r in ws.limits.as_slice() {
                self.warm_limit[r.slot] = r.impulse;
            }
            std::mem::swap(&mut self.nu, &mut ws.nu);
            self.integrate_positions();
            self.kinematics();
        } else {
            // Not positive definite: only non-finite inputs get here. Poison the state so
            // the caller reports a blow-up instead of stepping on.
            self.nu.iter_mut().for_each(|x| *x = f64::NAN);
        }
        self.ws = ws;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rapier3d::glamx::DMat3;

    fn pendulum(root: RootJoint) -> World {
        // A 1 kg point-ish bob 0.5 m below a revolute joint about y on a fixed root.
        let bodies = vec![
            Body { parent: None, origin: (DVec3::ZERO, DQuat::IDENTITY), dof: None, axis: DVec3::Y, mass: 1.0, com: DVec3::ZERO, inertia: DVec3::splat(0.01), points: vec![] },
            Body { parent: Some(0), origin: (DVec3::ZERO, DQuat::IDENTITY), dof: Some(0), axis: DVec3::Y, mass: 1.0, com: DVec3::new(0.0, 0.0, -0.5), inertia: DVec3::splat(1e-4), points: vec![] },
        ];
        let drives = vec![JointDrive { limits: [-10.0, 10.0], armature: 0.0, damping: 0.0, stiffness: 0.0, torque_limit: 0.0 }];
        let params = WorldParams { dt: 1e-4, gravity: DVec3::new(0.0, 0.0, -9.81), restitution: 0.0, contact: TreeContact::default(), contact_stiffness_scale: 1.0 };
        World::new(bodies, drives, root, params, DVec3::new(0.0, 0.0, 2.0), DQuat::IDENTITY, vec![0.3]).unwrap()
    }

    #[test]
    fn a_pendulum_swings_at_its_small_angle_period_and_keeps_its_energy() {
        let mut w = pendulum(RootJoint::Fixed);
        // Period of a compound pendulum: 2π √(I_pivot / (m g l)).
        let i_pivot: f64 = 1e-4 + 0.25;
        let period = std::f64::consts::TAU * (i_pivot / (9.81 * 0.5)).sqrt();
        let energy = |w: &World| {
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
            let momentum = |w: &World| w.body_velocity(0).0 + w.body_velocity(1).0;
            let p0 = momentum(&w);
            for _ in 0..(1.0 / dt).round() as usize {
                w.step(&[0.0]);
            }
            (momentum(&w) - p0).length() / p0.length()
        };
        let (coarse, fine) = (drift(1e-3), drift(1e-4));
        assert!(fine < 1e-3 && fine < coarse / 5.0, "relative drift {coarse} at 1 ms, {fine} at 0.1 ms");
    }

    /// A free-floating branched tree: a chain of three off the root, a branch of two, and
    /// a welded body, with offset centres of mass, full inertias and tilted joint frames.
    fn branched() -> World {
        let body = |parent: usize, dof: Option<usize>, at: [f64; 3], axis: DVec3, mass: f64| Body {
            parent: Some(parent),
            origin: (DVec3::from_array(at), DQuat::from_rotation_z(0.3 * mass)),
            dof,
            axis: axis.normalize(),
            mass,
            com: DVec3::new(0.01, -0.02, -0.04) * mass,
            inertia: DVec3::new(2e-4, 3e-4, 1e-4) * mass,
            points: vec![],
        };
        let bodies = vec![
            Body { parent: None, origin: (DVec3::ZERO, DQuat::IDENTITY), dof: None, axis: DVec3::X, mass: 1.2, com: DVec3::new(0.02, 0.0, 0.03), inertia: DVec3::new(3e-3, 2e-3, 4e-3), points: vec![] },
            body(0, Some(0), [0.05, 0.04, -0.05], DVec3::new(0.0, 1.0, 0.2), 0.3),
            body(1, Some(1), [0.0, 0.0, -0.08], DVec3::X, 0.25),
            body(2, Some(2), [0.01, 0.0, -0.07], DVec3::new(0.3, 1.0, 0.0), 0.2),
            body(0, Some(3), [-0.05, 0.04, 0.05], DVec3::Z, 0.15),
            body(4, None, [0.0, 0.06, 0.0], DVec3::X, 0.1),
            body(5, Some(4), [0.0, 0.03, 0.0], DVec3::Y, 0.12),
        ];
        let drive = JointDrive { limits: [-10.0, 10.0], armature: 0.0, damping: 0.0, stiffness: 0.0, torque_limit: 0.0 };
        let params = WorldParams { dt: 1e-3, gravity: DVec3::new(0.0, 0.0, -9.81), restitution: 0.0, contact: TreeContact::default(), contact_stiffness_scale: 1.0 };
        let q = vec![0.4, -0.7, 1.1, 0.25, -0.5];
        let mut w = World::new(bodies, vec![drive; 5], RootJoint::Free, params, DVec3::new(0.3, -0.2, 1.0), DQuat::from_euler(rapier3d::glamx::EulerRot::XYZ, 0.2, -0.3, 0.5), q).unwrap();
        w.nu = vec![0.3, -0.1, 0.2, 1.5, -0.8, 0.6, 2.0, -1.0, 0.7, -2.5, 1.2];
        w
    }

    #[test]
    fn the_composite_body_mass_matrix_gives_the_bodies_kinetic_energy() {
        // νᵀ M ν from the packed matrix against Σ m|v|² + ωᵀIω of the velocities the
        // recursion down the tree gives: a wrong entry anywhere shows for some ν.
        let mut w = branched();
        let mut ws = std::mem::take(&mut w.ws);
        for trial in 0..5 {
            for (k, x) in w.nu.iter_mut().enumerate() {
                *x = ((k * 7 + trial * 3) as f64).sin() * 2.0;
            }
            w.bias_accelerations(&mut ws);
            w.assemble(&mut ws, &[]);
            let mut quad = 0.0;
            for k in 0..w.n {
                let (path, lower, diag) = ws.mass.row_with_path_mut(k);
                quad += *diag * w.nu[k] * w.nu[k];
                for (&j, &m) in path.iter().zip(lower.iter()) {
                    quad += 2.0 * m * w.nu[k] * w.nu[j];
                }
            }
            let mut twice_energy = 0.0;
            for (i, b) in w.bodies.iter().enumerate() {
                let r = DMat3::from_quat(w.rot[i]);
                let inertia = r * DMat3::from_diagonal(b.inertia) * r.transpose();
                twice_energy += b.mass * ws.v[i].length_squared() + ws.w[i].dot(inertia * ws.w[i]);
            }
            assert!((quad / twice_energy - 1.0).abs() < 1e-12, "trial {trial}: νᵀMν {quad} against 2T {twice_energy}");
        }
    }

    #[test]
    fn the_generalized_gravity_force_is_the_potential_energy_s_slope() {
        let mut w = branched();
        w.nu.iter_mut().for_each(|x| *x = 0.0);
        let mut ws = std::mem::take(&mut w.ws);
        w.bias_accelerations(&mut ws);
        w.assemble(&mut ws, &[]);
        let potential = |w: &World| -> f64 { w.bodies.iter().zip(&w.com).map(|(b, c)| -b.mass * w.params.gravity.dot(*c)).sum() };
        for d in 0..w.q.len() {
            let h = 1e-6;
            let mut up = w.clone();
            up.q[d] += h;
            up.kinematics();
            let mut down = w.clone();
            down.q[d] -= h;
            down.kinematics();
            let slope = (potential(&up) - potential(&down)) / (2.0 * h);
            let force = ws.f[w.nr + d];
            assert!((force + slope).abs() < 1e-7, "joint {d}: generalized force {force}, −dV/dq {}", -slope);
        }
        // The root's vertical DoF carries the whole weight.
        let weight: f64 = w.bodies.iter().map(|b| b.mass).sum::<f64>() * 9.81;
        assert!((ws.f[2] + weight).abs() < 1e-12);
    }

    #[test]
    fn a_dof_numbered_before_its_ancestor_s_is_refused() {
        let mut w = branched();
        w.bodies[2].dof = Some(0);
        w.bodies[1].dof = Some(1);
        let drives = w.drives.clone();
        let err = World::new(w.bodies, drives, RootJoint::Free, w.params, DVec3::ZERO, DQuat::IDENTITY, vec![0.0; 5]).unwrap_err();
        assert!(err.to_string().contains("must come after"), "{err}");
    }

    #[test]
    fn a_box_comes_to_rest_on_the_ground_without_sinking() {
        let corners: Vec<ContactPoint> = [-1.0, 1.0]
            .iter()
            .flat_map(|&x: &f64| [-1.0, 1.0].map(move |y| (x, y)))
            .flat_map(|(x, y)| [-1.0, 1.0].map(move |z| ContactPoint { local: DVec3::new(0.05 * x, 0.05 * y, 0.02 * z), radius: 0.0, friction: 1.0 }))
            .collect();
        let bodies = vec![Body { parent: None, origin: (DVec3::ZERO, DQuat::IDENTITY), dof: None, axis: DVec3::Z, mass: 0.5, com: DVec3::ZERO, inertia: DVec3::new(4e-4, 4e-4, 8e-4), points: corners }];
        let params = WorldParams { dt: 0.005, gravity: DVec3::new(0.0, 0.0, -9.81), restitution: 0.0, contact: TreeContact::default(), contact_stiffness_scale: 1.0 };
        let mut w = World::new(bodies, vec![], RootJoint::Free, params, DVec3::new(0.0, 0.0, 0.1), DQuat::from_rotation_x(0.2), vec![]).unwrap();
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
