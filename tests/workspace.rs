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

/// The modules a source file names through `crate::NAME` (and, at the top of a crate,
/// `super::NAME` from a sub-module file); comments (doc links) and test code (from
/// `#[cfg(test)]` on) left out.
fn names_used(text: &str, prefixes: &[&str]) -> Vec<String> {
    let code: String = text
        .split("#[cfg(test)]")
        .next()
        .unwrap_or("")
        .lines()
        .map(|l| format!("{}\n", l.split("//").next().unwrap_or("")))
        .collect();
    let mut out = Vec::new();
    for prefix in prefixes {
        for (at, _) in code.match_indices(prefix) {
            let rest = &code[at + prefix.len()..];
            // `crate::a::b`, `crate::{a, b::c}`
            let inner = match rest.strip_prefix('{') {
                Some(r) => &r[..r.find('}').unwrap_or(r.len())],
                None => rest,
            };
            let items: Vec<&str> = if rest.starts_with('{') {
                inner.split(',').collect()
            } else {
                vec![inner]
            };
            for item in items {
                let name: String = item
                    .trim_start()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() {
                    out.push(name);
                }
            }
        }
    }
    out
}

/// The top-level modules of the crate rooted at `src` and the modules each one names:
/// `src/a.rs` and `src/a/*.rs` are module `a`.
fn module_graph(src: &std::path::Path) -> std::collections::BTreeMap<String, Vec<String>> {
    let mut graph = std::collections::BTreeMap::<String, Vec<String>>::new();
    let mut add = |module: String, text: &str, prefixes: &[&str]| {
        graph.entry(module.clone()).or_default().extend(
            names_used(text, prefixes)
                .into_iter()
                .filter(|n| *n != module),
        );
    };
    for e in std::fs::read_dir(src).unwrap() {
        let p = e.unwrap().path();
        let stem = p.file_stem().unwrap().to_string_lossy().into_owned();
        if p.is_dir() {
            for f in std::fs::read_dir(&p).unwrap() {
                let f = f.unwrap().path();
                if f.extension().is_some_and(|x| x == "rs") {
                    let text = std::fs::read_to_string(&f).unwrap();
                    // in src/a/mod.rs, `super::b` is the sibling b
                    let prefixes: &[&str] = if f.ends_with("mod.rs") {
                        &["crate::", "super::"]
                    } else {
                        &["crate::"]
                    };
                    add(stem.clone(), &text, prefixes);
                }
            }
        } else if p.extension().is_some_and(|x| x == "rs")
            && !["lib", "main"].contains(&stem.as_str())
        {
            add(
                stem,
                &std::fs::read_to_string(&p).unwrap(),
                &["crate::", "super::"],
            );
        }
    }
    let modules: Vec<String> = graph.keys().cloned().collect();
    for uses in graph.values_mut() {
        uses.retain(|u| modules.contains(u));
        uses.sort();
        uses.dedup();
    }
    graph
}

/// A cycle of module imports, if any (depth-first search).
fn cycle(graph: &std::collections::BTreeMap<String, Vec<String>>) -> Option<Vec<String>> {
    fn visit(
        m: &str,
        graph: &std::collections::BTreeMap<String, Vec<String>>,
        path: &mut Vec<String>,
        done: &mut std::collections::BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(i) = path.iter().position(|p| p == m) {
            let mut c = path[i..].to_vec();
            c.push(m.to_string());
            return Some(c);
        }
        if done.contains(m) {
            return None;
        }
        path.push(m.to_string());
        for u in graph.get(m).into_iter().flatten() {
            if let Some(c) = visit(u, graph, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(m.to_string());
        None
    }
    let mut done = std::collections::BTreeSet::new();
    graph
        .keys()
        .find_map(|m| visit(m, graph, &mut Vec::new(), &mut done))
}

/// No two modules of a crate import each other, directly or through others (issue 10:
/// `hybrid_mixer` <-> `rc_encoding`, `src/cli` <-> `src/sim` were such circles): a
/// shared fact lives below both, in the framework or a module of its own.
#[test]
fn no_module_imports_itself_through_others() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for krate in ["src", "blocks/src", "sim/src", "vision/src", "drivers/src"] {
        let g = module_graph(&root.join(krate));
        assert!(g.len() >= 3, "{krate}: {g:?}");
        assert_eq!(cycle(&g), None, "{krate}");
    }
    // the circles left in the framework, pinned by the one edge that closes each, so that
    // they are not forgotten and no other one joins them: a driver names graphs and runs through the
    // executors, which take a graph, whose checker and registry know driver specs (issue
    // 12's drivers); a message type names the iceoryx2 wire opener of `exec::ipc` (issue
    // 11), and the executors step blocks that name messages. Breaking one (driver specs
    // below graph, the wire opener below msg) fails its line; with both edges cut no
    // circle may remain.
    let mut g = module_graph(&root.join("framework/src"));
    for (from, to) in [("driver", "exec"), ("driver", "graph"), ("msg", "exec")] {
        let edges = g.get_mut(from).unwrap();
        assert!(
            edges.contains(&to.to_string()),
            "{from} -> {to} is gone: unpin it"
        );
        edges.retain(|m| m != to);
    }
    assert_eq!(cycle(&g), None, "framework/src");
    // the scan sees imports: a circle made on purpose is found
    let mut g = module_graph(&root.join("blocks/src"));
    assert!(g["hybrid_mixer"].is_empty() || !g["hybrid_mixer"].contains(&"rc_encoding".into()));
    g.get_mut("rc_encoding")
        .unwrap()
        .push("hybrid_mixer".into());
    g.get_mut("hybrid_mixer")
        .unwrap()
        .push("rc_encoding".into());
    assert!(cycle(&g).is_some());
    assert_eq!(
        names_used(
            "use crate::{pid::Pid, camera_model as cm};\nx = crate::ppm::f();",
            &["crate::"]
        ),
        ["pid", "camera_model", "ppm"]
    );
}
