//! `camera_render`: the simulated camera (thesis 4.4.2: 660x660 grey at 30 Hz). Renders
//! what a camera at a given pose sees of a world of tags, through the thesis's camera
//! model with barrel distortion (4.2-4.4), so that the real detector runs in the loop.
//!
//! # Rendering by inverse mapping
//!
//! For each pixel `(u, v)` and each of its n x n sub-samples (n = 2 for tags whose cells
//! cover 6 px or more, up to 6 for cells of 2 px: ceil(12 / cell px)) the ray
//! through it is `r = pixel_to_ray(u, v) = (x^c/z^c, y^c/z^c, 1)` (4.2-4.3), in the
//! camera frame. In the frame of a tag (x right, y up, z out of its face, origin at its
//! centre), the ray starts at `o = R_marker_cam (0 − t)` with direction
//! `d = R_marker_cam r` (`t` = tag centre in the camera frame); it meets the tag plane
//! `z = 0` at `λ = −o_z / d_z`, `λ > 0`, point `(x, y) = o + λ d`. The point falls in the
//! cell `(col, row) = (x / c + W/2, −y / c + W/2)` of the tag image (W = `total_width`
//! cells, 10 for tag36h11 including its one-cell white border, c = size / 8: `size` is
//! the edge of the black square), outside it in a white margin of `margin` cells. The
//! nearest tag hit wins. A pixel's grey level is the mean of its samples (the pixel's
//! area integral, anti-aliasing); then an optional 3x3 binomial blur ([1 2 1]ᵀ[1 2 1]/16, focus blur)
//! and Gaussian noise (σ `noise` grey levels, from `ctx.rng`, see [`Renderer`]'s
//! `add_noise`: each row a random window of a pre-drawn table), rounded and clamped.
//!
//! Only pixels inside the bounding box of each tag's projected outline (edges sampled
//! with `project`, since distortion bends them) are ray-traced; the rest is background.
//! Tags seen from behind, or not entirely in front of the camera, are not drawn.
//!
//! Tag bitmaps: the AprilTag library's own `apriltag_to_image` (upright official
//! tag36h11 image; OpenCV's DICT_APRILTAG_36h11 bitmap is this one turned by 180°).
//!
//! # Frames
//! World tags are given in the fixed frame (x right, y up, z towards the drone): the tag
//! frame is the fixed frame turned by `psi` about +y_fixed and moved to `p_fixed`, so
//! `psi = 0` is a tag facing +z_fixed like the reference marker. The camera pose input
//! `CameraPose { p_cam_fixed, q_fixed_cam, capture_tick }`; a camera facing the marker squarely has
//! `q_fixed_cam = diag(1, −1, −1)`.
//!
//! # Ports
//! * in `pose`: `CameraPose` (required).
//! * out `frame`: `GrayFrame` (`frame.capture_tick`, `frame.width`, `frame.height`,
//!   `frame.pixels`), `capture_tick` = the pose's `capture_tick` (its shutter time).
//!
//! # Parameters
//! `camera` (CameraModel RON, at most 660x660), `tags` (list of `(id, size [m], p_fixed
//! [m], psi [rad])`), `world` (more tags, as the `world` of `marker_camera`: a rendered
//! graph copies the modelled camera's world literally and sets `tags: []`, tests
//! `world_tags_match_the_modelled_camera` and `tests/rendered_graphs.rs`), `family`,
//! `margin` (white cells around the tag's own border),
//! `black`, `white`, `background` (grey levels), `noise` (σ, grey levels), `blur`.
//!
//! # Safe behaviour
//! A frame is rendered for each fresh pose only (the pose source sets the frame
//! rate). A non-finite camera pose is rejected and counted (`rejected()`); the last
//! good pose is rendered instead, stamped with the rejected pose's capture tick, so the
//! frame rate holds. Until a first good pose arrives nothing is published.

use crate::world::{World, q_fixed_marker};
use dart_blocks::camera_model::CameraModel;
use dart_framework::block::{BuildContext, Counter};
use dart_framework::math::StandardNormal;
use dart_framework::msg::{CameraPose, FRAME_SIZE, GrayFrame, Health};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec,
};
use dart_vision::april::Family;
use nalgebra::{Rotation3, UnitQuaternion, Vector2, Vector3};
use rand::Rng;
use serde::Deserialize;

