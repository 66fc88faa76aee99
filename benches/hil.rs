//! Lockstep hardware in the loop over UDP loopback (issue 13, targets: >= 50x real time
//! for the gate mission with modelled vision, >= 1x with rendered frames): the server's
//! `hil_dart2` (`hil_dart2_rendered`) and the drone's `dart2_drone` each on its own
//! thread with its own socket, exchanging windows as `dart sim-server` and `dart run
//! --lockstep --sim` do. One element = one simulated millisecond: elements/s / 1000 is
//! the speed as a multiple of real time.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dart::hil::link::{Link, NetFaults};
use dart::hil::{self, Side};
use dart_framework::exec::Runtime;
use std::net::UdpSocket;
use std::time::Duration;

fn session(mission: &str, seconds: f64) {
    let server_graph = dart::load::load_runnable(mission, &[]).unwrap();
    let drone_graph = dart::load::load_runnable("dart2_drone.ron", &[]).unwrap();
    let mut server = Runtime::new(server_graph, 1).unwrap();
    let probe = Runtime::new(drone_graph.clone(), 1).unwrap();
    let hello = hil::hello(&probe, "dart2_drone", 1, seconds);
    let plan = hil::plan(&server, &hello, &["planner.setpoint", "planner.status"]).unwrap();
    for &b in &plan.drone_blocks {
        server.replace_with_feed(b);
    }
    let mut drone = Runtime::new(hil::rebase(drone_graph, &plan.welcome).unwrap(), 1).unwrap();
    for b in &plan.welcome.replace {
        let i = drone.graph.block(b).unwrap();
        drone.replace_with_feed(i);
    }
    let drone_side = Side {
        send: plan
            .welcome
            .send
            .iter()
            .map(|n| drone.channel(n).unwrap())
            .collect(),
        recv: plan
            .welcome
            .receive
            .iter()
            .map(|n| drone.channel(n).unwrap())
            .collect(),
        scale: 1,
    };
    let server_side = Side {
        send: plan.feeds.clone(),
        recv: plan.fed.clone(),
        scale: 1,
    };
    let (a, b) = (
        UdpSocket::bind("127.0.0.1:0").unwrap(),
        UdpSocket::bind("127.0.0.1:0").unwrap(),
    );
    // as both commands do (a rendered frame is a burst of 380 datagrams)
    dart::hil::link::size_buffers(&a, 8 << 20);
    dart::hil::link::size_buffers(&b, 8 << 20);
    let (aa, ba) = (a.local_addr().unwrap(), b.local_addr().unwrap());
    let t = Duration::from_secs(5);
    let mut server_link = Link::new(a, ba, 1, t, NetFaults::default(), 1);
    let mut drone_link = Link::new(b, aa, 1, t, NetFaults::default(), 2);
    let welcome = plan.welcome.clone();
    std::thread::scope(|s| {
        s.spawn(|| {
            let mut never = |_: u64| false;
            hil::run_lockstep(
                &mut server,
                &mut server_link,
                &server_side,
                &welcome,
                &mut (),
                &mut never,
            )
            .unwrap();
        });
        let mut never = |_: u64| false;
        hil::run_lockstep(
            &mut drone,
            &mut drone_link,
            &drone_side,
            &plan.welcome,
            &mut (),
            &mut never,
        )
        .unwrap();
    });
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("hil");
    group.sample_size(10);
    let seconds = 10.0;
    group.throughput(Throughput::Elements((seconds * 1000.0) as u64));
    group.bench_function("lockstep_udp_dart2_gates_modelled_10s", |b| {
        b.iter(|| session("hil_dart2.ron", seconds))
    });
    let seconds = 2.0;
    group.throughput(Throughput::Elements((seconds * 1000.0) as u64));
    group.bench_function("lockstep_udp_dart2_gates_rendered_2s", |b| {
        b.iter(|| session("hil_dart2_rendered.ron", seconds))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
