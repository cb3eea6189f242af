//! The rapier3d backend: the robot as one reduced-coordinate multibody in a general
//! rigid-body world.
//!
//! A probe here found that multibody joints stay upright and track their targets at any
//! time step, where impulse joints needed about 2 kHz substeps and still sagged; reduced
//! coordinates also carry the servo's armature exactly, which maximal coordinates cannot.
//! The support arm is part of the same multibody (an exact x–z–pitch joint to the
//! world); rods are extra colliders on the torso.
//!
//! A welded joint is no joint at all here: the child's boxes and mass go into its
//! parent's rigid body, one compound body per group of welded links (fewer DoFs, fewer
//! solves).
//!
//! A free torso's body has its frame at its centre of mass, not at the torso's origin:
//! rapier turns a multibody's free root about its frame origin (see `build`).
//!
//! rapier gives every free angular DoF of a multibody joint a damping of 0.1 N·m·s/rad
//! unless told otherwise, the free joint of a dynamic root included. On bodies of this
//! size that is no small drag: it made the fidelity suite's box of two welded halves tip
//! in 1.86 s instead of 0.27 s and the robot fall late. Every DoF here is undamped but
//! the servos' back-EMF ([`clear_multibody_damping`]).

use super::contact::{FrictionCombine, FrictionModel as ContactFriction};
use super::{Backend, BlowUp, JointModel, Setup, SimConfig};
use crate::robot::model::RobotModel;
use crate::robot::servo::ServoParams;
use crate::robot::support::Support;
use crate::robot::{RobotError, TorsoState};
use rapier3d::prelude::*;
use std::sync::Arc;

/// Collision group of the ground.
pub const GROUND: Group = Group::GROUP_1;
const ROBOT: Group = Group::GROUP_2;
const RODS: Group = Group::GROUP_3;

/// Which joint each actuated DoF is and where to find it in the multibody.
#[derive(Debug, Clone)]
struct Actuator {
    joint: usize,
    handle: JointRef,
    /// The joint's free rotation, in its own frames ([`joint_frame`]).
    axis: JointAxis,
}

/// A joint in either formulation.
#[derive(Debug, Clone, Copy)]
enum JointRef {
    Multibody(MultibodyJointHandle),
    Impulse(ImpulseJointHandle),
}

/// The robot in a rapier3d world.
pub struct RapierEngine {
    model: Arc<RobotModel>,
    /// Physics step (s).
    dt: f32,
    /// Servo stiffness, torque limit and damping, applied as joint motors every step.
    servo: ServoParams,
    world: PhysicsWorld,
    /// Each model link's rigid body: its own, or the compound body of the nearest ancestor
    /// it is welded to.
    links: Vec<RigidBodyHandle>,
    /// Each model link's frame in its rigid body's frame: identity for a link with a
    /// body of its own, but for a free torso, whose body's frame is at its centre of mass
    /// (see `build`).
    offsets: Vec<Pose>,
    torso: RigidBodyHandle,
    feet: [ColliderHandle; 2],
    ground: ColliderHandle,
    /// Driven joints, in the controller's order.
    actuators: Vec<Actuator>,
    /// Servoed joints that the controller does not drive (held at their start angle).
    holders: Vec<Actuator>,
    /// Start angle of every model joint: what a welded one keeps.
    start: Vec<f32>,
}

