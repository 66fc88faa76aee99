//! A block's declaration cannot lie (issue 10.1): a port list out of order, a handle that
//! is not the spec's port and a message whose fields are not all walked are caught
//! before (or, for a stray handle, at the first use of) anything that runs.

mod common;
use common::{COUNTER, mem};
use dart_framework::block::{BlockFault, Counter, PortFault};
use dart_framework::exec::{RtConfig, RtExecutor, RunEnd, Runtime};
use dart_framework::msg::{
    Fields, Health, LeafMut, Message, MsgType, PlainData, Pose, Scalar, Shape, Walker, WalkerMut,
    check_coverage,
};
use dart_framework::registry::RegistryError;
use dart_framework::testing::BlockHarness;
use dart_framework::{
    Block, BlockSpec, Context, Graph, In, Io, Out, ParamKind, ParamSpec, PortSpec, RateSpec,
    Registry, graph,
};
use nalgebra::Vector3;

const A: In<Scalar> = In::new(0, "a", "first").required();
const B: In<Pose> = In::new(1, "b", "second");
const Y: Out<Scalar> = Out::new(0, "y", "a + 1");

const INPUTS: &[PortSpec] = &[A.spec(), B.spec()];
const OUTPUTS: &[PortSpec] = &[Y.spec()];

fn spec(kind: &'static str) -> BlockSpec {
    BlockSpec {
        kind,
        doc: "test",
        inputs: INPUTS,
        outputs: OUTPUTS,
        params: &[],
        rates: RateSpec::Range { min: 1, max: 1000 },
        default_rate: 100,
        build: |_, _| Ok(Box::new(Reader)),
        portable: true,
    }
}

struct Reader;
impl Block for Reader {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let a = io.read(A).map_or(0.0, |s| s.value);
        io.write(Y, Scalar { value: a + 1.0 });
    }
}

fn refused(specs: &[BlockSpec]) -> RegistryError {
    match Registry::build(&[specs]) {
        Ok(_) => panic!("registry unexpectedly accepted the specs"),
        Err(e) => e,
    }
}

#[test]
fn a_reordered_input_list_is_refused_naming_the_kind_and_both_ports() {
    let mut s = spec("swapped");
    const SWAPPED: &[PortSpec] = &[B.spec(), A.spec()];
    s.inputs = SWAPPED;
    let e = refused(&[s]).to_string();
    assert_eq!(
        e,
        "block kind `swapped`: input `b` (index 1) is entry 0 of the input list, and `a` \
         (index 0) is entry 1: the list is out of order"
    );
    // the same spec in order is accepted
    assert!(Registry::build(&[&[spec("ok")]]).is_ok());
    // and every binary's harness refuses it too
    let h = BlockHarness::new(&s, &[], 100);
    assert!(h.is_err_and(|e| e.to_string().contains("out of order")));
}

#[test]
fn duplicate_names_too_many_ports_and_bad_defaults_are_refused() {
    let mut s = spec("dup");
    const A2: In<Scalar> = In::new(1, "a", "again");
    const DUP: &[PortSpec] = &[A.spec(), A2.spec()];
    s.inputs = DUP;
    assert_eq!(
        refused(&[s]).to_string(),
        "block kind `dup`: duplicate port `a`"
    );
    assert_eq!(
        refused(&[spec("k"), spec("k")]).to_string(),
        "block kind `k`: declared twice"
    );
    let mut s = spec("default");
    const BAD: &[ParamSpec] =
        &[ParamSpec::new("g", ParamKind::Float { min: 0.0, max: 1.0 }, "1").default("2.0")];
    s.params = BAD;
    let e = refused(&[s]).to_string();
    assert!(e.starts_with("block kind `default`: default "), "{e}");
    let mut s = spec("rate");
    s.default_rate = 5000;
    assert!(refused(&[s]).to_string().contains("default rate 5000 Hz"));
    const MANY: [PortSpec; 17] = {
        let mut v = [A.spec(); 17];
        let mut i = 0;
        while i < 17 {
            v[i].index = i;
            i += 1;
        }
        v
    };
    let mut s = spec("many");
    s.inputs = &MANY;
    assert_eq!(
        refused(&[s]).to_string(),
        "block kind `many`: 17 inputs, at most 16 allowed"
    );
}

