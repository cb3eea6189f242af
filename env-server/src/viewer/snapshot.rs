//! What the browser views draw, as plain data: a robot's [`Scene`] (each link's
//! collision boxes, which links are soles, the names of the plotted CPG outputs) once,
//! and a [`Snapshot`] of its state (link poses, sole contacts, CPG outputs, support
//! bars) per frame. A replay page holds [`Track`]s of snapshots; the live view streams
//! them one at a time.
//!
//! Numbers are rounded to 0.1 mm and 1e-4 (quaternions, outputs) before they are
//! stored, as doubles so that JSON and MessagePack carry them alike: finer than any pixel, and it keeps a 20 s page near a megabyte. The rounding
//! is a pure function of the state, so the same episode gives the same file.

use crate::env::Env;
use crate::render::scene;
use crate::robot::{Robot, SimRobot, Support};
use rapier3d::math::{Pose, Rotation, Vector};
use serde::{Deserialize, Serialize};

/// The format name a replay file starts with, so a stray JSON file is told apart.
pub const FORMAT: &str = "cpggym-replay";
/// The version of the replay file format.
pub const VERSION: u32 = 1;

/// One collision box in its link's frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoxView {
    /// Full edge lengths (m).
    pub size: [f64; 3],
    /// Centre in the link frame (m).
    pub position: [f64; 3],
    /// Orientation in the link frame as a unit quaternion `w, x, y, z`.
    pub rotation: [f64; 4],
}

/// One link: its name and collision boxes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkView {
    /// URDF name.
    pub name: String,
    /// Collision boxes in the link frame.
    pub boxes: Vec<BoxView>,
}

/// The parts of a robot that do not move: what a view builds its meshes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Every link, in the model's order (the order of [`Snapshot::poses`]).
    pub links: Vec<LinkView>,
    /// Indices into `links` of the right and the left sole, whose boxes light up while
    /// [`Snapshot::contacts`] says they touch the ground.
    pub soles: [Option<usize>; 2],
    /// Names of the CPG outputs, one per oscillator (its joint's name).
    pub cpg: Vec<String>,
    /// How the robot is held; its bars are in each snapshot.
    pub support: Support,
    /// Thickness of the support bars (m).
    pub bar: f64,
}

/// A robot's state at one instant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// Simulated time since the episode's reset (s).
    pub t: f64,
    /// Each link's world pose as `x, y, z, qw, qx, qy, qz` (m; unit quaternion).
    pub poses: Vec<[f64; 7]>,
    /// Whether the right and the left sole touch the ground.
    pub contacts: [bool; 2],
    /// Each oscillator's output `o_i`.
    pub cpg: Vec<f64>,
    /// The support bars, each from `x, y, z` to `x, y, z` (world frame, m).
    pub bars: Vec<[f64; 6]>,
}

/// One recorded episode of a replay page.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Track {
    /// Shown in the legend, e.g. `tree` or `PPO`.
    pub name: String,
    /// Drawn as a translucent ghost over the others, so that where two runs part shows.
    pub ghost: bool,
    /// One line about the episode (distance, fall), shown beside its name.
    pub note: String,
    /// The robot.
    pub scene: Scene,
    /// Its states in time order.
    pub frames: Vec<Snapshot>,
}

/// A replay file: the tracks of one page.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Replay {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// The page's title.
    pub title: String,
    /// The episodes shown together.
    pub tracks: Vec<Track>,
}

