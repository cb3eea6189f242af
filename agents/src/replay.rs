//! Replaying an evolved genome: its network played again one control period at a time,
//! in simulation or on the real robot, with the trajectory optionally written to CSV.
//!
//! Both backends run the same loop ([`play`]); they differ in how the environment is
//! built ([`simulation`], [`hardware`]) and in what a trajectory row holds ([`Record`]).

use crate::run::{read_best, BestGenome};
use crate::trajectory::{Fixed, TrajectoryWriter};
use anyhow::{bail, Context, Result};
use cpggym_env::dynamixel::{Bus, DxlConfig, DxlRobot};
use cpggym_env::robot::{Engine, Robot};
use cpggym_env::viewer::{Recorder, Scene, Snapshot, Track};
use cpggym_env::{Env, EnvConfig, Mode, StepResult};
use std::fs::File;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Reads a best.json and the environment it was evolved in, set up for replay.
///
/// The replay runs in cpg mode with zero modulation on the genome as the base network:
/// the same substeps as the gait-mode evaluation, observable one control period at a
/// time.
pub fn load(best: &Path) -> Result<(BestGenome, EnvConfig)> {
    let b = read_best(best)?;
    let mut cfg = EnvConfig::from_recorded_toml(&b.env_config).map_err(|e| anyhow::anyhow!("env config in {}: {e}", best.display()))?;
    cfg.mode = Mode::Cpg;
    // Evaluation sends genes as float32 (the protocol's arrays); round the same way.
    cfg.base_genome = b.genome.iter().map(|&g| g as f32 as f64).collect();
    Ok((b, cfg))
}

/// The simulated environment of a replay, in `engine` if given instead of the one the
/// genome was evolved in. One control period is one physics step, so the trajectory
/// has every step.
pub fn simulation(mut cfg: EnvConfig, engine: Option<Engine>) -> Result<Env> {
    if let Some(e) = engine {
        cfg.sim.engine = e;
    }
    cfg.control_hz = 1.0 / cfg.sim.dt as f64;
    Ok(Env::new(cfg)?)
}

/// The environment of a replay on the Dynamixel robot at `dxl.port`, at the hardware's
/// control rate, for `seconds` if given instead of the genome's episode length; and the
/// warnings of the robot's start-up checks, for the user.
pub fn hardware(mut cfg: EnvConfig, dxl: DxlConfig, seconds: Option<f64>) -> Result<(Env, Vec<String>)> {
    cfg.control_hz = dxl.control_hz;
    if let Some(s) = seconds {
        cfg.episode_seconds = s;
    }
    // An env of the same config, never reset, gives the model, the driven joints and
    // the neutral pose that the robot is connected with.
    let probe = Env::new(cfg.clone())?;
    let model = Arc::new(probe.model().clone());
    let bus = Bus::open(&dxl.port, dxl.bus.clone())?;
    let robot = DxlRobot::connect(bus, model.clone(), probe.controlled(), probe.neutral_pose(), dxl)?;
    let warnings = robot.startup().warnings.clone();
    let env = Env::with_hardware(cfg, model, Box::new(robot))?;
    Ok((env, warnings))
}

/// What a trajectory row holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Record {
    /// Time, torso pose (`x,y,z`, `qw,qx,qy,qz`), joint angles and the commanded goals
    /// (`cmd_*`), each number in its shortest exact decimal form: a simulation is
    /// deterministic, so a replay's bits can be compared.
    Simulation,
    /// Time, commanded (`cmd.*`) and measured (`meas.*`) joint angles, with five
    /// decimals: the robot has no torso sensor, and its servos resolve about 5 mrad.
    Hardware,
}

impl Record {
    /// The CSV header for the driven joints `names`.
    pub fn header(self, names: &[String]) -> Vec<String> {
        let mut h = vec!["t".to_string()];
        match self {
            Record::Simulation => {
                h.extend(["x", "y", "z", "qw", "qx", "qy", "qz"].map(String::from));
                h.extend(names.iter().cloned());
                h.extend(names.iter().map(|n| format!("cmd_{n}")));
            }
            Record::Hardware => {
                h.extend(names.iter().map(|n| format!("cmd.{n}")));
                h.extend(names.iter().map(|n| format!("meas.{n}")));
            }
        }
        h
    }

