//! The contact-fidelity suite's fast subset: every case of ours in both engines (a few
//! seconds), each asserted as the physics we want to keep.

use cpggym_env::fidelity::{self, Case, SuiteEngine};
use cpggym_env::robot::engine::contact::TreeFriction;
use cpggym_env::robot::Engine;
use std::process::Command;

fn cases(engine: Engine, suite: SuiteEngine) -> (Vec<Case>, f64) {
    let out = fidelity::ours_cases(engine, suite, &Default::default())
        .unwrap_or_else(|e| panic!("{suite:?}: {e}"));
    (out.cases, out.push_threshold)
}

fn case<'a>(cases: &'a [Case], name: &str) -> &'a Case {
    cases.iter().find(|c| c.name == name).unwrap_or_else(|| panic!("no case {name}"))
}

/// The closed-form box cases, the locked robot rocking back from inside its toe edges,
/// and standing: passing in both engines today, and the physics to keep.
const KEPT: [&str; 15] = [
    "incline/stick-travel",
    "incline/slide-accel",
    "incline/slide-lift",
    "incline/diagonal-stick-travel",
    "incline/diagonal-slide-accel",
    "incline/diagonal-slide-lift",
    "drop/rebound",
    "drop/penetration",
    "tip/inside-final-tilt",
    "tip/past-fall-time",
    "tip/welded-fall-time",
    "toe/inside-final-tilt",
    "standing/sag",
    "standing/tilt",
    "toe/past-fall-time",
];

#[test]
fn the_tree_engine_passes_every_case_of_its_own() {
    let (cases, _) = cases(Engine::Tree, SuiteEngine::Tree);
    for name in KEPT {
        let c = case(&cases, name);
        assert!(c.pass, "{c:?}");
    }
}

/// The tree's cases with `sweeps` Gauss–Seidel sweeps, warm-started or not, and
/// `friction`.
fn tree_cases_with(sweeps: usize, warm_start: bool, friction: TreeFriction) -> Vec<Case> {
    let mut contact = cpggym_env::robot::engine::ContactParams::default();
    contact.tree.friction = friction;
    contact.tree.sweeps = sweeps;
    contact.tree.warm_start = warm_start;
    fidelity::ours_cases(Engine::Tree, SuiteEngine::Tree, &contact).unwrap().cases
}

#[test]
fn a_sole_on_its_corners_holds_twice_the_twist_a_pressed_face_does_and_the_patch_holds_the_face_s() {
    // Four corner points at the sole's half-diagonal hold μN × 0.0583 m of twist against
    // the closed form's μN × 0.0312 m: the spin stops in 0.535 of the angle. The patch
    // puts the face's lever in the limit surface, and keeps every other case.
    let mut contact = cpggym_env::robot::engine::ContactParams::default();
    contact.tree.friction = TreeFriction::Points;
    let points = fidelity::ours_cases(Engine::Tree, SuiteEngine::Tree, &contact).unwrap().cases;
    contact.tree.friction = TreeFriction::Patch;
    let patch = fidelity::ours_cases(Engine::Tree, SuiteEngine::Tree, &contact).unwrap().cases;
    // The patch is the default: the suite's own tree is it.
    let (default, _) = cases(Engine::Tree, SuiteEngine::Tree);
    assert!(case(&default, "twist/stop-angle").pass);
    let (p, q) = (case(&points, "twist/stop-angle"), case(&patch, "twist/stop-angle"));
    assert!(!p.pass && (p.value / p.expected - 0.535).abs() < 0.03, "{p:?}");
    assert!(q.pass && (q.value / q.expected - 1.0).abs() < 0.05, "{q:?}");
    for c in &patch {
        assert!(c.pass, "{c:?}");
    }
    // rapier's twist limit is its points' too (μ Σ N·d in its simplified friction for a
    // lone body; a multibody link's friction acts at each point).
    let (rapier, _) = cases(Engine::Rapier, SuiteEngine::Rapier);
    let r = case(&rapier, "twist/stop-angle");
    assert!(!r.pass && r.value / r.expected < 0.6, "{r:?}");
}

