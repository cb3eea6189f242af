//! Robust GA scoring over engines and randomised worlds: the score is the min (or
//! quantile) of the single-world fitnesses, runs repeat bit for bit, resume, and the
//! servers' evaluation equals this process's.

use cpggym_agents::evaluate::InProcess;
use cpggym_agents::robust::{RobustConfig, RobustEngine, Score};
use cpggym_agents::run::{Run, RunConfig};
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cpggym-robust-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A small arm run whose worlds differ in friction and latency, scored in both engines.
fn config(score: Score) -> RunConfig {
    let mut cfg = RunConfig { preset: "bioloid8-arm".into(), threads: 2, ..RunConfig::default() };
    let env: toml::Table = toml::from_str("episode_seconds = 1.5\nrandomise = { friction = [0.4, 1.2], latency_steps = [0, 4] }\n").unwrap();
    cfg.env = env;
    cfg.ga.population = 4;
    cfg.ga.generations = 2;
    cfg.ga.eval_seed = 3;
    cfg.ga.robust = RobustConfig { engines: vec![RobustEngine::Tree, RobustEngine::Rapier], worlds: 3, score };
    cfg
}

fn genomes(n: usize, len: usize) -> Vec<Vec<f64>> {
    (0..n).map(|i| (0..len).map(|k| ((i * 7 + k * 3) % 11) as f64 / 5.5 - 1.0).collect()).collect()
}

#[test]
fn the_robust_score_is_the_min_or_quantile_of_the_single_world_fitnesses() {
    for score in [Score::Min, Score::Quantile(0.25)] {
        let cfg = config(score);
        let mut robust = cfg.evaluator().unwrap();
        let g = genomes(3, robust.genome_len());
        let got = robust.evaluate(&g).unwrap();
        let seeds = cfg.ga.robust.seeds(cfg.ga.eval_seed);
        for (i, genome) in g.iter().enumerate() {
            let mut single = Vec::new();
            for &engine in &cfg.ga.robust.engines {
                let mut env = cfg.env_config().unwrap();
                env.sim.engine = engine.ours().unwrap();
                let one = InProcess::new(env, cfg.ga.eval_seed, 1).unwrap();
                single.extend(seeds.iter().map(|&s| one.evaluate_at(genome, s).unwrap().reward));
            }
            assert_eq!(single.len(), 6);
            let mut sorted = single.clone();
            sorted.sort_by(f64::total_cmp);
            let want = match score {
                Score::Min => sorted[0],
                // Rank 0.25 · 5 = 1.25: a quarter of the way from the second to the third.
                Score::Quantile(_) => sorted[1] + 0.25 * (sorted[2] - sorted[1]),
            };
            assert_eq!(got[i].fitness, want, "{score:?}, genome {i}: {single:?}");
            assert!(single.iter().any(|&f| f != single[0]), "the worlds must differ for the test to mean anything: {single:?}");
        }
    }
}

/// The checkpoint without wall-clock fields.
fn deterministic_part(dir: &Path) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoint.json")).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("wall_seconds");
    for row in v["history"].as_array_mut().unwrap() {
        row.as_object_mut().unwrap().remove("wall_seconds");
    }
    v
}

#[test]
fn a_robust_run_repeats_bit_for_bit_and_resumes_to_the_same_end() {
    let cfg = config(Score::Quantile(0.25));
    let (a, b, c) = (tmp("a"), tmp("b"), tmp("c"));
    Run::create(&a, cfg.clone()).unwrap().run_to_end().unwrap();
    Run::create(&b, cfg.clone()).unwrap().run_to_end().unwrap();
    assert_eq!(deterministic_part(&a), deterministic_part(&b));
    // Stopped after the initial generation (as a kill after its checkpoint leaves it),
    // then resumed from the folder alone: its config.toml carries [ga.robust].
    drop(Run::create(&c, cfg.clone()).unwrap());
    let text = std::fs::read_to_string(c.join("config.toml")).unwrap();
    assert!(text.contains("[ga.robust]") && text.contains("quantile = 0.25"), "{text}");
    Run::open(&c).unwrap().run_to_end().unwrap();
    assert_eq!(deterministic_part(&c), deterministic_part(&a));
    // best.json shows the genome in every engine and world; its fitness is their quantile.
    let best = cpggym_agents::run::read_best(&a.join("best.json")).unwrap();
    assert_eq!(best.worlds.len(), 6);
    let f: Vec<f64> = best.worlds.iter().map(|w| w.fitness).collect();
    assert_eq!(Score::Quantile(0.25).of(&f), best.fitness);
    assert!(best.worlds.iter().all(|w| (0.4..=1.2).contains(&w.world.friction) && w.world.latency_steps <= 4));
    // Robust scoring changes the run: the plain one differs.
    let plain = tmp("plain");
    let mut p = cfg.clone();
    p.ga.robust = RobustConfig::default();
    Run::create(&plain, p).unwrap().run_to_end().unwrap();
    assert_ne!(deterministic_part(&plain)["fitness"], deterministic_part(&a)["fitness"]);
}

#[test]
fn servers_score_robustly_as_this_process_does() {
    let exe = std::env::current_exe().unwrap();
    let bin = exe.parent().unwrap().parent().unwrap().join("cpggym-server");
    assert!(bin.exists(), "{} not built (cargo test --workspace builds it)", bin.display());
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp://127.0.0.1:{port}");
    let mut server = Command::new(&bin).args(["serve", "--bind", &ep]).spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    let local = config(Score::Min);
    let remote = RunConfig { endpoints: vec![ep], ..local.clone() };
    let got = (|| -> anyhow::Result<_> {
        let mut l = local.evaluator()?;
        let g = genomes(5, l.genome_len());
        Ok((l.evaluate(&g)?, remote.evaluator()?.evaluate(&g)?))
    })();
    let _ = server.kill();
    let _ = server.wait();
    let (l, r) = got.unwrap();
    assert_eq!(l, r);
}

#[test]
fn robust_flags_and_bad_tables_name_their_key() {
    let ga = env!("CARGO_BIN_EXE_cpggym-ga");
    let d = tmp("bad");
    std::fs::create_dir_all(&d).unwrap();
    for (text, key) in [
        ("[ga.robust]\nworlds = 0\n", "ga.robust.worlds"),
        ("[ga.robust]\nscore = { quantile = 2.0 }\n", "ga.robust.score"),
        ("[ga.robust]\nengines = [\"tree\", \"physx\"]\n", "physx"),
        ("[ga.robust]\nworld = 2\n", "world"),
        ("[env.randomise]\nfriction = [1.0, 0.2]\n", "randomise.friction"),
    ] {
        let f = d.join("c.toml");
        std::fs::write(&f, text).unwrap();
        let o = Command::new(ga).arg("evolve").arg("--config").arg(&f).arg("--out").arg(d.join("r")).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(key), "{text:?}: {err}");
    }
    let o = Command::new(ga).args(["evolve", "--out"]).arg(d.join("r")).args(["--robust-score", "max"]).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("ga.robust.score"));
    // The tree has no self-collision: asking for it in a robust engine names both.
    let o = Command::new(ga)
        .args(["evolve", "--out"])
        .arg(d.join("r"))
        .args(["--engine", "rapier", "--robust-engines", "rapier,tree", "--set", "sim.self_collision=true"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("ga.robust.engines") && err.contains("self_collision"), "{err}");
}
