//! The display sink of 5.7 (dart-vision) on a closed rendered chain: fixed camera →
//! `camera_render` → `marker_detector`. It finds its sources by message type and
//! records one AVI frame per rendered camera image.

use dart_framework::Graph;
use dart_framework::exec::Runtime;
use dart_framework::graph::{MemSource, load_checked};
use dart_framework::registry::Registry;
use dart_vision::display::{Display, DisplayReport};
use opencv::prelude::*;
use opencv::videoio;

/// A closed vision chain: fixed camera -> rendered camera -> detector.
fn vision_graph() -> Graph {
    let text = r#"(
blocks: {
    "pose": (kind: "camera_pose", rate: 30, params: (p_cam_fixed: (0.2, 0.1, 1.5))),
    "camera": (kind: "camera_render", rate: 30, params: (tags: [(id: 5, size: 0.16, p_fixed: (0.0, 0.0, 0.0))])),
    "vision": (kind: "marker_detector", rate: 30),
},
wires: ["pose.pose -> camera.pose", "camera.frame -> vision.frame"],
)"#;
    let src = MemSource {
        files: vec![("v.ron".into(), text.into())],
    };
    let reg = Registry::build(&[&dart_vision::all(), &dart_sim::all()]).unwrap();
    load_checked(&src, "v.ron", &reg, &[])
        .map_err(|e| format!("{e:?}"))
        .unwrap()
}

#[test]
fn sources_by_type_and_a_recorded_avi_with_every_frame() {
    let g = vision_graph();
    let mut d = Display::new(&g, &[]).unwrap();
    let ch = |n: &str| Runtime::new(g.clone(), 0).unwrap().channel(n);
    assert_eq!(d.sources.frame, ch("camera.frame"));
    assert_eq!(d.sources.tags, ch("vision.tags"));
    assert_eq!(d.sources.markers, ch("vision.detections"));
    assert_eq!(d.sources.camera, ch("pose.pose"));
    assert_eq!((d.sources.pose, d.sources.target), (None, None));
    assert_eq!(d.sources.rate_hz, 30);
    assert!(d.overlay.model.is_some(), "camera model of the detector");
    let path = std::env::temp_dir().join(format!("dart-display-{}.avi", std::process::id()));
    let p = path.to_str().unwrap();
    d.record(p).unwrap();
    let mut rt = Runtime::new(g.clone(), 0).unwrap();
    rt.run_until(g.time.ticks(0.5).expect("duration"), &mut d);
    let tags = d.telemetry.tags.unwrap();
    assert_eq!(tags.count, 1, "the detector saw the tag");
    let frames = d.frames;
    // 30 Hz for 0.5 s: renderer releases k = 0..14, published one period later
    // (k = 0..13 before the end); release 0 has no camera pose yet -> 13 frames
    assert_eq!(frames, 13);
    let r = d.finish().unwrap();
    assert_eq!(
        r,
        DisplayReport {
            recorded: 13,
            shown: 0
        }
    );
    let cap = videoio::VideoCapture::from_file(p, videoio::CAP_ANY).unwrap();
    assert!(cap.is_opened().unwrap());
    assert_eq!(cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap(), 13.0);
    assert_eq!(cap.get(videoio::CAP_PROP_FPS).unwrap(), 30.0);
    std::fs::remove_file(&path).ok();
    // a graph with nothing to show
    let mut empty = g.clone();
    empty.blocks.truncate(1);
    empty.wires.clear();
    assert!(
        Display::new(&empty, &[])
            .err()
            .unwrap()
            .contains("neither a GrayFrame")
    );
}
