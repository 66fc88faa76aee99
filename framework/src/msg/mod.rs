//! Messages: plain `#[repr(C)]`, `Copy`, fixed-size, heap-free values (DESIGN.md §4),
//! so that they can cross processes through shared memory unchanged. Each names the
//! frame of every vector (see [`frames`]).
//!
//! Every message derives [`Message`] (`#[derive(Message)] #[message(name = "Pose")]`,
//! from the `dart-derive` crate), which walks every field in declaration order
//! ([`Fields`]) and gives for free its CDR encoding ([`cdr`]), its `ros2msg` schema, CSV
//! columns (`port.field.sub`) and dumps, and iceoryx2's [`ZeroCopySend`] so that it can
//! cross processes.

pub mod autopilot;
pub mod cdr;
pub mod core;
pub mod estimators;
pub mod fields;
pub mod frames;
pub mod health;
pub mod mission;
pub mod rc;
pub mod sim;
pub mod slot;
pub mod vision;

pub use self::core::*;
pub use self::sim::*;
pub use autopilot::AutopilotStatus;
pub use cdr::DecodeError;
pub use dart_derive::{Fields, Message};
pub use estimators::*;
pub use fields::{
    Bytes, Fields, Leaf, LeafMut, LeafValue, PlainData, ScalarKind, Shape, Walker, WalkerMut,
    check_coverage, fnv1a, leaves, set_leaves,
};
pub use health::{Health, MAX_COUNTERS};
/// iceoryx2 0.10's marker for types that may be sent between processes without copying
/// (`iceoryx2::prelude::ZeroCopySend` is this trait, re-exported). Derived messages
/// implement it with `type_name()` = their [`Message::NAME`].
pub use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
pub use mission::{GateTarget, Phase};
pub use rc::*;
pub use slot::{AnySlot, Slot};
pub use vision::*;

use std::any::TypeId;

/// A message type: copyable, fixed size, with named fields.
pub trait Message: Fields + Copy + Default + Send + Sync + 'static {
    /// Stable type name, used in graph checks, registry listings and MCAP schemas.
    const NAME: &'static str;
    /// How the type crosses processes through shared memory (`#[repr(C)]` plain data
    /// implementing [`ZeroCopySend`]): `#[derive(Message)]` sets it to
    /// `Some(WireType::of::<Self>())`; hand-written impls keep the default `None` (the
    /// type stays inside one process).
    const WIRE: Option<WireType> = None;
}

/// What lets the executors send a message type between processes without knowing it:
/// the constructor of its typed iceoryx2 service (`exec::ipc`). Made by
/// [`WireType::of`], for [`Message::WIRE`].
#[derive(Clone, Copy)]
pub struct WireType {
    #[cfg(feature = "ipc")]
    pub(crate) open: crate::exec::ipc::OpenWire,
}

impl WireType {
    /// The wire type of `T` (a `#[repr(C)]` plain-data message).
    pub const fn of<T: Message + ZeroCopySend>() -> Self {
        Self {
            #[cfg(feature = "ipc")]
            open: crate::exec::ipc::open_wire::<T>,
        }
    }
}

/// Type-erased description of a message type.
#[derive(Clone, Copy)]
pub struct MsgType {
    pub name: &'static str,
    pub size: usize,
    wire: Option<WireType>,
    type_id: fn() -> TypeId,
    new_slot: fn() -> Box<dyn AnySlot>,
    schema: fn() -> String,
    columns: fn() -> Vec<String>,
    coverage: fn() -> Result<(), String>,
}

impl MsgType {
    pub const fn of<T: Message>() -> Self {
        Self {
            name: T::NAME,
            size: std::mem::size_of::<T>(),
            wire: T::WIRE,
            type_id: TypeId::of::<T>,
            new_slot: Slot::<T>::boxed,
            schema: cdr::ros2msg_schema::<T>,
            columns: columns_of::<T>,
            coverage: check_fields::<T>,
        }
    }

    /// Whether the type may cross processes ([`Message::WIRE`] is set).
    pub fn can_cross_processes(&self) -> bool {
        self.wire.is_some()
    }

    /// How the type crosses processes, if it can.
    pub fn wire(&self) -> Option<WireType> {
        self.wire
    }

    /// Whether its [`Fields`] walk every byte a field occupies ([`check_coverage`]) and
    /// its ROS 2 schema describes exactly that walk ([`cdr::check_schema`]); run for
    /// every port's type when the registry is built.
    pub fn check_coverage(&self) -> Result<(), String> {
        (self.coverage)()
    }

    pub fn type_id(&self) -> TypeId {
        (self.type_id)()
    }

    /// A fresh, not-yet-published slot holding `T::default()`.
    pub fn new_slot(&self) -> Box<dyn AnySlot> {
        (self.new_slot)()
    }

    /// The `ros2msg` schema text ([`cdr::ros2msg_schema`]), named [`Self::ros2_name`].
    pub fn schema(&self) -> String {
        (self.schema)()
    }

    /// The ROS 2 type name of the schema: `dart_msgs/msg/NAME`.
    pub fn ros2_name(&self) -> String {
        cdr::ros2_type_name(self.name)
    }

    /// Dotted leaf names in encoding order (`gyro.x`, ...).
    pub fn columns(&self) -> Vec<String> {
        (self.columns)()
    }
}

impl PartialEq for MsgType {
    fn eq(&self, other: &Self) -> bool {
        self.type_id() == other.type_id()
    }
}

impl std::fmt::Debug for MsgType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name)
    }
}

fn check_fields<T: Message>() -> Result<(), String> {
    check_coverage::<T>()?;
    cdr::check_schema::<T>()
}

fn columns_of<T: Message>() -> Vec<String> {
    leaves(&T::default()).into_iter().map(|(n, _)| n).collect()
}