#[test]
fn warm_started_sweeps_hold_a_box_on_the_incline_that_as_few_cold_ones_let_creep() {
    // Measured (docs/benchmarks.md): from zero each step, 4 sweeps let the box creep
    // 1.45 mm down a slope it should stick to on its corners' cones; from the last step's
    // impulses 0.005 mm. The patch, its four corners' friction in one block solved at
    // once, holds it from zero too, warm-started better still.
    let (warm, cold) = (tree_cases_with(4, true, TreeFriction::Points), tree_cases_with(4, false, TreeFriction::Points));
    let (w, c) = (case(&warm, "incline/stick-travel"), case(&cold, "incline/stick-travel"));
    assert!(w.pass && !c.pass, "warm {w:?}, cold {c:?}");
    let (warm, cold) = (tree_cases_with(4, true, TreeFriction::Patch), tree_cases_with(4, false, TreeFriction::Patch));
    let (w, c) = (case(&warm, "incline/stick-travel"), case(&cold, "incline/stick-travel"));
    assert!(w.pass && c.pass && w.value < c.value, "warm {w:?}, cold {c:?}");
}

#[test]
fn the_default_sweeps_give_the_converged_stand() {
    // The default (8 sweeps, warm-started) stands as 64 sweeps do: the solver has
    // converged, so the sweep count is a speed setting, not a contact model.
    let (default, many) = (cases(Engine::Tree, SuiteEngine::Tree).0, tree_cases_with(64, true, TreeFriction::Patch));
    for name in ["standing/sag", "standing/tilt"] {
        let (a, b) = (case(&default, name).value, case(&many, name).value);
        assert!((a - b).abs() <= 0.02 * b.abs() + 1e-3, "{name}: {a} with the default, {b} with 64 sweeps");
    }
}

#[test]
fn rapier_passes_every_case_of_its_own_also_the_box_welded_in_a_multibody() {
    let (cases, _) = cases(Engine::Rapier, SuiteEngine::Rapier);
    for name in KEPT {
        let c = case(&cases, name);
        assert!(c.pass, "{c:?}");
    }
}

#[test]
fn the_engines_push_thresholds_agree_within_a_quarter() {
    let (_, rapier) = cases(Engine::Rapier, SuiteEngine::Rapier);
    let (_, tree) = cases(Engine::Tree, SuiteEngine::Tree);
    let (push, note) = fidelity::robot::judge_push(&[(SuiteEngine::Rapier, rapier), (SuiteEngine::Tree, tree)]);
    assert!(note.is_none());
    assert_eq!(push.len(), 2);
    for c in &push {
        assert!(c.pass && c.value > 0.1 && c.value < fidelity::robot::PUSH_MAX, "{c:?}");
    }
}

/// A slide scenario's box sampled at the suite's step: down the slope at the acceleration
/// friction `friction_scale` × μ allows (1 for the closed form), and turning about y at
/// `spin` rad/s with its centre where a box rolling over its edges would be (a flat box
/// for `spin` 0).
fn slide_trajectory(scenario: fidelity::boxes::BoxScenario, friction_scale: f64, spin: f64) -> Vec<fidelity::Sample> {
    use cpggym_env::robot::engine::ContactParams;
    let run = scenario.run(&ContactParams::default());
    let along = run.gravity[0].hypot(run.gravity[1]);
    let (dx, dy) = (run.gravity[0] / along, run.gravity[1] / along);
    let a = along - friction_scale * run.friction * -run.gravity[2];
    let steps = (run.seconds / run.dt).round() as usize;
    (0..=steps)
        .map(|k| {
            let t = k as f64 * run.dt;
            let (half_angle, [hx, _, hz]) = (0.5 * spin * t, run.half);
            let phi = spin * t;
            // The centre's height over the lowest corner, as the box turns.
            let z = box_rest_height(phi, hx, hz);
            let (s, v) = (0.5 * a * t * t, a * t);
            fidelity::Sample { t, pos: [s * dx, s * dy, z], quat: [0.0, half_angle.sin(), 0.0, half_angle.cos()], vel: [v * dx, v * dy, 0.0] }
        })
        .collect()
}

/// Height of a box's centre over the lowest of its corners when turned by `phi` about y.
fn box_rest_height(phi: f64, hx: f64, hz: f64) -> f64 {
    [(hx, hz), (-hx, hz), (hx, -hz), (-hx, -hz)].iter().map(|&(x, z)| x * phi.sin() - z * phi.cos()).fold(f64::NEG_INFINITY, f64::max)
}

