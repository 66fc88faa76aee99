//! Lockstep speed of the full DART-2 gate-mission graph with the simulator (issue:
//! simulator, target >= 1000x real time on one core): 10 s of logical time per
//! iteration; the throughput reads as simulated seconds per wall second... in
//! elements: one element = one simulated millisecond.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dart_framework::exec::Runtime;
use dart_framework::graph::{self, MemSource};

fn bench(c: &mut Criterion) {
    let src = MemSource {
        files: dart_graphs::FILES
            .iter()
            .map(|(n, t)| (n.to_string(), t.to_string()))
            .collect(),
    };
    let reg = dart::registry().expect("registry");
    let g =
        graph::load_checked(&src, "dart2_gates.ron", &reg, &[]).unwrap_or_else(|e| panic!("{e:?}"));
    let seconds = 10.0;
    let end = g.time.ticks(seconds).expect("duration");
    let mut group = c.benchmark_group("mission");
    group.sample_size(10);
    group.throughput(Throughput::Elements((seconds * 1000.0) as u64));
    group.bench_function("dart2_gates_10s", |b| {
        b.iter_batched(
            || Runtime::new(g.clone(), 1).unwrap(),
            |mut rt| rt.run_until(end, &mut ()),
            criterion::BatchSize::LargeInput,
        )
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