const POSE: In<CameraPose> = In::new(0, "pose", "Camera pose in the fixed frame").required();
const FRAME: Out<GrayFrame> = Out::new(0, "frame", "Rendered grey frame");
const REJECTED: Counter = Counter::new(
    0,
    "rejected",
    "non-finite camera poses (the last good pose is rendered)",
);
const HEALTH: Out<Health> = Out::health(1, &[REJECTED.spec()]);

/// One tag of the rendered world.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WorldTag {
    pub id: u32,
    /// Edge of the black square, m.
    pub size: f64,
    /// Tag centre in the fixed frame, m.
    pub p_fixed: (f64, f64, f64),
    /// Rotation of the tag about +y_fixed, rad (0: facing +z_fixed).
    #[serde(default)]
    pub psi: f64,
}

impl WorldTag {
    /// q_fixed_tag: tag axes in the fixed frame.
    pub fn q_fixed_tag(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), self.psi)
    }
    pub fn p_fixed(&self) -> Vector3<f64> {
        Vector3::new(self.p_fixed.0, self.p_fixed.1, self.p_fixed.2)
    }
}

const DEFAULT_CAMERA: &str =
    "(u0: 330.0, v0: 330.0, rho_x: 500.0, rho_y: 500.0, k_ud: 0.0, width: 660, height: 660)";

pub const SPEC: BlockSpec = BlockSpec {
    kind: "camera_render",
    doc: "Simulated camera: ray-traces the tags of a world through the thesis camera model \
          with barrel distortion (4.2-4.4), 2x2 supersampling, blur and Gaussian noise, into a \
          660x660 grey frame (4.4.2).",
    inputs: &[POSE.spec()],
    outputs: &[FRAME.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new("camera", ParamKind::ron::<CameraModel>("CameraModel"), "px")
            .default(DEFAULT_CAMERA)
            .doc("camera model (4.2-4.4), at most 660x660"),
        ParamSpec::new("tags", ParamKind::ron::<Vec<WorldTag>>("[WorldTag]"), "m")
            .default("[(id: 0, size: 0.16, p_fixed: (0.0, 0.0, 0.0), psi: 0.0)]")
            .doc("tags of the world: (id, size of the black square [m], p_fixed [m], psi [rad])"),
        ParamSpec::new("world", ParamKind::ron::<World>("World"), "m")
            .default("()")
            .doc(
                "more tags: a `marker_camera` world (markers and gate tags), rendered with `tags`",
            ),
        ParamSpec::new(
            "family",
            ParamKind::Str {
                choices: dart_vision::april::FAMILIES,
            },
            "1",
        )
        .default("\"apriltag_36h11\"")
        .doc("tag family"),
        ParamSpec::new(
            "margin",
            ParamKind::Float {
                min: 0.0,
                max: 10.0,
            },
            "1",
        )
        .default("1.0")
        .doc("extra white margin around the tag image, in cells"),
        ParamSpec::new(
            "black",
            ParamKind::Float {
                min: 0.0,
                max: 255.0,
            },
            "1",
        )
        .default("25.0")
        .doc("grey level of black cells"),
        ParamSpec::new(
            "white",
            ParamKind::Float {
                min: 0.0,
                max: 255.0,
            },
            "1",
        )
        .default("225.0")
        .doc("grey level of white cells"),
        ParamSpec::new(
            "background",
            ParamKind::Float {
                min: 0.0,
                max: 255.0,
            },
            "1",
        )
        .default("120.0")
        .doc("grey level of the background"),
        ParamSpec::new(
            "noise",
            ParamKind::Float {
                min: 0.0,
                max: 50.0,
            },
            "1",
        )
        .default("2.0")
        .doc("standard deviation of the Gaussian pixel noise, grey levels"),
        ParamSpec::new("blur", ParamKind::Bool, "1")
            .default("true")
            .doc("3x3 binomial blur of the tags"),
    ],
    rates: RateSpec::Range { min: 1, max: 120 },
    default_rate: 30,
    build,
    portable: true,
};

/// A tag bitmap: `w x w` cells, 0 black, 1 white.
#[derive(Clone, Debug)]
struct Bitmap {
    w: usize,
    cells: Vec<f32>,
}

