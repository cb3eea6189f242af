//! The CPG against facts: Matsuoka's oscillation condition and frequency formula, the
//! amplitude's proportionality to u0, entrainment, the two coupling models, and a network
//! that stays bounded whatever its genes.

use cpggym_env::cpg::{CpgParams, GenomeKind, GenomeLayout, InputModel, Network, OscillatorParams, OscillatorState, Tonic, DEFAULT_INPUT_LIMIT};
use rand::{Rng, SeedableRng};

/// Output samples of one oscillator after a transient.
fn run_single(p: OscillatorParams, tonic: Tonic, dt: f64, settle: f64, record: f64) -> Vec<f64> {
    let mut s = OscillatorState::default();
    let mut t = 0.0;
    let mut out = Vec::new();
    let total = ((settle + record) / dt).round() as usize;
    let settle_steps = (settle / dt).round() as usize;
    for k in 0..total {
        s.step(&p, tonic.at(t), 0.0, 0.0, dt);
        t += dt;
        if k >= settle_steps {
            out.push(s.output());
        }
    }
    out
}

fn peak_to_peak(x: &[f64]) -> f64 {
    let max = x.iter().cloned().fold(f64::MIN, f64::max);
    let min = x.iter().cloned().fold(f64::MAX, f64::min);
    max - min
}

