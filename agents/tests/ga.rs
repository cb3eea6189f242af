//! The GA: elitism that holds, determinism across thread counts, kill-and-resume
//! equality, remote equals in-process, and config errors that name the key.

use std::path::{Path, PathBuf};
use std::process::Command;

fn ga() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cpggym-ga"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cpggym-ga-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const SMALL: &[&str] = &["--preset", "bioloid8-arm", "--population", "8", "--set", "episode_seconds=1.5"];

fn evolve(out: &Path, generations: usize, extra: &[&str]) -> std::process::Output {
    let o = ga().arg("evolve").arg("--out").arg(out).args(SMALL).args(["--generations", &generations.to_string()]).args(extra).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    o
}

/// The checkpoint without wall-clock fields, which legitimately differ between runs.
fn deterministic_part(dir: &Path) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoint.json")).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("wall_seconds");
    for row in v["history"].as_array_mut().unwrap() {
        row.as_object_mut().unwrap().remove("wall_seconds");
    }
    v
}

fn history(dir: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(dir.join("history.csv")).unwrap().lines().skip(1).map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect()
}

#[test]
fn best_fitness_never_decreases_and_outputs_are_written() {
    let d = tmp("elitism");
    evolve(&d, 6, &[]);
    let h = history(&d);
    assert_eq!(h.len(), 7);
    for w in h.windows(2) {
        assert!(w[1][1] >= w[0][1], "best fell from {} to {}", w[0][1], w[1][1]);
    }
    for row in &h {
        assert!(row[3] <= row[2] && row[2] <= row[1], "worst <= mean <= best");
    }
    for f in ["best.json", "config.toml", "checkpoint.json", "fitness.svg"] {
        assert!(d.join(f).exists(), "{f} missing");
    }
    let best: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("best.json")).unwrap()).unwrap();
    assert_eq!(best["genome"].as_array().unwrap().len(), best["names"].as_array().unwrap().len());
    assert_eq!(best["fitness"].as_f64().unwrap(), h.last().unwrap()[1]);
    assert!(std::fs::read_to_string(d.join("fitness.svg")).unwrap().contains("<svg"));
    // Replay reproduces the recorded fitness.
    let o = ga().arg("replay").arg(d.join("best.json")).arg("--csv").arg(d.join("t.csv")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains(&format!("{:.5}", best["fitness"].as_f64().unwrap())), "{text}");
    let csv = std::fs::read_to_string(d.join("t.csv")).unwrap();
    assert!(csv.starts_with("t,x,y,z,qw,qx,qy,qz,r_shoulder_pitch"));
    // The commanded goals ride along, for replaying the gait in another engine.
    let header = csv.lines().next().unwrap();
    assert!(header.contains(",cmd_r_shoulder_pitch,") && header.split(',').count() == 8 + 2 * 8, "{header}");
    assert!(csv.lines().count() > 100);
}

#[test]
fn same_config_and_seed_give_the_same_run_whatever_the_threads() {
    let (a, b) = (tmp("t1"), tmp("t2"));
    evolve(&a, 3, &["--threads", "1"]);
    evolve(&b, 3, &["--threads", "2"]);
    assert_eq!(deterministic_part(&a), deterministic_part(&b));
    let c = tmp("seed");
    evolve(&c, 3, &["--threads", "2", "--seed", "1"]);
    assert_ne!(deterministic_part(&a), deterministic_part(&c), "another seed must give another run");
}

#[test]
fn a_run_killed_at_any_moment_resumes_to_the_same_end() {
    let whole = tmp("whole");
    evolve(&whole, 5, &[]);
    let want = deterministic_part(&whole);
    for (k, delay_ms) in [150u64, 450, 900].into_iter().enumerate() {
        let d = tmp(&format!("killed{k}"));
        let mut child = ga().arg("evolve").arg("--out").arg(&d).args(SMALL).args(["--generations", "5"]).spawn().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        if !d.join("checkpoint.json").exists() {
            // Killed before the first generation was saved: the run never started.
            evolve(&d, 5, &[]);
        } else {
            let o = ga().arg("resume").arg(&d).output().unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        }
        assert_eq!(deterministic_part(&d), want, "kill after {delay_ms} ms");
    }
}

