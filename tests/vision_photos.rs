//! End-to-end tests of `dart detect` and `dart calibrate` on REAL photographs of
//! printed tags and chessboards (vision/tests/data, origin and licences in its
//! README.md), with the published results where the source gives them.
//!
//! Measured here (Debian 12: AprilTag 3.3.0, OpenCV 4.6), on the 47 tag36h11 tags of
//! the AprilTag library's three test photographs (tags of about 15-45 px):
//! - AprilTag backend, `dart detect` defaults (decimate 1, sigma 0, refine_edges,
//!   max_hamming 1): 45 found, all at published tags; corners median 0.50 px, max
//!   2.35 px from the published (unrefined) corners.
//! - AprilTag backend with the published settings (`--refine-edges false`): 46 of 47,
//!   corners max 0.14 px from the published ones (the 47th needs 2 corrected bits).
//! - AprilTag backend with the block's defaults (decimate 2, sigma 0.8): 15 of 47.
//! - OpenCV 4.6 aruco (DICT_APRILTAG_36h11, default parameters): 22 found, 20 at
//!   published tags and 2 real tags seen edge-on that the published list lacks;
//!   corners median 2.37 px (subpix refinement), 1.30 px (none), 0.90 px (contour,
//!   the default for AprilTag dictionaries).
//!
//! And on four photographs of a printed ChArUco board (opencv_contrib's calibration
//! tutorial, DICT_6X6_250 markers of 20-30 px), against the marker corners that the
//! board's chessboard corners give: median 0.39 px with CORNER_REFINE_APRILTAG (the
//! default for ArUco dictionaries), 0.84 (contour), 0.94 (none), 1.41 (subpix).

use std::path::{Path, PathBuf};

mod common;
use common::dart;

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("vision/tests/data")
        .join(rel)
}

/// The three AprilTag test photographs (without extension).
const PHOTOS: [&str; 3] = [
    "33369213973_9d9bb4cc96_c",
    "34085369442_304b6bafd9_c",
    "34139872896_defdb2f8d9_c",
];

type Quad = [[f64; 2]; 4];

/// The published detections of a photograph, converted to the DART convention: the
/// file has the AprilTag library's order (bottom-left, bottom-right, top-right,
/// top-left of the upright tag) and pixel origin (the top-left corner of the top-left
/// pixel); DART's order is the reverse and (0, 0) is the centre of that pixel.
fn published(name: &str) -> Vec<(u32, Quad)> {
    let text = std::fs::read_to_string(data(&format!("apriltag/{name}.txt"))).unwrap();
    text.lines()
        .map(|l| {
            let v: Vec<f64> = l
                .replace(['(', ')', ','], " ")
                .split_whitespace()
                .map(|s| s.parse().unwrap())
                .collect();
            assert_eq!(v.len(), 9, "{l}");
            let p = |i: usize| [v[1 + 2 * i] - 0.5, v[2 + 2 * i] - 0.5];
            (v[0] as u32, [p(3), p(2), p(1), p(0)])
        })
        .collect()
}

