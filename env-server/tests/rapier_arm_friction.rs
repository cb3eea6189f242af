//! Why rapier dropped the arm gaits (issue 13): on the support arm, rapier's friction all
//! but vanished wherever a joint's frame was a quarter turn.
//!
//! The arm leaves the torso x, z and pitch; the 8-DoF robot's driven joints all pitch. So
//! the multibody has no lateral, roll or yaw mobility, and a contact's lateral friction
//! row should have a zero inverse effective mass (J M⁻¹ Jᵀ), and rapier skips such a row.
//! A revolute joint about y built by turning the joint's x axis onto y (a quaternion with
//! components √½) carries rounding of about 1e-8 into roll and yaw, the row's inverse
//! effective mass becomes ~1e-15 instead of zero, its inverse asks for a huge lateral
//! impulse, and rapier caps the two friction impulses of a contact point together at
//! μ·λn: the lateral one takes the whole budget and the forward one is left with almost
//! nothing. cpggym now builds an
//! axis-aligned joint on that axis's own free rotation with exact frames
//! (`robot::engine::rapier::joint_frame`).
//!
//! First a standalone sled in rapier alone (closed form: it slides at deceleration μ g),
//! then the robot itself against the tree.

use cpggym_env::robot::engine::rapier::joint_frame;
use cpggym_env::robot::{Engine, Robot, RobotModel, SimConfig, SimRobot, Support};
use rapier3d::prelude::*;
use std::sync::Arc;

const DT: f32 = 1.0 / 200.0;
const MU: f32 = 1.0;
const G: f32 = 9.81;
/// Half extents (m) and mass (kg) of each half of the sled.
const HALF: [f32; 3] = [0.05, 0.03, 0.01];
const MASS: f32 = 0.2;

fn box_inertia(half: [f32; 3], mass: f32) -> Vector {
    let [a, b, c] = half.map(|h| 2.0 * h);
    Vector::new(b * b + c * c, a * a + c * c, a * a + b * b) * (mass / 12.0)
}

/// How the sled's hinge (about world -y, between its two halves) is framed.
#[derive(Debug, Clone, Copy)]
enum Frames {
    /// The joint's x axis turned onto the hinge axis: cpggym's frames before the fix.
    QuarterTurn,
    /// `joint_frame`: the hinge axis's own free rotation, exact frames.
    Exact,
}

/// Deceleration (m/s²) of a two-part sled sliding along x on the ground: its front half on
/// a support-arm joint (x, z, pitch free) to a fixed anchor, its rear half hinged to it.
/// Read over 50 ms of steady sliding, after the start's first steps.
fn sled_deceleration(frames: Frames) -> f32 {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -G);
    world.integration_parameters.dt = DT;
    let ground = world.insert_body(RigidBodyBuilder::fixed());
    world.insert_collider(ColliderBuilder::cuboid(5.0, 5.0, 0.05).translation(Vector::new(0.0, 0.0, -0.05)).friction(MU), Some(ground));
    let z = HALF[2] + 0.0005;
    let mut half = |x: f32| {
        let props = MassProperties::new(Vector::ZERO, MASS, box_inertia(HALF, MASS));
        let body = world.insert_body(RigidBodyBuilder::dynamic().translation(Vector::new(x, 0.0, z)).can_sleep(false).additional_mass_properties(props));
        world.insert_collider(ColliderBuilder::cuboid(HALF[0], HALF[1], HALF[2]).density(0.0).friction(MU), Some(body));
        body
    };
    let (front, rear) = (half(0.0), half(-2.0 * HALF[0] - 0.01));
    let anchor = world.insert_body(RigidBodyBuilder::fixed());
    let arm = GenericJointBuilder::new(JointAxesMask::LIN_Y | JointAxesMask::ANG_X | JointAxesMask::ANG_Z).local_frame1(Pose::from_translation(Vector::new(0.0, 0.0, z))).contacts_enabled(false).build();
    world.insert_multibody_joint(anchor, front, arm).expect("the arm joint");
    let (free, turn) = match frames {
        Frames::QuarterTurn => (JointAxis::AngX, Rotation::from_rotation_arc(Vector::X, -Vector::Y)),
        Frames::Exact => joint_frame(-Vector::Y),
    };
    let pivot = HALF[0] + 0.005;
    let hinge = GenericJointBuilder::new(JointAxesMask::LOCKED_FIXED_AXES & !JointAxesMask::from(free))
        .local_frame1(Pose::from_translation(Vector::new(-pivot, 0.0, 0.0)) * Pose::from_rotation(turn))
        .local_frame2(Pose::from_translation(Vector::new(pivot, 0.0, 0.0)) * Pose::from_rotation(turn))
        .contacts_enabled(false)
        .build();
    world.insert_multibody_joint(front, rear, hinge).expect("the hinge");
    // The multibody drops the fixed root's DoFs at its first step; then the arm's x DoF
    // is the first, and rapier's default joint damping goes as in cpggym.
    world.step();
    let index = world.multibody_joints.rigid_body_link(front).expect("a multibody link").multibody;
    let mb = world.multibody_joints.get_multibody_mut(index).expect("its multibody");
    mb.damping_mut().fill(0.0);
    mb.generalized_velocity_mut()[0] = 1.0;
    let mut v = Vec::new();
    for _ in 0..15 {
        world.step();
        v.push(world.bodies[front].linvel().x);
    }
    (v[4] - v[14]) / (10.0 * DT)
}

