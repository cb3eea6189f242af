//! The command-line tools, run as a user runs them.

use std::process::Command;

fn server() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cpggym-server"))
}

fn parse_csv(text: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines.map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
    (header, rows)
}

#[test]
fn cpg_trace_of_one_oscillator_is_the_reports_euler_scheme() {
    let out = server().args(["cpg-trace", "--oscillators", "1", "--seconds", "2", "--dt", "0.01"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (header, rows) = parse_csv(&String::from_utf8(out.stdout).unwrap());
    assert_eq!(header, ["t", "o0"]);
    assert_eq!(rows.len(), 201);
    // Eqs (1)-(6) with Table 1, written out independently here.
    let (tu, tv, b, w, u0, dt) = (0.025, 0.3, 2.5, -2.0, 1.0, 0.01);
    let (mut u1, mut u2, mut v1, mut v2): (f64, f64, f64, f64) = (0.0, 1.0, 1.0, 0.0);
    for (k, row) in rows.iter().enumerate() {
        let o = u2.max(0.0) - u1.max(0.0);
        assert!((row[0] - k as f64 * dt).abs() < 1e-9);
        assert!((row[1] - o).abs() < 1e-12, "step {k}: trace {} vs Euler {o}", row[1]);
        let (y1, y2) = (u1.max(0.0), u2.max(0.0));
        let du1 = (-u1 - b * v1 + w * y2 + u0) / tu;
        let du2 = (-u2 - b * v2 + w * y1 + u0) / tu;
        let dv1 = (-v1 + y1) / tv;
        let dv2 = (-v2 + y2) / tv;
        u1 += dt * du1;
        u2 += dt * du2;
        v1 += dt * dv1;
        v2 += dt * dv2;
    }
}

#[test]
fn cpg_trace_takes_coupling_tonic_and_model_options() {
    let dir = std::env::temp_dir().join(format!("cpggym-trace-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let m = dir.join("a.csv");
    std::fs::write(&m, "0,0.5\n-0.5,0\n").unwrap();
    let out = server()
        .args(["cpg-trace", "--oscillators", "2", "--seconds", "1", "--input-model", "shan", "--tonic", "0.8", "--tonic-osc", "0.3,1.5"])
        .arg("--coupling")
        .arg(&m)
        .arg("--out")
        .arg(dir.join("t.csv"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (header, rows) = parse_csv(&std::fs::read_to_string(dir.join("t.csv")).unwrap());
    assert_eq!(header, ["t", "o0", "o1"]);
    assert_eq!(rows.len(), 101);
    assert!(rows.iter().any(|r| (r[1] - r[2]).abs() > 1e-3), "coupled oscillators should differ");

    // Bad input: clear errors that say what is wrong.
    std::fs::write(&m, "0,0.5\n-0.5\n").unwrap();
    let out = server().args(["cpg-trace", "--oscillators", "2", "--coupling"]).arg(&m).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 2") && err.contains("columns"), "{err}");
    let out = server().args(["cpg-trace", "--tonic-osc", "0.3"]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("AMP,HZ"));
    let out = server().args(["cpg-trace", "--input-model", "kuramoto"]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("kuramoto"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sim_bench_prints_json_figures() {
    let out = server().args(["sim-bench", "--json", "--seconds", "0.5", "--python", "none", "--rounds", "2"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let scenarios = v["scenarios"].as_array().unwrap();
    for name in ["stand-18dof-free", "gait-18dof-rods4", "stand-8dof-arm", "gait-8dof-arm"] {
        let s = scenarios.iter().find(|s| s["name"] == name).unwrap_or_else(|| panic!("{name} missing"));
        assert!(s["sim_per_wall"].as_f64().unwrap() > 0.0);
        assert_eq!(s["fell"], false, "{name} fell");
    }
    assert!(v["cpg_steps_per_second"].as_f64().unwrap() > 1000.0);
    assert!(v["parallel"]["aggregate_sim_per_wall"].as_f64().unwrap() > 0.0);
    // Without the Python anchors: both our engines still timed round by round, a note
    // saying why the anchors are missing, and no ratio (nothing to divide by).
    let an = &v["anchors"];
    assert_eq!(an["rounds"], 2);
    assert!(an["scenario"].as_str().unwrap().starts_with("sine-18dof-free"));
    let engines: Vec<&str> = an["ours"].as_array().unwrap().iter().map(|o| o["engine"].as_str().unwrap()).collect();
    assert_eq!(engines, ["rapier", "tree"]);
    for o in an["ours"].as_array().unwrap() {
        let s = &o["sim_per_wall"];
        assert_eq!(s["rounds"].as_array().unwrap().len(), 2, "{o}");
        let (lo, mid, hi) = (s["min"].as_f64().unwrap(), s["median"].as_f64().unwrap(), s["max"].as_f64().unwrap());
        assert!(0.0 < lo && lo <= mid && mid <= hi, "{o}");
        assert!(o.get("ratio").is_none() && o.get("against").is_none(), "{o}");
    }
    assert!(an["anchors"].as_object().unwrap().is_empty());
    let notes: Vec<&str> = an["notes"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    assert!(notes.iter().any(|n| n.contains("--python none")), "{notes:?}");
    assert!(notes.iter().any(|n| n.contains("no ratio")), "{notes:?}");
}

#[test]
fn sim_bench_times_the_cpg_gait_beside_the_sine_unless_told_not_to() {
    let out = server().args(["sim-bench", "--json", "--seconds", "0.3", "--python", "none", "--rounds", "1"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let gait = &v["gait_anchors"];
    let scenario = gait["scenario"].as_str().unwrap();
    assert!(scenario.starts_with("gait-18dof-none") && scenario.contains("free18-tree-seeded-long-g0.15-s2"), "{scenario}");
    // As long as asked for (the gait's goals last 20 s), both engines, standing.
    assert!((gait["seconds"].as_f64().unwrap() - 0.3).abs() < 1e-6, "{gait}");
    for o in gait["ours"].as_array().unwrap() {
        assert!(o["sim_per_wall"]["median"].as_f64().unwrap() > 0.0 && o["fell"] == false, "{o}");
    }
    let out = server().args(["sim-bench", "--json", "--seconds", "0.2", "--python", "none", "--rounds", "1", "--gait", "none"]).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v.get("gait_anchors").is_none(), "{v}");
    let out = server().args(["sim-bench", "--seconds", "0.2", "--python", "none", "--rounds", "1", "--gait", "/nonexistent/best.json"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--gait /nonexistent/best.json"), "{err}");
}

#[test]
#[cfg(unix)]
fn sim_bench_ratio_is_against_the_fastest_mujoco_anchor_without_python_in_the_loop() {
    // A stand-in for bench/compare_engines.py, run by sh: the loop anchor is the fastest
    // here on purpose, and must still not be the one the ratio is against.
    let dir = std::env::temp_dir().join(format!("cpggym-anchors-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let script = dir.join("anchors.sh");
    let report = r#"{"engines": {"mujoco_loop": {"sim_per_wall": 900.0}, "mujoco_vector": {"sim_per_wall": 100.0},
        "mujoco_rollout": {"sim_per_wall": 200.0}}, "missing": ["pybullet_array: No module named 'pybullet'"]}"#;
    std::fs::write(&script, format!("cat <<'EOF'\n{report}\nEOF\n")).unwrap();
    let out = server()
        .args(["sim-bench", "--json", "--seconds", "0.2", "--rounds", "3", "--python", "sh", "--compare-script"])
        .arg(&script)
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let an = &v["anchors"];
    assert_eq!(an["anchors"]["mujoco_rollout"]["sim_per_wall"]["median"], 200.0);
    assert_eq!(an["anchors"]["mujoco_rollout"]["sim_per_wall"]["rounds"].as_array().unwrap().len(), 3);
    for o in an["ours"].as_array().unwrap() {
        assert_eq!(o["against"], "mujoco_rollout", "{o}");
        let ours = o["sim_per_wall"]["median"].as_f64().unwrap();
        let ratio = o["ratio"].as_f64().unwrap();
        assert!((ratio * 200.0 - ours).abs() <= 1e-9 * ours, "{o}");
        let range: Vec<f64> = o["ratio_range"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert!(range[0] <= ratio && ratio <= range[1], "{o}");
    }
    let notes: Vec<&str> = an["notes"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    assert_eq!(notes, ["pybullet_array: No module named 'pybullet'"]);
}

#[test]
#[cfg(target_os = "linux")]
fn pinning_the_io_thread_to_a_cpu_it_may_not_use_is_a_clear_error() {
    let out = server().args(["serve", "--bind", "ipc:///tmp/cpggym-pin-test.sock", "--pin-io", "4000"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--pin-io 4000") && err.contains("may only use CPUs"), "{err}");
}

#[test]
#[cfg(unix)]
fn an_owner_pipe_that_is_not_open_or_malformed_is_a_clear_error() {
    let out = server().args(["serve", "--bind", "ipc:///tmp/cpggym-pipe-test.sock", "--owner-pipe", "900,901"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--owner-pipe 900,901") && err.contains("descriptor 900"), "{err}");
    for bad in ["7", "a,b", "3,-1"] {
        let out = server().args(["serve", &format!("--owner-pipe={bad}")]).output().unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--owner-pipe") && (err.contains("READ,WRITE") || err.contains("descriptor number")), "{bad}: {err}");
    }
}

#[test]
fn robot_flags_that_do_not_fit_together_are_refused_before_anything_is_opened() {
    for (args, message) in [
        (&["serve", "--bind", "ipc:///tmp/cpggym-never-bound", "--port", "/dev/null"][..], "--port and --dxl-config need --robot dynamixel"),
        (&["serve", "--bind", "ipc:///tmp/cpggym-never-bound", "--robot", "dynamixel"][..], "--robot dynamixel needs --port"),
        (&["serve", "--robot", "hexapod"][..], "[possible values: sim, dynamixel]"),
    ] {
        let o = server().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} was accepted");
        assert!(err.contains(message), "{args:?}: {err}");
    }
}
