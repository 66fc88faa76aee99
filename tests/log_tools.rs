//! `dart log info | export | plot | merge` on real recordings, checked against what the
//! `mcap` crate reads from the same files (an independent reader of the container).

mod common;
use common::{dart, tmp};
use std::collections::BTreeMap;
use std::path::Path;

fn record(name: &str, args: &[&str]) -> String {
    let log = tmp("logtools", &format!("{name}.mcap"));
    let log = log.to_str().unwrap().to_string();
    let mut all = args.to_vec();
    all.extend(["--record", &log]);
    let (code, out, err) = dart(&all);
    assert_eq!(code, 0, "{out}{err}");
    log
}

/// (topic -> [(log time, bytes)]) and metadata records, read by the `mcap` crate.
type Contents = (
    BTreeMap<String, Vec<(u64, Vec<u8>)>>,
    Vec<(String, BTreeMap<String, String>)>,
);

fn contents(path: &str) -> Contents {
    let buf = std::fs::read(path).unwrap();
    let mut topics: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        topics
            .entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, m.data.into_owned()));
    }
    let mut meta = Vec::new();
    for r in mcap::read::LinearReader::new(&buf).unwrap() {
        if let mcap::records::Record::Metadata(m) = r.unwrap() {
            meta.push((m.name, m.metadata));
        }
    }
    (topics, meta)
}

#[test]
fn info_lists_every_channel_with_its_count_and_every_metadata_record() {
    let log = record(
        "info",
        &[
            "run",
            "dart2_gates",
            "--lockstep",
            "--seed",
            "5",
            "--duration",
            "1",
        ],
    );
    let (code, out, err) = dart(&["log", "info", &log]);
    assert_eq!(code, 0, "{out}{err}");
    let (topics, meta) = contents(&log);
    for (topic, msgs) in &topics {
        let line = out
            .lines()
            .find(|l| l.split_whitespace().next() == Some(topic.as_str()))
            .unwrap_or_else(|| panic!("{topic} missing:\n{out}"));
        let cols: Vec<&str> = line.split_whitespace().collect();
        assert!(cols[1].starts_with("dart_msgs/msg/"), "{line}");
        assert_eq!(cols[2], msgs.len().to_string(), "{line}");
    }
    let total: usize = topics.values().map(Vec::len).sum();
    assert!(out.contains(&format!("messages: {total} on ")), "{out}");
    assert!(out.contains("ended: duration"), "{out}");
    assert!(out.contains("duration: 1.000 s"), "{out}");
    assert!(out.contains("seed: 5;"), "{out}");
    assert!(out.contains("graph: 11 blocks"), "{out}");
    // every metadata record beyond `dart` and `dart.end` (the platform, ...) is shown
    for (name, m) in &meta {
        if name != "dart" && name != "dart.end" {
            assert!(
                out.contains(&format!("metadata `{name}`:")),
                "{name}:\n{out}"
            );
            for k in m.keys() {
                assert!(out.contains(&format!("  {k}: ")), "{name}.{k}:\n{out}");
            }
        }
    }
    // --graph prints the stored graph file
    let (_, with_graph, _) = dart(&["log", "info", &log, "--graph"]);
    let graph = &meta.iter().find(|(n, _)| n == "dart").unwrap().1["graph"];
    assert!(with_graph.contains(graph.as_str()));
    // not a log
    let (code, _, err) = dart(&["log", "info", "Cargo.toml"]);
    assert_eq!(code, 2);
    assert!(err.contains("Cargo.toml: not a readable MCAP log"), "{err}");
}

