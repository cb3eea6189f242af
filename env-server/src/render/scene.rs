//! What a frame shows, as world-space polygons: the ground's checker tiles, each link's
//! collision boxes and the supports (rods, the side arm, the fixed stand), each box
//! face with its outward normal for flat shading.

use crate::robot::{Robot, SimRobot, Support};
use rapier3d::math::{Pose, Vector};

/// An RGB colour.
pub type Rgb = [u8; 3];

const TORSO: Rgb = [70, 90, 140];
const RIGHT: Rgb = [200, 200, 205];
const LEFT: Rgb = [150, 155, 165];
const SOLE: Rgb = [220, 120, 40];
const SUPPORT: Rgb = [90, 90, 90];
/// The ground's light tiles (the ground is not shaded).
pub const TILE_LIGHT: Rgb = [185, 190, 180];
/// The ground's dark tiles.
pub const TILE_DARK: Rgb = [150, 158, 148];

/// Edge of a ground tile (m).
const TILE: f32 = 0.1;
/// Tiles drawn on each side of the followed point, along x and y: enough to fill the
/// frame's lower part from the default camera.
const TILES_X: i32 = 16;
const TILES_Y: [i32; 2] = [-8, 16];
/// Thickness of drawn support bars (m).
pub const BAR: f32 = 0.012;
/// How far to the robot's left the side arm's post stands (m).
const ARM_REACH: f32 = 0.30;
/// How far above the torso the fixed stand's post reaches (m).
const STAND_HEIGHT: f32 = 0.35;

/// A flat convex polygon to fill.
#[derive(Debug, Clone, PartialEq)]
pub struct Face {
    /// Corners in order around the face (world frame, m).
    pub corners: [Vector; 4],
    /// Outward unit normal; none for the ground, which is lit evenly.
    pub normal: Option<Vector>,
    /// Base colour, before shading.
    pub colour: Rgb,
}

impl Face {
    /// The mean of the corners.
    pub fn centroid(&self) -> Vector {
        self.corners.iter().copied().sum::<Vector>() / 4.0
    }
}

/// Corner indices of each box face, for corners numbered as
/// [`crate::robot::model::BoxShape::corners`] numbers them (bit 4 is +x, 2 is +y, 1 is +z),
/// in order around the face.
const BOX_FACES: [[usize; 4]; 6] = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]];

/// The six faces of a box given by its eight world-space corners.
fn box_faces(corners: &[Vector; 8], colour: Rgb, out: &mut Vec<Face>) {
    let centre = corners.iter().copied().sum::<Vector>() / 8.0;
    for f in BOX_FACES {
        let face = [corners[f[0]], corners[f[1]], corners[f[2]], corners[f[3]]];
        let mid = face.iter().copied().sum::<Vector>() / 4.0;
        // From the box centre: the normal of a degenerate (flat) box still points out.
        let normal = (mid - centre).try_normalize();
        out.push(Face { corners: face, normal, colour });
    }
}

/// The corners of a bar of square section `BAR` from `a` to `b`, numbered as box corners.
fn bar(a: Vector, b: Vector) -> [Vector; 8] {
    let axis = b - a;
    let side = if axis.cross(Vector::Z).length_squared() > 1e-12 { axis.cross(Vector::Z).normalize() } else { Vector::X };
    let lift = axis.cross(side).normalize_or_zero();
    let h = BAR / 2.0;
    std::array::from_fn(|k| {
        let end = if k & 4 == 0 { a } else { b };
        let s = if k & 2 == 0 { -h } else { h };
        let l = if k & 1 == 0 { -h } else { h };
        end + side * s + lift * l
    })
}

fn link_colour(name: &str) -> Rgb {
    if name.ends_with("foot") {
        SOLE
    } else if name.starts_with("r_") {
        RIGHT
    } else if name.starts_with("l_") {
        LEFT
    } else {
        TORSO
    }
}

