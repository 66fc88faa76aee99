//! Executor overhead per block step and lockstep throughput (issue: framework core, item 8).
//!
//! * `step/bare`: one trivial step called directly (the cost of the step itself).
//! * `chain/N`: a chain of N trivial blocks at 200 Hz run for 1 s of logical time through
//!   the lockstep executor; throughput is block steps per second. Overhead per block step
//!   = time per element of `chain/N` minus `step/bare`.
//! * `ticks/thesis_rates`: base ticks per second for blocks at 200/44/30/22/20 Hz.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dart_framework::exec::Runtime;
use dart_framework::graph::{self, MemSource};
use dart_framework::msg::{AnySlot, Scalar, Slot};
use dart_framework::{Block, BlockSpec, Context, In, Io, Out, RateSpec, Registry};
use rand::SeedableRng;
use std::hint::black_box;

const X: In<Scalar> = In::new(0, "x", "");
const Y: Out<Scalar> = Out::new(0, "y", "");

struct Pass;
impl Block for Pass {
    fn step(&mut self, io: &mut Io<'_>, _: &mut Context<'_>) {
        let v = io.read(X).map_or(1.0, |s| s.value);
        io.write(Y, Scalar { value: v + 1.0 });
    }
}

const PASS: BlockSpec = BlockSpec {
    kind: "pass",
    doc: "y = x + 1",
    inputs: &[X.spec()],
    outputs: &[Y.spec()],
    params: &[],
    rates: RateSpec::Range {
        min: 1,
        max: 10_000,
    },
    default_rate: 200,
    build: |_, _| Ok(Box::new(Pass)),
    portable: true,
};

fn chain_graph(n: usize, rates: &[u32]) -> dart_framework::Graph {
    let mut blocks = String::new();
    let mut wires = String::new();
    for i in 0..n {
        let r = rates[i % rates.len()];
        blocks.push_str(&format!("\"b{i}\": (kind: \"pass\", rate: {r}),\n"));
        if i > 0 {
            wires.push_str(&format!("\"b{}.y -> b{i}.x\",\n", i - 1));
        }
    }
    let text = format!("(blocks: {{ {blocks} }}, wires: [ {wires} ])");
    let src = MemSource {
        files: vec![("g.ron".into(), text)],
    };
    graph::load_checked(
        &src,
        "g.ron",
        &Registry::build(&[&[PASS]]).expect("registry"),
        &[],
    )
    .unwrap_or_else(|e| panic!("{e:?}"))
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("executor");
    // the step itself, called directly
    let input: Box<dyn AnySlot> = Box::new(Slot {
        value: Scalar { value: 1.0 },
        tick: Some(0),
    });
    let inputs = [Some(&*input)];
    let mut outputs: Vec<Box<dyn AnySlot>> = vec![Box::new(Slot::<Scalar>::default())];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut stop = None;
    let mut blk = Pass;
    g.throughput(Throughput::Elements(1));
    g.bench_function("step/bare", |b| {
        b.iter(|| {
            let mut io = Io::new(&PASS, &inputs, &mut outputs, None);
            let mut ctx = Context::for_tool(0, 0, 200, &mut rng, &mut stop);
            blk.step(black_box(&mut io), &mut ctx);
        })
    });
    for n in [1usize, 10, 50] {
        let graph = chain_graph(n, &[200]);
        let end = graph.time.ticks(1.0).expect("duration");
        g.throughput(Throughput::Elements((n * 200) as u64));
        g.bench_function(format!("chain/{n}"), |b| {
            b.iter_batched(
                || Runtime::new(graph.clone(), 0).unwrap(),
                |mut rt| rt.run_until(end, &mut ()),
                criterion::BatchSize::SmallInput,
            )
        });
    }
    let graph = chain_graph(10, &[200, 44, 30, 22, 20]);
    let end = graph.time.ticks(1.0).expect("duration");
    g.throughput(Throughput::Elements(end));
    g.bench_function("ticks/thesis_rates", |b| {
        b.iter_batched(
            || Runtime::new(graph.clone(), 0).unwrap(),
            |mut rt| rt.run_until(end, &mut ()),
            criterion::BatchSize::SmallInput,
        )
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
