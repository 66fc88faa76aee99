//! Messages: plain `#[repr(C)]`, `Copy`, fixed-size, heap-free values (DESIGN.md §4),
//! so that they can cross processes through shared memory unchanged. Each names the
//! frame of every vector (see [`frames`]).
//!
//! Every message implements [`Fields`], which gives for free its CDR encoding
//! ([`cdr`]), its `ros2msg` schema, CSV columns (`port.field.sub`) and dumps.

pub mod cdr;
pub mod core;
pub mod estimators;
pub mod fields;
pub mod frames;
pub mod mission;
pub mod rc;
pub mod sim;
pub mod slot;
pub mod vision;

pub use self::core::*;
pub use self::sim::*;
pub use cdr::DecodeError;
pub use estimators::*;
pub use fields::{
    Bytes, Fields, Leaf, LeafMut, LeafValue, Walker, WalkerMut, fnv1a, leaves, set_leaves,
};
pub use mission::GateTarget;
pub use rc::*;
pub use slot::{AnySlot, Slot};
pub use vision::*;

use std::any::TypeId;

/// A message type: copyable, fixed size, with named fields.
pub trait Message: Fields + Copy + Default + Send + Sync + 'static {
    /// Stable type name, used in graph checks, registry listings and MCAP schemas.
    const NAME: &'static str;
    /// Whether a value can cross processes unchanged: a fixed-size `#[repr(C)]` payload
    /// with no pointers (an iceoryx2 zero-copy sample). Checked for every wire between
    /// blocks placed in different processes. Off unless the type says so.
    const IPC: bool = false;
}

/// Type-erased description of a message type.
#[derive(Clone, Copy)]
pub struct MsgType {
    pub name: &'static str,
    pub size: usize,
    /// [`Message::IPC`] of the type.
    ipc: bool,
    type_id: fn() -> TypeId,
    new_slot: fn() -> Box<dyn AnySlot>,
    schema: fn() -> String,
    columns: fn() -> Vec<String>,
}

impl MsgType {
    pub const fn of<T: Message>() -> Self {
        Self {
            name: T::NAME,
            size: std::mem::size_of::<T>(),
            ipc: T::IPC,
            type_id: TypeId::of::<T>,
            new_slot: Slot::<T>::boxed,
            schema: schema_of::<T>,
            columns: columns_of::<T>,
        }
    }

    /// Whether the type may travel on a wire between processes ([`Message::IPC`]).
    pub fn can_cross_processes(&self) -> bool {
        self.ipc
    }

    pub fn type_id(&self) -> TypeId {
        (self.type_id)()
    }

    /// A fresh, not-yet-published slot holding `T::default()`.
    pub fn new_slot(&self) -> Box<dyn AnySlot> {
        (self.new_slot)()
    }

    /// The flat `ros2msg` schema text (one leaf per line).
    pub fn schema(&self) -> String {
        (self.schema)()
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

fn schema_of<T: Message>() -> String {
    cdr::ros2msg_schema(&T::default())
}

fn columns_of<T: Message>() -> Vec<String> {
    leaves(&T::default()).into_iter().map(|(n, _)| n).collect()
}