/// Mean period from upward zero crossings, linearly interpolated.
fn period(x: &[f64], dt: f64) -> Option<f64> {
    let mut crossings = Vec::new();
    for k in 1..x.len() {
        if x[k - 1] < 0.0 && x[k] >= 0.0 {
            let frac = -x[k - 1] / (x[k] - x[k - 1]);
            crossings.push((k as f64 - 1.0 + frac) * dt);
        }
    }
    (crossings.len() >= 3).then(|| (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64)
}

fn corr(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[test]
fn table1_defaults_and_initial_state() {
    let p = OscillatorParams::default();
    assert_eq!((p.tau_u, p.tau_v, p.beta, p.w), (0.025, 0.3, 2.5, -2.0));
    let s = OscillatorState::default();
    assert_eq!((s.u1, s.u2, s.v1, s.v2), (0.0, 1.0, 1.0, 0.0));
    assert_eq!(Tonic::default().at(0.0), (1.0, 1.0));
    // o = y2 - y1 with y = max(0, u).
    let s = OscillatorState { u1: -0.5, u2: 0.7, v1: 0.0, v2: 0.0 };
    assert_eq!(s.output(), 0.7);
}

#[test]
fn first_euler_step_matches_the_report_by_hand() {
    // Eqs (1)-(6) from the initial state, computed by hand with dt = 0.01:
    // du1 = (-0 - 2.5*1 + (-2)*1 + 1)/0.025 = -140, du2 = (-1 - 0 + (-2)*0 + 1)/0.025 = 0,
    // dv1 = (-1 + 0)/0.3, dv2 = (-0 + 1)/0.3.
    let mut s = OscillatorState::default();
    s.step(&OscillatorParams::default(), (1.0, 1.0), 0.0, 0.0, 0.01);
    assert!((s.u1 - (-1.4)).abs() < 1e-12);
    assert!((s.u2 - 1.0).abs() < 1e-12);
    assert!((s.v1 - (1.0 - 0.01 / 0.3)).abs() < 1e-12);
    assert!((s.v2 - 0.01 / 0.3).abs() < 1e-12);
}

#[test]
fn oscillates_inside_matsuoka_region_and_not_outside() {
    let base = OscillatorParams::default();
    // Region: 1 + 0.025/0.3 = 1.083 < |w| < 3.5.
    for a in [1.3, 2.0, 3.0] {
        let p = OscillatorParams { w: -a, ..base };
        assert!(p.oscillates());
        let o = run_single(p, Tonic::default(), 0.001, 10.0, 5.0);
        assert!(peak_to_peak(&o) > 0.2, "|w| = {a}: expected sustained oscillation, p2p {}", peak_to_peak(&o));
    }
    for a in [0.8, 1.0, 3.8, 4.5] {
        let p = OscillatorParams { w: -a, ..base };
        assert!(!p.oscillates());
        let o = run_single(p, Tonic::default(), 0.001, 20.0, 5.0);
        assert!(peak_to_peak(&o) < 1e-3, "|w| = {a}: expected the oscillation to die, p2p {}", peak_to_peak(&o));
    }
}

#[test]
fn period_agrees_with_matsuoka_formula_at_small_dt() {
    // Matsuoka's (2011) formula is a describing-function approximation. Where τu/τv is
    // around 1/4 to 1/3 it is within a few per cent of the exact period.
    for (tau_u, tau_v, beta, a) in [(0.1, 0.3, 2.5, 2.0), (0.05, 0.15, 2.5, 2.0), (0.1, 0.3, 2.0, 1.8), (0.08, 0.25, 3.0, 2.2), (0.05, 0.2, 2.5, 2.0)] {
        let p = OscillatorParams { tau_u, tau_v, beta, w: -a };
        let predicted = std::f64::consts::TAU / p.natural_frequency().expect("formula defined");
        let dt = 0.0002;
        let measured = period(&run_single(p, Tonic::default(), dt, 5.0, 10.0), dt).expect("oscillates");
        let rel = (measured - predicted).abs() / predicted;
        assert!(rel < 0.10, "{p:?}: period {measured:.4} s vs formula {predicted:.4} s ({:.1} %)", rel * 100.0);
    }
}

#[test]
fn table1_period_is_longer_than_the_formula_says() {
    // At Table 1's τu/τv = 1/12 the approximation is off: the exact Euler solution of
    // eqs (1)-(6), checked independently, has a period of 0.563 s (1.78 Hz) where the
    // formula gives 0.483 s (2.07 Hz, the facts sheet's "≈ 2.1 Hz"). Gait tuning must use
    // the measured figure; this pins it.
    let p = OscillatorParams::default();
    let predicted = std::f64::consts::TAU / p.natural_frequency().unwrap();
    let dt = 0.0002;
    let measured = period(&run_single(p, Tonic::default(), dt, 5.0, 10.0), dt).unwrap();
    assert!((predicted - 0.4827).abs() < 1e-3);
    assert!((measured - 0.563).abs() < 0.003, "measured {measured}");
    // At the report's own dt = 0.01 the Euler scheme stays close to the exact period.
    let coarse = period(&run_single(p, Tonic::default(), 0.01, 5.0, 20.0), 0.01).unwrap();
    assert!((coarse - measured).abs() / measured < 0.05, "dt 0.01 period {coarse}");
}

#[test]
fn amplitude_is_proportional_to_tonic_input() {
    let p = OscillatorParams::default();
    let amp = |u0: f64| peak_to_peak(&run_single(p, Tonic::constant(u0), 0.001, 10.0, 5.0));
    let a1 = amp(1.0);
    for u0 in [0.25, 0.5, 2.0, 4.0] {
        let ratio = amp(u0) / a1;
        assert!((ratio - u0).abs() / u0 < 0.02, "u0 = {u0}: amplitude ratio {ratio}");
    }
    // The frequency does not change with u0.
    let per = |u0: f64| period(&run_single(p, Tonic::constant(u0), 0.001, 10.0, 5.0), 0.001).unwrap();
    assert!((per(0.5) - per(2.0)).abs() / per(1.0) < 0.01);
}

#[test]
fn entrains_to_an_oscillating_tonic_input() {
    let p = OscillatorParams::default(); // natural frequency ≈ 1.78 Hz
    let dt = 0.001;
    let natural = 1.0 / period(&run_single(p, Tonic::constant(1.0), dt, 10.0, 10.0), dt).unwrap();
    for f_in in [1.3, 2.5] {
        let o = run_single(p, Tonic::oscillating(1.0, 0.6, f_in), dt, 20.0, 20.0);
        let f = 1.0 / period(&o, dt).unwrap();
        assert!((f - f_in).abs() / f_in < 0.02, "input {f_in} Hz: output {f:.3} Hz (natural {natural:.3} Hz)");
        assert!((natural - f_in).abs() > 0.3, "the test input must differ from the natural frequency");
    }
}

fn pair(model: InputModel, c: f64) -> (Vec<f64>, Vec<f64>, Network) {
    let mut params = CpgParams::uncoupled(2, 1.0);
    params.input_model = model;
    params.coupling = vec![0.0, 0.0, c, 0.0]; // oscillator 1 hears oscillator 0
    let mut net = Network::new(params).unwrap();
    let (mut o0, mut o1) = (Vec::new(), Vec::new());
    for k in 0..40_000 {
        net.step(0.0005);
        if k > 20_000 {
            o0.push(net.output(0));
            o1.push(net.output(1));
        }
    }
    (o0, o1, net)
}

#[test]
fn liu_and_shan_coupling_differ_as_their_equations_say() {
    // Liu feeds the source's signed inner state to neuron 1 only: z2 is always zero, and a
    // positive weight excites the listener's neuron 1 while the source's neuron 2 leads,
    // which pulls the two outputs into anti-phase; a negative weight pulls them in phase.
    let (o0, o1, net) = pair(InputModel::Liu, 0.5);
    assert!(net.inputs().1.iter().all(|&z| z == 0.0));
    let anti = corr(&o0, &o1);
    let (o0n, o1n, _) = pair(InputModel::Liu, -0.5);
    let inphase = corr(&o0n, &o1n);
    assert!(anti < -0.8, "Liu, a = +0.5: correlation {anti}");
    assert!(inphase > 0.8, "Liu, a = -0.5: correlation {inphase}");

    // Shan splits the source's output: its positive half excites neuron 1, its negative
    // half (times a positive weight) inhibits neuron 2. Both push the listener's output
    // the same way, so the listener is biased negative rather than locked in anti-phase.
    let (s0, s1, snet) = pair(InputModel::Shan, 0.5);
    let (z1, z2) = snet.inputs();
    assert!(z1[1] >= 0.0 && z2[1] <= 0.0);
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let (liu_mean, shan_mean) = (mean(&o1), mean(&s1));
    let _ = s0;
    assert!(shan_mean < liu_mean - 0.05, "Shan mean {shan_mean} vs Liu mean {liu_mean}");
}

#[test]
fn uncoupled_network_is_n_copies_of_the_single_oscillator() {
    let mut net = Network::new(CpgParams::uncoupled(3, 1.0)).unwrap();
    let mut single = OscillatorState::default();
    for _ in 0..500 {
        net.step(0.01);
        single.step(&OscillatorParams::default(), (1.0, 1.0), 0.0, 0.0, 0.01);
    }
    for i in 0..3 {
        assert_eq!(net.states()[i], single);
    }
    net.reset();
    assert_eq!(net.states()[0], OscillatorState::default());
    assert_eq!(net.time(), 0.0);
}

#[test]
fn genome_decodes_to_documented_ranges() {
    use cpggym_env::cpg::{GenomeKind, GenomeLayout};
    let w = GenomeLayout::new(GenomeKind::Weights, 3, 0.25, InputModel::Shan, Tonic::default());
    assert_eq!(w.len(), 6);
    assert_eq!(w.names(), ["a[0][1]", "a[0][2]", "a[1][0]", "a[1][2]", "a[2][0]", "a[2][1]"]);
    let p = w.decode(&[0.5, -1.0, 0.0, 0.0, 2.0, 0.0]).unwrap();
    assert_eq!(p.coupling, vec![0.0, 0.5, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0], "clamped to ±1, diagonal zero");
    assert_eq!(p.input_model, InputModel::Shan);
    assert!(matches!(w.decode(&[0.0; 5]).unwrap_err(), cpggym_env::cpg::GenomeError::Length { genes: 5, needed: 6, .. }));
    assert!(w.decode(&[0.0; 5]).unwrap_err().to_string().contains("needs 6"));
    assert_eq!(w.decode(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]).unwrap_err(), cpggym_env::cpg::GenomeError::NotFinite { gene: 1 });

    let f = GenomeLayout::new(GenomeKind::Full, 2, 0.25, InputModel::Liu, Tonic::default());
    assert_eq!(f.len(), 2 + 12);
    assert_eq!(f.names()[2..8], ["tau_u[0]", "tau_v[0]", "beta[0]", "u0[0]", "gain[0]", "offset[0]"]);
    let zero = f.decode(&[0.0; 14]).unwrap();
    assert_eq!(zero.oscillators[0], OscillatorParams::default());
    assert_eq!((zero.gain[1], zero.offset[1], zero.tonic[1].level), (0.25, 0.0, 1.0));
    let mut g = vec![0.0; 14];
    g[2..8].copy_from_slice(&[1.0, -1.0, 1.0, -1.0, 1.0, -1.0]);
    let p = f.decode(&g).unwrap();
    let o = p.oscillators[0];
    assert!((o.tau_u - 0.05).abs() < 1e-12 && (o.tau_v - 0.15).abs() < 1e-12 && (o.beta - 4.0).abs() < 1e-12);
    assert!((p.tonic[0].level - 0.2).abs() < 1e-12 && (p.gain[0] - 0.5).abs() < 1e-12 && (p.offset[0] + 0.4).abs() < 1e-12);
    assert_eq!(p.oscillators[1], OscillatorParams::default());
}

/// Largest |u| of a network over `seconds`, or `None` once a state is not finite.
fn peak_inner_state(params: CpgParams, dt: f64, seconds: f64) -> Option<f64> {
    let mut net = Network::new(params).expect("valid network");
    let mut peak: f64 = 0.0;
    for _ in 0..(seconds / dt).round() as usize {
        net.step(dt);
        if !net.is_finite() {
            return None;
        }
        peak = net.states().iter().fold(peak, |m, s| m.max(s.u1.abs()).max(s.u2.abs()));
    }
    Some(peak)
}

/// Random full genomes, uniform over the GA's gene range, with τu spanning two octaves
/// (as pre-evolution searches them) so that some oscillators are faster than the step.
fn random_networks(n: usize, model: InputModel, count: usize, seed: u64) -> Vec<CpgParams> {
    let mut layout = GenomeLayout::new(GenomeKind::Full, n, 0.25, model, Tonic::default());
    layout.ranges.tau_octaves = 2.0;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let genes: Vec<f64> = (0..layout.len()).map(|_| rng.random_range(-1.0..=1.0)).collect();
            layout.decode(&genes).expect("genome fits its layout")
        })
        .collect()
}

