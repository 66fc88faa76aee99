//! Camera source through OpenCV's `VideoCapture`: V4L2 devices, GStreamer pipelines and
//! video files, delivering the framework's [`GrayFrame`] (660x660 8-bit grey, 4.4.2) with
//! the CLOCK_MONOTONIC time of the capture, so that the vision latency (publication tick −
//! capture tick) is known.
//!
//! # Threads and dropping
//!
//! A capture thread owns the `VideoCapture` and grabs frames as fast as the source delivers
//! them. It keeps only the **newest** good frame in a one-frame slot: a frame the consumer
//! has not taken when the next one arrives is overwritten and counted in
//! [`DriverStats::dropped`]; nothing is queued, so a busy detector always gets the
//! freshest frame and memory stays bounded (three frame buffers in all, swapped, never
//! allocated per frame). [`Camera::take`] and [`Camera::wait_take`] swap the consumer's
//! buffer with the slot's.
//!
//! A video file is read the same way with [`FilePlayback::RealTime`] (paced at the file's
//! frame rate, dropping like a camera); with [`FilePlayback::EveryFrame`] the thread waits
//! for the consumer to take each frame, so every frame is delivered once, in order
//! (tests, analysis).
//!
//! # Capture time
//!
//! * **V4L2** (`/dev/videoN` through `CAP_V4L2`): OpenCV 4.6's V4L2 backend returns the
//!   dequeued buffer's `timestamp` (a `struct timeval`) as `CAP_PROP_POS_MSEC`
//!   (`1000 * tv_sec + tv_usec / 1000`, opencv `modules/videoio/src/cap_v4l.cpp`,
//!   `read_frame_v4l2` sets `timestamp = buf.timestamp`, `getProperty` returns it). With
//!   `V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC` (UVC and most capture drivers) that is
//!   CLOCK_MONOTONIC of the capture, the honest capture time: [`StampSource::DeviceBuffer`].
//!   The value is used only if it is plausible (in the past, at most 1 s old); otherwise
//!   the frame is stamped on grab and [`DriverStats::stamp_fallbacks`] counts it.
//! * **GStreamer** (`CAP_GSTREAMER`): `CAP_PROP_POS_MSEC` is a *position query* on the
//!   appsink (stream time since the pipeline started; OpenCV warns "may be unrealiable",
//!   opencv issue 19025), not a capture time on any clock we share. Frames are stamped
//!   with CLOCK_MONOTONIC right after `grab()` returns: [`StampSource::Grab`]. The stamp is
//!   late by the pipeline's latency (sensor exposure, ISP, conversion; at least 50 ms on a
//!   Pi CSI camera per the thesis), which must be measured once per camera and added to
//!   the vision latency budget.
//! * **Files** (FFMPEG or GStreamer): stamped on grab as well; [`FrameInfo::media_ms`]
//!   carries the position in the file.
//!
//! # Formats
//!
//! An 8-bit single-channel frame is copied; an 8-bit 3-channel frame is taken as BGR and
//! converted to grey (OpenCV's FFMPEG backend re-reads a grey recording as BGR; a V4L2
//! camera is converted to BGR by OpenCV) and counted in [`DriverStats::converted`];
//! anything else is dropped and counted in `bad_format`. A frame whose size is not the
//! configured one is dropped and counted in `bad_size`, unless [`FrameFit::CenterCrop`] is
//! set and the frame is larger, in which case its centre is cut out.

use crate::clock::monotonic_ns;
use crate::stats::DriverStats;
use dart_framework::msg::{FRAME_SIZE, GrayFrame};
use opencv::core::{self as cvcore, Mat, Rect};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Where frames come from.
#[derive(Clone, Debug, PartialEq)]
pub enum CameraSource {
    /// A V4L2 capture device (`/dev/video0`, `/dev/v4l/by-id/...`): USB/UVC cameras.
    /// `fps` is requested from the driver (0 = leave the device's default). A Raspberry Pi
    /// CSI camera is *not* usable this way (its `/dev/video*` nodes give raw Bayer data;
    /// the ISP is driven by libcamera): use [`libcamera_pipeline`].
    V4l2 { device: PathBuf, fps: u32 },
    /// A GStreamer pipeline ending in an `appsink` (see [`libcamera_pipeline`],
    /// [`nvargus_pipeline`], [`v4l2src_pipeline`], [`videotestsrc_pipeline`]).
    Gstreamer { pipeline: String },
    /// A video file (any container/codec OpenCV's FFMPEG or GStreamer backend reads).
    File {
        path: PathBuf,
        playback: FilePlayback,
    },
}

