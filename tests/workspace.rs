//! Facts about the workspace that no compiler checks: the declared minimum Rust
//! version is the real one.

use serde_json::Value;

/// `cargo metadata` of the workspace for this host (offline, from Cargo.lock).
fn metadata() -> Value {
    let cargo = env!("CARGO");
    let host = std::process::Command::new("rustc")
        .arg("-vV")
        .output()
        .ok()
        .and_then(|o| {
            String::from_utf8_lossy(&o.stdout)
                .lines()
                .find_map(|l| l.strip_prefix("host: ").map(str::to_string))
        })
        .expect("rustc -vV gives the host triple");
    let out = std::process::Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--locked", "--offline"])
        .args(["--filter-platform", &host])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn version(s: &str) -> (u32, u32, u32) {
    let mut p = s.split('.').map(|x| x.parse::<u32>().unwrap());
    (
        p.next().unwrap(),
        p.next().unwrap_or(0),
        p.next().unwrap_or(0),
    )
}

/// The workspace's `rust-version` is the highest one its dependencies declare (a lower
/// one is a promise the build breaks: `opencv` 0.101 and `mavlink` 0.21 need 1.88,
/// `iceoryx2` 0.10 1.89), and every member package inherits it, so that cargo refuses
/// an older toolchain with that message and clippy's `incompatible_msrv` checks our
/// own use of the standard library against it.
#[test]
fn rust_version_is_the_highest_of_the_dependencies() {
    let m = metadata();
    let members: Vec<&str> = m["workspace_members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let resolved: Vec<&str> = m["resolve"]["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["id"].as_str().unwrap())
        .collect();
    let packages = m["packages"].as_array().unwrap();
    let mut ours = vec![];
    let mut highest: Option<((u32, u32, u32), String)> = None;
    for p in packages {
        let id = p["id"].as_str().unwrap();
        let rv = p["rust_version"].as_str();
        let name = format!("{} {}", p["name"].as_str().unwrap(), p["version"]);
        if members.contains(&id) {
            ours.push((name, rv.map(version)));
        } else if let Some(rv) = rv.filter(|_| resolved.contains(&id)) {
            let v = version(rv);
            if highest.as_ref().is_none_or(|(h, _)| v > *h) {
                highest = Some((v, name));
            }
        }
    }
    let (need, by) = highest.expect("dependencies declare rust-version");
    assert!(ours.len() >= 8, "{ours:?}");
    for (name, rv) in &ours {
        assert_eq!(
            *rv,
            Some(need),
            "{name} declares rust-version {rv:?}; the dependencies need {need:?} ({by}): set \
             `rust-version` of [workspace.package] to it and `rust-version.workspace = true` \
             in every member"
        );
    }
}
