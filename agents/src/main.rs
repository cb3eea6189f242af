//! `cpggym-ga`: evolve CPG gaits with the native genetic algorithm.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use cpggym_agents::run::{read_best, Run, RunConfig};
use cpggym_env::robot::Robot;
use cpggym_env::{Env, EnvConfig, Mode};
use std::io::Write;
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "cpggym-ga", version, about = "Evolve CPG gaits for the Bioloid with a genetic algorithm")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Clone)]
struct Overrides {
    /// Environment preset (config key `preset`).
    #[arg(long)]
    preset: Option<String>,
    /// Population size (`ga.population`).
    #[arg(long)]
    population: Option<usize>,
    /// Generations (`ga.generations`).
    #[arg(long)]
    generations: Option<usize>,
    /// GA seed (`ga.seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Evaluation threads (`threads`, 0 = all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Evaluate through running cpggym-servers (repeat or comma-separate).
    #[arg(long, value_delimiter = ',')]
    endpoint: Vec<String>,
    /// Environment overrides `key=value` (TOML values), e.g. `episode_seconds=10`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Physics engine, `rapier` or `tree` (config key `sim.engine`).
    #[arg(long)]
    engine: Option<String>,
    /// Seed the initial population with these best.json files.
    #[arg(long = "seed-genome")]
    seed_genome: Vec<PathBuf>,
}

