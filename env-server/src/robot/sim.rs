//! The simulated Bioloid, built from a [`RobotModel`] in the configured engine
//! ([`SimConfig::engine`]): a rapier3d world here, or cpggym's own tree engine
//! (`sim_tree.rs`). [`SimRobot`] is either; the configuration, start state and goal
//! handling are shared.
//!
//! In rapier the robot is one reduced-coordinate multibody. A probe here found that multibody
//! joints stay upright and track their targets at any time step, where impulse joints
//! needed about 2 kHz substeps and still sagged; reduced coordinates also carry the
//! servo's armature exactly, which maximal coordinates cannot. The support arm is
//! part of the same multibody (an exact x–z–pitch joint to the world); rods are extra
//! colliders on the torso. Every reset rebuilds the world from scratch, so one seed and
//! one configuration always start from the same bits.

use super::model::{PoseName, RobotModel};
use super::servo::{ServoCommand, ServoParams};
use super::support::{RodParams, Support};
use super::sim_tree::TreeSim;
use super::{Robot, RobotError, TorsoState};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Physics and robot-set-up parameters of a simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Physics time step (s). Default 1/200: see docs/benchmarks.md for the measurement.
    pub dt: f32,
    /// Solver iterations per step. Default 1: see docs/benchmarks.md for the measurement.
    pub solver_iterations: usize,
    /// Ground–sole Coulomb friction coefficient. Default 1.0.
    pub friction: f32,
    /// Ground restitution. Default 0.
    pub restitution: f32,
    /// Whether robot links collide with each other. Default false.
    pub self_collision: bool,
    /// Servo model. Default the faithful AX-12A.
    pub servo: ServoParams,
    /// External support. Default none.
    pub support: Support,
    /// Rod geometry for the `rods4` and `rods2` supports.
    pub rods: RodParams,
    /// Joints the controller does not drive are welded at their neutral angle, adding no
    /// DoF (faster). When false they are servoed to it. Default true.
    pub weld_uncontrolled: bool,
    /// Pose the robot starts in, soles on the ground, at rest. Default `stand`.
    pub start_pose: PoseName,
    /// Physics engine. Default `rapier` (see docs/benchmarks.md).
    pub engine: Engine,
    /// How rapier simulates joints. Default `multibody` (see docs/benchmarks.md).
    pub joints: JointModel,
    /// Start angles per model joint, overriding `start_pose` for the driven joints. Not
    /// part of a config file: the environment sets it for reset noise.
    #[serde(skip)]
    pub start_angles: Option<Vec<f32>>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            dt: 1.0 / 200.0,
            solver_iterations: 1,
            friction: 1.0,
            restitution: 0.0,
            self_collision: false,
            servo: ServoParams::default(),
            support: Support::None,
            rods: RodParams::default(),
            weld_uncontrolled: true,
            start_pose: PoseName::Stand,
            engine: Engine::Rapier,
            joints: JointModel::Multibody,
            start_angles: None,
        }
    }
}

impl SimConfig {
    /// Checks ranges: a positive finite step, at least one iteration, sane coefficients.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.dt.is_finite() && self.dt >= 1e-4 && self.dt <= 0.05) {
            return Err(format!("sim.dt must be in [0.0001, 0.05] s, got {}", self.dt));
        }
        if self.solver_iterations == 0 || self.solver_iterations > 100 {
            return Err(format!("sim.solver_iterations must be 1..=100, got {}", self.solver_iterations));
        }
        if !(self.friction.is_finite() && self.friction >= 0.0) {
            return Err(format!("sim.friction must be finite and >= 0, got {}", self.friction));
        }
        if !(self.restitution.is_finite() && (0.0..=1.0).contains(&self.restitution)) {
            return Err(format!("sim.restitution must be in [0, 1], got {}", self.restitution));
        }
        if self.engine == Engine::Tree && self.self_collision {
            return Err("sim.self_collision: the tree engine has no self-collision (use sim.engine = \"rapier\")".into());
        }
        if self.engine == Engine::Tree && self.joints != JointModel::Multibody {
            return Err("sim.joints: impulse joints are rapier's; the tree engine is reduced-coordinate only".into());
        }
        self.servo.validate().map_err(|e| format!("sim.servo: {e}"))
    }
}

