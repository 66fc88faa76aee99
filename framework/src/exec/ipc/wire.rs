//! A typed cross-process wire: one iceoryx2 publish-subscribe service per channel,
//! payload `T: Copy + ZeroCopySend` (a `#[repr(C)]` message, no heap), user header
//! [`WireHeader`] `{publish_tick, seq}` (iceoryx2's own header has neither).
//!
//! * Name: `dart/<graph hash, 16 hex digits>/<block.port>` ([`service_name`]): a
//!   process of another graph never opens this graph's wires.
//! * Depth ([`Qos::for_wire`]): a consumer drains its subscriber once per lockstep window
//!   and, in real time, once per release, so between two drains the producer sends at most
//!   `ceil(max(window, consumer period) / producer period)` samples; the buffer holds one
//!   more. Safe overflow is on: a full buffer drops its oldest sample rather than
//!   blocking the producer (research/iceoryx2.md §3: never `safe_overflow = false` with
//!   `RetryUntilDelivered`, a deadlock), and the drop is never silent: every sample
//!   carries the publisher's `seq`, and [`WireSubscriber::receive`] reports the gap.
//! * History 1: a consumer that joins late (a restart) gets the last sample, but only at
//!   the publisher's next send or [`WirePublisher::update_connections`].

use super::{IpcError, iox};
use crate::time::Tick;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::fmt::Debug;

/// What a wire can carry: a plain `#[repr(C)]` value without pointers, the same bytes in
/// every process (iceoryx2's `ZeroCopySend`; its type name is what processes compare).
pub trait Payload: Copy + Debug + ZeroCopySend + 'static {}

impl<T: Copy + Debug + ZeroCopySend + 'static> Payload for T {}

/// Carried by every sample of a wire.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("DartWireHeader")]
#[repr(C)]
pub struct WireHeader {
    /// The tick at which the sample becomes visible (release tick + LET deadline).
    pub publish_tick: u64,
    /// The publisher's sample counter, from 0.
    pub seq: u64,
}

/// The queue sizes of one wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Samples each subscriber queues.
    pub buffer: usize,
    /// 1 for a data wire (one producer per channel).
    pub max_publishers: usize,
    pub max_subscribers: usize,
    /// Samples a subscriber may hold at once.
    pub borrowed: usize,
    /// Samples the publisher may hold (loaned, unsent) at once.
    pub loaned: usize,
    /// Samples kept for a late joiner.
    pub history: usize,
    /// Nodes that may open the service: the creator, the producer, the consumers.
    pub max_nodes: usize,
}

impl Qos {
    /// The queue of a wire whose producer releases every `producer_period` ticks, read by
    /// one subscriber per entry of `consumer_periods` (its release period, ticks), drained
    /// at least once per lockstep window of at most `window` ticks (0 in real time).
    ///
    /// A half-open span of `s` ticks holds at most `ceil(s / p)` releases of a period-`p`
    /// producer; the span between two drains is at most `max(window, consumer period)`.
    pub fn for_wire(producer_period: Tick, consumer_periods: &[Tick], window: Tick) -> Self {
        let p = producer_period.max(1);
        let span = consumer_periods
            .iter()
            .copied()
            .fold(window, Tick::max)
            .max(1);
        let per_span = usize::try_from(span.div_ceil(p)).unwrap_or(usize::MAX / 2);
        let consumers = consumer_periods.len().max(1);
        Self {
            buffer: per_span.saturating_add(1),
            max_publishers: 1,
            max_subscribers: consumers,
            borrowed: 2,
            loaned: 2,
            history: 1,
            max_nodes: consumers + 2,
        }
    }

    /// Samples preallocated in each publisher's data segment (research/iceoryx2.md §1):
    /// `max_subscribers * (buffer + borrowed) + history + loaned`.
    pub fn segment_samples(&self) -> usize {
        self.max_subscribers * (self.buffer + self.borrowed) + self.history + self.loaned
    }
}

/// The service name of channel `block.port` of the graph with hash `graph_hash`.
pub fn service_name(graph_hash: u64, channel: &str) -> Result<ServiceName, IpcError> {
    let s = format!("dart/{graph_hash:016x}/{channel}");
    ServiceName::new(&s).map_err(iox(format!("service name `{s}`")))
}

/// One channel's service.
pub struct Wire<T: Payload> {
    service: PortFactory<ipc::Service, T, WireHeader>,
    qos: Qos,
    name: String,
}

/// When a subscriber joins.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Join {
    /// Before the publisher's first sample: `seq` 0 is expected first, and a later first
    /// `seq` is a gap.
    AtStart,
    /// While the publisher runs (a restart): the first sample sets the count.
    Late,
}

impl<T: Payload> Wire<T> {
    /// Creates the service (the launcher, before any process uses it).
    pub fn create(
        node: &Node<ipc::Service>,
        name: &ServiceName,
        qos: Qos,
    ) -> Result<Self, IpcError> {
        let service = Self::builder(node, name, qos)
            .create()
            .map_err(iox(format!("creating wire `{}`", name.as_str())))?;
        Ok(Self {
            service,
            qos,
            name: name.as_str().to_string(),
        })
    }

    /// Opens the service the launcher created (fails fast when it did not: wrong graph,
    /// wrong type, no launcher).
    pub fn open(node: &Node<ipc::Service>, name: &ServiceName, qos: Qos) -> Result<Self, IpcError> {
        let service = Self::builder(node, name, qos)
            .open()
            .map_err(iox(format!("opening wire `{}`", name.as_str())))?;
        Ok(Self {
            service,
            qos,
            name: name.as_str().to_string(),
        })
    }