#[test]
fn random_networks_stay_bounded() {
    for n in [8, 18] {
        for model in [InputModel::Liu, InputModel::Shan] {
            for (k, params) in random_networks(n, model, 40, 7).into_iter().enumerate() {
                assert_eq!(params.input_limit, DEFAULT_INPUT_LIMIT);
                let peak = peak_inner_state(params, 0.01, 20.0);
                // A bounded drive of |u0 + z| <= 3.8 with β, |w| <= 4 keeps |u| well under 20.
                assert!(peak.is_some_and(|p| p < 20.0), "{n} oscillators, {model:?}, genome {k}: peak |u| {peak:?}");
            }
        }
    }
}

#[test]
fn without_the_bound_random_networks_run_away() {
    // The premise of the bound: the same genomes, unbounded, mostly blow up.
    let runaway = random_networks(8, InputModel::Liu, 40, 7)
        .into_iter()
        .filter(|p| {
            let mut p = p.clone();
            p.input_limit = f64::INFINITY;
            peak_inner_state(p, 0.01, 20.0).is_none_or(|u| u > 1e6)
        })
        .count();
    assert!(runaway >= 20, "only {runaway} of 40 unbounded random networks ran away");
}

#[test]
fn the_bound_changes_nothing_inside_it() {
    // Weak coupling keeps every |z| far below the bound: bit-identical to no bound.
    let mut params = CpgParams::uncoupled(6, 0.25);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    params.coupling.iter_mut().for_each(|a| *a = rng.random_range(-0.05..0.05));
    let mut unbounded = params.clone();
    unbounded.input_limit = f64::INFINITY;
    let (mut a, mut b) = (Network::new(params).unwrap(), Network::new(unbounded).unwrap());
    let mut peak_z: f64 = 0.0;
    for _ in 0..2000 {
        let (z1, _) = a.inputs();
        peak_z = z1.iter().fold(peak_z, |m, z| m.max(z.abs()));
        a.step(0.01);
        b.step(0.01);
        assert_eq!(a.states(), b.states());
    }
    assert!(peak_z > 0.0 && peak_z < DEFAULT_INPUT_LIMIT, "peak |z| {peak_z}");
}

