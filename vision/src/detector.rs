//! `marker_detector`: the vision block of 4.4.2 (30 Hz). Grey frame in, the tags found
//! out: their pose in the camera frame (`MarkerDetections`, Q^c of (4.1) and the
//! attitude of (4.5) as `q_cam_marker`) and their image corners (`TagDetections`).
//!
//! Backends (parameter `backend`): `apriltag`, the AprilTag 3 C library (default: on
//! real photographs of small tags it finds far more of them than OpenCV 4.6's aruco),
//! and `opencv`, the aruco module of chapter 5. Pose: `solvePnP(IPPE_SQUARE)` on the
//! corners undistorted by the thesis's model (4.2-4.4), see [`crate::detect`].
//!
//! # Ports
//! * in `frame`: `GrayFrame` (required), read by reference.
//! * out `detections`: `MarkerDetections` (`detections.capture_tick`,
//!   `detections.count`, `detections.markers.N.id`, `...p_marker_cam.x`,
//!   `...q_cam_marker.w`), `capture_tick` copied from the frame.
//! * out `tags`: `TagDetections` (`tags.tags.N.corners.M.x`, px).
//!
//! # Parameters
//! `backend` (apriltag|opencv), `dict` (apriltag_36h11 ...), `tag_size` (m, edge of the
//! black square), `tag_sizes` (per-id overrides `[(id, size)]`), `camera` (CameraModel),
//! `refine` (OpenCV corner refinement), `decimate`, `sigma`, `refine_edges`,
//! `sharpening`, `max_hamming` (AprilTag), `edge_refine` (refit the edges as straight
//! lines of the undistorted image, [`crate::detect::refine_corners`], default on),
//! `ids` (accepted ids, empty = all).
//!
//! # Safe behaviour
//! Only fresh frames are processed. A frame whose size differs from the camera model,
//! or on which the library fails, is counted (`bad_frames` on the `health` output) and
//! nothing is published (readers keep the previous detections, whose `capture_tick`
//! tells their age). Tags whose pose cannot be solved are counted (`pose_failures`) and
//! left out of `detections` (their corners are still reported). At most 8 tags per frame.
//!
//! Purity: the library calls are deterministic computations on the frame; OpenCV runs
//! single-threaded (`set_num_threads(1)` in build), the AprilTag detector with
//! `nthreads = 1`. Both libraries allocate internally (C/C++ heap); the block itself
//! allocates nothing per step.

use crate::april::AprilParams;
use crate::detect::{
    BACKENDS, DICTS, DetectorConfig, PoseSolver, REFINES, TagDetector, refine_corners,
};
use dart_blocks::camera_model::CameraModel;
use dart_framework::block::{BuildContext, Counter};
use dart_framework::msg::{
    GrayFrame, Health, MarkerDetections, MarkerPose, TagCorners, TagDetections,
};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};
use nalgebra::{Vector2, Vector3};

const FRAME: In<GrayFrame> = In::new(0, "frame", "Grey camera frame").required();
const DETECTIONS: Out<MarkerDetections> =
    Out::new(0, "detections", "Tag poses in the camera frame");
const TAGS: Out<TagDetections> = Out::new(1, "tags", "Tag image corners, px");
const BAD_FRAMES: Counter = Counter::new(
    0,
    "bad_frames",
    "frames of the wrong size or that the backend could not process (nothing published)",
);
const POSE_FAILURES: Counter = Counter::new(
    1,
    "pose_failures",
    "tags whose pose could not be solved (left out of `detections`, kept in `tags`)",
);
const HEALTH: Out<Health> = Out::health(2, &[BAD_FRAMES.spec(), POSE_FAILURES.spec()]);

const DEFAULT_CAMERA: &str =
    "(u0: 330.0, v0: 330.0, rho_x: 500.0, rho_y: 500.0, k_ud: 0.0, width: 660, height: 660)";

