//! Stepping one block outside a graph: for unit tests, benches and tools.
//!
//! ```ignore
//! let mut h = BlockHarness::new(&madgwick::SPEC, &[("beta", "0.05")], 200)?;
//! h.set_input(0, ImuSample { .. });   // published at the next release
//! h.step();                           // panics on a port fault; try_step returns it
//! let q: Option<&Attitude> = h.written(0);
//! ```

use crate::block::{Block, BlockSpec, BuildContext, Context, Io, PortFault};
use crate::msg::{AnySlot, Health, Message, Slot};
use crate::param::{ParamError, Params};
use crate::registry::{MAX_INPUTS, Registry, RegistryError};
use crate::time::Tick;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Why a [`BlockHarness`] could not be built.
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    /// The spec fails the registry's checks ([`Registry::build`]).
    #[error("{0}")]
    Spec(#[from] RegistryError),
    #[error("{0}")]
    Param(#[from] ParamError),
}

/// One block with its own input and output slots, released at its rate.
pub struct BlockHarness {
    spec: BlockSpec,
    block: Box<dyn Block>,
    health: Health,
    inputs: Vec<Option<Box<dyn AnySlot>>>,
    outputs: Vec<Box<dyn AnySlot>>,
    rng: ChaCha8Rng,
    stop: Option<String>,
    rate_hz: u32,
    k: u64,
    mask: u64,
    /// Stop reason if the block requested one.
    pub stopped: Option<String>,
}

impl BlockHarness {
    /// Checks `spec` as the registry does, then builds it with the given parameters
    /// (defaults for the rest) at `rate_hz`.
    pub fn new(
        spec: &BlockSpec,
        params: &[(&str, &str)],
        rate_hz: u32,
    ) -> Result<Self, HarnessError> {
        Registry::build(&[std::slice::from_ref(spec)])?;
        let p = Params::resolve(spec.params, params)?;
        let ctx = BuildContext {
            name: spec.kind.to_string(),
            rate_hz,
            base_hz: u64::from(rate_hz),
        };
        Ok(Self {
            spec: *spec,
            block: (spec.build)(&p, &ctx)?,
            health: Health::default(),
            inputs: spec.inputs.iter().map(|_| None).collect(),
            outputs: spec.outputs.iter().map(|o| o.msg.new_slot()).collect(),
            rng: ChaCha8Rng::seed_from_u64(0),
            stop: None,
            rate_hz,
            k: 0,
            mask: 0,
            stopped: None,
        })
    }

    /// Reseeds the block's generator.
    pub fn seed(mut self, seed: u64) -> Self {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self
    }

    /// Publishes `value` on input `index`, visible from the next release on (its
    /// publication tick is the next release's tick, so `fresh` sees it).
    pub fn set_input<T: Message>(&mut self, index: usize, value: T) {
        let tick = self.k;
        if let Some(slot) = self.inputs.get_mut(index) {
            *slot = Some(Box::new(Slot {
                value,
                tick: Some(tick),
            }));
        }
    }

    /// Unwires input `index` (reads return `None`).
    pub fn clear_input(&mut self, index: usize) {
        if let Some(slot) = self.inputs.get_mut(index) {
            *slot = None;
        }
    }

    /// The tick of the next release (= release number; base rate = block rate).
    pub fn tick(&self) -> Tick {
        self.k
    }

    /// One release; returns the mask of outputs written.
    ///
    /// # Panics
    /// When the block used a handle that is not its declared port (a test failure,
    /// with the fault's message); [`BlockHarness::try_step`] returns it instead.
    pub fn step(&mut self) -> u64 {
        match self.try_step() {
            Ok(mask) => mask,
            Err(f) => panic!("block `{}`: {f}", self.spec.kind),
        }
    }

    /// One release; the mask of outputs written, or the block's port fault.
    pub fn try_step(&mut self) -> Result<u64, PortFault> {
        let mut refs: [Option<&dyn AnySlot>; MAX_INPUTS] = [None; MAX_INPUTS];
        for (r, s) in refs.iter_mut().zip(&self.inputs) {
            *r = s.as_deref();
        }
        let n = self.inputs.len().min(MAX_INPUTS);
        let prev = self.k.checked_sub(1);
        let mut io =
            Io::new(&self.spec, &refs[..n], &mut self.outputs, prev).with_health(&mut self.health);
        let mut ctx = Context::new(
            self.k,
            self.k,
            u64::from(self.rate_hz),
            self.rate_hz,
            &mut self.rng,
            &mut self.stop,
        );
        self.block.step(&mut io, &mut ctx);
        self.mask = io.written_mask();
        let fault = io.fault();
        self.k += 1;
        if let Some(s) = self.stop.take() {
            self.stopped = Some(s);
        }
        match fault {
            Some(f) => Err(f),
            None => Ok(self.mask),
        }
    }

    /// The running totals of the block's health counters.
    pub fn health(&self) -> &Health {
        &self.health
    }

    /// Output `index` if the last step wrote it.
    pub fn written<T: Message>(&self, index: usize) -> Option<&T> {
        if self.mask & (1u64 << index.min(63)) == 0 {
            return None;
        }
        self.output(index)
    }

    /// Output `index` as last written (or its default).
    pub fn output<T: Message>(&self, index: usize) -> Option<&T> {
        self.outputs
            .get(index)?
            .as_any()
            .downcast_ref::<Slot<T>>()
            .map(|s| &s.value)
    }
}