/// How a video file is played.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FilePlayback {
    /// Every frame once, in order: the capture thread waits for the consumer.
    EveryFrame,
    /// Paced at the file's frame rate, newest frame only, like a live camera.
    RealTime,
}

/// What to do with a frame that is not the configured size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameFit {
    /// Drop it (counted in `bad_size`).
    Exact,
    /// Cut the centre `width x height` out of a larger frame; drop a smaller one.
    CenterCrop,
}

/// Camera parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraConfig {
    pub source: CameraSource,
    /// Frame width the graph expects, pixels (at most 660, [`FRAME_SIZE`]).
    pub width: u32,
    /// Frame height the graph expects, pixels (at most 660).
    pub height: u32,
    pub fit: FrameFit,
    /// How long [`Camera::open`] waits for the source to start.
    pub open_timeout: Duration,
}

impl CameraConfig {
    /// The thesis's 660x660 frames from `source`, exact size, 10 s to start.
    pub fn new(source: CameraSource) -> Self {
        Self {
            source,
            width: FRAME_SIZE as u32,
            height: FRAME_SIZE as u32,
            fit: FrameFit::Exact,
            open_timeout: Duration::from_secs(10),
        }
    }
}

/// How a frame's capture time was obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StampSource {
    /// The V4L2 buffer timestamp (CLOCK_MONOTONIC, set by the kernel driver).
    DeviceBuffer,
    /// CLOCK_MONOTONIC when `grab()` returned (GStreamer, files, implausible V4L2 stamps).
    Grab,
}

/// Facts about one delivered frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameInfo {
    /// CLOCK_MONOTONIC time of the capture, ns (see the module doc for what it means per
    /// backend). The frame's `capture_tick` is left 0: the executor converts this.
    pub capture_ns: u64,
    pub stamp: StampSource,
    /// 1-based index of the frame among all frames grabbed from the source, including the
    /// dropped and rejected ones: gaps between delivered frames are drops or rejections.
    pub sequence: u64,
    /// `CAP_PROP_POS_MSEC` after the grab for a file (its position in the file, ms).
    pub media_ms: Option<f64>,
    /// The frame was BGR and was converted to grey.
    pub converted: bool,
}

/// Why a source stopped delivering.
#[derive(Clone, Debug, PartialEq)]
pub enum StreamEnd {
    /// A video file ended after `frames` frames.
    EndOfFile { frames: u64 },
    /// A live source stopped (GStreamer end-of-stream or error, V4L2 device gone or
    /// silent for OpenCV's 10 s select timeout).
    Stopped { frames: u64 },
    /// OpenCV raised an error while grabbing.
    Error { frames: u64, message: String },
}

/// What [`Camera::take`] and [`Camera::wait_take`] found.
#[derive(Clone, Debug, PartialEq)]
pub enum Next {
    /// A fresh frame was swapped into the caller's buffer.
    Frame(FrameInfo),
    /// No new frame (yet).
    Empty,
    /// The source ended; no frame will come any more.
    Ended(StreamEnd),
}

/// Opening a camera failed. Every message names the device, pipeline or file.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    #[error("camera {device}: no such device (is the camera plugged in? see `ls /dev/video*`)")]
    DeviceMissing { device: PathBuf },
    #[error(
        "camera {device}: cannot open it: {reason} (permission: is the user in the `video` group?)"
    )]
    DeviceAccess { device: PathBuf, reason: String },
    #[error("video file {path}: no such file")]
    FileMissing { path: PathBuf },
    /// The path exists but is not a regular file (a directory, a device, a FIFO).
    #[error("video file {path}: {what}, not a video file")]
    NotAFile { path: PathBuf, what: &'static str },
    #[error("camera {what}: OpenCV was built without the {backend} backend")]
    NoBackend { what: String, backend: &'static str },
    #[error("camera {what}: {backend} could not open it{hint}")]
    OpenFailed {
        what: String,
        backend: &'static str,
        hint: &'static str,
    },
    #[error(
        "camera {what}: the device delivers {got_w}x{got_h}, the graph wants {want_w}x{want_h}"
    )]
    WrongSize {
        what: String,
        got_w: u32,
        got_h: u32,
        want_w: u32,
        want_h: u32,
    },
    #[error(
        "camera {what}: frame size {width}x{height} is not within 1x1..{FRAME_SIZE}x{FRAME_SIZE}"
    )]
    BadSize {
        what: String,
        width: u32,
        height: u32,
    },
    #[error("camera {what}: OpenCV error: {message}")]
    OpenCv { what: String, message: String },
    #[error(
        "camera {what}: did not start within {seconds} s (a GStreamer pipeline without a source, or a device that never delivers)"
    )]
    OpenTimeout { what: String, seconds: f64 },
    #[error("camera {what}: cannot start the capture thread: {reason}")]
    Thread { what: String, reason: String },
}