#[test]
fn a_box_that_tumbles_down_the_slope_fails_the_slide_though_its_speed_is_right() {
    // MuJoCo's sliding box hops and turns over (docs/benchmarks.md, "MuJoCo's settings"),
    // and its acceleration fell in the tolerance anyway: the lift case is what fails it.
    let slide = fidelity::boxes::BoxScenario::InclineSlide;
    let judge = |spin| slide.judge(&slide_trajectory(slide, 1.0, spin), SuiteEngine::Mujoco);
    let (flat, tumbling) = (judge(0.0), judge(4.0));
    assert!(flat.iter().all(|c| c.pass), "{flat:?}");
    assert!(case(&tumbling, "incline/slide-accel").pass, "{tumbling:?}");
    let lift = case(&tumbling, "incline/slide-lift");
    assert!(!lift.pass && lift.value > 10.0, "{lift:?}");
}

#[test]
fn the_slide_acceleration_is_fitted_over_the_window_not_read_off_two_samples() {
    // A velocity that chatters ±0.3 m/s about the closed form's line, 10.5 cycles in the
    // window's 0.75 s, so its two ends are at opposite phases: two samples read 3.21 m/s²
    // (0.8 high, the tolerance 0.12), the fitted line 2.43.
    let mut traj = slide_trajectory(fidelity::boxes::BoxScenario::InclineSlide, 1.0, 0.0);
    for s in &mut traj {
        s.vel[0] += 0.3 * (2.0 * std::f64::consts::PI * s.t * 10.5 / 0.75).cos();
    }
    let c = fidelity::boxes::BoxScenario::InclineSlide.judge(&traj, SuiteEngine::Mujoco);
    let accel = case(&c, "incline/slide-accel");
    assert!(accel.pass, "{accel:?}");
}

#[test]
fn a_pyramid_of_four_edges_fails_the_diagonal_incline_that_a_cone_passes() {
    // A friction pyramid with edges along x and y holds at most μ/√2 along the diagonal:
    // on the diagonal slope the box slides at g(sin θ − μ cos θ/√2), as MuJoCo's
    // pyramidal cone did (4.05 m/s² against 2.41), and on the stick slope it goes.
    let diagonal = fidelity::boxes::BoxScenario::DiagonalSlide;
    let judge = |scale| diagonal.judge(&slide_trajectory(diagonal, scale, 0.0), SuiteEngine::Mujoco);
    let (cone, pyramid) = (judge(1.0), judge(std::f64::consts::FRAC_1_SQRT_2));
    assert!(cone.iter().all(|c| c.pass), "{cone:?}");
    let accel = case(&pyramid, "incline/diagonal-slide-accel");
    assert!(!accel.pass && (accel.value - 4.05).abs() < 0.05, "{accel:?}");
}

#[test]
fn a_missing_mujoco_is_a_note_and_the_other_engines_still_report() {
    let report = fidelity::run(
        &[SuiteEngine::Mujoco, SuiteEngine::Tree],
        "/nonexistent/python",
        &Default::default(),
    );
    assert!(report.cases.iter().all(|c| c.engine == SuiteEngine::Tree));
    assert!(!report.cases.is_empty());
    assert!(report.notes.iter().any(|n| n.starts_with("mujoco: not run") && n.contains("could not run /nonexistent/python")), "{:?}", report.notes);
    // One engine has no one to agree with on the push: said, with its value.
    assert!(report.notes.iter().any(|n| n.starts_with("push/threshold: needs two engines") && n.contains("tree")), "{:?}", report.notes);
}