#[test]
fn on_the_arm_the_sled_slides_at_mu_g_with_exact_joint_frames() {
    let a = sled_deceleration(Frames::Exact);
    // Measured: 9.82 m/s² (μ g = 9.81).
    assert!((a - MU * G).abs() < 0.01 * MU * G, "deceleration {a} m/s², μ g {}", MU * G);
}

#[test]
fn rapier_loses_friction_on_the_arm_behind_a_quarter_turn_frame() {
    // Measured: 5.27 m/s²: the rear half slides almost freely. The day rapier handles a
    // contact row without mobility this test fails and says so; the exact frames stay right.
    let a = sled_deceleration(Frames::QuarterTurn);
    assert!(a < 0.7 * MU * G, "deceleration {a} m/s²: rapier keeps the friction behind a quarter-turn frame now");
}

/// The 8-DoF robot on the arm, its eight joints driven together by a 2 Hz sine of 0.6 rad
/// about the stand pose for 0.2 s: the torso's pitch (degrees, positive forward).
fn pitch_after_symmetric_drive(engine: Engine) -> f32 {
    let model = Arc::new(RobotModel::bioloid().unwrap());
    let stand: Vec<f32> = model.joints.iter().map(|j| j.stand).collect();
    let joint = |n: &str| model.joints.iter().position(|j| j.name == n).unwrap_or_else(|| panic!("no joint {n}"));
    let driven: Vec<usize> = ["r_shoulder_pitch", "l_shoulder_pitch", "r_hip_pitch", "l_hip_pitch", "r_knee", "l_knee", "r_ankle_pitch", "l_ankle_pitch"].map(joint).to_vec();
    let cfg = SimConfig { engine, support: Support::Arm, ..SimConfig::default() };
    let mut robot = SimRobot::new(model.clone(), cfg, &driven, &stand).unwrap();
    for k in 0..40 {
        let s = 0.6 * (2.0 * std::f32::consts::PI * 2.0 * k as f32 * DT).sin();
        let goals: Vec<f32> = driven.iter().map(|&j| stand[j] + s).collect();
        robot.set_targets(&goals).unwrap();
        robot.step().unwrap();
    }
    let up = robot.torso().rotation * Vector::Z;
    up.x.atan2(up.z).to_degrees()
}

#[test]
fn the_8dof_robot_on_the_arm_pitches_alike_in_rapier_and_the_tree() {
    let (rapier, tree) = (pitch_after_symmetric_drive(Engine::Rapier), pitch_after_symmetric_drive(Engine::Tree));
    // Measured: rapier 24.3°, tree 24.5°; with the quarter-turn frames rapier pitched
    // 41.7° (its feet slid).
    assert!(tree.abs() > 5.0, "the torso barely pitched ({tree}°): the comparison would be vacuous");
    assert!((rapier - tree).abs() < 0.1 * tree.abs(), "rapier {rapier}°, tree {tree}°");
}
