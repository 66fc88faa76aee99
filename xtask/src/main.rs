//! `cargo xtask`: what a fresh Debian machine with only the Rust toolchain needs.
//!
//! * `cargo xtask setup`: installs the system packages the build needs (apt-get),
//!   skipping those already installed.
//! * `cargo xtask sim [ARGS...]`: setup, then the main job: `dart sim ARGS` in release mode.
//! * `cargo xtask test [ARGS...]`: setup, then the whole test suite.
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
];

fn installed(pkg: &str) -> bool {
    Command::new("dpkg-query")
        .args(["-W", "-f=${Status}", pkg])
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains("install ok installed"))
}

fn setup() -> Result<(), String> {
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
        Some("sim") => setup().and_then(|_| {
            let mut a = vec!["run", "--release", "--quiet", "-p", "dart", "--", "sim"];
            a.extend(&rest);
            cargo(&a)
        }),
        Some("test") => setup().and_then(|_| {
            let mut a = vec!["test", "--workspace", "--profile", "ci"];
            a.extend(&rest);
            cargo(&a)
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
