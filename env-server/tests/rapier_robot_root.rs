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