/// `dart detect --json ARGS PHOTOS...`: per photograph, the (id, corners) found.
fn detect(args: &[&str]) -> Vec<Vec<(u32, Quad)>> {
    let paths: Vec<String> = PHOTOS
        .iter()
        .map(|n| {
            data(&format!("apriltag/{n}.jpg"))
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    let mut a = vec!["detect", "--json"];
    a.extend_from_slice(args);
    a.extend(paths.iter().map(String::as_str));
    let (code, out, err) = dart(&a);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    v.as_array()
        .unwrap()
        .iter()
        .map(|img| {
            img.as_array()
                .unwrap()
                .iter()
                .map(|d| {
                    let c = |i: usize, j: usize| d["corners"][i][j].as_f64().unwrap();
                    let q = [0, 1, 2, 3].map(|i| [c(i, 0), c(i, 1)]);
                    (d["id"].as_u64().unwrap() as u32, q)
                })
                .collect()
        })
        .collect()
}

fn centre(q: &Quad) -> [f64; 2] {
    [
        q.iter().map(|c| c[0]).sum::<f64>() / 4.0,
        q.iter().map(|c| c[1]).sum::<f64>() / 4.0,
    ]
}

/// Largest corner distance between two quads (same order), px.
fn corner_error(a: &Quad, b: &Quad) -> f64 {
    (0..4)
        .map(|i| libm::hypot(a[i][0] - b[i][0], a[i][1] - b[i][1]))
        .fold(0.0, f64::max)
}

/// Matching of detections to the published tags (same id, centres within 6 px, a
/// quarter of the smallest tag): (matched per photograph, unmatched detections,
/// the largest corner error of each matched tag).
fn score(found: &[Vec<(u32, Quad)>]) -> (Vec<usize>, usize, Vec<f64>) {
    let (mut per, mut other, mut errs) = (vec![], 0, vec![]);
    for (name, dets) in PHOTOS.iter().zip(found) {
        let truth = published(name);
        let mut used = vec![false; truth.len()];
        let mut m = 0;
        for (id, q) in dets {
            let c = centre(q);
            let hit = truth.iter().enumerate().position(|(k, (tid, tq))| {
                let t = centre(tq);
                !used[k] && tid == id && libm::hypot(t[0] - c[0], t[1] - c[1]) < 6.0
            });
            match hit {
                Some(k) => {
                    used[k] = true;
                    m += 1;
                    errs.push(corner_error(q, &truth[k].1));
                }
                None => other += 1,
            }
        }
        per.push(m);
    }
    errs.sort_by(f64::total_cmp);
    (per, other, errs)
}

fn median(v: &[f64]) -> f64 {
    v[v.len() / 2]
}

#[test]
fn published_files_hold_47_tags_of_id_0() {
    let n: Vec<usize> = PHOTOS.iter().map(|p| published(p).len()).collect();
    assert_eq!(n, [12, 25, 10]);
    assert!(
        PHOTOS
            .iter()
            .flat_map(|p| published(p))
            .all(|(id, _)| id == 0)
    );
}

#[test]
fn apriltag_reproduces_the_published_corners_of_real_photographs() {
    // The published settings (decimate 1, no edge refinement, sigma 0); our library is
    // Debian's 3.3.0 (the corners were published with 3.4.5) and the JPEG is decoded by
    // OpenCV instead of the library's pjpeg: measured max 0.14 px, bound 0.25 px.
    let found = detect(&["--refine-edges", "false"]);
    let (per, other, errs) = score(&found);
    // the 47th (second photograph) needs 2 corrected bits; `dart detect` accepts 1
    assert_eq!(per, [12, 24, 10], "{found:?}");
    assert_eq!(other, 0, "{found:?}");
    let worst = errs.last().copied().unwrap();
    assert!(worst < 0.25, "worst corner error {worst} px");
    assert!(median(&errs) < 0.01, "median {}", median(&errs));
}

#[test]
fn default_backend_finds_the_most_tags_on_real_photographs() {
    // `dart detect` with no option: the AprilTag backend, sigma 0, refine_edges.
    let april = detect(&[]);
    let (per_a, other_a, errs_a) = score(&april);
    let n_a: usize = per_a.iter().sum();
    assert_eq!(per_a, [12, 23, 10], "{april:?}");
    assert_eq!(other_a, 0);
    // refine_edges moves the corners from the published (unrefined) ones: measured
    // median 0.50 px, max 2.35 px (a tag seen at a grazing angle); which of the two is
    // nearer the truth these photographs cannot tell (no hand-measured corners).
    assert!(median(&errs_a) < 0.8, "median {}", median(&errs_a));
    assert!(*errs_a.last().unwrap() < 3.0, "{errs_a:?}");

    let opencv = detect(&["--backend", "opencv"]);
    let (per_o, other_o, errs_o) = score(&opencv);
    let n_o: usize = per_o.iter().sum();
    // measured with OpenCV 4.6: 10 + 4 + 6 = 20 published tags and 2 tags seen
    // edge-on that are missing from the published list (real tags, checked by eye)
    assert!((15..=25).contains(&n_o), "{per_o:?}");
    assert!(other_o <= 3, "{other_o}");
    assert!(median(&errs_o) < 3.0, "{errs_o:?}");
    assert!(
        n_a >= n_o + other_o + 15,
        "apriltag {n_a} vs opencv {n_o} + {other_o}"
    );

    // the blur of sigma 0.8 loses most small tags
    let blurred = detect(&["--sigma", "0.8"]);
    let (per_b, _, _) = score(&blurred);
    assert_eq!(per_b.iter().sum::<usize>(), 25, "{per_b:?}");
    let (code, _, err) = dart(&["detect", "--sigma=9", "x.jpg"]);
    assert_ne!(code, 0);
    assert!(err.contains("--sigma"), "{err}");
}

#[test]
fn opencv_reads_the_printed_aruco_markers_of_its_tutorial_photograph() {
    // OpenCV's aruco tutorial photograph: 6 printed DICT_6X6_250 markers (its sample
    // runs with -d=10, DICT_6X6_250), several of them rotated in the page.
    let img = data("aruco/singlemarkersoriginal.jpg");
    let img = img.to_str().unwrap();
    let (code, out, err) = dart(&[
        "detect",
        img,
        "--json",
        "--backend",
        "opencv",
        "--dict",
        "aruco_6x6_250",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let mut ids: Vec<u64> = vec![];
    for d in v[0].as_array().unwrap() {
        ids.push(d["id"].as_u64().unwrap());
        let c: Vec<[f64; 2]> = (0..4)
            .map(|i| {
                [
                    d["corners"][i][0].as_f64().unwrap(),
                    d["corners"][i][1].as_f64().unwrap(),
                ]
            })
            .collect();
        // a front view of a printed marker keeps its winding: top-left, top-right,
        // bottom-right, bottom-left run clockwise on screen (u right, v down), i.e. a
        // positive shoelace sum in these axes, whatever the marker's rotation
        let area: f64 = (0..4)
            .map(|i| {
                let (a, b) = (c[i], c[(i + 1) % 4]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum::<f64>()
            / 2.0;
        // the markers are 25-50 px wide in this 640x480 photograph
        assert!(
            (600.0..2500.0).contains(&area),
            "id {} area {area}",
            d["id"]
        );
    }
    ids.sort();
    assert_eq!(ids, [23, 40, 62, 98, 124, 203], "{out}");
    // the AprilTag backend reads the AprilTag families only
    let (code, _, err) = dart(&["detect", img, "--dict", "aruco_6x6_250"]);
    assert_ne!(code, 0);
    assert!(err.contains("unknown family"), "{err}");
}

#[test]
fn calibrate_on_opencvs_real_chessboard_photographs() {
    // OpenCV's samples/data/left01..left14.jpg (left10 does not exist): 640x480, 9x6
    // inner corners. Measured: all 13 boards found; thesis model rho 533.65 / 534.17,
    // (u0, v0) (342.48, 233.94), k_ud 0.328, RMS 0.215 px; OpenCV's model RMS 0.195 px.
    let out_file = common::tmp("vision-photos", "left.ron");
    let (code, out, err) = dart(&[
        "calibrate",
        "--images",
        data("chessboard").to_str().unwrap(),
        "--board",
        "9x6",
        "--square",
        "0.025",
        "--out",
        out_file.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}{err}");
    assert_eq!(out.matches("board found").count(), 13, "{out}");
    let rms: Vec<f64> = out
        .split("reprojection RMS ")
        .skip(1)
        .map(|s| s.split(' ').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(rms.len(), 2, "{out}");
    assert!(
        rms[0] < 0.3 && rms[1] < 0.3,
        "thesis {} opencv {}",
        rms[0],
        rms[1]
    );
    let c: dart_blocks::camera_model::CameraModel =
        ron::from_str(&std::fs::read_to_string(&out_file).unwrap()).unwrap();
    assert_eq!((c.width, c.height), (640, 480));
    assert!((525.0..545.0).contains(&c.rho_x), "{c:?}");
    assert!((c.rho_x - c.rho_y).abs() < 3.0, "square pixels: {c:?}");
    assert!(
        (330.0..355.0).contains(&c.u0) && (222.0..246.0).contains(&c.v0),
        "{c:?}"
    );
    // strong barrel distortion (OpenCV k1 -0.28): undistorting pushes points out
    assert!((0.25..0.40).contains(&c.k_ud), "{c:?}");
}

#[test]
fn opencv_apriltag_refinement_matches_the_library_on_real_photographs() {
    // OpenCV's CORNER_REFINE_APRILTAG runs the AprilTag code, whose pixel origin is the
    // corner of the first pixel; detect.rs shifts its corners by half a pixel, so they
    // land on the library's own (published) corners instead of √2/2 px away
    let found = detect(&["--backend", "opencv", "--refine", "apriltag"]);
    let (per, _, errs) = score(&found);
    assert!(per.iter().sum::<usize>() >= 10, "{per:?}");
    assert!(median(&errs) < 0.2, "median {} px: {errs:?}", median(&errs));
}

#[test]
fn the_blocks_decimation_trades_small_tags_for_speed() {
    // marker_detector's defaults (decimate 2, sigma 0, min_white_black_diff 20: the
    // 2 ms budget on a 660x660 frame) find 30 of the 47 small tags that decimate 1
    // finds 45 of; the contrast threshold loses none of them
    let (per, other, _) = score(&detect(&["--decimate", "2"]));
    assert_eq!((per.iter().sum::<usize>(), other), (30, 0), "{per:?}");
    let (per5, _, _) = score(&detect(&["--min-white-black-diff", "5"]));
    assert_eq!(per5.iter().sum::<usize>(), 45, "{per5:?}");
}

// ---- ChArUco photographs: marker corners against the board's chessboard corners ----

/// The ChArUco photographs of opencv_contrib's calibration tutorial (5x7 squares of
/// 40 mm, DICT_6X6_250 markers of 20 mm, ids 0-16 in the white squares row by row).
const CHARUCO: [&str; 4] = ["img_00", "img_01", "img_02", "img_03"];

/// Square of marker `id` on the 5x7 board, (column, row), rows downwards: the white
/// squares are those with column + row odd (OpenCV's `CharucoBoard::create`).
fn charuco_square(id: u32) -> Option<(u32, u32)> {
    (0..7u32)
        .flat_map(|y| (0..5u32).map(move |x| (x, y)))
        .filter(|(x, y)| x % 2 != y % 2)
        .nth(id as usize)
}

/// The homography (3x3, h33 = 1) taking the four points `from` to `to` (DLT).
fn homography(from: &[[f64; 2]; 4], to: &[[f64; 2]; 4]) -> nalgebra::Matrix3<f64> {
    let mut a = nalgebra::SMatrix::<f64, 8, 8>::zeros();
    let mut b = nalgebra::SVector::<f64, 8>::zeros();
    for i in 0..4 {
        let ([x, y], [u, v]) = (from[i], to[i]);
        let r = 2 * i;
        a.row_mut(r)
            .copy_from_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y]);
        a.row_mut(r + 1)
            .copy_from_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y]);
        b[r] = u;
        b[r + 1] = v;
    }
    let h = a.lu().solve(&b).expect("four points in general position");
    nalgebra::Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0)
}

fn apply(h: &nalgebra::Matrix3<f64>, p: [f64; 2]) -> [f64; 2] {
    let q = h * nalgebra::Vector3::new(p[0], p[1], 1.0);
    [q.x / q.z, q.y / q.z]
}

/// The saddle point of a chessboard X-junction near `p` (px, (0, 0) = centre of the
/// top-left pixel): Förstner's operator, as OpenCV's cornerSubPix, written here so the
/// reference does not come from the library under test. Minimises
/// Σ w_i (g_i · (q − p_i))² over the pixels p_i of a (2r+1)² window with gradients g_i
/// (central differences) and Gaussian weights w_i, re-centred until it moves < 1e-3 px.
fn saddle(img: &(usize, usize, Vec<u8>), p: [f64; 2], r: i64) -> Option<[f64; 2]> {
    let (w, h, px) = img;
    let at = |x: i64, y: i64| -> Option<f64> {
        (x >= 0 && y >= 0 && (x as usize) < *w && (y as usize) < *h)
            .then(|| f64::from(px[y as usize * w + x as usize]))
    };
    let mut q = p;
    for _ in 0..50 {
        let (cx, cy) = (q[0].round() as i64, q[1].round() as i64);
        let (mut a, mut b) = (
            nalgebra::Matrix2::<f64>::zeros(),
            nalgebra::Vector2::zeros(),
        );
        for y in cy - r..=cy + r {
            for x in cx - r..=cx + r {
                let gx = (at(x + 1, y)? - at(x - 1, y)?) / 2.0;
                let gy = (at(x, y + 1)? - at(x, y - 1)?) / 2.0;
                let d2 = ((x - cx).pow(2) + (y - cy).pow(2)) as f64;
                let s = r as f64 / 2.0;
                let wt = libm::exp(-d2 / (2.0 * s * s));
                let g = nalgebra::Vector2::new(gx, gy);
                let gg = g * g.transpose() * wt;
                a += gg;
                b += gg * nalgebra::Vector2::new(x as f64, y as f64);
            }
        }
        let n = a.try_inverse()? * b;
        let moved = libm::hypot(n.x - q[0], n.y - q[1]);
        q = [n.x, n.y];
        if libm::hypot(q[0] - p[0], q[1] - p[1]) > r as f64 {
            return None;
        }
        if moved < 1e-3 {
            return Some(q);
        }
    }
    None
}

/// `dart detect --backend opencv --dict aruco_6x6_250 --json ARGS` on the ChArUco
/// photographs: per photograph, (id, corners).
fn detect_charuco(args: &[&str]) -> Vec<Vec<(u32, Quad)>> {
    let paths: Vec<String> = CHARUCO
        .iter()
        .map(|n| {
            data(&format!("charuco/{n}.jpg"))
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    let mut a = vec![
        "detect",
        "--json",
        "--backend",
        "opencv",
        "--dict",
        "aruco_6x6_250",
    ];
    a.extend_from_slice(args);
    a.extend(paths.iter().map(String::as_str));
    let (code, out, err) = dart(&a);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    v.as_array()
        .unwrap()
        .iter()
        .map(|img| {
            img.as_array()
                .unwrap()
                .iter()
                .map(|d| {
                    let c = |i: usize, j: usize| d["corners"][i][j].as_f64().unwrap();
                    (
                        d["id"].as_u64().unwrap() as u32,
                        [0, 1, 2, 3].map(|i| [c(i, 0), c(i, 1)]),
                    )
                })
                .collect()
        })
        .collect()
}

/// Reference corners of the markers whose square has four inner chessboard corners:
/// the saddle points of those corners (started from the square's corners predicted by
/// the marker itself), and the marker corners mapped from the board (marker inset by a
/// quarter square) through the homography of the four saddles. Per photograph, id ->
/// reference quad.
fn charuco_references(seed: &[Vec<(u32, Quad)>]) -> Vec<Vec<(u32, Quad)>> {
    CHARUCO
        .iter()
        .zip(seed)
        .map(|(name, dets)| {
            let path = data(&format!("charuco/{name}.jpg"));
            let img = dart_vision::tools::load_gray(path.to_str().unwrap()).unwrap();
            dets.iter()
                .filter_map(|(id, q)| {
                    let (x, y) = charuco_square(*id)?;
                    if !((1..=3).contains(&x) && (1..=5).contains(&y)) {
                        return None; // a corner of its square is on the board's edge
                    }
                    let (x, y) = (f64::from(x), f64::from(y));
                    let marker = [
                        [x + 0.25, y + 0.25],
                        [x + 0.75, y + 0.25],
                        [x + 0.75, y + 0.75],
                        [x + 0.25, y + 0.75],
                    ];
                    let square = [[x, y], [x + 1.0, y], [x + 1.0, y + 1.0], [x, y + 1.0]];
                    let guess = homography(&marker, q);
                    let mut saddles = [[0.0; 2]; 4];
                    for (s, c) in saddles.iter_mut().zip(square) {
                        *s = saddle(&img, apply(&guess, c), 4)?;
                    }
                    let h = homography(&square, &saddles);
                    Some((*id, marker.map(|m| apply(&h, m))))
                })
                .collect()
        })
        .collect()
}

/// Corner errors (px) of `found` against `refs`, same ids.
fn charuco_errors(found: &[Vec<(u32, Quad)>], refs: &[Vec<(u32, Quad)>]) -> Vec<f64> {
    let mut e: Vec<f64> = found
        .iter()
        .zip(refs)
        .flat_map(|(f, r)| {
            r.iter().filter_map(move |(id, rq)| {
                let (_, q) = f.iter().find(|(i, _)| i == id)?;
                Some((0..4).map(move |k| libm::hypot(q[k][0] - rq[k][0], q[k][1] - rq[k][1])))
            })
        })
        .flatten()
        .collect();
    e.sort_by(f64::total_cmp);
    e
}

/// Median corner errors of each OpenCV corner refinement on the ChArUco photographs.
#[test]
fn opencv_refinement_defaults_are_the_most_accurate_on_real_photographs() {
    // ChArUco board (ArUco DICT_6X6_250, 20-30 px markers): references from the
    // chessboard corners. Measured (OpenCV 4.6): 24 reference markers (of the 28 with
    // four inner corners in the four photographs; the others were not detected), median
    // corner error apriltag 0.387 px, contour 0.842, none 0.936, subpix 1.413.
    let refs = charuco_references(&detect_charuco(&["--refine", "none"]));
    let n: usize = refs.iter().map(Vec::len).sum();
    assert!(n >= 20, "{n} reference markers");
    let err = |args: &[&str]| charuco_errors(&detect_charuco(args), &refs);
    let m: Vec<(&str, f64)> = ["apriltag", "contour", "none", "subpix"]
        .iter()
        .map(|r| (*r, median(&err(&["--refine", r]))))
        .collect();
    let (best, rest) = (m[0].1, &m[1..]);
    assert!(best < 0.5, "{m:?}");
    assert!(rest.iter().all(|(_, e)| best < 0.6 * e), "{m:?}");
    assert!(m[1].1 < m[3].1, "contour beats subpix: {m:?}");
    // (the reference and CORNER_REFINE_APRILTAG, an edge fit of its own, agree to
    // 0.39 px: the board geometry, markers a quarter square inside, is the printed one)
    // `auto` (the default) picks apriltag for an ArUco dictionary: the same corners
    assert_eq!(err(&[]), err(&["--refine", "apriltag"]));

    // AprilTag dictionary (the library's photographs): contour finds more tags than
    // apriltag refinement (20 against 15 of the 47 published) and is the most accurate
    // of the refinements that find them all
    let found = |args: &[&str]| {
        let mut a = vec!["--backend", "opencv"];
        a.extend_from_slice(args);
        score(&detect(&a))
    };
    let (per_c, _, errs_c) = found(&["--refine", "contour"]);
    let (per_a, _, _) = found(&["--refine", "apriltag"]);
    let (per_s, _, errs_s) = found(&["--refine", "subpix"]);
    let n_c: usize = per_c.iter().sum();
    assert!(
        n_c >= per_a.iter().sum::<usize>() + 3,
        "{per_c:?} {per_a:?}"
    );
    assert_eq!(n_c, per_s.iter().sum::<usize>());
    assert!(
        median(&errs_c) < 0.6 * median(&errs_s),
        "{errs_c:?} {errs_s:?}"
    );
    let (per_d, _, errs_d) = found(&[]);
    assert_eq!(
        (per_d, errs_d),
        (per_c, errs_c),
        "auto is contour for apriltag_*"
    );
}
