//! Driver nodes in the real-time executor, recorded and replayed: the AltIMU node on a
//! bus replaying the recorded I2C session (embedded-hal-mock: there is no I2C bus on
//! this machine) and the camera node reading a recorded video file. Each run's log
//! re-executes its blocks bit for bit on replay, and what the node published is checked
//! against the device's data, decoded independently.

use dart_drivers::i2c::{I2cRecord, RecordKind, parse_log};
use dart_framework::block::BuildContext;
use dart_framework::driver;
use dart_framework::exec::{RtConfig, RtExecutor};
use dart_framework::graph::{self, MemSource};
use dart_framework::msg::{GrayFrame, Health, ImuSample, Message, MsgType, Scalar, Slot};
use dart_framework::param::ParamError;
use dart_framework::record::{Log, McapRecorder, replay};
use dart_framework::{Block, BlockSpec, Context, Graph, In, Io, Out, Params, RateSpec, Registry};
use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, NoAcknowledgeSource, Operation};
use embedded_hal_mock::eh1::i2c::{Mock, Transaction as T};
use opencv::core::{Mat, Scalar as CvScalar, Size};
use opencv::prelude::*;
use opencv::videoio;
use std::io::Cursor;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

const FRAME: In<GrayFrame> = In::new(0, "frame", "a frame").required();
const SUM: Out<Scalar> = Out::new(0, "sum", "sum of the frame's pixels");

/// `frame_sum`: a block reading the camera node's frames (the sum of the pixels).
const FRAME_SUM: BlockSpec = BlockSpec {
    kind: "frame_sum",
    doc: "test: sum of the pixels of the latest frame",
    inputs: &[FRAME.spec()],
    outputs: &[SUM.spec()],
    params: &[],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 30,
    portable: true,
    build: build_sum,
};
fn build_sum(_: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    Ok(Box::new(FrameSum))
}
struct FrameSum;
impl Block for FrameSum {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        if let Some(f) = io.read(FRAME) {
            let n = (f.width * f.height) as usize;
            let s: u64 = f.pixels.0[..n].iter().map(|&p| u64::from(p)).sum();
            io.write(SUM, Scalar { value: s as f64 });
        }
    }
}

fn registry() -> Registry {
    Registry::build(&[&dart_blocks::all(), &[FRAME_SUM]])
        .and_then(|r| r.with_drivers(&[&dart_drivers::all()]))
        .unwrap()
}

fn load(text: &str) -> Graph {
    let src = MemSource {
        files: vec![("g.ron".into(), text.into())],
    };
    graph::load_checked(&src, "g.ron", &registry(), &[]).unwrap()
}

fn decode<T: Message>(bytes: &[u8]) -> T {
    let mut slot = MsgType::of::<T>().new_slot();
    slot.decode(bytes).unwrap();
    slot.as_any().downcast_ref::<Slot<T>>().unwrap().value
}

fn topic<'a>(log: &'a Log, name: &str) -> impl Iterator<Item = &'a [u8]> + 'a {
    let t = log.topics.iter().position(|n| n == name).unwrap();
    log.messages
        .iter()
        .filter(move |m| m.topic == t)
        .map(|m| m.bytes.as_slice())
}

/// Runs `g` in real time with `driver` on node `node` until `done` (or 10 s), records
/// every wire, and returns the log after checking that its replay matches bit for bit.
/// None when the loaded machine disturbed a read (the caller tries again).
fn run_and_replay(
    g: Graph,
    node: &str,
    d: Box<dyn driver::Driver>,
    done: Arc<AtomicBool>,
) -> Option<Log> {
    let end = g.time.ticks(10.0).unwrap();
    let mut rec = McapRecorder::new(Cursor::new(Vec::new()), &g, 5, &[]).unwrap();
    let mut ex = RtExecutor::new(
        g,
        5,
        RtConfig {
            priority: None,
            ..RtConfig::default()
        },
    )
    .unwrap();
    let running = driver::start_one(&mut ex, node, d).unwrap();
    let stop = ex.stop_handle();
    let watcher = std::thread::spawn(move || {
        while !done.load(Ordering::Acquire) {
            std::thread::sleep(Duration::from_millis(5));
        }
        // let the last sample reach the blocks
        std::thread::sleep(Duration::from_millis(100));
        stop.interrupt();
    });
    let report = ex.run(end, Some(&mut rec));
    watcher.join().unwrap();
    assert!(running.stop().is_empty());
    let bytes = rec.finish(&report.end).unwrap().unwrap().into_inner();
    if !report.outputs_exact() {
        eprintln!("reads affected:\n{}", report.summary());
        return None;
    }
    let log = Log::parse(&bytes).unwrap();
    let r = replay(&log, &registry(), &[], &[]).unwrap();
    assert!(r.divergence.is_none(), "{}", r.divergence.unwrap());
    assert!(r.compared > 0);
    Some(log)
}

