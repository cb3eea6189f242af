//! A finding of issue 13's support-arm work: rapier 0.36.1 moves a dynamic
//! multibody root's frame origin with its centre of mass's velocity. The root's free joint
//! takes the body's velocity at its centre of mass as its linear DoFs
//! (`Multibody::update_velocities`) but integrates them into the frame origin's coordinates
//! (`MultibodyJoint::integrate`, then `body_to_parent`), so a root whose centre of mass is
//! off its frame origin turns about the origin instead: spinning in free space, its centre
//! of mass travels. A rigid body does not. cpggym's free-standing and rod-supported robot
//! is such a root in rapier (its torso, with whatever is welded to it); the support arm is
//! not (the torso is a child of the arm's anchor, whose joint carries the offset).
//! cpggym works around it by putting a free torso body's frame at its centre of mass
//! (`robot::engine::rapier`, checked on the robot by tests/rapier_robot_root.rs); these
//! tests pin rapier's own behaviour, for the day the workaround can go.
//! The day rapier integrates the root about its centre of mass the second test fails and
//! says so.

use rapier3d::prelude::*;

const DT: f32 = 1.0 / 200.0;
/// Offset of the body's centre of mass from its frame origin (m), and its spin (rad/s).
const OFFSET: f32 = 0.05;
const SPIN: f32 = 2.0;

/// How far (m) the centre of mass of a body spinning about it in zero gravity moves in
/// one second: as a rigid body, or as a multibody's root (with a light welded child, so
/// that it is a multibody at all).
fn com_travel(multibody: bool) -> f32 {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::ZERO;
    world.integration_parameters.dt = DT;
    let props = MassProperties::new(Vector::new(OFFSET, 0.0, 0.0), 0.2, Vector::splat(1e-4));
    let root = world.insert_body(RigidBodyBuilder::dynamic().can_sleep(false).additional_mass_properties(props));
    if multibody {
        let light = MassProperties::new(Vector::ZERO, 1e-6, Vector::splat(1e-12));
        let child = world.insert_body(RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 0.0, 0.1)).can_sleep(false).additional_mass_properties(light));
        let weld = GenericJointBuilder::new(JointAxesMask::LOCKED_FIXED_AXES).local_frame1(Pose::from_translation(Vector::new(0.0, 0.0, 0.1))).build();
        world.insert_multibody_joint(root, child, weld).expect("a weld between two free bodies");
        world.step();
        let index = world.multibody_joints.rigid_body_link(root).expect("the root is a link").multibody;
        let mb = world.multibody_joints.get_multibody_mut(index).expect("its multibody");
        mb.damping_mut().fill(0.0);
        // The free joint's DoFs: linear x, y, z (the centre of mass's velocity), then the
        // angular ones: spin about y, the centre of mass at rest.
        mb.generalized_velocity_mut()[4] = SPIN;
    } else {
        world.step();
        world.bodies[root].set_angvel(Vector::new(0.0, SPIN, 0.0), true);
    }
    let start = world.bodies[root].center_of_mass();
    for _ in 0..200 {
        world.step();
    }
    (world.bodies[root].center_of_mass() - start).length()
}

#[test]
fn a_spinning_rigid_body_keeps_its_centre_of_mass() {
    let d = com_travel(false);
    assert!(d < 1e-4, "the rigid body's centre of mass moved {d} m");
}

#[test]
fn rapier_moves_a_spinning_multibody_roots_centre_of_mass() {
    // Measured: 0.084 m, as a body turned 2 rad about its frame origin (the closed form
    // 2·OFFSET·sin(SPIN·1 s / 2) = 0.084 m), its reported velocity zero.
    let d = com_travel(true);
    let about_origin = 2.0 * OFFSET * (SPIN / 2.0).sin();
    assert!((d - about_origin).abs() < 0.005, "the root's centre of mass moved {d} m: rapier turns a root about its centre of mass now?");
}