    /// Writes one row: the robot's state at `time`, with `q` its joint angles and `cmd`
    /// its commanded goals.
    fn write(self, out: &mut TrajectoryWriter<File>, time: f64, robot: &dyn Robot, q: &[f32], cmd: &[f32]) -> Result<()> {
        match self {
            Record::Simulation => {
                let t = robot.torso();
                out.field(time)?;
                out.fields([t.position.x, t.position.y, t.position.z].map(f64::from))?;
                out.fields([t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z].map(f64::from))?;
                out.fields(q.iter().chain(cmd).map(|&v| f64::from(v)))?;
            }
            Record::Hardware => {
                out.field(Fixed::new(time, 5))?;
                out.fields(cmd.iter().chain(q).map(|&v| Fixed::new(f64::from(v), 5)))?;
            }
        }
        out.end_row()
    }
}

/// How a replay ended.
#[derive(Debug)]
pub enum Ending {
    /// The episode ended: terminated (a fall, or an error, which `info.error` holds) or
    /// truncated at its time limit. The last step's result.
    Finished(Box<StepResult>),
    /// The stop flag was raised first.
    Interrupted,
}

/// The outcome of [`play`].
#[derive(Debug)]
pub struct Played {
    /// How it ended.
    pub ending: Ending,
    /// The largest difference between a commanded and a measured joint angle over the
    /// replay (rad): how well the servos kept up.
    pub largest_gap: f32,
    /// The replay page's track, if one was asked for.
    pub track: Option<Track>,
}

/// What a replay page records of a simulated replay: the track's name and its frames a
/// second.
#[derive(Debug, Clone)]
pub struct TrackSpec {
    /// Shown in the page's legend.
    pub name: String,
    /// Frames a second of simulated time.
    pub hz: f64,
}

/// Plays `env`'s episode from a reset with seed 0, with zero modulation, until it ends
/// or `stop` is raised, writing each step to `csv` as `record` says, and recording a
/// replay page's track if `track` asks for one.
pub fn play(env: &mut Env, record: Record, csv: Option<&Path>, stop: Option<&AtomicBool>, track: Option<&TrackSpec>) -> Result<Played> {
    env.reset(Some(0))?;
    let mut recorder = match track {
        Some(t) => Some(Recorder::start(env, &t.name, env.step_seconds(), t.hz).ok_or_else(|| anyhow::anyhow!("nothing to record for a replay page: the env has no simulated robot"))?),
        None => None,
    };
    let names = env.joint_names();
    let mut out = csv.map(|p| TrajectoryWriter::create(p, &record.header(&names))).transpose()?;
    let zeros = vec![0.0f32; env.action_space().len()];
    let (mut q, mut qd, mut cmd) = (vec![0.0f32; names.len()], vec![0.0f32; names.len()], vec![0.0f32; names.len()]);
    let mut largest_gap = 0.0f32;
    let ending = loop {
        if stop.is_some_and(|s| s.load(Ordering::SeqCst)) {
            break Ending::Interrupted;
        }
        let r = env.step(&zeros)?;
        if let Some(rec) = recorder.as_mut() {
            rec.record(env);
        }
        if let Some(robot) = env.backend() {
            robot.joint_state(&mut q, &mut qd);
            robot.commanded(&mut cmd);
            largest_gap = cmd.iter().zip(&q).map(|(c, m)| (c - m).abs()).fold(largest_gap, f32::max);
            if let Some(out) = out.as_mut() {
                record.write(out, r.info.time, robot, &q, &cmd)?;
            }
        }
        if r.terminated || r.truncated || r.info.error.is_some() {
            break Ending::Finished(Box::new(r));
        }
    };
    if let Some(out) = out {
        out.finish()?;
    }
    let track = recorder.map(|rec| {
        let note = match &ending {
            Ending::Finished(r) => describe(&r.info.summary, r.info.error.as_deref()),
            Ending::Interrupted => "interrupted".into(),
        };
        rec.finish(env, note)
    });
    Ok(Played { ending, largest_gap, track })
}

/// The columns a trajectory needs to be drawn, before the joints': time and the torso's
/// pose, as [`Record::Simulation`] writes them.
const POSE_COLUMNS: [&str; 8] = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"];

