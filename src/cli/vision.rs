//! `dart detect` and `dart calibrate` (the vision tools of dart-vision).

use clap::Args;
use dart_blocks::camera_model::CameraModel;
use dart_sim::noise_fit;
use dart_vision::april::AprilParams;
use dart_vision::calib::Board;
use dart_vision::detect::{BACKENDS, DICTS, DetectorConfig, REFINES};
use serde_json::json;
use std::process::ExitCode;

/// Detect fiducial tags in image files.
///
/// Corners are in pixels, (0, 0) being the centre of the top-left pixel, u right, v
/// down, in the order top-left, top-right, bottom-right, bottom-left of the upright
/// tag (its official image) seen from the front. With --camera FILE (a RON
/// CameraModel, as written by `dart calibrate`) the pose is given too: p_marker_cam
/// (m, camera frame x right, y down, z forward) and q_cam_marker (w, x, y, z; marker
/// frame x right, y up, z out of the tag face), solved by IPPE_SQUARE on the corners
/// undistorted with the thesis's model. --json prints one list per image of
/// {"id", "corners", ["p_marker_cam", "q_cam_marker"]}.
#[derive(Args)]
pub struct DetectArgs {
    /// Image files (any format OpenCV reads; converted to grey).
    #[arg(required = true)]
    pub images: Vec<String>,
    /// Tag dictionary.
    #[arg(long, default_value = "apriltag_36h11", value_parser = clap::builder::PossibleValuesParser::new(DICTS))]
    pub dict: String,
    /// Detector backend.
    #[arg(long, default_value = "apriltag", value_parser = clap::builder::PossibleValuesParser::new(BACKENDS))]
    pub backend: String,
    /// Corner refinement of the opencv backend.
    #[arg(long, default_value = "subpix", value_parser = clap::builder::PossibleValuesParser::new(REFINES))]
    pub refine: String,
    /// Edge of the black square of the tags, m (for the pose).
    #[arg(long, default_value_t = 0.16)]
    pub tag_size: f64,
    /// Camera file (RON CameraModel); gives the pose of each tag.
    #[arg(long)]
    pub camera: Option<String>,
    /// AprilTag quad_decimate.
    #[arg(long, default_value_t = 1.0)]
    pub decimate: f32,
    /// AprilTag quad_sigma, px (Gaussian blur before segmentation; 0 = none). On the
    /// real photographs of vision/tests/data, 0.8 finds 25 of 47 small tags, 0 finds 45.
    #[arg(long, default_value_t = 0.0)]
    pub sigma: f32,
    /// AprilTag refine_edges (true or false).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub refine_edges: bool,
    /// AprilTag qtp.min_white_black_diff: tiles with a smaller grey range are not
    /// segmented (the marker_detector default; the library's own is 5).
    #[arg(long, default_value_t = 20)]
    pub min_white_black_diff: u8,
    /// JSON output.
    #[arg(long)]
    pub json: bool,
}

/// Fit the noise model of the modelled vision to rendered frames.
///
/// Renders FRAMES frames of one tag at random known poses (camera_render: thesis
/// camera model, blur, noise), detects them with marker_detector's defaults (AprilTag
/// 3, edge refinement, IPPE), and prints, by apparent tag side and view angle, the
/// error statistics and detection rate, then the `noise_table` and `min_pixels`
/// parameters of marker_camera that reproduce them (sim/src/noise_fit.rs).
#[derive(Args)]
pub struct VisionFitArgs {
    /// Frames to render.
    #[arg(long, default_value_t = 8000)]
    pub frames: usize,
    /// Seed of the poses and the sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Camera file (RON CameraModel; default: 660x660, rho 500 px, k_ud 0.1).
    #[arg(long)]
    pub camera: Option<String>,
    /// Edge of the black square of the tag, m.
    #[arg(long, default_value_t = 0.16)]
    pub tag_size: f64,
    /// Sensor noise, grey levels (std).
    #[arg(long, default_value_t = 2.0)]
    pub noise: f32,
    /// Nearest and farthest distance of the tag, m.
    #[arg(long, num_args = 2, value_names = ["MIN", "MAX"], default_values_t = [0.7, 7.0])]
    pub distance: Vec<f64>,
}

/// Calibrate a camera from chessboard images: OpenCV's calibrateCamera, then a fit of
/// the thesis's model (rho_x, rho_y, u0, v0, k_ud of 4.2-4.4); writes the camera file
/// (RON CameraModel) the graphs use.
#[derive(Args)]
pub struct CalibrateArgs {
    /// Directory of chessboard images (png, jpg, pgm, bmp, tif).
    #[arg(long)]
    pub images: String,
    /// Inner corners of the board, COLSxROWS (e.g. 9x6).
    #[arg(long)]
    pub board: String,
    /// Edge of a square, m.
    #[arg(long)]
    pub square: f64,
    /// Camera file to write.
    #[arg(long, default_value = "camera.ron")]
    pub out: String,
}

