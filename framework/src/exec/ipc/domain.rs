//! A domain: the iceoryx2 configuration of one run, every file of which starts with the
//! run's prefix (`config.global.prefix`), so that runs, and parallel tests, share nothing
//! (research/iceoryx2.md §5). `Config::default()` is used, never the global one:
//! `Config::global_config()` reads `./config/iceoryx2.toml` relative to the working
//! directory and warns when there is none.
//!
//! Life of a domain:
//! 1. the launcher [`Domain::create`]s it: a live node of the prefix is refused (the
//!    error names its process), dead ones' resources are removed
//!    (`try_remove_stale_resources`), and whatever else of the prefix is left (the
//!    `global_mgmt` segment of an earlier run) is deleted;
//! 2. the children [`Domain::join`] it (prefix from [`PREFIX_ENV`]);
//! 3. once every process of the run has ended, the launcher [`Domain::finish`]es it:
//!    dead nodes cleaned up, the `global_mgmt` segment and every other file of the prefix
//!    removed; [`Domain::leftovers`] is then empty. A created domain that is dropped
//!    without `finish` (an early error, a panic) tries the same.

use super::files::{self, leftovers};
use super::shm::ShmUsage;
use super::{IpcError, iox};
use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// The environment variable through which a launcher hands the prefix to its children.
pub const PREFIX_ENV: &str = "DART_IPC_PREFIX";

/// One run's iceoryx2 configuration.
#[derive(Debug)]
pub struct Domain {
    config: Config,
    prefix: String,
    /// Created by this process (the launcher): finished on drop unless already.
    owner: bool,
    finished: AtomicBool,
}

/// A live node found in a domain.
struct LiveNode {
    name: String,
    pid: i32,
    executable: String,
}

impl Domain {
    /// A prefix no other run of this machine uses at the same time:
    /// `dart-<pid>-<n>-<µs clock>_` (a process id is unique among live processes, `n`
    /// counts the domains of this process).
    pub fn fresh_prefix() -> String {
        static N: AtomicU64 = AtomicU64::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() % 1_000_000_000);
        format!("dart-{}-{n}-{t}_", std::process::id())
    }

    /// Starts a run in domain `prefix` (the launcher): refuses it while a process of it
    /// is alive, removes what dead ones left.
    pub fn create(prefix: &str) -> Result<Self, IpcError> {
        let mut d = Self::join(prefix)?;
        let live = d.clean_dead()?;
        if let Some(l) = live.into_iter().next() {
            return Err(IpcError::DomainInUse {
                prefix: d.prefix.clone(),
                node: l.name,
                pid: l.pid,
                executable: l.executable,
            });
        }
        // nobody is alive: what is left (the global_mgmt segment, half-removed services)
        // belongs to nobody
        files::remove(&d.prefix, &d.root())?;
        d.owner = true;
        Ok(d)
    }

    /// Joins the run of domain `prefix` (a child process): no clean-up.
    pub fn join(prefix: &str) -> Result<Self, IpcError> {
        // the prefix must end with its only '_': then no prefix is the start of another
        let stem = prefix.strip_suffix('_').unwrap_or("");
        if stem.is_empty()
            || prefix.len() > 64
            || !stem
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'.')
        {
            return Err(IpcError::Invalid(format!(
                "iceoryx2 domain prefix `{prefix}`: expected letters, digits, `-` or `.` \
                 ending with one `_` (at most 64 characters)"
            )));
        }
        let mut config = Config::default();
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(iox(format!("domain prefix `{prefix}`")))?;
        Ok(Self {
            config,
            prefix: prefix.to_string(),
            owner: false,
            finished: AtomicBool::new(false),
        })
    }

    /// Joins the domain named by [`PREFIX_ENV`].
    pub fn from_env() -> Result<Self, IpcError> {
        let p = std::env::var(PREFIX_ENV).map_err(|_| {
            IpcError::Invalid(format!(
                "{PREFIX_ENV} is not set: not started by a launcher"
            ))
        })?;
        Self::join(&p)
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    /// iceoryx2's root directory (`/tmp/iceoryx2/`).
    pub fn root(&self) -> PathBuf {
        PathBuf::from(
            String::from_utf8_lossy(self.config.global.root_path().as_bytes()).into_owned(),
        )
    }

    /// A node of this domain named `name`. The node installs no signal handler (the
    /// process's own Ctrl-C handling stays in charge).
    pub fn node(&self, name: &str) -> Result<Node<ipc::Service>, IpcError> {
        let n = NodeName::new(name).map_err(iox(format!("node name `{name}`")))?;
        NodeBuilder::new()
            .name(&n)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(iox(format!("node `{name}` in domain `{}`", self.prefix)))
    }

    /// Removes the resources of the domain's dead nodes; returns the live ones. A dead
    /// node whose clean-up fails (another process is at it, or left it half done) is
    /// left to the file removal that follows when nobody is alive.
    fn clean_dead(&self) -> Result<Vec<LiveNode>, IpcError> {
        let mut live = Vec::new();
        Node::<ipc::Service>::list(&self.config, |state| {
            match state {
                NodeState::Alive(v) => live.push(match v.details() {
                    Some(d) => LiveNode {
                        name: d.name().as_str().to_string(),
                        pid: d.process_id().value(),
                        executable: String::from_utf8_lossy(d.executable().as_bytes()).into_owned(),
                    },
                    None => LiveNode {
                        name: format!("{}", v.id().value()),
                        pid: -1,
                        executable: "unknown executable".into(),
                    },
                }),
                NodeState::Dead(v) => {
                    let _ = v.try_remove_stale_resources();
                }
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
            }
            CallbackProgression::Continue
        })
        .map_err(iox(format!(
            "listing the nodes of domain `{}`",
            self.prefix
        )))?;
        Ok(live)
    }

    /// Ends the run: every process of the domain must have ended (a live node is an
    /// error naming it: drop this process's nodes and ports first). Removes the dead
    /// nodes' resources, the `global_mgmt` segment and every other file of the prefix;
    /// an error lists what could not be removed.
    pub fn finish(&self) -> Result<(), IpcError> {
        if let Some(l) = self.clean_dead()?.into_iter().next() {
            return Err(IpcError::DomainInUse {
                prefix: self.prefix.clone(),
                node: l.name,
                pid: l.pid,
                executable: l.executable,
            });
        }
        // SAFETY: no process of the domain is alive (checked just above), which is what
        // iceoryx2 requires; a process joining now would be a misuse of the domain.
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&self.config) }
            .map_err(iox(format!(
                "removing the global_mgmt segment of `{}`",
                self.prefix
            )))?;
        files::remove(&self.prefix, &self.root())?;
        let left = self.leftovers();
        if !left.is_empty() {
            return Err(IpcError::Invalid(format!(
                "domain `{}`: could not remove {}",
                self.prefix,
                left.iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        self.finished.store(true, Ordering::Relaxed);
        Ok(())
    }

    /// Every file of the domain still in `/dev/shm` and under [`Domain::root`].
    pub fn leftovers(&self) -> Vec<PathBuf> {
        leftovers(&self.prefix, &self.root())
    }

    /// What the domain holds in `/dev/shm` now.
    pub fn shm_usage(&self) -> ShmUsage {
        ShmUsage::of_prefix(&self.prefix)
    }
}

impl Drop for Domain {
    fn drop(&mut self) {
        if self.owner && !self.finished.load(Ordering::Relaxed) {
            // best effort: refused while a process of the domain lives
            let _ = self.finish();
        }
    }
}
