//! `cpggym-ga`'s flags: enum values are the ones the configs spell, a wrong value is
//! refused naming the values there are, and flags that do not fit together are refused
//! saying why (exit code 2 in every case).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn ga(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cpggym-ga")).args(args).output().unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cpggym-ga-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn engine_flag_lands_in_the_run_config_as_the_config_spells_it() {
    let d = tmp("engine");
    let out = d.to_str().unwrap();
    let o = ga(&["evolve", "--out", out, "--preset", "bioloid8-arm", "--population", "4", "--generations", "1", "--set", "episode_seconds=0.5", "--engine", "tree"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg: toml::Table = toml::from_str(&std::fs::read_to_string(d.join("config.toml")).unwrap()).unwrap();
    assert_eq!(cfg["env"]["sim.engine"].as_str(), Some("tree"), "{cfg}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn wrong_flags_are_refused_with_exit_code_2_saying_why() {
    let best = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/replay-arm8.json");
    let best = best.to_str().unwrap();
    let cases: [(&[&str], &str); 10] = [
        (&["evolve", "--out", "unused", "--engine", "ode"], "[possible values: rapier, tree]"),
        (&["experiment", "timestep", "--engines", "rapier,ode"], "[possible values: rapier, tree]"),
        (&["preevolve", "--data", "d", "--mapping", "m", "--out", "o", "--fitness", "dtw"], "[possible values: min_abs_corr, mean_corr, phase_free, nrmse]"),
        (&["preevolve", "--data", "d", "--mapping", "m", "--out", "o", "--strategy", "greedy"], "[possible values: joint, independent]"),
        (&["replay", best, "--engine", "bullet"], "[possible values: rapier, tree]"),
        (&["replay", best, "--robot", "hexapod"], "[possible values: sim, dynamixel]"),
        (&["replay", best, "--seconds", "1"], "--seconds applies to --robot dynamixel"),
        (&["replay", best, "--port", "/dev/null"], "--port and --dxl-config need --robot dynamixel"),
        (&["replay", best, "--robot", "dynamixel", "--engine", "tree"], "--engine applies to the simulation, not --robot dynamixel"),
        (&["replay", best, "--robot", "dynamixel"], "--robot dynamixel needs --port"),
    ];
    for (args, message) in cases {
        let o = ga(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(message), "{args:?}: {err}");
    }
}

#[test]
fn a_misspelt_curriculum_stage_names_the_supports() {
    let d = tmp("curriculum");
    let o = ga(&["curriculum", "rod4", "--out", d.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("unknown support `rod4` (expected none, arm, rods4, rods2 or fixed)"), "{err}");
    assert!(!d.exists(), "no stage ran");
}
