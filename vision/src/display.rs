//! The display sink of thesis 5.7 (the `display()` thread) and its telemetry overlay
//! (Fig. 5.8, Fig. 5.13): `--video FILE` (the thesis's `--rec`) writes the processed
//! video with the overlay as an MJPG AVI, `--windows` shows it live in an OpenCV window.
//! Both are one executor [`Observer`], so the vision block stays pure: the sink only
//! reads what the graph publishes, on the calling thread of the executor (lockstep or
//! real time).
//!
//! # What is drawn (Fig. 5.8)
//! * top left: the current gate id and the supervisor phase, the position of the drone
//!   in the fixed frame, the endpoints E1 and E2 of the current gate, logical time;
//! * top right: the error vector, set-point minus position (cm per axis, its norm) and
//!   the heading error ψ_d − ψ (deg);
//! * bottom left: the detected markers (id, position in the camera frame) and the
//!   flight mode (pilot switches);
//! * bottom right: the attitude of the drone, roll / pitch / yaw in degrees (roll +
//!   right side down, pitch + nose up, yaw = the heading ψ about +y_fixed);
//! * on the image: the corners and ids of the detected tags, and E1 / E2 projected into
//!   the image when a `CameraPose` channel and a camera model (the `camera` parameter of
//!   the detector or renderer) are known.
//!
//! The text is computed by [`overlay_text`] (pure, tested as strings), then drawn by
//! [`Overlay::draw`]. Missing telemetry shows as `-`.
//!
//! # Channels, by message type
//! [`Sources::from_graph`] picks one channel per kind from the graph's outputs:
//! `GrayFrame` (the image; the one wired into the block publishing `TagDetections` if
//! any), `TagDetections`, `MarkerDetections` (from the same block as the tags, else the
//! one wired into the planner), `GateTarget` (the planner's `target`), `Setpoint` and
//! `MissionStatus` (of the block publishing `GateTarget` if any), `Pose` (the one wired
//! into that block), `FlightMode`, `CameraPose`. A name in `prefer` (`block.port`) wins
//! over these rules. Channel numbers are those of the graph's [`Wiring`] table, which
//! both executors use.
//!
//! A frame is produced at every publication of the image channel; a graph without
//! images (the simulator's synthetic `marker_camera`) is clocked by its
//! `MarkerDetections` channel and drawn on a black 660x660 canvas.
//!
//! # Failures
//! Opening the AVI or the window fails early with a message. `--windows` without a
//! display (neither `DISPLAY` nor `WAYLAND_DISPLAY` set, or a local `DISPLAY=:N` with no
//! X server listening) is an error before any window is created: OpenCV's Qt backend
//! would otherwise abort the process. Errors while running are kept (the first one) and
//! reported by [`Display::finish`]; the run goes on.

use dart_blocks::camera_model::CameraModel;
use dart_framework::Graph;
use dart_framework::exec::{Observer, Wiring};
use dart_framework::msg::frames::wrap_pi;
use dart_framework::msg::mission::Phase;
use dart_framework::msg::{
    AnySlot, CameraPose, FRAME_SIZE, FlightMode, GateTarget, GrayFrame, MarkerDetections, Message,
    MissionStatus, MsgType, Pose, Setpoint, Slot, TagDetections,
};
use dart_framework::time::Tick;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use opencv::core::{CV_8UC3, Mat, Point, Scalar, Size};
use opencv::prelude::*;
use opencv::{highgui, imgproc, videoio};

/// The latest telemetry seen by the display.
#[derive(Clone, Copy, Debug, Default)]
pub struct Telemetry {
    /// Logical time of the frame, s.
    pub time_s: f64,
    pub target: Option<GateTarget>,
    pub status: Option<MissionStatus>,
    pub setpoint: Option<Setpoint>,
    pub pose: Option<Pose>,
    pub mode: Option<FlightMode>,
    pub markers: Option<MarkerDetections>,
    pub tags: Option<TagDetections>,
    pub camera: Option<CameraPose>,
}

/// The four text blocks of the overlay, one string per line.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OverlayText {
    pub top_left: Vec<String>,
    pub top_right: Vec<String>,
    pub bottom_left: Vec<String>,
    pub bottom_right: Vec<String>,
}