#[test]
fn export_writes_one_csv_per_channel_with_one_row_per_message() {
    let log = record(
        "export",
        &[
            "run",
            "dart2_gates",
            "--lockstep",
            "--seed",
            "2",
            "--duration",
            "0.5",
        ],
    );
    let dir = tmp("logtools", "export_csv");
    let (code, out, err) = dart(&[
        "log",
        "export",
        &log,
        "--csv",
        dir.to_str().unwrap(),
        "--wires",
        "sbus_tx.frame,planner.status",
    ]);
    assert_eq!(code, 0, "{out}{err}");
    let (topics, _) = contents(&log);
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    files.sort();
    assert_eq!(files, ["planner.status.csv", "sbus_tx.frame.csv"]);
    let text = std::fs::read_to_string(dir.join("sbus_tx.frame.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("tick,time_s,frame.len,frame.data"));
    let msgs = &topics["sbus_tx.frame"];
    assert_eq!(text.lines().count(), 1 + msgs.len());
    for (line, (t, bytes)) in lines.zip(msgs) {
        let cells: Vec<&str> = line.split(',').collect();
        // log time is the tick in nanoseconds; at 33000 Hz, tick = ns * 33 / 1e6
        let tick: u64 = cells[0].parse().unwrap();
        assert_eq!(tick, (t * 33).div_ceil(1_000_000), "{line}");
        assert_eq!(cells[2], "25", "an SBUS frame is 25 bytes: {line}");
        // CDR: header 4, len u16 2, then the 64 data bytes
        let hex: String = bytes[6..70].iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(cells[3], hex);
        assert!(cells[3].starts_with("0f"), "SBUS header byte: {line}");
    }
    // a wire that is not in the log
    let (code, _, err) = dart(&[
        "log",
        "export",
        &log,
        "--csv",
        dir.to_str().unwrap(),
        "--wires",
        "nope.x",
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("--wires: `nope.x` is not a channel"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Width and height from a PNG's IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
    let be = |i: usize| u32::from_be_bytes(b[i..i + 4].try_into().unwrap());
    (be(16), be(20))
}

#[test]
fn plot_draws_the_named_fields_and_refuses_unknown_ones() {
    let log = record(
        "plot",
        &[
            "run",
            "dart2_gates",
            "--lockstep",
            "--seed",
            "2",
            "--duration",
            "0.5",
        ],
    );
    let png = tmp("logtools", "plot.png");
    let (code, out, err) = dart(&[
        "log",
        "plot",
        &log,
        "plant.state.p_fixed",
        "planner.setpoint.p_fixed.y",
        "-o",
        png.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}{err}");
    let (topics, _) = contents(&log);
    let n = 3 * topics["plant.state"].len() + topics["planner.setpoint"].len();
    assert_eq!(
        out.trim(),
        format!("plotted 4 series ({n} samples) to {}", png.display())
    );
    assert_eq!(png_size(&png), (1200, 700));
    for (field, says) in [
        (
            "plant.state.p_fixed.w",
            "has no field `p_fixed.w` (fields: p_fixed.x,",
        ),
        (
            "nowhere.x",
            "no channel of the log's graph is a prefix of it",
        ),
        ("sbus_tx.frame.data", "is a byte buffer: nothing to plot"),
    ] {
        let (code, _, err) = dart(&["log", "plot", &log, field, "-o", png.to_str().unwrap()]);
        assert_eq!(code, 2, "{field}");
        assert!(err.contains(says), "{field}: {err}");
    }
}

/// Writes the channels of `src` for which `keep(topic)` holds, with all its metadata
/// records, as another log: what one process of a multi-process run would record.
fn split(src: &str, dst: &str, keep: impl Fn(&str) -> bool) {
    let buf = std::fs::read(src).unwrap();
    let file = std::io::BufWriter::new(std::fs::File::create(dst).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile("dart")
        .create(file)
        .unwrap();
    let mut ids = BTreeMap::new();
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        if !keep(&m.channel.topic) {
            continue;
        }
        let id = *ids.entry(m.channel.topic.clone()).or_insert_with(|| {
            let s = m.channel.schema.as_ref().unwrap();
            let sid = w.add_schema(&s.name, &s.encoding, &s.data).unwrap();
            w.add_channel(sid, &m.channel.topic, "cdr", &m.channel.metadata)
                .unwrap()
        });
        let h = mcap::records::MessageHeader {
            channel_id: id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&h, &m.data).unwrap();
    }
    for r in mcap::read::LinearReader::new(&buf).unwrap() {
        if let mcap::records::Record::Metadata(m) = r.unwrap() {
            w.write_metadata(&m).unwrap();
        }
    }
    w.finish().unwrap();
}

#[test]
fn merge_joins_per_process_logs_into_one_that_replays_bit_for_bit() {
    let log = record(
        "merge",
        &[
            "run",
            "dart2_gates",
            "--lockstep",
            "--seed",
            "4",
            "--duration",
            "1",
        ],
    );
    // two "processes": the plant side and the flight stack
    let sim_side = |t: &str| {
        ["plant", "fc", "t265", "camera"]
            .iter()
            .any(|b| t.starts_with(&format!("{b}.")))
    };
    let a = tmp("logtools", "merge_a.mcap")
        .to_str()
        .unwrap()
        .to_string();
    let b = tmp("logtools", "merge_b.mcap")
        .to_str()
        .unwrap()
        .to_string();
    let m = tmp("logtools", "merged.mcap").to_str().unwrap().to_string();
    split(&log, &a, sim_side);
    split(&log, &b, |t| !sim_side(t));
    let (code, out, err) = dart(&["log", "merge", &b, &a, "-o", &m]);
    assert_eq!(code, 0, "{out}{err}");
    let (orig, orig_meta) = contents(&log);
    let (merged, merged_meta) = contents(&m);
    assert_eq!(merged, orig, "every wire's messages, in order, bit for bit");
    let total: usize = orig.values().map(Vec::len).sum();
    assert!(
        out.contains(&format!("merged {total} messages of 2 logs")),
        "{out}"
    );
    // metadata: each record once
    assert_eq!(merged_meta.len(), orig_meta.len(), "{merged_meta:?}");
    for r in &orig_meta {
        assert!(merged_meta.contains(r), "{r:?}");
    }
    // ordered by log time in the file
    let buf = std::fs::read(&m).unwrap();
    let times: Vec<u64> = mcap::MessageStream::new(&buf)
        .unwrap()
        .map(|x| x.unwrap().log_time)
        .collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]));
    let (code, out, err) = dart(&["replay", &m]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("replay ok"), "{out}");
    // refusals: a wire in two logs, logs of different runs, the output among the inputs
    let (code, _, err) = dart(&["log", "merge", &a, &log, "-o", &m]);
    assert_eq!(code, 2);
    assert!(err.contains("is recorded in both"), "{err}");
    let other = record(
        "merge_other",
        &[
            "run",
            "dart2_gates",
            "--lockstep",
            "--seed",
            "5",
            "--duration",
            "0.2",
        ],
    );
    let c = tmp("logtools", "merge_c.mcap")
        .to_str()
        .unwrap()
        .to_string();
    split(&other, &c, |t| !sim_side(t));
    let (code, _, err) = dart(&["log", "merge", &a, &c, "-o", &m]);
    assert_eq!(code, 2);
    assert!(err.contains("different seed: not logs of one run"), "{err}");
    let (code, _, err) = dart(&["log", "merge", &a, &m, "-o", &m]);
    assert_eq!(code, 2);
    assert!(err.contains("the output is also an input"), "{err}");
}

/// Careless and hostile input to the log tools (bounded children, as
/// `tests/hostile_inputs.rs`): every case is an input error (exit 2) that names the file
/// or flag, before any output is written.
#[test]
fn log_tools_refuse_endless_damaged_and_unwritable_paths() {
    let refused = |args: &[&str], says: &str| {
        let (code, out, err) = common::dart_bounded(args, common::HOSTILE_MEM, 30);
        assert_eq!(code, 2, "{args:?}: {out}{err}");
        assert!(
            err.starts_with("error: ") && err.contains(says),
            "{args:?}: {err}"
        );
    };
    let log = record(
        "hostile",
        &["run", "example_hover", "--lockstep", "--duration", "0.5"],
    );
    let dir = tmp("logtools", "hostile_dir");
    std::fs::create_dir_all(&dir).unwrap();
    let d = dir.to_str().unwrap();
    // endless, directory, missing, a FIFO nobody writes to
    refused(
        &["log", "info", "/dev/zero"],
        "/dev/zero: larger than 1 GiB, the most a log may have",
    );
    refused(&["log", "export", "/", "--csv", d], "/: is a directory");
    refused(
        &["log", "plot", "/nonexistent.mcap", "x", "-o", "/tmp/x.png"],
        "/nonexistent.mcap: No such file",
    );
    let fifo = dir.join("fifo");
    common::mkfifo(&fifo);
    refused(
        &["log", "info", fifo.to_str().unwrap()],
        "a FIFO that nobody wrote to within 5 s",
    );
    // damaged: truncated in its data, a chunk that declares 5 GiB
    let bytes = std::fs::read(&log).unwrap();
    let trunc = dir.join("trunc.mcap");
    std::fs::write(&trunc, &bytes[..bytes.len() / 2]).unwrap();
    let bomb = dir.join("bomb.mcap");
    let mut f = b"\x89MCAP0\r\n".to_vec();
    f.push(0x06);
    f.extend(34u64.to_le_bytes());
    f.extend([0u8; 16]);
    f.extend((5u64 << 30).to_le_bytes());
    f.extend([0u8; 10]);
    f.extend(b"\x89MCAP0\r\n");
    std::fs::write(&bomb, f).unwrap();
    for bad in [&trunc, &bomb] {
        let b = bad.to_str().unwrap();
        refused(&["log", "info", b], "not a readable MCAP log");
        refused(&["log", "export", b, "--csv", d], "not a readable MCAP log");
        refused(
            &[
                "log",
                "merge",
                b,
                "-o",
                dir.join("m.mcap").to_str().unwrap(),
            ],
            "not a readable MCAP log",
        );
    }
    // outputs: a directory, a FIFO, a missing directory, the input itself
    let fifo_s = fifo.to_str().unwrap();
    refused(
        &["log", "plot", &log, "plant.state", "-o", d],
        "is a directory",
    );
    refused(
        &["log", "plot", &log, "plant.state", "-o", fifo_s],
        "a FIFO or socket",
    );
    refused(
        &[
            "log",
            "plot",
            &log,
            "plant.state",
            "-o",
            "/nonexistent/p.png",
        ],
        "-o /nonexistent/p.png: No such file",
    );
    refused(&["log", "merge", &log, "-o", fifo_s], "a FIFO or socket");
    refused(
        &["log", "merge", &log, "-o", &log],
        "the output is also an input",
    );
    refused(&["log", "export", &log, "--csv", &log], "--csv ");
    // nothing was written next to the input
    assert_eq!(std::fs::read(&log).unwrap(), bytes);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(&log);
}

/// On a long log (16 MB and more) and a terminal, the tools show a progress bar; the
/// output is the same as without a terminal. The terminal is a pseudo-terminal; the long
/// log is a recording with a 17 MiB attachment (which the tools skip).
#[test]
fn a_long_log_on_a_terminal_shows_a_progress_bar() {
    use std::io::Read;
    use std::os::fd::{FromRawFd, OwnedFd};
    let small = record(
        "progress",
        &["run", "example_hover", "--lockstep", "--duration", "0.5"],
    );
    let buf = std::fs::read(&small).unwrap();
    let long = tmp("logtools", "long.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&long).unwrap(),
        ))
        .unwrap();
        let mut meta = Vec::new();
        for r in mcap::read::LinearReader::new(&buf).unwrap() {
            if let mcap::records::Record::Metadata(m) = r.unwrap() {
                meta.push(m);
            }
        }
        for m in mcap::MessageStream::new(&buf).unwrap() {
            w.write(&m.unwrap()).unwrap();
        }
        // 17 MiB that LZ4 cannot shrink (attachments are stored as they are anyway)
        let mut x = 0x9e3779b97f4a7c15u64;
        let pad: Vec<u8> = (0..17 << 20)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                x as u8
            })
            .collect();
        w.attach(&mcap::Attachment {
            log_time: 0,
            create_time: 0,
            name: "pad".into(),
            media_type: "application/octet-stream".into(),
            data: pad.into(),
        })
        .unwrap();
        for m in &meta {
            w.write_metadata(m).unwrap();
        }
        w.finish().unwrap();
    }
    let long_s = long.to_str().unwrap();
    let (code, plain, err) = dart(&["log", "info", long_s]);
    assert_eq!(code, 0, "{plain}{err}");
    assert!(!plain.contains("reading"), "{plain}");
    // the same on a pseudo-terminal (stdout and stderr)
    let (mut master, mut slave) = (0, 0);
    // SAFETY: two out-pointers to ints; no name, termios or window size.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: openpty returned two descriptors that nothing else owns.
    let (master, slave) = unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dart"))
        .args(["log", "info", long_s])
        .stdin(std::process::Stdio::null())
        .stdout(slave.try_clone().unwrap())
        .stderr(slave)
        .spawn()
        .unwrap();
    let mut m = std::fs::File::from(master);
    let mut seen = Vec::new();
    let mut chunk = [0u8; 65536];
    // read until the child closed its end (EIO on Linux once no slave is open)
    while let Ok(n) = m.read(&mut chunk) {
        if n == 0 {
            break;
        }
        seen.extend_from_slice(&chunk[..n]);
    }
    assert!(child.wait().unwrap().success());
    let seen = String::from_utf8_lossy(&seen).replace("\r\n", "\n");
    assert!(
        seen.contains(&format!("reading {long_s}")) && seen.contains("MiB"),
        "no progress bar: {seen}"
    );
    // the report itself is unchanged (after the bar, which clears its line)
    let first = plain.lines().next().unwrap();
    assert!(seen.contains(first), "{seen}");
    assert!(seen.contains("channels:"), "{seen}");
    let _ = std::fs::remove_file(&long);
    let _ = std::fs::remove_file(&small);
}

