//! `camera`: a [`Camera`] (OpenCV `VideoCapture`: V4L2, GStreamer, video files) as a
//! driver node publishing [`GrayFrame`]s.
//!
//! The camera's capture thread keeps only the newest frame; this node's thread takes it
//! at most once per period of the node (its `rate`, normally the camera's frame rate),
//! so a frame arriving early waits for the window instead of being lost, and frames
//! the node did not take in time are overwritten (not queued) and counted in
//! `dropped`: a busy detector always gets the freshest frame. Each published frame
//! carries its capture time as a tick (`GrayFrame.capture_tick`: the V4L2 buffer
//! timestamp where the device has one, else the time the grab returned), so the
//! vision latency (detections' publication − capture) is known downstream.

use super::seconds;
use crate::camera::{
    Camera, CameraConfig, CameraError, CameraSource, FilePlayback, FrameFit, Next, StreamEnd,
};
use crate::stats::DriverStats;
use dart_framework::block::Counter;
use dart_framework::driver::{
    DeviceError, Driver, DriverContext, DriverIo, DriverOut, Probe, ProbeStatus,
};
use dart_framework::msg::{GrayFrame, Health};
use dart_framework::param::ParamError;
use dart_framework::{DriverSpec, Out, ParamKind, ParamSpec, Params, RateSpec};
use std::path::PathBuf;
use std::time::{Duration, Instant};

const FRAME: Out<GrayFrame> = Out::new(
    0,
    "frame",
    "grey frame; capture_tick = the capture time as a tick",
);
const DROPPED: Counter = Counter::new(
    0,
    "dropped",
    "good frames overwritten before the node took them (not queued)",
);
const BAD_SIZE: Counter = Counter::new(1, "bad_size", "frames of the wrong size, not published");
const BAD_FORMAT: Counter = Counter::new(
    2,
    "bad_format",
    "frames neither 8-bit grey nor 8-bit BGR, not published",
);
const READ_ERRORS: Counter = Counter::new(
    3,
    "read_errors",
    "frames grabbed but not retrieved (OpenCV error)",
);
const STAMP_FALLBACKS: Counter = Counter::new(
    4,
    "stamp_fallbacks",
    "V4L2 frames without a plausible buffer timestamp, stamped on grab instead",
);
const CONVERTED: Counter = Counter::new(
    5,
    "converted",
    "frames converted from BGR to grey (published)",
);
const ENDED: Counter = Counter::new(
    6,
    "ended",
    "1 once the source stopped (end of file, end of stream, device gone)",
);
const HEALTH: Out<Health> = Out::health(
    1,
    &[
        DROPPED.spec(),
        BAD_SIZE.spec(),
        BAD_FORMAT.spec(),
        READ_ERRORS.spec(),
        STAMP_FALLBACKS.spec(),
        CONVERTED.spec(),
        ENDED.spec(),
    ],
);

