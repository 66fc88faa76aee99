//! `dart sim --foxglove`: a WebSocket client speaking the Foxglove protocol (written
//! here from the protocol's specification, not the SDK) connects while the mission
//! flies, subscribes to every advertised channel and checks what arrives against the
//! log recorded by the same run: the schemas are the log's, every message received is
//! the log's message of that wire at that time, bit for bit, in order, every wire that
//! publishes while the client listens is received, and the overlay video arrives as
//! JPEG frames of the camera's size. A client that stops reading loses messages and the
//! run counts them exactly, per client: what was published on its channels from its
//! subscription on, less what it finally received.

mod common;
use common::tmp;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;
use tungstenite::Message;
use tungstenite::client::IntoClientRequest;

/// (topic -> [(log time, payload)]) and (topic -> (schema name, schema text)) of a log.
type Log = (
    BTreeMap<String, Vec<(u64, Vec<u8>)>>,
    BTreeMap<String, (String, String)>,
);

/// A message as a client receives it: (topic, log time, payload).
type Received = (String, u64, Vec<u8>);

/// Every message of a log in the order it was recorded (the order the run published).
fn log_sequence(path: &str) -> Vec<Received> {
    let buf = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&buf)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.log_time, m.data.into_owned())
        })
        .collect()
}

fn read_log(path: &str) -> Log {
    let buf = std::fs::read(path).unwrap();
    let mut msgs: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    let mut schemas = BTreeMap::new();
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        let s = m.channel.schema.as_ref().unwrap();
        schemas.insert(
            m.channel.topic.clone(),
            (s.name.clone(), String::from_utf8(s.data.to_vec()).unwrap()),
        );
        msgs.entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, m.data.into_owned()));
    }
    (msgs, schemas)
}

/// The length-delimited fields (number -> bytes) of a protobuf message: enough to read
/// `foxglove.CompressedImage` (2: data, 3: format) without its generated code.
fn protobuf_fields(mut b: &[u8]) -> BTreeMap<u64, Vec<u8>> {
    fn varint(b: &mut &[u8]) -> u64 {
        let mut v = 0;
        for shift in (0..64).step_by(7) {
            let x = b[0];
            *b = &b[1..];
            v |= u64::from(x & 0x7f) << shift;
            if x < 0x80 {
                break;
            }
        }
        v
    }
    let mut out = BTreeMap::new();
    while !b.is_empty() {
        let key = varint(&mut b);
        match key & 7 {
            0 => {
                varint(&mut b);
            }
            2 => {
                let n = varint(&mut b) as usize;
                out.insert(key >> 3, b[..n].to_vec());
                b = &b[n..];
            }
            5 => b = &b[4..],
            1 => b = &b[8..],
            w => panic!("wire type {w}"),
        }
    }
    out
}

/// (width, height) from a JPEG's start-of-frame marker.
fn jpeg_size(j: &[u8]) -> (u16, u16) {
    assert_eq!(&j[..2], [0xff, 0xd8], "JPEG start of image");
    let mut i = 2;
    while i + 9 < j.len() {
        assert_eq!(j[i], 0xff);
        let marker = j[i + 1];
        let len = usize::from(u16::from_be_bytes([j[i + 2], j[i + 3]]));
        if (0xc0..=0xc2).contains(&marker) {
            let h = u16::from_be_bytes([j[i + 5], j[i + 6]]);
            let w = u16::from_be_bytes([j[i + 7], j[i + 8]]);
            return (w, h);
        }
        i += 2 + len;
    }
    panic!("no start-of-frame marker");
}

/// What a client saw of a run: (channel id -> advertisement), (topic -> [(log time,
/// payload)]), the run's stderr lines, its `foxglove: served` line.
struct Watched {
    channels: BTreeMap<u64, serde_json::Value>,
    got: BTreeMap<String, Vec<(u64, Vec<u8>)>>,
    said: Vec<String>,
    summary: String,
    /// the run's standard output
    out: String,
    /// this client's address, as the run's report names it
    addr: String,
}

