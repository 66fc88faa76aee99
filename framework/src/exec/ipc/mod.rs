//! The pieces a multi-process executor is built from, on iceoryx2 0.10 shared memory
//! (DESIGN.md §2 "multi-process"; `shared/research/iceoryx2.md` has the measurements and
//! the traps this module works around).
//!
//! * [`Domain`] (`domain.rs`): one run's iceoryx2 configuration, told apart from every
//!   other run by a file-name prefix. Start-up refuses a prefix a live process uses and
//!   removes what dead ones left; the end of a run removes every file of the prefix in
//!   `/dev/shm` and under iceoryx2's root (`/tmp/iceoryx2`), the 16-byte `global_mgmt`
//!   segment too, which survives even clean exits. [`leftovers`] lists what is left.
//! * [`Wire`] (`wire.rs`): a typed publish-subscribe service for one channel, payload
//!   `T: Copy + ZeroCopySend`, every sample with a [`WireHeader`] `{publish_tick, seq}`.
//!   The queue depth comes from the producer's and the consumers' periods and the window
//!   ([`Qos::for_wire`]); overflow drops the oldest sample, and the subscriber reports every
//!   `seq` gap (never a silent loss). History 1 for late joiners.
//! * [`Coordinator`] / [`Worker`] (`control.rs`): the lockstep window protocol
//!   (research/iceoryx2.md §3): `Ready`, `Grant{k, T, T'}`, `Ack{k, digest}`, `Stop`, on
//!   pub-sub services with an event service each way for the wake-ups. The coordinator
//!   waits for acks in a WaitSet that also watches a pidfd per child (a death is seen at
//!   once) and a deadline (a hang is seen at the deadline).
//! * [`Child`] (`supervise.rs`): a spawned process with its pidfd; how it ended.
//! * [`ShmUsage`] (`shm.rs`): the bytes of `/dev/shm` a domain uses, against Docker's
//!   64 MB default.
//!
//! Everything here is driver-side (impure) code: blocks never see it.

mod control;
mod domain;
mod doorbell;
mod erased;
mod files;
mod lockstep;
mod plan;
mod realtime;
mod shm;
mod supervise;
mod wire;

pub use control::{
    COORDINATOR_ENV, Coordinator, Down, Event, GRAPH_ENV, Progress, Up, VERSION, WORKER_ENV,
    WORKERS_ENV, Worker,
};
pub use domain::{Domain, PREFIX_ENV};
pub use doorbell::{Doorbells, coordinator_pid, is_open, mark_open};
pub use erased::{
    AnyPublisher, AnySubscriber, AnyWire, Carried, OpenWire, create_any, open_any, open_wire,
};
pub use files::leftovers;
pub use lockstep::{
    Cost, HookStep, PublicationDigest, START_TIMEOUT, WindowHook, WorkerEnd, run_recorder,
    run_worker, run_worker_hooked, wait_start, wait_stop,
};
pub use plan::{ChannelPlan, DEFAULT_RECORDER, Plan, graph_hash};
pub use realtime::{
    BlockProgress, HEARTBEAT, RECORDER_POLL, RtRecorderEnd, RtWorkerEnd, RunHook, Services,
    create_services, recorder_poll_ticks, run_realtime_recorder, run_realtime_worker,
    run_realtime_worker_hooked,
};
pub use shm::{DOCKER_DEFAULT_SHM, ShmUsage, shm_free};
pub use supervise::{Child, ExitReport, PidFd};
pub use wire::{
    Join, Payload, Qos, Received, Wire, WireHeader, WirePublisher, WireSubscriber, service_name,
};

/// The iceoryx2 this module is built on (one version everywhere: a mismatch between
/// processes is refused by iceoryx2).
pub use iceoryx2;
/// For payload types: `#[derive(ZeroCopySend)]` needs the trait in scope.
pub use iceoryx2::prelude::ZeroCopySend;

use std::path::PathBuf;
use std::time::Duration;

/// What went wrong, with what was being done.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error(
        "iceoryx2 domain `{prefix}` is in use by a live process: node `{node}` of pid {pid} \
         ({executable}); stop that process first, or use another prefix"
    )]
    DomainInUse {
        prefix: String,
        node: String,
        pid: i32,
        executable: String,
    },
    #[error("{what}: {detail}")]
    Iceoryx { what: String, detail: String },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Invalid(String),
    #[error("worker {index} (pid {pid}) {status} while {waiting}")]
    ChildExited {
        index: usize,
        pid: u32,
        status: ExitReport,
        waiting: String,
    },
    #[error("no answer within {timeout:?} while {waiting}")]
    Timeout { waiting: String, timeout: Duration },
    #[error("control protocol: {0}")]
    Protocol(String),
    #[error(
        "the coordinator (pid {pid}) died: the run cannot go on without it, this node stops \
         (start the coordinator and the nodes again for a new run)"
    )]
    CoordinatorDied { pid: u32 },
}

/// Nanoseconds of CLOCK_MONOTONIC: one clock for every process of the machine (the
/// start time of a real-time run).
pub fn monotonic_ns() -> u64 {
    crate::exec::sys_now_ns()
}

/// Maps an iceoryx2 error to [`IpcError::Iceoryx`], saying what was being done.
fn iox<E: std::fmt::Debug>(what: impl Into<String>) -> impl FnOnce(E) -> IpcError {
    let what = what.into();
    move |e| IpcError::Iceoryx {
        what,
        detail: format!("{e:?}"),
    }
}
