//! Helpers shared by the end-to-end tests of the `dart` binary.
#![allow(dead_code)]

use std::process::Command;

/// Runs `dart ARGS`: (exit code, stdout, stderr).
pub fn dart(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_dart"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Runs `dart ARGS` with environment changes (`None`: unset): (code, stdout, stderr).
pub fn dart_env(args: &[&str], env: &[(&str, Option<&str>)]) -> (i32, String, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dart"));
    c.args(args);
    for (k, v) in env {
        match v {
            Some(v) => c.env(k, v),
            None => c.env_remove(k),
        };
    }
    let out = c.output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A path in a per-process temporary directory named after `suite`.
pub fn tmp(suite: &str, name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("dart-{suite}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Runs `dart sim ARGS --json`: (exit code, the summary).
pub fn sim_json(args: &[&str]) -> (i32, serde_json::Value) {
    let mut all = vec!["sim"];
    all.extend_from_slice(args);
    all.push("--json");
    let (code, out, err) = dart(&all);
    let v = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}\n{err}"));
    (code, v)
}

/// The number at `path` in a JSON value.
pub fn json_f64(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64().unwrap_or_else(|| panic!("{path:?} in {v}"))
}

/// Runs `dart ARGS` as a test of hostile input must: under an address-space limit of
/// `mem_bytes` (RLIMIT_AS: a regression that reads `/dev/zero` into memory fails
/// with an allocation error instead of eating the machine's RAM) and killed after
/// `secs` seconds (coreutils `timeout`, status 124). (code, stdout, stderr); a child
/// killed by a signal gives 128 + the signal, which no test accepts.
pub fn dart_bounded(args: &[&str], mem_bytes: u64, secs: u32) -> (i32, String, String) {
    use std::os::unix::process::CommandExt;
    let mut c = Command::new("timeout");
    c.args(["-s", "KILL", &secs.to_string(), env!("CARGO_BIN_EXE_dart")])
        .args(args);
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        c.pre_exec(move || {
            let lim = libc::rlimit {
                rlim_cur: mem_bytes,
                rlim_max: mem_bytes,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = c.output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Address space of a hostile-input child: 4 GiB (the binary maps about 1 GiB).
pub const HOSTILE_MEM: u64 = 4 << 30;

/// Creates a FIFO at `path`.
pub fn mkfifo(path: &std::path::Path) {
    let c = std::ffi::CString::new(path.to_str().unwrap()).unwrap();
    let _ = std::fs::remove_file(path);
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
}

/// Writes a binary PGM of `w x h` pixels of grey `v`.
pub fn write_pgm(path: &std::path::Path, w: usize, h: usize, v: u8) {
    let mut b = format!("P5\n{w} {h}\n255\n").into_bytes();
    b.resize(b.len() + w * h, v);
    std::fs::write(path, b).unwrap();
}

/// The publications of `topic` in a log, decoded: (publication tick, value). A channel
/// may be declared under more than one id (a merged log): any id of the name counts.
pub fn series<T: dart_framework::msg::Fields + Default>(
    log: &dart_framework::record::Log,
    topic: &str,
) -> Vec<(u64, T)> {
    let ids: Vec<usize> = (0..log.topics.len())
        .filter(|&i| log.topics[i] == topic)
        .collect();
    assert!(!ids.is_empty(), "no topic {topic} in {:?}", log.topics);
    log.messages
        .iter()
        .filter(|m| ids.contains(&m.topic))
        .map(|m| {
            let mut v = T::default();
            dart_framework::msg::cdr::decode(&m.bytes, &mut v).unwrap();
            (m.tick, v)
        })
        .collect()
}

/// A UDP port free on loopback now (the OS's pick).
pub fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A log's publications per topic: (tick, CDR bytes), in order.
pub type Topics = std::collections::BTreeMap<String, Vec<(u64, Vec<u8>)>>;

/// Per topic: (time as tick * (ref base / log base), bytes), in order: logs of two bases
/// compared on one time axis.
pub fn by_topic(log: &dart_framework::record::Log, ref_base: u64) -> Topics {
    assert_eq!(ref_base % log.base_hz, 0);
    let scale = ref_base / log.base_hz;
    let mut m = Topics::new();
    for msg in &log.messages {
        m.entry(log.topics[msg.topic].clone())
            .or_default()
            .push((msg.tick * scale, msg.bytes.clone()));
    }
    m
}