/// Forwards the child's stderr lines into a channel and waits for its `foxglove:
/// serving` line: (the lines to come, the forwarding thread, the lines so far, the URL).
fn serving(
    child: &mut std::process::Child,
) -> (
    std::sync::mpsc::Receiver<String>,
    std::thread::JoinHandle<()>,
    Vec<String>,
    String,
) {
    let (lines_tx, lines) = std::sync::mpsc::channel::<String>();
    let stderr = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        for l in BufReader::new(stderr).lines() {
            let Ok(l) = l else { break };
            if lines_tx.send(l).is_err() {
                break;
            }
        }
    });
    let mut said = Vec::new();
    let url = loop {
        let l = lines
            .recv_timeout(Duration::from_secs(60))
            .unwrap_or_else(|e| panic!("no `foxglove: serving` line ({e}): {said:?}"));
        said.push(l.clone());
        if l.starts_with("foxglove: serving") {
            let at = l.find("ws://").unwrap();
            break l[at..].split_whitespace().next().unwrap().to_string();
        }
    };
    (lines, reader, said, url)
}

/// Runs `dart ARGS --foxglove 127.0.0.1:0 --record LOG`, connects as soon as it serves,
/// subscribes to every advertised channel and reads until the server closes.
fn watch(args: &[&str], log: &str) -> Watched {
    let mut all = args.to_vec();
    all.extend(["--foxglove", "127.0.0.1:0", "--record", log]);
    let mut child = Command::new(env!("CARGO_BIN_EXE_dart"))
        .args(&all)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (lines, reader, mut said, url) = serving(&mut child);
    let mut req = url.as_str().into_client_request().unwrap();
    req.headers_mut()
        .insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, resp) = tungstenite::connect(req).unwrap();
    let addr = match ws.get_ref() {
        tungstenite::stream::MaybeTlsStream::Plain(s) => s.local_addr().unwrap().to_string(),
        _ => unreachable!("ws://"),
    };
    assert_eq!(
        resp.headers()["sec-websocket-protocol"],
        "foxglove.sdk.v1",
        "negotiated subprotocol"
    );
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    }
    // serverInfo, then the advertisement of every channel
    let mut channels: BTreeMap<u64, serde_json::Value> = BTreeMap::new();
    while channels.is_empty() {
        if let Message::Text(t) = ws.read().unwrap() {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise" {
                for c in v["channels"].as_array().unwrap() {
                    channels.insert(c["id"].as_u64().unwrap(), c.clone());
                }
            }
        }
    }
    let subs: Vec<serde_json::Value> = channels
        .keys()
        .enumerate()
        .map(|(i, id)| serde_json::json!({"id": i, "channelId": id}))
        .collect();
    let by_sub: Vec<String> = channels
        .values()
        .map(|c| c["topic"].as_str().unwrap().to_string())
        .collect();
    ws.send(Message::text(
        serde_json::json!({"op": "subscribe", "subscriptions": subs}).to_string(),
    ))
    .unwrap();
    // message data (opcode 1): subscription id u32, log time u64, payload
    let mut got: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    loop {
        match ws.read() {
            Ok(Message::Binary(b)) => {
                assert_eq!(b[0], 1, "message data opcode");
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap()) as usize;
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                got.entry(by_sub[sub].clone())
                    .or_default()
                    .push((t, b[13..].to_vec()));
            }
            Ok(Message::Close(_)) | Err(_) => break,
            Ok(_) => {}
        }
    }
    let mut out = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut out).unwrap();
    let status = child.wait().unwrap();
    reader.join().unwrap();
    said.extend(lines.try_iter());
    assert!(matches!(status.code(), Some(0 | 1)), "{status}: {said:?}");
    let summary = said
        .iter()
        .find(|l| l.starts_with("foxglove: served"))
        .unwrap_or_else(|| panic!("{said:?}"))
        .clone();
    Watched {
        channels,
        got,
        said,
        summary,
        out,
        addr,
    }
}