/// Rendering settings and textures of the world.
pub struct Scene {
    pub camera: CameraModel,
    tags: Vec<(WorldTag, Bitmap)>,
    /// Cells per black-square edge (8 for 36h11).
    border_cells: f64,
    pub margin: f64,
    pub black: f32,
    pub white: f32,
    pub background: f32,
    pub noise: f32,
    pub blur: bool,
}

/// A tag prepared for one frame: its pose in the camera frame and bounding box.
#[derive(Clone, Copy)]
struct Prepared {
    index: usize,
    r_tag_cam: Rotation3<f64>,
    /// Camera centre in the tag frame.
    o_tag: Vector3<f64>,
    cell: f64,
    half_cells: f64,
    extent: f64,
    bbox: (usize, usize, usize, usize),
    /// Sub-samples per pixel axis.
    sub: usize,
}

/// The renderer with its buffers (allocated once, at the first frame).
pub struct Renderer {
    pub scene: Scene,
    img: Vec<f32>,
    tmp: Vec<f32>,
    prepared: Vec<Prepared>,
    /// Sensor noise table and the noisy background levels (allocated and drawn at
    /// the first frame: the generator is only available in `step`).
    noise: Vec<f32>,
    noise_bg: Vec<u8>,
    noise_drawn: bool,
}

impl Scene {
    pub fn new(camera: CameraModel, family: &str, tags: &[WorldTag]) -> Result<Self, String> {
        camera.validate()?;
        if camera.width as usize * camera.height as usize > FRAME_SIZE * FRAME_SIZE
            || camera.width as usize > FRAME_SIZE
        {
            return Err(format!("the frame is at most {FRAME_SIZE}x{FRAME_SIZE}"));
        }
        let fam = Family::new(family).ok_or_else(|| format!("unknown family {family}"))?;
        let mut out = Vec::with_capacity(tags.len());
        for t in tags {
            if !(t.size.is_finite() && t.size > 0.0) {
                return Err(format!("tag {}: size must be positive", t.id));
            }
            if !(t.psi.is_finite() && t.p_fixed().iter().all(|c| c.is_finite())) {
                return Err(format!("tag {}: pose must be finite", t.id));
            }
            let (w, px) = fam
                .bitmap(t.id)
                .ok_or_else(|| format!("tag id {} is not in {family}", t.id))?;
            let cells = px.iter().map(|p| f32::from(*p) / 255.0).collect();
            out.push((*t, Bitmap { w, cells }));
        }
        Ok(Self {
            camera,
            tags: out,
            border_cells: f64::from(fam.width_at_border().max(1)),
            margin: 1.0,
            black: 25.0,
            white: 225.0,
            background: 120.0,
            noise: 2.0,
            blur: true,
        })
    }

    /// Corners (DART order: top-left, top-right, bottom-right, bottom-left of the upright
    /// tag) of the black square of tag `index` in its own frame, m.
    pub fn tag_corners(size: f64) -> [Vector3<f64>; 4] {
        let h = size / 2.0;
        [
            Vector3::new(-h, h, 0.0),
            Vector3::new(h, h, 0.0),
            Vector3::new(h, -h, 0.0),
            Vector3::new(-h, -h, 0.0),
        ]
    }
}

/// Pose of a tag in the camera frame: (R_cam_tag, tag centre in the camera frame).
pub fn tag_in_camera(tag: &WorldTag, pose: &CameraPose) -> (UnitQuaternion<f64>, Vector3<f64>) {
    let q_cam_fixed = pose.q_fixed_cam.inverse();
    let q_cam_tag = q_cam_fixed * tag.q_fixed_tag();
    let t = q_cam_fixed * (tag.p_fixed() - pose.p_cam_fixed);
    (q_cam_tag, t)
}

impl Renderer {
    /// The buffers (two frames of `f32` and the noise tables, ~4 MB at 660x660) are
    /// allocated at the first frame, like the noise is drawn then: a build is cheap,
    /// and `graph check` builds every block of a graph to validate it.
    pub fn new(scene: Scene) -> Self {
        let k = scene.tags.len();
        Self {
            scene,
            img: Vec::new(),
            tmp: Vec::new(),
            prepared: Vec::with_capacity(k),
            noise: Vec::new(),
            noise_bg: Vec::new(),
            noise_drawn: false,
        }
    }