/// Which physics engine simulates the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Engine {
    /// rapier3d: a multibody (or impulse joints) in a general rigid-body world.
    #[default]
    Rapier,
    /// cpggym's own reduced-coordinate tree on flat ground ([`super::articulated`]):
    /// the same robot, servo and supports, with sparse dynamics. No self-collision.
    Tree,
}

/// Joint formulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum JointModel {
    /// One reduced-coordinate multibody: exact joints, per-DoF armature.
    #[default]
    Multibody,
    /// Impulse (maximal-coordinate) joints between free bodies. No armature (rapier has
    /// none for them); the back-EMF damping goes into the motor. For comparison.
    Impulse,
}

const GROUND: Group = Group::GROUP_1;
const ROBOT: Group = Group::GROUP_2;
const RODS: Group = Group::GROUP_3;
/// Gap left under the lowest sole at the start, so the first contact is a gentle one.
const START_GAP: f32 = 0.0005;

/// Which joint each actuated DoF is and where to find it in the multibody.
#[derive(Debug, Clone)]
struct Actuator {
    joint: usize,
    handle: JointRef,
}

/// A joint in either formulation.
#[derive(Debug, Clone, Copy)]
enum JointRef {
    Multibody(MultibodyJointHandle),
    Impulse(ImpulseJointHandle),
}

/// The robot in a rapier3d world.
struct RapierSim {
    model: Arc<RobotModel>,
    cfg: SimConfig,
    world: PhysicsWorld,
    links: Vec<RigidBodyHandle>,
    torso: RigidBodyHandle,
    feet: [ColliderHandle; 2],
    ground: ColliderHandle,
    /// Actuated joints, in the order of `controlled` given at construction.
    actuators: Vec<Actuator>,
    /// Model joint index of each actuator, for goal setting on the control path.
    actuated: Vec<usize>,
    /// Servoed joints that the controller does not drive (held at neutral), if not welded.
    holders: Vec<(Actuator, f32)>,
    goals: Vec<f32>,
    /// Goals of the held joints: fixed, so computed once.
    hold_goals: Vec<f32>,
    command: ServoCommand,
    hold_command: ServoCommand,
    time: f64,
    start_height: f32,
    pending_push: Vector,
}

fn align_x_to(axis: Vector) -> Rotation {
    Rotation::from_rotation_arc(Vector::X, axis)
}

/// Takes new goals for the driven `joints`, clamped to their limits. A non-finite target
/// keeps the previous goal rather than poisoning the solver.
pub(crate) fn set_goals(model: &RobotModel, joints: &[usize], goals: &mut [f32], targets: &[f32]) -> Result<(), RobotError> {
    if targets.len() != joints.len() {
        return Err(RobotError::Config(format!("{} targets for {} joints", targets.len(), joints.len())));
    }
    for ((g, &t), &k) in goals.iter_mut().zip(targets).zip(joints) {
        if t.is_finite() {
            *g = model.joints[k].clamp(t);
        }
    }
    Ok(())
}

/// Start angles of every model joint (the start pose for driven joints, neutral for held
/// ones) and the torso height that puts the lowest sole corner just above the ground.
pub(crate) fn start_state(model: &RobotModel, cfg: &SimConfig, controlled: &[usize], neutral: &[f32]) -> Result<(Vec<f32>, f32), RobotError> {
    cfg.validate().map_err(RobotError::Config)?;
    if neutral.len() != model.joints.len() {
        return Err(RobotError::Config(format!("neutral pose has {} angles, the model {} joints", neutral.len(), model.joints.len())));
    }
    if let Some(&bad) = controlled.iter().find(|&&k| k >= model.joints.len()) {
        return Err(RobotError::Config(format!("controlled joint index {bad} out of range")));
    }
    let is_controlled = |k: usize| controlled.contains(&k);
    // Start angles: the start pose for driven joints, neutral for held ones.
    let start: Vec<f32> = model
        .joints
        .iter()
        .enumerate()
        .map(|(k, j)| {
            let driven = cfg.start_angles.as_ref().and_then(|a| a.get(k).copied()).unwrap_or_else(|| j.pose(cfg.start_pose));
            j.clamp(if is_controlled(k) { driven } else { neutral[k] })
        })
        .collect();

    // Place the robot so that its lowest sole corner is just above z = 0.
    let poses0 = model.forward_kinematics(Pose::identity(), &start);
    let mut min_z = f32::INFINITY;
    for (li, link) in model.links.iter().enumerate() {
        for b in &link.boxes {
            let pose = poses0[li] * b.pose;
            for p in b.corners() {
                min_z = min_z.min(pose.transform_point(p).z);
            }
        }
    }
    let start_height = -min_z + START_GAP;
    Ok((start, start_height))
}