/// Roll and pitch of a body (FRD) in the fixed frame (y up), rad: roll + right side
/// down, pitch + nose up (the `AttitudeCommand` conventions).
pub fn roll_pitch(q_fixed_body: &UnitQuaternion<f64>) -> (f64, f64) {
    let up = Vector3::y();
    let fwd = q_fixed_body * Vector3::x();
    let right = q_fixed_body * Vector3::y();
    let down = q_fixed_body * Vector3::z();
    let pitch = libm::asin(fwd.dot(&up).clamp(-1.0, 1.0));
    let roll = libm::atan2(-right.dot(&up), -down.dot(&up));
    (roll, pitch)
}

/// `v` with its sign and `digits` decimals; a value that rounds to zero prints `+0.0`.
fn signed(v: f64, digits: usize) -> String {
    let s = format!("{v:+.digits$}");
    match s.strip_prefix('-') {
        Some(r) if r.bytes().all(|b| b == b'0' || b == b'.') => format!("+{r}"),
        _ => s,
    }
}

fn xyz(v: &Vector3<f64>, scale: f64, digits: usize) -> String {
    let c = |x: f64| signed(x * scale, digits);
    format!("x {} y {} z {}", c(v.x), c(v.y), c(v.z))
}

/// The overlay's text from the telemetry (Fig. 5.8 layout).
pub fn overlay_text(t: &Telemetry) -> OverlayText {
    let mut o = OverlayText::default();
    // top left: gate, position, endpoints, time
    let gate = match (t.target, t.status) {
        (Some(g), _) if g.gate_id == u32::MAX => "gate - (mission complete)".to_string(),
        (Some(g), _) => format!(
            "gate {} {}",
            g.gate_id,
            Phase::from_code(g.phase).map_or("?", Phase::name)
        ),
        (None, Some(s)) if s.complete => "gate - (mission complete)".to_string(),
        (None, Some(s)) => format!(
            "gate {}{}",
            s.target_id,
            if s.waiting { " waiting" } else { "" }
        ),
        (None, None) => "gate -".to_string(),
    };
    o.top_left.push(gate);
    o.top_left.push(match &t.pose {
        Some(p) if p.valid => format!("pos {} m", xyz(&p.p_fixed, 1.0, 3)),
        Some(p) => format!("pos {} m (no fix)", xyz(&p.p_fixed, 1.0, 3)),
        None => "pos -".to_string(),
    });
    match t.target {
        Some(g) if g.known => {
            o.top_left
                .push(format!("E1 {} m", xyz(&g.e1_fixed, 1.0, 2)));
            o.top_left
                .push(format!("E2 {} m", xyz(&g.e2_fixed, 1.0, 2)));
        }
        Some(g) if g.gate_id != u32::MAX => o.top_left.push("E1 E2 - (gate not in map)".into()),
        _ => {}
    }
    o.top_left.push(format!("t {:.2} s", t.time_s));
    // top right: error vector = set-point - position
    match (&t.setpoint, &t.pose) {
        (Some(s), Some(p)) => {
            let e = s.p_fixed - p.p_fixed;
            o.top_right.push(format!("err {} cm", xyz(&e, 100.0, 1)));
            o.top_right.push(format!(
                "|err| {:.1} cm  yaw {} deg",
                e.norm() * 100.0,
                signed(wrap_pi(s.psi - p.psi).to_degrees(), 1)
            ));
        }
        _ => o.top_right.push("err -".to_string()),
    }
    // bottom left: markers, then the flight mode (last line, at the bottom)
    if let Some(m) = &t.markers {
        o.bottom_left.push(format!("markers {}", m.count));
        for k in m.iter() {
            o.bottom_left.push(format!(
                "id {} cam {} m",
                k.id,
                xyz(&k.p_marker_cam, 1.0, 2)
            ));
        }
    }
    o.bottom_left.push(match t.mode {
        Some(FlightMode {
            autonomous: true,
            mission: true,
        }) => "mode AUTO + MISSION".to_string(),
        Some(FlightMode {
            autonomous: true, ..
        }) => "mode AUTO (hover)".to_string(),
        Some(_) => "mode MANUAL".to_string(),
        None => "mode -".to_string(),
    });
    // bottom right: attitude
    o.bottom_right.push(match &t.pose {
        Some(p) => {
            let (r, pi) = roll_pitch(&p.q_fixed_body);
            let d = |a: f64| signed(a.to_degrees(), 1);
            format!("att r {} p {} y {} deg", d(r), d(pi), d(p.psi))
        }
        None => "att -".to_string(),
    });
    o
}

