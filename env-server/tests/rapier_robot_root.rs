//! The robot's free root in rapier turns about its centre of mass, as a rigid body does
//! (the workaround in `robot::engine::rapier` for the rapier behaviour pinned in
//! tests/rapier_multibody_root_spin.rs), and the torso it reports is still the model's
//! torso frame.
//!
//! The scene: the robot locked in its stand pose and pitched 3° past its toe edges, as the
//! fidelity suite's toe case, so that it falls over its toes. With every joint welded it
//! is one rigid body in rapier; with one joint servoed instead, rapier makes it a
//! multibody whose root is the torso with everything welded to it, its centre of mass
//! some centimetres below the torso's origin. Servoed to its stand angle the joint barely
//! moves, so both must fall alike. Before the workaround the multibody's centre of mass
//! had gone 5.0 cm forward after 0.5 s where the rigid body's (and the tree's) had gone
//! 10.5 cm, at the same pitch: the root turned about the torso's origin.

use cpggym_env::fidelity::robot::{stand_angles, ToeGeometry};
use cpggym_env::robot::{Engine, Robot, RobotModel, SimConfig, SimRobot, Support};
use rapier3d::math::{Rotation, Vector};
use std::sync::Arc;

/// The whole robot's centre of mass, from the engine's link poses.
fn centre_of_mass(robot: &SimRobot, model: &RobotModel) -> Vector {
    let mut sum = Vector::ZERO;
    for (li, link) in model.links.iter().enumerate() {
        let pose = robot.link_pose(li).expect("every link has a pose");
        sum += pose.transform_point(link.com) * link.mass;
    }
    sum / model.total_mass()
}

/// Where the locked robot's centre of mass has gone (m) after 0.5 s of falling over its
/// toes, and its torso's pitch then (rad). `servoed`: the joints servoed (not welded).
fn toe_fall(engine: Engine, servoed: &[usize]) -> (Vector, f32) {
    let model = Arc::new(RobotModel::bioloid().expect("the bundled model"));
    let toe = ToeGeometry::measure(&model);
    let cfg = SimConfig { engine, start_pitch: Some((toe.balance_pitch + 3f64.to_radians()) as f32), ..SimConfig::default() };
    let mut robot = SimRobot::new(model.clone(), cfg, servoed, &stand_angles(&model)).expect("the robot builds");
    let start = centre_of_mass(&robot, &model);
    let steps = (0.5 / robot.dt()).round() as usize;
    for _ in 0..steps {
        robot.step().expect("a step");
    }
    let (_, pitch, _) = robot.torso().rotation.to_euler(rapier3d::glamx::EulerRot::ZYX);
    (centre_of_mass(&robot, &model) - start, pitch)
}

#[test]
fn the_multibody_robot_falls_over_its_toes_as_the_rigid_one() {
    let (rigid, rigid_pitch) = toe_fall(Engine::Rapier, &[]);
    let (multibody, pitch) = toe_fall(Engine::Rapier, &[0]);
    let (tree, tree_pitch) = toe_fall(Engine::Tree, &[0]);
    // It has fallen well forward (the rigid body: 10.5 cm, 50.6°).
    assert!(rigid.x > 0.08 && rigid_pitch > 0.7, "the rigid robot went {rigid} and pitched {rigid_pitch} rad");
    for (name, d, p) in [("rapier's multibody", multibody, pitch), ("the tree's", tree, tree_pitch)] {
        assert!((d - rigid).length() < 0.05 * rigid.x, "{name} centre of mass went {d} m, the rigid body's {rigid} m");
        assert!((p - rigid_pitch).abs() < 1f32.to_radians(), "{name} pitch {p} rad, the rigid body's {rigid_pitch} rad");
    }
}