impl RapierSim {
    /// Builds the world: the robot in `cfg.start_pose` with its soles on the ground.
    ///
    /// `controlled` lists the joint indices the controller drives; every other joint holds
    /// its `neutral` angle. `neutral` has one angle per model joint.
    pub fn new(model: Arc<RobotModel>, cfg: SimConfig, controlled: &[usize], neutral: &[f32]) -> Result<Self, RobotError> {
        let is_controlled = |k: usize| controlled.contains(&k);
        let (start, start_height) = start_state(&model, &cfg, controlled, neutral)?;
        let root = Pose::from_translation(Vector::new(0.0, 0.0, start_height));
        let poses = model.forward_kinematics(root, &start);

        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = cfg.dt;
        world.integration_parameters.num_solver_iterations = cfg.solver_iterations;

        // Ground: a large thin box whose top face is z = 0.
        let ground_body = world.insert_body(RigidBodyBuilder::fixed());
        let ground = world.insert_collider(
            ColliderBuilder::cuboid(50.0, 50.0, 0.05)
                .translation(Vector::new(0.0, 0.0, -0.05))
                .friction(cfg.friction)
                .restitution(cfg.restitution)
                .collision_groups(InteractionGroups::new(GROUND, ROBOT | RODS, InteractionTestMode::And)),
            Some(ground_body),
        );

        let robot_filter = if cfg.self_collision { GROUND | ROBOT } else { GROUND };
        let torso_fixed = cfg.support == Support::Fixed;
        let mut links = Vec::with_capacity(model.links.len());
        for (li, link) in model.links.iter().enumerate() {
            let builder = if li == 0 && torso_fixed { RigidBodyBuilder::fixed() } else { RigidBodyBuilder::dynamic() };
            let body = builder
                .pose(poses[li])
                .can_sleep(false)
                .additional_mass_properties(MassProperties::new(link.com, link.mass, link.inertia));
            let h = world.insert_body(body);
            for b in &link.boxes {
                let [hx, hy, hz] = b.size.map(|s| s / 2.0);
                world.insert_collider(
                    ColliderBuilder::cuboid(hx, hy, hz)
                        .position(b.pose)
                        .density(0.0)
                        .friction(cfg.friction)
                        .restitution(cfg.restitution)
                        .collision_groups(InteractionGroups::new(ROBOT, robot_filter, InteractionTestMode::And)),
                    Some(h),
                );
            }
            links.push(h);
        }
        let torso = links[0];

        // Rods: massless capsules on the torso that only meet the ground.
        for tip in cfg.support.rod_tips(&cfg.rods, start_height) {
            let (a, b) = (Vector::from(tip.a), Vector::from(tip.b));
            // A zero-length capsule is degenerate for the contact generator: use a ball.
            let shape = if a == b {
                ColliderBuilder::ball(cfg.rods.tip_radius).translation(a)
            } else {
                ColliderBuilder::capsule_from_endpoints(a, b, cfg.rods.tip_radius)
            };
            world.insert_collider(
                shape
                    .density(0.0)
                    .friction(cfg.rods.friction)
                    .friction_combine_rule(CoefficientCombineRule::Min)
                    .collision_groups(InteractionGroups::new(RODS, GROUND, InteractionTestMode::And)),
                Some(torso),
            );
        }

        // The support arm: a world anchor with an exact x, z, pitch joint to the torso.
        if cfg.support == Support::Arm {
            let anchor = world.insert_body(RigidBodyBuilder::fixed());
            let arm = GenericJointBuilder::new(JointAxesMask::LIN_Y | JointAxesMask::ANG_X | JointAxesMask::ANG_Z)
                .local_frame1(root)
                .local_frame2(Pose::identity())
                .contacts_enabled(false)
                .build();
            match cfg.joints {
                JointModel::Multibody => {
                    world.insert_multibody_joint(anchor, torso, arm).ok_or_else(|| RobotError::Config("could not attach the support arm".into()))?;
                }
                JointModel::Impulse => {
                    world.insert_impulse_joint(anchor, torso, arm);
                }
            }
        }

        let servo = cfg.servo;
        let mut actuators = Vec::new();
        let mut holders = Vec::new();
        let mut handles = vec![None; model.joints.len()];
        // Insert parent before child: the model guarantees a tree; iterate until all placed.
        let mut placed = vec![false; model.links.len()];
        placed[0] = true;
        while placed.iter().any(|p| !p) {
            for (k, j) in model.joints.iter().enumerate() {
                if !placed[j.parent] || placed[j.child] {
                    continue;
                }
                placed[j.child] = true;
                let align = align_x_to(j.axis);
                let weld = !is_controlled(k) && cfg.weld_uncontrolled;
                // Impulse joints have no multibody damping: the back-EMF goes in the motor.
                let motor_damping = if cfg.joints == JointModel::Impulse { servo.damping } else { 0.0 };
                let data = if weld {
                    GenericJointBuilder::new(JointAxesMask::LOCKED_FIXED_AXES)
                        .local_frame1(j.origin * Pose::from_rotation(Rotation::from_axis_angle(j.axis, start[k])))
                        .local_frame2(Pose::identity())
                        .contacts_enabled(false)
                        .build()
                } else {
                    GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                        .local_frame1(j.origin * Pose::from_rotation(align))
                        .local_frame2(Pose::from_rotation(align))
                        .limits(JointAxis::AngX, [j.lower, j.upper])
                        .motor_model(JointAxis::AngX, MotorModel::ForceBased)
                        .motor_position(JointAxis::AngX, start[k], servo.stiffness, motor_damping)
                        .motor_max_force(JointAxis::AngX, servo.torque_limit)
                        .contacts_enabled(false)
                        .build()
                };
                handles[k] = Some(match cfg.joints {
                    JointModel::Multibody => JointRef::Multibody(
                        world
                            .insert_multibody_joint(links[j.parent], links[j.child], data)
                            .ok_or_else(|| RobotError::Config(format!("could not insert joint {}", j.name)))?,
                    ),
                    JointModel::Impulse => JointRef::Impulse(world.insert_impulse_joint(links[j.parent], links[j.child], data)),
                });
            }
        }
        for &k in controlled {
            let handle = handles[k].ok_or_else(|| RobotError::Config("missing joint handle".into()))?;
            actuators.push(Actuator { joint: k, handle });
        }
        for k in 0..model.joints.len() {
            if !is_controlled(k) && !cfg.weld_uncontrolled {
                let handle = handles[k].ok_or_else(|| RobotError::Config("missing joint handle".into()))?;
                holders.push((Actuator { joint: k, handle }, start[k]));
            }
        }

        let mut sim = Self {
            feet: [ColliderHandle::invalid(); 2],
            ground,
            goals: actuators.iter().map(|a| start[a.joint]).collect(),
            command: ServoCommand::new(&actuators.iter().map(|a| start[a.joint]).collect::<Vec<_>>()),
            hold_command: ServoCommand::new(&holders.iter().map(|h| h.1).collect::<Vec<_>>()),
            hold_goals: holders.iter().map(|h| h.1).collect(),
            actuated: actuators.iter().map(|a| a.joint).collect(),
            actuators,
            holders,
            links,
            torso,
            world,
            cfg,
            model,
            time: 0.0,
            start_height,
            pending_push: Vector::ZERO,
        };
        sim.set_initial_coordinates(&start, &handles)?;
        sim.set_armature(&handles);
        sim.feet = [sim.foot_collider("r_foot")?, sim.foot_collider("l_foot")?];
        Ok(sim)
    }