pub const SPEC: DriverSpec = DriverSpec {
    kind: "camera",
    doc: "Camera through OpenCV's VideoCapture: a V4L2 device, a GStreamer pipeline ending in \
          an appsink (libcamerasrc on a Raspberry Pi, nvarguscamerasrc on a Jetson, \
          videotestsrc without a camera) or a video file; 8-bit grey frames at most one per \
          period, the newest one (older ones dropped and counted), capture time as \
          `capture_tick`.",
    inputs: &[],
    outputs: &[FRAME.spec(), HEALTH.spec()],
    params: &[
        ParamSpec::new(
            "source",
            ParamKind::Str {
                choices: &["v4l2", "gstreamer", "file"],
            },
            "1",
        )
        .doc("where frames come from: `device`, `pipeline` or `file`"),
        ParamSpec::new("device", ParamKind::Str { choices: &[] }, "1")
            .default("\"/dev/video0\"")
            .doc("v4l2: the capture device (a USB/UVC camera; a Pi CSI camera needs gstreamer)"),
        ParamSpec::new("pipeline", ParamKind::Str { choices: &[] }, "1")
            .default("\"\"")
            .doc("gstreamer: a pipeline ending in `appsink` (docs/drivers.md has one per board)"),
        ParamSpec::new("file", ParamKind::Str { choices: &[] }, "1")
            .default("\"\"")
            .doc("file: a video file (any container OpenCV's FFMPEG or GStreamer backend reads)"),
        ParamSpec::new("fps", ParamKind::Int { min: 0, max: 1000 }, "Hz")
            .default("0")
            .doc("v4l2: frame rate asked of the device (0: its default)"),
        ParamSpec::new("width", ParamKind::Int { min: 1, max: 660 }, "px").default("660"),
        ParamSpec::new("height", ParamKind::Int { min: 1, max: 660 }, "px").default("660"),
        ParamSpec::new(
            "fit",
            ParamKind::Str {
                choices: &["exact", "center_crop"],
            },
            "1",
        )
        .default("\"exact\"")
        .doc("a frame of another size: dropped (exact), or its centre cut out of a larger one"),
        ParamSpec::new(
            "playback",
            ParamKind::Str {
                choices: &["realtime", "every_frame"],
            },
            "1",
        )
        .default("\"realtime\"")
        .doc("file: paced at its frame rate like a camera, or every frame once (as fast as taken)"),
        ParamSpec::new(
            "open_timeout",
            ParamKind::Float {
                min: 0.1,
                max: 120.0,
            },
            "s",
        )
        .default("10.0")
        .doc("longest wait for the source to start"),
    ],
    rates: RateSpec::Range { min: 1, max: 240 },
    default_rate: 30,
    streams: &[],
    check: |p, _| camera_config(p).map(drop),
    open,
    probe,
};

/// The device layer's configuration of a node's parameters (nothing opened).
pub fn camera_config(p: &Params) -> Result<CameraConfig, ParamError> {
    let nonempty = |name: &str| -> Result<String, ParamError> {
        let v = p.string(name)?;
        if v.trim().is_empty() {
            return Err(ParamError::new(
                name,
                format!(
                    "required with source: \"{}\"",
                    p.string("source").unwrap_or_default()
                ),
            ));
        }
        Ok(v)
    };
    let source = match p.string("source")?.as_str() {
        "v4l2" => CameraSource::V4l2 {
            device: PathBuf::from(nonempty("device")?),
            fps: p.u32("fps")?,
        },
        "gstreamer" => {
            let pipeline = nonempty("pipeline")?;
            if !pipeline.contains("appsink") {
                return Err(ParamError::new(
                    "pipeline",
                    "must end in an `appsink` (e.g. `... ! appsink drop=true max-buffers=1 sync=false`)",
                ));
            }
            CameraSource::Gstreamer { pipeline }
        }
        _ => CameraSource::File {
            path: PathBuf::from(nonempty("file")?),
            playback: if p.string("playback")? == "every_frame" {
                FilePlayback::EveryFrame
            } else {
                FilePlayback::RealTime
            },
        },
    };
    Ok(CameraConfig {
        source,
        width: p.u32("width")?,
        height: p.u32("height")?,
        fit: if p.string("fit")? == "center_crop" {
            FrameFit::CenterCrop
        } else {
            FrameFit::Exact
        },
        open_timeout: seconds(p, "open_timeout")?,
    })
}

fn camera_error(cfg: &CameraConfig, e: CameraError) -> DeviceError {
    // the error names the source itself (`camera DEVICE: ...`): split it there
    let what = crate::camera::describe(&cfg.source);
    let text = e.to_string();
    let message = text
        .strip_prefix(&format!("camera {what}: "))
        .or_else(|| text.split_once(": ").map(|(_, m)| m))
        .unwrap_or(&text);
    DeviceError::new(what, message)
}

fn open(p: &Params, _: &DriverContext) -> Result<Box<dyn Driver>, DeviceError> {
    let cfg = camera_config(p).map_err(|e| DeviceError::new("camera", e.to_string()))?;
    let camera = Camera::open(&cfg).map_err(|e| camera_error(&cfg, e))?;
    Ok(Box::new(CameraNode { camera }))
}

/// An open camera as a driver node.
pub struct CameraNode {
    camera: Camera,
}

impl CameraNode {
    pub fn new(camera: Camera) -> Self {
        Self { camera }
    }
}

