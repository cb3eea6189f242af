//! The environment API: spaces, modes, errors, rewards, configs and determinism.

use cpggym_env::env::{EnvConfig, Fitness, Mode, PRESETS};
use cpggym_env::{Env, EnvError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn quick(mode: Mode, dof: usize, preset: &str) -> Env {
    let mut c = EnvConfig::preset(preset).unwrap();
    c.mode = mode;
    c.dof = dof;
    c.episode_seconds = 1.0;
    Env::new(c).unwrap()
}

fn random_action(env: &Env, rng: &mut ChaCha8Rng) -> Vec<f32> {
    (0..env.action_space().len()).map(|_| rng.random_range(-1.0..=1.0)).collect()
}

#[test]
fn spaces_have_the_documented_sizes() {
    let g18 = quick(Mode::Gait, 18, "bioloid18-rods4");
    assert_eq!(g18.action_space().len(), 18 * 17);
    assert_eq!(g18.observation_space().len(), 18 * 2 + 3 + 3 + 3 + 1 + 2 + 4 * 18);
    let mut c = EnvConfig::preset("bioloid8-arm").unwrap();
    c.genome = cpggym_env::cpg::GenomeKind::Full;
    let g8 = Env::new(c).unwrap();
    assert_eq!(g8.action_space().len(), 8 * 7 + 6 * 8);
    assert_eq!(g8.genome_layout().names().len(), g8.action_space().len());
    assert_eq!(g8.action_names()[0], "a[0][1]");
    assert_eq!(g8.joint_names(), cpggym_env::env::EIGHT_DOF.to_vec());
    let c18 = quick(Mode::Cpg, 18, "bioloid18-rods4");
    assert_eq!(c18.action_space().len(), 54);
    assert_eq!(c18.action_names()[..3], ["amplitude.r_shoulder_pitch", "frequency.r_shoulder_pitch", "offset.r_shoulder_pitch"]);
    assert!((c18.step_seconds() - 0.05).abs() < 1e-6);
    let names = &c18.observation_layout().names;
    assert_eq!(names[0], "q.r_shoulder_pitch");
    assert_eq!(names[36], "gravity.x");
    assert_eq!(names[45], "height");
}

#[test]
fn observations_stay_inside_their_space() {
    let mut env = quick(Mode::Cpg, 18, "bioloid18-free");
    let space = env.observation_space();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut obs = env.reset(Some(5)).unwrap();
    for _ in 0..20 {
        for (i, x) in obs.iter().enumerate() {
            assert!(*x >= space.low[i] && *x <= space.high[i], "obs[{i}] = {x} outside [{}, {}]", space.low[i], space.high[i]);
        }
        let a = random_action(&env, &mut rng);
        let r = env.step(&a).unwrap();
        obs = r.obs;
        if r.terminated || r.truncated {
            break;
        }
    }
    // Upright at reset: gravity points down the body's z.
    let o = env.reset(None).unwrap();
    assert!((o[38] + 1.0).abs() < 1e-3, "gravity.z at reset {}", o[38]);
}

#[test]
fn api_misuse_is_an_error_and_harmless() {
    let mut env = quick(Mode::Gait, 8, "bioloid8-arm");
    let n = env.action_space().len();
    assert!(matches!(env.step(&vec![0.0; n]), Err(EnvError::NotReset)));
    env.reset(Some(0)).unwrap();
    assert!(matches!(env.step(&vec![0.0; n + 1]), Err(EnvError::BadAction(_))));
    let mut nan = vec![0.0; n];
    nan[3] = f32::NAN;
    let e = env.step(&nan).unwrap_err().to_string();
    assert!(e.contains("element 3") && e.contains("not finite"), "{e}");
    let mut inf = vec![0.0; n];
    inf[0] = f32::INFINITY;
    assert!(matches!(env.step(&inf), Err(EnvError::BadAction(_))));
    // After the errors the env still works.
    let r = env.step(&vec![0.0; n]).unwrap();
    assert!(r.terminated && !r.truncated);
    assert!(matches!(env.step(&vec![0.0; n]), Err(EnvError::EpisodeOver)));
    env.close();
    assert!(matches!(env.step(&vec![0.0; n]), Err(EnvError::NotReset)));
    env.reset(None).unwrap();
    assert!(env.step(&vec![0.0; n]).is_ok());
}

#[test]
fn gait_mode_returns_the_fitness_and_reevaluation_is_identical() {
    let mut env = quick(Mode::Gait, 8, "bioloid8-arm");
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let genome = random_action(&env, &mut rng);
    env.reset(Some(1)).unwrap();
    let a = env.step(&genome).unwrap();
    assert_eq!(Some(a.reward), a.info.fitness);
    assert_eq!(a.info.fitness_name, "distance_x_min_height");
    let s = &a.info.summary;
    assert_eq!(a.reward, s.max_forward * s.min_height);
    // The elitism guarantee: the same genome from the same reset scores the same bits.
    env.reset(Some(1)).unwrap();
    let b = env.step(&genome).unwrap();
    assert_eq!(a.reward.to_bits(), b.reward.to_bits());
    assert_eq!(a.obs, b.obs);
}

/// Runs one cpg-mode episode of random actions; the sum of its rewards, its fitness, whether it fell, and its steps.
fn cpg_episode(preset: &str, fitness: Fitness, seconds: f64, seed: u64) -> (f64, f64, bool, usize) {
    let mut c = EnvConfig::preset(preset).unwrap();
    c.mode = Mode::Cpg;
    c.fitness = fitness;
    c.episode_seconds = seconds;
    let mut env = Env::new(c).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    env.reset(Some(seed)).unwrap();
    let mut total = 0.0;
    let mut steps = 0;
    loop {
        let a = random_action(&env, &mut rng);
        let r = env.step(&a).unwrap();
        total += r.reward;
        steps += 1;
        if r.terminated || r.truncated {
            let f = r.info.fitness.expect("fitness at episode end");
            return (total, f, r.info.fell, steps);
        }
        assert!(r.info.fitness.is_none());
    }
}

#[test]
fn cpg_rewards_add_up_to_the_scored_fitness_whichever_it_is() {
    for fitness in [Fitness::DistanceXMinHeight, Fitness::ForwardDistance, Fitness::Gait] {
        let (total, f, fell, steps) = cpg_episode("bioloid18-rods4", fitness, 1.5, 2);
        assert!(!fell, "rods4 should hold it up");
        assert_eq!(steps, 30);
        assert!((total - f).abs() < 1e-9, "{fitness:?}: sum of rewards {total} vs fitness {f}");
        assert!(f != 0.0, "{fitness:?}: a fitness of exactly 0 would not test the sum");
        // A fall ends the episode early and its penalty is in the last reward.
        let (total, f, fell, steps) = cpg_episode("bioloid18-free", fitness, 4.0, 5);
        assert!(fell && steps < 80, "the free robot under random actions should fall within 4 s");
        assert!((total - f).abs() < 1e-9, "{fitness:?} with a fall: sum of rewards {total} vs fitness {f}");
    }
}

#[test]
fn same_seed_and_actions_give_identical_bits_and_noise_follows_the_seed() {
    let run = |seed: u64, noise: f64| -> Vec<Vec<f32>> {
        let mut c = EnvConfig::preset("bioloid18-free").unwrap();
        c.mode = Mode::Cpg;
        c.reset_noise = noise;
        let mut env = Env::new(c).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(100);
        let mut out = vec![env.reset(Some(seed)).unwrap()];
        for _ in 0..10 {
            let a = random_action(&env, &mut rng);
            out.push(env.step(&a).unwrap().obs);
        }
        out
    };
    let bits = |v: Vec<Vec<f32>>| v.into_iter().flatten().map(f32::to_bits).collect::<Vec<_>>();
    assert_eq!(bits(run(1, 0.0)), bits(run(1, 0.0)));
    assert_eq!(bits(run(1, 0.02)), bits(run(1, 0.02)));
    assert_ne!(bits(run(1, 0.02)), bits(run(2, 0.02)));
    assert_eq!(bits(run(1, 0.0)), bits(run(2, 0.0)), "without noise the seed has nothing to change");
}

#[test]
fn same_bits_across_processes() {
    let exe = env!("CARGO_BIN_EXE_cpggym-server");
    let go = || {
        let out = std::process::Command::new(exe)
            .args(["rollout", "--preset", "bioloid18-free", "--set", "mode=\"cpg\"", "--set", "reset_noise=0.01", "--seed", "4", "--steps", "15"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        // Timings differ between runs; everything the simulation produced must not.
        (v["digest"].clone(), v["reward_sum"].as_f64().unwrap().to_bits(), v["steps"].clone())
    };
    let (a, b) = (go(), go());
    assert!(a.0.is_string());
    assert_eq!(a, b);
}

#[test]
fn presets_load_and_mean_what_they_say() {
    use cpggym_env::robot::Support;
    let want = [("bioloid18-free", 18, Support::None), ("bioloid18-rods4", 18, Support::Rods4), ("bioloid18-rods2", 18, Support::Rods2), ("bioloid8-arm", 8, Support::Arm), ("bioloid18-arm", 18, Support::Arm)];
    assert_eq!(PRESETS.len(), want.len());
    for (name, dof, support) in want {
        let c = EnvConfig::preset(name).unwrap();
        assert_eq!((c.dof, c.sim.support), (dof, support), "{name}");
        assert_eq!(c.episode_seconds, 20.0);
        Env::new(c).unwrap();
    }
    let e = EnvConfig::preset("bioloid3-moon").unwrap_err();
    assert_eq!(e.key, "preset");
    assert!(e.reason.contains("bioloid8-arm"), "{e}");
}

#[test]
fn config_errors_name_the_key() {
    // A document that does not fit the typed config: toml's message names the key.
    for (doc, named) in [("dofs = 8", "dofs"), ("[sim]\nfrictoin = 1.0", "frictoin"), ("fitness = \"fastest\"", "fastest")] {
        let e = EnvConfig::from_toml(doc).unwrap_err();
        assert!(e.to_string().contains(named), "{doc}: {e}");
    }
    // A value out of range: the error carries its key.
    for (doc, key) in [("dof = 7", "dof"), ("[sim]\ndt = -1.0", "sim.dt"), ("[sim.servo]\nstiffness = -1.0", "sim.servo"), ("control_hz = 0.0", "control_hz")] {
        let e = EnvConfig::from_toml(doc).unwrap_err();
        assert_eq!(e.key, key, "{doc}: {e}");
        assert!(e.to_string().starts_with(key), "{e}");
    }
    let base = EnvConfig::default();
    let mut t = toml::Table::new();
    t.insert("episode_secs".into(), toml::Value::Float(3.0));
    let e = base.with_overrides(&t).unwrap_err();
    assert_eq!((e.key.as_str(), e.reason.as_str()), ("episode_secs", "unknown config key"));
    let e = cpggym_env::env::config::parse_overrides(&["gain".to_string()]).unwrap_err();
    assert_eq!(e.key, "gain");
}

#[test]
fn overrides_accept_the_kwargs_users_type() {
    let t: toml::Table = toml::from_str(
        r#"preset = "bioloid8-arm"
        servo = "ideal"
        friction = 0.7
        support = "rods4"
        episode_seconds = 5
        tonic = { level = 1.0, amplitude = 0.3, frequency = 1.2 }
        "sim.dt" = 0.01"#,
    )
    .unwrap();
    let c = EnvConfig::default().with_overrides(&t).unwrap();
    assert_eq!(c.dof, 8);
    assert_eq!(c.sim.servo, cpggym_env::robot::ServoParams::ideal());
    assert_eq!(c.sim.friction, 0.7);
    assert_eq!(c.sim.support, cpggym_env::robot::Support::Rods4);
    assert_eq!(c.episode_seconds, 5.0);
    assert_eq!(c.tonic.amplitude, 0.3);
    assert_eq!(c.sim.dt, 0.01);
    let bad: toml::Table = toml::from_str("servo = \"bouncy\"").unwrap();
    let e = EnvConfig::default().with_overrides(&bad).unwrap_err();
    assert_eq!(e.key, "servo");
    assert!(e.reason.contains("bouncy"), "{e}");
}

#[test]
fn a_nested_table_is_merged_into_the_one_it_lands_in_key_by_key() {
    // As a run config's `[env.sim.contact.tree]` arrives: the rest of `sim`, the preset's
    // rods among it, stays.
    let t: toml::Table = toml::from_str("preset = \"bioloid18-rods4\"\n[sim.contact.tree]\nfriction = \"points\"\nsweeps = 12\n[randomise]\nfriction = [0.9, 1.1]\n").unwrap();
    let c = EnvConfig::default().with_overrides(&t).unwrap();
    assert_eq!(c.sim.support, cpggym_env::robot::Support::Rods4);
    assert_eq!(c.sim.contact.tree.friction, cpggym_env::robot::engine::contact::TreeFriction::Points);
    assert_eq!(c.sim.contact.tree.sweeps, 12);
    assert_eq!(c.sim.contact.tree.baumgarte, 0.2);
    assert_eq!(c.randomise.friction, Some([0.9, 1.1]));
    // A key deep in a table is checked as its dotted name would be, and named so.
    let bad: toml::Table = toml::from_str("[sim.contact.tree]\nsweep = 12\n").unwrap();
    let e = EnvConfig::default().with_overrides(&bad).unwrap_err();
    assert_eq!((e.key.as_str(), e.reason.as_str()), ("sim.contact.tree.sweep", "unknown config key"));
    let bad: toml::Table = toml::from_str("[randomise]\nfrictions = [0.9, 1.1]\n").unwrap();
    assert_eq!(EnvConfig::default().with_overrides(&bad).unwrap_err().key, "randomise.frictions");
}

#[test]
fn fitness_functions_follow_their_definitions() {
    use cpggym_env::env::{EpisodeSummary, GaitWeights};
    let s = EpisodeSummary {
        duration: 20.0,
        max_forward: 1.2,
        final_forward: 1.0,
        min_height: 0.25,
        start_height: 0.29,
        tilt_integral: 2.0,
        energy: 10.0,
        contact_right: 12.0,
        contact_left: 8.0,
        ..Default::default()
    };
    let w = GaitWeights::default();
    assert_eq!(Fitness::DistanceXMinHeight.evaluate(&s, &w), 1.2 * 0.25);
    assert_eq!(Fitness::ForwardDistance.evaluate(&s, &w), 1.0);
    assert!((s.asymmetry() - 0.2).abs() < 1e-12);
    let gait = 1.0 - w.tilt * 2.0 - w.asymmetry * 0.2 - w.energy * 10.0;
    assert!((Fitness::Gait.evaluate(&s, &w) - gait).abs() < 1e-12);
    let fell = EpisodeSummary { fell: true, ..s.clone() };
    assert!((Fitness::Gait.evaluate(&s, &w) - Fitness::Gait.evaluate(&fell, &w) - w.fall).abs() < 1e-12);
    // A one-legged gait scores below a symmetric one with the same progress.
    let one_leg = EpisodeSummary { contact_right: 20.0, contact_left: 0.0, ..s.clone() };
    assert!(Fitness::Gait.evaluate(&one_leg, &w) < Fitness::Gait.evaluate(&s, &w));
}

#[test]
fn a_recorded_config_from_before_the_patch_default_replays_on_the_points_it_ran_on() {
    use cpggym_env::robot::engine::contact::TreeFriction;
    // A best.json's env_config is the whole config written out; one from before the key
    // existed has a `[sim.contact.tree]` table without it, or no contact table at all.
    let mut old = toml::Table::try_from(EnvConfig::default()).unwrap();
    let tree = old["sim"]["contact"]["tree"].as_table().unwrap().clone();
    let mut without = tree.clone();
    without.remove("friction");
    old["sim"].as_table_mut().unwrap()["contact"].as_table_mut().unwrap().insert("tree".into(), toml::Value::Table(without));
    let text = toml::to_string(&old).unwrap();
    assert_eq!(EnvConfig::from_recorded_toml(&text).unwrap().sim.contact.tree.friction, TreeFriction::Points);
    // Read as a user's config, the same text takes today's default.
    assert_eq!(EnvConfig::from_toml(&text).unwrap().sim.contact.tree.friction, TreeFriction::Patch);
    old["sim"].as_table_mut().unwrap().remove("contact");
    let text = toml::to_string(&old).unwrap();
    assert_eq!(EnvConfig::from_recorded_toml(&text).unwrap().sim.contact.tree.friction, TreeFriction::Points);
    // A recording that names its friction keeps it, and a bad one is still an error.
    let now = toml::to_string(&EnvConfig::default()).unwrap();
    assert_eq!(EnvConfig::from_recorded_toml(&now).unwrap().sim.contact.tree.friction, TreeFriction::Patch);
    let bad = now.replace("friction = \"patch\"", "friction = \"patches\"");
    assert!(EnvConfig::from_recorded_toml(&bad).unwrap_err().to_string().contains("patches"));
    assert!(EnvConfig::from_recorded_toml("dof = 18\n[sim]\ncontact = 3\n").is_err());
}