    fn foot_collider(&self, name: &str) -> Result<ColliderHandle, RobotError> {
        let li = self.model.link_index(name).ok_or_else(|| RobotError::Config(format!("model has no link {name}")))?;
        let body = &self.world.bodies[self.links[li]];
        body.colliders().first().copied().ok_or_else(|| RobotError::Config(format!("link {name} has no collider")))
    }

    /// Writes the start angles into the multibody's generalized coordinates, so its own
    /// forward kinematics agrees with where the bodies were placed.
    fn set_initial_coordinates(&mut self, start: &[f32], handles: &[Option<JointRef>]) -> Result<(), RobotError> {
        let mut disp: Vec<(MultibodyJointHandle, f32)> = Vec::new();
        for (k, h) in handles.iter().enumerate() {
            if let Some(JointRef::Multibody(h)) = h {
                let (mb, link_id) = self.world.multibody_joints.get(*h).ok_or_else(|| RobotError::Config("stale joint handle".into()))?;
                if let Some(link) = mb.link(link_id) {
                    if link.joint().ndofs() == 1 {
                        disp.push((*h, start[k]));
                    }
                }
            }
        }
        for (h, q) in disp {
            if let Some((mb, link_id)) = self.world.multibody_joints.get_mut(h) {
                if let Some(link) = mb.link_mut(link_id) {
                    link.joint.apply_displacement(&[q]);
                }
            }
        }
        let bodies = &mut self.world.bodies;
        let mbs: Vec<MultibodyIndex> = self
            .links
            .iter()
            .filter_map(|&b| self.world.multibody_joints.rigid_body_link(b).map(|l| l.multibody))
            .collect();
        let mut done = Vec::new();
        for mi in mbs {
            if done.contains(&mi) {
                continue;
            }
            done.push(mi);
            if let Some(mb) = self.world.multibody_joints.get_multibody_mut(mi) {
                mb.forward_kinematics(bodies, true);
                mb.update_rigid_bodies(bodies, true);
            }
        }
        Ok(())
    }

