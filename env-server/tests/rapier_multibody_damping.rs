//! Why rapier's multibodies tipped late (issue 13): a standalone reproducer, with rapier3d
//! alone and its default world settings, of the default joint damping that cpggym clears
//! (`robot::engine::rapier::clear_multibody_damping`). A box on its edge, tilted past its
//! balance angle, built once as one rigid body and once as two halves welded by a
//! multibody fixed joint: the two must tip alike. With rapier's default damping
//! (0.1 N·m·s/rad on each rotation of the root's free joint) the welded box takes about
//! seven times as long. The day a rapier release stops damping the root, the first test
//! fails and says so.

use rapier3d::prelude::*;

/// Half extents (m) and mass (kg) of the box: 4 × 6 × 12 cm, 0.2 kg.
const HALF: [f32; 3] = [0.02, 0.03, 0.06];
const MASS: f32 = 0.2;
/// Tilt past the balance angle at the start, and further tilt at which the fall is timed.
const PAST_DEG: f32 = 5.0;
const READ_DEG: f32 = 40.0;
const DT: f32 = 1.0 / 200.0;

fn box_inertia(half: [f32; 3], mass: f32) -> Vector {
    let [a, b, c] = half.map(|h| 2.0 * h);
    Vector::new(b * b + c * c, a * a + c * c, a * a + b * b) * (mass / 12.0)
}

/// A dynamic box body of `half` extents at `pose` with its own collider.
fn solid(world: &mut PhysicsWorld, pose: Pose, half: [f32; 3], mass: f32) -> RigidBodyHandle {
    let body = world.insert_body(RigidBodyBuilder::dynamic().pose(pose).can_sleep(false).additional_mass_properties(MassProperties::new(Vector::ZERO, mass, box_inertia(half, mass))));
    world.insert_collider(ColliderBuilder::cuboid(half[0], half[1], half[2]).density(0.0).friction(1.0), Some(body));
    body
}

/// Time (s) for the box to tip `READ_DEG` further; `welded`: as two welded halves,
/// `undamped`: with the multibody's joint damping set to zero. Also the multibody's
/// damping vector as rapier set it (empty for the rigid box).
fn fall_time(welded: bool, undamped: bool) -> (f32, Vec<f32>) {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    world.integration_parameters.dt = DT;
    let ground = world.insert_body(RigidBodyBuilder::fixed());
    world.insert_collider(ColliderBuilder::cuboid(5.0, 5.0, 0.05).translation(Vector::new(0.0, 0.0, -0.05)).friction(1.0), Some(ground));
    let [hx, _, hz] = HALF;
    let tilt0 = (hx / hz).atan() + PAST_DEG.to_radians();
    // The +x bottom edge on the ground.
    let pose = Pose::from_parts(Vector::new(0.0, 0.0, hx * tilt0.sin() + hz * tilt0.cos()), Rotation::from_rotation_y(tilt0));
    let mut damping = Vec::new();
    let body = if welded {
        let half = [HALF[0], HALF[1], hz / 2.0];
        let lower = solid(&mut world, pose * Pose::from_translation(Vector::new(0.0, 0.0, -hz / 2.0)), half, MASS / 2.0);
        let upper = solid(&mut world, pose * Pose::from_translation(Vector::new(0.0, 0.0, hz / 2.0)), half, MASS / 2.0);
        let weld = GenericJointBuilder::new(JointAxesMask::LOCKED_FIXED_AXES).local_frame1(Pose::from_translation(Vector::new(0.0, 0.0, hz))).contacts_enabled(false).build();
        world.insert_multibody_joint(lower, upper, weld).expect("a weld between two free bodies");
        let index = world.multibody_joints.rigid_body_link(lower).expect("the lower half is the root").multibody;
        let mb = world.multibody_joints.get_multibody_mut(index).expect("its multibody");
        damping = mb.damping().iter().copied().collect();
        if undamped {
            mb.damping_mut().fill(0.0);
        }
        lower
    } else {
        solid(&mut world, pose, HALF, MASS)
    };
    let read = tilt0 + READ_DEG.to_radians();
    for k in 1..=2000 {
        world.step();
        let up = world.bodies[body].rotation() * Vector::Z;
        if up.z.clamp(-1.0, 1.0).acos() >= read {
            return (k as f32 * DT, damping);
        }
    }
    (f32::INFINITY, damping)
}

#[test]
fn rapier_damps_a_multibody_root_by_default_and_the_welded_box_tips_late() {
    let (rigid, _) = fall_time(false, false);
    let (welded, damping) = fall_time(true, false);
    // The root's free joint: 3 translations undamped, 3 rotations at 0.1 N·m·s/rad.
    assert_eq!(damping, vec![0.0, 0.0, 0.0, 0.1, 0.1, 0.1], "rapier's default multibody damping changed: revisit clear_multibody_damping");
    // Measured: 0.26 s rigid, 1.85 s welded.
    assert!(welded > 5.0 * rigid, "rigid {rigid} s, welded {welded} s");
}

#[test]
fn without_the_default_damping_the_welded_box_tips_as_the_rigid_one() {
    let (rigid, _) = fall_time(false, false);
    let (welded, _) = fall_time(true, true);
    // The closed form (a rigid pendulum about the edge) is 0.269 s; two steps of slack.
    assert!((welded - rigid).abs() <= 2.0 * DT + 1e-6, "rigid {rigid} s, welded {welded} s");
    assert!((rigid - 0.269).abs() < 0.027, "rigid {rigid} s");
}
