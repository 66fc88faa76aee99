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
