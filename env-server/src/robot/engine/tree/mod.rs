//! The tree backend: cpggym's own articulated-body engine, the robot as one kinematic
//! tree in reduced coordinates standing on a flat ground.
//!
//! Why our own: rapier's multibody builds its mass matrix densely, every link's
//! Jacobian over all 24 DoF, and that alone was half of every step (docs/benchmarks.md).
//! Here a link moves with only its ancestors' joints and the root,
//! and everything the Bioloid needs is all there is: revolute joints with armature and
//! an implicit AX-12A servo, joint limits, and point contacts of boxes and rod tips
//! against the plane z = 0 with Coulomb friction.
//!
//! The engine itself is split by concept: [`world`] (the tree, its state and one step),
//! `kinematics` (poses, motion axes and velocities down the tree), `dynamics` (mass
//! matrix by composite rigid bodies, bias forces, the servo drives), `factor` (the mass
//! matrix packed with the tree's sparsity, and its LᵀDL factorisation), `contact` (contact
//! and limit rows, solved by projected Gauss–Seidel) and `workspace` (the buffers a step
//! shares, allocated once). This file builds the Bioloid in it.

mod contact;
mod dynamics;
mod factor;
mod kinematics;
pub mod world;
mod workspace;

pub use world::{Body, ContactPoint, JointDrive, RootJoint, World, WorldParams};

use super::{Backend, BlowUp, Setup};
use crate::robot::support::Support;
use crate::robot::{RobotError, TorsoState};
use rapier3d::glamx::{DQuat, DVec3};
use rapier3d::math::{Pose, Rotation, Vector};

fn dvec(v: Vector) -> DVec3 {
    v.as_dvec3()
}

fn dquat(r: Rotation) -> DQuat {
    DQuat::from_xyzw(r.x as f64, r.y as f64, r.z as f64, r.w as f64)
}

fn quat(r: DQuat) -> Rotation {
    Rotation::from_xyzw(r.x as f32, r.y as f32, r.z as f32, r.w as f32)
}

/// The robot in the tree engine.
pub struct TreeEngine {
    /// Physics step (s).
    dt: f32,
    world: World,
    /// Tree body of each model link.
    body_of_link: Vec<usize>,
    /// DoF of each model joint; `None` when welded.
    dof_of_joint: Vec<Option<usize>>,
    /// Start angle of every model joint (what a welded joint keeps).
    start: Vec<f32>,
    /// Driven joints (model indices), in the controller's order.
    driven: Vec<usize>,
    /// Servoed joints the controller does not drive, held at their start angle.
    held: Vec<usize>,
    /// Servo target per DoF, handed to the engine.
    targets: Vec<f64>,
    feet: [usize; 2],
}

impl TreeEngine {
    /// Builds the tree: the robot in its start pose with its soles on the ground.
    pub fn build(setup: &Setup<'_>) -> Result<Self, RobotError> {
        let (model, cfg, start, start_height) = (setup.model, setup.cfg, setup.start, setup.start_height);
        let servo = cfg.servo;

        // Parents before children: breadth first from the root link.
        let mut order = vec![0usize];
        let mut body_of_link = vec![usize::MAX; model.links.len()];
        body_of_link[0] = 0;
        let mut joint_of_link = vec![None; model.links.len()];
        let mut k = 0;
        while k < order.len() {
            let parent = order[k];
            for (ji, j) in model.joints.iter().enumerate() {
                if j.parent == parent && body_of_link[j.child] == usize::MAX {
                    body_of_link[j.child] = order.len();
                    joint_of_link[j.child] = Some(ji);
                    order.push(j.child);
                }
            }
            k += 1;
        }
        if order.len() != model.links.len() {
            return Err(RobotError::config("model", "the model's links are not one tree from link 0"));
        }

        let mut dof_of_joint = vec![None; model.joints.len()];
        let mut drives = Vec::new();
        let mut q0 = Vec::new();
        let mut bodies = Vec::with_capacity(order.len());
        for &li in &order {
            let link = &model.links[li];
            let points: Vec<ContactPoint> =
                link.boxes.iter().flat_map(|b| b.corners().map(|p| b.pose.transform_point(p))).map(|p| ContactPoint { local: dvec(p), radius: 0.0, friction: cfg.friction as f64 }).collect();
            let (parent, origin, dof, axis) = match joint_of_link[li] {
                None => (None, (DVec3::ZERO, DQuat::IDENTITY), None, DVec3::X),
                Some(ji) => {
                    let j = &model.joints[ji];
                    let welded = setup.is_welded(ji);
                    let axis = dvec(j.axis);
                    let mut rot = dquat(j.origin.rotation);
                    let dof = if welded {
                        rot *= DQuat::from_axis_angle(axis, start[ji] as f64);
                        None
                    } else {
                        dof_of_joint[ji] = Some(drives.len());
                        drives.push(JointDrive {
                            limits: [j.lower as f64, j.upper as f64],
                            armature: servo.armature as f64,
                            damping: servo.damping as f64,
                            stiffness: servo.stiffness as f64,
                            torque_limit: servo.torque_limit as f64,
                        });
                        q0.push(start[ji] as f64);
                        Some(drives.len() - 1)
                    };
                    (Some(body_of_link[j.parent]), (dvec(j.origin.translation), rot), dof, axis)
                }
            };
            bodies.push(Body { parent, origin, dof, axis, mass: link.mass as f64, com: dvec(link.com), inertia: dvec(link.inertia), points });
        }
        // Rods: massless spheres on the torso (a skid is its two end spheres: on flat
        // ground a capsule touches at an end or along its length, where both ends carry it).
        let rod_mu = cfg.rods.friction.min(cfg.friction) as f64;
        for tip in cfg.support.rod_tips(&cfg.rods, start_height) {
            for p in if tip.a == tip.b { vec![tip.a] } else { vec![tip.a, tip.b] } {
                bodies[0].points.push(ContactPoint { local: DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64), radius: cfg.rods.tip_radius as f64, friction: rod_mu });
            }
        }
        let root = match cfg.support {
            Support::None | Support::Rods4 | Support::Rods2 => RootJoint::Free,
            Support::Arm => RootJoint::Sagittal,
            Support::Fixed => RootJoint::Fixed,
        };
        let params = WorldParams { dt: cfg.dt as f64, gravity: DVec3::new(0.0, 0.0, -9.81), restitution: cfg.restitution as f64, contact: cfg.contact.tree, contact_stiffness_scale: cfg.contact_stiffness_scale as f64 };
        let (root_pos, root_rot) = match cfg.start_pitch {
            None => (DVec3::new(0.0, 0.0, start_height as f64), DQuat::IDENTITY),
            Some(_) => (dvec(setup.root.translation), dquat(setup.root.rotation)),
        };
        let world = World::new(bodies, drives, root, params, root_pos, root_rot, q0.clone()).map_err(RobotError::Config)?;