/// Human-readable name of a source, used in every message.
pub fn describe(source: &CameraSource) -> String {
    match source {
        CameraSource::V4l2 { device, .. } => format!("{} (V4L2)", device.display()),
        CameraSource::Gstreamer { pipeline } => format!("pipeline `{pipeline}`"),
        CameraSource::File { path, .. } => format!("file {}", path.display()),
    }
}

struct Slot {
    frame: Box<GrayFrame>,
    /// Some while `frame` holds a frame the consumer has not taken.
    info: Option<FrameInfo>,
    counters: DriverStats,
    end: Option<StreamEnd>,
}

struct Shared {
    slot: Mutex<Slot>,
    changed: Condvar,
    stop: AtomicBool,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Slot> {
        // A panic in the capture thread while holding the lock would poison it; the slot's
        // data stays consistent (plain counters and a buffer), so keep using it.
        self.slot.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// An open camera with its capture thread. Dropping it stops the thread.
pub struct Camera {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    done: mpsc::Receiver<()>,
    what: String,
    backend: String,
}

impl Camera {
    /// Opens the source and starts the capture thread. Fails with a message naming the
    /// device, pipeline or file when it is missing, cannot be started, or does not start
    /// within [`CameraConfig::open_timeout`].
    ///
    /// The `VideoCapture` is created inside the capture thread: OpenCV's GStreamer backend
    /// waits without a time limit for a pipeline to preroll (one without a source element
    /// never does), so the caller waits for the thread's answer with a timeout and, past
    /// it, returns [`CameraError::OpenTimeout`] and leaves the blocked thread behind.
    pub fn open(config: &CameraConfig) -> Result<Camera, CameraError> {
        let what = describe(&config.source);
        let max = FRAME_SIZE as u32;
        if config.width == 0 || config.height == 0 || config.width > max || config.height > max {
            return Err(CameraError::BadSize {
                what,
                width: config.width,
                height: config.height,
            });
        }
        match &config.source {
            CameraSource::V4l2 { device, .. } => check_device(device)?,
            CameraSource::Gstreamer { .. } => {
                need_backend(&what, videoio::VideoCaptureAPIs::CAP_GSTREAMER, "GStreamer")?
            }
            CameraSource::File { path, .. } => {
                use std::os::unix::fs::FileTypeExt;
                let t = match std::fs::metadata(path) {
                    Ok(m) => m.file_type(),
                    Err(_) => return Err(CameraError::FileMissing { path: path.clone() }),
                };
                let what = if t.is_dir() {
                    "a directory"
                } else if t.is_fifo() {
                    "a FIFO"
                } else if t.is_char_device() || t.is_block_device() {
                    "a device"
                } else {
                    "a socket"
                };
                if !t.is_file() {
                    return Err(CameraError::NotAFile {
                        path: path.clone(),
                        what,
                    });
                }
            }
        }
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot {
                frame: Box::default(),
                info: None,
                counters: DriverStats::default(),
                end: None,
            }),
            changed: Condvar::new(),
            stop: AtomicBool::new(false),
        });
        let (opened_tx, opened) = mpsc::channel();
        let (done_tx, done) = mpsc::channel();
        let cfg = config.clone();
        let thread_shared = shared.clone();
        let thread_what = what.clone();
        let thread = std::thread::Builder::new()
            .name("dart-camera".into())
            .spawn(move || {
                match open_capture(&cfg, &thread_what) {
                    Ok((mut cap, play)) => {
                        let backend = cap.get_backend_name().unwrap_or_default();
                        let ctx = CaptureCtx {
                            shared: thread_shared,
                            width: cfg.width,
                            height: cfg.height,
                            fit: cfg.fit,
                            device_stamps: backend == "V4L2",
                            play,
                        };
                        if opened_tx.send(Ok(backend)).is_ok() {
                            ctx.run(&mut cap);
                        }
                    }
                    Err(e) => {
                        let _ = opened_tx.send(Err(e));
                    }
                }
                let _ = done_tx.send(());
            })
            .map_err(|e| CameraError::Thread {
                what: what.clone(),
                reason: e.to_string(),
            })?;
        let backend = match opened.recv_timeout(config.open_timeout) {
            Ok(Ok(backend)) => backend,
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => {
                shared.stop.store(true, Ordering::SeqCst);
                return Err(CameraError::OpenTimeout {
                    what,
                    seconds: config.open_timeout.as_secs_f64(),
                });
            }
        };
        Ok(Camera {
            shared,
            thread: Some(thread),
            done,
            what,
            backend,
        })
    }

    /// The source, as named in messages.
    pub fn name(&self) -> &str {
        &self.what
    }

    /// The OpenCV backend in use ("V4L2", "GSTREAMER", "FFMPEG").
    pub fn backend(&self) -> &str {
        &self.backend
    }

    /// A copy of the counters.
    pub fn counters(&self) -> DriverStats {
        self.shared.lock().counters
    }

    /// Takes the newest frame if there is one the caller has not had: swaps `out` with
    /// the slot (no copy). Never blocks beyond the slot's lock.
    pub fn take(&self, out: &mut Box<GrayFrame>) -> Next {
        let mut slot = self.shared.lock();
        self.take_locked(&mut slot, out)
    }

    /// Like [`Camera::take`], but waits up to `timeout` for a frame (or the end).
    pub fn wait_take(&self, out: &mut Box<GrayFrame>, timeout: Duration) -> Next {
        let deadline = Instant::now() + timeout;
        let mut slot = self.shared.lock();
        loop {
            match self.take_locked(&mut slot, out) {
                Next::Empty => {}
                other => return other,
            }
            let now = Instant::now();
            if now >= deadline {
                return Next::Empty;
            }
            slot = self
                .shared
                .changed
                .wait_timeout(slot, deadline - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    fn take_locked(&self, slot: &mut Slot, out: &mut Box<GrayFrame>) -> Next {
        if let Some(info) = slot.info.take() {
            std::mem::swap(out, &mut slot.frame);
            // An every-frame file reader waits for this.
            self.shared.changed.notify_all();
            return Next::Frame(info);
        }
        match &slot.end {
            Some(end) => Next::Ended(end.clone()),
            None => Next::Empty,
        }
    }
}

impl Drop for Camera {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        self.shared.changed.notify_all();
        // A live grab returns within a frame period; a wedged device could block for
        // OpenCV's 10 s select timeout or longer: give it 2 s, then leave the thread
        // behind rather than hang the caller.
        if self.done.recv_timeout(Duration::from_secs(2)).is_ok()
            && let Some(t) = self.thread.take()
        {
            let _ = t.join();
        }
    }
}

/// Creates and checks the `VideoCapture` (in the capture thread).
fn open_capture(
    config: &CameraConfig,
    what: &str,
) -> Result<(videoio::VideoCapture, Playback), CameraError> {
    let cv_err = |e: opencv::Error| CameraError::OpenCv {
        what: what.to_string(),
        message: e.message,
    };
    let failed = |backend, hint| CameraError::OpenFailed {
        what: what.to_string(),
        backend,
        hint,
    };
    let mut play = Playback::default();
    let cap = match &config.source {
        CameraSource::V4l2 { device, fps } => {
            // (No `has_backend` check: the binding's enum lacks CAP_V4L, and V4L2 is
            // always built on Linux.)
            let mut cap = videoio::VideoCapture::from_file(device.as_os_str(), videoio::CAP_V4L2)
                .map_err(cv_err)?;
            if !cap.is_opened().map_err(cv_err)? {
                return Err(failed(
                    "V4L2",
                    " (not a capture device, or busy in another program?)",
                ));
            }
            // Ask for the graph's size; check what the driver settled on.
            let _ = cap.set(videoio::CAP_PROP_FRAME_WIDTH, f64::from(config.width));
            let _ = cap.set(videoio::CAP_PROP_FRAME_HEIGHT, f64::from(config.height));
            if *fps > 0 {
                let _ = cap.set(videoio::CAP_PROP_FPS, f64::from(*fps));
            }
            let got_w = cap.get(videoio::CAP_PROP_FRAME_WIDTH).map_err(cv_err)? as u32;
            let got_h = cap.get(videoio::CAP_PROP_FRAME_HEIGHT).map_err(cv_err)? as u32;
            let fits = match config.fit {
                FrameFit::Exact => got_w == config.width && got_h == config.height,
                FrameFit::CenterCrop => got_w >= config.width && got_h >= config.height,
            };
            if !fits {
                return Err(CameraError::WrongSize {
                    what: what.to_string(),
                    got_w,
                    got_h,
                    want_w: config.width,
                    want_h: config.height,
                });
            }
            cap
        }
        CameraSource::Gstreamer { pipeline } => {
            let cap = videoio::VideoCapture::from_file(pipeline, videoio::CAP_GSTREAMER)
                .map_err(cv_err)?;
            if !cap.is_opened().map_err(cv_err)? {
                return Err(failed(
                    "GStreamer",
                    " (a missing element or plugin, a device that is not there, or caps \
                     that cannot be negotiated; run it with `gst-launch-1.0` and \
                     GST_DEBUG=3 to see why)",
                ));
            }
            cap
        }
        CameraSource::File { path, playback } => {
            let cap = videoio::VideoCapture::from_file(path.as_os_str(), videoio::CAP_ANY)
                .map_err(cv_err)?;
            if !cap.is_opened().map_err(cv_err)? {
                return Err(failed(
                    "FFMPEG/GStreamer",
                    " (not a video file, or a codec OpenCV cannot decode)",
                ));
            }
            play.is_file = true;
            match playback {
                FilePlayback::EveryFrame => play.every_frame = true,
                FilePlayback::RealTime => {
                    let fps = cap.get(videoio::CAP_PROP_FPS).map_err(cv_err)?;
                    // A file without a usable rate plays at the thesis's 30 fps.
                    let fps = if fps.is_finite() && fps > 0.0 {
                        fps
                    } else {
                        30.0
                    };
                    play.pace = Some(Duration::from_secs_f64(1.0 / fps));
                }
            }
            cap
        }
    };
    Ok((cap, play))
}

fn check_device(device: &Path) -> Result<(), CameraError> {
    match std::fs::OpenOptions::new().read(true).open(device) {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(CameraError::DeviceMissing {
            device: device.to_path_buf(),
        }),
        Err(e) => Err(CameraError::DeviceAccess {
            device: device.to_path_buf(),
            reason: e.to_string(),
        }),
    }
}

fn need_backend(
    what: &str,
    api: videoio::VideoCaptureAPIs,
    backend: &'static str,
) -> Result<(), CameraError> {
    match videoio::has_backend(api) {
        Ok(true) => Ok(()),
        _ => Err(CameraError::NoBackend {
            what: what.to_string(),
            backend,
        }),
    }
}

struct CaptureCtx {
    shared: Arc<Shared>,
    width: u32,
    height: u32,
    fit: FrameFit,
    /// The backend reports V4L2 buffer timestamps through CAP_PROP_POS_MSEC.
    device_stamps: bool,
    play: Playback,
}

/// How the capture loop runs for the source kind.
#[derive(Clone, Copy, Debug, Default)]
struct Playback {
    is_file: bool,
    /// Wait for the consumer before publishing the next frame.
    every_frame: bool,
    /// Sleep between frames (a file played in real time).
    pace: Option<Duration>,
}

/// Why a retrieved frame was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Reject {
    Size,
    Format,
}

