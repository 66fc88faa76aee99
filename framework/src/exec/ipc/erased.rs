//! Wires for executors that know channels only as `dyn AnySlot` and a [`MsgType`]: a
//! message's [`WireType`](crate::msg::WireType) (set by `#[derive(Message)]`) opens the
//! typed [`Wire`] of that message, and the ports copy between a slot and shared memory.
//!
//! The payload is [`Carried<T>`], the message itself (`#[repr(transparent)]`), whose
//! iceoryx2 type name is the message's `NAME`: two processes open the same service only
//! when they agree on the type (iceoryx2 compares name, size and alignment).

use super::IpcError;
use super::wire::{Join, Qos, Wire, WireHeader, WirePublisher, WireSubscriber};
use crate::msg::{AnySlot, Message, MsgType, Slot, ZeroCopySend};
use crate::time::Tick;
use iceoryx2::prelude::*;

/// A message as it sits in shared memory.
#[derive(Clone, Copy)]
#[repr(transparent)]
pub struct Carried<T>(pub T);

impl<T: Message> std::fmt::Debug for Carried<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", T::NAME)
    }
}

// SAFETY: `#[repr(transparent)]` over `T`, which is `ZeroCopySend`: the same layout, and
// the same type name, in every process.
unsafe impl<T: ZeroCopySend> ZeroCopySend for Carried<T> {
    unsafe fn type_name() -> &'static str {
        // SAFETY: forwards to `T`'s contract.
        unsafe { <T as ZeroCopySend>::type_name() }
    }
}

/// The signature of [`open_wire`] (what a [`WireType`](crate::msg::WireType) holds).
pub type OpenWire =
    fn(&Node<ipc::Service>, &ServiceName, Qos, bool) -> Result<Box<dyn AnyWire>, IpcError>;

/// Creates (`create`) or opens the service of message type `T`.
pub fn open_wire<T: Message + ZeroCopySend>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    qos: Qos,
    create: bool,
) -> Result<Box<dyn AnyWire>, IpcError> {
    let w = if create {
        Wire::<Carried<T>>::create(node, name, qos)?
    } else {
        Wire::<Carried<T>>::open(node, name, qos)?
    };
    Ok(Box::new(TypedWire(w)))
}

/// Creates the service of channel type `msg` (the launcher).
pub fn create_any(
    msg: MsgType,
    node: &Node<ipc::Service>,
    name: &ServiceName,
    qos: Qos,
) -> Result<Box<dyn AnyWire>, IpcError> {
    let w = wire_type(msg, name)?;
    (w.open)(node, name, qos, true)
}

/// Opens the service of channel type `msg` that the launcher created.
pub fn open_any(
    msg: MsgType,
    node: &Node<ipc::Service>,
    name: &ServiceName,
    qos: Qos,
) -> Result<Box<dyn AnyWire>, IpcError> {
    let w = wire_type(msg, name)?;
    (w.open)(node, name, qos, false)
}

fn wire_type(msg: MsgType, name: &ServiceName) -> Result<crate::msg::WireType, IpcError> {
    msg.wire().ok_or_else(|| {
        IpcError::Invalid(format!(
            "wire `{}`: message {} cannot cross processes (not a #[derive(Message)] type)",
            name.as_str(),
            msg.name
        ))
    })
}

/// A service of some message type.
pub trait AnyWire: Send + Sync {
    fn name(&self) -> &str;
    fn qos(&self) -> Qos;
    /// A publisher (create it in the thread that publishes: ports are not `Send`).
    fn publisher(&self) -> Result<Box<dyn AnyPublisher>, IpcError>;
    /// A subscriber (create it in the thread that reads).
    fn subscriber(&self, join: Join) -> Result<Box<dyn AnySubscriber>, IpcError>;
}

/// Sends slots' values, stamped with their publication tick.
pub trait AnyPublisher {
    /// Sends the value of `slot` (the wire's type) visible from `publish_tick`; its `seq`.
    fn publish(&mut self, publish_tick: Tick, slot: &dyn AnySlot) -> Result<u64, IpcError>;
    /// Connects subscribers that joined since the last send.
    fn update_connections(&self) -> Result<(), IpcError>;
}

/// Receives samples into slots.
pub trait AnySubscriber {
    /// Copies the oldest queued sample into `slot` (the wire's type; its tick set to the
    /// publication tick); the header and how many samples were lost just before it.
    /// `None` when the queue is empty.
    fn receive_into(
        &mut self,
        slot: &mut dyn AnySlot,
    ) -> Result<Option<(WireHeader, u64)>, IpcError>;
    /// Samples lost so far (overwritten in a full queue).
    fn lost(&self) -> u64;
}

struct TypedWire<T: Message + ZeroCopySend>(Wire<Carried<T>>);

impl<T: Message + ZeroCopySend> AnyWire for TypedWire<T> {
    fn name(&self) -> &str {
        self.0.name()
    }
    fn qos(&self) -> Qos {
        self.0.qos()
    }
    fn publisher(&self) -> Result<Box<dyn AnyPublisher>, IpcError> {
        Ok(Box::new(TypedPublisher(
            self.0.publisher()?,
            self.0.name().to_string(),
        )))
    }
    fn subscriber(&self, join: Join) -> Result<Box<dyn AnySubscriber>, IpcError> {
        Ok(Box::new(TypedSubscriber(
            self.0.subscriber(join)?,
            self.0.name().to_string(),
        )))
    }
}

struct TypedPublisher<T: Message + ZeroCopySend>(WirePublisher<Carried<T>>, String);

impl<T: Message + ZeroCopySend> AnyPublisher for TypedPublisher<T> {
    fn publish(&mut self, publish_tick: Tick, slot: &dyn AnySlot) -> Result<u64, IpcError> {
        let s = slot.as_any().downcast_ref::<Slot<T>>().ok_or_else(|| {
            IpcError::Invalid(format!(
                "wire `{}` carries {}, not {}",
                self.1,
                T::NAME,
                slot.msg_name()
            ))
        })?;
        // SAFETY: `Carried<T>` is `#[repr(transparent)]` over `T`.
        let v: &Carried<T> = unsafe { &*(&s.value as *const T).cast::<Carried<T>>() };
        self.0.publish(publish_tick, v)
    }
    fn update_connections(&self) -> Result<(), IpcError> {
        self.0.update_connections()
    }
}

struct TypedSubscriber<T: Message + ZeroCopySend>(WireSubscriber<Carried<T>>, String);

impl<T: Message + ZeroCopySend> AnySubscriber for TypedSubscriber<T> {
    fn receive_into(
        &mut self,
        slot: &mut dyn AnySlot,
    ) -> Result<Option<(WireHeader, u64)>, IpcError> {
        let name = slot.msg_name();
        let s = slot.as_any_mut().downcast_mut::<Slot<T>>().ok_or_else(|| {
            IpcError::Invalid(format!("wire `{}` carries {}, not {name}", self.1, T::NAME))
        })?;
        let Some(r) = self.0.receive()? else {
            return Ok(None);
        };
        let h = r.header();
        // one copy out of shared memory, in place (no stack copy of a large frame)
        // SAFETY: `T: Copy`; distinct, aligned, one `T` each.
        unsafe { std::ptr::copy_nonoverlapping(&r.payload().0, &mut s.value, 1) };
        s.tick = Some(h.publish_tick);
        Ok(Some((h, r.lost)))
    }
    fn lost(&self) -> u64 {
        self.0.lost()
    }
}