        let foot = |name: &str| model.link_index(name).map(|li| body_of_link[li]).ok_or_else(|| RobotError::config("model", format!("has no link {name}")));
        let feet = [foot("r_foot")?, foot("l_foot")?];
        Ok(Self {
            dt: cfg.dt,
            driven: setup.driven.to_vec(),
            held: setup.held.to_vec(),
            targets: q0,
            dof_of_joint,
            body_of_link,
            start: start.to_vec(),
            feet,
            world,
        })
    }

    /// Angle and rate of model joint `k` (a welded one at its start angle, at rest).
    fn joint(&self, k: usize) -> (f32, f32) {
        match self.dof_of_joint[k] {
            Some(d) => (self.world.joint_angles()[d] as f32, self.world.joint_rates()[d] as f32),
            None => (self.start[k], 0.0),
        }
    }
}

impl Backend for TreeEngine {
    fn step(&mut self, driven: &[f32], held: &[f32], push: Vector) -> Result<(), BlowUp> {
        for (&k, &c) in self.driven.iter().zip(driven).chain(self.held.iter().zip(held)) {
            if let Some(d) = self.dof_of_joint[k] {
                self.targets[d] = c as f64;
            }
        }
        if push != Vector::ZERO {
            self.world.apply_force(0, dvec(push) / self.dt as f64);
        }
        self.world.step(&self.targets);
        if self.world.is_finite() {
            Ok(())
        } else {
            Err(BlowUp)
        }
    }

    fn driven_joint(&self, i: usize) -> (f32, f32) {
        self.driven.get(i).map_or((f32::NAN, f32::NAN), |&k| self.joint(k))
    }

    fn all_joint_angles(&self) -> Vec<f32> {
        let q = self.world.joint_angles();
        self.dof_of_joint.iter().zip(&self.start).map(|(d, &s)| d.map_or(s, |d| q[d] as f32)).collect()
    }

    fn link_pose(&self, link: usize) -> Option<Pose> {
        let b = *self.body_of_link.get(link)?;
        let (p, r) = self.world.body_pose(b);
        Some(Pose::from_parts(p.as_vec3(), quat(r)))
    }

    fn torso(&self) -> TorsoState {
        let (p, r) = self.world.body_pose(0);
        let (v, w) = self.world.body_velocity(0);
        TorsoState { position: p.as_vec3(), rotation: quat(r), linvel: v.as_vec3(), angvel: w.as_vec3() }
    }

    /// A sole touches when its contacts carried load in the last step (rapier reports
    /// contacts within its prediction distance; on a loaded sole the two agree).
    fn foot_contacts(&self) -> [bool; 2] {
        self.feet.map(|b| self.world.contact_impulse(b) > 0.0)
    }
}