/// (offered, sent, dropped) of the client at `addr` in the `foxglove: served` line:
/// `...; client ADDR: offered O, sent S, dropped D...`.
fn client_counts(summary: &str, addr: &str) -> (u64, u64, u64) {
    let at = summary
        .find(&format!("client {addr}: "))
        .unwrap_or_else(|| panic!("no client {addr}: {summary}"));
    let n: Vec<u64> = summary[at..]
        .split(';')
        .next()
        .unwrap()
        .split(", ")
        .map(|f| {
            let f = f.trim_end_matches(|c: char| !c.is_ascii_digit());
            let f = f.split(" (").next().unwrap();
            f.rsplit(' ').next().unwrap().parse().unwrap()
        })
        .collect();
    (n[0], n[1], n[2])
}

/// Checks what a client received against the log of the same run: every wire
/// advertised with the log's schema; each received message is the log's message of that
/// wire at that time, in order, bit for bit; every wire that published while the client
/// listened was received. Returns the number of wire messages received.
fn matches_log(w: &Watched, log: &str) -> u64 {
    let (channels, got) = (&w.channels, &w.got);
    let (log_msgs, log_schemas) = read_log(log);
    // every wire of the graph is advertised with the log's schema, plus the overlay
    let advertised: BTreeMap<&str, &serde_json::Value> = channels
        .values()
        .map(|c| (c["topic"].as_str().unwrap(), c))
        .collect();
    for (topic, (name, text)) in &log_schemas {
        let c = advertised
            .get(topic.as_str())
            .unwrap_or_else(|| panic!("{topic} not advertised"));
        assert_eq!(c["encoding"], "cdr", "{topic}");
        assert_eq!(c["schemaEncoding"], "ros2msg", "{topic}");
        assert_eq!(c["schemaName"].as_str(), Some(name.as_str()), "{topic}");
        assert_eq!(c["schema"].as_str(), Some(text.as_str()), "{topic}");
    }

    // what arrived is what was recorded: each wire's messages, in order, bit for bit
    let first = got
        .iter()
        .filter(|(t, _)| t.as_str() != "/camera/overlay")
        .flat_map(|(_, v)| v.iter().map(|m| m.0))
        .min()
        .expect("no message received");
    let mut received = 0;
    for (topic, msgs) in got.iter().filter(|(t, _)| t.as_str() != "/camera/overlay") {
        let rec = &log_msgs[topic];
        let mut k = 0;
        for m in msgs {
            while k < rec.len() && rec[k] != *m {
                k += 1;
            }
            assert!(
                k < rec.len(),
                "{topic}: a message at {} ns that the log does not hold (or out of order)",
                m.0
            );
            received += 1;
        }
    }
    // every wire that published while the client listened was received
    for (topic, rec) in &log_msgs {
        if rec.iter().any(|m| m.0 > first + 300_000_000) {
            assert!(
                got.contains_key(topic),
                "{topic}: nothing received; got {:?}",
                got.keys()
            );
        }
    }
    received
}

/// The count in `foxglove: served N messages ...`.
fn served(summary: &str) -> u64 {
    summary
        .split_whitespace()
        .nth(2)
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{summary}"))
}