    fn builder(
        node: &Node<ipc::Service>,
        name: &ServiceName,
        q: Qos,
    ) -> iceoryx2::service::builder::publish_subscribe::Builder<T, WireHeader, ipc::Service> {
        node.service_builder(name)
            .publish_subscribe::<T>()
            .user_header::<WireHeader>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(q.buffer)
            .subscriber_max_borrowed_samples(q.borrowed)
            .history_size(q.history)
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .max_nodes(q.max_nodes)
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn qos(&self) -> Qos {
        self.qos
    }

    /// A publisher (create it in the thread that publishes: ports are not `Send`).
    pub fn publisher(&self) -> Result<WirePublisher<T>, IpcError> {
        let port = self
            .service
            .publisher_builder()
            .max_loaned_samples(self.qos.loaned)
            .create()
            .map_err(iox(format!("publisher of wire `{}`", self.name)))?;
        Ok(WirePublisher { port, seq: 0 })
    }

    /// A subscriber (create it in the thread that reads).
    pub fn subscriber(&self, join: Join) -> Result<WireSubscriber<T>, IpcError> {
        let port = self
            .service
            .subscriber_builder()
            .buffer_size(self.qos.buffer)
            .history_request(self.qos.history)
            .create()
            .map_err(iox(format!("subscriber of wire `{}`", self.name)))?;
        Ok(WireSubscriber {
            port,
            join,
            expected: Vec::new(),
            lost: 0,
            gaps: 0,
            name: self.name.clone(),
        })
    }
}

/// Sends samples stamped with their publication tick and a sequence number.
pub struct WirePublisher<T: Payload> {
    port: Publisher<ipc::Service, T, WireHeader>,
    seq: u64,
}

impl<T: Payload> WirePublisher<T> {
    /// Copies `value` straight into shared memory (no stack copy of a large payload) and
    /// sends it, visible from `publish_tick` on. Returns its `seq`.
    pub fn publish(&mut self, publish_tick: Tick, value: &T) -> Result<u64, IpcError> {
        let mut s = self.port.loan_uninit().map_err(iox("loaning a sample"))?;
        *s.user_header_mut() = WireHeader {
            publish_tick,
            seq: self.seq,
        };
        // SAFETY: `T: Copy` (no drop, any bit copy is a valid value); source and
        // destination are distinct, aligned, each one `T` long; after the copy the
        // payload is initialised.
        let s = unsafe {
            std::ptr::copy_nonoverlapping(value, s.payload_mut().as_mut_ptr(), 1);
            s.assume_init()
        };
        s.send().map_err(iox("sending a sample"))?;
        self.seq += 1;
        Ok(self.seq - 1)
    }

    /// The `seq` of the next sample.
    pub fn next_seq(&self) -> u64 {
        self.seq
    }

    /// Connects subscribers that joined since the last send and hands them the history.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.port
            .update_connections()
            .map_err(iox("updating the publisher's connections"))
    }
}

/// A received sample, read in place in shared memory.
pub struct Received<T: Payload> {
    sample: Sample<ipc::Service, T, WireHeader>,
    /// Samples of the same publisher this subscriber never saw just before this one
    /// (overwritten in a full buffer): `seq - expected seq`.
    pub lost: u64,
}

impl<T: Payload> Received<T> {
    pub fn header(&self) -> WireHeader {
        *self.sample.user_header()
    }
    pub fn payload(&self) -> &T {
        self.sample.payload()
    }
}

/// Receives samples and counts the ones it missed.
pub struct WireSubscriber<T: Payload> {
    port: Subscriber<ipc::Service, T, WireHeader>,
    join: Join,
    /// The next `seq` expected from each publisher seen (by port id).
    expected: Vec<(u128, u64)>,
    lost: u64,
    gaps: u64,
    name: String,
}

impl<T: Payload> WireSubscriber<T> {
    /// The next queued sample, oldest first; `None` when the queue is empty. A sample
    /// whose `seq` is not the one expected from its publisher says how many were lost
    /// before it ([`Received::lost`]). Sequence numbers are counted per publisher port, so
    /// a restarted publisher (a new port) starts a new count.
    pub fn receive(&mut self) -> Result<Option<Received<T>>, IpcError> {
        let Some(sample) = self
            .port
            .receive()
            .map_err(iox(format!("receiving from wire `{}`", self.name)))?
        else {
            return Ok(None);
        };
        let seq = sample.user_header().seq;
        let origin = sample.origin().value();
        let i = match self.expected.iter().position(|(o, _)| *o == origin) {
            Some(i) => i,
            None => {
                let first = match self.join {
                    Join::AtStart => 0,
                    Join::Late => seq,
                };
                self.expected.push((origin, first));
                self.expected.len() - 1
            }
        };
        let expected = self.expected[i].1;
        if seq < expected {
            return Err(IpcError::Protocol(format!(
                "wire `{}`: sample seq {seq} after seq {} of the same publisher",
                self.name,
                expected - 1
            )));
        }
        let lost = seq - expected;
        if lost > 0 {
            self.lost += lost;
            self.gaps += 1;
        }
        self.expected[i].1 = seq + 1;
        Ok(Some(Received { sample, lost }))
    }

    /// Samples lost so far.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Gaps (runs of lost samples) so far.
    pub fn gaps(&self) -> u64 {
        self.gaps
    }
}
