//! The simulated Bioloid in cpggym's own tree engine ([`super::articulated`]): the same
//! model, start pose, servo, supports and rods as the rapier world, built as one
//! reduced-coordinate tree on flat ground.

use super::articulated::{ArticulatedWorld, Body, ContactPoint, JointDrive, RootJoint, WorldParams};
use super::model::RobotModel;
use super::servo::ServoCommand;
use super::sim::{set_goals, start_state, SimConfig};
use super::support::Support;
use super::{Robot, RobotError, TorsoState};
use rapier3d::glamx::{DQuat, DVec3};
use rapier3d::math::{Pose, Rotation, Vector};
use std::sync::Arc;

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
pub(crate) struct TreeSim {
    model: Arc<RobotModel>,
    cfg: SimConfig,
    world: ArticulatedWorld,
    /// Tree body of each model link.
    body_of_link: Vec<usize>,
    /// DoF of each model joint; `None` when welded.
    dof_of_joint: Vec<Option<usize>>,
    /// Start angle of every model joint (what a welded joint keeps).
    start: Vec<f32>,
    /// Driven joints (model indices), in the controller's order.
    actuated: Vec<usize>,
    /// Servoed joints the controller does not drive, held at neutral.
    held: Vec<usize>,
    goals: Vec<f32>,
    hold_goals: Vec<f32>,
    command: ServoCommand,
    hold_command: ServoCommand,
    /// Servo target per DoF, handed to the engine.
    targets: Vec<f64>,
    feet: [usize; 2],
    time: f64,
    start_height: f32,
    pending_push: Vector,
}

impl TreeSim {
    /// Builds the tree: the robot in `cfg.start_pose` with its soles on the ground.
    pub fn new(model: Arc<RobotModel>, cfg: SimConfig, controlled: &[usize], neutral: &[f32]) -> Result<Self, RobotError> {
        let (start, start_height) = start_state(&model, &cfg, controlled, neutral)?;
        let is_controlled = |k: usize| controlled.contains(&k);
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
            return Err(RobotError::Config("the model's links are not one tree from link 0".into()));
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
                    let welded = !is_controlled(ji) && cfg.weld_uncontrolled;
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
        let params = WorldParams { dt: cfg.dt as f64, gravity: DVec3::new(0.0, 0.0, -9.81), restitution: cfg.restitution as f64 };
        let world = ArticulatedWorld::new(bodies, drives, root, params, DVec3::new(0.0, 0.0, start_height as f64), DQuat::IDENTITY, q0.clone()).map_err(RobotError::Config)?;

        let foot = |name: &str| model.link_index(name).map(|li| body_of_link[li]).ok_or_else(|| RobotError::Config(format!("model has no link {name}")));
        let feet = [foot("r_foot")?, foot("l_foot")?];
        let actuated: Vec<usize> = controlled.to_vec();
        let held: Vec<usize> = (0..model.joints.len()).filter(|&k| !is_controlled(k) && !cfg.weld_uncontrolled).collect();
        let goals: Vec<f32> = actuated.iter().map(|&k| start[k]).collect();
        let hold_goals: Vec<f32> = held.iter().map(|&k| start[k]).collect();
        Ok(Self {
            command: ServoCommand::new(&goals),
            hold_command: ServoCommand::new(&hold_goals),
            goals,
            hold_goals,
            actuated,
            held,
            targets: q0,
            dof_of_joint,
            body_of_link,
            start,
            feet,
            world,
            cfg,
            model,
            time: 0.0,
            start_height,
            pending_push: Vector::ZERO,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// Pushes the torso with an impulse (N·s), delivered as a force over the next step.
    pub fn push(&mut self, impulse: Vector) {
        self.pending_push += impulse;
    }

    /// Angles of every model joint (rad), welded ones at their fixed angle.
    pub fn all_joint_angles(&self) -> Vec<f32> {
        let q = self.world.joint_angles();
        self.dof_of_joint.iter().zip(&self.start).map(|(d, &s)| d.map_or(s, |d| q[d] as f32)).collect()
    }

    /// World pose of a link.
    pub fn link_pose(&self, link: usize) -> Option<Pose> {
        let b = *self.body_of_link.get(link)?;
        let (p, r) = self.world.body_pose(b);
        Some(Pose::from_parts(p.as_vec3(), quat(r)))
    }

    fn joint(&self, k: usize) -> (f32, f32) {
        match self.dof_of_joint[k] {
            Some(d) => (self.world.joint_angles()[d] as f32, self.world.joint_rates()[d] as f32),
            None => (self.start[k], 0.0),
        }
    }
}

impl Robot for TreeSim {
    fn num_joints(&self) -> usize {
        self.actuated.len()
    }

    fn set_targets(&mut self, targets: &[f32]) -> Result<(), RobotError> {
        set_goals(&self.model, &self.actuated, &mut self.goals, targets)
    }

    fn step(&mut self) -> Result<(), RobotError> {
        let dt = self.cfg.dt;
        let servo = self.cfg.servo;
        self.command.advance(&self.goals, &servo, dt);
        self.hold_command.advance(&self.hold_goals, &servo, dt);
        for (&k, &c) in self.actuated.iter().zip(&self.command.current).chain(self.held.iter().zip(&self.hold_command.current)) {
            if let Some(d) = self.dof_of_joint[k] {
                self.targets[d] = c as f64;
            }
        }
        let push = std::mem::replace(&mut self.pending_push, Vector::ZERO);
        if push != Vector::ZERO {
            self.world.apply_force(0, dvec(push) / dt as f64);
        }
        self.world.step(&self.targets);
        self.time += dt as f64;
        if !self.world.is_finite() {
            return Err(RobotError::PhysicsBlowUp { time: self.time });
        }
        Ok(())
    }

    fn dt(&self) -> f64 {
        self.cfg.dt as f64
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn joint_state(&self, q: &mut [f32], qd: &mut [f32]) {
        for (i, &k) in self.actuated.iter().enumerate() {
            (q[i], qd[i]) = self.joint(k);
        }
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

    fn torques(&self, out: &mut [f32]) {
        for (i, &k) in self.actuated.iter().enumerate() {
            let (q, qd) = self.joint(k);
            out[i] = self.cfg.servo.torque(self.command.current[i] - q, qd);
        }
    }

    fn commanded(&self, out: &mut [f32]) {
        out.copy_from_slice(&self.goals);
    }

    fn start_height(&self) -> f32 {
        self.start_height
    }
}