/// The robot's and the supports' faces, in the robot's current state.
pub fn robot_faces(robot: &SimRobot) -> Vec<Face> {
    let model = robot.model();
    let mut out = Vec::new();
    for (li, link) in model.links.iter().enumerate() {
        let Some(pose) = robot.link_pose(li) else { continue };
        for b in &link.boxes {
            let world: Pose = pose * b.pose;
            let mut corners = [Vector::ZERO; 8];
            for (c, p) in corners.iter_mut().zip(b.corners()) {
                *c = world.transform_point(p);
            }
            box_faces(&corners, link_colour(&link.name), &mut out);
        }
    }
    for (a, b) in support_bars(robot) {
        box_faces(&bar(a, b), SUPPORT, &mut out);
    }
    out
}

/// The supports in the robot's current state, as bars of section [`BAR`] from one end to
/// the other (world frame): the rods and their skids, the side arm's reach and post, the
/// fixed stand's post. Shared with the browser views, so both draw the same supports.
pub fn support_bars(robot: &SimRobot) -> Vec<(Vector, Vector)> {
    let torso = robot.torso();
    support_bars_at(robot, Pose::from_parts(torso.position, torso.rotation))
}

/// The supports of `robot` with its torso at `torso_pose`, wherever the physics has it:
/// for a trajectory played back by kinematics (`cpggym-ga replay --csv` files on a
/// replay page), whose torso pose comes from the file.
pub fn support_bars_at(robot: &SimRobot, torso_pose: Pose) -> Vec<(Vector, Vector)> {
    let cfg = robot.config();
    let origin = torso_pose.translation;
    let mut out = Vec::new();
    match cfg.support {
        Support::None => {}
        Support::Rods4 | Support::Rods2 => {
            for tip in cfg.support.rod_tips(&cfg.rods, robot.start_height()) {
                let (a, b) = (torso_pose.transform_point(Vector::from(tip.a)), torso_pose.transform_point(Vector::from(tip.b)));
                out.push((origin, (a + b) / 2.0));
                if a != b {
                    out.push((a, b));
                }
            }
        }
        Support::Arm => {
            let elbow = Vector::new(origin.x, origin.y + ARM_REACH, origin.z);
            out.push((origin, elbow));
            out.push((elbow, Vector::new(elbow.x, elbow.y, 0.0)));
        }
        Support::Fixed => out.push((origin, origin + Vector::new(0.0, 0.0, STAND_HEIGHT))),
    }
    out
}

/// The checker tiles of the ground around the point (`x`, `y`), on a grid fixed in the
/// world so that the tiles slide by as the camera follows the robot.
pub fn ground_faces(x: f32, y: f32) -> Vec<Face> {
    let (i0, j0) = ((x / TILE).floor() as i32, (y / TILE).floor() as i32);
    let mut out = Vec::new();
    for i in i0 - TILES_X..i0 + TILES_X {
        for j in j0 + TILES_Y[0]..j0 + TILES_Y[1] {
            let (x0, y0) = (i as f32 * TILE, j as f32 * TILE);
            let corners = [
                Vector::new(x0, y0, 0.0),
                Vector::new(x0 + TILE, y0, 0.0),
                Vector::new(x0 + TILE, y0 + TILE, 0.0),
                Vector::new(x0, y0 + TILE, 0.0),
            ];
            let colour = if (i + j).rem_euclid(2) == 0 { TILE_LIGHT } else { TILE_DARK };
            out.push(Face { corners, normal: None, colour });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_faces_point_outwards_and_bars_span_their_ends() {
        let corners: [Vector; 8] = std::array::from_fn(|k| Vector::new((k & 4) as f32 / 4.0, (k & 2) as f32 / 2.0, (k & 1) as f32));
        let mut faces = Vec::new();
        box_faces(&corners, SOLE, &mut faces);
        let centre = Vector::splat(0.5);
        for f in &faces {
            let n = f.normal.unwrap();
            assert!((f.centroid() - centre).dot(n) > 0.49, "{f:?}");
            // Every corner of a face lies in the plane through its centroid along the normal.
            for c in f.corners {
                assert!((c - f.centroid()).dot(n).abs() < 1e-6);
            }
        }
        let b = bar(Vector::ZERO, Vector::new(0.0, 0.0, 1.0));
        assert!(b.iter().all(|c| c.x.abs() <= BAR && c.y.abs() <= BAR), "a vertical bar is thin: {b:?}");
        assert_eq!((b[0].z, b[7].z), (0.0, 1.0));
    }
}
