//! Not a fuzz target: writes the seed inputs of every target into `fuzz/corpus/` and
//! the dictionaries into `fuzz/dict/`, with the project's own encoders (SBUS, PPM and
//! mixer-link frames, MAVLink messages, camera files, recorded MCAP logs, the
//! built-in graphs), then exits. Run by `fuzz/fuzz.sh seeds`; it lives among the
//! targets only so that it is built with the same flags.
#![no_main]

use dart_blocks::mixer_link::{self, LinkMessage};
use dart_blocks::sbus::SbusFrame;
use dart_framework::exec::Runtime;
use dart_framework::graph;
use dart_framework::msg::{FlightMode, MixerTelemetry, RcChannels};
use dart_framework::record::McapRecorder;
use dart_fuzz::support::{FILE_MARK, MAIN, PARAM_MARK, join_bundle, registry};
use libfuzzer_sys::fuzz_target;
use mavlink::dialects::common::{
    ATTITUDE_DATA, HEARTBEAT_DATA, MavAutopilot, MavFrame, MavMessage, MavModeFlag, MavState,
    MavType, ODOMETRY_DATA, VISION_POSITION_ESTIMATE_DATA,
};
use std::collections::BTreeSet;
use std::io::Cursor;
use std::path::{Path, PathBuf};

fn dir(root: &Path, target: &str) -> PathBuf {
    let d = root.join("corpus").join(target);
    std::fs::create_dir_all(&d).expect("corpus dir");
    d
}

fn put(root: &Path, target: &str, name: &str, bytes: &[u8]) {
    std::fs::write(dir(root, target).join(format!("seed-{name}")), bytes).expect("write seed");
}

fn with_ctl(ctl: &[u8], data: &[u8]) -> Vec<u8> {
    [ctl, data].concat()
}

fn rc(n: u8, base: u16, failsafe: bool) -> RcChannels {
    let mut rc = RcChannels {
        count: n,
        failsafe,
        ..RcChannels::default()
    };
    for (i, u) in rc.us.iter_mut().enumerate() {
        *u = base + 37 * i as u16;
    }
    rc
}

