//! `cpggym-ga replay`: play a genome again, in simulation or on the real robot.

use anyhow::{bail, Context, Result};
use cpggym_agents::replay::{self, Ending, Record, TrackSpec};
use cpggym_env::viewer::{Recorder, Replay};
use cpggym_env::dynamixel::{DxlConfig, RobotFlags};
use cpggym_env::robot::{Engine, RobotKind};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Options of `replay`.
#[derive(clap::Args)]
pub struct ReplayArgs {
    /// A best.json.
    best: PathBuf,
    /// Write a per-step trajectory to this CSV: torso pose, joint angles and the
    /// commanded goals (`cmd_*`) in simulation; commanded and measured joint angles
    /// on the robot.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// The robot to replay on: the simulation, or the real one.
    #[command(flatten)]
    robot: RobotFlags,
    /// Seconds to play (default: the genome's episode length).
    #[arg(long)]
    seconds: Option<f64>,
    /// Replay in this physics engine (`rapier` or `tree`) instead of the one the
    /// genome was evolved in: does the gait survive the other engine's contacts? With
    /// `--html`, two engines (`--engine tree,rapier`) replay side by side on one page,
    /// the second as a ghost, to show where they part.
    #[arg(long, value_enum, value_delimiter = ',', hide_possible_values = true)]
    engine: Vec<Engine>,
    /// Write a replay page: one self-contained HTML file that opens offline, showing the
    /// robot in 3D with play, speed, a time slider, orbit and follow cameras, sole
    /// contacts and the CPG outputs.
    #[arg(long)]
    html: Option<PathBuf>,
    /// Add the tracks of this replay file to the `--html` page, as ghosts: a replay
    /// JSON (as `cpggym.viewer` records a policy's episode), or a trajectory CSV (`.csv`,
    /// as `replay --csv` writes in simulation), drawn on the genome's robot. Repeatable.
    #[arg(long = "with", value_name = "REPLAY")]
    with: Vec<PathBuf>,
    /// Frames a second of simulated time a replay page keeps.
    #[arg(long, default_value_t = Recorder::DEFAULT_HZ)]
    html_hz: f64,
}

/// Checks that the flags fit the robot, then replays.
pub fn run(a: ReplayArgs) -> Result<()> {
    if a.robot.robot == RobotKind::Dynamixel && !a.engine.is_empty() {
        bail!("--engine applies to the simulation, not --robot dynamixel");
    }
    if a.html.is_none() && !a.with.is_empty() {
        bail!("--with adds tracks to a replay page: give --html PAGE too");
    }
    if a.html.is_none() && a.engine.len() > 1 {
        bail!("several engines (--engine {}) replay together on a replay page only: add --html PAGE", a.engine.iter().map(|e| format!("{e:?}").to_lowercase()).collect::<Vec<_>>().join(","));
    }
    if a.csv.is_some() && a.engine.len() > 1 {
        bail!("--csv writes one trajectory: give one --engine with it");
    }
    if !(a.html_hz.is_finite() && a.html_hz > 0.0) {
        bail!("--html-hz must be a positive number of frames a second, got {}", a.html_hz);
    }
    match a.robot.dxl()? {
        None => {
            if a.seconds.is_some() {
                bail!("--seconds applies to --robot dynamixel; the simulation replays the genome's episode");
            }
            let page = a.html.as_deref().map(|p| Page { path: p, with: &a.with, hz: a.html_hz });
            simulation(&a.best, a.csv.as_deref(), &a.engine, page)
        }
        Some(dxl) => {
            if a.html.is_some() {
                bail!("--html draws the simulation: the real robot's torso pose is not measured, so there is no scene to draw");
            }
            robot(&a.best, a.csv.as_deref(), dxl, a.seconds)
        }
    }
}

/// A replay page to write.
struct Page<'a> {
    path: &'a Path,
    with: &'a [PathBuf],
    hz: f64,
}

