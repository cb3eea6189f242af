//! `cpggym-ga replay`: the simulation trajectory is byte for byte what it was before the
//! replay loop was shared with the robot's (its flag checks are in `cli.rs`).
//!
//! `data/replay-arm8-unbounded-*.csv` were written by `cpggym-ga replay data/replay-arm8.json
//! [--engine tree] --csv …` built from commit 079250b (a tiny `evolve` run's best.json
//! cut to a 0.2 s episode); they change only if the physics or the CSV format does. The
//! rapier one was written again when rapier's welded links became compound bodies
//! (session 8: the 8-DoF robot's welds are no multibody joints any more), and both rapier
//! ones again when rapier's default multibody damping was cleared (issue 13: the support
//! arm's pitch had 0.1 N·m·s/rad of it), and again when rapier's axis-aligned joints got
//! exact frames (issue 13: on the arm, quarter-turn frames had cost the feet their
//! friction; the rapier distances went from 0.0268 and 0.0198 m to 0.0427 and 0.0441 m,
//! the tree's being 0.0423 and 0.0443 m). Both tree ones were written again when the tree's
//! contact sweeps became warm-started (issue 16: 8 sweeps from the last step's impulses
//! instead of 16 from zero; joint angles moved by at most 0.001 rad, the second distance
//! to 0.0442 m). Its genome's
//! network runs away (|z| past 2 600 within 0.2 s), so since the CPG's network input is
//! bounded (session 9) it replays them only as `replay-arm8-unbounded.json`, the same file
//! with `cpg_input_limit = inf`: an old gait still replays exactly as it was recorded.
//! `data/replay-arm8-{rapier,tree}.csv` are the same genome under the default bound.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
}

fn replay(best: &str, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cpggym-ga")).arg("replay").arg(data(best)).args(args).output().unwrap()
}

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("cpggym-replay-cli-{}-{name}.csv", std::process::id()))
}

#[test]
fn simulation_trajectories_and_reports_are_unchanged_in_both_engines() {
    let cases = [
        ("replay-arm8-unbounded.json", None, "replay-arm8-unbounded-rapier.csv", "distance 0.0427 m (max 0.0427 m), lowest height 0.2862 m, fell: false, time 0.20 s, distance_x_min_height fitness 0.01222\n"),
        ("replay-arm8-unbounded.json", Some("tree"), "replay-arm8-unbounded-tree.csv", "distance 0.0423 m (max 0.0423 m), lowest height 0.2861 m, fell: false, time 0.20 s, distance_x_min_height fitness 0.01209\n"),
        ("replay-arm8.json", None, "replay-arm8-rapier.csv", "distance 0.0441 m (max 0.0441 m), lowest height 0.2804 m, fell: false, time 0.20 s, distance_x_min_height fitness 0.01236\n"),
        ("replay-arm8.json", Some("tree"), "replay-arm8-tree.csv", "distance 0.0442 m (max 0.0442 m), lowest height 0.2804 m, fell: false, time 0.20 s, distance_x_min_height fitness 0.01240\n"),
    ];
    for (best, engine, golden, report) in cases {
        let out = tmp(golden);
        let mut args = vec!["--csv", out.to_str().unwrap()];
        if let Some(e) = engine {
            args.extend(["--engine", e]);
        }
        let o = replay(best, &args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(String::from_utf8_lossy(&o.stdout), report);
        let written = std::fs::read(&out).unwrap();
        std::fs::remove_file(&out).unwrap();
        assert!(written == std::fs::read(data(golden)).unwrap(), "{golden} differs");
    }
}
