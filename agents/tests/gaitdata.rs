//! The human-data pipeline, the pre-evolution and the seeding experiment.

use cpggym_agents::gaitdata::{self, synth, Mapping};
use cpggym_agents::ga::{Evaluation, GaConfig, GaState};
use cpggym_agents::preevolve::{Fitter, PreFitness};
use cpggym_env::cpg::{GenomeKind, GenomeLayout, InputModel, Network, Tonic};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cpggym-gaitdata-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn reference_of(dir: &Path, mapping: &str) -> gaitdata::Reference {
    let m = Mapping::from_file(&dir.join(mapping)).unwrap();
    let recs = gaitdata::load(&[dir.display().to_string()], &m).unwrap();
    gaitdata::prepare(recs, &m, 0.01).unwrap()
}

#[test]
fn synthetic_sessions_are_aligned_cut_and_timed() {
    for (seed, cadence, bouts) in [(1u64, 110.0, 2usize), (7, 100.0, 3)] {
        let dir = tmp(&format!("synth{seed}"));
        let cfg = synth::SynthConfig { seed, cadence, bouts, strides: 8, ..Default::default() };
        synth::write(&dir, &cfg).unwrap();
        let r = reference_of(&dir, "mapping.toml");
        assert_eq!(r.devices.len(), 8);
        for d in &r.devices {
            // Each phone has its own clock origin; after alignment the jumps agree.
            assert_eq!(d.landings.len(), bouts, "{}", d.name);
            assert!(d.drift < 0.03, "{} disagrees by {} s", d.name, d.drift);
        }
        assert_eq!(r.bouts.len(), bouts);
        let want = 120.0 / cadence;
        assert!((r.stride_period() - want).abs() < 0.03 * want, "stride {} s, cadence says {want}", r.stride_period());
        for b in &r.bouts {
            // Trimmed to the walking: 8 strides, not the standing around them.
            let secs = b.signals[0].len() as f64 * r.dt;
            assert!(secs > 6.0 * want && secs < 9.5 * want, "bout of {secs} s");
            for s in &b.signals {
                let (m, sd) = gaitdata::signal::mean_std(s);
                assert!(m.abs() < 1e-9 && (sd - 1.0).abs() < 1e-9);
            }
        }
        // The raw-ACC mapping (the report's way) reads the same session.
        let acc = reference_of(&dir, "mapping-acc.toml");
        assert_eq!(acc.bouts.len(), bouts);
    }
}

#[test]
fn left_and_right_references_are_half_a_stride_apart() {
    let dir = tmp("lr");
    synth::write(&dir, &synth::SynthConfig { seed: 3, ..Default::default() }).unwrap();
    let r = reference_of(&dir, "mapping.toml");
    let (ri, li) = (r.joints.iter().position(|j| j == "r_hip_pitch").unwrap(), r.joints.iter().position(|j| j == "l_hip_pitch").unwrap());
    let b = &r.bouts[0];
    let half = (0.5 * b.stride_period / r.dt).round() as usize;
    let n = b.signals[0].len() - half;
    let same = gaitdata::signal::correlation(&b.signals[ri][..n], &b.signals[li][..n]);
    let shifted = gaitdata::signal::correlation(&b.signals[ri][half..], &b.signals[li][..n]);
    assert!(shifted > 0.9 && same < 0.0, "in phase {same}, half a stride apart {shifted}");
}

