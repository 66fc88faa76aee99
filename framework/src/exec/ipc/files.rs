//! The files of one domain prefix `P` (research/iceoryx2.md §4), where `R` is iceoryx2's
//! root (`/tmp/iceoryx2/` by default):
//!
//! * `/dev/shm/P*`: data segments, dynamic service state, connections, event
//!   management, and `P<hash>_node.0_10_0.global_mgmt` (16 bytes, kept after clean exits);
//! * `R/P*.event`: the unix sockets of listeners;
//! * `R/services/P*.service`: static service configurations;
//! * `R/nodes/P<id>.node_monitor{,_context,_owner_lock}`: node liveness locks;
//! * `R/nodes/<id>/P*`: node details and service / port tags, in a directory named
//!   after the node id only (no prefix): it is the domain's when its node monitor is, or
//!   when it holds files of the prefix.

use super::IpcError;
use std::path::{Path, PathBuf};

pub const DEV_SHM: &str = "/dev/shm";

fn entries(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| rd.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

fn named(p: &Path, prefix: &str) -> bool {
    p.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with(prefix))
}

/// The node ids of the prefix's node monitors (`R/nodes/P<id>.node_monitor*`).
fn node_ids(nodes: &[PathBuf], prefix: &str) -> Vec<String> {
    let mut ids: Vec<String> = nodes
        .iter()
        .filter_map(|p| p.file_name()?.to_str()?.strip_prefix(prefix))
        .filter_map(|rest| Some(rest.split_once(".node_monitor")?.0.to_string()))
        .collect();
    ids.dedup();
    ids
}

/// Every file and node directory of domain `prefix` in `/dev/shm` and under `root`,
/// sorted. Empty after a run that cleaned up.
pub fn leftovers(prefix: &str, root: &Path) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = entries(Path::new(DEV_SHM))
        .into_iter()
        .filter(|p| named(p, prefix))
        .collect();
    out.extend(entries(root).into_iter().filter(|p| named(p, prefix)));
    out.extend(
        entries(&root.join("services"))
            .into_iter()
            .filter(|p| named(p, prefix)),
    );
    let nodes = entries(&root.join("nodes"));
    let ids = node_ids(&nodes, prefix);
    for p in &nodes {
        if named(p, prefix) {
            out.push(p.clone());
        } else if p.is_dir() {
            let inside: Vec<PathBuf> = entries(p)
                .into_iter()
                .filter(|f| named(f, prefix))
                .collect();
            let ours = p
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| ids.iter().any(|i| i == n));
            if ours || !inside.is_empty() {
                out.push(p.clone());
            }
            out.extend(inside);
        }
    }
    out.sort();
    out.dedup();
    out
}

/// Deletes everything [`leftovers`] lists (files first, then the node directories that
/// are left empty). Only when no process of the domain is alive. Returns how many
/// entries were removed.
pub fn remove(prefix: &str, root: &Path) -> Result<usize, IpcError> {
    let list = leftovers(prefix, root);
    let mut n = 0;
    let (dirs, files): (Vec<_>, Vec<_>) = list.into_iter().partition(|p| p.is_dir());
    for f in files {
        match std::fs::remove_file(&f) {
            Ok(()) => n += 1,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(IpcError::Io { path: f, source }),
        }
    }
    for d in dirs {
        // a node directory that still holds another domain's files stays
        if std::fs::remove_dir(&d).is_ok() {
            n += 1;
        }
    }
    Ok(n)
}