#[test]
fn a_live_client_receives_every_wire_of_a_simulated_mission() {
    let log = tmp("foxglove", "live.mcap");
    let log = log.to_str().unwrap().to_string();
    let w = watch(&["sim", "--duration", "3", "--seed", "2", "--json"], &log);
    assert!(
        w.said
            .iter()
            .any(|l| l.starts_with("foxglove: serving") && l.contains("and /camera/overlay")),
        "{:?}",
        w.said
    );
    let received = matches_log(&w, &log);
    assert_eq!(
        w.channels
            .values()
            .find(|c| c["topic"] == "/camera/overlay")
            .map(|c| c["schemaName"].clone()),
        Some("foxglove.CompressedImage".into())
    );
    assert!(w.got.len() >= 10, "{:?}", w.got.keys());
    // the overlay video: JPEG frames of the camera's size
    let frames = &w.got["/camera/overlay"];
    assert!(frames.len() >= 10, "{} frames", frames.len());
    for (_, f) in frames.iter().take(3) {
        let fields = protobuf_fields(f);
        assert_eq!(fields[&3], b"jpeg");
        assert_eq!(jpeg_size(&fields[&2]), (660, 660));
    }
    // the server says what it served (at least what this client received), and that
    // this client, which kept reading, was offered exactly what it received and lost
    // nothing: on stderr and in --json
    assert!(
        served(&w.summary) >= received,
        "{}: received {received}",
        w.summary
    );
    let all = received + frames.len() as u64;
    assert_eq!(
        client_counts(&w.summary, &w.addr),
        (all, all, 0),
        "{}",
        w.summary
    );
    // (overlay frames may be dropped before any client when the JPEG encoding falls
    // behind on a loaded machine: counted, and not this client's)
    assert!(!w.summary.contains("IT FELL BEHIND"), "{}", w.summary);
    let json: serde_json::Value = serde_json::from_str(&w.out).unwrap();
    let c = &json["live_view"]["clients"][0];
    assert_eq!(c["addr"], w.addr.as_str(), "{json}");
    assert_eq!(
        (&c["offered"], &c["sent"], &c["dropped"], &c["left_behind"]),
        (&all.into(), &all.into(), &0.into(), &false.into()),
        "{json}"
    );
    assert_eq!(json["live_view"]["clients"].as_array().unwrap().len(), 1);
    eprintln!(
        "{}; this client received {received} messages on {} wires and {} frames",
        w.summary,
        w.got.len() - 1,
        frames.len()
    );
    let _ = std::fs::remove_file(&log);
}

/// `dart run GRAPH --foxglove` in real time (normal scheduling): the wires reach the
/// client from the executor's observer as they reach the recorder.
#[test]
fn a_live_client_receives_every_wire_of_a_real_time_run() {
    let log = tmp("foxglove", "realtime.mcap");
    let log = log.to_str().unwrap().to_string();
    let w = watch(
        &["run", "sim_hover", "--duration", "3", "--rt-priority", "0"],
        &log,
    );
    assert!(
        w.said
            .iter()
            .any(|l| l.starts_with("ran 3.000 s in real time")),
        "{:?}",
        w.said
    );
    let received = matches_log(&w, &log);
    // the plant (1 kHz), the IMU, the estimator, the controller at least
    assert!(w.got.len() >= 6, "{:?}", w.got.keys());
    assert!(received > 1000, "{received}: {}", w.summary);
    assert!(served(&w.summary) >= received, "{}", w.summary);
    // offered exactly what it received (the wires and the overlay), none dropped
    let all: u64 = w.got.values().map(|v| v.len() as u64).sum();
    assert_eq!(
        client_counts(&w.summary, &w.addr),
        (all, all, 0),
        "{}",
        w.summary
    );
    let _ = std::fs::remove_file(&log);
}

/// A TCP connection to `url` (`ws://HOST:PORT`) whose receive buffer is 4 kB (set before
/// connecting, so that the window the server sees stays small): a client on a slow link.
fn slow_socket(url: &str) -> std::net::TcpStream {
    use std::os::fd::FromRawFd;
    let addr: std::net::SocketAddrV4 = url.trim_start_matches("ws://").parse().unwrap();
    // SAFETY: plain socket calls on a descriptor owned here; the sockaddr is initialised
    unsafe {
        let fd = libc::socket(libc::AF_INET, libc::SOCK_STREAM, 0);
        assert!(fd >= 0);
        let size: libc::c_int = 4096;
        let r = libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&size as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
        assert_eq!(r, 0);
        let sa = libc::sockaddr_in {
            sin_family: libc::AF_INET as libc::sa_family_t,
            sin_port: addr.port().to_be(),
            sin_addr: libc::in_addr {
                s_addr: u32::from(*addr.ip()).to_be(),
            },
            sin_zero: [0; 8],
        };
        let r = libc::connect(
            fd,
            (&sa as *const libc::sockaddr_in).cast(),
            std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t,
        );
        assert_eq!(r, 0, "connect {url}");
        std::net::TcpStream::from_raw_fd(fd)
    }
}

