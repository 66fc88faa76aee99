//! `cargo xtask`: what a fresh Debian machine with only the Rust toolchain needs.
//!
//! * `cargo xtask setup`: installs the system packages the build needs (apt-get),
//!   skipping those already installed, and the Python packages of the tests
//!   (`target/py-tools`, a virtual environment).
//! * `cargo xtask sim [ARGS...]`: the system packages, then the main job: `dart sim ARGS`
//!   in release mode.
//! * `cargo xtask test [ARGS...]`: setup, then the whole test suite, with `DART_PYTHON`
//!   naming `target/py-tools`'s Python so that the ROS 2 decoder test runs (it skips
//!   without one only when nothing asked for it).
//! * `cargo xtask docs`: rewrites the generated port and parameter tables of docs/*.md
//!   from the registry (`tests/docs.rs` with `DART_BLESS_DOCS=1`; without it the test
//!   fails when a table differs).

use std::process::{Command, ExitCode};

/// Debian packages the workspace needs to build and test.
// xvfb: the live-window tests of the display sink (`--windows`) run on a private Xvfb
const PACKAGES: &[&str] = &[
    "libopencv-dev",
    "clang",
    "libclang-dev",
    "libapriltag-dev",
    "xvfb",
    // the camera driver's tests: GStreamer `videotestsrc` (OpenCV's GStreamer backend is
    // compiled in, but the element lives in plugins-base, which libopencv-dev does not pull)
    "gstreamer1.0-plugins-base",
    // `python3 -m venv` for PY_PACKAGES with Debian's python3
    "python3-venv",
];

/// Python packages of the tests, installed into `target/py-tools` (a venv):
/// `tests/ros2_decoder.rs` decodes recorded logs with the reference ROS 2 decoder.
const PY_PACKAGES: &[&str] = &["mcap==1.6.0", "mcap-ros2-support==0.6.0"];

/// Creates `target/py-tools` with PY_PACKAGES unless it already has them.
/// `target/py-tools` of the workspace (xtask lives in `WORKSPACE/xtask`).
fn py_tools() -> std::path::PathBuf {
    let xtask = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    xtask.parent().unwrap_or(xtask).join("target/py-tools")
}

fn python_tools() -> Result<(), String> {
    let venv = py_tools();
    let py = venv.join("bin/python3");
    let ready = Command::new(&py)
        .args(["-c", "import mcap, mcap_ros2.decoder"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ready {
        return Ok(());
    }
    eprintln!(
        "xtask: installing {} into {}",
        PY_PACKAGES.join(" "),
        venv.display()
    );
    let run = |prog: &std::path::Path, args: &[&str]| -> Result<(), String> {
        let st = Command::new(prog)
            .args(args)
            .status()
            .map_err(|e| format!("{}: {e}", prog.display()))?;
        if st.success() {
            Ok(())
        } else {
            Err(format!(
                "`{} {}` failed: {st}",
                prog.display(),
                args.join(" ")
            ))
        }
    };
    let venv_s = venv.to_str().ok_or("non-UTF-8 target path")?;
    run("python3".as_ref(), &["-m", "venv", venv_s])?;
    let mut args = vec!["-m", "pip", "install", "-q", "--disable-pip-version-check"];
    args.extend(PY_PACKAGES);
    run(&py, &args)
}

fn installed(pkg: &str) -> bool {
    Command::new("dpkg-query")
        .args(["-W", "-f=${Status}", pkg])
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains("install ok installed"))
}

fn setup() -> Result<(), String> {
    system_packages()?;
    python_tools()
}

fn system_packages() -> Result<(), String> {
    let missing: Vec<&str> = PACKAGES.iter().copied().filter(|p| !installed(p)).collect();
    if missing.is_empty() {
        return Ok(());
    }
    eprintln!("xtask: installing {}", missing.join(" "));
    let sudo = !is_root();
    let run = |args: &[&str]| -> Result<(), String> {
        let (prog, rest) = if sudo {
            ("sudo", args)
        } else {
            (args[0], &args[1..])
        };
        let mut cmd = Command::new(prog);
        cmd.args(rest).env("DEBIAN_FRONTEND", "noninteractive");
        let st = cmd.status().map_err(|e| format!("{prog}: {e}"))?;
        if st.success() {
            Ok(())
        } else {
            Err(format!("`{}` failed: {st}", args.join(" ")))
        }
    };
    run(&["apt-get", "update", "-qq"])?;
    let mut args = vec!["apt-get", "install", "-y", "-qq", "--no-install-recommends"];
    args.extend(&missing);
    run(&args)
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

fn cargo(args: &[&str]) -> Result<ExitCode, String> {
    cargo_env(args, &[])
}

fn cargo_env(args: &[&str], env: &[(&str, &str)]) -> Result<ExitCode, String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let st = Command::new(&cargo)
        .args(args)
        .envs(env.iter().copied())
        .status()
        .map_err(|e| format!("{cargo}: {e}"))?;
    Ok(if st.success() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(st.code().unwrap_or(1) as u8)
    })
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let rest: Vec<&str> = args.iter().skip(1).map(String::as_str).collect();
    let result = match args.first().map(String::as_str) {
        Some("setup") => setup().map(|_| ExitCode::SUCCESS),
        Some("sim") => system_packages().and_then(|_| {
            let mut a = vec!["run", "--release", "--quiet", "-p", "dart", "--", "sim"];
            a.extend(&rest);
            cargo(&a)
        }),
        Some("test") => setup().and_then(|_| {
            let mut a = vec!["test", "--workspace", "--profile", "ci"];
            a.extend(&rest);
            // the decoder test must run, not skip: name the Python setup prepared
            let py = py_tools().join("bin/python3");
            let py = py.to_str().ok_or("non-UTF-8 target path")?;
            cargo_env(&a, &[("DART_PYTHON", py)])
        }),
        Some("docs") => cargo_env(
            &["test", "-p", "dart", "--test", "docs"],
            &[("DART_BLESS_DOCS", "1")],
        ),
        _ => Err("usage: cargo xtask setup | sim [ARGS...] | test [ARGS...] | docs".into()),
    };
    result.unwrap_or_else(|e| {
        eprintln!("xtask: {e}");
        ExitCode::FAILURE
    })
}