#[test]
fn the_cli_prints_the_json_cases_and_no_corpus_unless_asked() {
    let out = Command::new(env!("CARGO_BIN_EXE_cpggym-server"))
        .args(["fidelity", "--engines", "tree", "--json", "--python", "/nonexistent/python"])
        .output()
        .expect("running cpggym-server");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    assert!(v["corpus"].is_null());
    // The contact settings the figures were measured with: the tree's default patch.
    assert_eq!(v["contact"]["tree"]["friction"], "patch", "{}", v["contact"]);
    let cases = v["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 16);
    for c in cases {
        for key in ["name", "engine", "value", "expected", "tolerance", "pass"] {
            assert!(c.get(key).is_some(), "{key} missing in {c}");
        }
        assert_eq!(c["engine"], "tree");
    }
}

#[test]
fn an_unknown_engine_is_refused_naming_the_engines() {
    let out = Command::new(env!("CARGO_BIN_EXE_cpggym-server")).args(["fidelity", "--engines", "tree,bullet"]).output().expect("running cpggym-server");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bullet") && err.contains("rapier") && err.contains("mujoco"), "{err}");
}

#[test]
fn a_start_perturbation_without_several_starts_is_refused() {
    let manifest = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/corpus/corpus.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_cpggym-server"))
        .args(["fidelity", "--engines", "tree", "--corpus-only", "--corpus-noise", "0.01", "--corpus"])
        .arg(&manifest)
        .output()
        .expect("running cpggym-server");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--corpus-noise") && err.contains("--corpus-worlds"), "{err}");
}

/// A fresh directory of this test process.
fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("cpggym-fidelity-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small manifest of the shipped corpus's own files: two recorded bests and two
/// random genomes.
fn small_manifest(dir: &std::path::Path) -> std::path::PathBuf {
    let corpus = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/corpus");
    let text = format!(
        "bests = [{:?}, {:?}]\n[[random]]\npreset = \"bioloid18-free\"\ncount = 1\nseed = 3\ngains = [0.1, 0.25]\n",
        corpus.join("zero-weights-18dof.json"),
        corpus.join("evolved/arm8-tree-g0.15-s1.json")
    );
    let path = dir.join("corpus.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn the_shipped_corpus_has_forty_gaits_of_every_kind() {
    let manifest = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/corpus/corpus.toml");
    let gaits = fidelity::corpus::load(&manifest).unwrap_or_else(|e| panic!("{e}"));
    assert!(gaits.len() >= 40, "{} gaits", gaits.len());
    assert!(gaits.iter().any(|g| g.name.starts_with("random/")));
    assert!(gaits.iter().any(|g| g.name.starts_with("evolved/")));
    assert!(gaits.iter().any(|g| g.cfg.sim.support == cpggym_env::robot::support::Support::Arm));
    // Random genomes are drawn from their seed: the same on every load.
    let again = fidelity::corpus::load(&manifest).unwrap();
    assert!(gaits.iter().zip(&again).all(|(a, b)| a.genome == b.genome));
}

#[test]
fn the_corpus_runs_in_our_engines_and_reports_every_pair() {
    let dir = scratch("corpus-run");
    let manifest = small_manifest(&dir);
    let mut notes = Vec::new();
    let engines = [SuiteEngine::Tree, SuiteEngine::Rapier, SuiteEngine::Mujoco];
    let report = fidelity::corpus::run(&manifest, &engines, "/nonexistent/python", &Default::default(), &mut notes).unwrap();
    assert_eq!(report.gaits.len(), 4);
    // MuJoCo missing is a note; the pair of our engines still reports.
    assert!(notes.iter().any(|n| n.starts_with("corpus: mujoco: not run")), "{notes:?}");
    assert_eq!(report.pairs.len(), 1);
    let p = &report.pairs[0];
    assert_eq!((p.a, p.b, p.n), (SuiteEngine::Tree, SuiteEngine::Rapier, 4));
    assert!((0.0..=1.0).contains(&p.fall_agreement));
    // The uncoupled network tips over its toes in the tree within about a second.
    let zero = &report.gaits[0].outcomes;
    assert_eq!(zero[0].0, SuiteEngine::Tree);
    assert!(zero[0].1.fell && zero[0].1.fell_at.unwrap() < 2.0, "{zero:?}");
}

#[test]
fn each_engine_is_checked_against_itself_computed_more_finely() {
    let dir = scratch("corpus-self");
    let manifest = small_manifest(&dir);
    let engines = [SuiteEngine::Tree, SuiteEngine::Rapier];
    let mut notes = Vec::new();
    let plain = fidelity::corpus::run(&manifest, &engines, "/nonexistent/python", &Default::default(), &mut notes).unwrap();
    assert!(plain.self_pairs.is_empty());
    let self_check = fidelity::corpus::CorpusOptions { self_check: true, ..Default::default() };
    let checked =
        fidelity::corpus::run_with(&manifest, &engines, "/nonexistent/python", &Default::default(), &self_check, &mut notes)
            .unwrap();
    // The main figures are the same with the check; the check adds one row per engine.
    assert_eq!(serde_json::to_value(&plain.pairs).unwrap(), serde_json::to_value(&checked.pairs).unwrap());
    let rows: Vec<_> = checked.self_pairs.iter().map(|p| (p.engine, p.change.as_str(), p.n)).collect();
    assert_eq!(
        rows,
        [(SuiteEngine::Tree, "tree.sweeps 8 -> 16", 4), (SuiteEngine::Rapier, "sim.solver_iterations 1 -> 2", 4)]
    );
    assert!(checked.self_pairs.iter().all(|p| (0.0..=1.0).contains(&p.fall_agreement)));
}

#[test]
fn a_corpus_of_several_starts_replays_each_from_perturbed_starts() {
    let dir = scratch("corpus-worlds");
    let manifest = small_manifest(&dir);
    let engines = [SuiteEngine::Tree];
    let mut notes = Vec::new();
    let opts = |worlds, reset_noise| fidelity::corpus::CorpusOptions { worlds, reset_noise, ..Default::default() };
    let one = fidelity::corpus::run(&manifest, &engines, "/nonexistent/python", &Default::default(), &mut notes).unwrap();
    let run = |o: &fidelity::corpus::CorpusOptions, notes: &mut Vec<String>| {
        fidelity::corpus::run_with(&manifest, &engines, "/nonexistent/python", &Default::default(), o, notes)
    };
    // Three unperturbed starts are the one start three times over.
    let same = run(&opts(3, 0.0), &mut notes).unwrap();
    assert_eq!((same.worlds, same.reset_noise), (3, 0.0));
    let outcomes = |r: &fidelity::corpus::CorpusReport| serde_json::to_value(&r.gaits).unwrap();
    assert_eq!(outcomes(&one), outcomes(&same));
    // Perturbed starts move the uncoupled network's fall, but it still falls.
    let moved = run(&opts(3, 0.01), &mut notes).unwrap();
    assert_eq!(moved.reset_noise, 0.01);
    let (a, b) = (one.gaits[0].outcomes[0].1, moved.gaits[0].outcomes[0].1);
    assert!(a.fell && b.fell && a.fell_at != b.fell_at, "{a:?} {b:?}");
    // And it is the same every time.
    assert_eq!(outcomes(&moved), outcomes(&run(&opts(3, 0.01), &mut notes).unwrap()));
    for (bad, key) in [(opts(0, 0.0), "worlds"), (opts(2, -1.0), "reset_noise")] {
        let err = run(&bad, &mut notes).expect_err("bad options").to_string();
        assert!(err.contains(key), "{err}");
    }
}

#[test]
fn a_gait_one_engine_cannot_run_is_left_out_of_its_pairs_only() {
    let dir = scratch("corpus-selfcol");
    let zero = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/runs/zero-weights-18dof.json");
    let mut best: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&zero).unwrap()).unwrap();
    let cfg = format!("{}\n[sim]\nengine = \"rapier\"\nself_collision = true\n", best["env_config"].as_str().unwrap());
    best["env_config"] = serde_json::Value::String(cfg);
    std::fs::write(dir.join("selfcol.json"), best.to_string()).unwrap();
    std::fs::copy(&zero, dir.join("zero.json")).unwrap();
    let manifest = dir.join("corpus.toml");
    std::fs::write(&manifest, "bests = [\"zero.json\", \"selfcol.json\"]\n").unwrap();
    let mut notes = Vec::new();
    let engines = [SuiteEngine::Tree, SuiteEngine::Rapier];
    let report = fidelity::corpus::run(&manifest, &engines, "/nonexistent/python", &Default::default(), &mut notes).unwrap();
    // The tree has no self-collision: it replays one gait, rapier both, and the pair counts one.
    assert_eq!(report.gaits[0].outcomes.len(), 2);
    assert_eq!(report.gaits[1].outcomes.len(), 1);
    assert_eq!(report.gaits[1].outcomes[0].0, SuiteEngine::Rapier);
    assert!(notes.iter().any(|n| n.starts_with("corpus: tree: selfcol.json not replayed") && n.contains("self_collision")), "{notes:?}");
    assert_eq!((report.pairs.len(), report.pairs[0].n), (1, 1));
}

#[test]
fn a_bad_corpus_manifest_is_an_error_naming_the_file() {
    let dir = scratch("corpus-bad");
    let path = dir.join("corpus.toml");
    std::fs::write(&path, "bests = [\"missing.json\"]\n").unwrap();
    let err = fidelity::corpus::load(&path).unwrap_err().to_string();
    assert!(err.contains("missing.json"), "{err}");
    std::fs::write(&path, "bests = []\n[[random]]\npreset = \"bioloid99\"\ncount = 1\nseed = 1\ngains = [0.1]\n").unwrap();
    let err = fidelity::corpus::load(&path).unwrap_err().to_string();
    assert!(err.contains("bioloid99"), "{err}");
    std::fs::write(&path, "gaits = 3\n").unwrap();
    let err = fidelity::corpus::load(&path).unwrap_err().to_string();
    assert!(err.contains("gaits"), "{err}");
}