    /// Armature and back-EMF damping per revolute DoF. The damping is rapier's implicit
    /// joint damping, outside the motor's torque clamp, as back-EMF is outside the
    /// amplifier's saturation: the unloaded joint tops out at torque_limit / damping.
    fn set_armature(&mut self, handles: &[Option<JointRef>]) {
        let arm = self.cfg.servo.armature;
        let damping = self.cfg.servo.damping;
        for h in handles.iter().flatten().filter_map(|h| match h {
            JointRef::Multibody(h) => Some(h),
            JointRef::Impulse(_) => None,
        }) {
            if let Some((mb, link_id)) = self.world.multibody_joints.get_mut(*h) {
                let (assembly, ndofs) = match mb.link(link_id) {
                    Some(l) => (l.assembly_id(), l.joint().ndofs()),
                    None => continue,
                };
                if ndofs == 1 {
                    mb.armature_mut()[assembly] = arm;
                    mb.damping_mut()[assembly] = damping;
                }
            }
        }
    }

    /// The rapier world, for inspection (read-only: the robot owns its state).
    pub fn world(&self) -> &PhysicsWorld {
        &self.world
    }

    /// The configuration in use.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// Torso origin height at the start (m).
    pub fn start_height(&self) -> f32 {
        self.start_height
    }

    /// Pushes the torso with an impulse (N·s) at its centre of mass, delivered as a force
    /// over the next step (body impulses do not reach a multibody's reduced coordinates).
    /// Not validated: a non-finite push is how tests provoke a physics blow-up.
    pub fn push(&mut self, impulse: Vector) {
        self.pending_push += impulse;
    }

