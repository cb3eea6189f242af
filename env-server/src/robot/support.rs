//! External supports from the seed report: none, the side support arm, and support rods.

use serde::{Deserialize, Serialize};

/// How the robot is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
#[value(rename_all = "lowercase")]
pub enum Support {
    /// Free-standing.
    #[default]
    None,
    /// The external support arm: the torso keeps to the sagittal plane (no lateral
    /// translation, roll or yaw); forward motion, height and pitch are free. Modelled as
    /// an exact reduced-coordinate joint (x, z, pitch) between the world and the torso.
    Arm,
    /// Four rods fixed to the torso, tips towards the four diagonals, just above the
    /// ground: they catch a fall in any direction.
    Rods4,
    /// Two rods fixed to the torso, left and right, each ending in a fore-aft skid.
    Rods2,
    /// The torso is fixed in the world at its start pose: a test stand for the servos.
    Fixed,
}

/// Geometry of the support rods (m, in the torso frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RodParams {
    /// Horizontal reach of each rod tip from the torso axis. Default 0.30: longer than
    /// a leg, so that pushing legs cannot lever the robot over its rods.
    pub reach: f32,
    /// Clearance of the tips above the ground in the start pose. Default 0.03.
    pub clearance: f32,
    /// Radius of the tips. Default 0.01.
    pub tip_radius: f32,
    /// Half length of the `rods2` skids along x. Default 0.09.
    pub skid_half_length: f32,
    /// Friction coefficient of the tips: low, so a rod catches but does not brake. Default 0.02.
    pub friction: f32,
}

impl Default for RodParams {
    fn default() -> Self {
        Self { reach: 0.30, clearance: 0.03, tip_radius: 0.01, skid_half_length: 0.09, friction: 0.02 }
    }
}

/// A rod tip: a capsule between two points in the torso frame (equal points: a sphere).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RodTip {
    /// One end of the tip's axis.
    pub a: [f32; 3],
    /// The other end.
    pub b: [f32; 3],
}

impl Support {
    /// Rod tips in the torso frame, for a torso origin `height` above the ground.
    pub fn rod_tips(&self, p: &RodParams, height: f32) -> Vec<RodTip> {
        let z = -(height - p.clearance - p.tip_radius);
        match self {
            Support::Rods4 => {
                let d = p.reach / std::f32::consts::SQRT_2;
                [(d, d), (d, -d), (-d, d), (-d, -d)].iter().map(|&(x, y)| RodTip { a: [x, y, z], b: [x, y, z] }).collect()
            }
            Support::Rods2 => [p.reach, -p.reach]
                .iter()
                .map(|&y| RodTip { a: [-p.skid_half_length, y, z], b: [p.skid_half_length, y, z] })
                .collect(),
            Support::None | Support::Arm | Support::Fixed => Vec::new(),
        }
    }
}