#[test]
fn bad_files_name_the_line_and_the_problem() {
    let dir = tmp("bad");
    let sf = Mapping { joints: vec![gaitdata::JointRef { name: "r_hip_pitch".into(), channel: "a:ACC.x".into(), sign: 1.0 }], ..Mapping::default() };
    let cases = [
        ("1000 ACC 0.1 9.8 0.0\n1010 ACC 0.1 zz 0.0\n", "a.txt:2: ACC y: 'zz' is not a number"),
        ("1000 ACC 0.1 9.8\n", "a.txt:1: ACC needs 3 values (x y z), got 2"),
        ("1000 ACC 0 9.8 0\n990 ACC 0 9.8 0\n", "a.txt:2: ACC.x: time goes backwards"),
        ("1000 ACC 0 inf 0\n", "a.txt:1: ACC y: 'inf' is not finite"),
        ("1000 ORI 1 2 3 4\n", "no ACC, GYR or MAG lines"),
    ];
    for (text, want) in cases {
        let p = dir.join("a.txt");
        std::fs::write(&p, text).unwrap();
        let e = gaitdata::load(&[p.display().to_string()], &sf).unwrap_err().to_string();
        assert!(e.contains(want), "{e:?} lacks {want:?}");
    }
    // Other tags are skipped whatever their fields; MAG is read.
    let p = dir.join("a.txt");
    std::fs::write(&p, "1000 ORI 1 2 3 4\n1000 ACC 0 9.8 0\n1000 MAG 1 2 3\n1010 LIGHT 5\n").unwrap();
    let recs = gaitdata::load(&[p.display().to_string()], &sf).unwrap();
    assert_eq!(recs[0].channels.keys().cloned().collect::<Vec<_>>(), ["ACC.x", "ACC.y", "ACC.z", "MAG.x", "MAG.y", "MAG.z"]);

    let csv = Mapping { format: gaitdata::Format::Csv { time_column: "t_ms".into(), time_scale: 0.001 }, ..sf.clone() };
    let p = dir.join("b.csv");
    std::fs::write(&p, "time,ACC.x\n0,1\n").unwrap();
    let e = gaitdata::load(&[p.display().to_string()], &csv).unwrap_err().to_string();
    assert!(e.contains("b.csv:1: no time column 't_ms'"), "{e}");
    std::fs::write(&p, "t_ms,ACC.x\n0,1\n10,\n").unwrap();
    let e = gaitdata::load(&[p.display().to_string()], &csv).unwrap_err().to_string();
    assert!(e.contains("b.csv:3: ACC.x: '' is not a number"), "{e}");
    std::fs::write(&p, "t_ms,ACC.x\n0,1\n10,2\n").unwrap();
    let r = gaitdata::load(&[p.display().to_string()], &csv).unwrap();
    assert_eq!(r[0].channels["ACC.x"].t, vec![0.0, 0.01]);

    let table = Mapping {
        format: gaitdata::Format::Table { rate_hz: 50.0, columns: [("rt:ACC.x".to_string(), 2), ("lt:ACC.x".to_string(), 5)].into_iter().collect() },
        ..sf.clone()
    };
    let p = dir.join("c.txt");
    std::fs::write(&p, "# HuGaDB-like\nacc_a acc_b acc_c d e f\n1 2 3 4 5 6\n1 2 3 4\n").unwrap();
    let e = gaitdata::load(&[p.display().to_string()], &table).unwrap_err().to_string();
    assert!(e.contains("c.txt:4: column 5 (lt:ACC.x) missing: the row has 4 columns"), "{e}");
    std::fs::write(&p, "acc_a acc_b acc_c d e f\n1 2 3 4 5 6\n1 2 7 4 5 8\n").unwrap();
    let r = gaitdata::load(&[p.display().to_string()], &table).unwrap();
    assert_eq!(r.len(), 2, "one file, two devices");
    assert_eq!(r.iter().find(|x| x.device == "rt").unwrap().channels["ACC.x"].v, vec![3.0, 7.0]);
    assert_eq!(r.iter().find(|x| x.device == "lt").unwrap().channels["ACC.x"].t, vec![0.0, 0.02]);

    // Bad mapping files.
    let m = dir.join("m.toml");
    std::fs::write(&m, "[[joint]]\nname = \"r_knee\"\nchannel = \"noDevice\"\n").unwrap();
    let e = Mapping::from_file(&m).unwrap_err().to_string();
    assert!(e.contains("must be device:channel"), "{e}");
    std::fs::write(&m, "lowpas_hz = 3\n").unwrap();
    let e = Mapping::from_file(&m).unwrap_err().to_string();
    assert!(e.contains("lowpas_hz"), "{e}");
}

#[test]
fn devices_that_disagree_on_the_session_are_refused() {
    let dir = tmp("mismatch");
    synth::write(&dir, &synth::SynthConfig { seed: 2, bouts: 2, ..Default::default() }).unwrap();
    // Cut the second jump out of one phone's log.
    let p = dir.join("shank_l.txt");
    let text = std::fs::read_to_string(&p).unwrap();
    let keep: Vec<&str> = text.lines().take(text.lines().count() / 3).collect();
    std::fs::write(&p, keep.join("\n")).unwrap();
    let m = Mapping::from_file(&dir.join("mapping.toml")).unwrap();
    let recs = gaitdata::load(&[dir.display().to_string()], &m).unwrap();
    let e = gaitdata::prepare(recs, &m, 0.01).unwrap_err().to_string();
    assert!(e.contains("device 'shank_l' shows 1 jumps"), "{e}");
    // A channel the device lacks.
    let mut m2 = m.clone();
    m2.joints[0].channel = "arm_r:GYR.q".into();
    let recs = gaitdata::load(&[dir.display().to_string()], &m2).unwrap();
    let e = gaitdata::prepare(recs, &m2, 0.01).unwrap_err().to_string();
    assert!(e.contains("device 'arm_r' has no channel 'GYR.q'"), "{e}");
}

