//! A free box in each of our engines, built with the contact settings the robot gets:
//! in rapier the robot's world, ground and collider construction
//! ([`rapier::physics_world`], [`rapier::insert_ground`], [`rapier::solid_box`]); in the
//! tree a one-body [`World`] whose contact points are the box's corners, as a link's are.

use super::boxes::{box_corners, BoxRun};
use super::{FidelityError, Sample};
use crate::robot::engine::rapier;
use crate::robot::engine::tree::{Body, ContactPoint, RootJoint, World, WorldParams};
use crate::robot::{Engine, SimConfig};
use rapier3d::glamx::{DQuat, DVec3};
use rapier3d::prelude::{GenericJointBuilder, JointAxesMask, MassProperties, Pose, RigidBodyBuilder, Rotation, Vector};

/// Principal moments of inertia of a uniform box about its centre.
fn box_inertia(half: [f64; 3], mass: f64) -> DVec3 {
    let [a, b, c] = half.map(|h| 2.0 * h);
    DVec3::new(b * b + c * c, a * a + c * c, a * a + b * b) * (mass / 12.0)
}

/// The robot's simulation settings with this box's step, friction, restitution and contact.
fn sim_config(run: &BoxRun) -> SimConfig {
    SimConfig {
        dt: run.dt as f32,
        friction: run.friction as f32,
        restitution: run.restitution as f32,
        contact: run.contact,
        ..SimConfig::default()
    }
}

/// The box's parts: (centre in the box's frame, half extents, mass). One, or two halves
/// stacked along z when `run.welded`.
fn parts(run: &BoxRun) -> Vec<(DVec3, [f64; 3], f64)> {
    let [hx, hy, hz] = run.half;
    if run.welded {
        let half = [hx, hy, hz / 2.0];
        vec![(DVec3::new(0.0, 0.0, -hz / 2.0), half, run.mass / 2.0), (DVec3::new(0.0, 0.0, hz / 2.0), half, run.mass / 2.0)]
    } else {
        vec![(DVec3::ZERO, run.half, run.mass)]
    }
}

/// Simulates `run` in `engine`: one sample before the first step, then one per step.
pub fn simulate(engine: Engine, run: &BoxRun) -> Result<Vec<Sample>, FidelityError> {
    let steps = (run.seconds / run.dt).round() as usize;
    let mut traj = Vec::with_capacity(steps + 1);
    let blow_up = || FidelityError::BlowUp { scenario: run.name.to_string(), engine: engine_name(engine) };
    match engine {
        Engine::Rapier => {
            let cfg = sim_config(run);
            let mut world = rapier::physics_world(&cfg);
            world.gravity = DVec3::from_array(run.gravity).as_vec3();
            rapier::insert_ground(&mut world, &cfg);
            let [x, y, z, w] = run.quat;
            let pose = Pose::from_parts(DVec3::from_array(run.pos).as_vec3(), Rotation::from_xyzw(x as f32, y as f32, z as f32, w as f32));
            let mut bodies = Vec::new();
            for (offset, half, mass) in parts(run) {
                let inertia = box_inertia(half, mass).as_vec3();
                let part = pose * Pose::from_translation(offset.as_vec3());
                // The spin is about the box's centre: a part off the axis also moves.
                let spin = Vector::new(0.0, 0.0, run.spin as f32);
                let linvel = spin.cross(pose.rotation * offset.as_vec3());
                let body = world.insert_body(
                    RigidBodyBuilder::dynamic()
                        .pose(part)
                        .can_sleep(false)
                        .additional_mass_properties(MassProperties::new(Vector::ZERO, mass as f32, inertia))
                        .angvel(spin)
                        .linvel(linvel),
                );
                world.insert_collider(rapier::solid_box(half.map(|h| h as f32), &cfg, rapier::GROUND), Some(body));
                bodies.push((body, offset));
            }
            // The halves welded by a multibody fixed joint: the articulation the robot's
            // driven joints are in (its welded links are compound bodies).
            if let [(lower, low), (upper, up)] = bodies[..] {
                let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_FIXED_AXES)
                    .local_frame1(Pose::from_translation((up - low).as_vec3()))
                    .local_frame2(Pose::IDENTITY)
                    .contacts_enabled(false)
                    .build();
                world.insert_multibody_joint(lower, upper, joint).ok_or_else(blow_up)?;
                // As the robot's multibody: without rapier's default joint damping.
                rapier::clear_multibody_damping(&mut world, lower);
            }
            let body = bodies[0].0;
            for k in 0..=steps {
                if k > 0 {
                    world.step();
                }
                let b = &world.bodies[body];
                let r = *b.rotation();
                let s = Sample::new(k as f64 * run.dt, b.translation().as_dvec3(), DQuat::from_xyzw(r.x as f64, r.y as f64, r.z as f64, r.w as f64), b.linvel().as_dvec3());
                if !s.pos.iter().chain(&s.vel).all(|x| x.is_finite()) {
                    return Err(blow_up());
                }
                traj.push(s);
            }
        }
        Engine::Tree => {
            let parts = parts(run);
            let base = parts[0].0;
            let tree: Vec<Body> = parts
                .iter()
                .enumerate()
                .map(|(k, &(offset, half, mass))| Body {
                    parent: (k > 0).then_some(0),
                    origin: (offset - base, DQuat::IDENTITY),
                    dof: None,
                    axis: DVec3::X,
                    mass,
                    com: DVec3::ZERO,
                    inertia: box_inertia(half, mass),
                    points: box_corners(half).map(|local| ContactPoint { local, radius: 0.0, friction: run.friction }).collect(),
                })
                .collect();
            let params = WorldParams { dt: run.dt, gravity: DVec3::from_array(run.gravity), restitution: run.restitution, contact: run.contact.tree, contact_stiffness_scale: 1.0 };
            let [x, y, z, w] = run.quat;
            let rot = DQuat::from_xyzw(x, y, z, w);
            let mut world = World::new(tree, Vec::new(), RootJoint::Free, params, DVec3::from_array(run.pos) + rot * base, rot, Vec::new()).map_err(FidelityError::Tree)?;
            // The spin about the box's centre moves the root's origin when it is off it.
            let spin = DVec3::Z * run.spin;
            world.set_root_velocity(spin.cross(rot * base), spin);
            for k in 0..=steps {
                if k > 0 {
                    world.step(&[]);
                }
                if !world.is_finite() {
                    return Err(blow_up());
                }
                let (p, r) = world.body_pose(0);
                traj.push(Sample::new(k as f64 * run.dt, p, r, world.body_velocity(0).0));
            }
        }
    }
    Ok(traj)
}

fn engine_name(engine: Engine) -> &'static str {
    match engine {
        Engine::Rapier => "rapier",
        Engine::Tree => "tree",
    }
}