/// Peak resident memory of process `pid` so far (VmHWM), bytes.
fn peak_rss(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let l = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = l.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Connects to `url` on `stream`, subscribes to every advertised wire (not the overlay,
/// whose frames are not in the log) and returns the socket and (subscription id ->
/// topic).
fn subscribe_wires(
    url: &str,
    stream: std::net::TcpStream,
) -> (tungstenite::WebSocket<std::net::TcpStream>, Vec<String>) {
    let mut req = url.into_client_request().unwrap();
    req.headers_mut()
        .insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::client(req, stream).unwrap();
    ws.get_ref()
        .set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let mut topics: Vec<(u64, String)> = Vec::new();
    while topics.is_empty() {
        if let Message::Text(t) = ws.read().unwrap() {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise" {
                topics.extend(
                    v["channels"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .filter(|c| c["topic"] != "/camera/overlay")
                        .map(|c| {
                            (
                                c["id"].as_u64().unwrap(),
                                c["topic"].as_str().unwrap().to_string(),
                            )
                        }),
                );
            }
        }
    }
    let subs: Vec<serde_json::Value> = topics
        .iter()
        .enumerate()
        .map(|(i, (id, _))| serde_json::json!({"id": i, "channelId": id}))
        .collect();
    ws.send(Message::text(
        serde_json::json!({"op": "subscribe", "subscriptions": subs}).to_string(),
    ))
    .unwrap();
    (ws, topics.into_iter().map(|(_, t)| t).collect())
}

/// Reads message data until the server closes (or the connection ends, possibly in
/// the middle of a message, which then is not received).
fn read_all(
    ws: &mut tungstenite::WebSocket<std::net::TcpStream>,
    topics: &[String],
) -> Vec<Received> {
    let mut got = Vec::new();
    loop {
        match ws.read() {
            Ok(Message::Binary(b)) => {
                assert_eq!(b[0], 1, "message data opcode");
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap()) as usize;
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                got.push((topics[sub].clone(), t, b[13..].to_vec()));
            }
            Ok(Message::Close(_)) | Err(_) => break,
            Ok(_) => {}
        }
    }
    got
}

/// What a client subscribed to every wire should have been offered: every message of
/// the log from the first one it received on (a client's queue keeps the oldest and
/// drops the newest, so its first message is never dropped). Also checks that what it
/// received is a part of the log, in the log's order.
fn expected(log: &[Received], got: &[Received]) -> u64 {
    let first = got.first().expect("the client received nothing");
    let start = log
        .iter()
        .position(|m| m == first)
        .expect("the first message received is not in the log");
    let mut k = start;
    for m in got {
        while k < log.len() && log[k] != *m {
            k += 1;
        }
        assert!(
            k < log.len(),
            "{} at {} ns: not in the log, or out of order",
            m.0,
            m.1
        );
    }
    (log.len() - start) as u64
}

/// Two clients during a real-time mission with the overlay video, both subscribed to
/// every wire: one reads everything, the other stops reading after it subscribed (a
/// 4 kB receive buffer) and reads what is left only after the run. The run counts what
/// each lost, exactly: the slow one's count equals the messages published on its
/// channels from its subscription on (the log's) less what it finally received, the
/// fast one's is zero and it received all of them. The run does not wait for the slow
/// one (its own verdict: nothing lost between the real-time threads and the observers,
/// the log replays as the run says it should), memory stays bounded, and the end of the
/// run names the slow client as left behind.
#[test]
fn a_client_that_stops_reading_loses_messages_counted_exactly_and_the_run_does_not_wait() {
    let log = tmp("foxglove", "slow.mcap");
    let log = log.to_str().unwrap().to_string();
    let mut child = Command::new(env!("CARGO_BIN_EXE_dart"))
        .args([
            "sim",
            "--realtime",
            "--duration",
            "6",
            "--seed",
            "3",
            "--rt-priority",
            "0",
            "--foxglove",
            "127.0.0.1:0",
            "--record",
            &log,
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let (lines, reader, mut said, url) = serving(&mut child);
    // the fast client reads in a thread of its own
    let fast = {
        let url = url.clone();
        std::thread::spawn(move || {
            let addr = url.trim_start_matches("ws://");
            let (mut ws, topics) =
                subscribe_wires(&url, std::net::TcpStream::connect(addr).unwrap());
            let me = ws.get_ref().local_addr().unwrap().to_string();
            (me, read_all(&mut ws, &topics))
        })
    };
    let (mut ws, topics) = subscribe_wires(&url, slow_socket(&url));
    let slow_addr = ws.get_ref().local_addr().unwrap().to_string();
    // read nothing while the mission flies; watch the process's memory. The run must
    // end by itself (it once waited for this client forever at its end); the bound only
    // turns such a hang into a failure
    let mut peak = 0;
    let started = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if started.elapsed() > Duration::from_secs(300) {
            let _ = child.kill();
            panic!("the run did not end with a client that does not read: {said:?}");
        }
        peak = peak.max(peak_rss(pid).unwrap_or(0));
        std::thread::sleep(Duration::from_millis(50));
    };
    // then what is left in the buffers, until the connection ends
    let slow = read_all(&mut ws, &topics);
    let (fast_addr, fast) = fast.join().unwrap();
    reader.join().unwrap();
    said.extend(lines.try_iter());
    let all = said.join("\n");
    assert!(matches!(status.code(), Some(0 | 1)), "{status}: {all}");
    let summary = said
        .iter()
        .find(|l| l.starts_with("foxglove: served"))
        .unwrap_or_else(|| panic!("{all}"));
    // nothing was dropped before the clients' queues (else the log could not say what
    // each client was offered)
    assert!(
        !summary.contains("before any client") || summary.contains("DROPPED 0 messages"),
        "{summary}"
    );
    let seq = log_sequence(&log);
    // the slow client missed messages, and the run counted them exactly
    let (offered, sent, dropped) = client_counts(summary, &slow_addr);
    let want = expected(&seq, &slow);
    assert_eq!(offered, want, "{summary}");
    assert_eq!(sent, slow.len() as u64, "{summary}");
    assert_eq!(dropped, want - slow.len() as u64, "{summary}");
    assert!(dropped > 0, "the slow client lost nothing: {summary}");
    assert!(!summary.contains("none dropped"), "{summary}");
    // and the run did not wait for it at the end
    assert!(
        summary.contains(&format!("client {slow_addr}: offered {offered}, sent {sent}, dropped {dropped} (IT FELL BEHIND, and did not take the rest within 3 s of the end: left behind)")),
        "{summary}"
    );
    // the fast client lost nothing
    let want_fast = expected(&seq, &fast);
    assert_eq!(fast.len() as u64, want_fast, "{summary}");
    assert_eq!(
        client_counts(summary, &fast_addr),
        (want_fast, want_fast, 0),
        "{summary}"
    );
    // the real-time side did not wait for either: the log replays, and bit for bit when
    // the run says it is reproducible. On a loaded machine the caller thread (the
    // recorder's and the live view's) may fall behind the rate threads and the run then
    // says RECORDING INCOMPLETE: both observers missed the same messages (the counts
    // above still hold against the log), and the rate threads still never waited
    let incomplete = all.contains("RECORDING INCOMPLETE");
    if incomplete {
        eprintln!("the run says its recording is incomplete (a loaded machine)");
    }
    let (code, out, err) = common::dart(&["replay", &log]);
    if all.contains("reproducible: every deadline met") && !incomplete {
        assert_eq!(code, 0, "{out}{err}");
        assert!(out.contains("replay ok"), "{out}");
    } else {
        assert!(matches!(code, 0 | 1), "{out}{err}");
    }
    // bounded: the live view's queue (64 MB), 32 MB per client, the rest of the run
    assert!(peak > 0 && peak < 768 << 20, "peak RSS {} MB", peak >> 20);
    eprintln!(
        "{summary}; the slow client received {}, the fast one {}; peak RSS {} MB",
        slow.len(),
        fast.len(),
        peak >> 20
    );
    let _ = std::fs::remove_file(&log);
}