fn layout(n: usize) -> GenomeLayout {
    GenomeLayout::new(GenomeKind::Full, n, 0.25, InputModel::Liu, Tonic::default())
}

/// A reference made from a known network's own output, shifted by `lag` s.
fn self_reference(genes: &[f64], n: usize, lag: f64) -> (gaitdata::Reference, Vec<String>) {
    let l = layout(n);
    let mut net = Network::new(l.decode(genes).unwrap()).unwrap();
    let (dt, skip) = (0.01, 300 + (lag / 0.01).round() as usize);
    let mut sig = vec![Vec::new(); n];
    for k in 0..skip + 1000 {
        net.step(dt);
        if k >= skip {
            for (i, s) in sig.iter_mut().enumerate() {
                s.push(net.output(i));
            }
        }
    }
    let joints: Vec<String> = (0..n).map(|i| format!("j{i}")).collect();
    let signals = sig.iter().map(|s| gaitdata::signal::normalise(s)).collect();
    let period = gaitdata::signal::dominant_period(&sig, dt, 0.2, 2.5).unwrap();
    let r = gaitdata::Reference { dt, joints: joints.clone(), bouts: vec![gaitdata::reference::Bout { t0: 0.0, signals, stride_period: period }], devices: vec![] };
    (r, joints)
}

#[test]
fn a_network_fits_its_own_output_and_phase_free_forgives_a_lag() {
    let n = 3;
    let l = layout(n);
    let mut genes = vec![0.0; l.len()];
    genes[0] = -0.6; // a[0][1]
    genes[3] = 0.4; // a[1][2]
    let (r, joints) = self_reference(&genes, n, 0.0);
    let f = Fitter::new(l.clone(), &joints, r, PreFitness::MeanCorr, 0.01, 3.0, 10.0).unwrap();
    let fit = f.score(&genes);
    assert!(fit.mean_corr > 0.999 && fit.min_corr > 0.999, "{fit:?}");
    // Another network does worse.
    let other: Vec<f64> = (0..l.len()).map(|k| ((k * 7919) % 13) as f64 / 6.5 - 1.0).collect();
    assert!(f.score(&other).mean_corr < 0.9);

    let (r, joints) = self_reference(&genes, n, 0.23);
    let zero_lag = Fitter::new(l.clone(), &joints, r.clone(), PreFitness::MeanCorr, 0.01, 3.0, 10.0).unwrap().score(&genes);
    let free = Fitter::new(l.clone(), &joints, r.clone(), PreFitness::PhaseFree, 0.01, 3.0, 10.0).unwrap().score(&genes);
    assert!(free.fitness > 0.999, "{free:?}");
    assert!(zero_lag.fitness < 0.9, "{zero_lag:?}");
    assert!((free.shift[0] - 0.23).abs() < 0.011 || free.shift[0] > 0.23, "shift {:?}", free.shift);
    let nrmse = Fitter::new(l.clone(), &joints, r.clone(), PreFitness::Nrmse, 0.01, 3.0, 10.0).unwrap().score(&genes);
    assert!(nrmse.fitness > 0.95, "{nrmse:?}");
    let min_abs = Fitter::new(l, &joints, r, PreFitness::MinAbsCorr, 0.01, 3.0, 10.0).unwrap().score(&genes);
    assert!((min_abs.fitness - zero_lag.corr.iter().map(|c| c.abs()).fold(f64::INFINITY, f64::min)).abs() < 1e-12);
}

#[test]
fn seeded_initial_population_holds_the_seed_and_its_mutants() {
    let cfg = GaConfig { population: 10, seed_mutants: 4, mutation_sigma: 0.05, ..GaConfig::default() };
    let seed = vec![0.3; 12];
    let mut eval = |g: &[Vec<f64>]| g.iter().map(|x| Evaluation { fitness: -x.iter().map(|v| (v - 0.3).abs()).sum::<f64>(), sim_seconds: 0.0 }).collect();
    let st = GaState::initial(&cfg, 12, std::slice::from_ref(&seed), &mut eval, 0.0);
    assert_eq!(st.population[0], seed);
    for m in &st.population[1..5] {
        assert_ne!(m, &seed);
        assert!(m.iter().all(|v| (v - 0.3).abs() < 0.3), "mutants stay near the seed: {m:?}");
    }
    let far = st.population[5..].iter().filter(|g| g.iter().any(|v| (v - 0.3).abs() > 0.3)).count();
    assert!(far >= 4, "the rest is random");
}