/// `stray`: its spec says input 0 is `a: Scalar`; its step reads input 0 as a `Pose`.
struct Stray;
impl Block for Stray {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        const WRONG: In<Pose> = In::new(0, "a", "not the spec's port");
        if io.read(WRONG).is_none() {
            io.write(Y, Scalar { value: -1.0 });
        }
    }
}

fn stray_spec() -> BlockSpec {
    BlockSpec {
        kind: "stray",
        build: |_, _| Ok(Box::new(Stray)),
        ..spec("stray")
    }
}

const EXPECTED: &str = "input 0 is used through the handle `a: Pose`, but the spec declares \
                        input 0 as `a: Scalar`";

fn stray_graph() -> Graph {
    let reg = Registry::build(&[&[COUNTER, stray_spec()]]).unwrap();
    let text = r#"(blocks: { "src": (kind: "counter", rate: 100), "s": (kind: "stray", rate: 100) },
                   wires: ["src.y -> s.a"])"#;
    graph::load_checked(&mem(&[("g.ron", text)]), "g.ron", &reg, &[]).unwrap()
}

#[test]
fn a_read_through_a_wrong_handle_ends_a_lockstep_run_with_an_error() {
    let mut rt = Runtime::new(stray_graph(), 0).unwrap();
    let end = rt.run_until(1000, &mut ());
    let RunEnd::Fault(f) = &end else {
        panic!("expected a fault, got {end:?}")
    };
    assert_eq!(
        f.to_string(),
        format!("block `s` (stray) at tick 0: {EXPECTED}")
    );
    assert_eq!(
        *f,
        BlockFault {
            tick: 0,
            block: "s".into(),
            kind: "stray",
            fault: PortFault {
                what: "input",
                index: 0,
                handle: ("a", "Pose"),
                spec: Some(("a", "Scalar")),
                wire: None,
            },
        }
    );
    // the run stopped at the faulty release: nothing after it ran
    assert_eq!(rt.now(), 1);
}

#[test]
fn a_read_through_a_wrong_handle_ends_a_real_time_run_with_an_error() {
    let cfg = RtConfig {
        lead_s: 0.0,
        ..RtConfig::default()
    };
    let mut ex = RtExecutor::new(stray_graph(), 0, cfg).unwrap();
    let report = ex.run(100, None); // 1 s at most; the fault ends it at tick 0
    let RunEnd::Fault(f) = &report.end else {
        panic!("expected a fault, got {:?}", report.end)
    };
    assert_eq!(
        f.to_string(),
        format!("block `s` (stray) at tick 0: {EXPECTED}")
    );
}

#[test]
fn the_harness_returns_the_fault() {
    let mut h = BlockHarness::new(&stray_spec(), &[], 100).unwrap();
    h.set_input(0, Scalar { value: 1.0 });
    assert_eq!(
        h.try_step().map_err(|e| e.to_string()),
        Err(EXPECTED.into())
    );
    // a handle beyond the spec's list, and a write through a stray output handle
    struct Beyond;
    impl Block for Beyond {
        fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
            const FAR: Out<Scalar> = Out::new(3, "far", "");
            io.write(FAR, Scalar { value: 1.0 });
        }
    }
    let far = BlockSpec {
        build: |_, _| Ok(Box::new(Beyond)),
        ..spec("far")
    };
    let mut h = BlockHarness::new(&far, &[], 100).unwrap();
    let e = h.try_step().unwrap_err().to_string();
    assert_eq!(
        e,
        "output 3 is used through the handle `far: Scalar`, but the spec declares no output 3"
    );
    // the well-declared block steps without a fault
    let mut h = BlockHarness::new(&spec("ok"), &[], 100).unwrap();
    h.set_input(0, Scalar { value: 1.0 });
    assert_eq!(h.try_step(), Ok(1));
    assert_eq!(h.written::<Scalar>(0).map(|s| s.value), Some(2.0));
}

/// Eleven fields of every leaf kind and a nested derived struct.
#[derive(Clone, Copy, Debug, Default, PartialEq, Fields)]
#[repr(C)]
struct Inner {
    k: i32,
    on: bool,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "Everything")]