impl Overrides {
    /// The preset and GA flags, over a config's values.
    fn apply(&self, preset: &mut String, ga: &mut cpggym_agents::ga::GaConfig) {
        if let Some(p) = &self.preset {
            *preset = p.clone();
        }
        if let Some(v) = self.population {
            ga.population = v;
        }
        if let Some(v) = self.generations {
            ga.generations = v;
        }
        if let Some(v) = self.seed {
            ga.seed = v;
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Start a run: `cpggym-ga evolve --config FILE.toml --out runs/NAME`.
    Evolve {
        /// Run config (TOML: preset, [env], [ga], threads, endpoints, seed_genomes).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run folder.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        o: Overrides,
    },
    /// Continue a run from its last checkpoint.
    Resume {
        /// Run folder.
        dir: PathBuf,
    },
    /// The report's curriculum: stages of supports, each seeded by the previous best.
    Curriculum {
        /// Supports in order, e.g. `rods4,rods2,none`.
        stages: String,
        /// Run config shared by the stages.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Folder for the stage runs.
        #[arg(long)]
        out: PathBuf,
        /// Generations per stage (default: the config's).
        #[arg(long)]
        stage_generations: Option<usize>,
        #[command(flatten)]
        o: Overrides,
    },
    /// Human walking data: generate realistic recordings, or inspect a data set.
    Gaitdata {
        #[command(subcommand)]
        command: GaitdataCommand,
    },
    /// Fit the CPG network to human reference signals (no physics) for seeding.
    Preevolve {
        /// Data files or folders (`NAME=PATH` names a device); repeatable.
        #[arg(long, required = true)]
        data: Vec<String>,
        /// Mapping file (TOML): format and which channel is the reference of which joint.
        #[arg(long)]
        mapping: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Pre-evolution config (TOML: preset, [env], [ga], fitness, strategy, …).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Fitness: min_abs_corr, mean_corr, phase_free, nrmse.
        #[arg(long)]
        fitness: Option<String>,
        /// Strategy: joint, or independent (each joint alone, then coupling).
        #[arg(long)]
        strategy: Option<String>,
        /// Independent restarts of the network search, the best kept (`restarts`).
        #[arg(long)]
        restarts: Option<usize>,
        #[command(flatten)]
        o: Overrides,
    },
    /// Experiments over many GA runs.
    Experiment {
        #[command(subcommand)]
        command: ExperimentCommand,
    },
    /// Re-run a genome and report distance, lowest height, fall and time; or play it
    /// on the real robot (`--robot dynamixel --port /dev/ttyUSB0`).
    Replay {
        /// A best.json.
        best: PathBuf,
        /// Write a per-step trajectory to this CSV: torso pose, joint angles and the
        /// commanded goals (`cmd_*`) in simulation; commanded and measured joint angles
        /// on the robot.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// `sim` (default) or `dynamixel`.
        #[arg(long, default_value = "sim")]
        robot: String,
        /// Serial port of the Dynamixel bus.
        #[arg(long)]
        port: Option<String>,
        /// Baud rate.
        #[arg(long, default_value_t = 1_000_000)]
        baud: u32,
        /// Hardware settings (TOML: control_hz, max_speed, torque_limit, soft_start_s, [bus]).
        #[arg(long)]
        dxl_config: Option<PathBuf>,
        /// Seconds to play (default: the genome's episode length).
        #[arg(long)]
        seconds: Option<f64>,
        /// Replay in this physics engine (`rapier` or `tree`) instead of the one the
        /// genome was evolved in: does the gait survive the other engine's contacts?
        #[arg(long)]
        engine: Option<String>,
    },
}

#[derive(Subcommand)]
enum GaitdataCommand {
    /// Write Sensor Fusion logs of a synthetic walker (one file per phone) and the
    /// matching mapping.toml.
    Synth {
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Random seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Walking bouts, each after a jump.
        #[arg(long, default_value_t = 2)]
        bouts: usize,
        /// Strides per bout.
        #[arg(long, default_value_t = 10)]
        strides: usize,
        /// Steps per minute.
        #[arg(long, default_value_t = 110.0)]
        cadence: f64,
        /// Sample rate (Hz).
        #[arg(long, default_value_t = 100.0)]
        rate_hz: f64,
        /// Write only ACC lines (smaller files).
        #[arg(long)]
        no_gyro: bool,
    },
    /// Read a data set through the pipeline and print what was found: devices, jumps,
    /// alignment, walking bouts, stride period.
    Inspect {
        /// Data files or folders; repeatable.
        #[arg(long, required = true)]
        data: Vec<String>,
        /// Mapping file.
        #[arg(long)]
        mapping: PathBuf,
        /// Write the reference signals (bout, time, one column per joint) to this CSV.
        #[arg(long)]
        csv: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum ExperimentCommand {
    /// Random vs pre-evolved seeding: N GA runs each, same budgets, independent seeds.
    Seeding {
        /// Runs per group.
        #[arg(long, default_value_t = 10)]
        runs: usize,
        /// The pre-evolved genome (best.json of `cpggym-ga preevolve`).
        #[arg(long = "preevolved", value_name = "BEST_JSON")]
        seed_genome_file: PathBuf,
        /// Share of the seeded population that is the seed and its mutants.
        #[arg(long, default_value_t = 0.5)]
        seeded_fraction: f64,
        /// Fitness threshold for "generations to reach" (default: pooled median of the
        /// final best fitness).
        #[arg(long)]
        threshold: Option<f64>,
        /// Run config shared by both groups.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        o: Overrides,
    },
    /// The same genomes at several physics time steps: does the step change which gaits win?
    Timestep {
        /// Time steps (s), comma-separated.
        #[arg(long, value_delimiter = ',', default_values_t = [0.001, 0.005, 0.01])]
        dts: Vec<f64>,
        /// Engines (`rapier`, `tree`), comma-separated; the first at the smallest step is
        /// the reference. Default: the config's.
        #[arg(long, value_delimiter = ',')]
        engines: Vec<String>,
        /// Uniform random genomes to include.
        #[arg(long, default_value_t = 0)]
        random: usize,
        /// Evolved genomes (best.json) to include.
        #[arg(long = "genome")]
        genome_files: Vec<PathBuf>,
        /// Run folders whose current population to include.
        #[arg(long = "population-of")]
        populations: Vec<PathBuf>,
        /// Run config (preset, env overrides, evaluation seed).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Also write the report (summary.md, timestep.json) to this folder.
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        o: Overrides,
    },
}

fn load_reference(data: &[String], mapping: &std::path::Path, dt: f64) -> Result<cpggym_agents::gaitdata::Reference> {
    use cpggym_agents::gaitdata;
    let m = gaitdata::Mapping::from_file(mapping)?;
    let recs = gaitdata::load(data, &m)?;
    Ok(gaitdata::prepare(recs, &m, dt)?)
}

fn print_reference(r: &cpggym_agents::gaitdata::Reference) {
    for d in &r.devices {
        let l: Vec<String> = d.landings.iter().map(|t| format!("{t:.2}")).collect();
        println!("device {:10} clock shift {:+.3} s, jumps landing at [{}] s, worst disagreement {:.3} s", d.name, d.shift, l.join(", "), d.drift);
    }
    for (k, b) in r.bouts.iter().enumerate() {
        println!("bout {}: from {:.2} s, {:.1} s of walking, stride period {:.3} s", k + 1, b.t0, b.signals[0].len() as f64 * r.dt, b.stride_period);
    }
    println!("joints: {}", r.joints.join(", "));
    println!("mean stride period {:.3} s ({:.0} steps/min), {:.1} s of walking in {} bouts", r.stride_period(), 120.0 / r.stride_period(), r.seconds(), r.bouts.len());
}

#[allow(clippy::too_many_arguments)]
fn preevolve(data: &[String], mapping: &std::path::Path, out: &PathBuf, config: &Option<PathBuf>, fitness: &Option<String>, strategy: &Option<String>, restarts: Option<usize>, o: &Overrides) -> Result<()> {
    use cpggym_agents::preevolve::{self as pe, PreConfig};
    use cpggym_agents::run::{history_csv, plot, write_atomic, BestGenome};
    let mut cfg = match config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str::<PreConfig>(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        None => PreConfig::default(),
    };
    if let Some(f) = fitness {
        cfg.fitness = f.parse().map_err(anyhow::Error::msg)?;
    }
    if let Some(r) = restarts {
        cfg.restarts = r;
    }
    if let Some(s) = strategy {
        cfg.strategy = s.parse().map_err(anyhow::Error::msg)?;
    }
    o.apply(&mut cfg.preset, &mut cfg.ga);
    if !o.endpoint.is_empty() || !o.seed_genome.is_empty() {
        bail!("preevolve runs no physics: --endpoint and --seed-genome do not apply");
    }
    for (k, v) in cpggym_env::env::config::parse_overrides(&o.set).map_err(|e| anyhow::anyhow!("--set {e}"))? {
        cfg.env.insert(k, v);
    }
    cfg.validate()?;
    let env = cfg.env_config()?;
    let reference = load_reference(data, mapping, env.cpg_dt)?;
    print_reference(&reference);
    if let Some(t) = o.threads.filter(|&t| t > 0) {
        rayon::ThreadPoolBuilder::new().num_threads(t).build_global().ok();
    }
    let t0 = std::time::Instant::now();
    let res = pe::run(&cfg, &reference)?;
    let wall = t0.elapsed().as_secs_f64();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    write_atomic(&out.join("config.toml"), toml::to_string(&cfg)?.as_bytes())?;
    let best = BestGenome {
        genome: res.genome.clone(),
        names: res.names.clone(),
        fitness: res.fit.fitness,
        fitness_name: format!("preevolve/{}", serde_json::to_value(cfg.fitness)?.as_str().unwrap_or("?")),
        generation: res.history.last().map_or(0, |h| h.generation),
        summary: Default::default(),
        env_config: toml::to_string(&res.env)?,
    };
    write_atomic(&out.join("best.json"), serde_json::to_string_pretty(&best)?.as_bytes())?;
    let report = serde_json::json!({
        "fit": res.fit,
        "joints": reference.joints,
        "reference_stride_period_s": reference.stride_period(),
        "cpg_period_s": res.cpg_period,
        "joint_alone_corr": res.joint_alone,
        "evaluations": res.evaluations,
        "restart_fitness": res.restart_fitness,
        "wall_seconds": wall,
    });
    write_atomic(&out.join("fit.json"), serde_json::to_string_pretty(&report)?.as_bytes())?;
    write_atomic(&out.join("history.csv"), history_csv(&res.history).as_bytes())?;
    plot(&out.join("fitness.svg"), &res.history)?;
    let fitter = pe::fitter_for(&cfg, &reference)?;
    pe::plot_fit(&out.join("fit.svg"), &fitter, &res.genome, &res.fit, 6.0)?;
    for (j, name) in reference.joints.iter().enumerate() {
        let alone = res.joint_alone.get(j).map(|a| format!("  (alone {a:.3})")).unwrap_or_default();
        println!("  {name:18} corr {:.3}  nrmse {:.3}{alone}", res.fit.corr[j], res.fit.nrmse[j]);
    }
    let restarts: Vec<String> = res.restart_fitness.iter().map(|f| format!("{f:.3}")).collect();
    println!("  restarts of the network search: {} (best kept)", restarts.join(", "));
    println!(
        "{}: {} fitness {:.4}; mean correlation {:.3}, lowest {:.3}; CPG period {} s vs stride {:.3} s; {} evaluations in {wall:.1} s",
        out.display(),
        best.fitness_name,
        res.fit.fitness,
        res.fit.mean_corr,
        res.fit.min_corr,
        res.cpg_period.map_or("?".into(), |p| format!("{p:.3}")),
        reference.stride_period(),
        res.evaluations,
    );
    Ok(())
}

fn load(config: &Option<PathBuf>, o: &Overrides) -> Result<RunConfig> {
    let mut cfg = match config {
        Some(p) => RunConfig::from_file(p)?,
        None => RunConfig::default(),
    };
    o.apply(&mut cfg.preset, &mut cfg.ga);
    if let Some(v) = o.threads {
        cfg.threads = v;
    }
    if !o.endpoint.is_empty() {
        cfg.endpoints = o.endpoint.clone();
    }
    let set = cpggym_env::env::config::parse_overrides(&o.set).map_err(|e| anyhow::anyhow!("--set {e}"))?;
    for (k, v) in set {
        cfg.env.insert(k, v);
    }
    if let Some(e) = &o.engine {
        parse_engine(e).context("--engine")?;
        cfg.env.insert("sim.engine".into(), toml::Value::String(e.clone()));
    }
    cfg.seed_genomes.extend(o.seed_genome.iter().cloned());
    cfg.validate()?;
    Ok(cfg)
}

fn report(run: &Run) {
    let (_, best) = run.state.best();
    let last = run.state.history.last();
    println!(
        "{}: generation {} of {}, best fitness {best:.5}, {} evaluations, {:.0} simulated s in {:.1} wall s",
        run.dir.display(),
        run.state.generation,
        run.cfg.ga.generations,
        run.state.evaluations,
        last.map_or(0.0, |r| r.sim_seconds),
        last.map_or(0.0, |r| r.wall_seconds)
    );
}

fn parse_engine(name: &str) -> Result<cpggym_env::robot::Engine> {
    toml::Value::String(name.to_string()).try_into().map_err(|_| anyhow::anyhow!("unknown engine `{name}` (expected rapier or tree)"))
}

fn replay(best: &std::path::Path, csv: &Option<PathBuf>, engine: Option<cpggym_env::robot::Engine>) -> Result<()> {
    let b = read_best(best)?;
    let mut cfg = EnvConfig::from_toml(&b.env_config).map_err(|e| anyhow::anyhow!("env config in {}: {e}", best.display()))?;
    if let Some(e) = engine {
        cfg.sim.engine = e;
    }
    // Replayed in cpg mode with zero modulation on the genome as the base network: the
    // same substeps as the gait-mode evaluation, observable one control period at a time.
    cfg.mode = Mode::Cpg;
    // Evaluation sends genes as float32 (the protocol's arrays); round the same way.
    cfg.base_genome = b.genome.iter().map(|&g| g as f32 as f64).collect();
    cfg.control_hz = 1.0 / cfg.sim.dt as f64;
    let mut env = Env::new(cfg)?;
    env.reset(Some(0))?;
    let zeros = vec![0.0f32; env.action_space().len()];
    let names = env.joint_names();
    let mut out = match csv {
        Some(p) => {
            let mut f = std::io::BufWriter::new(std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?);
            let mut header = vec!["t", "x", "y", "z", "qw", "qx", "qy", "qz"].into_iter().map(String::from).collect::<Vec<_>>();
            header.extend(names.iter().cloned());
            header.extend(names.iter().map(|n| format!("cmd_{n}")));
            writeln!(f, "{}", header.join(","))?;
            Some(f)
        }
        None => None,
    };
    let mut q = vec![0.0f32; names.len()];
    let mut qd = vec![0.0f32; names.len()];
    let mut cmd = vec![0.0f32; names.len()];
    loop {
        let r = env.step(&zeros)?;
        if let (Some(f), Some(robot)) = (out.as_mut(), env.robot()) {
            let t = robot.torso();
            robot.joint_state(&mut q, &mut qd);
            let mut row = vec![r.info.time, t.position.x as f64, t.position.y as f64, t.position.z as f64];
            row.extend([t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z].map(|v| v as f64));
            row.extend(q.iter().map(|&v| v as f64));
            robot.commanded(&mut cmd);
            row.extend(cmd.iter().map(|&v| v as f64));
            writeln!(f, "{}", row.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(","))?;
        }
        if r.terminated || r.truncated {
            let s = &r.info.summary;
            println!(
                "distance {:.4} m (max {:.4} m), lowest height {:.4} m, fell: {}, time {:.2} s, {} fitness {:.5}{}",
                s.final_forward,
                s.max_forward,
                s.min_height,
                s.fell,
                s.duration,
                b.fitness_name,
                r.info.fitness.unwrap_or(f64::NAN),
                r.info.error.as_ref().map(|e| format!(" (error: {e})")).unwrap_or_default()
            );
            break;
        }
    }
    if let Some(mut f) = out {
        f.flush()?;
    }
    Ok(())
}

/// Plays a genome on the real robot at the CPG rate, logging commanded and measured
/// joint angles, and switches torque off at the end, on error and on Ctrl-C.
fn replay_robot(best: &std::path::Path, csv: &Option<PathBuf>, port: &str, baud: u32, dxl_config: &Option<PathBuf>, seconds: Option<f64>) -> Result<()> {
    use cpggym_env::dynamixel::{Bus, DxlConfig, DxlRobot};
    use std::sync::atomic::{AtomicBool, Ordering};
    let b = read_best(best)?;
    let mut cfg = EnvConfig::from_toml(&b.env_config).map_err(|e| anyhow::anyhow!("env config in {}: {e}", best.display()))?;
    let mut dxl = match dxl_config {
        Some(p) => DxlConfig::from_file(p).map_err(anyhow::Error::msg)?,
        None => DxlConfig::default(),
    };
    dxl.port = port.to_string();
    dxl.bus.baud = baud;
    cfg.mode = Mode::Cpg;
    cfg.base_genome = b.genome.iter().map(|&g| g as f32 as f64).collect();
    cfg.control_hz = dxl.control_hz;
    if let Some(s) = seconds {
        cfg.episode_seconds = s;
    }
    let probe = Env::new(cfg.clone())?;
    let model = std::sync::Arc::new(probe.model().clone());
    let bus = Bus::open(port, dxl.bus.clone())?;
    let robot = DxlRobot::connect(bus, model.clone(), probe.controlled(), probe.neutral_pose(), dxl)?;
    for w in &robot.startup().warnings {
        eprintln!("warning: {w}");
    }
    let mut env = Env::with_hardware(cfg, model, Box::new(robot))?;
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst)).context("installing the Ctrl-C handler")?;
    env.reset(Some(0))?;
    let names = env.joint_names();
    let mut out = match csv {
        Some(p) => {
            let mut f = std::io::BufWriter::new(std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?);
            let mut header = vec!["t".to_string()];
            header.extend(names.iter().map(|n| format!("cmd.{n}")));
            header.extend(names.iter().map(|n| format!("meas.{n}")));
            writeln!(f, "{}", header.join(","))?;
            Some(f)
        }
        None => None,
    };
    let zeros = vec![0.0f32; env.action_space().len()];
    let (mut cmd, mut q, mut qd) = (vec![0.0f32; names.len()], vec![0.0f32; names.len()], vec![0.0f32; names.len()]);
    let mut worst = 0.0f32;
    let mut outcome = Ok(());
    loop {
        if stop.load(Ordering::SeqCst) {
            eprintln!("interrupted: stopping the robot");
            break;
        }
        let r = env.step(&zeros)?;
        if let Some(robot) = env.backend() {
            robot.commanded(&mut cmd);
            robot.joint_state(&mut q, &mut qd);
            worst = cmd.iter().zip(&q).map(|(c, m)| (c - m).abs()).fold(worst, f32::max);
            if let Some(f) = out.as_mut() {
                let row: Vec<String> = std::iter::once(r.info.time).chain(cmd.iter().chain(&q).map(|&v| v as f64)).map(|v| format!("{v:.5}")).collect();
                writeln!(f, "{}", row.join(","))?;
            }
        }
        if let Some(e) = &r.info.error {
            outcome = Err(anyhow::anyhow!("stopped: {e}"));
            break;
        }
        if r.terminated || r.truncated {
            println!("played {:.2} s on {port}; largest commanded-measured gap {:.3} rad", r.info.time, worst);
            break;
        }
    }
    if let Some(mut f) = out {
        f.flush()?;
    }
    // Torque off before returning, whatever happened.
    env.close();
    outcome
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Evolve { config, out, o } => {
            let cfg = load(&config, &o)?;
            let mut run = Run::create(&out, cfg)?;
            run.run_to_end()?;
            report(&run);
        }
        Command::Resume { dir } => {
            let mut run = Run::open(&dir)?;
            run.run_to_end()?;
            report(&run);
        }
        Command::Curriculum { stages, config, out, stage_generations, o } => {
            let base = load(&config, &o)?;
            let supports: Vec<&str> = stages.split(',').map(str::trim).filter(|s| !s.is_empty()).collect();
            if supports.is_empty() {
                bail!("no stages given (e.g. rods4,rods2,none)");
            }
            let mut seed: Option<PathBuf> = None;
            for (k, support) in supports.iter().enumerate() {
                support.parse::<cpggym_env::robot::Support>().map_err(anyhow::Error::msg)?;
                let mut cfg = base.clone();
                cfg.env.insert("support".into(), toml::Value::String(support.to_string()));
                if let Some(g) = stage_generations {
                    cfg.ga.generations = g;
                }
                if let Some(s) = &seed {
                    cfg.seed_genomes = vec![s.clone()];
                }
                let dir = out.join(format!("stage{}-{support}", k + 1));
                let mut run = if dir.join("checkpoint.json").exists() { Run::open(&dir)? } else { Run::create(&dir, cfg)? };
                run.run_to_end()?;
                report(&run);
                seed = Some(dir.join("best.json"));
            }
        }
        Command::Replay { best, csv, robot, port, baud, dxl_config, seconds, engine } => match robot.as_str() {
            "sim" => {
                let engine = engine.as_deref().map(parse_engine).transpose()?;
                if port.is_some() || dxl_config.is_some() {
                    bail!("--port and --dxl-config need --robot dynamixel");
                }
                if seconds.is_some() {
                    bail!("--seconds applies to --robot dynamixel; the simulation replays the genome's episode");
                }
                replay(&best, &csv, engine)?
            }
            "dynamixel" if engine.is_some() => bail!("--engine applies to the simulation, not --robot dynamixel"),
            "dynamixel" => replay_robot(&best, &csv, &port.context("--robot dynamixel needs --port (e.g. /dev/ttyUSB0)")?, baud, &dxl_config, seconds)?,
            other => bail!("--robot {other}: expected sim or dynamixel"),
        },
        Command::Gaitdata { command } => match command {
            GaitdataCommand::Synth { out, seed, bouts, strides, cadence, rate_hz, no_gyro } => {
                let cfg = cpggym_agents::gaitdata::synth::SynthConfig { seed, bouts, strides, cadence, rate_hz, gyro: !no_gyro, ..Default::default() };
                let files = cpggym_agents::gaitdata::synth::write(&out, &cfg)?;
                println!("wrote {} files to {}", files.len(), out.display());
            }
            GaitdataCommand::Inspect { data, mapping, csv } => {
                let r = load_reference(&data, &mapping, 0.01)?;
                print_reference(&r);
                if let Some(p) = csv {
                    let mut s = format!("bout,t,{}\n", r.joints.join(","));
                    for (k, b) in r.bouts.iter().enumerate() {
                        for i in 0..b.signals[0].len() {
                            let row: Vec<String> = b.signals.iter().map(|x| format!("{:.5}", x[i])).collect();
                            s.push_str(&format!("{},{:.3},{}\n", k + 1, b.t0 + i as f64 * r.dt, row.join(",")));
                        }
                    }
                    std::fs::write(&p, s).with_context(|| format!("writing {}", p.display()))?;
                }
            }
        },
        Command::Preevolve { data, mapping, out, config, fitness, strategy, restarts, o } => preevolve(&data, &mapping, &out, &config, &fitness, &strategy, restarts, &o)?,
        Command::Experiment { command } => match command {
            ExperimentCommand::Seeding { runs, seed_genome_file, seeded_fraction, threshold, config, out, o } => {
                let base = load(&config, &o)?;
                if !seed_genome_file.is_file() {
                    bail!("pre-evolved genome {} not found: run `cpggym-ga preevolve` first", seed_genome_file.display());
                }
                let mut cfg = cpggym_agents::experiment::SeedingConfig { base, runs, seed_genome: seed_genome_file, seeded_fraction, threshold };
                cfg.adopt_seed_genome_settings()?;
                let r = cpggym_agents::experiment::seeding(&cfg, &out)?;
                println!("{}", cpggym_agents::experiment::markdown(&r));
                println!("written to {}/summary.md, summary.json, curves.svg", out.display());
            }
            ExperimentCommand::Timestep { dts, engines, random, genome_files, populations, config, out, o } => {
                let base = load(&config, &o)?;
                let seed = base.ga.seed;
                let engines = engines.iter().map(|e| parse_engine(e).context("--engines")).collect::<Result<Vec<_>>>()?;
                let cfg = cpggym_agents::fidelity::TimestepConfig { base, dts, engines, random, seed, genome_files, populations };
                let r = cpggym_agents::fidelity::compare(&cfg)?;
                let md = cpggym_agents::fidelity::markdown(&r);
                println!("{md}");
                if let Some(dir) = out {
                    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
                    std::fs::write(dir.join("summary.md"), &md)?;
                    std::fs::write(dir.join("timestep.json"), serde_json::to_string_pretty(&r)?)?;
                    println!("written to {}/summary.md, timestep.json", dir.display());
                }
            }
        },
    }
    Ok(())
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}
