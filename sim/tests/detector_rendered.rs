//! The marker detector (dart-vision) on frames rendered by the simulator's camera
//! (`camera_render`): corner order and accuracy of both backends, the OpenCV AprilTag
//! refinement's pixel convention, edge refinement, and the pose round trip through the
//! thesis's camera model (4.2-4.4). These need the renderer, so they live with it.

use dart_blocks::camera_model::CameraModel;
use dart_framework::msg::GrayFrame;
use dart_sim::camera_render::{Renderer, Scene, WorldTag, tag_in_camera};
use dart_sim::scene::{look_at, render_tag};
use dart_vision::detect::{DetectorConfig, PoseSolver, TagDetector, refine_corners};
use dart_vision::detector::MarkerDetector;
use nalgebra::{Vector2, Vector3};

/// The detector defaults, except that the OpenCV backend's corner refinement is pinned
/// to `subpix`: the accuracy table of docs/vision.md is measured with it. (The default,
/// `auto`, picks `contour` for AprilTag dictionaries because it is the better one on
/// real photographs; on these rendered frames it gives about 0.14 px and 10 mm at 2 m.)
fn cfg(backend: &str) -> DetectorConfig {
    DetectorConfig {
        backend: backend.into(),
        refine: "subpix".into(),
        ..DetectorConfig::default()
    }
}