/// A replay page's track from a trajectory CSV that `replay --csv` wrote in simulation,
/// drawn on the robot of `cfg` (the genome's): each kept row poses the robot by
/// kinematics, its torso where the row has it and its joints at the row's angles (joints
/// without a column stay as a reset leaves them). The file needs `t`, the torso pose and
/// a column per driven joint; all that are missing are named together. Rows are kept at
/// about `hz` a second of their time, and the last one always. The file has no CPG
/// outputs, so the track plots none; contacts are the soles' height (see
/// [`Snapshot::posed`]).
pub fn track_from_csv(path: &Path, cfg: EnvConfig, hz: f64) -> Result<Track> {
    let shown = path.display();
    let mut reader = csv::Reader::from_path(path).with_context(|| format!("reading {shown}"))?;
    let header: Vec<String> = reader.headers().with_context(|| format!("reading {shown}: its header"))?.iter().map(|h| h.trim().to_string()).collect();
    let mut env = simulation(cfg, None)?;
    env.reset(Some(0))?;
    let robot = env.robot().ok_or_else(|| anyhow::anyhow!("{shown}: the genome's env has no simulated robot to draw the trajectory on"))?;
    let model = robot.model();
    let column = |name: &str| header.iter().position(|h| h == name);
    let needed: Vec<String> = POSE_COLUMNS.iter().map(|c| c.to_string()).chain(env.joint_names()).collect();
    let missing: Vec<&str> = needed.iter().filter(|c| column(c).is_none()).map(String::as_str).collect();
    if !missing.is_empty() {
        // A trajectory from the real robot has joint angles but no torso pose to place them.
        let hint = if header.iter().any(|h| h.starts_with("meas.")) { "; it looks like a --robot dynamixel trajectory, which has no torso pose" } else { "" };
        bail!(
            "{shown}: missing column{} {} (a replay page draws a `cpggym-ga replay --csv` trajectory from the simulation: t, x, y, z, qw, qx, qy, qz and a column per driven joint of the genome's robot){hint}",
            if missing.len() == 1 { "" } else { "s" },
            missing.join(", ")
        );
    }
    let pose_at: Vec<usize> = POSE_COLUMNS.iter().filter_map(|c| column(c)).collect();
    // Every model joint with a column, driven or not: a trajectory of more joints than
    // this genome drives still shows them all.
    let joint_at: Vec<(usize, usize)> = model.joints.iter().enumerate().filter_map(|(k, j)| column(&j.name).map(|c| (k, c))).collect();
    let mut q = robot.all_joint_angles();
    let scene = Scene::of_robot(robot, Vec::new());
    let interval = if hz > 0.0 { 1.0 / hz } else { 0.0 };
    let mut frames: Vec<Snapshot> = Vec::new();
    let mut pending: Option<Snapshot> = None;
    let mut next_t = f64::NEG_INFINITY;
    for (i, row) in reader.records().enumerate() {
        // Line numbers as an editor shows them: the header is line 1.
        let line = i + 2;
        let row = row.with_context(|| format!("{shown}: line {line}"))?;
        let number = |c: usize| -> Result<f64> {
            let text = row.get(c).unwrap_or("").trim();
            text.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| anyhow::anyhow!("{shown}: line {line}, column {}: {text:?} is not a finite number", header[c]))
        };
        let p: Vec<f64> = pose_at.iter().map(|&c| number(c)).collect::<Result<_>>()?;
        for &(k, c) in &joint_at {
            q[k] = number(c)? as f32;
        }
        // The file's quaternions are unit ones to float precision; anything else is not
        // an orientation, however it is normalised.
        let norm = p[4..8].iter().map(|c| c * c).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > 1e-3 {
            bail!("{shown}: line {line}: the torso's quaternion (qw, qx, qy, qz) has length {norm}, not 1");
        }
        let frame = Snapshot::posed(robot, p[0], [p[1], p[2], p[3], p[4], p[5], p[6], p[7]], &q);
        if let Some(last) = frames.last() {
            if frame.t < last.t {
                bail!("{shown}: line {line}: t = {} comes after t = {}", frame.t, last.t);
            }
        }
        if frame.t >= next_t - 1e-9 {
            next_t = frame.t + interval;
            frames.push(frame);
            pending = None;
        } else {
            pending = Some(frame);
        }
    }
    // The page ends where the trajectory does.
    frames.extend(pending);
    if frames.is_empty() {
        bail!("{shown}: no rows under the header");
    }
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "trajectory".into());
    let (first, last) = (&frames[0], &frames[frames.len() - 1]);
    let note = format!("trajectory of {:.2} s, torso {:.3} m from its start", last.t - first.t, {
        let (a, b) = (&first.poses[0], &last.poses[0]);
        ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
    });
    let track = Track { name, ghost: false, note, scene, frames };
    track.check().with_context(|| format!("{shown}"))?;
    Ok(track)
}