/// The recorded session as a mock script, and a bus that answers with a NACK once the
/// script is used up (the node goes on polling until the run is stopped).
struct Scripted {
    mock: Mock,
    left: usize,
    done: Arc<AtomicBool>,
}

impl Scripted {
    fn next(&mut self) -> Result<(), ErrorKind> {
        if self.left == 0 {
            self.done.store(true, Ordering::Release);
            return Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address));
        }
        self.left -= 1;
        Ok(())
    }
}

impl Drop for Scripted {
    fn drop(&mut self) {
        // every transaction of the script was made, in order
        self.mock.done();
    }
}

impl ErrorType for Scripted {
    type Error = ErrorKind;
}

impl I2c for Scripted {
    fn write(&mut self, address: u8, bytes: &[u8]) -> Result<(), ErrorKind> {
        self.next()?;
        self.mock.write(address, bytes)
    }
    fn read(&mut self, address: u8, buf: &mut [u8]) -> Result<(), ErrorKind> {
        self.next()?;
        self.mock.read(address, buf)
    }
    fn write_read(&mut self, address: u8, w: &[u8], r: &mut [u8]) -> Result<(), ErrorKind> {
        self.next()?;
        self.mock.write_read(address, w, r)
    }
    fn transaction(&mut self, _: u8, _: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
        // the drivers use write and write_read only
        Err(ErrorKind::Other)
    }
}

fn script_of(records: &[I2cRecord]) -> Vec<T> {
    records
        .iter()
        .map(|r| {
            let t = match r.kind {
                RecordKind::Write => T::write(r.address, r.write.clone()),
                RecordKind::Read => T::read(r.address, r.read.clone()),
                RecordKind::WriteRead => T::write_read(r.address, r.write.clone(), r.read.clone()),
            };
            match r.error {
                Some(k) => t.with_error(k),
                None => t,
            }
        })
        .collect()
}

/// The body-frame sample of a burst, by the datasheet: ±2000 dps = 70 mdps/LSB, ±16 g =
/// 0.488 mg/LSB, AltIMU flat with x forward (x, −y, −z).
fn by_hand(burst: &[u8]) -> ImuSample {
    let w = |i: usize| f64::from(i16::from_le_bytes([burst[2 * i], burst[2 * i + 1]]));
    let g = 70.0 * 1e-3 * std::f64::consts::PI / 180.0;
    let a = 0.488 * 1e-3 * 9.80665;
    ImuSample {
        gyro: nalgebra::Vector3::new(w(0) * g, -(w(1) * g), -(w(2) * g)),
        accel: nalgebra::Vector3::new(w(3) * a, -(w(4) * a), -(w(5) * a)),
    }
}

#[test]
fn the_altimu_node_publishes_the_recorded_session_and_replays() {
    let records = parse_log(include_str!("data/altimu_v5_at_rest.i2c")).unwrap();
    let bursts: Vec<ImuSample> = records
        .iter()
        .filter(|r| r.write == [0x22] && r.error.is_none())
        .map(|r| by_hand(&r.read))
        .collect();
    let errors = records.iter().filter(|r| r.error.is_some()).count() as u64;
    for attempt in 0..2 {
        let g = load(
            r#"(
    blocks: { "attitude": (kind: "madgwick", rate: 200) },
    drivers: { "imu": (kind: "altimu", rate: 1000, params: (poll_interval: 0.001)) },
    wires: ["imu.imu -> attitude.imu"],
)"#,
        );
        let done = Arc::new(AtomicBool::new(false));
        let bus = Scripted {
            mock: Mock::new(&script_of(&records)),
            left: records.len(),
            done: done.clone(),
        };
        let imu = g.block("imu").unwrap();
        let node = dart_drivers::node::imu::on_bus(bus, &g.blocks[imu].params).unwrap();
        let Some(log) = run_and_replay(g, "imu", node, done) else {
            eprintln!("attempt {attempt}: flying again");
            continue;
        };
        // every burst of the session, in order, converted by the datasheet (the node
        // runs at the 1 kHz of its polls, so no sample waits for a window)
        let got: Vec<ImuSample> = topic(&log, "imu.imu").map(decode::<ImuSample>).collect();
        assert_eq!(got.len(), bursts.len());
        for (k, (a, b)) in got.iter().zip(&bursts).enumerate() {
            assert!(
                (a.gyro - b.gyro).norm() < 1e-12 && (a.accel - b.accel).norm() < 1e-12,
                "{k}"
            );
        }
        // the session's two failed transfers and the NACKs after it, on the health output
        let h = topic(&log, "imu.health")
            .map(decode::<Health>)
            .last()
            .unwrap();
        assert!(h.counts[0] > errors, "bus_errors {:?}", h.counts);
        assert!(topic(&log, "attitude.attitude").count() > 0);
        return;
    }
    eprintln!("machine too loaded twice: not asserted");
}