/// `dart log export` writes what `dart block` reads: the exported IMU wire of a recorded
/// mission, run through `dart block madgwick`, gives the recorded attitude bit for bit
/// (the graph's `attitude` is a `madgwick` with default parameters fed by `imu.imu`).
#[test]
fn an_exported_wire_feeds_dart_block_and_reproduces_the_recording() {
    let log = record(
        "block",
        &["run", "dart12_scf_mf_3dof", "--lockstep", "--duration", "2"],
    );
    let dir = tmp("logtools", "block_csv");
    let d = dir.to_str().unwrap();
    let (code, out, err) = dart(&[
        "log",
        "export",
        &log,
        "--csv",
        d,
        "--wires",
        "imu.imu,attitude.attitude",
    ]);
    assert_eq!(code, 0, "{out}{err}");
    let att = dir.join("att.csv");
    let (code, out, err) = dart(&[
        "block",
        "madgwick",
        "--input",
        dir.join("imu.imu.csv").to_str().unwrap(),
        "--output",
        att.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}{err}");
    // (header, rows of the attitude.q.* cells as f64 bits)
    let quats = |path: &Path| -> Vec<[u64; 4]> {
        let text = std::fs::read_to_string(path).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let cols: Vec<usize> = ["w", "x", "y", "z"]
            .map(|c| {
                header
                    .iter()
                    .position(|h| *h == format!("attitude.q.{c}"))
                    .unwrap_or_else(|| panic!("{path:?}: {header:?}"))
            })
            .to_vec();
        lines
            .map(|l| {
                let cells: Vec<&str> = l.split(',').collect();
                [0, 1, 2, 3].map(|k| cells[cols[k]].parse::<f64>().unwrap().to_bits())
            })
            .collect()
    };
    let recorded = quats(&dir.join("attitude.attitude.csv"));
    let rerun = quats(&att);
    // 2 s at 200 Hz; the last release's output falls after the end of the recording
    assert!(recorded.len() > 390, "{}", recorded.len());
    assert!(rerun.len() >= recorded.len());
    assert_eq!(rerun[..recorded.len()], recorded[..]);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(&log);
}

#[test]
fn a_wires_subset_keeps_the_sources_and_replays() {
    let log = record(
        "wires_subset",
        &[
            "run",
            "dart12_scf_mf_3dof",
            "--lockstep",
            "--duration",
            "1",
            "--wires",
            "attitude.attitude",
        ],
    );
    let (topics, _) = contents(&log);
    // the named output plus the outputs of the graph's only source block, the pilot
    assert_eq!(
        topics.keys().collect::<Vec<_>>(),
        ["attitude.attitude", "pilot.rc"]
    );
    let (code, out, err) = dart(&["replay", &log]);
    assert_eq!(code, 0, "{out}{err}");
    let n = topics["attitude.attitude"].len();
    assert!(n > 190, "{n}");
    assert!(
        out.contains(&format!("replay ok: {n} publications compared bit for bit")),
        "{out}"
    );
    let _ = std::fs::remove_file(&log);
}