    /// Allocates the buffers (zeroed) before the first frame; a no-op after it.
    fn allocate(&mut self) {
        if !self.noise.is_empty() {
            return;
        }
        let n = self.scene.camera.width as usize * self.scene.camera.height as usize;
        let table = NOISE_TABLE + self.scene.camera.width as usize;
        self.img = vec![0.0; n];
        self.tmp = vec![0.0; n];
        self.noise = vec![0.0; table];
        self.noise_bg = vec![0; table];
    }

    fn prepare(&mut self, pose: &CameraPose) {
        self.prepared.clear();
        let cam = &self.scene.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        for (index, (tag, bm)) in self.scene.tags.iter().enumerate() {
            let (q_cam_tag, t) = tag_in_camera(tag, pose);
            let r_tag_cam = q_cam_tag.inverse().to_rotation_matrix();
            let o_tag = r_tag_cam * (-t);
            if o_tag.z <= 0.0 {
                continue; // seen from behind or edge-on
            }
            let cell = tag.size / self.scene.border_cells;
            let half_cells = bm.w as f64 / 2.0;
            let extent = (half_cells + self.scene.margin) * cell;
            // outline of the tag with its margin, sampled along the edges
            let (mut u_min, mut v_min, mut u_max, mut v_max) =
                (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
            let mut ok = true;
            const N: usize = 16;
            'edges: for e in 0..4 {
                for i in 0..N {
                    let s = -extent + 2.0 * extent * i as f64 / N as f64;
                    let p = match e {
                        0 => Vector3::new(s, extent, 0.0),
                        1 => Vector3::new(extent, -s, 0.0),
                        2 => Vector3::new(-s, -extent, 0.0),
                        _ => Vector3::new(-extent, s, 0.0),
                    };
                    match cam.project(&(q_cam_tag * p + t)) {
                        Some(px) => {
                            u_min = u_min.min(px.x);
                            u_max = u_max.max(px.x);
                            v_min = v_min.min(px.y);
                            v_max = v_max.max(px.y);
                        }
                        None => {
                            ok = false;
                            break 'edges;
                        }
                    }
                }
            }
            if !ok || u_max < -1.0 || v_max < -1.0 || u_min > w as f64 || v_min > h as f64 {
                continue;
            }
            // one pixel of slack for the blur and the sub-samples
            let clampi = |x: f64, n: usize| x.max(0.0).min(n as f64 - 1.0) as usize;
            let bbox = (
                clampi(u_min.floor() - 2.0, w),
                clampi(v_min.floor() - 2.0, h),
                clampi(u_max.ceil() + 2.0, w),
                clampi(v_max.ceil() + 2.0, h),
            );
            // finer sampling of small tags: a cell of c px gets ceil(12 / c) samples per
            // pixel axis (2..6). With 2x2 a 20 px tag's edges land on quarter pixels,
            // and its range error follows the sub-pixel phase as the camera drifts
            // (3.5 cm std at 4 m in the line mission, 1.7 cm with 5x5)
            let cell_px = cam.rho_x * cell / t.norm();
            let sub = (12.0 / cell_px).ceil().clamp(2.0, 6.0) as usize;
            self.prepared.push(Prepared {
                index,
                r_tag_cam,
                o_tag,
                cell,
                half_cells,
                extent,
                bbox,
                sub,
            });
        }
    }

    /// Intensity seen along the camera ray `r` (z = 1), or None if no tag is hit.
    fn shade(&self, u: usize, v: usize, r: &Vector3<f64>) -> Option<f32> {
        let mut best: Option<(f64, f32)> = None;
        for p in &self.prepared {
            let (u0, v0, u1, v1) = p.bbox;
            if u < u0 || u > u1 || v < v0 || v > v1 {
                continue;
            }
            let d = p.r_tag_cam * r;
            if d.z >= 0.0 {
                continue;
            }
            let lambda = -p.o_tag.z / d.z;
            if best.is_some_and(|(l, _)| l <= lambda) {
                continue;
            }
            let x = p.o_tag.x + lambda * d.x;
            let y = p.o_tag.y + lambda * d.y;
            if x.abs() > p.extent || y.abs() > p.extent {
                continue;
            }
            let col = x / p.cell + p.half_cells;
            let row = -y / p.cell + p.half_cells;
            let Some((_, bm)) = self.scene.tags.get(p.index) else {
                continue;
            };
            let wf = bm.w as f64;
            let value = if col >= 0.0 && row >= 0.0 && col < wf && row < wf {
                bm.cells
                    .get(row as usize * bm.w + col as usize)
                    .copied()
                    .unwrap_or(1.0)
            } else {
                1.0
            };
            best = Some((lambda, value));
        }
        best.map(|(_, v)| self.scene.black + (self.scene.white - self.scene.black) * v)
    }

