//! A published sample with its publication tick, type-erased for the executor.

use super::{DecodeError, Fields, LeafValue, Message, cdr, fields::set_leaves, leaves};
use crate::time::Tick;
use std::any::Any;

/// One sample of a wire: the value and the tick at which it was published.
#[derive(Default)]
pub struct Slot<T> {
    pub value: T,
    /// Publication tick, `None` before the first publication.
    pub tick: Option<Tick>,
}

impl<T: Message> Slot<T> {
    pub fn boxed() -> Box<dyn AnySlot> {
        Box::new(Slot::<T>::default())
    }
}

/// The executor's view of a slot of any message type.
pub trait AnySlot: Send + Sync {
    fn as_any(&self) -> &dyn Any;
    /// The message type's name ([`Message::NAME`]).
    fn msg_name(&self) -> &'static str;
    fn as_any_mut(&mut self) -> &mut dyn Any;
    fn tick(&self) -> Option<Tick>;
    fn set_tick(&mut self, tick: Option<Tick>);
    /// CDR encoding of the value (header included), appended to `out`.
    fn encode(&self, out: &mut Vec<u8>);
    /// Replaces the value by a decoded CDR payload.
    fn decode(&mut self, bytes: &[u8]) -> Result<(), DecodeError>;
    /// Dotted leaf names and values, for divergence reports and CSV.
    fn leaves(&self) -> Vec<(String, LeafValue)>;
    /// Copies the value of a slot of the same type; false on a type mismatch.
    fn copy_value_from(&mut self, other: &dyn AnySlot) -> bool;
    /// Sets numeric leaves by dotted name (CSV input); returns the names not found.
    fn set_leaves(&mut self, get: &mut dyn FnMut(&str) -> Option<f64>) -> Vec<String>;
    /// The value's fields, to be walked with their types (`dart block`'s CSV reader
    /// sets integer, boolean and byte leaves exactly, which `set_leaves` cannot).
    fn fields_mut(&mut self) -> &mut dyn Fields;
}

impl<T: Message> AnySlot for Slot<T> {
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn msg_name(&self) -> &'static str {
        T::NAME
    }
    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
    fn tick(&self) -> Option<Tick> {
        self.tick
    }
    fn set_tick(&mut self, tick: Option<Tick>) {
        self.tick = tick;
    }
    fn encode(&self, out: &mut Vec<u8>) {
        cdr::encode(&self.value, out);
    }
    fn decode(&mut self, bytes: &[u8]) -> Result<(), DecodeError> {
        cdr::decode(bytes, &mut self.value)
    }
    fn leaves(&self) -> Vec<(String, LeafValue)> {
        leaves(&self.value)
    }
    fn copy_value_from(&mut self, other: &dyn AnySlot) -> bool {
        match other.as_any().downcast_ref::<Slot<T>>() {
            Some(o) => {
                self.value = o.value;
                true
            }
            None => false,
        }
    }
    fn set_leaves(&mut self, get: &mut dyn FnMut(&str) -> Option<f64>) -> Vec<String> {
        set_leaves(&mut self.value, get)
    }
    fn fields_mut(&mut self) -> &mut dyn Fields {
        &mut self.value
    }
}