pub const SPEC: BlockSpec = BlockSpec {
    kind: "marker_detector",
    doc: "Fiducial detector (4.4.2, ch. 5): AprilTag 3 or OpenCV aruco on a grey frame; pose \
          by solvePnP IPPE_SQUARE on corners undistorted with the thesis model (4.2-4.4).",
    inputs: &[FRAME.spec()],
    outputs: &[DETECTIONS.spec(), TAGS.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new("backend", ParamKind::Str { choices: BACKENDS }, "1")
            .default("\"apriltag\"")
            .doc("apriltag (AprilTag 3 library) or opencv (aruco)"),
        ParamSpec::new("dict", ParamKind::Str { choices: DICTS }, "1")
            .default("\"apriltag_36h11\"")
            .doc("tag dictionary"),
        ParamSpec::new(
            "tag_size",
            ParamKind::Float {
                min: 0.001,
                max: 10.0,
            },
            "m",
        )
        .default("0.16")
        .doc("edge of the black square of the tags"),
        ParamSpec::new(
            "tag_sizes",
            ParamKind::ron::<Vec<(u32, f64)>>("[(id, size)]"),
            "m",
        )
        .default("[]")
        .doc("per-id tag sizes overriding tag_size"),
        ParamSpec::new("camera", ParamKind::ron::<CameraModel>("CameraModel"), "px")
            .default(DEFAULT_CAMERA)
            .doc("camera model (4.2-4.4)"),
        ParamSpec::new("refine", ParamKind::Str { choices: REFINES }, "1")
            .default("\"auto\"")
            .doc("corner refinement of the opencv backend; auto: apriltag for aruco_* dictionaries, contour for apriltag_* (measured on real photographs, docs/vision.md)"),
        ParamSpec::new("decimate", ParamKind::Float { min: 1.0, max: 8.0 }, "1")
            .default("2.0")
            .doc("apriltag quad_decimate: 1, 1.5 or a whole number (the library decimates by the whole part but scales the corners back by the value)"),
        ParamSpec::new("sigma", ParamKind::Float { min: 0.0, max: 5.0 }, "px")
            .default("0.0")
            .doc("apriltag quad_sigma (Gaussian blur before segmentation)"),
        ParamSpec::new(
            "min_white_black_diff",
            ParamKind::Int { min: 0, max: 255 },
            "grey",
        )
        .default("20")
        .doc("apriltag: tiles with a smaller grey range are not segmented (noise)"),
        ParamSpec::new("refine_edges", ParamKind::Bool, "1")
            .default("true")
            .doc("apriltag refine_edges"),
        ParamSpec::new("sharpening", ParamKind::Float { min: 0.0, max: 2.0 }, "1")
            .default("0.25")
            .doc("apriltag decode_sharpening"),
        ParamSpec::new("max_hamming", ParamKind::Int { min: 0, max: 3 }, "1")
            .default("1")
            .doc("apriltag: most corrected bits accepted"),
        ParamSpec::new("edge_refine", ParamKind::Bool, "1")
            .default("true")
            .doc("refit the tag edges as straight lines of the undistorted image before the pose"),
        ParamSpec::new(
            "ids",
            ParamKind::IntList {
                min: 0,
                max: 100000,
            },
            "1",
        )
        .default("[]")
        .doc("accepted ids (empty: all)"),
    ],
    rates: RateSpec::Range { min: 1, max: 120 },
    default_rate: 30,
    build,
    portable: false,
};

/// The block.
pub struct MarkerDetector {
    detector: TagDetector,
    solver: PoseSolver,
    camera: CameraModel,
    tag_size: f64,
    tag_sizes: Vec<(u32, f64)>,
    ids: Vec<u32>,
    /// Refit the edges in the undistorted image ([`refine_corners`]).
    pub edge_refine: bool,
    found: TagDetections,
    bad_frames: u64,
    pose_failures: u64,
}

impl MarkerDetector {
    pub fn new(
        cfg: &DetectorConfig,
        camera: CameraModel,
        tag_size: f64,
        tag_sizes: Vec<(u32, f64)>,
        ids: Vec<u32>,
    ) -> Result<Self, String> {
        camera.validate()?;
        let detector = TagDetector::new(cfg, camera.width as usize, camera.height as usize)?;
        Ok(Self {
            detector,
            solver: PoseSolver::new()?,
            camera,
            tag_size,
            tag_sizes,
            ids,
            edge_refine: true,
            found: TagDetections::default(),
            bad_frames: 0,
            pose_failures: 0,
        })
    }
    pub fn bad_frames(&self) -> u64 {
        self.bad_frames
    }
    pub fn pose_failures(&self) -> u64 {
        self.pose_failures
    }

    fn size_of(&self, id: u32) -> f64 {
        self.tag_sizes
            .iter()
            .find(|(i, _)| *i == id)
            .map_or(self.tag_size, |(_, s)| *s)
    }

    /// Detects and solves one frame; None for a bad frame.
    pub fn process(&mut self, frame: &GrayFrame) -> Option<(MarkerDetections, TagDetections)> {
        if frame.width != self.camera.width || frame.height != self.camera.height {
            self.bad_frames += 1;
            return None;
        }
        let mut found = TagDetections {
            capture_tick: frame.capture_tick,
            ..TagDetections::default()
        };
        let ids = &self.ids;
        let r = self.detector.detect(&frame.pixels.0, |t| {
            if ids.is_empty() || ids.contains(&t.id) {
                found.push(TagCorners {
                    id: t.id,
                    corners: t.corners.map(|c| Vector2::new(c[0], c[1])),
                });
            }
        });
        if r.is_err() {
            self.bad_frames += 1;
            return None;
        }
        self.found = found;
        let mut det = MarkerDetections {
            capture_tick: frame.capture_tick,
            ..MarkerDetections::default()
        };
        for i in 0..self.found.count as usize {
            let Some(t) = self.found.tags.get(i).copied() else {
                break;
            };
            let c = t.corners.map(|p| [p.x, p.y]);
            let size = self.size_of(t.id);
            let (w, h) = (frame.width as usize, frame.height as usize);
            let refined = if self.edge_refine {
                refine_corners(&frame.pixels.0, w, h, &self.camera, &c)
            } else {
                None
            };
            let pose = match refined {
                Some(n) => {
                    // report the refined corners (pixels of the refined rays)
                    if let Some(slot) = self.found.tags.get_mut(i) {
                        for (k, q) in n.iter().enumerate() {
                            if let (Some(px), Some(dst)) = (
                                self.camera.project(&Vector3::new(q.x, q.y, 1.0)),
                                slot.corners.get_mut(k),
                            ) {
                                *dst = px;
                            }
                        }
                    }
                    self.solver.solve_normalised(&n, size)
                }
                None => self.solver.solve(&self.camera, &c, size),
            };
            match pose {
                Some((p, q)) => {
                    det.push(MarkerPose {
                        id: t.id,
                        p_marker_cam: p,
                        q_cam_marker: q,
                    });
                }
                None => self.pose_failures += 1,
            }
        }
        Some((det, self.found))
    }
}