#[test]
fn a_network_input_past_the_bound_is_held_at_it() {
    let mut params = CpgParams::uncoupled(2, 0.25);
    params.coupling = vec![0.0, 50.0, 50.0, 0.0];
    let mut net = Network::new(params).unwrap();
    for _ in 0..500 {
        net.step(0.01);
        let (z1, _) = net.inputs();
        assert!(z1.iter().all(|z| z.abs() <= DEFAULT_INPUT_LIMIT), "{z1:?}");
    }
    assert!(net.is_finite());
}

#[test]
fn an_oscillator_faster_than_the_step_takes_substeps() {
    let p = OscillatorParams { tau_u: 0.004, ..OscillatorParams::default() };
    let mut params = CpgParams::uncoupled(1, 0.25);
    params.oscillators[0] = p;
    let mut net = Network::new(params).unwrap();
    let mut by_hand = OscillatorState::default();
    for _ in 0..300 {
        net.step(0.01);
        // ⌈0.01 / 0.004⌉ = 3 substeps of a third of the step.
        for _ in 0..3 {
            by_hand.step(&p, Tonic::default().at(0.0), 0.0, 0.0, 0.01 / 3.0);
        }
        assert_eq!(net.states()[0], by_hand);
    }
    assert!(net.is_finite());
    // At the report's dt/τu = 0.4 there is exactly one step of dt.
    let mut table1 = Network::new(CpgParams::uncoupled(1, 0.25)).unwrap();
    let mut one = OscillatorState::default();
    for _ in 0..300 {
        table1.step(0.01);
        one.step(&OscillatorParams::default(), (1.0, 1.0), 0.0, 0.0, 0.01);
        assert_eq!(table1.states()[0], one);
    }
}

#[test]
fn too_short_a_time_constant_or_no_bound_at_all_is_refused() {
    let mut params = CpgParams::uncoupled(2, 0.25);
    params.oscillators[1].tau_u = 1e-6;
    assert!(Network::new(params).unwrap_err().to_string().contains("cpg.oscillators[1]"));
    let mut params = CpgParams::uncoupled(2, 0.25);
    params.input_limit = 0.0;
    assert!(Network::new(params.clone()).unwrap_err().to_string().contains("input_limit"));
    params.input_limit = f64::NAN;
    assert!(Network::new(params).is_err());
}