/// `v` to the nearest multiple of `1/per`, as the double nearest that decimal (a
/// division, not a multiplication by the step, so that 0.1234 prints as `0.1234`).
fn round(v: f64, per: f64) -> f64 {
    let r = (v * per).round() / per;
    // -0.0 prints as "-0"; one zero is enough.
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

/// How near the ground a sole's lowest corner is taken to touch it, for states posed by
/// kinematics (m): the physics' contacts hold soles a fraction of a millimetre in or
/// above the ground, and a lifted sole clears it by centimetres.
pub const SOLE_CONTACT: f32 = 0.003;

/// Lengths (m) to 0.1 mm.
const LENGTH: f64 = 1e4;
/// Unitless numbers (quaternion parts, CPG outputs) to 1e-4.
const UNIT: f64 = 1e4;

fn pose7(p: &Pose) -> [f64; 7] {
    let (t, q) = (p.translation, p.rotation);
    let (l, u) = (|c: f32| round(c as f64, LENGTH), |c: f32| round(c as f64, UNIT));
    [l(t.x), l(t.y), l(t.z), u(q.w), u(q.x), u(q.y), u(q.z)]
}

fn v3(v: Vector) -> [f64; 3] {
    [v.x, v.y, v.z].map(|c| round(c as f64, LENGTH))
}

impl Scene {
    /// The scene of a simulated robot driven by `cpg_names.len()` oscillators.
    pub fn of_robot(robot: &SimRobot, cpg_names: Vec<String>) -> Self {
        let model = robot.model();
        let links: Vec<LinkView> = model
            .links
            .iter()
            .map(|l| LinkView {
                name: l.name.clone(),
                boxes: l
                    .boxes
                    .iter()
                    .map(|b| {
                        let q = b.pose.rotation;
                        BoxView { size: b.size.map(|s| round(s as f64, LENGTH)), position: v3(b.pose.translation), rotation: [q.w, q.x, q.y, q.z].map(|c| round(c as f64, UNIT)) }
                    })
                    .collect(),
            })
            .collect();
        let sole = |prefix: &str| links.iter().position(|l| l.name.starts_with(prefix) && l.name.ends_with("foot"));
        Self { soles: [sole("r_"), sole("l_")], links, cpg: cpg_names, support: robot.config().support, bar: scene::BAR as f64 }
    }

    /// The scene of `env`'s current episode; none before the first reset or over the
    /// real robot, whose link poses nothing measures.
    pub fn of_env(env: &Env) -> Option<Self> {
        let robot = env.robot()?;
        let n = env.network().map_or(0, |n| n.len());
        let joints = env.joint_names();
        // One oscillator per driven joint is the rule; a network of another size gets
        // numbered names rather than wrong ones.
        let names = if joints.len() == n { joints } else { (0..n).map(|i| format!("o{i}")).collect() };
        Some(Self::of_robot(robot, names))
    }
}

impl Snapshot {
    /// The state of a simulated robot at `t`, with `cpg` its oscillators' outputs.
    pub fn of_robot(robot: &SimRobot, t: f64, cpg: impl Iterator<Item = f64>) -> Self {
        let n = robot.model().links.len();
        // A link the engine does not report (none today) stays at the origin rather
        // than shifting every later link's index.
        let poses = (0..n).map(|i| robot.link_pose(i).map(|p| pose7(&p)).unwrap_or([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])).collect();
        let bars = scene::support_bars(robot)
            .into_iter()
            .map(|(a, b)| {
                let (a, b) = (v3(a), v3(b));
                [a[0], a[1], a[2], b[0], b[1], b[2]]
            })
            .collect();
        Self { t, poses, contacts: robot.foot_contacts(), cpg: cpg.map(|o| round(o, UNIT)).collect(), bars }
    }

    /// `robot` posed by kinematics alone at `t`: its torso at `torso` (`x, y, z, qw, qx,
    /// qy, qz`, as in [`Snapshot::poses`]; the quaternion is normalised) and every model
    /// joint at `q` (model order), wherever its physics has it. For trajectories that
    /// hold only a torso pose and joint angles (`cpggym-ga replay --csv`): a sole
    /// touches when its lowest corner is within [`SOLE_CONTACT`] of the ground, and
    /// there are no CPG outputs.
    pub fn posed(robot: &SimRobot, t: f64, torso: [f64; 7], q: &[f32]) -> Self {
        let [x, y, z, qw, qx, qy, qz] = torso.map(|c| c as f32);
        let torso = Pose::from_parts(Vector::new(x, y, z), Rotation::from_xyzw(qx, qy, qz, qw).normalize());
        let model = robot.model();
        let links = model.forward_kinematics(torso, q);
        let soles = ["r_", "l_"].map(|side| model.links.iter().position(|l| l.name.starts_with(side) && l.name.ends_with("foot")));
        let contacts = soles.map(|sole| {
            sole.is_some_and(|k| {
                let lowest = model.links[k].boxes.iter().flat_map(|b| {
                    let world = links[k] * b.pose;
                    b.corners().map(move |c| world.transform_point(c).z)
                });
                lowest.fold(f32::INFINITY, f32::min) <= SOLE_CONTACT
            })
        });
        let bars = scene::support_bars_at(robot, torso)
            .into_iter()
            .map(|(a, b)| {
                let (a, b) = (v3(a), v3(b));
                [a[0], a[1], a[2], b[0], b[1], b[2]]
            })
            .collect();
        Self { t, poses: links.iter().map(pose7).collect(), contacts, cpg: Vec::new(), bars }
    }

    /// The state of `env`'s current episode; none before the first reset or over the
    /// real robot.
    pub fn of_env(env: &Env) -> Option<Self> {
        let robot = env.robot()?;
        let net = env.network();
        Some(Self::of_robot(robot, robot.time(), net.into_iter().flat_map(|n| n.outputs())))
    }
}

/// Collects an episode's snapshots at a fixed rate, for a replay page.
pub struct Recorder {
    /// Record one step in this many.
    every: u64,
    steps: u64,
    /// Whether the last step seen was recorded, so [`Recorder::finish`] adds the last
    /// state only when it is missing.
    last_recorded: bool,
    track: Track,
}

impl Recorder {
    /// Frames a second a replay page is recorded at when the caller names no rate:
    /// smooth to the eye, and a 20 s episode stays about a megabyte.
    pub const DEFAULT_HZ: f64 = 50.0;

    /// A recorder of `env`'s episode, already reset, at about `hz` frames a second of
    /// simulated time for steps of `step_seconds`; its first frame is the state now.
    /// None if `env` has nothing to draw (not reset, or the real robot).
    pub fn start(env: &Env, name: &str, step_seconds: f64, hz: f64) -> Option<Self> {
        let scene = Scene::of_env(env)?;
        let every = if hz > 0.0 && step_seconds > 0.0 { ((1.0 / hz) / step_seconds).round().max(1.0) as u64 } else { 1 };
        let mut r = Self { every, steps: 0, last_recorded: true, track: Track { name: name.to_string(), ghost: false, note: String::new(), scene, frames: Vec::new() } };
        r.track.frames.extend(Snapshot::of_env(env));
        Some(r)
    }

    /// Called after every step of the episode: keeps one in [`Recorder::start`]'s
    /// interval.
    pub fn record(&mut self, env: &Env) {
        self.steps += 1;
        self.last_recorded = self.steps.is_multiple_of(self.every);
        if self.last_recorded {
            self.track.frames.extend(Snapshot::of_env(env));
        }
    }

    /// The track, with `env`'s final state if the last step was not kept, so that the
    /// page ends where the episode did.
    pub fn finish(mut self, env: &Env, note: String) -> Track {
        if !self.last_recorded {
            self.track.frames.extend(Snapshot::of_env(env));
        }
        self.track.note = note;
        self.track
    }
}

impl Replay {
    /// A replay file of `tracks` under `title`.
    pub fn new(title: &str, tracks: Vec<Track>) -> Self {
        Self { format: FORMAT.into(), version: VERSION, title: title.into(), tracks }
    }

    /// Reads a replay file's text (`source` names it in errors). Missing fields are
    /// listed together, each with its path (`tracks[0].scene.soles`), rather than one
    /// at a time as serde would.
    pub fn from_json(text: &str, source: &str) -> anyhow::Result<Self> {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| anyhow::anyhow!("{source}: not JSON: {e}"))?;
        let mut missing = Vec::new();
        check_replay(&v, &mut missing);
        if !missing.is_empty() {
            anyhow::bail!("{source}: not a complete {FORMAT} file: missing {}", missing.join(", "));
        }
        if v["format"] != FORMAT {
            anyhow::bail!("{source}: format is {}, expected {FORMAT:?}", v["format"]);
        }
        if v["version"] != VERSION {
            anyhow::bail!("{source}: version {} of the replay format; this build reads version {VERSION}", v["version"]);
        }
        let r: Replay = serde_json::from_value(v).map_err(|e| anyhow::anyhow!("{source}: {e}"))?;
        for (i, t) in r.tracks.iter().enumerate() {
            t.check().map_err(|e| anyhow::anyhow!("{source}: tracks[{i}] ({}): {e}", t.name))?;
        }
        Ok(r)
    }

    /// Reads a replay file.
    pub fn read(path: &std::path::Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))?;
        Self::from_json(&text, &path.display().to_string())
    }
}