/// The pixels of E1 and E2 of the current gate, when the camera pose and model are
/// known and the points are in front of the camera and inside the image.
pub fn project_endpoints(t: &Telemetry, model: Option<&CameraModel>) -> [Option<Vector2<f64>>; 2] {
    let (Some(g), Some(cam), Some(m)) = (t.target, t.camera, model) else {
        return [None, None];
    };
    if !g.known {
        return [None, None];
    }
    let px = |e: &Vector3<f64>| {
        let p_cam = cam.q_fixed_cam.inverse() * (e - cam.p_cam_fixed);
        m.project(&p_cam).filter(|p| m.contains(p))
    };
    [px(&g.e1_fixed), px(&g.e2_fixed)]
}

fn cv<T>(r: opencv::Result<T>) -> Result<T, String> {
    r.map_err(|e| e.to_string())
}

const GREEN: (f64, f64, f64) = (0.0, 255.0, 0.0);
const RED: (f64, f64, f64) = (0.0, 0.0, 255.0);
const YELLOW: (f64, f64, f64) = (0.0, 255.0, 255.0);
const FONT: i32 = imgproc::FONT_HERSHEY_SIMPLEX;
const SCALE: f64 = 0.5;
const LINE: i32 = 18;

fn colour(c: (f64, f64, f64)) -> Scalar {
    Scalar::new(c.0, c.1, c.2, 0.0)
}

fn pt(v: &Vector2<f64>) -> Point {
    Point::new(v.x.round() as i32, v.y.round() as i32)
}

/// Text with a black outline, readable on any background.
fn label(img: &mut Mat, s: &str, org: Point, c: (f64, f64, f64)) -> opencv::Result<()> {
    let black = Scalar::all(0.0);
    imgproc::put_text(img, s, org, FONT, SCALE, black, 3, imgproc::LINE_AA, false)?;
    imgproc::put_text(
        img,
        s,
        org,
        FONT,
        SCALE,
        colour(c),
        1,
        imgproc::LINE_AA,
        false,
    )
}

/// Draws the telemetry onto a BGR image.
#[derive(Clone, Debug, Default)]
pub struct Overlay {
    /// The camera model, for projecting the endpoints (none: they are text only).
    pub model: Option<CameraModel>,
}

impl Overlay {
    pub fn draw(&self, t: &Telemetry, img: &mut Mat) -> opencv::Result<()> {
        let (w, h) = (img.cols(), img.rows());
        if let Some(tags) = &t.tags {
            for tag in tags.iter() {
                let p = |i: usize| pt(&tag.corners[i % 4]);
                for i in 0..4 {
                    imgproc::line_def(img, p(i), p(i + 1), colour(GREEN))?;
                }
                imgproc::circle_def(img, p(0), 3, colour(RED))?;
                label(img, &tag.id.to_string(), p(0), RED)?;
            }
        }
        for (name, px) in ["E1", "E2"]
            .iter()
            .zip(project_endpoints(t, self.model.as_ref()))
        {
            if let Some(px) = px {
                imgproc::circle(img, pt(&px), 6, colour(YELLOW), 2, imgproc::LINE_AA, 0)?;
                label(img, name, pt(&px) + Point::new(8, -8), YELLOW)?;
            }
        }
        let text = overlay_text(t);
        let width = |s: &str| {
            let mut base = 0;
            imgproc::get_text_size(s, FONT, SCALE, 1, &mut base).map(|z| z.width)
        };
        for (i, s) in text.top_left.iter().enumerate() {
            label(img, s, Point::new(8, 20 + LINE * i as i32), GREEN)?;
        }
        for (i, s) in text.top_right.iter().enumerate() {
            let x = w - 8 - width(s)?;
            label(img, s, Point::new(x, 20 + LINE * i as i32), GREEN)?;
        }
        let bottom = |n: usize, i: usize| h - 10 - LINE * (n - 1 - i) as i32;
        let n = text.bottom_left.len();
        for (i, s) in text.bottom_left.iter().enumerate() {
            label(img, s, Point::new(8, bottom(n, i)), GREEN)?;
        }
        let n = text.bottom_right.len();
        for (i, s) in text.bottom_right.iter().enumerate() {
            let x = w - 8 - width(s)?;
            label(img, s, Point::new(x, bottom(n, i)), GREEN)?;
        }
        Ok(())
    }
}

/// The channels the display reads, by kind (see the module doc).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Sources {
    pub frame: Option<usize>,
    pub tags: Option<usize>,
    pub markers: Option<usize>,
    pub target: Option<usize>,
    pub setpoint: Option<usize>,
    pub status: Option<usize>,
    pub pose: Option<usize>,
    pub mode: Option<usize>,
    pub camera: Option<usize>,
    /// Rate of the clock channel (image, else markers), Hz: the video's frame rate.
    pub rate_hz: u32,
}