#[test]
fn the_torso_state_is_the_model_torsos_frame() {
    // Every support whose torso is a free multibody root (its body's frame moved to its
    // centre of mass) reports the frame the model and the tree place: at the start, the
    // torso origin straight above the world origin at the start height, pitched as asked.
    let model = Arc::new(RobotModel::bioloid().expect("the bundled model"));
    let all: Vec<usize> = (0..model.joints.len()).collect();
    for support in [Support::None, Support::Rods4, Support::Rods2, Support::Arm] {
        for pitch in [None, Some(0.1f32)] {
            let mut states = Vec::new();
            for engine in [Engine::Rapier, Engine::Tree] {
                let cfg = SimConfig { engine, support, start_pitch: pitch, ..SimConfig::default() };
                let robot = SimRobot::new(model.clone(), cfg, &all, &stand_angles(&model)).expect("the robot builds");
                let t = robot.torso();
                let want = Vector::new(0.0, 0.0, robot.start_height());
                assert!((t.position - want).length() < 1e-6, "{engine:?} {support:?} {pitch:?}: torso at {}, want {want}", t.position);
                let turn = t.rotation.angle_between(Rotation::from_rotation_y(pitch.unwrap_or(0.0)));
                assert!(turn < 1e-5, "{engine:?} {support:?} {pitch:?}: torso rotation off by {turn} rad");
                let link = robot.link_pose(0).expect("the torso link's pose");
                assert!((link.translation - t.position).length() < 1e-6 && link.rotation.angle_between(t.rotation) < 1e-5, "{engine:?} {support:?}: link pose {link:?} vs torso {t:?}");
                states.push(t);
            }
            // The torso's velocity at rest and its centre of mass's velocity are zero alike.
            assert!(states.iter().all(|t| t.linvel.length() < 1e-6), "{support:?}: {states:?}");
        }
    }
}

/// The 8-DoF robot free-standing (its hip yaw and roll links welded into the torso's
/// body), its eight joints driven together by a 2 Hz sine of 0.6 rad about the stand pose
/// for 0.2 s: the torso's forward travel (m) and pitch (degrees, positive forward).
fn free_symmetric_drive(engine: Engine) -> (f32, f32) {
    let model = Arc::new(RobotModel::bioloid().expect("the bundled model"));
    let stand: Vec<f32> = model.joints.iter().map(|j| j.stand).collect();
    let joint = |n: &str| model.joints.iter().position(|j| j.name == n).unwrap_or_else(|| panic!("no joint {n}"));
    let driven: Vec<usize> = ["r_shoulder_pitch", "l_shoulder_pitch", "r_hip_pitch", "l_hip_pitch", "r_knee", "l_knee", "r_ankle_pitch", "l_ankle_pitch"].map(joint).to_vec();
    let cfg = SimConfig { engine, ..SimConfig::default() };
    let mut robot = SimRobot::new(model.clone(), cfg, &driven, &stand).expect("the robot builds");
    let dt = robot.dt() as f32;
    for k in 0..40 {
        let s = 0.6 * (2.0 * std::f32::consts::PI * 2.0 * k as f32 * dt).sin();
        let goals: Vec<f32> = driven.iter().map(|&j| stand[j] + s).collect();
        robot.set_targets(&goals).expect("goals in range");
        robot.step().expect("a step");
    }
    let t = robot.torso();
    let up = t.rotation * Vector::Z;
    (t.position.x, up.x.atan2(up.z).to_degrees())
}

#[test]
fn the_free_8dof_robot_moves_its_torso_alike_in_rapier_and_the_tree() {
    let (rapier_x, rapier_pitch) = free_symmetric_drive(Engine::Rapier);
    let (tree_x, tree_pitch) = free_symmetric_drive(Engine::Tree);
    // Measured: rapier 0.0625 m and 24.3°, the tree 0.0638 m and 24.5°. Before the
    // workaround rapier's torso went 0.0431 m, at nearly the same pitch (24.1°).
    assert!(tree_x > 0.03 && tree_pitch > 5.0, "the torso barely moved ({tree_x} m, {tree_pitch}°): the comparison would be vacuous");
    assert!((rapier_x - tree_x).abs() < 0.1 * tree_x, "rapier's torso went {rapier_x} m, the tree's {tree_x} m");
    assert!((rapier_pitch - tree_pitch).abs() < 0.1 * tree_pitch, "rapier pitched {rapier_pitch}°, the tree {tree_pitch}°");
}
