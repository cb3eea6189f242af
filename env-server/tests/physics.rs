//! Physics tests. Each asserts a physical fact that a wrong model would break.

use cpggym_env::robot::{Engine, Robot, RobotModel, ServoParams, SimConfig, SimRobot, Support};
use cpggym_env::env::Fitness;
use cpggym_env::{Env, EnvConfig, Mode};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::math::Vector;
use std::sync::Arc;

fn stand_cfg(support: Support, engine: Engine) -> EnvConfig {
    let mut c = EnvConfig { mode: Mode::Cpg, gain: 0.0, ..Default::default() };
    c.sim.support = support;
    c.sim.engine = engine;
    c
}

/// Runs cpg-mode steps with the given action until the episode ends or `seconds` pass.
fn run(env: &mut Env, action: &[f32], seconds: f64) -> cpggym_env::StepResult {
    let steps = (seconds / env.step_seconds()).round() as usize;
    let mut last = None;
    for _ in 0..steps {
        let r = env.step(action).expect("step");
        let done = r.terminated || r.truncated;
        last = Some(r);
        if done {
            break;
        }
    }
    last.expect("at least one step")
}

#[test]
fn total_mass_matches_the_facts_sheet() {
    let m = RobotModel::bioloid().unwrap();
    assert_eq!(m.joints.len(), 18);
    assert!((m.total_mass() - 1.51).abs() / 1.51 < 0.10, "mass {}", m.total_mass());
    // Servo IDs 1..18, each once, in order.
    let ids: Vec<u8> = m.joints.iter().map(|j| j.servo_id).collect();
    assert_eq!(ids, (1..=18).collect::<Vec<u8>>());
    // Every inertia is the box formula of its single box (torso: composite).
    for l in &m.links[1..] {
        let [x, y, z] = l.boxes[0].size;
        let want = [l.mass / 12.0 * (y * y + z * z), l.mass / 12.0 * (x * x + z * z), l.mass / 12.0 * (x * x + y * y)];
        for (got, want) in [l.inertia.x, l.inertia.y, l.inertia.z].iter().zip(want) {
            assert!((got - want).abs() <= 1e-5 * want.max(1e-9) + 1e-10, "{}: inertia {got} vs {want}", l.name);
        }
    }
}

fn stands_ten_seconds_unsupported_holding_neutral(engine: Engine) {
    let mut env = Env::new(stand_cfg(Support::None, engine)).unwrap();
    env.reset(Some(1)).unwrap();
    let h0 = env.robot().unwrap().torso().position.z;
    let action = vec![0.0; env.action_space().len()];
    let r = run(&mut env, &action, 10.0);
    assert!(!r.terminated, "fell: {:?}", r.info);
    assert!((r.info.time - 10.0).abs() < 1e-6);
    let t = env.robot().unwrap().torso();
    assert!(t.position.z > 0.9 * h0, "height {} of {h0}", t.position.z);
    assert!(t.tilt().to_degrees() < 10.0, "tilt {}°", t.tilt().to_degrees());
    assert!(env.robot().unwrap().foot_contacts() == [true, true]);
}

fn a_hard_push_makes_it_fall_and_the_fall_is_detected(engine: Engine) {
    // The `gait` fitness, whose fall penalty the last reward then carries (a reward is
    // the scored fitness's growth in its period).
    let mut cfg = stand_cfg(Support::None, engine);
    cfg.fitness = Fitness::Gait;
    let mut env = Env::new(cfg).unwrap();
    env.reset(Some(1)).unwrap();
    let action = vec![0.0; env.action_space().len()];
    run(&mut env, &action, 0.5);
    // 0.8 N·s on a 1.5 kg robot: about 0.5 m/s at the torso.
    env.robot_mut().unwrap().push(Vector::new(0.8, 0.0, 0.0));
    let r = run(&mut env, &action, 5.0);
    assert!(r.terminated && r.info.fell, "not detected as a fall: {:?}", r.info);
    assert!(r.info.time < 4.0);
    assert!(r.reward < -0.4, "the fall penalty (0.5) is in the last reward: {}", r.reward);
}

fn a_gentle_push_is_absorbed(engine: Engine) {
    let mut env = Env::new(stand_cfg(Support::None, engine)).unwrap();
    env.reset(Some(1)).unwrap();
    let action = vec![0.0; env.action_space().len()];
    run(&mut env, &action, 0.5);
    env.robot_mut().unwrap().push(Vector::new(0.05, 0.0, 0.0));
    let r = run(&mut env, &action, 3.0);
    assert!(!r.terminated, "fell from a gentle push: {:?}", r.info);
}