impl Sources {
    /// Picks the channels of `g` (rules in the module doc) from its wiring table `w`;
    /// names in `prefer` (`block.port`) win.
    pub fn from_graph(g: &Graph, w: &Wiring, prefer: &[&str]) -> Self {
        let pick = |t: MsgType, rule: &dyn Fn(usize) -> bool| -> Option<usize> {
            let c: Vec<usize> = w.of_type(t).collect();
            let named = c
                .iter()
                .find(|&&ch| prefer.contains(&w.channels[ch].name.as_str()));
            named
                .or_else(|| c.iter().find(|&&ch| rule(ch)))
                .or(c.first())
                .copied()
        };
        fn ty<T: Message>() -> MsgType {
            MsgType::of::<T>()
        }
        let block_of = |ch: Option<usize>| ch.map(|c| w.channels[c].block);
        let tags = pick(ty::<TagDetections>(), &|_| true);
        let target = pick(ty::<GateTarget>(), &|_| true);
        let vision = block_of(tags);
        let planner = block_of(target);
        let frame = pick(ty::<GrayFrame>(), &|c| {
            vision.is_some_and(|v| w.feeds(c, v))
        });
        let markers = pick(ty::<MarkerDetections>(), &|c| {
            Some(w.channels[c].block) == vision || planner.is_some_and(|p| w.feeds(c, p))
        });
        let setpoint = pick(ty::<Setpoint>(), &|c| Some(w.channels[c].block) == planner);
        let status = pick(ty::<MissionStatus>(), &|c| {
            Some(w.channels[c].block) == planner
        });
        let owner = block_of(setpoint);
        let pose = pick(ty::<Pose>(), &|c| owner.is_some_and(|p| w.feeds(c, p)));
        let clock = frame.or(markers);
        Self {
            frame,
            tags,
            markers,
            target,
            setpoint,
            status,
            pose,
            mode: pick(ty::<FlightMode>(), &|_| true),
            camera: pick(ty::<CameraPose>(), &|_| true),
            rate_hz: block_of(clock).map_or(0, |b| g.blocks[b].rate_hz),
        }
    }

    /// The channel that clocks the video: the image, else the markers.
    pub fn clock(&self) -> Option<usize> {
        self.frame.or(self.markers)
    }
}

/// The camera model of the graph: the `camera` parameter of the block publishing
/// `TagDetections`, else of the first block that has one.
pub fn camera_model(g: &Graph, w: &Wiring, sources: &Sources) -> Option<CameraModel> {
    let owner = sources
        .tags
        .and_then(|ch| w.channels.get(ch).map(|c| c.block));
    let parse = |bi: usize| {
        let b = g.blocks.get(bi)?;
        b.spec.params.iter().find(|p| p.name == "camera")?;
        b.params.parse::<CameraModel>("camera").ok()
    };
    owner
        .and_then(parse)
        .or_else(|| (0..g.blocks.len()).find_map(parse))
}

/// MJPG AVI output.
pub struct AviWriter {
    writer: videoio::VideoWriter,
    size: Size,
    resized: Mat,
    /// Frames written.
    pub frames: u64,
}

impl AviWriter {
    /// Opens `path` for `width x height` BGR frames at `fps`.
    pub fn create(path: &str, width: i32, height: i32, fps: f64) -> Result<Self, String> {
        let fourcc = cv(videoio::VideoWriter::fourcc('M', 'J', 'P', 'G'))?;
        let size = Size::new(width, height);
        let writer = cv(videoio::VideoWriter::new(path, fourcc, fps, size, true))?;
        if !cv(writer.is_opened())? {
            return Err(format!("{path}: cannot open the video writer"));
        }
        Ok(Self {
            writer,
            size,
            resized: Mat::default(),
            frames: 0,
        })
    }

    /// Appends a frame (scaled to the video size if it differs).
    pub fn write(&mut self, bgr: &Mat) -> Result<(), String> {
        if cv(bgr.size())? == self.size {
            cv(self.writer.write(bgr))?;
        } else {
            let (s, inter) = (self.size, imgproc::INTER_LINEAR);
            cv(imgproc::resize(bgr, &mut self.resized, s, 0.0, 0.0, inter))?;
            cv(self.writer.write(&self.resized))?;
        }
        self.frames += 1;
        Ok(())
    }