/// Copies (or converts) `mat` into `out` at `width x height`: 8UC1 copied, 8UC3 taken as
/// BGR and converted (`gray` is the conversion's scratch Mat). Returns whether it
/// converted.
pub(crate) fn fill_gray(
    mat: &Mat,
    gray: &mut Mat,
    out: &mut GrayFrame,
    width: u32,
    height: u32,
    fit: FrameFit,
) -> Result<bool, Reject> {
    let (cols, rows) = (mat.cols(), mat.rows());
    let (w, h) = (width as i32, height as i32);
    let rect = match fit {
        _ if cols == w && rows == h => Rect::new(0, 0, w, h),
        FrameFit::CenterCrop if cols >= w && rows >= h => {
            Rect::new((cols - w) / 2, (rows - h) / 2, w, h)
        }
        _ => return Err(Reject::Size),
    };
    let (src, converted) = match mat.typ() {
        t if t == cvcore::CV_8UC1 => (mat, false),
        t if t == cvcore::CV_8UC3 => {
            imgproc::cvt_color_def(mat, gray, imgproc::COLOR_BGR2GRAY)
                .map_err(|_| Reject::Format)?;
            (&*gray, true)
        }
        _ => return Err(Reject::Format),
    };
    let (wu, hu) = (width as usize, height as usize);
    let x0 = rect.x as usize;
    for r in 0..hu {
        let row = src
            .at_row::<u8>(rect.y + r as i32)
            .map_err(|_| Reject::Format)?;
        out.pixels.0[r * wu..(r + 1) * wu].copy_from_slice(&row[x0..x0 + wu]);
    }
    out.width = width;
    out.height = height;
    out.capture_tick = 0;
    Ok(converted)
}