fn graph_seeds(root: &Path) {
    let files = dart::builtin_graphs().files;
    let find = |n: &str| files.iter().find(|(f, _)| f == n).cloned();
    for (name, text) in &files {
        // the file as main.ron, then every file it includes (transitively)
        let mut bundle = vec![(MAIN.to_string(), text.clone())];
        let mut todo: Vec<String> = includes(text);
        let mut seen = BTreeSet::new();
        while let Some(inc) = todo.pop() {
            if !seen.insert(inc.clone()) {
                continue;
            }
            if let Some((n, t)) = find(&inc) {
                todo.extend(includes(&t));
                bundle.push((n, t));
            }
        }
        put(root, "graph", name, join_bundle(&bundle).as_bytes());
    }
    // a tiny include chain with a removal and an override
    let small = format!(
        "(\n    include: [\"base.ron\"],\n    remove: [\"x\"],\n    blocks: {{\n        \
         \"h\": (kind: \"hover\", rate: 200),\n    }},\n)\n{PARAM_MARK}h.thrust=0.5\n\
         {FILE_MARK}base.ron\n(\n    partial: true,\n    blocks: {{\n        \
         \"x\": (kind: \"hover\", rate: 100),\n    }},\n    wires: [],\n)\n"
    );
    put(root, "graph", "small-chain", small.as_bytes());

    // dictionary: RON field names, every kind, port and parameter name
    let reg = registry();
    let mut words: BTreeSet<String> = [
        "include",
        "remove",
        "partial",
        "blocks",
        "wires",
        "kind",
        "rate",
        "deadline",
        "process",
        "wcet",
        "params",
        "true",
        "false",
        "Some",
        "None",
        "(",
        ")",
        "{",
        "}",
        "[",
        "]",
        ":",
        ",",
        "\".\"",
        "1e308",
        "-0.0",
        "NaN",
        "inf",
        "18446744073709551615",
        "values",
        "drivers",
        "recorder",
        "\"$",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    words.insert(FILE_MARK.to_string());
    words.insert(PARAM_MARK.to_string());
    for s in reg.iter() {
        words.insert(format!("\"{}\"", s.kind));
        for p in s.inputs.iter().chain(s.outputs) {
            words.insert(p.name.to_string());
        }
        for p in s.params {
            words.insert(p.name.to_string());
        }
    }
    write_dict(root, "graph", &words);
}

/// The names in a file's `include: [...]` list (enough for the built-in files).
fn includes(text: &str) -> Vec<String> {
    let Some(i) = text.find("include:") else {
        return vec![];
    };
    let rest = &text[i..];
    let end = rest.find(']').unwrap_or(rest.len());
    rest[..end]
        .split('"')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect()
}

fn write_dict(root: &Path, target: &str, words: &BTreeSet<String>) {
    let d = root.join("dict");
    std::fs::create_dir_all(&d).expect("dict dir");
    let mut out = String::new();
    for w in words {
        out.push('"');
        for b in w.bytes() {
            if b == b'"' || b == b'\\' || !(0x20..0x7f).contains(&b) {
                out.push_str(&format!("\\x{b:02X}"));
            } else {
                out.push(b as char);
            }
        }
        out.push_str("\"\n");
    }
    std::fs::write(d.join(format!("{target}.dict")), out).expect("write dict");
}

/// Records `secs` of `graph_name` (lockstep) into an in-memory MCAP log.
fn record(graph_name: &str, secs: f64, wires: &[String]) -> Vec<u8> {
    let src = dart::builtin_graphs();
    let g = graph::load_runnable(&src, graph_name, registry(), &[]).expect("built-in graph");
    let end = g.time.ticks(secs).expect("a short duration");
    let mut rt = Runtime::new(g, 1).expect("builds");
    let mut rec =
        McapRecorder::new(Cursor::new(Vec::new()), &rt.graph, 1, wires).expect("recorder");
    rec.set_platform(dart::platform());
    let e = rt.run_until(end, &mut rec);
    rec.finish(&e)
        .expect("finish")
        .expect("writer")
        .into_inner()
}

/// The same log without chunks, compression or CRCs, so that mutations reach the
/// records instead of failing a checksum or the LZ4 decoder.
fn plain(log: &[u8]) -> Vec<u8> {
    use mcap::records::Record;
    let opts = mcap::WriteOptions::new()
        .profile("dart")
        .compression(None)
        .use_chunks(false)
        .emit_summary_records(false)
        .emit_summary_offsets(false)
        .emit_statistics(false)
        .emit_message_indexes(false)
        .emit_chunk_indexes(false)
        .emit_metadata_indexes(false)
        .calculate_data_section_crc(false)
        .calculate_summary_section_crc(false);
    let mut w = opts.create(Cursor::new(Vec::new())).expect("writer");
    for rec in mcap::read::ChunkFlattener::new(log).expect("reads") {
        match rec.expect("record") {
            Record::Schema { header, data } => {
                w.add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                    .expect("schema");
            }
            Record::Channel(c) => {
                w.add_channel_with_id(
                    c.id,
                    c.schema_id,
                    &c.topic,
                    &c.message_encoding,
                    &c.metadata,
                )
                .expect("channel");
            }
            Record::Message { header, data } => {
                w.write_to_known_channel(&header, &data).expect("message");
            }
            Record::Metadata(m) => w.write_metadata(&m).expect("metadata"),
            _ => {}
        }
    }
    w.finish().expect("finish");
    w.into_inner().into_inner()
}

fn mcap_seeds(root: &Path) {
    let few: Vec<String> = vec![];
    let a = record("example_hover.ron", 0.05, &few);
    let b = record("example_hover.ron", 1.0, &few);
    let c = record("sim_hover.ron", 0.02, &few);
    for (name, log) in [("hover-50ms", &a), ("hover-1s", &b), ("sim-hover-20ms", &c)] {
        put(root, "mcap", name, log);
        put(root, "mcap", &format!("{name}-plain"), &plain(log));
    }
}

fn csv_seeds(root: &Path) {
    let mut words = BTreeSet::new();
    for (i, spec) in dart_fuzz::support::csv_kinds(registry()).iter().enumerate() {
        let ctl = [i as u8];
        let header: Vec<String> = spec
            .inputs
            .iter()
            .flat_map(|p| {
                p.msg
                    .columns()
                    .into_iter()
                    .map(move |c| format!("{}.{c}", p.name))
            })
            .collect();
        words.extend(header.iter().cloned());
        let n = header.len();
        let row = |f: &dyn Fn(usize) -> String| (0..n).map(f).collect::<Vec<_>>().join(",");
        let mut text = String::new();
        for p in spec.params {
            match (p.default, p.name) {
                (_, "sequence") => text += "@sequence=[3, 1, 2]\n",
                (Some(d), name) if text.is_empty() => text += &format!("@{name}={d}\n"),
                _ => {}
            }
            words.insert(p.name.to_string());
        }
        text += &(header.join(",") + "\n");
        text += &(row(&|_| "0".into()) + "\n");
        text += &(row(&|j| format!("{}", 0.25 * j as f64 - 1.0)) + "\n");
        text += &(row(&|j| format!("{}", 1.0 + j as f64)) + "\n");
        text += &(row(&|j| {
            if j % 3 == 0 {
                "NaN".into()
            } else {
                "1e300".into()
            }
        }) + "\n");
        put(
            root,
            "block_csv",
            spec.kind,
            &with_ctl(&ctl, text.as_bytes()),
        );
    }
    words.extend(["NaN", "inf", "-inf", "1e308", "-0", "\"", ",", "\n"].map(String::from));
    write_dict(root, "block_csv", &words);
}

fn camera_seeds(root: &Path) {
    use dart_blocks::camera_model::CameraModel;
    use dart_vision::calib::Calibration;
    let cams = [
        CameraModel::default(),
        CameraModel {
            k_ud: 0.12,
            u0: 321.5,
            v0: 238.25,
            rho_x: 610.0,
            rho_y: 605.5,
            width: 640,
            height: 480,
        },
        CameraModel {
            k_ud: -0.3,
            ..CameraModel::default()
        },
    ];
    for (i, camera) in cams.into_iter().enumerate() {
        let c = Calibration {
            camera,
            opencv_k: [camera.rho_x, camera.rho_y, camera.u0, camera.v0],
            opencv_dist: vec![0.1, -0.02, 0.0, 0.0, 0.001],
            rms_opencv: 0.21,
            rms_thesis: 0.25,
            found: vec![true; 3],
        };
        put(
            root,
            "camera_file",
            &format!("cam{i}"),
            dart_vision::tools::camera_file(&c).as_bytes(),
        );
    }
}

fn sbus_seeds(root: &Path) {
    let mut s = Vec::new();
    for k in 0..4u16 {
        let (f, _) = SbusFrame::from_rc(&rc(16, 1000 + 100 * k, k == 3));
        s.extend_from_slice(&f.pack());
    }
    put(root, "sbus", "frames", &with_ctl(&[0x35], &s));
    let mut g = vec![0x0F, 0x00, 0x12];
    g.extend_from_slice(&s[..40]);
    g.extend_from_slice(&[0x0F; 30]);
    g.extend_from_slice(&s[25..]);
    put(root, "sbus", "garbage", &with_ctl(&[0xC2], &g));
}

fn ppm_seeds(root: &Path) {
    for (name, ch, ctl) in [
        ("8ch", 8usize, 0x07u8),
        ("16ch", 16, 0x3F),
        ("4ch", 4, 0xA3),
    ] {
        let mut s = Vec::new();
        let mut clamped = 0;
        for k in 0..3u16 {
            let f = dart_blocks::ppm::encode_frame(
                &rc(ch as u8, 1100 + 150 * k, false),
                ch,
                22_500,
                &mut clamped,
            );
            s.extend_from_slice(f.bytes());
        }
        s.extend_from_slice(&[0x10, 0x00, 0xFF, 0xFF, 0x34]);
        put(root, "ppm", name, &with_ctl(&[ctl], &s));
    }
}

fn mixer_seeds(root: &Path) {
    let msgs = [
        LinkMessage::Setpoints {
            seq: 1,
            rc: rc(8, 1200, false),
        },
        LinkMessage::RcInput {
            seq: 7,
            rc: rc(16, 1000, true),
        },
        LinkMessage::Telemetry {
            seq: 255,
            t: MixerTelemetry {
                battery_v: 11.7,
                mode: FlightMode {
                    autonomous: true,
                    mission: false,
                },
                mixer_failsafe: false,
                buzzer: true,
                roll: 0.1,
                pitch: -0.2,
                yaw: 3.0,
            },
        },
        LinkMessage::Setpoints {
            seq: 2,
            rc: rc(2, 1500, false),
        },
    ];
    let mut s = Vec::new();
    for m in &msgs {
        let mut buf = [0u8; mixer_link::MAX_FRAME];
        let n = mixer_link::encode(m, &mut buf).expect("encodes");
        s.extend_from_slice(&buf[..n]);
    }
    put(root, "mixer_link", "frames", &with_ctl(&[0x00], &s));
    let mut g = vec![0xA5, 0x00, 0xA5, 0x5A, 0x09];
    g.extend_from_slice(&s);
    put(root, "mixer_link", "garbage-fixcrc", &with_ctl(&[0x01], &g));
}

fn mavlink_seeds(root: &Path) {
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 6 << 16,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
            | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    let att = MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: 1000,
        roll: 0.1,
        pitch: -0.05,
        yaw: 1.2,
        ..ATTITUDE_DATA::DEFAULT
    });
    let odo = |frame, child, quality: i8| {
        MavMessage::ODOMETRY(ODOMETRY_DATA {
            time_usec: 5_000_000,
            x: 1.0,
            y: -0.5,
            z: -1.2,
            q: [0.98, 0.0, 0.0, 0.199],
            vx: 0.2,
            frame_id: frame,
            child_frame_id: child,
            quality,
            reset_counter: 1,
            ..ODOMETRY_DATA::DEFAULT
        })
    };
    let vpe = MavMessage::VISION_POSITION_ESTIMATE(VISION_POSITION_ESTIMATE_DATA {
        usec: 6_000_000,
        x: 0.3,
        y: 0.2,
        z: -1.0,
        roll: 0.01,
        pitch: 0.02,
        yaw: -1.5,
        ..VISION_POSITION_ESTIMATE_DATA::DEFAULT
    });
    let msgs = [
        hb.clone(),
        att,
        odo(
            MavFrame::MAV_FRAME_LOCAL_NED,
            MavFrame::MAV_FRAME_BODY_FRD,
            100,
        ),
        odo(
            MavFrame::MAV_FRAME_LOCAL_FRD,
            MavFrame::MAV_FRAME_LOCAL_FRD,
            50,
        ),
        odo(
            MavFrame::MAV_FRAME_LOCAL_FLU,
            MavFrame::MAV_FRAME_BODY_FRD,
            -1,
        ),
        vpe,
        hb,
    ];
    let mut v2 = Vec::new();
    let mut v1 = Vec::new();
    for (i, m) in msgs.iter().enumerate() {
        let h = mavlink::MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: i as u8,
        };
        mavlink::write_v2_msg(&mut v2, h, m).expect("v2");
        // ODOMETRY exists in MAVLink 2 only
        let _ = mavlink::write_v1_msg(&mut v1, h, m);
    }
    put(root, "mavlink", "v2-stream", &with_ctl(&[0x00, 0x21], &v2));
    put(
        root,
        "mavlink",
        "v2-datagrams",
        &with_ctl(&[0x02, 0x83], &v2),
    );
    put(
        root,
        "mavlink",
        "v1-stream-fixcrc",
        &with_ctl(&[0x05, 0x10], &v1),
    );
    // a signed frame: incompatibility flag 1 and 13 signature bytes (CRC rewritten)
    let mut signed = v2[..v2.len().min(60)].to_vec();
    if signed.len() > 2 {
        signed[2] = 1;
    }
    signed.extend_from_slice(&[0u8; 13]);
    put(
        root,
        "mavlink",
        "signed-fixcrc",
        &with_ctl(&[0x01, 0x00], &signed),
    );
}