impl Driver for CameraNode {
    fn run(self: Box<Self>, io: DriverIo) {
        let DriverIo { mut out, .. } = io;
        let mut buf: Box<GrayFrame> = Box::default();
        let mut ended = false;
        // frames before tick 0 would be refused: take none until then (a file played
        // every frame waits; a live camera keeps overwriting its newest frame)
        while out.running() && !out.accepting() {
            std::thread::sleep(Duration::from_millis(1));
        }
        while out.running() {
            if ended {
                std::thread::sleep(Duration::from_millis(50));
                continue;
            }
            if !out.sleep_for_window(FRAME) {
                break;
            }
            match self.camera.wait_take(&mut buf, Duration::from_millis(50)) {
                Next::Frame(info) if out.accepting() => {
                    let capture_tick = out.tick_of_ns(info.capture_ns);
                    let src = &*buf;
                    out.publish_with(FRAME, |f: &mut GrayFrame| {
                        f.width = src.width;
                        f.height = src.height;
                        f.pixels.0.copy_from_slice(&src.pixels.0);
                        f.capture_tick = capture_tick;
                    });
                }
                Next::Frame(_) | Next::Empty => {}
                Next::Ended(StreamEnd::EndOfFile { .. } | StreamEnd::Stopped { .. })
                | Next::Ended(StreamEnd::Error { .. }) => ended = true,
            }
            count(&mut out, &self.camera.counters(), ended);
        }
    }
}

fn count(out: &mut DriverOut, c: &DriverStats, ended: bool) {
    out.count_to(DROPPED.index(), c.dropped);
    out.count_to(BAD_SIZE.index(), c.bad_size);
    out.count_to(BAD_FORMAT.index(), c.bad_format);
    out.count_to(READ_ERRORS.index(), c.bus_errors);
    out.count_to(STAMP_FALLBACKS.index(), c.stamp_fallbacks);
    out.count_to(CONVERTED.index(), c.converted);
    out.count_to(ENDED.index(), u64::from(ended));
    out.flush_health();
}

/// `dart devices`: open the source and wait for its first frame.
fn probe(p: &Params, _: &DriverContext, wait: Duration) -> Vec<Probe> {
    let mut cfg = match camera_config(p) {
        Ok(c) => c,
        Err(e) => return vec![Probe::new("camera", ProbeStatus::Failed, e.to_string())],
    };
    cfg.open_timeout = cfg.open_timeout.min(wait.max(Duration::from_millis(100)));
    let name = crate::camera::describe(&cfg.source);
    let t0 = Instant::now();
    let camera = match Camera::open(&cfg) {
        Ok(c) => c,
        Err(e) => {
            let status = match e {
                CameraError::DeviceMissing { .. } | CameraError::FileMissing { .. } => {
                    ProbeStatus::Missing
                }
                CameraError::DeviceAccess { .. } => ProbeStatus::Denied,
                CameraError::WrongSize { .. } | CameraError::NotAFile { .. } => ProbeStatus::Wrong,
                _ => ProbeStatus::Failed,
            };
            return vec![Probe::new(name, status, camera_error(&cfg, e).message)];
        }
    };
    let mut buf: Box<GrayFrame> = Box::default();
    let left = wait
        .saturating_sub(t0.elapsed())
        .max(Duration::from_millis(100));
    let r = match camera.wait_take(&mut buf, left) {
        Next::Frame(info) => Probe::new(
            name,
            ProbeStatus::Ok,
            format!(
                "first frame {}x{} after {:.0} ms via {}{}",
                buf.width,
                buf.height,
                t0.elapsed().as_secs_f64() * 1e3,
                camera.backend(),
                if info.converted { " (BGR -> grey)" } else { "" }
            ),
        ),
        Next::Empty => {
            let c = camera.counters();
            if c.bad_size + c.bad_format > 0 {
                Probe::new(
                    name,
                    ProbeStatus::Wrong,
                    format!(
                        "frames arrive but none fits: {} of the wrong size, {} of the wrong format",
                        c.bad_size, c.bad_format
                    ),
                )
            } else {
                Probe::new(
                    name,
                    ProbeStatus::Silent,
                    format!(
                        "opened via {}, no frame within {:.1} s",
                        camera.backend(),
                        wait.as_secs_f64()
                    ),
                )
            }
        }
        Next::Ended(e) => Probe::new(
            name,
            ProbeStatus::Failed,
            format!("the source ended: {e:?}"),
        ),
    };
    vec![r]
}