    /// Rapier's own joint angle and rate of a multibody joint.
    fn joint_coord(&self, h: JointRef) -> (f32, f32) {
        match h {
            JointRef::Multibody(h) => match self.world.multibody_joints.get(h) {
                Some((mb, id)) => match mb.link(id) {
                    Some(link) => (link.joint().coords()[3], mb.joint_velocity(link)[0]),
                    None => (f32::NAN, f32::NAN),
                },
                None => (f32::NAN, f32::NAN),
            },
            JointRef::Impulse(h) => {
                let Some(j) = self.world.impulse_joints.get(h) else { return (f32::NAN, f32::NAN) };
                let (b1, b2) = (&self.world.bodies[j.body1()], &self.world.bodies[j.body2()]);
                let f1 = *b1.position() * j.data.local_frame1;
                let f2 = *b2.position() * j.data.local_frame2;
                // The relative rotation is about the frames' shared x axis.
                let rel = f1.rotation.inverse() * f2.rotation;
                let angle = 2.0 * rel.x.atan2(rel.w);
                let angle = (angle + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI;
                let axis = f1.rotation * Vector::X;
                (angle, (b2.angvel() - b1.angvel()).dot(axis))
            }
        }
    }

    /// Estimated servo torques (N·m) of the actuated joints, by the servo law on the
    /// current command and state: what the implicit motor applies, within its solver
    /// tolerance.
    pub fn torques(&self, out: &mut [f32]) {
        for (i, a) in self.actuators.iter().enumerate() {
            let (q, qd) = self.joint_coord(a.handle);
            out[i] = self.cfg.servo.torque(self.command.current[i] - q, qd);
        }
    }

    /// Angles of every model joint (rad), welded ones at their fixed angle.
    pub fn all_joint_angles(&self) -> Vec<f32> {
        let mut q = vec![f32::NAN; self.model.joints.len()];
        for a in self.actuators.iter().chain(self.holders.iter().map(|h| &h.0)) {
            q[a.joint] = self.joint_coord(a.handle).0;
        }
        q
    }

    /// World pose of a link.
    pub fn link_pose(&self, link: usize) -> Option<Pose> {
        self.links.get(link).and_then(|h| self.world.bodies.get(*h)).map(|b| *b.position())
    }

    /// Whether every body's pose and velocity is finite.
    fn is_finite(&self) -> bool {
        self.world.bodies.iter().all(|(_, b)| b.position().is_finite() && b.linvel().is_finite() && b.angvel().is_finite())
    }

    fn drive(&mut self, dt: f32) {
        let servo = self.cfg.servo;
        self.command.advance(&self.goals, &servo, dt);
        self.hold_command.advance(&self.hold_goals, &servo, dt);
        let targets = self
            .actuators
            .iter()
            .zip(&self.command.current)
            .chain(self.holders.iter().map(|h| &h.0).zip(&self.hold_command.current));
        let joints = &self.model.joints;
        for (a, &target) in targets {
            match a.handle {
                JointRef::Multibody(h) => {
                    if let Some((mb, id)) = self.world.multibody_joints.get_mut(h) {
                        if let Some(link) = mb.link_mut(id) {
                            link.joint.data.set_motor_position(JointAxis::AngX, target, servo.stiffness, 0.0);
                            // rapier builds a limit constraint for every limited axis
                            // every step, each a solve against the multibody's mass
                            // matrix, though it acts only once the joint is past a limit
                            // (and a position motor's clamp to the limits is void inside
                            // them). So the limit is switched on exactly when the
                            // coordinate rapier will test is outside: same physics, bit
                            // for bit, without 18 empty solves a step.
                            let j = &joints[a.joint];
                            let q = link.joint.coords()[3];
                            if q < j.lower || q > j.upper {
                                link.joint.data.set_limits(JointAxis::AngX, [j.lower, j.upper]);
                            } else {
                                link.joint.data.limit_axes.remove(JointAxis::AngX.into());
                            }
                        }
                    }
                }
                JointRef::Impulse(h) => {
                    if let Some(j) = self.world.impulse_joints.get_mut(h, false) {
                        j.data.set_motor_position(JointAxis::AngX, target, servo.stiffness, servo.damping);
                    }
                }
            }
        }
    }
}

impl Robot for RapierSim {
    fn num_joints(&self) -> usize {
        self.actuators.len()
    }

    fn set_targets(&mut self, targets: &[f32]) -> Result<(), RobotError> {
        set_goals(&self.model, &self.actuated, &mut self.goals, targets)
    }

    fn step(&mut self) -> Result<(), RobotError> {
        let dt = self.cfg.dt;
        self.drive(dt);
        let push = std::mem::replace(&mut self.pending_push, Vector::ZERO);
        if push != Vector::ZERO {
            if let Some(b) = self.world.bodies.get_mut(self.torso) {
                b.add_force(push / dt, true);
            }
        }
        // rapier asserts on non-finite state deep inside its solvers. Such a panic is a
        // physics blow-up of this world only: report it, and the env rebuilds on reset.
        let world = &mut self.world;
        let stepped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| world.step()));
        if push != Vector::ZERO {
            if let Some(b) = self.world.bodies.get_mut(self.torso) {
                b.reset_forces(true);
            }
        }
        self.time += dt as f64;
        if stepped.is_err() {
            return Err(RobotError::PhysicsBlowUp { time: self.time });
        }
        if !self.is_finite() {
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
        for (i, a) in self.actuators.iter().enumerate() {
            let (p, v) = self.joint_coord(a.handle);
            q[i] = p;
            qd[i] = v;
        }
    }

    fn torso(&self) -> TorsoState {
        let b = &self.world.bodies[self.torso];
        TorsoState { position: b.translation(), rotation: *b.rotation(), linvel: b.linvel(), angvel: b.angvel() }
    }

    fn foot_contacts(&self) -> [bool; 2] {
        self.feet.map(|f| self.world.narrow_phase.contact_pair(f, self.ground).is_some_and(|p| p.has_any_active_contact()))
    }

    fn torques(&self, out: &mut [f32]) {
        RapierSim::torques(self, out)
    }