/// A world with cpggym's gravity and integration parameters (step, solver iterations,
/// `[sim.contact.rapier]`). The robot and the contact-fidelity suite's boxes are built in
/// the same one.
pub fn physics_world(cfg: &SimConfig) -> PhysicsWorld {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    let c = &cfg.contact.rapier;
    let p = &mut world.integration_parameters;
    p.dt = cfg.dt;
    p.num_solver_iterations = cfg.solver_iterations;
    p.length_unit = c.length_unit;
    // Domain randomisation's contact factors (1 leaves the configured values bit for bit):
    // stiffness grows with the square of the natural frequency.
    let k = cfg.contact_stiffness_scale.sqrt();
    p.contact_softness = SpringCoefficients { natural_frequency: c.natural_frequency * k, damping_ratio: c.damping_ratio * cfg.contact_damping_scale };
    p.static_contact_softness =
        SpringCoefficients { natural_frequency: c.static_natural_frequency * k, damping_ratio: c.static_damping_ratio * cfg.contact_damping_scale };
    p.normalized_prediction_distance = c.prediction_distance / c.length_unit;
    p.normalized_allowed_linear_error = c.allowed_error / c.length_unit;
    p.contact_recycling = c.recycling;
    p.normalized_contact_recycle_distance = c.recycle_distance / c.length_unit;
    p.friction_model = match c.friction_model {
        ContactFriction::Simplified => FrictionModel::Simplified,
        ContactFriction::Coulomb => FrictionModel::Coulomb,
    };
    world
}

/// rapier's rule for the configured combination of friction coefficients. It is set on
/// the robot's boxes only: rapier applies the higher-priority rule of a pair, so the ground
/// keeps the default (lowest) and the rods' `min` still wins against it.
pub fn friction_rule(cfg: &SimConfig) -> CoefficientCombineRule {
    match cfg.contact.rapier.friction_combine {
        FrictionCombine::Average => CoefficientCombineRule::Average,
        FrictionCombine::Min => CoefficientCombineRule::Min,
        FrictionCombine::Multiply => CoefficientCombineRule::Multiply,
        FrictionCombine::Max => CoefficientCombineRule::Max,
    }
}

/// Sets the joint damping of every DoF of the multibody that `body` is a link of to zero.
/// rapier's default is 0.1 N·m·s/rad on each free angular DoF of a multibody joint
/// (`MultibodyJoint::default_damping`), also the 3 rotations of the free joint a dynamic
/// root gets: a drag on the whole body's rotation that no other engine of ours has and that
/// is large on small bodies (its time constant is inertia / 0.1: 10 ms for the suite's
/// tipping box, about 0.3 s for the robot pivoting on its toes). Damping that is wanted, the
/// servos' back-EMF, is set after this. Returns whether `body` was a link of a multibody.
pub fn clear_multibody_damping(world: &mut PhysicsWorld, body: RigidBodyHandle) -> bool {
    let Some(index) = world.multibody_joints.rigid_body_link(body).map(|l| l.multibody) else { return false };
    match world.multibody_joints.get_multibody_mut(index) {
        Some(mb) => {
            mb.damping_mut().fill(0.0);
            true
        }
        None => false,
    }
}

/// Inserts the ground: a large thin fixed box whose top face is z = 0, with the
/// configured friction and restitution, meeting the robot's boxes and the rods.
pub fn insert_ground(world: &mut PhysicsWorld, cfg: &SimConfig) -> ColliderHandle {
    let ground_body = world.insert_body(RigidBodyBuilder::fixed());
    world.insert_collider(
        ColliderBuilder::cuboid(50.0, 50.0, 0.05)
            .translation(Vector::new(0.0, 0.0, -0.05))
            .friction(cfg.friction)
            .restitution(cfg.restitution)
            .collision_groups(InteractionGroups::new(GROUND, ROBOT | RODS, InteractionTestMode::And)),
        Some(ground_body),
    )
}

/// A massless collision box of the robot's kind (half extents in m): the configured
/// friction and restitution, in the robot's collision group, meeting the groups in
/// `filter`. Its body carries the mass, so a box collides exactly as a link does.
pub fn solid_box(half: [f32; 3], cfg: &SimConfig, filter: Group) -> ColliderBuilder {
    let [hx, hy, hz] = half;
    ColliderBuilder::cuboid(hx, hy, hz)
        .density(0.0)
        .friction(cfg.friction)
        .friction_combine_rule(friction_rule(cfg))
        .restitution(cfg.restitution)
        .collision_groups(InteractionGroups::new(ROBOT, filter, InteractionTestMode::And))
}