struct Everything {
    a: f64,
    b: f32,
    c: u8,
    d: u16,
    e: u32,
    f: u64,
    g: i64,
    v: Vector3<f64>,
    inner: Inner,
    arr: [u16; 3],
    r#last: bool,
}

#[test]
fn a_derived_message_yields_every_field_in_declaration_order() {
    let t = MsgType::of::<Everything>();
    assert_eq!(t.name, "Everything");
    assert!(t.can_cross_processes());
    assert_eq!(
        t.columns(),
        [
            "a", "b", "c", "d", "e", "f", "g", "v.x", "v.y", "v.z", "inner.k", "inner.on", "arr.0",
            "arr.1", "arr.2", "last"
        ]
    );
    assert_eq!(t.check_coverage(), Ok(()));
    // round trip through CDR: every leaf is encoded
    let v = Everything {
        a: 1.5,
        b: -2.0,
        c: 3,
        d: 4,
        e: 5,
        f: 6,
        g: -7,
        v: Vector3::new(8.0, 9.0, 10.0),
        inner: Inner { k: -11, on: true },
        arr: [12, 13, 14],
        last: true,
    };
    let mut bytes = Vec::new();
    dart_framework::msg::cdr::encode(&v, &mut bytes);
    let mut back = Everything::default();
    dart_framework::msg::cdr::decode(&bytes, &mut back).unwrap();
    assert_eq!(back, v);
    // ZeroCopySend's type name is the message name, the same in every crate
    fn zc<T: dart_framework::msg::ZeroCopySend>() -> &'static str {
        // SAFETY: only reads the name.
        unsafe { <T as dart_framework::msg::ZeroCopySend>::type_name() }
    }
    assert_eq!(zc::<Everything>(), "Everything");
    assert_eq!(zc::<Pose>(), "Pose");
    // hand-written messages do not claim to cross processes
    assert!(!MsgType::of::<Forgetful>().can_cross_processes());
}

/// A hand-written `Fields` that forgets `psi` (an f64 between a vector and a bool).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C)]
struct Forgetful {
    p: Vector3<f64>,
    psi: f64,
    valid: bool,
}
impl Fields for Forgetful {
    fn walk(&self, w: &mut dyn Walker) {
        w.enter("p");
        self.p.walk(w);
        w.leave();
        w.enter("valid");
        self.valid.walk(w);
        w.leave();
    }
    fn walk_mut(&mut self, w: &mut dyn WalkerMut) {
        w.enter("p");
        self.p.walk_mut(w);
        w.leave();
        w.enter("valid");
        self.valid.walk_mut(w);
        w.leave();
    }
    fn describe() -> Shape {
        Shape::Struct {
            name: "Forgetful",
            fields: vec![
                ("p", Vector3::<f64>::describe()),
                ("valid", bool::describe()),
            ],
        }
    }
}
impl Message for Forgetful {
    const NAME: &'static str = "Forgetful";
}

#[test]
fn a_hand_written_fields_that_forgets_an_f64_is_refused_at_registry_build() {
    assert_eq!(
        check_coverage::<Forgetful>(),
        Err(
            "bytes 24..32 (between `p.z` and `valid`) are not walked: a field is missing \
             from its Fields"
                .into()
        )
    );
    const F: Out<Forgetful> = Out::new(0, "f", "");
    let mut s = spec("forgetful");
    const FO: &[PortSpec] = &[F.spec()];
    s.outputs = FO;
    assert_eq!(
        refused(&[s]).to_string(),
        "block kind `forgetful`: message type `Forgetful` of port `f`: bytes 24..32 (between \
         `p.z` and `valid`) are not walked: a field is missing from its Fields"
    );
    // the last field forgotten is caught too (trailing bytes), and a leaf walked twice
    #[derive(Default)]
    struct Twice(Forgetful);
    impl Fields for Twice {
        fn walk(&self, _: &mut dyn Walker) {}
        fn walk_mut(&mut self, w: &mut dyn WalkerMut) {
            self.0.p.walk_mut(w);
            w.leaf(LeafMut::F64(&mut self.0.psi));
            w.leaf(LeafMut::F64(&mut self.0.psi));
            self.0.valid.walk_mut(w);
        }
        fn describe() -> Shape {
            Forgetful::describe()
        }
    }
    assert_eq!(
        check_coverage::<Twice>(),
        Err("leaves `(value)` and `(value)` overlap".into())
    );
    // every framework message passes
    for t in [MsgType::of::<Pose>(), MsgType::of::<Health>()] {
        assert_eq!(t.check_coverage(), Ok(()), "{}", t.name);
    }
}