    fn start_height(&self) -> f32 {
        RapierSim::start_height(self)
    }

    fn commanded(&self, out: &mut [f32]) {
        out.copy_from_slice(&self.goals);
    }
}

/// The simulated robot, in the configured engine.
pub struct SimRobot {
    engine: SimEngine,
}

enum SimEngine {
    Rapier(Box<RapierSim>),
    Tree(Box<TreeSim>),
}

/// Dispatches a call to the engine in use.
macro_rules! with_engine {
    ($self:expr, $s:ident => $body:expr) => {
        match &$self.engine {
            SimEngine::Rapier($s) => $body,
            SimEngine::Tree($s) => $body,
        }
    };
    (mut $self:expr, $s:ident => $body:expr) => {
        match &mut $self.engine {
            SimEngine::Rapier($s) => $body,
            SimEngine::Tree($s) => $body,
        }
    };
}

impl SimRobot {
    /// Builds the world: the robot in `cfg.start_pose` with its soles on the ground.
    ///
    /// `controlled` lists the joint indices the controller drives; every other joint holds
    /// its `neutral` angle. `neutral` has one angle per model joint.
    pub fn new(model: Arc<RobotModel>, cfg: SimConfig, controlled: &[usize], neutral: &[f32]) -> Result<Self, RobotError> {
        let engine = match cfg.engine {
            Engine::Rapier => SimEngine::Rapier(Box::new(RapierSim::new(model, cfg, controlled, neutral)?)),
            Engine::Tree => SimEngine::Tree(Box::new(TreeSim::new(model, cfg, controlled, neutral)?)),
        };
        Ok(Self { engine })
    }

    /// The rapier world, for inspection, when rapier is the engine.
    pub fn world(&self) -> Option<&PhysicsWorld> {
        match &self.engine {
            SimEngine::Rapier(s) => Some(s.world()),
            SimEngine::Tree(_) => None,
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &SimConfig {
        with_engine!(self, s => s.config())
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        with_engine!(self, s => s.model())
    }

    /// Torso origin height at the start (m).
    pub fn start_height(&self) -> f32 {
        with_engine!(self, s => Robot::start_height(s.as_ref()))
    }

    /// Pushes the torso with an impulse (N·s) at its centre of mass, delivered as a force
    /// over the next step. Not validated: a non-finite push is how tests provoke a
    /// physics blow-up.
    pub fn push(&mut self, impulse: Vector) {
        with_engine!(mut self, s => s.push(impulse))
    }

    /// Angles of every model joint (rad), welded ones at their fixed angle.
    pub fn all_joint_angles(&self) -> Vec<f32> {
        with_engine!(self, s => s.all_joint_angles())
    }

    /// World pose of a link.
    pub fn link_pose(&self, link: usize) -> Option<Pose> {
        with_engine!(self, s => s.link_pose(link))
    }
}

impl Robot for SimRobot {
    fn num_joints(&self) -> usize {
        with_engine!(self, s => s.num_joints())
    }
    fn set_targets(&mut self, targets: &[f32]) -> Result<(), RobotError> {
        with_engine!(mut self, s => s.set_targets(targets))
    }
    fn step(&mut self) -> Result<(), RobotError> {
        with_engine!(mut self, s => s.step())
    }
    fn dt(&self) -> f64 {
        with_engine!(self, s => s.dt())
    }
    fn time(&self) -> f64 {
        with_engine!(self, s => s.time())
    }
    fn joint_state(&self, q: &mut [f32], qd: &mut [f32]) {
        with_engine!(self, s => s.joint_state(q, qd))
    }
    fn torso(&self) -> TorsoState {
        with_engine!(self, s => s.torso())
    }
    fn foot_contacts(&self) -> [bool; 2] {
        with_engine!(self, s => s.foot_contacts())
    }
    fn torques(&self, out: &mut [f32]) {
        with_engine!(self, s => Robot::torques(s.as_ref(), out))
    }
    fn commanded(&self, out: &mut [f32]) {
        with_engine!(self, s => s.commanded(out))
    }
    fn start_height(&self) -> f32 {
        with_engine!(self, s => Robot::start_height(s.as_ref()))
    }
    fn as_sim(&self) -> Option<&SimRobot> {
        Some(self)
    }
    fn as_sim_mut(&mut self) -> Option<&mut SimRobot> {
        Some(self)
    }
}