/// Replays in simulation, in each engine asked for (or the genome's own), reports each
/// episode as the GA scored it, and writes the replay page if asked.
fn simulation(best: &Path, csv: Option<&Path>, engines: &[Engine], page: Option<Page>) -> Result<()> {
    let (b, cfg) = replay::load(best)?;
    // Read before the replays, so that a bad file fails fast.
    let mut extra = Vec::new();
    if let Some(p) = &page {
        for f in p.with {
            let tracks = if is_csv(f) { vec![replay::track_from_csv(f, cfg.clone(), p.hz)?] } else { Replay::read(f)?.tracks };
            extra.extend(tracks.into_iter().map(|mut t| {
                t.ghost = true;
                t
            }));
        }
    }
    let runs: Vec<Option<Engine>> = if engines.is_empty() { vec![None] } else { engines.iter().copied().map(Some).collect() };
    let mut tracks = Vec::new();
    for (k, engine) in runs.iter().enumerate() {
        let mut env = replay::simulation(cfg.clone(), *engine)?;
        let name = format!("{:?}", env.config().sim.engine).to_lowercase();
        let spec = page.as_ref().map(|p| TrackSpec { name: name.clone(), hz: p.hz });
        let played = replay::play(&mut env, Record::Simulation, csv, None, spec.as_ref())?;
        if let Ending::Finished(r) = played.ending {
            let s = &r.info.summary;
            println!(
                "{}distance {:.4} m (max {:.4} m), lowest height {:.4} m, fell: {}, time {:.2} s, {} fitness {:.5}{}",
                if runs.len() > 1 { format!("{name}: ") } else { String::new() },
                s.final_forward,
                s.max_forward,
                s.min_height,
                s.fell,
                s.duration,
                b.fitness_name,
                r.info.fitness.unwrap_or(f64::NAN),
                r.info.error.as_ref().map(|e| format!(" (error: {e})")).unwrap_or_default()
            );
        }
        if let Some(mut t) = played.track {
            t.ghost = k > 0;
            tracks.push(t);
        }
    }
    if let Some(p) = page {
        tracks.extend(extra);
        let title = format!("cpggym replay: {}", best.display());
        let html = cpggym_env::viewer::page::replay_page(&Replay::new(&title, tracks));
        std::fs::write(p.path, html).with_context(|| format!("writing {}", p.path.display()))?;
        let shown = std::fs::canonicalize(p.path).unwrap_or_else(|_| p.path.to_path_buf());
        println!("replay page: {}", shown.display());
    }
    Ok(())
}

/// Whether a `--with` file is a trajectory CSV rather than a replay JSON: by its name,
/// which is how `replay --csv` and `cpggym.viewer` name what they write.
fn is_csv(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"))
}

/// Plays a genome on the real robot at the CPG rate, logging commanded and measured
/// joint angles, and switches torque off at the end, on error and on Ctrl-C.
fn robot(best: &Path, csv: Option<&Path>, dxl: DxlConfig, seconds: Option<f64>) -> Result<()> {
    let (_, cfg) = replay::load(best)?;
    let port = dxl.port.clone();
    let (mut env, warnings) = replay::hardware(cfg, dxl, seconds)?;
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst)).context("installing the Ctrl-C handler")?;
    let played = replay::play(&mut env, Record::Hardware, csv, Some(&stop), None)?;
    let outcome = match played.ending {
        Ending::Interrupted => {
            eprintln!("interrupted: stopping the robot");
            Ok(())
        }
        Ending::Finished(r) => match &r.info.error {
            Some(e) => Err(anyhow::anyhow!("stopped: {e}")),
            None => {
                println!("played {:.2} s on {port}; largest commanded-measured gap {:.3} rad", r.info.time, played.largest_gap);
                Ok(())
            }
        },
    };
    // Torque off before returning, whatever happened.
    env.close();
    outcome
}