#[test]
fn bad_configs_get_messages_naming_the_key() {
    let d = tmp("badcfg");
    std::fs::create_dir_all(&d).unwrap();
    let cases = [
        ("[ga]\npopulaton = 10\n", "populaton"),
        ("[ga]\npopulation = 1\n", "ga.population"),
        ("[ga]\ntournament_p = 1.5\n", "ga.tournament_p"),
        ("preset = \"bioloid99\"\n", "bioloid99"),
        ("[env]\nepisode_secs = 3\n", "episode_secs"),
        ("thread = 2\n", "thread"),
    ];
    for (text, key) in cases {
        let f = d.join("c.toml");
        std::fs::write(&f, text).unwrap();
        let o = ga().arg("evolve").arg("--config").arg(&f).arg("--out").arg(d.join("r")).output().unwrap();
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(key), "config {text:?}: error does not name `{key}`: {err}");
    }
    let o = ga().args(["evolve", "--out"]).arg(d.join("r")).args(["--set", "dof"]).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("KEY=VALUE"));
    // A folder with a run in it is not overwritten.
    let r = tmp("exists");
    evolve(&r, 1, &[]);
    let o = ga().arg("evolve").arg("--out").arg(&r).args(SMALL).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("resume"));
}

fn server_binary() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().join("cpggym-server")
}

#[test]
fn remote_evaluation_through_servers_equals_in_process() {
    let bin = server_binary();
    assert!(bin.exists(), "{} not built (cargo test --workspace builds it)", bin.display());
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp://127.0.0.1:{port}");
    let mut server = Command::new(&bin).args(["serve", "--bind", &ep]).spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    let (local, remote) = (tmp("local"), tmp("remote"));
    evolve(&local, 2, &[]);
    let o = ga().arg("evolve").arg("--out").arg(&remote).args(SMALL).args(["--generations", "2", "--endpoint", &ep]).output().unwrap();
    let _ = server.kill();
    let _ = server.wait();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (mut a, mut b) = (deterministic_part(&local), deterministic_part(&remote));
    // The configs differ only in where evaluation ran.
    a.as_object_mut().unwrap().remove("config");
    b.as_object_mut().unwrap().remove("config");
    assert_eq!(a, b);
}