impl CaptureCtx {
    fn stopping(&self) -> bool {
        self.shared.stop.load(Ordering::SeqCst)
    }

    fn count(&self, f: impl FnOnce(&mut DriverStats)) {
        f(&mut self.shared.lock().counters);
    }

    fn run(&self, cap: &mut videoio::VideoCapture) {
        let mut back: Box<GrayFrame> = Box::default();
        let mut mat = Mat::default();
        let mut gray = Mat::default();
        let mut grabbed = 0u64;
        let mut next_due = Instant::now();
        let end = loop {
            if self.stopping() {
                break None;
            }
            if let Some(period) = self.play.pace {
                let now = Instant::now();
                if next_due > now {
                    std::thread::sleep(next_due - now);
                }
                next_due = next_due.max(now) + period;
            }
            match cap.grab() {
                Ok(true) => {}
                Ok(false) if self.play.is_file => {
                    break Some(StreamEnd::EndOfFile { frames: grabbed });
                }
                Ok(false) => break Some(StreamEnd::Stopped { frames: grabbed }),
                Err(e) => {
                    break Some(StreamEnd::Error {
                        frames: grabbed,
                        message: e.message,
                    });
                }
            }
            let grab_ns = monotonic_ns();
            grabbed += 1;
            // GStreamer's POS_MSEC is a position query that means nothing here (and logs
            // a warning): only V4L2 (buffer stamp) and files (position) are asked.
            let pos_ms = if self.device_stamps || self.play.is_file {
                cap.get(videoio::CAP_PROP_POS_MSEC).ok()
            } else {
                None
            };
            let (capture_ns, stamp) = self.stamp(pos_ms, grab_ns);
            match cap.retrieve(&mut mat, 0) {
                Ok(true) if !mat.empty() => {}
                _ => {
                    self.count(|c| c.bus_errors += 1);
                    continue;
                }
            }
            let converted = match fill_gray(
                &mat,
                &mut gray,
                &mut back,
                self.width,
                self.height,
                self.fit,
            ) {
                Ok(c) => c,
                Err(Reject::Size) => {
                    self.count(|c| c.bad_size += 1);
                    continue;
                }
                Err(Reject::Format) => {
                    self.count(|c| c.bad_format += 1);
                    continue;
                }
            };
            let info = FrameInfo {
                capture_ns,
                stamp,
                sequence: grabbed,
                media_ms: if self.play.is_file { pos_ms } else { None },
                converted,
            };
            if !self.publish(&mut back, info) {
                break None;
            }
        };
        let mut slot = self.shared.lock();
        slot.end = Some(end.unwrap_or(StreamEnd::Stopped { frames: grabbed }));
        self.shared.changed.notify_all();
    }