fn cam(k: f64) -> CameraModel {
    CameraModel {
        k_ud: k,
        ..CameraModel::default()
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// (median corner error px, median translation error m, detected/frames) over poses.
fn run(backend: &str, k: f64, dist: f64) -> (f64, f64, usize, usize) {
    run_with(backend, k, dist, true)
}

fn run_with(backend: &str, k: f64, dist: f64, refine: bool) -> (f64, f64, usize, usize) {
    let camera = cam(k);
    let mut det = MarkerDetector::new(&cfg(backend), camera, 0.16, vec![], vec![]).unwrap();
    det.edge_refine = refine;
    let (mut ce, mut te, mut found, mut n) = (vec![], vec![], 0, 0);
    for (seed, (x, y, psi, roll)) in [
        (0.0, 0.0, 0.0, 0.0),
        (0.3, 0.1, 0.3, 0.2),
        (-0.25, -0.15, -0.4, -0.5),
        (0.15, -0.2, 0.6, 1.0),
        (-0.1, 0.25, -0.2, 2.5),
    ]
    .into_iter()
    .enumerate()
    {
        let tag = WorldTag {
            id: 7,
            size: 0.16,
            p_fixed: (0.0, 0.0, 0.0),
            psi,
        };
        let s = dist / 1.0;
        let pose = look_at(
            Vector3::new(x * s, y * s, dist),
            Vector3::new(x * s * 0.3, y * s * 0.3, 0.0),
            roll,
        );
        let (frame, truth, t, _) = render_tag(camera, tag, &pose, 2.0, seed as u64);
        n += 1;
        let (d, tags) = det.process(&frame).unwrap();
        let Some(tc) = tags.iter().find(|t| t.id == 7) else {
            continue;
        };
        found += 1;
        for (a, b) in tc.corners.iter().zip(truth.iter()) {
            if std::env::var("VIS_DEBUG").is_ok() {
                eprintln!("{backend} d = {:.3} {:.3}", a.x - b.x, a.y - b.y);
            }
            ce.push((a - b).norm());
        }
        let m = d.find(7).unwrap();
        te.push((m.p_marker_cam - t).norm());
    }
    (median(ce), median(te), found, n)
}

/// Runs the table (k_ud, distance) for one backend; returns the rows.
#[allow(clippy::type_complexity)]
fn table(backend: &str) -> Vec<(f64, f64, f64, f64, usize, usize)> {
    let mut rows = vec![];
    for k in [0.0, 0.15] {
        for dist in [1.0, 2.0] {
            let (ce, te, found, n) = run(backend, k, dist);
            eprintln!(
                "{backend} k_ud {k} at {dist} m: median corner error {ce:.3} px, \
                 median translation error {:.2} mm, found {found}/{n}",
                te * 1e3
            );
            rows.push((k, dist, ce, te, found, n));
        }
    }
    rows
}

/// The targets: median corner error <= 0.3 px; median translation error <= 1 mm at
/// 1 m and <= 5 mm at 2 m, with and without barrel distortion (edge refinement on).
fn check(backend: &str) {
    for (k, dist, ce, te, found, n) in table(backend) {
        assert_eq!(found, n, "{backend} k {k} {dist} m");
        assert!(
            ce <= 0.3,
            "{backend} k {k} {dist} m: median corner error {ce} px"
        );
        let lim = if dist < 1.5 { 1e-3 } else { 5e-3 };
        assert!(
            te <= lim,
            "{backend} k {k} {dist} m: median translation error {te} m"
        );
    }
}

#[test]
fn corner_order_and_accuracy_apriltag() {
    // also proves the corner order: a wrong order gives errors of tens of pixels
    check("apriltag");
}

#[test]
fn corner_order_and_accuracy_opencv() {
    check("opencv");
}

#[test]
fn opencv_apriltag_refinement_has_our_pixel_convention() {
    // CORNER_REFINE_APRILTAG reports corners half a pixel right and down (the
    // AprilTag convention); detect.rs shifts them back: no mean offset remains
    let cfg = DetectorConfig {
        backend: "opencv".into(),
        refine: "apriltag".into(),
        ..DetectorConfig::default()
    };
    let camera = cam(0.0);
    let mut det = MarkerDetector::new(&cfg, camera, 0.16, vec![], vec![]).unwrap();
    det.edge_refine = false;
    let (mut dx, mut dy, mut n) = (0.0, 0.0, 0.0);
    for seed in 0..4u64 {
        let tag = WorldTag {
            id: 7,
            size: 0.16,
            p_fixed: (0.0, 0.0, 0.0),
            psi: 0.1 * seed as f64,
        };
        let pose = look_at(
            Vector3::new(0.05 * seed as f64, 0.1, 1.0),
            Vector3::zeros(),
            0.3,
        );
        let (frame, truth, _, _) = render_tag(camera, tag, &pose, 1.0, seed);
        let (_, tags) = det.process(&frame).unwrap();
        let t = tags.iter().find(|t| t.id == 7).expect("found");
        for (a, b) in t.corners.iter().zip(truth.iter()) {
            dx += a.x - b.x;
            dy += a.y - b.y;
            n += 1.0;
        }
    }
    let (dx, dy) = (dx / n, dy / n);
    assert!(
        dx.abs() < 0.15 && dy.abs() < 0.15,
        "mean offset ({dx}, {dy}) px"
    );
}

#[test]
fn edge_refinement_is_exact_on_a_clean_frame() {
    // no noise, no blur: the refined normalised corners are those of the true pose
    let camera = cam(0.2);
    let tag = WorldTag {
        id: 1,
        size: 0.16,
        p_fixed: (0.0, 0.0, 0.0),
        psi: 0.4,
    };
    let pose = look_at(Vector3::new(0.2, 0.1, 1.0), Vector3::zeros(), 0.3);
    let mut scene = Scene::new(camera, "apriltag_36h11", &[tag]).unwrap();
    scene.noise = 0.0;
    let mut r = Renderer::new(scene);
    let mut f = Box::<GrayFrame>::default();
    use rand::SeedableRng;
    r.render(
        &pose,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(0),
        &mut f,
    );
    let (q, t) = tag_in_camera(&tag, &pose);
    let truth = Scene::tag_corners(0.16).map(|c| {
        let p = q * c + t;
        Vector2::new(p.x / p.z, p.y / p.z)
    });
    let mut det = TagDetector::new(&cfg("apriltag"), 660, 660).unwrap();
    let mut raw = None;
    det.detect(&f.pixels.0, |d| raw = Some(*d)).unwrap();
    let raw = raw.unwrap();
    let n = refine_corners(&f.pixels.0, 660, 660, &camera, &raw.corners).unwrap();
    let lib: Vec<f64> = raw
        .corners
        .iter()
        .zip(truth.iter())
        .map(|(c, b)| {
            let u = camera
                .pixel_to_normalised(&Vector2::new(c[0], c[1]))
                .unwrap();
            (u - b).norm() * 500.0
        })
        .collect();
    for (a, b) in n.iter().zip(truth.iter()) {
        eprintln!(
            "refined {:.4} px (library {lib:.3?})",
            (a - b).norm() * 500.0
        );
        // in pixels at ρ = 500
        assert!((a - b).norm() * 500.0 < 0.04, "{a} vs {b}");
    }
}

#[test]
fn pose_round_trip_through_the_thesis_model() {
    // exact corners projected with barrel distortion: the undistort + IPPE pose
    // recovers the rendered pose to numerical precision
    for k in [0.0, 0.1, 0.3] {
        let camera = cam(k);
        let mut s = PoseSolver::new().unwrap();
        let tag = WorldTag {
            id: 0,
            size: 0.2,
            p_fixed: (0.1, -0.05, 0.0),
            psi: 0.35,
        };
        let pose = look_at(Vector3::new(0.5, 0.3, 1.5), Vector3::zeros(), 0.4);
        let (q, t) = tag_in_camera(&tag, &pose);
        let c = Scene::tag_corners(0.2).map(|p| {
            let px = camera.project(&(q * p + t)).unwrap();
            [px.x, px.y]
        });
        let (pt, pq) = s.solve(&camera, &c, 0.2).unwrap();
        assert!((pt - t).norm() < 1e-9, "k {k}: {pt} vs {t}");
        assert!(pq.angle_to(&q) < 1e-9, "k {k}");
        // the wrong model (ignoring k) is measurably off when k != 0
        if k > 0.0 {
            let (pt0, _) = s.solve(&cam(0.0), &c, 0.2).unwrap();
            assert!((pt0 - t).norm() > 1e-4, "k {k}");
        }
    }
}