/// The free rotation of a revolute joint about `axis` (unit, in the joint's parent frame)
/// and the rotation of the joint's frames that carries that DoF's local axis onto `axis`.
///
/// An axis along a coordinate axis keeps that coordinate's DoF, with an identity frame or
/// a half turn (a quaternion of zeros and a one), so the joint's rotations are exact in
/// f32. Turning x onto y instead (a quarter turn, components √½) left the pitch joints'
/// rotations with roll and yaw parts of about 1e-8, and that broke rapier's friction on
/// the support arm (issue 13): the arm and the 8-DoF robot's pitch joints leave the
/// multibody no lateral, roll or yaw mobility, so a contact's lateral friction row has an
/// inverse effective mass (J M⁻¹ Jᵀ) that should be exactly zero (rapier then skips the
/// row). At ~1e-15 instead its inverse, ~1e15, asked for a huge lateral impulse, and
/// rapier caps the two friction impulses of a contact point together at μ·λn: the lateral
/// one took the whole budget and the feet slid forward and back almost freely.
pub fn joint_frame(axis: Vector) -> (JointAxis, Rotation) {
    // A half turn about z flips x and y; one about x flips z (and y).
    let about_z = Rotation::from_xyzw(0.0, 0.0, 1.0, 0.0);
    let about_x = Rotation::from_xyzw(1.0, 0.0, 0.0, 0.0);
    for (free, unit, flip) in [(JointAxis::AngX, Vector::X, about_z), (JointAxis::AngY, Vector::Y, about_z), (JointAxis::AngZ, Vector::Z, about_x)] {
        if axis == unit {
            return (free, Rotation::IDENTITY);
        }
        if axis == -unit {
            return (free, flip);
        }
    }
    (JointAxis::AngX, Rotation::from_rotation_arc(Vector::X, axis))
}

/// Index of a free rotation in a joint's 6 coordinates (3 linear, then 3 angular).
fn coord_index(axis: JointAxis) -> usize {
    axis as usize
}

/// Unit vector of a free rotation's axis in the joint's own frame.
fn axis_unit(axis: JointAxis) -> Vector {
    match axis {
        JointAxis::AngY => Vector::Y,
        JointAxis::AngZ => Vector::Z,
        _ => Vector::X,
    }
}

