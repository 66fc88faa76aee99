//! Small blocks for testing the framework without the thesis's algorithms.
#![allow(dead_code)]

use dart_framework::block::BuildContext;
use dart_framework::graph::{self, MemSource};
use dart_framework::msg::{Attitude, Scalar};
use dart_framework::param::ParamError;
use dart_framework::{
    Block, BlockSpec, Context, Graph, In, Io, Out, ParamKind, ParamSpec, Params, RateSpec, Registry,
};
use rand::Rng;

const COUNTER_Y: Out<Scalar> = Out::new(0, "y", "k");
const PROBE_X: In<Scalar> = In::new(0, "x", "any scalar").required();
const PROBE_Y: Out<Scalar> = Out::new(0, "y", "x as read");
const GAIN_X: In<Scalar> = In::new(0, "x", "input").required();
const GAIN_FB: In<Scalar> = In::new(1, "fb", "added");
const GAIN_Y: Out<Scalar> = Out::new(0, "y", "k x + fb");
const ATT_Q: In<Attitude> = In::new(0, "q", "attitude").required();
const SEEN: Out<Scalar> = Out::new(1, "seen", "publication tick of x");

/// `counter`: no inputs; publishes its release index k (plus optional noise).
pub const COUNTER: BlockSpec = BlockSpec {
    kind: "counter",
    doc: "test source: publishes k (+ noise)",
    inputs: &[],
    outputs: &[COUNTER_Y.spec()],
    params: &[ParamSpec::new(
        "noise",
        ParamKind::Float {
            min: 0.0,
            max: 10.0,
        },
        "1",
    )
    .default("0.0")],
    rates: RateSpec::Range {
        min: 1,
        max: 10_000,
    },
    default_rate: 200,
    build: |p, _| {
        Ok(Box::new(Counter {
            noise: p.f64("noise")?,
        }))
    },
    portable: true,
};
struct Counter {
    noise: f64,
}
impl Block for Counter {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        let n = if self.noise > 0.0 {
            self.noise * ctx.rng.random::<f64>()
        } else {
            0.0
        };
        io.write(
            COUNTER_Y,
            Scalar {
                value: ctx.k as f64 + n,
            },
        );
    }
}

/// `probe`: publishes the value it read and the publication tick it saw.
pub const PROBE: BlockSpec = BlockSpec {
    kind: "probe",
    doc: "test: echoes its input and the tick it was published at",
    inputs: &[PROBE_X.spec()],
    outputs: &[PROBE_Y.spec(), SEEN.spec()],
    params: &[],
    rates: RateSpec::Range {
        min: 1,
        max: 10_000,
    },
    default_rate: 30,
    build: |_, _| Ok(Box::new(Probe)),
    portable: true,
};
struct Probe;
impl Block for Probe {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let (v, t) = match io.read_stamped(PROBE_X) {
            Some((v, t)) => (v.value, t as f64),
            None => (-1.0, -1.0),
        };
        io.write(PROBE_Y, Scalar { value: v });
        io.write(SEEN, Scalar { value: t });
    }
}

/// `gain`: y = k * x (+ x's previous output when `feedback` is wired).
pub const GAIN: BlockSpec = BlockSpec {
    kind: "gain",
    doc: "test: y = k x",
    inputs: &[GAIN_X.spec(), GAIN_FB.spec()],
    outputs: &[GAIN_Y.spec()],
    params: &[
        ParamSpec::new(
            "k",
            ParamKind::Float {
                min: -100.0,
                max: 100.0,
            },
            "1",
        ),
        ParamSpec::new(
            "mode",
            ParamKind::Str {
                choices: &["plain", "twice"],
            },
            "-",
        )
        .default("\"plain\""),
    ],
    rates: RateSpec::List(&[20, 22, 30, 44, 200]),
    default_rate: 200,
    build: build_gain,
    portable: true,
};
fn build_gain(p: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let twice = p.string("mode")? == "twice";
    Ok(Box::new(Gain {
        k: p.f64("k")? * if twice { 2.0 } else { 1.0 },
    }))
}
struct Gain {
    k: f64,
}
impl Block for Gain {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let x = io.read(GAIN_X).map_or(0.0, |s| s.value);
        let fb = io.read(GAIN_FB).map_or(0.0, |s| s.value);
        io.write(
            GAIN_Y,
            Scalar {
                value: self.k * x + 0.5 * fb,
            },
        );
    }
}

/// `stop_after`: requests a stop at release `n`.
pub const STOP_AFTER: BlockSpec = BlockSpec {
    kind: "stop_after",
    doc: "test: stops the run at release n",
    inputs: &[],
    outputs: &[],
    params: &[ParamSpec::new(
        "n",
        ParamKind::Int {
            min: 0,
            max: 1_000_000,
        },
        "releases",
    )],
    rates: RateSpec::Range { min: 1, max: 1000 },
    default_rate: 20,
    build: |p, _| {
        Ok(Box::new(StopAfter {
            n: p.i64("n")? as u64,
        }))
    },
    portable: true,
};
struct StopAfter {
    n: u64,
}
impl Block for StopAfter {
    fn step(&mut self, _: &mut Io<'_>, ctx: &mut Context<'_>) {
        if ctx.k == self.n {
            ctx.request_stop("done");
        }
    }
}