    /// Closes the file; returns the number of frames.
    pub fn finish(mut self) -> Result<u64, String> {
        cv(self.writer.release())?;
        Ok(self.frames)
    }
}

/// Whether a window can be opened: a display is configured and, for a local X display
/// (`DISPLAY=:N`), an X server listens on its socket. Checked before OpenCV creates a
/// window, because its Qt backend aborts the process when it cannot connect.
pub fn check_display() -> Result<(), String> {
    let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
    let (x, wayland) = (var("DISPLAY"), var("WAYLAND_DISPLAY"));
    let Some(d) = x else {
        return match wayland {
            Some(_) => Ok(()),
            None => Err("--windows needs a display, but neither DISPLAY nor \
                         WAYLAND_DISPLAY is set (record the video with --video FILE \
                         instead, or run under xvfb-run)"
                .to_string()),
        };
    };
    // local displays ":N" / ":N.S" / "unix:N": probe the server's socket
    let local = d.strip_prefix("unix").unwrap_or(&d);
    let Some(num) = local
        .strip_prefix(':')
        .map(|n| n.split('.').next().unwrap_or(n))
        .filter(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
    else {
        return Ok(()); // remote or unusual display: leave it to the toolkit
    };
    let path = format!("/tmp/.X11-unix/X{num}");
    if std::os::unix::net::UnixStream::connect(&path).is_ok() || abstract_x11(&path) {
        Ok(())
    } else {
        Err(format!(
            "--windows: DISPLAY={d} but no X server answers on {path}"
        ))
    }
}

fn abstract_x11(path: &str) -> bool {
    use std::os::linux::net::SocketAddrExt;
    use std::os::unix::net::{SocketAddr, UnixStream};
    SocketAddr::from_abstract_name(path.as_bytes())
        .and_then(|a| UnixStream::connect_addr(&a))
        .is_ok()
}

/// A live OpenCV (highgui) window. Refreshed at every frame, non-blocking
/// (`wait_key(1)`). Closed on drop.
pub struct LiveWindow {
    title: String,
    /// Frames shown.
    pub frames: u64,
}

impl LiveWindow {
    /// Opens the window after [`check_display`].
    pub fn open(title: &str) -> Result<Self, String> {
        check_display()?;
        let flags = highgui::WINDOW_AUTOSIZE | highgui::WINDOW_GUI_NORMAL;
        cv(highgui::named_window(title, flags))?;
        Ok(Self {
            title: title.to_string(),
            frames: 0,
        })
    }

    pub fn show(&mut self, bgr: &Mat) -> Result<(), String> {
        cv(highgui::imshow(&self.title, bgr))?;
        self.pump(1)?;
        self.frames += 1;
        Ok(())
    }

    /// Runs the window's event loop for about `ms` milliseconds (at least once).
    pub fn pump(&self, ms: i32) -> Result<(), String> {
        cv(highgui::wait_key(ms.max(1))).map(|_| ())
    }
}

impl Drop for LiveWindow {
    fn drop(&mut self) {
        let _ = highgui::destroy_window(&self.title);
        let _ = highgui::wait_key(1);
    }
}

/// The display sink: gathers telemetry from the [`Sources`] and, at every frame of the
/// clock channel, draws the overlay and hands the image to the AVI and/or the window.
pub struct Display {
    pub sources: Sources,
    pub telemetry: Telemetry,
    pub overlay: Overlay,
    base_hz: f64,
    bgr: Mat,
    avi: Option<AviWriter>,
    window: Option<LiveWindow>,
    stream: Option<FrameSink>,
    /// Tick of the frame being drawn.
    tick: Tick,
    /// Frames drawn.
    pub frames: u64,
    /// First error while running (the run goes on).
    pub error: Option<String>,
}

/// JPEG encoding of a BGR image (`width` x `height`, 3 bytes per pixel), quality 85:
/// the compressed camera channel of the live view.
pub fn jpeg(width: u32, height: u32, bgr: &[u8]) -> Result<Vec<u8>, String> {
    let n = (width as usize) * (height as usize) * 3;
    let px = bgr.get(..n).filter(|_| n > 0).ok_or("bad image size")?;
    let flat = cv(Mat::new_rows_cols_with_data(
        height as i32,
        (width * 3) as i32,
        px,
    ))?;
    let img = cv(flat.reshape(3, height as i32))?;
    let mut out = opencv::core::Vector::<u8>::new();
    let params =
        opencv::core::Vector::<i32>::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, 85]);
    if !cv(opencv::imgcodecs::imencode(".jpg", &img, &mut out, &params))? {
        return Err("JPEG encoding failed".into());
    }
    Ok(out.to_vec())
}