    /// CLOCK_MONOTONIC capture time of the frame just grabbed.
    fn stamp(&self, pos_ms: Option<f64>, grab_ns: u64) -> (u64, StampSource) {
        if !self.device_stamps {
            return (grab_ns, StampSource::Grab);
        }
        match pos_ms.and_then(|ms| plausible_device_stamp(ms, grab_ns)) {
            Some(ns) => (ns, StampSource::DeviceBuffer),
            None => {
                self.count(|c| c.stamp_fallbacks += 1);
                (grab_ns, StampSource::Grab)
            }
        }
    }

    /// Puts `back` in the slot (swapping buffers). False when asked to stop meanwhile.
    fn publish(&self, back: &mut Box<GrayFrame>, info: FrameInfo) -> bool {
        let mut slot = self.shared.lock();
        if self.play.every_frame {
            while slot.info.is_some() {
                if self.stopping() {
                    return false;
                }
                slot = self
                    .shared
                    .changed
                    .wait_timeout(slot, Duration::from_millis(100))
                    .unwrap_or_else(|p| p.into_inner())
                    .0;
            }
        }
        if slot.info.is_some() {
            slot.counters.dropped += 1;
        }
        std::mem::swap(&mut slot.frame, back);
        slot.info = Some(info);
        slot.counters.frames_ok += 1;
        if info.converted {
            slot.counters.converted += 1;
        }
        slot.counters.last_arrival_ns = info.capture_ns;
        self.shared.changed.notify_all();
        true
    }
}