    /// Renders the view from `pose` into `frame` (pixels, width, height; not the tick).
    pub fn render(
        &mut self,
        pose: &CameraPose,
        rng: &mut rand_chacha::ChaCha8Rng,
        frame: &mut GrayFrame,
    ) {
        self.allocate();
        self.prepare(pose);
        let cam = self.scene.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let bg = self.scene.background;
        self.img.fill(bg);
        for i in 0..self.prepared.len() {
            let Some(&p) = self.prepared.get(i) else {
                continue;
            };
            let (u0, v0, u1, v1) = p.bbox;
            let n = p.sub;
            let step = 1.0 / n as f64;
            let offset = |k: usize| (k as f64 + 0.5) * step - 0.5;
            let norm = 1.0 / (n * n) as f32;
            for v in v0..=v1 {
                for u in u0..=u1 {
                    let mut acc = 0.0f32;
                    for a in 0..n {
                        for b in 0..n {
                            let px = Vector2::new(u as f64 + offset(b), v as f64 + offset(a));
                            acc += cam
                                .pixel_to_ray(&px)
                                .and_then(|r| self.shade(u, v, &r))
                                .unwrap_or(bg);
                        }
                    }
                    if let Some(x) = self.img.get_mut(v * w + u) {
                        *x = acc * norm;
                    }
                }
            }
        }
        if self.scene.blur {
            self.tmp.copy_from_slice(&self.img);
            for p in &self.prepared {
                let (u0, v0, u1, v1) = p.bbox;
                for v in v0.max(1)..=v1.min(h.saturating_sub(2)) {
                    for u in u0.max(1)..=u1.min(w.saturating_sub(2)) {
                        let g = |du: usize, dv: usize| {
                            self.tmp
                                .get((v + dv - 1) * w + u + du - 1)
                                .copied()
                                .unwrap_or(bg)
                        };
                        let s = g(0, 0)
                            + g(2, 0)
                            + g(0, 2)
                            + g(2, 2)
                            + 2.0 * (g(1, 0) + g(0, 1) + g(2, 1) + g(1, 2))
                            + 4.0 * g(1, 1);
                        if let Some(x) = self.img.get_mut(v * w + u) {
                            *x = s / 16.0;
                        }
                    }
                }
            }
        }
        frame.width = cam.width;
        frame.height = cam.height;
        self.add_noise(rng, frame);
    }

