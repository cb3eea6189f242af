//! `cpggym-ga replay`: play a genome again, in simulation or on the real robot.

use anyhow::{bail, Context, Result};
use cpggym_agents::replay::{self, Ending, Record};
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
    /// genome was evolved in: does the gait survive the other engine's contacts?
    #[arg(long, value_enum, hide_possible_values = true)]
    engine: Option<Engine>,
}

/// Checks that the flags fit the robot, then replays.
pub fn run(a: ReplayArgs) -> Result<()> {
    if a.robot.robot == RobotKind::Dynamixel && a.engine.is_some() {
        bail!("--engine applies to the simulation, not --robot dynamixel");
    }
    match a.robot.dxl()? {
        None => {
            if a.seconds.is_some() {
                bail!("--seconds applies to --robot dynamixel; the simulation replays the genome's episode");
            }
            simulation(&a.best, a.csv.as_deref(), a.engine)
        }
        Some(dxl) => robot(&a.best, a.csv.as_deref(), dxl, a.seconds),
    }
}

/// Replays in simulation and reports the episode as the GA scored it.
fn simulation(best: &Path, csv: Option<&Path>, engine: Option<Engine>) -> Result<()> {
    let (b, cfg) = replay::load(best)?;
    let mut env = replay::simulation(cfg, engine)?;
    let played = replay::play(&mut env, Record::Simulation, csv, None)?;
    if let Ending::Finished(r) = played.ending {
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
    }
    Ok(())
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
    let played = replay::play(&mut env, Record::Hardware, csv, Some(&stop))?;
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