fn build(p: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let cfg = DetectorConfig {
        backend: p.string("backend")?,
        dict: p.string("dict")?,
        refine: p.string("refine")?,
        april: AprilParams {
            quad_decimate: p.f64("decimate")? as f32,
            quad_sigma: p.f64("sigma")? as f32,
            refine_edges: p.bool("refine_edges")?,
            decode_sharpening: p.f64("sharpening")?,
            max_hamming: p.u32("max_hamming")?,
            min_white_black_diff: p.u32("min_white_black_diff")?.min(255) as u8,
        },
    };
    if cfg.backend == "apriltag" && !crate::april::FAMILIES.contains(&cfg.dict.as_str()) {
        return Err(ParamError::new(
            "dict",
            "the apriltag backend knows apriltag_* only",
        ));
    }
    if let Err(e) = cfg.april.validate() {
        let param = match e.field {
            "quad_decimate" => "decimate",
            "quad_sigma" => "sigma",
            _ => "sharpening",
        };
        return Err(ParamError::new(param, e.message));
    }
    let camera: CameraModel = p.parse("camera")?;
    let n = dart_framework::msg::FRAME_SIZE as u32;
    if camera.width > n || camera.height > n {
        return Err(ParamError::new(
            "camera",
            format!("the grey frame is at most {n}x{n} px"),
        ));
    }
    let sizes: Vec<(u32, f64)> = p.parse("tag_sizes")?;
    if sizes.iter().any(|(_, s)| !(s.is_finite() && *s > 0.0)) {
        return Err(ParamError::new("tag_sizes", "sizes must be positive"));
    }
    let ids = p.i64_list("ids")?.iter().map(|i| *i as u32).collect();
    let edge_refine = p.bool("edge_refine")?;
    MarkerDetector::new(&cfg, camera, p.f64("tag_size")?, sizes, ids)
        .map(|mut b| {
            b.edge_refine = edge_refine;
            Box::new(b) as Box<dyn Block>
        })
        .map_err(|e| ParamError::new("camera", e))
}

impl Block for MarkerDetector {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let Some(frame) = io.fresh(FRAME) else {
            return;
        };
        if let Some((det, tags)) = self.process(frame) {
            io.write(DETECTIONS, det);
            io.write(TAGS, tags);
        }
        io.count_to(BAD_FRAMES, self.bad_frames);
        io.count_to(POSE_FAILURES, self.pose_failures);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(backend: &str) -> DetectorConfig {
        DetectorConfig {
            backend: backend.into(),
            ..DetectorConfig::default()
        }
    }

    fn cam(k: f64) -> CameraModel {
        CameraModel {
            k_ud: k,
            ..CameraModel::default()
        }
    }

    // The accuracy tests on rendered frames are in dart-sim (sim/tests/detector_rendered.rs).

    #[test]
    fn bad_frames_are_counted_and_not_published() {
        let mut det =
            MarkerDetector::new(&cfg("apriltag"), cam(0.0), 0.16, vec![], vec![]).unwrap();
        let f = GrayFrame {
            width: 320,
            ..GrayFrame::default()
        };
        assert!(det.process(&f).is_none());
        assert_eq!(det.bad_frames(), 1);
        // an empty frame: no tags, published
        let (d, t) = det.process(&GrayFrame::default()).unwrap();
        assert_eq!((d.count, t.count), (0, 0));
    }

    #[test]
    fn block_builds_from_params() {
        let h = dart_framework::testing::BlockHarness::new(&SPEC, &[("backend", "\"opencv\"")], 30);
        assert!(h.is_ok());
        let e =
            dart_framework::testing::BlockHarness::new(&SPEC, &[("dict", "\"aruco_4x4_50\"")], 30);
        assert!(e.is_err());
        let big = "(u0: 330.0, v0: 330.0, rho_x: 500.0, rho_y: 500.0, k_ud: 0.0, width: 800, height: 600)";
        let e = dart_framework::testing::BlockHarness::new(&SPEC, &[("camera", big)], 30);
        assert!(e.is_err());
    }
}