fn hil_seeds(root: &Path) {
    use dart::hil::proto::{self, Data, End, Header, Kind, Nack};
    use dart_fuzz::targets::hil::join;
    let src = dart::builtin_graphs();
    let load = |n: &str| graph::load_runnable(&src, n, registry(), &[]).expect("built-in graph");
    let drone = Runtime::new(load("dart2_drone.ron"), 1).expect("builds");
    let server = Runtime::new(load("hil_dart2.ron"), 1).expect("builds");
    let hello = dart::hil::hello(&drone, "dart2_drone", 1, 30.0);
    let plan =
        dart::hil::plan(&server, &hello, &["planner.setpoint", "planner.status"]).expect("plan");
    let dg = |kind: Kind, seq: u32, window: u64, payload: &[u8]| {
        let mut out = Vec::new();
        let h = Header {
            kind,
            session: 0x5eed_0001,
            seq,
            window,
        };
        proto::encode(&h, payload, &mut out);
        out
    };
    let hello_json = serde_json::to_vec(&hello).expect("json");
    let welcome_json = serde_json::to_vec(&plan.welcome).expect("json");
    put(
        root,
        "hil",
        "handshake",
        &with_ctl(
            &[0x00],
            &join(&[
                dg(Kind::Hello, 0, 0, &hello_json),
                dg(Kind::Welcome, 0, 0, &welcome_json),
            ]),
        ),
    );
    // a window: a small sample, one of three chunks, the End; a Nack, a Bye
    let mut dgs = Vec::new();
    let big: Vec<u8> = (0..2500u32).map(|i| (i * 7) as u8).collect();
    let samples: [(u16, u64, &[u8]); 2] = [(0, 40, &[1, 2, 3, 4, 5, 6, 7, 8]), (1, 40, &big)];
    for (i, (channel, tick, bytes)) in samples.iter().enumerate() {
        let n = proto::chunk_count(bytes.len());
        for c in 0..n {
            let from = c * proto::MAX_CHUNK;
            let to = (from + proto::MAX_CHUNK).min(bytes.len());
            let mut p = Vec::new();
            Data {
                channel: *channel,
                chunk: c as u16,
                chunks: n as u16,
                index: i as u32,
                len: bytes.len() as u32,
                tick: *tick,
                bytes: &bytes[from..to],
            }
            .encode(&mut p);
            dgs.push(dg(Kind::Data, dgs.len() as u32, 3, &p));
        }
    }
    let mut p = Vec::new();
    End {
        samples: 2,
        stop: false,
    }
    .encode(&mut p);
    dgs.push(dg(Kind::End, 9, 3, &p));
    let mut p = Vec::new();
    Nack {
        all: false,
        missing: vec![(0, 0), (1, 2)],
    }
    .encode(&mut p);
    dgs.push(dg(Kind::Nack, 10, 3, &p));
    dgs.push(dg(Kind::Bye, 11, 4, &[]));
    dgs.push(dg(Kind::Refuse, 0, 0, b"the drone's time base does not divide"));
    put(root, "hil", "window", &with_ctl(&[0x00], &join(&dgs)));
    // the same with broken CRCs and magic: the fix-up bits repair them
    let mut broken = dgs.clone();
    for d in &mut broken {
        d[0] = b'X';
        let n = d.len();
        d[n - 1] ^= 0xA5;
    }
    put(root, "hil", "window-fix", &with_ctl(&[0x03], &join(&broken)));
}