/// A V4L2 buffer timestamp (ms, from `CAP_PROP_POS_MSEC`) as CLOCK_MONOTONIC ns, if it
/// can be one: positive, not after the grab returned (1 ms slack for rounding), and at
/// most 1 s before it. A driver stamping with the wall clock
/// (`V4L2_BUF_FLAG_TIMESTAMP_UNKNOWN`, old kernels) or not at all fails this.
pub fn plausible_device_stamp(pos_ms: f64, grab_ns: u64) -> Option<u64> {
    if !pos_ms.is_finite() || pos_ms <= 0.0 {
        return None;
    }
    let ns = (pos_ms * 1e6).round();
    if ns > u64::MAX as f64 {
        return None;
    }
    let ns = ns as u64;
    let ok = ns <= grab_ns + 1_000_000 && grab_ns.saturating_sub(ns) <= 1_000_000_000;
    ok.then_some(ns.min(grab_ns))
}

/// The appsink every pipeline builder ends with: keep one buffer and drop older ones in
/// GStreamer too (`drop=true max-buffers=1`), no clock sync (deliver as soon as decoded).
pub const APPSINK: &str = "appsink drop=true max-buffers=1 sync=false";

/// `videotestsrc` producing GRAY8 frames: the stand-in for a camera in tests and in
/// bring-up without one. `pattern` is a videotestsrc pattern name (`ball`, `smpte`,
/// `white`, `black`, `snow`...). `num_buffers` ends the stream after that many frames.
/// `live` makes it produce at `fps` in real time (a camera); otherwise as fast as the
/// consumer of the pipeline pulls.
pub fn videotestsrc_pipeline(
    pattern: &str,
    width: u32,
    height: u32,
    fps: u32,
    num_buffers: Option<u32>,
    live: bool,
) -> String {
    let n = num_buffers.map_or(String::new(), |n| format!(" num-buffers={n}"));
    // A non-live source runs ahead of the capture thread; `drop=true` would let the
    // appsink discard frames unseen. Blocking it instead delivers every frame to the
    // driver, whose own dropping is then exact.
    let sink = if live {
        APPSINK
    } else {
        "appsink drop=false max-buffers=1 sync=false"
    };
    format!(
        "videotestsrc is-live={live} pattern={pattern}{n} ! \
         video/x-raw,format=GRAY8,width={width},height={height},framerate={fps}/1 ! {sink}"
    )
}

/// A Raspberry Pi camera (CSI: OV5647 Camera Module 1, IMX219 v2, IMX708 v3, IMX477 HQ)
/// through libcamera's GStreamer element (package `gstreamer1.0-libcamera`). The ISP
/// scales to `width x height`; `videoconvert` gives GRAY8. Not run here (no Pi).
pub fn libcamera_pipeline(width: u32, height: u32, fps: u32) -> String {
    format!(
        "libcamerasrc ! video/x-raw,width={width},height={height},framerate={fps}/1 ! \
         videoconvert ! video/x-raw,format=GRAY8 ! {APPSINK}"
    )
}

/// A CSI camera on an NVIDIA Jetson through Argus. `nvvidconv` converts (and scales) from
/// NVMM memory to GRAY8 in system memory. `sensor_*` is the sensor mode to request. Not
/// run here (no Jetson).
pub fn nvargus_pipeline(
    sensor_id: u32,
    sensor_width: u32,
    sensor_height: u32,
    fps: u32,
    width: u32,
    height: u32,
) -> String {
    format!(
        "nvarguscamerasrc sensor-id={sensor_id} ! \
         video/x-raw(memory:NVMM),width={sensor_width},height={sensor_height},framerate={fps}/1 ! \
         nvvidconv ! video/x-raw,format=GRAY8,width={width},height={height} ! {APPSINK}"
    )
}