/// Receives every drawn frame: (tick, width, height, BGR pixels, 3 bytes per pixel,
/// row-major); see [`Display::stream`].
pub type FrameSink = Box<dyn FnMut(Tick, u32, u32, &[u8])>;

/// What the display produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DisplayReport {
    pub recorded: u64,
    pub shown: u64,
}

impl Display {
    /// A display of graph `g`, with no output yet (see [`Self::record`], [`Self::window`]).
    pub fn new(g: &Graph, prefer: &[&str]) -> Result<Self, String> {
        let wiring = Wiring::new(g);
        let sources = Sources::from_graph(g, &wiring, prefer);
        if sources.clock().is_none() {
            return Err(
                "--video / --windows: the graph publishes neither a GrayFrame \
                        (camera image) nor MarkerDetections to display"
                    .to_string(),
            );
        }
        Ok(Self {
            overlay: Overlay {
                model: camera_model(g, &wiring, &sources),
            },
            sources,
            telemetry: Telemetry::default(),
            base_hz: g.time.base_hz as f64,
            bgr: Mat::default(),
            avi: None,
            window: None,
            stream: None,
            tick: 0,
            frames: 0,
            error: None,
        })
    }

    /// Also writes the video to `path` (MJPG AVI, 660x660, at the clock channel's rate).
    pub fn record(&mut self, path: &str) -> Result<(), String> {
        let n = FRAME_SIZE as i32;
        let fps = f64::from(self.sources.rate_hz.max(1));
        self.avi = Some(AviWriter::create(path, n, n, fps)?);
        Ok(())
    }

    /// Also shows the video live.
    pub fn window(&mut self) -> Result<(), String> {
        self.window = Some(LiveWindow::open("DART display")?);
        Ok(())
    }

    /// Also hands every drawn frame to `sink` (the live view of `--foxglove`), on the
    /// executor's observer thread: the sink must only copy or queue it.
    pub fn stream(&mut self, sink: FrameSink) {
        self.stream = Some(sink);
    }

    /// Closes the outputs.
    pub fn finish(mut self) -> Result<DisplayReport, String> {
        let shown = self.window.take().map_or(0, |w| w.frames);
        let recorded = match self.avi.take() {
            Some(a) => a.finish()?,
            None => 0,
        };
        match self.error {
            Some(e) => Err(e),
            None => Ok(DisplayReport { recorded, shown }),
        }
    }

    fn image(&mut self, frame: Option<&GrayFrame>) -> Result<(), String> {
        match frame {
            Some(f) => {
                let n = (f.width as usize).saturating_mul(f.height as usize);
                let px = f
                    .pixels
                    .0
                    .get(..n)
                    .filter(|_| n > 0)
                    .ok_or("bad frame size")?;
                let (w, h) = (f.width as i32, f.height as i32);
                let grey = cv(Mat::new_rows_cols_with_data(h, w, px))?;
                let code = imgproc::COLOR_GRAY2BGR;
                cv(imgproc::cvt_color_def(&grey, &mut self.bgr, code))?;
            }
            None => {
                let n = FRAME_SIZE as i32;
                self.bgr = cv(Mat::new_rows_cols_with_default(
                    n,
                    n,
                    CV_8UC3,
                    Scalar::all(0.0),
                ))?;
            }
        }
        cv(self.overlay.draw(&self.telemetry, &mut self.bgr))?;
        if let Some(a) = self.avi.as_mut() {
            a.write(&self.bgr)?;
        }
        if let Some(w) = self.window.as_mut() {
            w.show(&self.bgr)?;
        }
        if let Some(sink) = self.stream.as_mut() {
            let (w, h) = (self.bgr.cols() as u32, self.bgr.rows() as u32);
            sink(self.tick, w, h, cv(self.bgr.data_bytes())?);
        }
        self.frames += 1;
        Ok(())
    }
}

fn take<T: Message>(slot: &dyn AnySlot, into: &mut Option<T>) {
    if let Some(s) = slot.as_any().downcast_ref::<Slot<T>>() {
        *into = Some(s.value);
    }
}