pub fn detect(a: DetectArgs) -> Result<ExitCode, String> {
    let camera = a
        .camera
        .as_deref()
        .map(dart_vision::tools::read_camera_file)
        .transpose()?;
    if !(a.tag_size.is_finite() && a.tag_size > 0.0) {
        return Err("--tag-size must be positive".into());
    }
    if !(0.0..=5.0).contains(&a.sigma) {
        return Err("--sigma must be in 0..5 px".into());
    }
    let cfg = DetectorConfig {
        backend: a.backend.clone(),
        dict: a.dict.clone(),
        refine: a.refine.clone(),
        april: AprilParams {
            quad_decimate: a.decimate.max(1.0),
            quad_sigma: a.sigma,
            refine_edges: a.refine_edges,
            min_white_black_diff: a.min_white_black_diff,
            ..AprilParams::default()
        },
    };
    let mut all = vec![];
    for img in &a.images {
        let tags = dart_vision::tools::detect_image(img, &cfg, camera.as_ref(), a.tag_size)?;
        if a.json {
            let list: Vec<_> = tags
                .iter()
                .map(|t| {
                    let mut o = json!({ "id": t.id, "corners": t.corners });
                    if let Some((p, q)) = &t.pose {
                        o["p_marker_cam"] = json!([p.x, p.y, p.z]);
                        o["q_cam_marker"] = json!([q.w, q.i, q.j, q.k]);
                    }
                    o
                })
                .collect();
            all.push(json!(list));
        } else {
            println!("{img}: {} tags", tags.len());
            for t in &tags {
                let c: Vec<String> = t
                    .corners
                    .iter()
                    .map(|c| format!("({:.2}, {:.2})", c[0], c[1]))
                    .collect();
                print!("  id {:>4}  corners {}", t.id, c.join(" "));
                if let Some((p, _)) = &t.pose {
                    print!("  p_marker_cam ({:.4}, {:.4}, {:.4}) m", p.x, p.y, p.z);
                }
                println!();
            }
        }
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&all).map_err(|e| e.to_string())?
        );
    }
    Ok(ExitCode::SUCCESS)
}

pub fn calibrate(a: CalibrateArgs) -> Result<ExitCode, String> {
    let (c, r) = a
        .board
        .split_once(['x', 'X'])
        .ok_or("--board must be COLSxROWS, e.g. 9x6")?;
    let cols: usize = c.trim().parse().map_err(|_| "--board: bad COLS")?;
    let rows: usize = r.trim().parse().map_err(|_| "--board: bad ROWS")?;
    if cols < 2 || rows < 2 {
        return Err("--board needs at least 2x2 inner corners".into());
    }
    if !(a.square.is_finite() && a.square > 0.0) {
        return Err("--square must be positive".into());
    }
    let board = Board {
        cols,
        rows,
        square: a.square,
    };
    let (names, cal) = dart_vision::tools::calibrate_dir(&a.images, &board)?;
    for (n, f) in names.iter().zip(&cal.found) {
        println!("{n}: {}", if *f { "board found" } else { "no board" });
    }
    let m = &cal.camera;
    println!(
        "thesis model: rho_x {:.3} rho_y {:.3} u0 {:.3} v0 {:.3} k_ud {:.5}; reprojection RMS {:.4} px",
        m.rho_x, m.rho_y, m.u0, m.v0, m.k_ud, cal.rms_thesis
    );
    println!(
        "OpenCV: fx {:.3} fy {:.3} cx {:.3} cy {:.3} dist {:?}; reprojection RMS {:.4} px",
        cal.opencv_k[0],
        cal.opencv_k[1],
        cal.opencv_k[2],
        cal.opencv_k[3],
        cal.opencv_dist,
        cal.rms_opencv
    );
    std::fs::write(&a.out, dart_vision::tools::camera_file(&cal))
        .map_err(|e| format!("{}: {e}", a.out))?;
    println!("wrote {}", a.out);
    Ok(ExitCode::SUCCESS)
}

pub fn vision_fit(a: VisionFitArgs) -> Result<ExitCode, String> {
    let camera = match &a.camera {
        Some(f) => dart_vision::tools::read_camera_file(f)?,
        None => CameraModel {
            k_ud: 0.1,
            ..CameraModel::default()
        },
    };
    let (d_min, d_max) = match a.distance[..] {
        [lo, hi] if lo.is_finite() && hi.is_finite() && 0.05 <= lo && lo < hi => (lo, hi),
        _ => return Err("--distance MIN MAX: 0.05 <= MIN < MAX".into()),
    };
    if !(a.tag_size.is_finite() && a.tag_size > 0.0) {
        return Err("--tag-size must be positive".into());
    }
    if !(a.noise.is_finite() && a.noise >= 0.0) || a.frames == 0 {
        return Err("--noise must be >= 0 and --frames > 0".into());
    }
    let samples = noise_fit::measure(
        a.frames,
        a.seed,
        camera,
        a.tag_size,
        (d_min, d_max),
        a.noise,
    )?;
    let fit = noise_fit::fit(&samples);
    println!(
        "{} frames, {} detections; per cell (side px, view rad): found/frames, sigma of \
         lateral/d, depth/d (about its median), attitude; flips; depth bias",
        samples.len(),
        fit.found
    );
    for r in &fit.table {
        println!(
            "  side {:5.1} view {:.2}: {:4}/{:<4} lateral {:.2e} depth {:.2e} attitude {:.2e} \
             flip {:.3} bias {:+.2e}",
            r.side_px,
            r.view,
            r.found,
            r.frames,
            r.lateral,
            r.depth,
            r.attitude,
            r.flip,
            r.depth_bias
        );
    }
    println!("marker_camera parameters:");
    println!("  min_pixels: {:.1},", fit.min_pixels);
    println!("  noise_table: {},", fit.table_ron());
    Ok(ExitCode::SUCCESS)
}