/// A V4L2 camera through GStreamer (instead of OpenCV's own V4L2 backend): useful when
/// the camera only offers MJPG or a size that needs scaling. Loses the V4L2 buffer
/// timestamp (frames are stamped on grab).
pub fn v4l2src_pipeline(device: &Path, width: u32, height: u32, fps: u32) -> String {
    format!(
        "v4l2src device={} ! video/x-raw,framerate={fps}/1 ! videoconvert ! videoscale ! \
         video/x-raw,format=GRAY8,width={width},height={height} ! {APPSINK}",
        device.display()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_stamp_accepted_only_when_monotonic_and_recent() {
        let grab = 5_000_000_000_000u64; // 5000 s of uptime
        // 12 ms before the grab, as a UVC camera's buffer would be.
        assert_eq!(
            plausible_device_stamp(4_999_988.0, grab),
            Some(grab - 12_000_000)
        );
        // Microsecond resolution survives the f64 round trip at this uptime.
        assert_eq!(
            plausible_device_stamp(4_999_988.123, grab),
            Some(grab - 11_877_000)
        );
        // A wall-clock (1.7e12 ms since 1970) stamp, a zero, a stale and a future one.
        assert_eq!(plausible_device_stamp(1.7e12, grab), None);
        assert_eq!(plausible_device_stamp(0.0, grab), None);
        assert_eq!(plausible_device_stamp(4_998_000.0, grab), None);
        assert_eq!(plausible_device_stamp(5_000_002.0, grab), None);
        assert_eq!(plausible_device_stamp(f64::NAN, grab), None);
        // Within the 1 ms rounding slack after the grab: clamped to the grab.
        assert_eq!(plausible_device_stamp(5_000_000.5, grab), Some(grab));
    }

    fn mat_filled(rows: i32, cols: i32, typ: i32, v: cvcore::Scalar) -> Mat {
        Mat::new_rows_cols_with_default(rows, cols, typ, v).unwrap()
    }

    #[test]
    fn fill_gray_copies_gray_converts_bgr_rejects_others() {
        let mut gray = Mat::default();
        let mut out = Box::<GrayFrame>::default();
        let g = mat_filled(4, 6, cvcore::CV_8UC1, cvcore::Scalar::all(77.0));
        assert_eq!(
            fill_gray(&g, &mut gray, &mut out, 6, 4, FrameFit::Exact),
            Ok(false)
        );
        assert_eq!((out.width, out.height), (6, 4));
        assert!(out.pixels.0[..24].iter().all(|&p| p == 77));
        // BGR (b, g, r) = (10, 200, 40): Y = 0.114 b + 0.587 g + 0.299 r = 130.50 → 130 or 131.
        let bgr = mat_filled(
            4,
            6,
            cvcore::CV_8UC3,
            cvcore::Scalar::new(10.0, 200.0, 40.0, 0.0),
        );
        assert_eq!(
            fill_gray(&bgr, &mut gray, &mut out, 6, 4, FrameFit::Exact),
            Ok(true)
        );
        let y = 0.114 * 10.0 + 0.587 * 200.0 + 0.299 * 40.0;
        assert!(
            out.pixels.0[..24]
                .iter()
                .all(|&p| (f64::from(p) - y).abs() <= 1.0)
        );
        let f32m = mat_filled(4, 6, cvcore::CV_32FC1, cvcore::Scalar::all(1.0));
        assert_eq!(
            fill_gray(&f32m, &mut gray, &mut out, 6, 4, FrameFit::Exact),
            Err(Reject::Format)
        );
        let small = mat_filled(3, 6, cvcore::CV_8UC1, cvcore::Scalar::all(1.0));
        assert_eq!(
            fill_gray(&small, &mut gray, &mut out, 6, 4, FrameFit::CenterCrop),
            Err(Reject::Size)
        );
    }

    #[test]
    fn center_crop_takes_the_middle() {
        // 8 rows x 10 cols, pixel = 10*row + col; the centre 4x6 starts at (row 2, col 2).
        let mut m = mat_filled(8, 10, cvcore::CV_8UC1, cvcore::Scalar::all(0.0));
        for r in 0..8 {
            for c in 0..10 {
                *m.at_2d_mut::<u8>(r, c).unwrap() = (10 * r + c) as u8;
            }
        }
        let mut gray = Mat::default();
        let mut out = Box::<GrayFrame>::default();
        assert_eq!(
            fill_gray(&m, &mut gray, &mut out, 6, 4, FrameFit::Exact),
            Err(Reject::Size)
        );
        assert_eq!(
            fill_gray(&m, &mut gray, &mut out, 6, 4, FrameFit::CenterCrop),
            Ok(false)
        );
        for r in 0..4 {
            for c in 0..6 {
                assert_eq!(out.pixels.0[r * 6 + c] as usize, 10 * (r + 2) + (c + 2));
            }
        }
    }
}