impl Track {
    /// Checks that every frame fits the scene: a pose per link, an output per named
    /// oscillator, times that do not run backwards, and sole indices that name links.
    pub fn check(&self) -> anyhow::Result<()> {
        let n = self.scene.links.len();
        if let Some(s) = self.scene.soles.iter().flatten().find(|&&s| s >= n) {
            anyhow::bail!("sole link {s} of {n} links");
        }
        if self.frames.is_empty() {
            anyhow::bail!("no frames");
        }
        let mut last = f64::NEG_INFINITY;
        for (k, f) in self.frames.iter().enumerate() {
            if f.poses.len() != n {
                anyhow::bail!("frames[{k}] has {} poses for {n} links", f.poses.len());
            }
            if f.cpg.len() != self.scene.cpg.len() {
                anyhow::bail!("frames[{k}] has {} CPG outputs for {} named", f.cpg.len(), self.scene.cpg.len());
            }
            if f.t.is_nan() || f.t < last {
                anyhow::bail!("frames[{k}] at t = {} comes after t = {last}", f.t);
            }
            last = f.t;
        }
        Ok(())
    }
}

/// Adds to `missing` the path of every required field `v` lacks.
fn require(v: &serde_json::Value, at: &str, fields: &[&str], missing: &mut Vec<String>) {
    for f in fields {
        if v.get(f).is_none() {
            missing.push(if at.is_empty() { (*f).to_string() } else { format!("{at}.{f}") });
        }
    }
}