fn joints_never_leave_their_limits(engine: Engine) {
    let model = Arc::new(RobotModel::bioloid().unwrap());
    let neutral: Vec<f32> = model.joints.iter().map(|j| j.stand).collect();
    let all: Vec<usize> = (0..18).collect();
    let cfg = SimConfig { support: Support::Fixed, engine, ..Default::default() };
    let mut robot = SimRobot::new(model.clone(), cfg, &all, &neutral).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut q, mut qd) = (vec![0.0; 18], vec![0.0; 18]);
    let mut worst = 0.0f32;
    for k in 0..800 {
        if k % 50 == 0 {
            // Goals far outside the limits, both ways: the servo goal is clamped, and the
            // joint limit holds against the strong "ideal" servo's overshoot.
            let goals: Vec<f32> = (0..18).map(|_| if rng.random::<bool>() { 10.0 } else { -10.0 }).collect();
            robot.set_targets(&goals).unwrap();
        }
        robot.step().unwrap();
        robot.joint_state(&mut q, &mut qd);
        for (j, &x) in model.joints.iter().zip(&q) {
            worst = worst.max(j.lower - x).max(x - j.upper);
        }
    }
    assert!(worst < 0.02, "a joint left its limits by {worst} rad");
}

/// Gravity torque about the right shoulder-pitch axis with the arm at `theta`, the other
/// arm joints at `rest`, by forward kinematics of the model (N·m, positive lifts).
fn arm_gravity_torque(model: &RobotModel, q: &[f32]) -> f32 {
    let poses = model.forward_kinematics(rapier3d::math::Pose::identity(), q);
    let sp = model.joint_index("r_shoulder_pitch").unwrap();
    let axis_x = (poses[model.joints[sp].parent] * model.joints[sp].origin).translation.x;
    let mut tau = 0.0;
    for name in ["r_shoulder", "r_upper_arm", "r_forearm"] {
        let li = model.link_index(name).unwrap();
        let l = &model.links[li];
        let com = poses[li].transform_point(l.com);
        tau += l.mass * 9.81 * (com.x - axis_x);
    }
    tau
}

fn servo_torque_saturates_at_the_configured_limit(engine: Engine) {
    let model = Arc::new(RobotModel::bioloid().unwrap());
    let neutral: Vec<f32> = model.joints.iter().map(|j| j.stand).collect();
    let sp = model.joint_index("r_shoulder_pitch").unwrap();
    // The arm straight forward needs ~0.1 N·m. A 0.05 N·m servo cannot lift it: it stops
    // where gravity's torque equals its limit. A 1.5 N·m one gets there.
    let mut q = neutral.clone();
    let lift = |theta: f32, q: &mut Vec<f32>| {
        q[sp] = theta;
        arm_gravity_torque(&model, q)
    };
    let full = lift(1.5, &mut q);
    assert!(full > 0.07 && full < 0.2, "arm torque at 1.5 rad: {full}");
    for (limit, expect_reach) in [(0.05f32, false), (1.5, true)] {
        let servo = ServoParams { torque_limit: limit, ..ServoParams::ax12a() };
        let cfg = SimConfig { support: Support::Fixed, servo, engine, ..Default::default() };
        let mut robot = SimRobot::new(model.clone(), cfg, &[sp], &neutral).unwrap();
        robot.set_targets(&[1.5]).unwrap();
        for _ in 0..1000 {
            robot.step().unwrap();
        }
        let (mut a, mut v) = ([0.0], [0.0]);
        robot.joint_state(&mut a, &mut v);
        if expect_reach {
            assert!((a[0] - 1.5).abs() < 0.05, "strong servo stopped at {}", a[0]);
        } else {
            // Bisection on the model's statics for where gravity's torque equals the limit.
            let (mut lo, mut hi) = (0.0f32, 1.5f32);
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                if lift(mid, &mut q) < limit { lo = mid } else { hi = mid }
            }
            assert!((a[0] - lo).abs() < 0.06, "weak servo at {} rad, statics say {lo} rad", a[0]);
            assert!(a[0] < 1.2);
        }
    }
}

