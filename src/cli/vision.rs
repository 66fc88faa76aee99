//! `dart detect` and `dart calibrate` (the vision tools of dart-vision).

use clap::Args;
use dart::{Error, Exit};
use dart_blocks::camera_model::CameraModel;
use dart_sim::noise_fit;
use dart_vision::april::AprilParams;
use dart_vision::calib::Board;
use dart_vision::detect::{BACKENDS, DICTS, DetectorConfig, REFINES};
use serde_json::json;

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
    /// Corner refinement of the opencv backend; auto: apriltag for the aruco_*
    /// dictionaries, contour for the apriltag_* ones (the most accurate on real
    /// photographs, docs/vision.md).
    #[arg(long, default_value = "auto", value_parser = clap::builder::PossibleValuesParser::new(REFINES))]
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
    /// Inner corners of the board, COLSxROWS (e.g. 9x6; 3 to 100 each).
    #[arg(long)]
    pub board: String,
    /// Edge of a square, m.
    #[arg(long)]
    pub square: f64,
    /// Camera file to write.
    #[arg(long, default_value = "camera.ron")]
    pub out: String,
}

/// Largest tag or board square, m.
const MAX_SIZE_M: f64 = 100.0;

/// `--FLAG VALUE` in metres: positive and at most [`MAX_SIZE_M`].
fn metres(flag: &str, v: f64) -> Result<f64, Error> {
    if v.is_finite() && v > 0.0 && v <= MAX_SIZE_M {
        Ok(v)
    } else {
        Err(Error::Input(format!(
            "--{flag} {}: must be a size in metres within (0, {MAX_SIZE_M}]",
            dart::error::num(v)
        )))
    }
}

pub fn detect(a: DetectArgs) -> Result<Exit, Error> {
    metres("tag-size", a.tag_size)?;
    let april = AprilParams {
        quad_decimate: a.decimate,
        quad_sigma: a.sigma,
        refine_edges: a.refine_edges,
        min_white_black_diff: a.min_white_black_diff,
        ..AprilParams::default()
    };
    april.validate().map_err(|e| {
        let flag = match e.field {
            "quad_decimate" => "decimate",
            "quad_sigma" => "sigma",
            f => f,
        };
        Error::Input(format!("--{flag} {}", e.message))
    })?;
    let camera = a
        .camera
        .as_deref()
        .map(dart_vision::tools::read_camera_file)
        .transpose()
        .map_err(|e| format!("--camera {e}"))?;
    let cfg = DetectorConfig {
        backend: a.backend.clone(),
        dict: a.dict.clone(),
        refine: a.refine.clone(),
        april,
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
        println!("{}", serde_json::to_string(&all).map_err(Error::run)?);
    }
    Ok(Exit::Ok)
}

/// Fails early for an output that cannot be written at the end: a directory, a path
/// whose directory does not exist, a FIFO that nobody reads (opened now and returned,
/// to be written at the end). A file is left as it is until then.
fn check_output_path(flag: &str, path: &str) -> Result<Option<std::fs::File>, Error> {
    use std::os::unix::fs::FileTypeExt;
    let p = std::path::Path::new(path);
    if p.is_dir() {
        return Err(Error::Input(format!("--{flag} {path}: is a directory")));
    }
    let dir = p.parent().filter(|d| !d.as_os_str().is_empty());
    if dir.is_some_and(|d| !d.is_dir()) {
        return Err(Error::Input(format!("--{flag} {path}: no such directory")));
    }
    if std::fs::metadata(p).is_ok_and(|m| m.file_type().is_fifo()) {
        return dart_framework::files::create(p)
            .map(Some)
            .map_err(|e| Error::Input(format!("--{flag} {path}: {e}")));
    }
    Ok(None)
}

/// Most inner corners per side of a calibration board.
const MAX_BOARD_SIDE: usize = 100;

pub fn calibrate(a: CalibrateArgs) -> Result<Exit, Error> {
    let (c, r) = a
        .board
        .split_once(['x', 'X'])
        .ok_or("--board must be COLSxROWS, e.g. 9x6")?;
    let side = |what: &str, t: &str| -> Result<usize, Error> {
        match t.trim().parse::<usize>() {
            Ok(n) if (3..=MAX_BOARD_SIDE).contains(&n) => Ok(n),
            _ => Err(Error::Input(format!(
                "--board {}: {what} must be a whole number of inner corners from 3 to \
                 {MAX_BOARD_SIDE}",
                a.board
            ))),
        }
    };
    let (cols, rows) = (side("COLS", c)?, side("ROWS", r)?);
    metres("square", a.square)?;
    let fifo = check_output_path("out", &a.out)?;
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
    use std::io::Write;
    fifo.map_or_else(|| std::fs::File::create(&a.out), Ok)
        .and_then(|mut f| f.write_all(dart_vision::tools::camera_file(&cal).as_bytes()))
        .map_err(|e| Error::Run(format!("--out {}: {e}", a.out)))?;
    println!("wrote {}", a.out);
    Ok(Exit::Ok)
}

/// Most frames of `dart vision-fit` (8000 take about a minute).
const MAX_FIT_FRAMES: usize = 1_000_000;

pub fn vision_fit(a: VisionFitArgs) -> Result<Exit, Error> {
    let camera = match &a.camera {
        Some(f) => dart_vision::tools::read_camera_file(f).map_err(|e| format!("--camera {e}"))?,
        None => CameraModel {
            k_ud: 0.1,
            ..CameraModel::default()
        },
    };
    let n = dart_framework::msg::FRAME_SIZE as u32;
    if camera.width > n || camera.height > n {
        return Err(Error::Input(format!(
            "--camera: a {}x{} px camera; vision-fit renders frames of at most {n}x{n} px",
            camera.width, camera.height
        )));
    }
    let (d_min, d_max) = match a.distance[..] {
        [lo, hi] if lo.is_finite() && hi.is_finite() && 0.05 <= lo && lo < hi && hi <= 1000.0 => {
            (lo, hi)
        }
        _ => return Err("--distance MIN MAX: 0.05 <= MIN < MAX <= 1000 m".into()),
    };
    metres("tag-size", a.tag_size)?;
    if !(a.noise.is_finite() && (0.0..=255.0).contains(&a.noise)) {
        return Err(Error::Input(format!(
            "--noise {}: must be within 0..255 grey levels",
            dart::error::num(f64::from(a.noise))
        )));
    }
    if !(1..=MAX_FIT_FRAMES).contains(&a.frames) {
        return Err(Error::Input(format!(
            "--frames {}: must be within 1..={MAX_FIT_FRAMES}",
            a.frames
        )));
    }
    let samples = noise_fit::measure(
        a.frames,
        a.seed,
        camera,
        a.tag_size,
        (d_min, d_max),
        a.noise,
    )
    .map_err(|e| match &a.camera {
        Some(f) => format!("--camera {f}: {e}"),
        None => e,
    })?;
    let fit = noise_fit::fit(&samples);
    if fit.table.is_empty() {
        return Err(Error::Input(format!(
            "--frames {}: {} detections fill no cell of the noise table (a cell needs {} \
             detections); render more frames",
            a.frames,
            fit.found,
            noise_fit::MIN_CELL
        )));
    }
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
    Ok(Exit::Ok)
}