/// `att_sink`: takes an Attitude (for type-mismatch tests).
pub const ATT_SINK: BlockSpec = BlockSpec {
    kind: "att_sink",
    doc: "test: consumes an attitude",
    inputs: &[ATT_Q.spec()],
    outputs: &[],
    params: &[],
    rates: RateSpec::List(&[200]),
    default_rate: 200,
    build: |_, _| Ok(Box::new(AttSink)),
    portable: true,
};
struct AttSink;
impl Block for AttSink {
    fn step(&mut self, _: &mut Io<'_>, _: &mut Context<'_>) {}
}

/// A message that cannot cross processes: `Message::IPC` left at its default
/// (`false`), as for a type that is not a fixed-size `#[repr(C)]` value.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Local {
    pub value: f64,
}
impl dart_framework::msg::Fields for Local {
    fn walk(&self, w: &mut dyn dart_framework::msg::Walker) {
        w.enter("value");
        self.value.walk(w);
        w.leave();
    }
    fn walk_mut(&mut self, w: &mut dyn dart_framework::msg::WalkerMut) {
        w.enter("value");
        self.value.walk_mut(w);
        w.leave();
    }
    fn describe() -> dart_framework::msg::Shape {
        use dart_framework::msg::Shape;
        Shape::Struct {
            name: "Local",
            fields: vec![("value", f64::describe())],
        }
    }
}
impl dart_framework::Message for Local {
    const NAME: &'static str = "Local";
}

const LOCAL_Y: Out<Local> = Out::new(0, "y", "k");
const LOCAL_X: In<Local> = In::new(0, "x", "k").required();
const WINDOW_X: In<Scalar> = In::new(0, "x", "input");
const WINDOW_Y: Out<Scalar> = Out::new(0, "y", "clamped");

/// `local_src`: publishes a [`Local`] (for placement tests).
pub const LOCAL_SRC: BlockSpec = BlockSpec {
    kind: "local_src",
    doc: "test: publishes a message that cannot cross processes",
    inputs: &[],
    outputs: &[LOCAL_Y.spec()],
    params: &[],
    rates: RateSpec::List(&[20, 200]),
    default_rate: 200,
    build: |_, _| Ok(Box::new(LocalSrc)),
    portable: true,
};
struct LocalSrc;
impl Block for LocalSrc {
    fn step(&mut self, io: &mut Io<'_>, ctx: &mut Context<'_>) {
        io.write(
            LOCAL_Y,
            Local {
                value: ctx.k as f64,
            },
        );
    }
}

/// `local_sink`: consumes a [`Local`].
pub const LOCAL_SINK: BlockSpec = BlockSpec {
    kind: "local_sink",
    doc: "test: consumes a message that cannot cross processes",
    inputs: &[LOCAL_X.spec()],
    outputs: &[],
    params: &[],
    rates: RateSpec::List(&[20, 200]),
    default_rate: 20,
    build: |_, _| Ok(Box::new(AttSink)),
    portable: true,
};

/// `window`: clamps x to [lo, hi]; its builder refuses lo >= hi, naming `hi` (a check
/// that only the build can make, as camera models or gate lists are checked).
pub const WINDOW: BlockSpec = BlockSpec {
    kind: "window",
    doc: "test: y = clamp(x, lo, hi); the build refuses lo >= hi",
    inputs: &[WINDOW_X.spec()],
    outputs: &[WINDOW_Y.spec()],
    params: &[
        ParamSpec::new(
            "lo",
            ParamKind::Float {
                min: -100.0,
                max: 100.0,
            },
            "1",
        )
        .default("0.0"),
        ParamSpec::new(
            "hi",
            ParamKind::Float {
                min: -100.0,
                max: 100.0,
            },
            "1",
        )
        .default("1.0"),
    ],
    rates: RateSpec::List(&[20, 30, 200]),
    default_rate: 30,
    build: build_window,
    portable: true,
};
fn build_window(p: &Params, _: &BuildContext) -> Result<Box<dyn Block>, ParamError> {
    let (lo, hi) = (p.f64("lo")?, p.f64("hi")?);
    if lo >= hi {
        return Err(ParamError::new(
            "hi",
            format!("must be above lo ({lo}), is {hi}"),
        ));
    }
    Ok(Box::new(Window { lo, hi }))
}
struct Window {
    lo: f64,
    hi: f64,
}
impl Block for Window {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let x = io.read(WINDOW_X).map_or(0.0, |s| s.value);
        io.write(
            WINDOW_Y,
            Scalar {
                value: x.clamp(self.lo, self.hi),
            },
        );
    }
}

/// The test kinds.
pub const SPECS: &[BlockSpec] = &[
    COUNTER, PROBE, GAIN, STOP_AFTER, ATT_SINK, LOCAL_SRC, LOCAL_SINK, WINDOW,
];

pub fn registry() -> Registry {
    Registry::build(&[SPECS]).expect("test specs are consistent")
}

/// Files in memory for a test: the first one is the graph.
pub fn mem(files: &[(&str, &str)]) -> MemSource {
    MemSource {
        files: files
            .iter()
            .map(|(n, t)| (n.to_string(), t.to_string()))
            .collect(),
    }
}

pub fn load(files: &[(&str, &str)]) -> Result<Graph, Vec<graph::GraphError>> {
    graph::load_checked(&mem(files), files[0].0, &registry(), &[])
}

/// The single error of a graph that must fail, as `file:line:col: error: message`.
pub fn error_of(files: &[(&str, &str)]) -> String {
    match load(files) {
        Ok(_) => panic!("graph unexpectedly valid"),
        Err(es) => {
            assert_eq!(es.len(), 1, "expected one error, got {es:#?}");
            es[0].to_string()
        }
    }
}
