//! Messages of the vision pipeline (thesis 4.1-4.4, chapter 5): the camera pose a
//! rendered camera is placed at, and the image corners of the detected tags.
//! Frames as in [`super::frames`]; pixel convention of `camera_model`: pixel (0, 0) is
//! the centre of the top-left pixel, u right, v down.

use super::MAX_MARKERS;
use super::Message;
use nalgebra::{UnitQuaternion, Vector2, Vector3};

/// Pose of the camera in the fixed frame (input of the rendered camera).
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "CameraPose")]
pub struct CameraPose {
    /// Optical centre of the camera in the fixed frame, m.
    pub p_cam_fixed: Vector3<f64>,
    /// Camera axes (x right, y down, z optical axis) expressed in the fixed frame:
    /// rotates camera vectors into the fixed frame.
    pub q_fixed_cam: UnitQuaternion<f64>,
    /// Tick at which the camera is at this pose (the shutter time of the frame
    /// rendered from it, which becomes the frame's and the detections' `capture_tick`).
    pub capture_tick: u64,
}

/// One detected tag: id and its four image corners, px (distorted image).
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "TagCorners")]
pub struct TagCorners {
    pub id: u32,
    /// Corners in the order of the tag's own frame seen from the front: top-left,
    /// top-right, bottom-right, bottom-left of the upright tag (marker frame
    /// (−s/2, +s/2), (+s/2, +s/2), (+s/2, −s/2), (−s/2, −s/2)), pixels.
    pub corners: [Vector2<f64>; 4],
}

/// The image corners of all tags found in one frame (companion of `MarkerDetections`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "TagDetections")]
pub struct TagDetections {
    /// Tick at which the frame was captured.
    pub capture_tick: u64,
    /// Number of valid entries in `tags`.
    pub count: u32,
    pub tags: [TagCorners; MAX_MARKERS],
}

impl TagDetections {
    pub fn iter(&self) -> impl Iterator<Item = &TagCorners> {
        self.tags.iter().take(self.count as usize)
    }

    /// Adds a tag; false (and nothing added) when already full.
    pub fn push(&mut self, t: TagCorners) -> bool {
        match self.tags.get_mut(self.count as usize) {
            Some(slot) => {
                *slot = t;
                self.count += 1;
                true
            }
            None => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::MsgType;

    #[test]
    fn columns_and_push() {
        let c = MsgType::of::<CameraPose>().columns();
        assert_eq!(c[0], "p_cam_fixed.x");
        assert_eq!(c[3], "q_fixed_cam.w");
        let c = MsgType::of::<TagDetections>().columns();
        assert!(c.contains(&"tags.0.corners.3.y".to_string()), "{c:?}");
        let mut d = TagDetections::default();
        for i in 0..MAX_MARKERS as u32 {
            assert!(d.push(TagCorners {
                id: i,
                ..Default::default()
            }));
        }
        assert!(!d.push(TagCorners::default()));
        assert_eq!(d.iter().map(|t| t.id).sum::<u32>(), 28);
    }
}