#[test]
fn the_tree_engine_runs_from_the_command_line_and_engine_names_are_checked() {
    // A run in the tree engine is a different run from rapier's, and reproducible.
    let (a, b, r) = (tmp("tree-a"), tmp("tree-b"), tmp("tree-rapier"));
    evolve(&a, 2, &["--engine", "tree"]);
    evolve(&b, 2, &["--engine", "tree", "--threads", "1"]);
    evolve(&r, 2, &[]);
    assert_eq!(deterministic_part(&a), deterministic_part(&b));
    assert_ne!(history(&a), history(&r));
    let cfg = std::fs::read_to_string(a.join("config.toml")).unwrap();
    assert!(cfg.contains("tree"), "the engine is recorded in the run's config: {cfg}");

    // Replaying in the other engine works, and says what it did.
    let o = ga().arg("replay").arg(a.join("best.json")).args(["--engine", "rapier"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = ga().arg("replay").arg(a.join("best.json")).args(["--engine", "physx"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("physx"));
    let o = ga().arg("evolve").arg("--out").arg(tmp("tree-bad")).args(SMALL).args(["--engine", "bullet"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("bullet"));
    let o = ga().arg("evolve").arg("--out").arg(tmp("tree-selfcol")).args(SMALL).args(["--engine", "tree", "--set", "sim.self_collision=true"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("self_collision"));
}

#[test]
fn the_timestep_experiment_compares_engines_and_steps_on_the_same_genomes() {
    let run = tmp("ts-run");
    evolve(&run, 1, &["--engine", "tree"]);
    let out = tmp("ts-out");
    let o = ga()
        .args(["experiment", "timestep", "--preset", "bioloid8-arm", "--set", "episode_seconds=1.5", "--engines", "tree,rapier", "--dts", "0.002,0.005", "--random", "4"])
        .arg("--population-of")
        .arg(&run)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("timestep.json")).unwrap()).unwrap();
    let s = r["summaries"].as_array().unwrap();
    assert_eq!(s.len(), 4, "two engines × two steps");
    assert_eq!(s[0]["engine"], "tree");
    assert_eq!(s[0]["dt"], 0.002);
    // The reference agrees with itself exactly; the genomes are the population plus the random ones.
    assert_eq!(s[0]["spearman"], 1.0);
    assert_eq!(s[0]["mean_abs_fitness_error"], 0.0);
    assert_eq!(r["genomes"].as_array().unwrap().len(), 8 + 4);
    // Another setting gives other numbers (else the comparison would be vacuous).
    assert!(s.iter().skip(1).any(|x| x["mean_abs_fitness_error"].as_f64().unwrap() > 0.0));
    assert!(std::fs::read_to_string(out.join("summary.md")).unwrap().contains("| Rapier | 0.005 |"));
    // Genomes of the wrong length are refused by name.
    let o = ga().args(["experiment", "timestep", "--preset", "bioloid18-rods4", "--random", "2"]).arg("--population-of").arg(&run).output().unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("genes") && err.contains("ts-run"), "{err}");
}

/// A server on a free loopback port, and its endpoint.
fn start_server(port: Option<u16>) -> (std::process::Child, String, u16) {
    let bin = server_binary();
    assert!(bin.exists(), "{} not built (cargo test --workspace builds it)", bin.display());
    let port = port.unwrap_or_else(|| std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port());
    let ep = format!("tcp://127.0.0.1:{port}");
    let child = Command::new(&bin).args(["serve", "--bind", &ep, "--workers", "1"]).stderr(std::process::Stdio::null()).spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    (child, ep, port)
}

/// Long enough episodes in the slower engine that a generation takes seconds, so a kill
/// lands inside one.
const SLOW: &[&str] = &["--preset", "bioloid8-arm", "--population", "8", "--engine", "rapier", "--set", "episode_seconds=12", "--set", "stop_on_fall=false", "--generations", "3"];

/// Waits until the run in `dir` has a generation on disk: the next one is then in flight.
fn await_checkpoint(dir: &Path) {
    let t0 = std::time::Instant::now();
    while !dir.join("checkpoint.json").exists() {
        assert!(t0.elapsed().as_secs() < 120, "no checkpoint after 120 s");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

fn without_config(dir: &Path) -> serde_json::Value {
    let mut v = deterministic_part(dir);
    v.as_object_mut().unwrap().remove("config");
    v
}

#[test]
fn a_server_killed_mid_generation_loses_its_episodes_to_the_other_and_the_run_is_bit_identical() {
    let (local, remote) = (tmp("failover-local"), tmp("failover-remote"));
    let o = ga().arg("evolve").arg("--out").arg(&local).args(SLOW).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (mut a, ea, _) = start_server(None);
    let (mut b, eb, _) = start_server(None);
    let run = ga().arg("evolve").arg("--out").arg(&remote).args(SLOW).args(["--endpoint", &format!("{ea},{eb}")]).stderr(std::process::Stdio::piped()).spawn().unwrap();
    await_checkpoint(&remote);
    let _ = b.kill();
    let _ = b.wait();
    let o = run.wait_with_output().unwrap();
    let _ = a.kill();
    let _ = a.wait();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains(&format!("lost {eb}")), "the loss is reported: {err}");
    assert_eq!(without_config(&local), without_config(&remote), "the run with a lost server is the run in-process");
}

#[test]
fn with_no_server_left_the_run_stops_at_its_last_generation_and_resumes_when_one_is_back() {
    let (local, remote) = (tmp("noserver-local"), tmp("noserver-remote"));
    let o = ga().arg("evolve").arg("--out").arg(&local).args(SLOW).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (mut a, ea, port) = start_server(None);
    let run = ga().arg("evolve").arg("--out").arg(&remote).args(SLOW).args(["--endpoint", &ea]).stderr(std::process::Stdio::piped()).spawn().unwrap();
    // Kill the only server once a generation is on disk.
    await_checkpoint(&remote);
    let _ = a.kill();
    let _ = a.wait();
    let o = run.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the run cannot finish without a server");
    assert!(err.contains("no server left") && err.contains(&ea) && err.contains("resume"), "{err}");
    let kept: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(remote.join("checkpoint.json")).unwrap()).unwrap();
    assert!(kept["generation"].as_u64().unwrap() < 3, "the run stopped before its end");
    // A server back on the same endpoint: resume finishes the run, as if nothing happened.
    let (mut back, _, _) = start_server(Some(port));
    let o = ga().arg("resume").arg(&remote).output().unwrap();
    let _ = back.kill();
    let _ = back.wait();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(without_config(&local), without_config(&remote));
}

#[test]
fn a_server_added_to_the_endpoints_file_joins_between_generations() {
    let (local, remote) = (tmp("join-local"), tmp("join-remote"));
    let o = ga().arg("evolve").arg("--out").arg(&local).args(SLOW).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let file = tmp("join-endpoints");
    let (mut a, ea, _) = start_server(None);
    std::fs::write(&file, format!("{ea}\n")).unwrap();
    let run = ga().arg("evolve").arg("--out").arg(&remote).args(SLOW).arg("--endpoints-file").arg(&file).stderr(std::process::Stdio::piped()).spawn().unwrap();
    await_checkpoint(&remote);
    let (mut b, eb, _) = start_server(None);
    std::fs::write(&file, format!("{ea}\n# added while the run goes\n{eb}\n")).unwrap();
    let o = run.wait_with_output().unwrap();
    for s in [&mut a, &mut b] {
        let _ = s.kill();
        let _ = s.wait();
    }
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains(&format!("{eb} joined")), "{err}");
    assert_eq!(without_config(&local), without_config(&remote));
}

#[test]
fn a_server_with_a_token_serves_the_ga_that_sends_it_and_refuses_the_one_that_does_not() {
    // Servers off loopback require a token (cpggym.ray's do): the GA sends $CPGGYM_TOKEN.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp://127.0.0.1:{port}");
    let mut server = Command::new(server_binary()).args(["serve", "--bind", &ep, "--workers", "1"]).env("CPGGYM_TOKEN", "s3cret").stderr(std::process::Stdio::null()).spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    let (with, without) = (tmp("token-with"), tmp("token-without"));
    let refused = ga().arg("evolve").arg("--out").arg(&without).args(SMALL).args(["--generations", "1", "--endpoint", &ep]).env_remove("CPGGYM_TOKEN").output().unwrap();
    let served = ga().arg("evolve").arg("--out").arg(&with).args(SMALL).args(["--generations", "1", "--endpoint", &ep]).env("CPGGYM_TOKEN", "s3cret").output().unwrap();
    let _ = server.kill();
    let _ = server.wait();
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && err.contains("token"), "{err}");
    assert!(served.status.success(), "{}", String::from_utf8_lossy(&served.stderr));
    let cfg = std::fs::read_to_string(with.join("config.toml")).unwrap();
    assert!(!cfg.contains("s3cret"), "the token stays out of the run folder: {cfg}");
}

#[test]
fn a_run_started_before_the_patch_default_resumes_on_the_corners_it_started_on() {
    use cpggym_agents::run::RunConfig;
    use cpggym_env::robot::engine::contact::TreeFriction;
    let mut env = toml::Table::new();
    env.insert("engine".into(), toml::Value::String("tree".into()));
    let fresh = RunConfig { preset: "bioloid18-rods4".into(), env, ..Default::default() };
    let recorded_now = toml::to_string(&fresh.env_config().unwrap()).unwrap();
    assert!(recorded_now.contains("friction = \"patch\""), "{recorded_now}");
    // Its best.json from before the key: the same config written out without it.
    let recorded_then = recorded_now.replace("friction = \"patch\"\n", "");
    let mut old = fresh.clone();
    old.keep_recorded_defaults(&recorded_then).unwrap();
    assert_eq!(old.env_config().unwrap().sim.contact.tree.friction, TreeFriction::Points);
    // A run recorded since keeps today's default, and a damaged record is an error.
    let mut new = fresh.clone();
    new.keep_recorded_defaults(&recorded_now).unwrap();
    assert_eq!(new.env, fresh.env);
    assert!(fresh.clone().keep_recorded_defaults("dof = \"eighteen\"\n").is_err());
}
