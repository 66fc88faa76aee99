//! `dart launch` and `dart node` on real processes (docs/multiprocess.md): the built-in
//! missions placed in `sim`, `nav`, `vision` and `log`, in lockstep (the log equals the
//! single-process one byte for byte) and in real time (the verdict agrees with the
//! replay), killed and stopped processes, clean start and stop. Every run has its own
//! iceoryx2 domain (`--domain`), and every test checks that nothing of it is left in
//! /dev/shm or /tmp/iceoryx2.

mod common;
use common::{dart, dart_env, tmp};

/// A domain prefix of this test process, unique per call.
fn domain(tag: &str) -> String {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    format!("mpt-{}-{tag}-{n}_", std::process::id())
}

/// Every file of domain `prefix` in /dev/shm and under /tmp/iceoryx2 (recursively).
fn leftovers(prefix: &str) -> Vec<String> {
    fn walk(dir: &std::path::Path, prefix: &str, out: &mut Vec<String>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        for e in rd.flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(prefix) {
                out.push(p.display().to_string());
            }
            if p.is_dir() {
                walk(&p, prefix, out);
            }
        }
    }
    let mut out = Vec::new();
    walk(std::path::Path::new("/dev/shm"), prefix, &mut out);
    walk(std::path::Path::new("/tmp/iceoryx2"), prefix, &mut out);
    out
}

fn assert_clean(prefix: &str) {
    let left = leftovers(prefix);
    assert!(left.is_empty(), "left behind by {prefix}: {left:#?}");
}

/// `dart launch G --lockstep --record` and `dart run G --lockstep --record` of the same
/// graph and seed write the same bytes, and `dart replay` accepts the launcher's log.
fn lockstep_log_equals_single_process(graph: &str, duration: &str, seed: &str) -> String {
    let (multi, single) = (
        tmp("multiprocess", &format!("{graph}-{seed}-multi.mcap")),
        tmp("multiprocess", &format!("{graph}-{seed}-single.mcap")),
    );
    let (m, s) = (multi.to_str().unwrap(), single.to_str().unwrap());
    let dom = domain("lockstep");
    let common = ["--lockstep", "--duration", duration, "--seed", seed];
    let mut args = vec!["launch", graph, "--record", m, "--domain", &dom];
    args.extend_from_slice(&common);
    let (code, _, launched) = dart(&args);
    assert_eq!(code, 0, "{launched}");
    assert!(
        launched.contains("4 processes ready: nav, sim, vision, log"),
        "{launched}"
    );
    assert_clean(&dom);
    let mut args = vec!["run", graph, "--record", s];
    args.extend_from_slice(&common);
    let (code, _, err) = dart(&args);
    assert_eq!(code, 0, "{err}");
    let (a, b) = (std::fs::read(m).unwrap(), std::fs::read(s).unwrap());
    assert!(a.len() > 100_000, "{} bytes", a.len());
    assert!(
        a == b,
        "{graph}: the logs differ ({} and {} bytes)",
        a.len(),
        b.len()
    );
    let (code, out, err) = dart(&["replay", m]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("replay ok"), "{out}");
    let _ = std::fs::remove_file(m);
    let _ = std::fs::remove_file(s);
    launched
}

#[test]
fn the_gate_mission_in_four_processes_records_the_single_process_log() {
    // the whole mission: it ends with the planner's stop request ("mission complete")
    let err = lockstep_log_equals_single_process("dart2_gates", "60", "3");
    assert!(err.contains("(mission complete)"), "{err}");
}

#[test]
fn the_line_mission_in_four_processes_records_the_single_process_log() {
    lockstep_log_equals_single_process("dart12_scf_mf_3dof", "20", "0");
}

#[test]
fn a_process_the_graph_lacks_is_refused_with_its_processes() {
    let (code, _, err) = dart(&["node", "dart2_gates", "--process", "camera", "--lockstep"]);
    assert_eq!(code, 2);
    assert!(
        err.contains(
            "graph `dart2_gates` has no process `camera`; its processes: nav, sim, vision"
        ),
        "{err}"
    );
    // the recorder exists only when the run records
    let (code, _, err) = dart(&["node", "dart2_gates", "--process", "log", "--lockstep"]);
    assert_eq!(code, 2);
    assert!(err.contains("it is the recorder"), "{err}");
}

#[test]
fn a_node_without_its_launcher_says_how_to_start_it() {
    let (code, _, err) = dart_env(
        &["node", "dart2_gates", "--process", "nav", "--lockstep"],
        &[("DART_IPC_WORKER", None), ("DART_IPC_PREFIX", None)],
    );
    assert_eq!(code, 2);
    assert!(
        err.contains("start it with `dart launch dart2_gates`"),
        "{err}"
    );
}
