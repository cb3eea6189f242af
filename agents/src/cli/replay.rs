//! `cpggym-ga replay`: play a genome again, in simulation or on the real robot.

use anyhow::{bail, Context, Result};
use cpggym_agents::replay::{self, Ending, Record};
use cpggym_env::dynamixel::DxlConfig;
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
    /// `sim` (default) or `dynamixel`.
    #[arg(long, value_enum, default_value_t = RobotKind::Sim, hide_possible_values = true)]
    robot: RobotKind,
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
    #[arg(long, value_enum, hide_possible_values = true)]
    engine: Option<Engine>,
}

/// Checks that the flags fit the robot, then replays.
pub fn run(a: ReplayArgs) -> Result<()> {
    match a.robot {
        RobotKind::Sim => {
            if a.port.is_some() || a.dxl_config.is_some() {
                bail!("--port and --dxl-config need --robot dynamixel");
            }
            if a.seconds.is_some() {
                bail!("--seconds applies to --robot dynamixel; the simulation replays the genome's episode");
            }
            simulation(&a.best, a.csv.as_deref(), a.engine)
        }
        RobotKind::Dynamixel if a.engine.is_some() => bail!("--engine applies to the simulation, not --robot dynamixel"),
        RobotKind::Dynamixel => {
            let port = a.port.as_deref().context("--robot dynamixel needs --port (e.g. /dev/ttyUSB0)")?;
            robot(&a.best, a.csv.as_deref(), port, a.baud, a.dxl_config.as_deref(), a.seconds)
        }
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
fn robot(best: &Path, csv: Option<&Path>, port: &str, baud: u32, dxl_config: Option<&Path>, seconds: Option<f64>) -> Result<()> {
    let (_, cfg) = replay::load(best)?;
    let mut dxl = match dxl_config {
        Some(p) => DxlConfig::from_file(p).map_err(anyhow::Error::msg)?,
        None => DxlConfig::default(),
    };
    dxl.port = port.to_string();
    dxl.bus.baud = baud;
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
