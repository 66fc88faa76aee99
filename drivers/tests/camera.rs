//! The camera driver against real stand-ins: GStreamer `videotestsrc` pipelines (needs the
//! Debian package gstreamer1.0-plugins-base) and video files written here with OpenCV's
//! `VideoWriter` (MJPG in AVI, through FFMPEG).

use dart_drivers::camera::{
    Camera, CameraConfig, CameraError, CameraSource, FilePlayback, FrameFit, Next, StampSource,
    StreamEnd, videotestsrc_pipeline,
};
use dart_drivers::clock::monotonic_ns;
use dart_framework::msg::GrayFrame;
use opencv::core::{Mat, Rect, Scalar, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(10);

fn gst(pipeline: String) -> CameraConfig {
    CameraConfig::new(CameraSource::Gstreamer { pipeline })
}

/// Takes frames until the source ends; returns (sequence numbers, end).
fn drain(cam: &Camera, out: &mut Box<GrayFrame>, pause: Duration) -> (Vec<u64>, StreamEnd) {
    let mut seqs = Vec::new();
    loop {
        match cam.wait_take(out, WAIT) {
            Next::Frame(info) => {
                seqs.push(info.sequence);
                if !pause.is_zero() {
                    std::thread::sleep(pause);
                }
            }
            Next::Ended(end) => return (seqs, end),
            Next::Empty => panic!("no frame and no end within {WAIT:?} from {}", cam.name()),
        }
    }
}

fn mean(f: &GrayFrame) -> f64 {
    let n = (f.width * f.height) as usize;
    f.pixels.0[..n].iter().map(|&p| f64::from(p)).sum::<f64>() / n as f64
}

#[test]
fn live_videotestsrc_delivers_gray8_660_at_30_fps_stamped_on_grab() {
    let t_open = monotonic_ns();
    let cam = Camera::open(&gst(videotestsrc_pipeline(
        "ball", 660, 660, 30, None, true,
    )))
    .expect("videotestsrc pipeline (is gstreamer1.0-plugins-base installed?)");
    assert_eq!(cam.backend(), "GSTREAMER");
    let mut out = Box::<GrayFrame>::default();
    let mut frames: Vec<(u64, u64, f64)> = Vec::new();
    let mut first_pixels = Vec::new();
    while frames.len() < 20 {
        match cam.wait_take(&mut out, WAIT) {
            Next::Frame(info) => {
                assert_eq!((out.width, out.height), (660, 660));
                assert_eq!(info.stamp, StampSource::Grab);
                assert!(!info.converted);
                assert!(info.media_ms.is_none());
                if frames.is_empty() {
                    first_pixels = out.pixels.0.to_vec();
                }
                frames.push((info.sequence, info.capture_ns, mean(&out)));
            }
            other => panic!("{other:?}"),
        }
    }
    let now = monotonic_ns();
    // Stamps are CLOCK_MONOTONIC between the open and now, increasing with the sequence.
    for w in frames.windows(2) {
        assert!(w[1].0 > w[0].0 && w[1].1 > w[0].1, "{w:?}");
    }
    assert!(frames[0].1 > t_open && frames[19].1 <= now);
    // 30 fps: the mean stamp interval per source frame is 33.3 ms (wide bounds: a loaded
    // machine delays single grabs, not the source's clock).
    let (s0, t0, _) = frames[0];
    let (s1, t1, _) = frames[19];
    let per_frame_ms = (t1 - t0) as f64 / 1e6 / (s1 - s0) as f64;
    assert!((25.0..45.0).contains(&per_frame_ms), "{per_frame_ms} ms");
    // The ball pattern: a white ball moving on black; the frame is mostly black and moves.
    for &(_, _, m) in &frames {
        assert!(m > 1.0 && m < 60.0, "mean {m}");
    }
    assert_ne!(first_pixels, out.pixels.0.to_vec(), "the ball did not move");
    let c = cam.counters();
    assert_eq!((c.bad_size, c.bad_format, c.bus_errors), (0, 0, 0));
    assert!(c.frames_ok >= 20);
    assert!(c.last_arrival_ns >= frames[19].1);
}

#[test]
fn a_slow_consumer_gets_the_newest_frame_and_the_rest_are_dropped_and_counted() {
    // A non-live source runs as fast as the capture thread pulls: far faster than a
    // consumer that works 5 ms per frame. 200 frames, then end of stream.
    let n = 200u64;
    let cam = Camera::open(&gst(videotestsrc_pipeline(
        "ball",
        660,
        660,
        30,
        Some(n as u32),
        false,
    )))
    .unwrap();
    let mut out = Box::<GrayFrame>::default();
    let (seqs, end) = drain(&cam, &mut out, Duration::from_millis(5));
    assert_eq!(end, StreamEnd::Stopped { frames: n });
    let c = cam.counters();
    // Every grabbed frame was good; each was either taken or dropped, none queued.
    assert_eq!(c.frames_ok, n);
    assert_eq!(seqs.len() as u64 + c.dropped, n);
    assert!(c.dropped > 0, "the consumer was never too slow?");
    // The gaps in the delivered sequence numbers are exactly the dropped frames.
    let gaps: u64 = std::iter::once(0)
        .chain(seqs.iter().copied())
        .collect::<Vec<_>>()
        .windows(2)
        .map(|w| w[1] - w[0] - 1)
        .sum();
    assert_eq!(gaps, c.dropped);
    // Nothing older than the newest frame waited: the last frame delivered is the last
    // one produced.
    assert_eq!(seqs.last(), Some(&n));
}

#[test]
fn wrong_size_frames_are_counted_and_dropped() {
    let cam = Camera::open(&gst(videotestsrc_pipeline(
        "white",
        320,
        240,
        30,
        Some(5),
        false,
    )))
    .unwrap();
    let mut out = Box::<GrayFrame>::default();
    let (seqs, end) = drain(&cam, &mut out, Duration::ZERO);
    assert!(seqs.is_empty());
    assert_eq!(end, StreamEnd::Stopped { frames: 5 });
    let c = cam.counters();
    assert_eq!((c.frames_ok, c.bad_size, c.last_arrival_ns), (0, 5, 0));
}

#[test]
fn bgr_frames_are_converted_to_gray_and_counted() {
    // White BGR is (255, 255, 255): grey 255. The SMPTE bars give a second check: grey
    // bars of a known mean would depend on videotestsrc's colour tables, so only white.
    let pipeline = "videotestsrc is-live=false pattern=white num-buffers=3 ! \
                    video/x-raw,format=BGR,width=660,height=660,framerate=30/1 ! \
                    appsink drop=false max-buffers=1 sync=false";
    let cam = Camera::open(&gst(pipeline.to_string())).unwrap();
    let mut out = Box::<GrayFrame>::default();
    let mut taken = 0;
    loop {
        match cam.wait_take(&mut out, WAIT) {
            Next::Frame(info) => {
                assert!(info.converted);
                assert!(out.pixels.0.iter().all(|&p| p == 255));
                taken += 1;
            }
            Next::Ended(_) => break,
            Next::Empty => panic!("stalled"),
        }
    }
    let c = cam.counters();
    assert!(taken >= 1);
    assert_eq!((c.frames_ok, c.converted, c.bad_format), (3, 3, 0));
}

#[test]
fn sixteen_bit_frames_are_a_bad_format() {
    let pipeline = "videotestsrc is-live=false pattern=white num-buffers=4 ! \
                    video/x-raw,format=GRAY16_LE,width=660,height=660,framerate=30/1 ! \
                    appsink drop=false max-buffers=1 sync=false";
    let cam = Camera::open(&gst(pipeline.to_string())).unwrap();
    let mut out = Box::<GrayFrame>::default();
    let (seqs, _) = drain(&cam, &mut out, Duration::ZERO);
    assert!(seqs.is_empty());
    let c = cam.counters();
    assert_eq!((c.frames_ok, c.bad_format), (0, 4));
}

#[test]
fn a_bad_pipeline_is_a_clear_error_naming_it() {
    let pipeline = "videotestsrc ! no_such_element_dart ! appsink";
    let err = Camera::open(&gst(pipeline.to_string()))
        .err()
        .expect("opened?");
    assert!(matches!(
        err,
        CameraError::OpenFailed {
            backend: "GStreamer",
            ..
        }
    ));
    let msg = err.to_string();
    assert!(msg.contains(pipeline), "{msg}");
    // A pipeline that parses but cannot start: its file source has no file.
    let pipeline = "filesrc location=/nonexistent/cam.raw ! videoparse ! appsink";
    let err = Camera::open(&gst(pipeline.to_string()))
        .err()
        .expect("opened?");
    assert!(matches!(err, CameraError::OpenFailed { .. }), "{err}");
    assert!(err.to_string().contains("/nonexistent/cam.raw"), "{err}");
}

#[test]
fn a_pipeline_that_never_starts_times_out_instead_of_hanging() {
    // No source element: OpenCV waits for a preroll that never comes.
    let mut cfg = gst("videoconvert ! appsink".to_string());
    cfg.open_timeout = Duration::from_millis(1500);
    let t0 = Instant::now();
    let err = Camera::open(&cfg).err().expect("opened?");
    assert!(t0.elapsed() < Duration::from_secs(5));
    assert!(matches!(err, CameraError::OpenTimeout { .. }), "{err}");
    assert!(err.to_string().contains("videoconvert ! appsink"), "{err}");
}

#[test]
fn a_missing_device_or_file_is_a_clear_error_naming_it() {
    let err = Camera::open(&CameraConfig::new(CameraSource::V4l2 {
        device: "/dev/video97".into(),
        fps: 30,
    }))
    .err()
    .unwrap();
    assert!(matches!(err, CameraError::DeviceMissing { .. }));
    assert!(err.to_string().contains("/dev/video97"), "{err}");

    let err = Camera::open(&CameraConfig::new(CameraSource::File {
        path: "/nonexistent/flight.avi".into(),
        playback: FilePlayback::EveryFrame,
    }))
    .err()
    .unwrap();
    assert!(matches!(err, CameraError::FileMissing { .. }));
    assert!(err.to_string().contains("/nonexistent/flight.avi"), "{err}");

    // A file that is not a video.
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("notes.avi");
    std::fs::write(&text, "not a video\n").unwrap();
    let err = Camera::open(&CameraConfig::new(CameraSource::File {
        path: text.clone(),
        playback: FilePlayback::EveryFrame,
    }))
    .err()
    .unwrap();
    assert!(matches!(err, CameraError::OpenFailed { .. }), "{err}");
    assert!(err.to_string().contains(&*text.to_string_lossy()), "{err}");

    // A size the GrayFrame cannot hold.
    let mut cfg = gst(videotestsrc_pipeline("ball", 800, 800, 30, None, false));
    cfg.width = 800;
    cfg.height = 800;
    assert!(matches!(
        Camera::open(&cfg).err().unwrap(),
        CameraError::BadSize { width: 800, .. }
    ));
}

/// Frame k of the test recording: background 40 + 6k, a 60x60 white square whose left
/// edge is at x = 100 + 10k, top at y = 200.
fn recorded_frame(k: i32, width: i32, height: i32) -> Mat {
    let bg = f64::from(40 + 6 * k);
    let mut m =
        Mat::new_rows_cols_with_default(height, width, opencv::core::CV_8UC1, Scalar::all(bg))
            .unwrap();
    imgproc::rectangle(
        &mut m,
        Rect::new(100 + 10 * k, 200, 60, 60),
        Scalar::all(255.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    m
}

fn write_recording(path: &Path, frames: i32, width: i32, height: i32) {
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut w = videoio::VideoWriter::new(
        path.as_os_str(),
        fourcc,
        30.0,
        Size::new(width, height),
        false,
    )
    .unwrap();
    assert!(w.is_opened().unwrap(), "VideoWriter MJPG/AVI");
    for k in 0..frames {
        w.write(&recorded_frame(k, width, height)).unwrap();
    }
    w.release().unwrap();
}

fn px(f: &GrayFrame, x: usize, y: usize) -> i32 {
    i32::from(f.pixels.0[y * f.width as usize + x])
}

fn file(path: PathBuf, playback: FilePlayback) -> CameraConfig {
    CameraConfig::new(CameraSource::File { path, playback })
}

#[test]
fn a_recorded_video_reads_back_every_frame_with_its_content_then_ends() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flight.avi");
    write_recording(&path, 30, 660, 660);
    let cam = Camera::open(&file(path.clone(), FilePlayback::EveryFrame)).unwrap();
    let mut out = Box::<GrayFrame>::default();
    let mut k = 0i32;
    let end = loop {
        match cam.wait_take(&mut out, WAIT) {
            Next::Frame(info) => {
                assert_eq!(info.sequence, k as u64 + 1);
                // FFMPEG re-reads the grey MJPG as BGR: converted back to grey.
                assert!(info.converted);
                let bg = 40 + 6 * k;
                // JPEG keeps flat areas within a few levels; corners, square centre, and
                // just outside the square's left and right edges.
                for (x, y) in [(5, 5), (650, 650), (5, 650), (650, 5)] {
                    assert!((px(&out, x, y) - bg).abs() <= 3, "frame {k} ({x},{y})");
                }
                let left = 100 + 10 * k as usize;
                assert!(px(&out, left + 30, 230) >= 250, "frame {k}: square centre");
                assert!(
                    (px(&out, left - 8, 230) - bg).abs() <= 6,
                    "frame {k}: left of it"
                );
                assert!(
                    (px(&out, left + 68, 230) - bg).abs() <= 6,
                    "frame {k}: right of it"
                );
                assert!(
                    (px(&out, left + 30, 180) - bg).abs() <= 6,
                    "frame {k}: above it"
                );
                let ms = info.media_ms.expect("file position");
                assert!(
                    (ms - f64::from(k) * 1000.0 / 30.0).abs() < 1.0,
                    "frame {k}: {ms} ms"
                );
                k += 1;
            }
            Next::Ended(end) => break end,
            Next::Empty => panic!("stalled at frame {k}"),
        }
    };
    assert_eq!(k, 30);
    assert_eq!(end, StreamEnd::EndOfFile { frames: 30 });
    let c = cam.counters();
    assert_eq!(
        (c.frames_ok, c.dropped, c.converted, c.bad_size),
        (30, 0, 30, 0)
    );
    // Ended stays ended.
    assert_eq!(cam.take(&mut out), Next::Ended(end));
}

#[test]
fn a_larger_recording_is_center_cropped_when_asked() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wide.avi");
    // 700x680: the centre 660x660 starts at (20, 10).
    write_recording(&path, 3, 700, 680);
    let exact = Camera::open(&file(path.clone(), FilePlayback::EveryFrame)).unwrap();
    let mut out = Box::<GrayFrame>::default();
    let (seqs, _) = drain(&exact, &mut out, Duration::ZERO);
    assert!(seqs.is_empty());
    assert_eq!(exact.counters().bad_size, 3);

    let mut cfg = file(path, FilePlayback::EveryFrame);
    cfg.fit = FrameFit::CenterCrop;
    let cam = Camera::open(&cfg).unwrap();
    let mut k = 0;
    while let Next::Frame(_) = cam.wait_take(&mut out, WAIT) {
        // The square's left edge moves from 100 + 10k to 80 + 10k, its top from 200 to 190.
        let left = 80 + 10 * k;
        assert!(
            px(&out, left + 2, 192) >= 250,
            "frame {k}: inside near the corner"
        );
        assert!(
            px(&out, left - 6, 192) < 150,
            "frame {k}: left of the corner"
        );
        assert!(px(&out, left + 2, 184) < 150, "frame {k}: above the corner");
        k += 1;
    }
    assert_eq!(k, 3);
}

#[test]
fn real_time_file_playback_is_paced_at_the_file_rate() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("paced.avi");
    write_recording(&path, 10, 660, 660);
    let t0 = Instant::now();
    let cam = Camera::open(&file(path, FilePlayback::RealTime)).unwrap();
    let mut out = Box::<GrayFrame>::default();
    let (seqs, end) = drain(&cam, &mut out, Duration::ZERO);
    // 10 frames at 30 fps take at least 9 frame periods (300 ms): a lower bound only.
    assert!(
        t0.elapsed() >= Duration::from_millis(290),
        "{:?}",
        t0.elapsed()
    );
    assert_eq!(end, StreamEnd::EndOfFile { frames: 10 });
    assert_eq!(seqs.len() as u64 + cam.counters().dropped, 10);
}
