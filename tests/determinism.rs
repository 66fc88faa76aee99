//! Bit-exact replay on every machine (docs/determinism.md): a mission recorded with
//! glibc's FMA variants of `sin`, `exp`, `atan2`, ... replays bit for bit with them
//! switched off (`GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2_Usable,-FMA_Usable,-AVX2,-FMA`,
//! the spelling of glibc < 2.33 and of 2.33+), and with OpenCV's SIMD dispatch limited
//! to its SSE2 baseline (`OPENCV_CPU_DISABLE`): the modelled gate mission (Rust only)
//! and the rendered one (the AprilTag and OpenCV C libraries in the loop). A log whose
//! platform record says another machine replays with the detector's recorded outputs
//! fed, and says so.

mod common;
use common::{dart, dart_env, tmp};

/// glibc's libm without its FMA and AVX2 variants.
const NO_FMA: &str = "glibc.cpu.hwcaps=-AVX2_Usable,-FMA_Usable,-AVX2,-FMA";
/// OpenCV 4.6's run-time dispatch down to the baseline it was built for (SSE2).
const OPENCV_BASELINE: &str = "AVX512-SKX,AVX512-COMMON,AVX512F,AVX512BW,AVX512CD,AVX512DQ,\
                               AVX512VL,AVX2,FMA3,AVX,FP16,POPCNT,SSE4.2,SSE4.1,SSSE3";

/// The child half of [`the_tunable_changes_what_glibc_computes`]: prints the bits of
/// glibc's `sin`, `exp` and `atan2` at k/1000, k = 1..4000 (among them sin(0.259),
/// exp(0.529) and atan2(2.851, 1), which differ between glibc 2.36's FMA and plain
/// variants). Run in a process of its own because glibc reads GLIBC_TUNABLES at start.
#[test]
#[ignore = "run as a child process by the_tunable_changes_what_glibc_computes"]
fn glibc_probe_child() {
    // glibc's own functions, whatever this executable defines (dlsym on libm's handle)
    // SAFETY: dlopen/dlsym of libm's public functions, called with their C signatures.
    let (sin, exp, atan2) = unsafe {
        let h = libc::dlopen(c"libm.so.6".as_ptr(), libc::RTLD_NOW);
        assert!(!h.is_null(), "no libm.so.6");
        let f = |n: &std::ffi::CStr| libc::dlsym(h, n.as_ptr());
        let (s, e, a) = (f(c"sin"), f(c"exp"), f(c"atan2"));
        assert!(!s.is_null() && !e.is_null() && !a.is_null());
        (
            std::mem::transmute::<*mut libc::c_void, extern "C" fn(f64) -> f64>(s),
            std::mem::transmute::<*mut libc::c_void, extern "C" fn(f64) -> f64>(e),
            std::mem::transmute::<*mut libc::c_void, extern "C" fn(f64, f64) -> f64>(a),
        )
    };
    // (a line of its own: the harness prints "test NAME ... " before the output)
    let mut out = String::from("\n");
    for k in 1..=4000 {
        let x = f64::from(k) * 0.001;
        out += &format!(
            "probe {k} {:016x} {:016x} {:016x}\n",
            sin(x).to_bits(),
            exp(x).to_bits(),
            atan2(x, 1.0).to_bits()
        );
    }
    print!("{out}");
}

/// Runs the probe child, with or without the tunable: its `probe` lines.
fn probe(tunable: bool) -> Vec<String> {
    let mut c = std::process::Command::new(std::env::current_exe().unwrap());
    c.args([
        "--ignored",
        "--exact",
        "glibc_probe_child",
        "--nocapture",
        "--test-threads=1",
    ]);
    if tunable {
        c.env("GLIBC_TUNABLES", NO_FMA);
    } else {
        c.env_remove("GLIBC_TUNABLES");
    }
    let out = c.output().unwrap();
    assert!(out.status.success(), "{out:?}");
    let lines: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.starts_with("probe "))
        .map(str::to_string)
        .collect();
    assert_eq!(lines.len(), 4000);
    lines
}

/// The replay tests below are only a test of FMA independence if the tunable changes
/// glibc's choice on this machine: on a CPU with FMA, some results differ.
#[test]
fn the_tunable_changes_what_glibc_computes() {
    let (a, b) = (probe(false), probe(true));
    let differ: Vec<&String> = a
        .iter()
        .zip(&b)
        .filter(|(x, y)| x != y)
        .map(|p| p.0)
        .collect();
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("fma") && std::arch::is_x86_feature_detected!("avx2") {
        assert!(
            !differ.is_empty(),
            "GLIBC_TUNABLES={NO_FMA} changed none of 12000 results of sin/exp/atan2 on a \
             CPU with FMA: glibc ignores the tunable, so the replays below prove nothing"
        );
        eprintln!(
            "{} of 4000 arguments give other bits of sin, exp or atan2 with {NO_FMA}, \
             the first: {}",
            differ.len(),
            differ[0]
        );
        return;
    }
    eprintln!(
        "this CPU has no FMA/AVX2: glibc already uses its plain variants, the tunable \
         changes nothing ({} differences); the replays below check the same dispatch",
        differ.len()
    );
}