/// One line about an episode, for a replay page's legend.
pub fn describe(s: &cpggym_env::env::EpisodeSummary, error: Option<&str>) -> String {
    let how = match error {
        Some(e) => format!("error: {e}"),
        None if s.fell => format!("fell at {:.2} s", s.duration),
        None => format!("stood {:.2} s", s.duration),
    };
    format!("{:.3} m forward, {how}", s.final_forward)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A short 8-joint episode on the support arm, in cpg mode as a replay runs it.
    fn env(seconds: f64) -> Env {
        let mut cfg = EnvConfig::preset("bioloid8-arm").unwrap();
        cfg.episode_seconds = seconds;
        cfg.mode = Mode::Cpg;
        simulation(cfg, None).unwrap()
    }

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("cpggym-replay-test-{}-{name}.csv", std::process::id()))
    }

    #[test]
    fn a_simulation_replay_writes_one_row_per_physics_step_until_the_episode_ends() {
        let mut env = env(0.05);
        let steps = (0.05 / env.config().sim.dt as f64).round() as usize;
        let p = tmp("sim");
        let played = play(&mut env, Record::Simulation, Some(&p), None, None).unwrap();
        let Ending::Finished(last) = played.ending else { panic!("not finished") };
        assert!(last.truncated && !last.terminated);
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::remove_file(&p).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let names = env.joint_names();
        assert_eq!(lines[0].split(',').count(), 8 + 2 * names.len());
        assert!(lines[0].starts_with("t,x,y,z,qw,qx,qy,qz,") && lines[0].ends_with(&format!(",cmd_{}", names[names.len() - 1])));
        assert_eq!(lines.len(), 1 + steps);
        let last_t: f64 = lines[steps].split(',').next().unwrap().parse().unwrap();
        assert_eq!(last_t, last.info.time);
    }

    #[test]
    fn a_raised_stop_flag_interrupts_before_the_first_step() {
        let mut env = env(0.05);
        let p = tmp("stop");
        let stop = AtomicBool::new(true);
        let played = play(&mut env, Record::Hardware, Some(&p), Some(&stop), None).unwrap();
        assert!(matches!(played.ending, Ending::Interrupted));
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::remove_file(&p).unwrap();
        assert_eq!(text.lines().count(), 1, "only the header: {text}");
        assert!(text.starts_with("t,cmd."));
        assert_eq!(played.largest_gap, 0.0);
    }

    #[test]
    fn a_replay_records_a_track_to_its_end_at_the_asked_rate() {
        let mut env = env(0.2);
        let spec = TrackSpec { name: "tree".into(), hz: 50.0 };
        let played = play(&mut env, Record::Simulation, None, None, Some(&spec)).unwrap();
        let track = played.track.unwrap();
        track.check().unwrap();
        // t = 0, then every 4th of 40 steps at 200 Hz.
        assert_eq!(track.frames.len(), 11);
        assert_eq!(track.frames.last().unwrap().t, env.robot().unwrap().time());
        assert!(track.note.contains("m forward"), "{}", track.note);
    }

    /// A replay of `engine` to a CSV, with the track the recorder kept of every step.
    fn replayed(engine: Engine, seconds: f64, name: &str) -> (EnvConfig, Track, std::path::PathBuf) {
        let mut cfg = EnvConfig::preset("bioloid8-arm").unwrap();
        cfg.episode_seconds = seconds;
        cfg.mode = Mode::Cpg;
        cfg.sim.engine = engine;
        let mut env = simulation(cfg.clone(), None).unwrap();
        let p = tmp(name);
        let spec = TrackSpec { name: "recorded".into(), hz: 1e9 };
        let played = play(&mut env, Record::Simulation, Some(&p), None, Some(&spec)).unwrap();
        (cfg, played.track.unwrap(), p)
    }

    #[test]
    fn a_csv_trajectory_draws_the_robot_where_the_replay_had_it() {
        for engine in [Engine::Tree, Engine::Rapier] {
            let (cfg, recorded, p) = replayed(engine, 0.6, &format!("fk-{engine:?}"));
            let track = track_from_csv(&p, cfg, 1e9).unwrap();
            std::fs::remove_file(&p).unwrap();
            assert_eq!(track.scene.links, recorded.scene.links);
            assert!(track.scene.cpg.is_empty() && track.frames.iter().all(|f| f.cpg.is_empty()));
            // The CSV has every step after the reset; the recorder the reset too.
            assert_eq!(track.frames.len() + 1, recorded.frames.len());
            let (mut worst, mut same_contacts) = (0.0f64, 0);
            for (f, r) in track.frames.iter().zip(&recorded.frames[1..]) {
                assert_eq!(f.t, r.t);
                for (a, b) in f.poses.iter().zip(&r.poses) {
                    worst = worst.max((0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max));
                }
                same_contacts += usize::from(f.contacts == r.contacts);
                assert_eq!(f.bars.len(), r.bars.len());
                for (a, b) in f.bars.iter().zip(&r.bars) {
                    assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 2e-4), "{engine:?} at {}: bar {a:?} vs {b:?}", f.t);
                }
            }
            // Kinematics from the torso and the joint angles puts every link within a
            // millimetre of where the engine had it (links past held joints included).
            assert!(worst <= 1e-3, "{engine:?}: a link {worst} m from the engine's pose");
            // Contacts by sole height agree with the engine's on most steps: they part
            // only while a sole lands or lifts.
            let share = same_contacts as f64 / track.frames.len() as f64;
            assert!(share >= 0.9, "{engine:?}: contacts agree on {share:.2} of the steps");
            assert!(track.frames.iter().any(|f| f.contacts.contains(&true)), "{engine:?}: the soles never touch");
        }
    }

    #[test]
    fn a_csv_trajectory_keeps_rows_at_the_pages_rate_and_the_last_one() {
        let (cfg, recorded, p) = replayed(Engine::Tree, 0.3, "rate");
        let track = track_from_csv(&p, cfg, 50.0).unwrap();
        std::fs::remove_file(&p).unwrap();
        track.check().unwrap();
        let times: Vec<f64> = track.frames.iter().map(|f| f.t).collect();
        assert_eq!(times.last(), recorded.frames.last().map(|f| &f.t));
        for w in times[..times.len() - 1].windows(2) {
            assert!((w[1] - w[0] - 0.02).abs() < 1e-6, "{times:?}");
        }
        assert!(track.note.contains("trajectory of") && track.name.contains("rate"), "{} {}", track.name, track.note);
    }

    #[test]
    fn a_csv_without_the_columns_it_needs_is_refused_naming_them_all() {
        let (cfg, _, p) = replayed(Engine::Tree, 0.05, "cols");
        let text = std::fs::read_to_string(&p).unwrap();
        // Drop qx and the first two joints' columns.
        let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        let names = env(0.05).joint_names();
        let gone = ["qx", names[0].as_str(), names[1].as_str()];
        let keep: Vec<usize> = (0..header.len()).filter(|&i| !gone.contains(&header[i])).collect();
        let cut: String = text.lines().map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| f[i]).collect::<Vec<_>>().join(",") + "\n"
        }).collect();
        std::fs::write(&p, cut).unwrap();
        let e = format!("{:#}", track_from_csv(&p, cfg.clone(), 50.0).unwrap_err());
        assert!(e.contains(&format!("missing columns qx, {}, {}", names[0], names[1])), "{e}");
        assert!(e.contains(&p.display().to_string()), "{e}");
        // The real robot's trajectory has no torso pose: said so.
        let mut hw = env(0.02);
        play(&mut hw, Record::Hardware, Some(&p), None, None).unwrap();
        let e = format!("{:#}", track_from_csv(&p, cfg.clone(), 50.0).unwrap_err());
        assert!(e.contains("missing columns x, y, z, qw, qx, qy, qz,") && e.contains("--robot dynamixel"), "{e}");
        // A cell that is not a number is named by its line and column.
        let (_, _, q) = replayed(Engine::Tree, 0.05, "cell");
        let text = std::fs::read_to_string(&q).unwrap();
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        let mut row: Vec<String> = lines[3].split(',').map(String::from).collect();
        row[3] = "high".into();
        lines[3] = row.join(",");
        std::fs::write(&q, lines.join("\n")).unwrap();
        let e = format!("{:#}", track_from_csv(&q, cfg, 50.0).unwrap_err());
        assert!(e.contains("line 4, column z: \"high\" is not a finite number"), "{e}");
        std::fs::remove_file(&p).unwrap();
        std::fs::remove_file(&q).unwrap();
    }

    #[test]
    fn hardware_rows_have_five_decimals() {
        let mut env = env(0.01);
        let p = tmp("hw");
        play(&mut env, Record::Hardware, Some(&p), None, None).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::remove_file(&p).unwrap();
        for row in text.lines().skip(1) {
            for f in row.split(',') {
                let (_, frac) = f.split_once('.').unwrap();
                assert_eq!(frac.len(), 5, "{f}");
            }
        }
    }
}