fn servo_speed_is_limited(engine: Engine) {
    let model = Arc::new(RobotModel::bioloid().unwrap());
    let neutral: Vec<f32> = model.joints.iter().map(|j| j.stand).collect();
    let sp = model.joint_index("r_shoulder_pitch").unwrap();
    let cfg = SimConfig { support: Support::Fixed, engine, ..Default::default() };
    let mut robot = SimRobot::new(model, cfg, &[sp], &neutral).unwrap();
    robot.set_targets(&[1.5]).unwrap();
    let (mut a, mut v) = ([0.0], [0.0]);
    let mut top = 0.0f32;
    for _ in 0..200 {
        robot.step().unwrap();
        robot.joint_state(&mut a, &mut v);
        top = top.max(v[0].abs());
    }
    assert!(top <= 6.2 * 1.1, "peak joint speed {top} rad/s above the AX-12A's 6.2");
    assert!(top > 3.0, "peak joint speed {top} rad/s: the servo barely moved");
}

fn random_genome_env(preset: &str, seed: u64, seconds: f64, engine: Engine) -> (Env, Vec<f32>) {
    let mut cfg = EnvConfig::preset(preset).unwrap();
    cfg.sim.engine = engine;
    cfg.genome = cpggym_env::cpg::GenomeKind::Full;
    cfg.episode_seconds = seconds;
    cfg.stop_on_fall = true;
    let env = Env::new(cfg).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let genome = (0..env.action_space().len()).map(|_| rng.random_range(-1.0..=1.0)).collect();
    (env, genome)
}

fn rods4_catch_every_random_genome(engine: Engine) {
    for seed in 0..4 {
        let (mut env, genome) = random_genome_env("bioloid18-rods4", seed, 8.0, engine);
        env.reset(Some(seed)).unwrap();
        let r = env.step(&genome).unwrap();
        assert!(!r.info.fell, "seed {seed}: fell with rods4: {:?}", r.info.summary);
        assert!(r.info.error.is_none());
    }
}

fn without_support_random_genomes_mostly_fall(engine: Engine) {
    // The rods test above means something only if the same genomes do fall without them.
    let mut falls = 0;
    for seed in 0..4 {
        let (mut env, genome) = random_genome_env("bioloid18-free", seed, 8.0, engine);
        env.reset(Some(seed)).unwrap();
        falls += env.step(&genome).unwrap().info.fell as usize;
    }
    assert!(falls >= 2, "only {falls} of 4 random genomes fell unsupported");
}

fn arm_keeps_the_torso_in_the_sagittal_plane(engine: Engine) {
    for preset in ["bioloid8-arm", "bioloid18-arm"] {
        let (mut env, genome) = random_genome_env(preset, 3, 5.0, engine);
        env.reset(Some(3)).unwrap();
        let y0 = env.robot().unwrap().torso().position.y;
        let r = env.step(&genome).unwrap();
        let t = env.robot().unwrap().torso();
        let up = t.rotation * Vector::Z;
        let fwd = t.rotation * Vector::X;
        assert!((t.position.y - y0).abs() < 1e-4, "{preset}: lateral drift {}", t.position.y - y0);
        assert!(up.y.abs() < 1e-4, "{preset}: roll {}", up.y);
        assert!(fwd.y.abs() < 1e-4, "{preset}: yaw {}", fwd.y);
        assert!(r.info.summary.max_forward.abs() + (r.info.summary.min_height - r.info.summary.start_height).abs() > 1e-4,
            "{preset}: forward and vertical motion must stay free");
    }
}

fn physics_blow_up_ends_the_episode_with_an_error(engine: Engine) {
    let mut env = Env::new(stand_cfg(Support::None, engine)).unwrap();
    env.reset(Some(0)).unwrap();
    env.robot_mut().unwrap().push(Vector::new(f32::NAN, 0.0, 0.0));
    let action = vec![0.0; env.action_space().len()];
    let r = env.step(&action).unwrap();
    assert!(r.terminated);
    let err = r.info.error.expect("error reported in info");
    assert!(err.contains("non-finite") || err.contains("blow-up"), "{err}");
    assert!(r.obs.iter().all(|x| x.is_finite()), "observation must stay finite");
    assert!(r.reward.is_finite());
    // In gait mode an errored episode scores at most 0.
    let mut g = EnvConfig { gain: 0.0, ..Default::default() };
    g.sim.engine = engine;
    g.episode_seconds = 1.0;
    let mut genv = Env::new(g).unwrap();
    genv.reset(Some(0)).unwrap();
    genv.robot_mut().unwrap().push(Vector::new(f32::NAN, 0.0, 0.0));
    let gr = genv.step(&vec![0.0; genv.action_space().len()]).unwrap();
    assert!(gr.info.error.is_some() && gr.reward <= 0.0 && gr.info.fitness == Some(gr.reward));
    // The env is still usable.
    env.reset(Some(0)).unwrap();
    assert!(!env.step(&action).unwrap().terminated);
}

