//! The world description of the simulator: fiducial markers and gates with their ids
//! and poses in the fixed frame, parsed from a RON parameter
//! (`ParamKind::ron::<World>("World")`).
//!
//! Frames: every pose is in the fixed frame (origin at the reference marker, x
//! horizontal, y up, z out of the marker plane towards the drone). A marker's own
//! frame is x right, y up, z out of its face (the marker frame of `frames.rs`); the
//! thesis assumes vertical markers and gates (5.5), so a pose is a position and a
//! heading `psi` about +y_fixed: psi = 0 faces +z_fixed like the reference marker.
//!
//! ```ron
//! (
//!     markers: [(id: 0, p_fixed: (0.0, 0.0, 0.0), size: 0.16)],
//!     gates: [(id: 3, p_fixed: (1.0, 0.0, -5.0), psi: 0.3, tag_offset: (0.0, 0.45, 0.0))],
//! )
//! ```
//!
//! Numbers must be written as floats (`1.0`, not `1`) where a float is expected.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

fn default_size() -> f64 {
    0.16
}
fn default_gate_w() -> f64 {
    0.8
}

/// A fiducial marker (AprilTag / ArUco) fixed in the world.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Marker {
    pub id: u32,
    /// Centre of the marker, fixed frame, m.
    pub p_fixed: (f64, f64, f64),
    /// Heading of the marker's face normal about +y_fixed, rad.
    #[serde(default)]
    pub psi: f64,
    /// Side of the black square, m.
    #[serde(default = "default_size")]
    pub size: f64,
}

/// A gate (chapter 5): a square opening identified by the tag mounted on it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gate {
    /// The id of its tag.
    pub id: u32,
    /// Centre of the opening, fixed frame, m.
    pub p_fixed: (f64, f64, f64),
    /// Heading of the gate (its tag faces +z of the gate frame), rad.
    #[serde(default)]
    pub psi: f64,
    /// Side of the opening, m.
    #[serde(default = "default_gate_w")]
    pub width: f64,
    /// Centre of the tag in the gate frame (x right, y up, z out of the face), m.
    #[serde(default)]
    pub tag_offset: (f64, f64, f64),
    /// Side of the tag, m.
    #[serde(default = "default_size")]
    pub tag_size: f64,
}

/// Everything the simulated camera can see.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct World {
    #[serde(default)]
    pub markers: Vec<Marker>,
    #[serde(default)]
    pub gates: Vec<Gate>,
}

impl Default for World {
    /// The chapter-4 scene: the reference marker (id 0, 0.16 m) at the origin.
    fn default() -> Self {
        Self {
            markers: vec![Marker {
                id: 0,
                p_fixed: (0.0, 0.0, 0.0),
                psi: 0.0,
                size: 0.16,
            }],
            gates: Vec::new(),
        }
    }
}

/// The RON text of [`World::default`], the default of the `world` parameters.
pub const DEFAULT_WORLD: &str =
    "(markers: [(id: 0, p_fixed: (0.0, 0.0, 0.0), psi: 0.0, size: 0.16)])";

/// A visible square tag: id, centre and orientation (q_fixed_marker), side.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tag {
    pub id: u32,
    pub p_fixed: Vector3<f64>,
    pub q_fixed_marker: UnitQuaternion<f64>,
    pub size: f64,
}

fn v3(t: (f64, f64, f64)) -> Vector3<f64> {
    Vector3::new(t.0, t.1, t.2)
}

/// Rotation of a vertical marker or gate with heading psi (about +y_fixed).
pub fn q_fixed_marker(psi: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), psi)
}

impl World {
    /// Checks ids are unique and numbers finite and sizes positive.
    pub fn validate(&self) -> Result<(), String> {
        let mut ids: Vec<u32> = self
            .markers
            .iter()
            .map(|m| m.id)
            .chain(self.gates.iter().map(|g| g.id))
            .collect();
        ids.sort_unstable();
        if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
            return Err(format!("tag id {} is used twice", w[0]));
        }
        let fin = |t: (f64, f64, f64)| t.0.is_finite() && t.1.is_finite() && t.2.is_finite();
        for m in &self.markers {
            if !(fin(m.p_fixed) && m.psi.is_finite() && m.size > 0.0 && m.size.is_finite()) {
                return Err(format!(
                    "marker {}: non-finite pose or non-positive size",
                    m.id
                ));
            }
        }
        for g in &self.gates {
            if !(fin(g.p_fixed)
                && fin(g.tag_offset)
                && g.psi.is_finite()
                && g.tag_size > 0.0
                && g.tag_size.is_finite()
                && g.width > 0.0
                && g.width.is_finite())
            {
                return Err(format!(
                    "gate {}: non-finite pose or non-positive size",
                    g.id
                ));
            }
        }
        Ok(())
    }

    /// Every tag of the world (markers first, then gate tags), in file order.
    pub fn tags(&self) -> Vec<Tag> {
        let mut v: Vec<Tag> = self
            .markers
            .iter()
            .map(|m| Tag {
                id: m.id,
                p_fixed: v3(m.p_fixed),
                q_fixed_marker: q_fixed_marker(m.psi),
                size: m.size,
            })
            .collect();
        v.extend(self.gates.iter().map(|g| {
            let q = q_fixed_marker(g.psi);
            Tag {
                id: g.id,
                p_fixed: v3(g.p_fixed) + q * v3(g.tag_offset),
                q_fixed_marker: q,
                size: g.tag_size,
            }
        }));
        v
    }

    /// The gate with tag `id`.
    pub fn gate(&self, id: u32) -> Option<&Gate> {
        self.gates.iter().find(|g| g.id == id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_defaults_and_validates() {
        let w: World = ron::from_str(DEFAULT_WORLD).unwrap();
        assert_eq!(w, World::default());
        let w: World = ron::from_str(
            "(markers: [(id: 0, p_fixed: (0.0, 0.0, 0.0))], gates: [(id: 3, p_fixed: (1.0, 0.0, -5.0), psi: 1.5707963267948966, tag_offset: (0.0, 0.5, 0.0))])",
        )
        .unwrap();
        assert!(w.validate().is_ok());
        let tags = w.tags();
        assert_eq!(tags.len(), 2);
        assert_eq!(tags[0].size, 0.16);
        // the gate tag sits 0.5 m above the opening's centre; the gate faces +x_fixed
        assert!((tags[1].p_fixed - Vector3::new(1.0, 0.5, -5.0)).norm() < 1e-12);
        assert!((tags[1].q_fixed_marker * Vector3::z() - Vector3::x()).norm() < 1e-12);
        let dup: World = ron::from_str("(markers: [(id: 1, p_fixed: (0.0, 0.0, 0.0))], gates: [(id: 1, p_fixed: (0.0, 0.0, 1.0))])").unwrap();
        assert!(dup.validate().unwrap_err().contains("twice"));
        assert!(
            ron::from_str::<World>("(markers: [(id: 1, p_fixed: (0.0, 0.0, 0.0), colour: 3)])")
                .is_err()
        );
    }
}