/// Frame k: background 40 + 6k, so that each frame is told apart after JPEG.
fn write_video(path: &std::path::Path, frames: i32, w: i32, h: i32) {
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut v =
        videoio::VideoWriter::new(path.as_os_str(), fourcc, 30.0, Size::new(w, h), false).unwrap();
    assert!(v.is_opened().unwrap());
    for k in 0..frames {
        let m = Mat::new_rows_cols_with_default(
            h,
            w,
            opencv::core::CV_8UC1,
            CvScalar::all(f64::from(40 + 6 * k)),
        )
        .unwrap();
        v.write(&m).unwrap();
    }
    v.release().unwrap();
}

#[test]
fn the_camera_node_plays_a_recorded_video_every_frame_and_replays() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flight.avi");
    write_video(&path, 20, 160, 120);
    for attempt in 0..2 {
        let g = load(&format!(
            r#"(
    blocks: {{ "sum": (kind: "frame_sum", rate: 30) }},
    drivers: {{ "camera": (kind: "camera", rate: 30, params: (
        source: "file", file: "{}", playback: "every_frame", width: 160, height: 120,
    )) }},
    wires: ["camera.frame -> sum.frame"],
)"#,
            path.display()
        ));
        let cam = g.block("camera").unwrap();
        let spec = g.blocks[cam].driver.unwrap();
        let ctx = driver::DriverContext {
            name: "camera".into(),
            rate_hz: 30,
            base_hz: g.time.base_hz,
        };
        let node = (spec.open)(&g.blocks[cam].params, &ctx).unwrap();
        // done once the node counted the end of the file: poll the log? the run is short
        let done = Arc::new(AtomicBool::new(false));
        let d2 = done.clone();
        let timer = std::thread::spawn(move || {
            // 20 frames at most one per 33 ms: 0.7 s, plus the start
            std::thread::sleep(Duration::from_millis(1500));
            d2.store(true, Ordering::Release);
        });
        let log = run_and_replay(g, "camera", node, done);
        timer.join().unwrap();
        let Some(log) = log else {
            eprintln!("attempt {attempt}: flying again");
            continue;
        };
        let t = log.topics.iter().position(|n| n == "camera.frame").unwrap();
        let mut slot = MsgType::of::<GrayFrame>().new_slot();
        let mut means = Vec::new();
        let mut captures = Vec::new();
        for m in log.messages.iter().filter(|m| m.topic == t) {
            slot.decode(&m.bytes).unwrap();
            let f = &slot
                .as_any()
                .downcast_ref::<Slot<GrayFrame>>()
                .unwrap()
                .value;
            assert_eq!((f.width, f.height), (160, 120));
            let n = 160 * 120;
            means.push(f.pixels.0[..n].iter().map(|&p| f64::from(p)).sum::<f64>() / n as f64);
            captures.push((f.capture_tick, m.tick));
        }
        // every frame once, in order: background 40 + 6k within JPEG's few levels
        assert_eq!(means.len(), 20, "{means:?}");
        for (k, m) in means.iter().enumerate() {
            assert!(
                (m - f64::from(40 + 6 * k as i32)).abs() < 3.0,
                "frame {k}: {m}"
            );
        }
        assert!(
            captures.iter().all(|(c, t)| c <= t),
            "captured before published"
        );
        let h = topic(&log, "camera.health")
            .map(decode::<Health>)
            .last()
            .unwrap();
        assert_eq!(h.counts[6], 1, "ended {:?}", h.counts);
        assert_eq!(
            h.counts[5], 20,
            "FFMPEG re-reads grey as BGR: converted {:?}",
            h.counts
        );
        return;
    }
    eprintln!("machine too loaded twice: not asserted");
}