impl RapierEngine {
    /// Builds the world: the robot in its start pose with its soles on the ground.
    pub fn build(setup: &Setup<'_>) -> Result<Self, RobotError> {
        let (model, cfg, start, start_height) = (setup.model, setup.cfg, setup.start, setup.start_height);
        let root = setup.root;
        let poses = model.forward_kinematics(root, start);

        let mut world = physics_world(cfg);
        let ground = insert_ground(&mut world, cfg);

        let robot_filter = if cfg.self_collision { GROUND | ROBOT } else { GROUND };
        let torso_fixed = cfg.support == Support::Fixed;
        let owner = body_owners(model, |k| setup.is_welded(k));
        let offsets: Vec<Pose> = (0..model.links.len()).map(|li| if owner[li] == li { Pose::identity() } else { poses[owner[li]].inverse() * poses[li] }).collect();
        // A link's own mass properties go in untouched; welded ones are added on (an
        // addition re-diagonalises the inertia, which would move even unwelded links' bits).
        let mut mass: Vec<MassProperties> = model.links.iter().map(|l| MassProperties::new(l.com, l.mass, l.inertia)).collect();
        for (li, link) in model.links.iter().enumerate().filter(|&(li, _)| owner[li] != li) {
            mass[owner[li]] += MassProperties::new(link.com, link.mass, link.inertia).transform_by(&offsets[li]);
        }
        // rapier 0.36 integrates a dynamic multibody root as if its free joint's linear DoFs
        // moved the body's frame origin, while they are its centre of mass's velocity: a root
        // whose centre of mass is off its origin turns about the origin, and its centre of
        // mass drifts by the offset times the turn (tests/rapier_multibody_root_spin.rs pins
        // rapier's behaviour; tests/rapier_robot_root.rs this robot's). The torso's body is
        // such a root when it is free (no support, or rods) and carries multibody joints, so
        // there its frame is put at its centre of mass (the compound one, welded links
        // included): its offset, and that of every link welded into it, starts with the
        // shift, and everything placed through `offsets` (boxes, child joints, link poses,
        // the torso state) follows. The support arm's torso is a child, whose joint carries
        // the offset exactly; a fixed torso and rapier's rigid bodies turn about their
        // centre of mass already: those keep the torso's own frame.
        let free_root = !torso_fixed
            && cfg.support != Support::Arm
            && cfg.joints == JointModel::Multibody
            && model.joints.iter().any(|j| owner[j.child] == j.child);
        let mut offsets = offsets;
        if free_root {
            let com = mass[0].local_com;
            let to_com = Pose::from_translation(-com);
            for li in (0..model.links.len()).filter(|&li| owner[li] == 0) {
                offsets[li] = to_com * offsets[li];
            }
            mass[0].local_com -= com;
        }
        let mut bodies = vec![None; model.links.len()];
        for li in (0..model.links.len()).filter(|&li| owner[li] == li) {
            let builder = if li == 0 && torso_fixed { RigidBodyBuilder::fixed() } else { RigidBodyBuilder::dynamic() };
            // The body's frame: the link's, unless shifted to the root's centre of mass above.
            let pose = poses[li] * offsets[li].inverse();
            bodies[li] = Some(world.insert_body(builder.pose(pose).can_sleep(false).additional_mass_properties(mass[li])));
        }
        let links: Vec<RigidBodyHandle> = owner.iter().map(|&o| bodies[o].ok_or_else(|| RobotError::config("model", "a link without a body"))).collect::<Result<_, _>>()?;
        let mut first_box = vec![None; model.links.len()];
        for (li, link) in model.links.iter().enumerate() {
            for b in &link.boxes {
                let c = world.insert_collider(solid_box(b.size.map(|s| s / 2.0), cfg, robot_filter).position(offsets[li] * b.pose), Some(links[li]));
                first_box[li].get_or_insert(c);
            }
        }
        let torso = links[0];

        // Rods: massless capsules on the torso that only meet the ground.
        for tip in cfg.support.rod_tips(&cfg.rods, start_height) {
            // The tips are in the torso's frame, the collider in its body's.
            let (a, b) = (offsets[0].transform_point(Vector::from(tip.a)), offsets[0].transform_point(Vector::from(tip.b)));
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
                .local_frame2(offsets[0])
                .contacts_enabled(false)
                .build();
            match cfg.joints {
                JointModel::Multibody => {
                    world.insert_multibody_joint(anchor, torso, arm).ok_or_else(|| RobotError::config("sim.support", "could not attach the support arm"))?;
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
        let mut axes = vec![JointAxis::AngX; model.joints.len()];
        // Insert parent before child: the model guarantees a tree; iterate until all placed.
        let mut placed = vec![false; model.links.len()];
        placed[0] = true;
        while placed.iter().any(|p| !p) {
            for (k, j) in model.joints.iter().enumerate() {
                if !placed[j.parent] || placed[j.child] {
                    continue;
                }
                placed[j.child] = true;
                if owner[j.child] != j.child {
                    continue;
                }
                let (free, align) = joint_frame(j.axis);
                axes[k] = free;
                // Impulse joints have no multibody damping: the back-EMF goes in the motor.
                let motor_damping = if cfg.joints == JointModel::Impulse { servo.damping } else { 0.0 };
                // The joint frame in the parent's body, which may be a compound of welded links.
                let frame1 = offsets[j.parent] * j.origin;
                let data = GenericJointBuilder::new(JointAxesMask::LOCKED_FIXED_AXES & !JointAxesMask::from(free))
                    .local_frame1(frame1 * Pose::from_rotation(align))
                    .local_frame2(Pose::from_rotation(align))
                    .limits(free, [j.lower, j.upper])
                    .motor_model(free, MotorModel::ForceBased)
                    .motor_position(free, start[k], servo.stiffness, motor_damping)
                    .motor_max_force(free, servo.torque_limit)
                    .contacts_enabled(false)
                    .build();
                handles[k] = Some(match cfg.joints {
                    JointModel::Multibody => JointRef::Multibody(
                        world
                            .insert_multibody_joint(links[j.parent], links[j.child], data)
                            .ok_or_else(|| RobotError::config("model", format!("could not insert joint {}", j.name)))?,
                    ),
                    JointModel::Impulse => JointRef::Impulse(world.insert_impulse_joint(links[j.parent], links[j.child], data)),
                });
            }
        }
        for &k in setup.driven {
            let handle = handles[k].ok_or_else(|| RobotError::config("model", "missing joint handle"))?;
            actuators.push(Actuator { joint: k, handle, axis: axes[k] });
        }
        for &k in setup.held {
            let handle = handles[k].ok_or_else(|| RobotError::config("model", "missing joint handle"))?;
            holders.push(Actuator { joint: k, handle, axis: axes[k] });
        }

        let foot = |name: &str| {
            model
                .link_index(name)
                .and_then(|li| first_box[li])
                .ok_or_else(|| RobotError::config("model", format!("has no link {name} with a collision box")))
        };
        let feet = [foot("r_foot")?, foot("l_foot")?];
        let mut sim = Self {
            feet,
            ground,
            actuators,
            holders,
            links,
            offsets,
            torso,
            world,
            dt: cfg.dt,
            servo,
            model: model.clone(),
            start: start.to_vec(),
        };
        sim.set_initial_coordinates(start, &handles)?;
        sim.set_armature(&handles);
        Ok(sim)
    }

    /// Writes the start angles into the multibody's generalized coordinates, so its own
    /// forward kinematics agrees with where the bodies were placed.
    fn set_initial_coordinates(&mut self, start: &[f32], handles: &[Option<JointRef>]) -> Result<(), RobotError> {
        let mut disp: Vec<(MultibodyJointHandle, f32)> = Vec::new();
        for (k, h) in handles.iter().enumerate() {
            if let Some(JointRef::Multibody(h)) = h {
                let (mb, link_id) = self.world.multibody_joints.get(*h).ok_or_else(|| RobotError::config("model", "stale joint handle"))?;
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
    /// Every other DoF (the free root, the support arm) is undamped, as in the tree and
    /// MuJoCo: rapier's default damping is cleared first.
    fn set_armature(&mut self, handles: &[Option<JointRef>]) {
        let arm = self.servo.armature;
        let damping = self.servo.damping;
        // All links of the robot are one multibody, or none with impulse joints.
        clear_multibody_damping(&mut self.world, self.torso);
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

    /// Rapier's own joint angle and rate of an actuated joint.
    fn joint_coord(&self, a: &Actuator) -> (f32, f32) {
        match a.handle {
            JointRef::Multibody(h) => match self.world.multibody_joints.get(h) {
                Some((mb, id)) => match mb.link(id) {
                    Some(link) => (link.joint().coords()[coord_index(a.axis)], mb.joint_velocity(link)[0]),
                    None => (f32::NAN, f32::NAN),
                },
                None => (f32::NAN, f32::NAN),
            },
            JointRef::Impulse(h) => {
                let Some(j) = self.world.impulse_joints.get(h) else { return (f32::NAN, f32::NAN) };
                let (b1, b2) = (&self.world.bodies[j.body1()], &self.world.bodies[j.body2()]);
                let f1 = *b1.position() * j.data.local_frame1;
                let f2 = *b2.position() * j.data.local_frame2;
                // The relative rotation is about the frames' shared free axis.
                let rel = f1.rotation.inverse() * f2.rotation;
                let sine = match a.axis {
                    JointAxis::AngY => rel.y,
                    JointAxis::AngZ => rel.z,
                    _ => rel.x,
                };
                let angle = 2.0 * sine.atan2(rel.w);
                let angle = (angle + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI;
                let axis = f1.rotation * axis_unit(a.axis);
                (angle, (b2.angvel() - b1.angvel()).dot(axis))
            }
        }
    }

    /// Whether every body's pose and velocity is finite.
    fn is_finite(&self) -> bool {
        self.world.bodies.iter().all(|(_, b)| b.position().is_finite() && b.linvel().is_finite() && b.angvel().is_finite())
    }

    /// Sets every servoed joint's motor to its target for the coming step.
    fn drive(&mut self, driven: &[f32], held: &[f32]) {
        let servo = self.servo;
        let targets = self.actuators.iter().zip(driven).chain(self.holders.iter().zip(held));
        let joints = &self.model.joints;
        for (a, &target) in targets {
            match a.handle {
                JointRef::Multibody(h) => {
                    if let Some((mb, id)) = self.world.multibody_joints.get_mut(h) {
                        if let Some(link) = mb.link_mut(id) {
                            link.joint.data.set_motor_position(a.axis, target, servo.stiffness, 0.0);
                            // rapier builds a limit constraint for every limited axis
                            // every step, each a solve against the multibody's mass
                            // matrix, though it acts only once the joint is past a limit
                            // (and a position motor's clamp to the limits is void inside
                            // them). So the limit is switched on exactly when the
                            // coordinate rapier will test is outside: same physics, bit
                            // for bit, without 18 empty solves a step.
                            let j = &joints[a.joint];
                            let q = link.joint.coords()[coord_index(a.axis)];
                            if q < j.lower || q > j.upper {
                                link.joint.data.set_limits(a.axis, [j.lower, j.upper]);
                            } else {
                                link.joint.data.limit_axes.remove(a.axis.into());
                            }
                        }
                    }
                }
                JointRef::Impulse(h) => {
                    if let Some(j) = self.world.impulse_joints.get_mut(h, false) {
                        j.data.set_motor_position(a.axis, target, servo.stiffness, servo.damping);
                    }
                }
            }
        }
    }
}

impl Backend for RapierEngine {
    fn step(&mut self, driven: &[f32], held: &[f32], push: Vector) -> Result<(), BlowUp> {
        let dt = self.dt;
        self.drive(driven, held);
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
        if stepped.is_err() || !self.is_finite() {
            return Err(BlowUp);
        }
        Ok(())
    }

    fn driven_joint(&self, i: usize) -> (f32, f32) {
        self.actuators.get(i).map_or((f32::NAN, f32::NAN), |a| self.joint_coord(a))
    }

    fn all_joint_angles(&self) -> Vec<f32> {
        let mut q = self.start.clone();
        for a in self.actuators.iter().chain(&self.holders) {
            q[a.joint] = self.joint_coord(a).0;
        }
        q
    }

    fn link_pose(&self, link: usize) -> Option<Pose> {
        let body = self.world.bodies.get(*self.links.get(link)?)?;
        Some(*body.position() * self.offsets[link])
    }

    fn torso(&self) -> TorsoState {
        let b = &self.world.bodies[self.torso];
        // The model torso's frame, which need not be its body's (see `build`); rapier's
        // linear velocity is the body's centre of mass's either way.
        let frame = *b.position() * self.offsets[0];
        TorsoState { position: frame.translation, rotation: frame.rotation, linvel: b.linvel(), angvel: b.angvel() }
    }

    fn foot_contacts(&self) -> [bool; 2] {
        self.feet.map(|f| self.world.narrow_phase.contact_pair(f, self.ground).is_some_and(|p| p.has_any_active_contact()))
    }
}

/// For every link, the link whose rigid body carries it: itself, unless the joint above it
/// is welded, then its parent's owner. Links come parent-first only by the model's tree,
/// so the owners are resolved by walking up.
fn body_owners(model: &RobotModel, welded: impl Fn(usize) -> bool) -> Vec<usize> {
    let n = model.links.len();
    let mut up: Vec<Option<usize>> = vec![None; n];
    for (k, j) in model.joints.iter().enumerate() {
        if welded(k) {
            up[j.child] = Some(j.parent);
        }
    }
    (0..n)
        .map(|mut li| {
            // A tree has no cycles; the bound only guards a malformed model.
            for _ in 0..n {
                match up[li] {
                    Some(p) => li = p,
                    None => break,
                }
            }
            li
        })
        .collect()
}