// a compile-time property: derived types are plain data
const _: fn() = || {
    fn plain<T: PlainData>() {}
    plain::<Everything>();
    plain::<Inner>();
};

const NAN_IN: Counter = Counter::new(0, "rejected_nan", "non-finite inputs");
const BIG: Counter = Counter::new(1, "clamped", "inputs above 10");
const HEALTH: Out<Health> = Out::health(1, &[NAN_IN.spec(), BIG.spec()]);

/// `checker`: counts non-finite and large inputs.
struct Checker;
impl Block for Checker {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let Some(a) = io.fresh(A).map(|s| s.value) else {
            return;
        };
        if !a.is_finite() {
            io.count(NAN_IN);
        } else if a > 10.0 {
            io.count(BIG);
        }
        io.write(Y, Scalar { value: a });
    }
}

const CHECKER_OUT: &[PortSpec] = &[Y.spec(), HEALTH.spec()];

fn checker_spec() -> BlockSpec {
    BlockSpec {
        kind: "checker",
        outputs: CHECKER_OUT,
        build: |_, _| Ok(Box::new(Checker)),
        ..spec("checker")
    }
}

#[test]
fn health_counters_accumulate_and_are_published_only_when_they_grow() {
    let mut h = BlockHarness::new(&checker_spec(), &[], 100).unwrap();
    let counts = |h: &BlockHarness| h.written::<Health>(1).map(|x| x.counts[..2].to_vec());
    let mut seen = Vec::new();
    for v in [1.0, f64::NAN, 2.0, 50.0, f64::INFINITY, 3.0] {
        h.set_input(0, Scalar { value: v });
        h.step();
        seen.push(counts(&h));
    }
    assert_eq!(
        seen,
        [
            None,
            Some(vec![1, 0]),
            None,
            Some(vec![1, 1]),
            Some(vec![2, 1]),
            None
        ]
    );
    assert_eq!(h.health().counts[..2], [2, 1]);
}

#[test]
fn health_counters_survive_the_lockstep_slot_swap_and_are_recorded() {
    let reg = Registry::build(&[&[COUNTER, checker_spec()]]).unwrap();
    // counter publishes k = 0, 1, 2, ...: k > 10 from release 11 on
    let text = r#"(blocks: { "src": (kind: "counter", rate: 100), "c": (kind: "checker", rate: 100) },
                   wires: ["src.y -> c.a"])"#;
    let g = graph::load_checked(&mem(&[("g.ron", text)]), "g.ron", &reg, &[]).unwrap();
    let mut rt = Runtime::new(g, 0).unwrap();
    let ch = rt
        .channel("c.health")
        .expect("the health output is a channel");
    // base rate 100 Hz: one tick per release. c's release j reads src's k = j - 1
    // (published one period after release j - 1); its health is published at j + 1.
    // By tick 31 (exclusive) the releases j <= 29 are published: values 0..=28, of
    // which 11..=28 (18 of them) are above 10.
    assert_eq!(rt.run_until(31, &mut ()), RunEnd::Duration { tick: 31 });
    let (h, t) = rt.read::<Health>(ch).unwrap();
    assert_eq!((h.counts[..2].to_vec(), t), (vec![0, 18], 30));
    assert_eq!(rt.channel_name(ch), "c.health");
    // a counter the health port does not declare is a fault
    struct Undeclared;
    impl Block for Undeclared {
        fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
            io.count(Counter::new(2, "other", ""));
        }
    }
    let s = BlockSpec {
        build: |_, _| Ok(Box::new(Undeclared)),
        ..checker_spec()
    };
    let mut h = BlockHarness::new(&s, &[], 100).unwrap();
    assert_eq!(
        h.try_step().unwrap_err().to_string(),
        "counter 2 `other` is not declared by the block's `health` output"
    );
}