impl Observer for Display {
    fn published(&mut self, tick: Tick, ch: usize, slot: &dyn AnySlot) {
        let s = self.sources;
        let t = &mut self.telemetry;
        let is = |c: Option<usize>| c == Some(ch);
        if is(s.tags) {
            take(slot, &mut t.tags);
        }
        if is(s.markers) {
            take(slot, &mut t.markers);
        }
        if is(s.target) {
            take(slot, &mut t.target);
        }
        if is(s.setpoint) {
            take(slot, &mut t.setpoint);
        }
        if is(s.status) {
            take(slot, &mut t.status);
        }
        if is(s.pose) {
            take(slot, &mut t.pose);
        }
        if is(s.mode) {
            take(slot, &mut t.mode);
        }
        if is(s.camera) {
            take(slot, &mut t.camera);
        }
        if !is(s.clock()) {
            return;
        }
        t.time_s = tick as f64 / self.base_hz;
        self.tick = tick;
        let frame = slot.as_any().downcast_ref::<Slot<GrayFrame>>();
        if let Err(e) = self.image(frame.map(|f| &f.value))
            && self.error.is_none()
        {
            self.error = Some(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dart_framework::msg::MarkerPose;
    use dart_framework::msg::frames::q_fixed_body_level;

    fn flying() -> Telemetry {
        let mut markers = MarkerDetections::default();
        markers.push(MarkerPose {
            id: 0,
            p_marker_cam: Vector3::new(0.1, -0.05, 3.0),
            ..Default::default()
        });
        Telemetry {
            time_s: 12.5,
            target: Some(GateTarget {
                gate_id: 0,
                known: true,
                phase: Phase::Approach.code(),
                e1_fixed: Vector3::new(0.0, 1.0, -4.0),
                e2_fixed: Vector3::new(0.0, 1.0, -6.0),
                ..Default::default()
            }),
            setpoint: Some(Setpoint {
                p_fixed: Vector3::new(0.01, 1.02, -1.0),
                psi: 0.0,
                ..Default::default()
            }),
            pose: Some(Pose {
                p_fixed: Vector3::new(0.0, 1.0, -1.015),
                q_fixed_body: q_fixed_body_level(-0.02618),
                psi: -0.02618,
                valid: true,
                ..Default::default()
            }),
            mode: Some(FlightMode {
                autonomous: true,
                mission: true,
            }),
            markers: Some(markers),
            ..Default::default()
        }
    }

    #[test]
    fn fig_5_8_text_from_telemetry() {
        let o = overlay_text(&flying());
        assert_eq!(
            o.top_left,
            [
                "gate 0 approach",
                "pos x +0.000 y +1.000 z -1.015 m",
                "E1 x +0.00 y +1.00 z -4.00 m",
                "E2 x +0.00 y +1.00 z -6.00 m",
                "t 12.50 s",
            ]
        );
        // error = set-point - position: (1, 2, 1.5) cm, norm sqrt(1 + 4 + 2.25) = 2.69
        // yaw error = 0 - (-1.5 deg) = +1.5 deg
        assert_eq!(
            o.top_right,
            ["err x +1.0 y +2.0 z +1.5 cm", "|err| 2.7 cm  yaw +1.5 deg"]
        );
        assert_eq!(
            o.bottom_left,
            [
                "markers 1",
                "id 0 cam x +0.10 y -0.05 z +3.00 m",
                "mode AUTO + MISSION"
            ]
        );
        assert_eq!(o.bottom_right, ["att r +0.0 p +0.0 y -1.5 deg"]);
    }

    #[test]
    fn missing_and_partial_telemetry() {
        let o = overlay_text(&Telemetry::default());
        assert_eq!(o.top_left, ["gate -", "pos -", "t 0.00 s"]);
        assert_eq!(o.top_right, ["err -"]);
        assert_eq!(o.bottom_left, ["mode -"]);
        assert_eq!(o.bottom_right, ["att -"]);
        let mut t = flying();
        t.target = t.target.map(|g| GateTarget {
            known: false,
            phase: Phase::Waiting.code(),
            ..g
        });
        t.mode = Some(FlightMode::default());
        let o = overlay_text(&t);
        assert_eq!(o.top_left[0], "gate 0 waiting");
        assert_eq!(o.top_left[2], "E1 E2 - (gate not in map)");
        assert_eq!(o.bottom_left.last().unwrap(), "mode MANUAL");
        t.target = Some(GateTarget {
            gate_id: u32::MAX,
            phase: Phase::Complete.code(),
            ..Default::default()
        });
        assert_eq!(overlay_text(&t).top_left[0], "gate - (mission complete)");
        // without the planner's target, the mission status gives the gate
        t.target = None;
        t.status = Some(MissionStatus {
            target_id: 2,
            waiting: true,
            ..Default::default()
        });
        assert_eq!(overlay_text(&t).top_left[0], "gate 2 waiting");
    }

    #[test]
    fn signed_never_prints_minus_zero() {
        assert_eq!(signed(-1e-17, 1), "+0.0");
        assert_eq!(signed(-0.04, 1), "+0.0");
        assert_eq!(signed(-0.05, 1), "-0.1");
        assert_eq!(signed(2.0, 2), "+2.00");
    }

    #[test]
    fn attitude_signs() {
        use dart_framework::msg::frames::q_fixed_body_from_ned;
        // right side down: roll +10 deg about body x (FRD, in NED at North heading)
        let roll = UnitQuaternion::from_euler_angles(10f64.to_radians(), 0.0, 0.0);
        let (r, p) = roll_pitch(&q_fixed_body_from_ned(&roll));
        assert!((r.to_degrees() - 10.0).abs() < 1e-9 && p.abs() < 1e-9);
        // nose up: pitch +5 deg about body y (right)
        let pitch = UnitQuaternion::from_euler_angles(0.0, 5f64.to_radians(), 0.0);
        let (r, p) = roll_pitch(&q_fixed_body_from_ned(&pitch));
        assert!(r.abs() < 1e-9 && (p.to_degrees() - 5.0).abs() < 1e-9);
    }

    #[test]
    fn endpoints_project_through_the_camera() {
        let mut t = flying();
        let model = CameraModel::default();
        assert_eq!(project_endpoints(&t, Some(&model)), [None, None]);
        // camera at the origin height 1, looking along -z at E1/E2 straight ahead:
        // camera z = -z_fixed, x = +x_fixed, y (down) = -y_fixed, i.e. π about x_fixed
        let cam = CameraPose {
            p_cam_fixed: Vector3::new(0.0, 1.0, 0.0),
            q_fixed_cam: UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
            capture_tick: 0,
        };
        t.camera = Some(cam);
        let [e1, e2] = project_endpoints(&t, Some(&model));
        let (c1, c2) = (e1.unwrap(), e2.unwrap());
        // both on the optical axis: the principal point
        assert!((c1.x - model.u0).abs() < 1e-6 && (c1.y - model.v0).abs() < 1e-6);
        assert!((c2 - c1).norm() < 1e-6);
        assert_eq!(project_endpoints(&t, None), [None, None]);
    }

    #[test]
    fn overlay_draws_text_in_the_corners() {
        let n = FRAME_SIZE as i32;
        let mut img = Mat::new_rows_cols_with_default(n, n, CV_8UC3, Scalar::all(0.0)).unwrap();
        Overlay::default().draw(&flying(), &mut img).unwrap();
        let green = |x0: i32, y0: i32, w: i32, h: i32| {
            let mut k = 0;
            for y in y0..y0 + h {
                for x in x0..x0 + w {
                    let p = img.at_2d::<opencv::core::Vec3b>(y, x).unwrap();
                    k += usize::from(p[1] > 200 && p[0] < 60 && p[2] < 60);
                }
            }
            k
        };
        assert!(green(0, 0, 200, 100) > 50, "top left");
        assert!(green(n - 200, 0, 200, 40) > 50, "top right");
        assert!(green(0, n - 40, 200, 40) > 50, "bottom left");
        assert!(green(n - 200, n - 25, 200, 25) > 50, "bottom right");
        assert_eq!(green(250, 250, 160, 160), 0, "the middle stays free");
    }

    // The display on a closed rendered chain is tested in dart-sim (sim/tests/display_rendered.rs).

    #[test]
    fn no_display_is_a_clear_error() {
        // the environment is process-wide: only this test touches it
        let saved: Vec<_> = ["DISPLAY", "WAYLAND_DISPLAY"]
            .iter()
            .map(|k| (*k, std::env::var_os(k)))
            .collect();
        unsafe {
            std::env::remove_var("DISPLAY");
            std::env::remove_var("WAYLAND_DISPLAY");
        }
        let none = check_display().unwrap_err();
        unsafe { std::env::set_var("DISPLAY", ":987") };
        let dead = check_display().unwrap_err();
        let window = LiveWindow::open("never").err();
        for (k, v) in saved {
            match v {
                Some(v) => unsafe { std::env::set_var(k, v) },
                None => unsafe { std::env::remove_var(k) },
            }
        }
        assert!(
            none.contains("neither DISPLAY nor WAYLAND_DISPLAY"),
            "{none}"
        );
        assert!(dead.contains("/tmp/.X11-unix/X987"), "{dead}");
        assert!(window.unwrap().contains("X987"));
    }
}