fn check_replay(v: &serde_json::Value, missing: &mut Vec<String>) {
    require(v, "", &["format", "version", "title", "tracks"], missing);
    let Some(tracks) = v.get("tracks").and_then(|t| t.as_array()) else { return };
    for (i, t) in tracks.iter().enumerate() {
        let at = format!("tracks[{i}]");
        require(t, &at, &["name", "ghost", "note", "scene", "frames"], missing);
        if let Some(s) = t.get("scene") {
            require(s, &format!("{at}.scene"), &["links", "soles", "cpg", "support", "bar"], missing);
        }
        // Every frame is checked, but a field missing from all of them is named once,
        // with the first frame that lacks it and the count.
        if let Some(frames) = t.get("frames").and_then(|f| f.as_array()) {
            for f in ["t", "poses", "contacts", "cpg", "bars"] {
                let lacking: Vec<usize> = frames.iter().enumerate().filter(|(_, x)| x.get(f).is_none()).map(|(k, _)| k).collect();
                if let Some(&first) = lacking.first() {
                    let more = if lacking.len() > 1 { format!(" (and {} more frames)", lacking.len() - 1) } else { String::new() };
                    missing.push(format!("{at}.frames[{first}].{f}{more}"));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EnvConfig, Mode};

    fn env() -> Env {
        let mut cfg = EnvConfig::preset("bioloid8-arm").unwrap();
        cfg.mode = Mode::Cpg;
        // Long enough for the 7 control periods a test steps.
        cfg.episode_seconds = 1.0;
        let mut env = Env::new(cfg).unwrap();
        env.reset(Some(0)).unwrap();
        env
    }

    fn recorded(env: &mut Env) -> Track {
        let dt = env.step_seconds();
        let mut rec = Recorder::start(env, "test", dt, 1.0 / (3.0 * dt)).unwrap();
        let zeros = vec![0.0f32; env.action_space().len()];
        for _ in 0..7 {
            env.step(&zeros).unwrap();
            rec.record(env);
        }
        rec.finish(env, "note".into())
    }

    #[test]
    fn a_scene_names_the_soles_and_one_output_per_driven_joint() {
        let env = env();
        let s = Scene::of_env(&env).unwrap();
        let [r, l] = s.soles.map(|i| s.links[i.unwrap()].name.clone());
        assert_eq!((r.as_str(), l.as_str()), ("r_foot", "l_foot"));
        assert_eq!(s.cpg, env.joint_names());
        assert_eq!(s.support, Support::Arm);
        assert!(s.links.iter().map(|l| l.boxes.len()).sum::<usize>() >= s.links.len());
    }

    #[test]
    fn a_recorder_keeps_every_third_step_and_the_last_and_the_state_follows_the_robot() {
        let mut env = env();
        let t = recorded(&mut env);
        // t = 0, steps 3 and 6, and the last (7).
        let times: Vec<f64> = t.frames.iter().map(|f| f.t).collect();
        assert_eq!(times.len(), 4, "{times:?}");
        assert_eq!(times[0], 0.0);
        assert!((times[3] - 7.0 * env.step_seconds()).abs() < 1e-9, "{times:?}");
        t.check().unwrap();
        // Standing, soles on the ground (contacts are found by the first physics step,
        // so not yet at the reset); the arm is two bars.
        assert_eq!(t.frames[1].contacts, [true, true]);
        assert_eq!(t.frames[0].bars.len(), 2);
        let torso = env.robot().unwrap().torso().position;
        let last = &t.frames[3].poses[0];
        assert!((last[0] - torso.x as f64).abs() <= 1e-4 && (last[2] - torso.z as f64).abs() <= 1e-4, "{last:?} vs {torso:?}");
        // The CPG runs from the start, so its outputs change.
        assert_ne!(t.frames[0].cpg, t.frames[3].cpg);
    }

    #[test]
    fn the_same_episode_gives_the_same_file() {
        let (a, b) = (recorded(&mut env()), recorded(&mut env()));
        let text = |t: Track| serde_json::to_string(&Replay::new("x", vec![t])).unwrap();
        assert_eq!(text(a), text(b));
    }

    #[test]
    fn a_replay_file_round_trips_and_missing_fields_are_named_together() {
        let r = Replay::new("title", vec![recorded(&mut env())]);
        let text = serde_json::to_string(&r).unwrap();
        assert_eq!(Replay::from_json(&text, "r.json").unwrap(), r);
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["tracks"][0]["scene"].as_object_mut().unwrap().remove("soles");
        for f in v["tracks"][0]["frames"].as_array_mut().unwrap() {
            f.as_object_mut().unwrap().remove("contacts");
        }
        v["tracks"][0]["frames"][2].as_object_mut().unwrap().remove("poses");
        v.as_object_mut().unwrap().remove("title");
        let e = Replay::from_json(&v.to_string(), "r.json").unwrap_err().to_string();
        for part in ["r.json", "title", "tracks[0].scene.soles", "tracks[0].frames[0].contacts (and 3 more frames)", "tracks[0].frames[2].poses"] {
            assert!(e.contains(part), "{part} not in: {e}");
        }
    }

    #[test]
    fn a_track_whose_frames_do_not_fit_its_scene_is_refused() {
        let mut t = recorded(&mut env());
        t.frames[1].poses.pop();
        let text = serde_json::to_string(&Replay::new("x", vec![t])).unwrap();
        let e = Replay::from_json(&text, "r.json").unwrap_err().to_string();
        assert!(e.contains("frames[1] has 18 poses for 19 links"), "{e}");
    }
}