fn same_seed_and_config_give_the_same_bits(engine: Engine) {
    let run = || {
        let (mut env, genome) = random_genome_env("bioloid18-free", 5, 3.0, engine);
        env.reset(Some(5)).unwrap();
        let r = env.step(&genome).unwrap();
        (r.reward.to_bits(), r.obs.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), r.info.summary.final_forward.to_bits(), r.info.sim_steps)
    };
    assert_eq!(run(), run());
}

/// Every physical fact above holds in both engines.
macro_rules! in_each_engine {
    ($($name:ident),* $(,)?) => {
        mod rapier {
            use super::*;
            $(#[test] fn $name() { super::$name(Engine::Rapier) })*
        }
        mod tree {
            use super::*;
            $(#[test] fn $name() { super::$name(Engine::Tree) })*
        }
    };
}

in_each_engine!(same_seed_and_config_give_the_same_bits, stands_ten_seconds_unsupported_holding_neutral, a_hard_push_makes_it_fall_and_the_fall_is_detected, a_gentle_push_is_absorbed, joints_never_leave_their_limits, servo_torque_saturates_at_the_configured_limit, servo_speed_is_limited, rods4_catch_every_random_genome, without_support_random_genomes_mostly_fall, arm_keeps_the_torso_in_the_sagittal_plane, physics_blow_up_ends_the_episode_with_an_error);

/// The two engines are the same robot: on the fixed stand (the torso held at its
/// standing height, the soles at most brushing the ground) the same CPG drive gives the
/// same joint trajectories to within rapier's own time-step error (docs/benchmarks.md:
/// 0.028 rad against rapier at 1 kHz), and standing free both settle at the same height.
#[test]
fn the_engines_agree_where_there_are_no_contacts() {
    let traj = |engine: Engine| {
        let mut c = EnvConfig { dof: 18, gain: 0.4, mode: Mode::Cpg, stop_on_fall: false, episode_seconds: 3.0, ..Default::default() };
        c.sim.support = Support::Fixed;
        c.sim.engine = engine;
        let mut env = Env::new(c).unwrap();
        env.reset(Some(0)).unwrap();
        let action = vec![0.0; env.action_space().len()];
        let mut q = Vec::new();
        loop {
            let r = env.step(&action).unwrap();
            q.extend_from_slice(&r.obs[..18]);
            if r.terminated || r.truncated {
                break;
            }
        }
        q
    };
    let (a, b) = (traj(Engine::Rapier), traj(Engine::Tree));
    assert_eq!(a.len(), b.len());
    let rms = (a.iter().zip(&b).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
    let spread = (a.iter().map(|x| (*x as f64).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
    // Measured: 0.007 rad; both engines share the 1/200-s step error here.
    assert!(rms < 0.02, "joint trajectories differ by {rms} rad RMS");
    assert!(spread > 0.2, "the joints barely moved ({spread} rad RMS): the comparison would be vacuous");

    let height = |engine: Engine| {
        let mut env = Env::new(stand_cfg(Support::None, engine)).unwrap();
        env.reset(Some(1)).unwrap();
        let action = vec![0.0; env.action_space().len()];
        run(&mut env, &action, 2.0);
        env.robot().unwrap().torso().position.z
    };
    let (hr, ht) = (height(Engine::Rapier), height(Engine::Tree));
    assert!((hr - ht).abs() < 0.0005, "standing heights {hr} and {ht} m");
}

/// With 8 driven joints the other ten are welded: in rapier their links ride as boxes of
/// their parent's compound body, in the tree as welded children. On the fixed stand every
/// link is in the same place in both engines at the start, and the arms (a driven shoulder
/// carrying two welded links, which never reach the ground) and the welded hip links still
/// are after two seconds of driven motion; the legs meet the ground, where the engines'
/// contact models part.
/// The robot servoed to its stand pose, pitched `past` (rad) beyond the pitch at which its
/// centre of mass is above its toe edges: seconds until the torso has pitched 20° further.
fn servoed_toe_fall(engine: Engine, past: f64) -> f64 {
    use cpggym_env::fidelity::robot::{stand_angles, ToeGeometry};
    let model = Arc::new(RobotModel::bioloid().unwrap());
    let toe = ToeGeometry::measure(&model);
    let cfg = SimConfig { engine, start_pitch: Some((toe.balance_pitch + past) as f32), ..SimConfig::default() };
    let all: Vec<usize> = (0..model.joints.len()).collect();
    let mut robot = SimRobot::new(model.clone(), cfg, &all, &stand_angles(&model)).unwrap();
    let tilt = |r: &SimRobot| (r.torso().rotation * Vector::Z).z.clamp(-1.0, 1.0).acos();
    let read = tilt(&robot) + 20f32.to_radians();
    for _ in 0..600 {
        robot.step().unwrap();
        if tilt(&robot) >= read {
            return robot.time();
        }
    }
    f64::INFINITY
}

#[test]
fn the_servoed_robot_falls_over_its_toes_alike_in_rapier_and_the_tree() {
    // Every joint a servoed multibody joint in rapier. With rapier's default damping on the
    // multibody's free root (cleared since) rapier fell 12 % late at 3° (0.475 s against
    // 0.425 s) and 9 % at 6°; now both engines give the same step.
    for past_deg in [3.0f64, 6.0] {
        let (rapier, tree) = (servoed_toe_fall(Engine::Rapier, past_deg.to_radians()), servoed_toe_fall(Engine::Tree, past_deg.to_radians()));
        assert!(tree.is_finite(), "the tree's robot did not fall at {past_deg}°");
        assert!((rapier - tree).abs() <= 0.05 * tree, "{past_deg}°: rapier {rapier} s, tree {tree} s");
    }
}

#[test]
fn welded_links_are_where_the_tree_puts_them() {
    let model = Arc::new(RobotModel::bioloid().unwrap());
    let neutral: Vec<f32> = model.joints.iter().map(|j| j.stand).collect();
    let joint = |n: &str| model.joints.iter().position(|j| j.name == n).unwrap_or_else(|| panic!("no joint {n}"));
    let driven: Vec<usize> = ["r_hip_pitch", "l_hip_pitch", "r_knee", "l_knee", "r_ankle_pitch", "l_ankle_pitch", "r_shoulder_pitch", "l_shoulder_pitch"].map(joint).to_vec();
    let poses = |engine: Engine, steps: usize| {
        let cfg = SimConfig { support: Support::Fixed, engine, ..Default::default() };
        let mut robot = SimRobot::new(model.clone(), cfg, &driven, &neutral).unwrap();
        for k in 0..steps {
            let goals: Vec<f32> = driven.iter().enumerate().map(|(i, &j)| neutral[j] + 0.5 * ((k as f32) * 0.02 + i as f32).sin()).collect();
            robot.set_targets(&goals).unwrap();
            robot.step().unwrap();
        }
        (0..model.links.len()).map(|li| robot.link_pose(li).unwrap()).collect::<Vec<_>>()
    };
    let airborne = ["torso", "r_shoulder", "r_upper_arm", "r_forearm", "l_shoulder", "l_upper_arm", "l_forearm", "r_hip_yaw_link", "r_hip_roll_link", "l_hip_yaw_link", "l_hip_roll_link"];
    let mut moved = 0.0f32;
    for steps in [0, 400] {
        let (r, t) = (poses(Engine::Rapier, steps), poses(Engine::Tree, steps));
        let start = poses(Engine::Tree, 0);
        for (li, (a, b)) in r.iter().zip(&t).enumerate() {
            let name = model.links[li].name.as_str();
            if steps > 0 && !airborne.contains(&name) {
                continue;
            }
            let (d, angle) = ((a.translation - b.translation).length(), a.rotation.angle_between(b.rotation));
            moved = moved.max(b.rotation.angle_between(start[li].rotation));
            // Measured: under 1e-7 m and 0.0012 rad (f32 rounding of the same frames).
            assert!(d < 1e-4 && angle < 0.01, "after {steps} steps link {name} is {d} m and {angle} rad apart");
        }
    }
    assert!(moved > 0.3, "the arms barely moved ({moved} rad): the comparison would be vacuous");
}