fn specs_seeds(root: &Path) {
    let faults = "imu-nan@12.5+0.5\nimu-freeze@3\nimu-bias@1+2\nimu-accel-bias@0\n\
                  camera-stall@4+1\nocclusion@5+0.25\nflips@6+3\nt265-jump@7\n\
                  t265-lost@8+1\nlink-loss@20\nlink-corrupt@2+1e-3\nrx-failsafe@9+2\n\
                  takeover@10+5\nimu-nan@1e6\n";
    put(root, "specs", "faults", &with_ctl(&[0], faults.as_bytes()));
    let net = "loss=0.1,reorder=0.05,dup=0.02,delay=5ms\nloss=1\n,delay=0ms,\n\
               dup=0.5,delay=10000ms\n";
    put(root, "specs", "net-faults", &with_ctl(&[1], net.as_bytes()));
    let params = "planner.sequence=[3, 1, 2]\nh.thrust=0.5\ncamera.world=\"$marker_world\"\n\
                  imu.faults=[(kind: \"nan\", at: 1.0, duration: -1.0)]\n";
    put(root, "specs", "params", &with_ctl(&[2], params.as_bytes()));
}

fuzz_target!(
    init: {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        graph_seeds(&root);
        mcap_seeds(&root);
        csv_seeds(&root);
        camera_seeds(&root);
        sbus_seeds(&root);
        ppm_seeds(&root);
        mixer_seeds(&root);
        mavlink_seeds(&root);
        hil_seeds(&root);
        specs_seeds(&root);
        eprintln!("seeds written under {}", root.display());
    },
    |_data: &[u8]| {}
);