fn record(name: &str, args: &[&str]) -> String {
    let log = tmp("determinism", name).to_string_lossy().into_owned();
    let mut all = vec!["sim"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--record", &log]);
    let (code, out, err) = dart(&all);
    assert!(code == 0 || code == 1, "{code}: {out}{err}");
    log
}

/// Replays `log` under `env`: asserts a bit-exact replay on the recording platform.
fn replays_bit_for_bit(log: &str, env: &[(&str, Option<&str>)]) -> String {
    let (code, out, err) = dart_env(&["replay", log], env);
    assert_eq!(code, 0, "{env:?}: {out}{err}");
    assert!(out.contains("replay ok"), "{out}");
    assert!(
        !out.contains("another platform"),
        "the platform must be the recording one, so that every block is compared: {out}"
    );
    out
}

/// The whole mission (about 47 s): with nalgebra on the platform's libm and no
/// interposition, the first divergence under the tunable is at 19.6 s (`fc.motors`).
#[test]
fn modelled_gate_mission_replays_without_fma() {
    let log = record("modelled.mcap", &[]);
    replays_bit_for_bit(&log, &[("GLIBC_TUNABLES", Some(NO_FMA))]);
    let _ = std::fs::remove_file(&log);
}

#[test]
fn rendered_gate_mission_replays_without_fma_and_without_opencv_dispatch() {
    let log = record(
        "rendered.mcap",
        &["--vision", "rendered", "--duration", "6"],
    );
    let out = replays_bit_for_bit(&log, &[("GLIBC_TUNABLES", Some(NO_FMA))]);
    // the detector ran (6 s at 30 Hz) and was compared
    let compared: u64 = out
        .split_whitespace()
        .nth(2)
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(compared > 10_000, "{out}");
    replays_bit_for_bit(
        &log,
        &[
            ("GLIBC_TUNABLES", Some(NO_FMA)),
            ("OPENCV_CPU_DISABLE", Some(OPENCV_BASELINE)),
        ],
    );
    // and as if recorded on the drone: the detector is fed, the rest compared
    let fake = tmp("determinism", "rendered_on_aarch64.mcap");
    std::fs::write(
        &fake,
        with_platform_arch(&std::fs::read(&log).unwrap(), "aarch64"),
    )
    .unwrap();
    let (code, out, err) = dart(&["replay", &fake.to_string_lossy()]);
    eprintln!("{out}");
    assert_eq!(code, 0, "{out}{err}");
    assert!(
        out.contains("recorded on another platform: architecture aarch64 (here "),
        "{out}"
    );
    assert!(
        out.contains(
            "not portable, so fed from the log instead of re-executed: detector (marker_detector)"
        ),
        "{out}"
    );
    assert!(out.contains("replay ok"), "{out}");
    // 6 s of 660x660 frames: about 60 MB each
    let _ = std::fs::remove_file(&log);
    let _ = std::fs::remove_file(&fake);
}

/// A copy of an MCAP log with the `arch` of its `dart.platform` record replaced.
fn with_platform_arch(log: &[u8], arch: &str) -> Vec<u8> {
    let summary = mcap::read::Summary::read(log).unwrap().unwrap();
    let mut w = mcap::WriteOptions::new()
        .profile("dart")
        .create(std::io::Cursor::new(Vec::new()))
        .unwrap();
    // every schema and channel with its id (also those without messages), then the
    // messages as they were
    let mut schemas: Vec<_> = summary.schemas.values().collect();
    schemas.sort_by_key(|s| s.id);
    for sc in schemas {
        w.add_schema_with_id(sc.id, &sc.name, &sc.encoding, &sc.data)
            .unwrap();
    }
    let mut channels: Vec<_> = summary.channels.values().collect();
    channels.sort_by_key(|c| c.id);
    for c in channels {
        let schema = c.schema.as_ref().map_or(0, |s| s.id);
        w.add_channel_with_id(c.id, schema, &c.topic, &c.message_encoding, &c.metadata)
            .unwrap();
    }
    for m in mcap::MessageStream::new(log).unwrap() {
        let m = m.unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: m.channel.id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, &m.data).unwrap();
    }
    let mut found = false;
    for index in &summary.metadata_indexes {
        let mut md = mcap::read::metadata(log, index).unwrap();
        if md.name == "dart.platform" {
            md.metadata.insert("arch".into(), arch.into());
            found = true;
        }
        w.write_metadata(&md).unwrap();
    }
    assert!(found, "no dart.platform record");
    w.finish().unwrap();
    w.into_inner().into_inner()
}