    /// Sensor noise: row `v` takes the window `[o_v, o_v + w)` of a table of
    /// [`NOISE_TABLE`] Gaussian samples (σ `noise`), at an offset `o_v` drawn for each
    /// row of each frame. Within a row the noise is white N(0, σ²); rows are windows of
    /// one table (~600 frames' worth of distinct windows), which the detector cannot
    /// tell from fresh noise, at 660 draws a frame instead of 435 600. Background
    /// pixels come from a table of the noisy background level (a row copy); only the
    /// tags' bounding boxes are rounded pixel by pixel.
    fn add_noise(&mut self, rng: &mut rand_chacha::ChaCha8Rng, frame: &mut GrayFrame) {
        let w = self.scene.camera.width as usize;
        let h = self.scene.camera.height as usize;
        if !self.noise_drawn {
            self.fill_noise_tables(rng);
        }
        let (noise, noise_bg) = (&self.noise, &self.noise_bg);
        for v in 0..h {
            let o = rng.random_range(0..NOISE_TABLE);
            let (Some(n_row), Some(bg_row), Some(dst), Some(src)) = (
                noise.get(o..o + w),
                noise_bg.get(o..o + w),
                frame.pixels.0.get_mut(v * w..(v + 1) * w),
                self.img.get(v * w..(v + 1) * w),
            ) else {
                continue;
            };
            dst.copy_from_slice(bg_row);
            for p in &self.prepared {
                let (u0, v0, u1, v1) = p.bbox;
                if v < v0 || v > v1 {
                    continue;
                }
                let span = u0..(u1 + 1).min(w);
                for ((d, s), n) in dst[span.clone()]
                    .iter_mut()
                    .zip(&src[span.clone()])
                    .zip(&n_row[span])
                {
                    *d = (s + n).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
    }

    /// Draws the noise table (once, from the block's generator, at the first frame).
    fn fill_noise_tables(&mut self, rng: &mut rand_chacha::ChaCha8Rng) {
        let sigma = self.scene.noise;
        let bg = self.scene.background;
        for (n, b) in self.noise.iter_mut().zip(self.noise_bg.iter_mut()) {
            if sigma > 0.0 {
                *n = sigma * rng.sample::<f32, _>(StandardNormal);
            }
            *b = (bg + *n).round().clamp(0.0, 255.0) as u8;
        }
        self.noise_drawn = true;
    }
}

/// Length of the sensor-noise table (samples).
pub const NOISE_TABLE: usize = 1 << 18;

/// The tags of a simulator world (markers, then gate tags at their offsets), as the
/// `marker_camera` block sees them.
pub fn world_tags(world: &World) -> Vec<WorldTag> {
    let markers = world.markers.iter().map(|m| WorldTag {
        id: m.id,
        size: m.size,
        p_fixed: m.p_fixed,
        psi: m.psi,
    });
    let gates = world.gates.iter().map(|g| {
        let p = q_fixed_marker(g.psi)
            * Vector3::new(g.tag_offset.0, g.tag_offset.1, g.tag_offset.2)
            + Vector3::new(g.p_fixed.0, g.p_fixed.1, g.p_fixed.2);
        WorldTag {
            id: g.id,
            size: g.tag_size,
            p_fixed: (p.x, p.y, p.z),
            psi: g.psi,
        }
    });
    markers.chain(gates).collect()
}

/// The block.
pub struct CameraRender {
    renderer: Renderer,
    last: Option<CameraPose>,
    rejected: u64,
}

impl CameraRender {
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

fn build(p: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let camera: CameraModel = p.parse("camera")?;
    // the camera's own errors name `camera` (Scene::new checks it too, as `tags`)
    camera
        .validate()
        .map_err(|e| ParamError::new("camera", e))?;
    if camera.width as usize > FRAME_SIZE || camera.height as usize > FRAME_SIZE {
        return Err(ParamError::new(
            "camera",
            format!("the frame is at most {FRAME_SIZE}x{FRAME_SIZE}"),
        ));
    }
    let mut tags: Vec<WorldTag> = p.parse("tags")?;
    let world: World = p.parse("world")?;
    world.validate().map_err(|e| ParamError::new("world", e))?;
    tags.extend(world_tags(&world));
    let family = p.string("family")?;
    let mut scene = Scene::new(camera, &family, &tags).map_err(|e| ParamError::new("tags", e))?;
    scene.margin = p.f64("margin")?;
    scene.black = p.f64("black")? as f32;
    scene.white = p.f64("white")? as f32;
    scene.background = p.f64("background")? as f32;
    scene.noise = p.f64("noise")? as f32;
    scene.blur = p.bool("blur")?;
    Ok(Box::new(CameraRender {
        renderer: Renderer::new(scene),
        last: None,
        rejected: 0,
    }))
}

fn pose_is_finite(p: &CameraPose) -> bool {
    p.p_cam_fixed.iter().all(|c| c.is_finite())
        && p.q_fixed_cam.coords.iter().all(|c| c.is_finite())
}

impl Block for CameraRender {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let Some(p) = io.fresh(POSE).copied() else {
            return;
        };
        if pose_is_finite(&p) {
            self.last = Some(p);
        } else {
            self.rejected += 1;
            io.count_to(REJECTED, self.rejected);
        }
        let Some(pose) = self.last else {
            return;
        };
        if let Some(frame) = io.output_mut(FRAME) {
            self.renderer.render(&pose, ctx.rng, frame);
            frame.capture_tick = p.capture_tick;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::look_at;
    use dart_framework::testing::BlockHarness;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn tag(id: u32, psi: f64) -> WorldTag {
        WorldTag {
            id,
            size: 0.16,
            p_fixed: (0.0, 0.0, 0.0),
            psi,
        }
    }

    fn clean(camera: CameraModel, tags: &[WorldTag]) -> Renderer {
        let mut s = Scene::new(camera, "apriltag_36h11", tags).unwrap();
        s.noise = 0.0;
        s.blur = false;
        Renderer::new(s)
    }

    fn px(f: &GrayFrame, u: f64, v: f64) -> u8 {
        f.pixels.0[v.round() as usize * 660 + u.round() as usize]
    }

    #[test]
    fn draws_the_official_tag_where_the_model_projects_it() {
        // camera 1 m in front of tag 0, facing it: the tag spans 80 px (ρ 500 x 0.16 m);
        // cell = 10 px. The bitmap of tag36h11 id 0 from the library: black border cells
        // and a white outer ring; sample cell centres through CameraModel::project.
        let cam = CameraModel {
            k_ud: 0.2,
            ..CameraModel::default()
        };
        let mut r = clean(cam, &[tag(0, 0.0)]);
        let pose = look_at(Vector3::new(0.0, 0.0, 1.0), Vector3::zeros(), 0.0);
        let mut f = Box::<GrayFrame>::default();
        r.render(&pose, &mut ChaCha8Rng::seed_from_u64(0), &mut f);
        let bm = Family::new("apriltag_36h11").unwrap().bitmap(0).unwrap();
        assert_eq!(bm.0, 10);
        let cell = 0.16 / 8.0;
        let mut checked = 0;
        for row in 0..10 {
            for col in 0..10 {
                // cell centre in the tag frame (x right, y up): the fixed frame here
                let x = (col as f64 + 0.5 - 5.0) * cell;
                let y = -(row as f64 + 0.5 - 5.0) * cell;
                let (q, t) = tag_in_camera(&tag(0, 0.0), &pose);
                let p = cam.project(&(q * Vector3::new(x, y, 0.0) + t)).unwrap();
                let want = if bm.1[row * 10 + col] == 0 { 25 } else { 225 };
                assert_eq!(px(&f, p.x, p.y), want, "cell ({col}, {row}) at {p}");
                checked += 1;
            }
        }
        assert_eq!(checked, 100);
        // the black border: row 1 is all black, the outer ring all white
        assert!((1..9).all(|c| bm.1[10 + c] == 0) && (0..10).all(|c| bm.1[c] == 255));
        // far from the tag: background, untouched
        assert_eq!(px(&f, 20.0, 20.0), 120);
        // not mirrored: the camera's +x (image right) is the fixed +x, so the tag's
        // right edge (x = +0.08) images right of the centre
        let (q, t) = tag_in_camera(&tag(0, 0.0), &pose);
        assert!(
            cam.project(&(q * Vector3::new(0.08, 0.0, 0.0) + t))
                .unwrap()
                .x
                > 330.0
        );
    }

    #[test]
    fn tags_behind_or_seen_from_the_back_are_not_drawn() {
        let mut r = clean(CameraModel::default(), &[tag(0, 0.0)]);
        let mut f = Box::<GrayFrame>::default();
        // behind the tag plane, looking at its back
        let pose = look_at(Vector3::new(0.0, 0.0, -1.0), Vector3::zeros(), 0.0);
        r.render(&pose, &mut ChaCha8Rng::seed_from_u64(0), &mut f);
        assert!(f.pixels.0.iter().all(|p| *p == 120));
        // looking away
        let pose = look_at(
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(0.0, 0.0, 2.0),
            0.0,
        );
        r.render(&pose, &mut ChaCha8Rng::seed_from_u64(0), &mut f);
        assert!(f.pixels.0.iter().all(|p| *p == 120));
    }

    #[test]
    fn world_tags_match_the_modelled_camera() {
        let w: World = ron::from_str(
            "(markers: [(id: 0, p_fixed: (0.0, 0.0, 0.0))], gates: [(id: 3, p_fixed: (1.0, 1.0, -5.0), \
             psi: 0.7, tag_offset: (0.1, 0.45, 0.0), tag_size: 0.3)])",
        )
        .unwrap();
        let ours = world_tags(&w);
        let theirs = w.tags();
        assert_eq!(ours.len(), 2);
        for (a, b) in ours.iter().zip(&theirs) {
            assert_eq!((a.id, a.size), (b.id, b.size));
            assert!((a.p_fixed() - b.p_fixed).norm() < 1e-12);
            assert!(a.q_fixed_tag().angle_to(&b.q_fixed_marker) < 1e-12);
        }
        // the gate tag: offset turned by psi about +y
        let (s, c) = libm::sincos(0.7f64);
        let want = Vector3::new(1.0 + 0.1 * c, 1.45, -5.0 - 0.1 * s);
        assert!((ours[1].p_fixed() - want).norm() < 1e-12, "{:?}", ours[1]);
    }

    #[test]
    fn noise_is_seeded_and_has_its_sigma() {
        let pose = look_at(Vector3::new(0.0, 0.0, 1.0), Vector3::zeros(), 0.0);
        // two frames of a fresh renderer from a seeded generator
        let frames = |seed: u64| {
            let mut s = Scene::new(CameraModel::default(), "apriltag_36h11", &[]).unwrap();
            s.noise = 3.0;
            let mut r = Renderer::new(s);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut f = [Box::<GrayFrame>::default(), Box::<GrayFrame>::default()];
            for f in &mut f {
                r.render(&pose, &mut rng, f);
            }
            f
        };
        let [a, a2] = frames(1);
        let [b, b2] = frames(1);
        let [c, _] = frames(2);
        assert!(a.pixels == b.pixels && a2.pixels == b2.pixels && a.pixels != c.pixels);
        // consecutive frames differ nearly everywhere (fresh row offsets)
        let same = a
            .pixels
            .0
            .iter()
            .zip(a2.pixels.0.iter())
            .filter(|(x, y)| x == y)
            .count();
        assert!((same as f64) < 0.3 * a.pixels.0.len() as f64, "{same}");
        let n = a.pixels.0.len() as f64;
        let mean = a.pixels.0.iter().map(|p| f64::from(*p)).sum::<f64>() / n;
        let var = a
            .pixels
            .0
            .iter()
            .map(|p| (f64::from(*p) - mean) * (f64::from(*p) - mean))
            .sum::<f64>()
            / n;
        assert!((mean - 120.0).abs() < 0.05, "{mean}");
        // rounding adds 1/12 to the variance: 9 + 0.083
        assert!(
            (var.sqrt() - 9.083f64.sqrt()).abs() < 0.05,
            "{}",
            var.sqrt()
        );
    }

    #[test]
    fn block_holds_the_last_good_pose_and_feeds_the_detector() {
        let mut h = BlockHarness::new(&SPEC, &[("noise", "0.0")], 30).unwrap();
        h.step();
        assert!(h.written::<GrayFrame>(0).is_none(), "no pose yet");
        let pose = CameraPose {
            capture_tick: 7,
            ..look_at(Vector3::new(0.1, 0.05, 1.2), Vector3::zeros(), 0.1)
        };
        h.set_input(0, pose);
        h.step();
        let f1 = h.written::<GrayFrame>(0).unwrap().pixels.0.to_vec();
        // the frame carries the shutter time of its pose
        assert_eq!(h.written::<GrayFrame>(0).unwrap().capture_tick, 7);
        // no fresh pose, no frame
        h.step();
        assert!(h.written::<GrayFrame>(0).is_none(), "stale pose");
        let mut bad = pose;
        bad.p_cam_fixed.x = f64::NAN;
        bad.capture_tick = 9;
        h.set_input(0, bad);
        h.step();
        let f2 = h.written::<GrayFrame>(0).unwrap();
        assert!(f2.pixels.0[..] == f1[..] && f2.capture_tick == 9);
        // the detector finds tag 0 where it is, in the closed loop
        let mut d = BlockHarness::new(&dart_vision::detector::SPEC, &[], 30).unwrap();
        d.set_input(0, *f2);
        d.step();
        let det = d
            .written::<dart_framework::msg::MarkerDetections>(0)
            .unwrap();
        let m = det.find(0).unwrap();
        let (_, t) = tag_in_camera(&tag(0, 0.0), &pose);
        assert!(
            (m.p_marker_cam - t).norm() < 3e-3,
            "{} vs {t}",
            m.p_marker_cam
        );
        assert_eq!(det.capture_tick, 9);
    }

    #[test]
    fn rejects_bad_worlds() {
        let bad = |t: &str| BlockHarness::new(&SPEC, &[("tags", t)], 30).is_err();
        assert!(bad("[(id: 100000, size: 0.16, p_fixed: (0.0, 0.0, 0.0))]"));
        assert!(bad("[(id: 1, size: -0.16, p_fixed: (0.0, 0.0, 0.0))]"));
        assert!(bad("[(id: 1, size: 0.16)]"));
        assert!(!bad(
            "[(id: 1, size: 0.16, p_fixed: (0.0, 1.0, 0.0), psi: 0.5)]"
        ));
    }
}