#[test]
fn preevolve_and_the_seeding_experiment_run_from_the_command_line() {
    let dir = tmp("cli");
    let ga = env!("CARGO_BIN_EXE_cpggym-ga");
    let run = |args: &[&str]| {
        let out = std::process::Command::new(ga).args(args).output().unwrap();
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    let data = dir.join("data");
    run(&["gaitdata", "synth", "--out", data.to_str().unwrap(), "--strides", "6"]);
    let pre = dir.join("pre");
    let mapping = data.join("mapping.toml");
    let text = run(&[
        "preevolve", "--data", data.to_str().unwrap(), "--mapping", mapping.to_str().unwrap(), "--out", pre.to_str().unwrap(),
        "--strategy", "independent", "--population", "10", "--generations", "3", "--restarts", "2",
    ]);
    assert!(text.contains("mean correlation"), "{text}");
    // The result is the best of the restarts of the network search.
    let fit: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(pre.join("fit.json")).unwrap()).unwrap();
    let restarts: Vec<f64> = fit["restart_fitness"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(restarts.len(), 2);
    let best = restarts.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(fit["fit"]["fitness"].as_f64().unwrap(), best, "{restarts:?}");
    for f in ["best.json", "fit.json", "fit.svg", "history.csv", "fitness.svg", "config.toml"] {
        assert!(pre.join(f).is_file(), "{f} missing");
    }
    let exp = dir.join("exp");
    let (best_path, exp_path) = (pre.join("best.json").display().to_string(), exp.display().to_string());
    let args = [
        "experiment", "seeding", "--preset", "bioloid8-arm", "--runs", "2", "--preevolved", &best_path,
        "--population", "4", "--generations", "1", "--set", "episode_seconds=0.5", "--out", &exp_path,
    ];
    let text = run(&args);
    assert!(text.contains("Mann–Whitney"), "{text}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(exp.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["runs"].as_array().unwrap().len(), 4);
    assert!(exp.join("curves.svg").is_file());
    let hist = std::fs::read_to_string(exp.join("seeded-00/history.csv")).unwrap();
    assert_eq!(hist.lines().count(), 3, "header + generations 0 and 1");
    // Seeded runs start from the pre-evolved genome and one mutant; random runs do not;
    // both evaluate on the genome settings the pre-evolution used.
    let seeded: toml::Table = toml::from_str(&std::fs::read_to_string(exp.join("seeded-00/config.toml")).unwrap()).unwrap();
    assert_eq!(seeded["seed_genomes"].as_array().unwrap()[0].as_str().unwrap(), best_path);
    assert_eq!(seeded["ga"]["seed_mutants"].as_integer(), Some(1));
    let random: toml::Table = toml::from_str(&std::fs::read_to_string(exp.join("random-01/config.toml")).unwrap()).unwrap();
    assert!(random["seed_genomes"].as_array().unwrap().is_empty());
    assert_eq!(random["ga"]["seed"].as_integer(), Some(1));
    assert_eq!(random["env"]["genome"].as_str(), Some("full"));
    // Running it again resumes: nothing is redone, the same summary comes out.
    let again = run(&args);
    assert_eq!(text, again);
    // Other settings in the same folder are refused.
    let mut other = args.to_vec();
    other[5] = "3";
    let out = std::process::Command::new(ga).args(&other).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("holds an experiment with other settings"));
}

#[test]
fn preevolution_is_reproducible_and_keeps_the_best_restart() {
    use cpggym_agents::preevolve::{self, PreConfig, Strategy};
    let dir = tmp("repro");
    synth::write(&dir, &synth::SynthConfig { strides: 6, ..synth::SynthConfig::default() }).unwrap();
    let reference = reference_of(&dir, "mapping.toml");
    let mut cfg = PreConfig { strategy: Strategy::Independent, joint_generations: 3, polish_generations: 2, restarts: 3, ..PreConfig::default() };
    cfg.ga.population = 8;
    cfg.ga.generations = 3;
    let a = preevolve::run(&cfg, &reference).unwrap();
    let b = preevolve::run(&cfg, &reference).unwrap();
    let bits = |g: &[f64]| g.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.genome), bits(&b.genome), "same config and seed, same genome");
    assert_eq!(a.restart_fitness.len(), 3);
    // The result is the best of the restarts.
    let best = a.restart_fitness.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(a.fit.fitness, best, "{:?}", a.restart_fitness);
    let one = preevolve::run(&PreConfig { restarts: 1, ..cfg.clone() }, &reference).unwrap();
    assert_eq!(one.joint_alone, a.joint_alone, "the per-joint stage does not depend on the restarts");
    assert_eq!(one.restart_fitness[0], a.restart_fitness[0], "restart 0 is the single search");
}
