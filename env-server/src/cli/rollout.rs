//! `cpggym-server rollout`: one seeded episode, printed as a digest. Used to check that
//! the same config, seed and actions give the same bits in separate processes.

use anyhow::Result;
use cpggym_env::{Env, EnvConfig, Mode};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Options of `rollout`.
#[derive(Debug, clap::Args)]
pub struct RolloutArgs {
    /// Preset to start from.
    #[arg(long, default_value = "bioloid18-rods4")]
    pub preset: String,
    /// Config overrides, `key=value` in TOML syntax (e.g. `mode="cpg"`, `sim.dt=0.005`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Reset seed; also seeds the random actions.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Maximum number of steps.
    #[arg(long, default_value_t = 40)]
    pub steps: usize,
    /// Reset and go on when an episode ends, until `--steps` (for timing).
    #[arg(long)]
    pub continue_after_done: bool,
    /// All-zero actions instead of seeded random ones (for timing against a client that
    /// sends the same).
    #[arg(long)]
    pub zero_actions: bool,
}

/// FNV-1a over the bits of a float sequence: a digest that differs if any bit does.
fn digest(h: &mut u64, xs: impl IntoIterator<Item = u64>) {
    for x in xs {
        for b in x.to_le_bytes() {
            *h ^= b as u64;
            *h = h.wrapping_mul(0x100_0000_01b3);
        }
    }
}

/// Runs the command.
pub fn run(a: RolloutArgs) -> Result<()> {
    let cfg = EnvConfig::preset(&a.preset)?;
    let overrides = cpggym_env::env::config::parse_overrides(&a.set)?;
    let cfg = cfg.with_overrides(&overrides)?;
    let mut env = Env::new(cfg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let obs = env.reset(Some(a.seed))?;
    digest(&mut h, obs.iter().map(|x| x.to_bits() as u64));
    let n = env.action_space().len();
    let (mut reward, mut steps, mut fitness) = (0.0, 0, None);
    let mut busy = std::time::Duration::ZERO;
    for _ in 0..a.steps {
        let action: Vec<f32> = if a.zero_actions { vec![0.0; n] } else { (0..n).map(|_| rng.random_range(-1.0..=1.0)).collect() };
        let t0 = std::time::Instant::now();
        let r = env.step(&action)?;
        busy += t0.elapsed();
        digest(&mut h, r.obs.iter().map(|x| x.to_bits() as u64));
        digest(&mut h, [r.reward.to_bits()]);
        reward += r.reward;
        steps += 1;
        if r.terminated || r.truncated {
            fitness = r.info.fitness;
            if !a.continue_after_done {
                break;
            }
            let t0 = std::time::Instant::now();
            env.reset(None)?;
            busy += t0.elapsed();
        }
    }
    let mode = match env.config().mode {
        Mode::Gait => "gait",
        Mode::Cpg => "cpg",
    };
    let secs = busy.as_secs_f64();
    println!(
        "{}",
        serde_json::json!({"mode": mode, "steps": steps, "reward_sum": reward, "fitness": fitness, "digest": format!("{h:016x}"),
            "step_seconds": secs, "steps_per_second": steps as f64 / secs.max(1e-12)})
    );
    Ok(())
}
