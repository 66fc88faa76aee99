//! `dart-sim`: the built-in simulator, apart from the flight code (DESIGN.md §3): pure,
//! seeded blocks so that a simulated mission runs in lockstep and replays bit-exactly
//! (docs/simulator.md). Nothing in `dart-blocks` or `dart-vision` depends on this crate;
//! the `dart` binary combines the registries.
//!
//! * [`quadrotor`]: 6-DOF rigid-body plant with rotor lag, RK4 at >= 1 kHz.
//! * [`flight_controller`]: a commercial flight controller in angle mode.
//! * [`imu_sensor`]: gyro and accelerometer with white noise, bias walk, vibration.
//! * [`marker_camera`]: marker/gate-tag detections with gimbal, FOV, noise, latency.
//! * [`camera_render`]: the camera's rendered view of the tags (for the real detector).
//! * [`camera_pose`]: a fixed camera pose for vision graphs and demos.
//! * [`t265`]: the RealSense T265 pose with latency, white noise and drift.
//! * [`pilot`]: the human pilot: sticks centred, hover throttle, mode switches.
//! * [`fault`]: fault windows of the simulated devices (`faults` parameters);
//!   [`link_fault`]: a serial wire with loss and corruption (docs/faults.md).
//! * Weather and realism of the plant (docs/simulator.md): [`wind`] (steady wind,
//!   [`dryden`] turbulence, [`discrete_gust`]s), [`battery`] sag, [`thrust_spread`],
//!   [`rotor_torque_turbulence`],
//!   [`ground_effect`]; [`rotor_vibration`] of the IMU.
//! * [`world`]: the world description (markers and gates) shared by the above.
//! * [`noise_table`], [`noise_fit`]: the modelled camera's noise table and its fit to
//!   rendered frames through the real detector (`dart vision-fit`).
//! * [`scene`]: look-at camera poses and single-tag renders for tests, benches and tools.
//!
//! The world frame is the fixed frame of `frames.rs`; gravity is (0, −9.81, 0).

use dart_framework::BlockSpec;

pub mod airframe;
pub mod battery;
pub mod camera_pose;
pub mod camera_render;
pub mod delay;
pub mod discrete_gust;
pub mod dryden;
pub mod fault;
pub mod flight_controller;
pub mod ground_effect;
pub mod imu_sensor;
pub mod link_fault;
pub mod marker_camera;
pub mod noise_fit;
pub mod noise_table;
pub mod pilot;
pub mod quadrotor;
pub mod rotor_torque_turbulence;
pub mod rotor_vibration;
pub mod scene;
pub mod t265;
pub mod thrust_spread;
pub mod wind;
pub mod world;

/// Every block kind of the simulator.
pub fn all() -> Vec<BlockSpec> {
    vec![
        camera_pose::SPEC,
        camera_render::SPEC,
        flight_controller::SPEC,
        imu_sensor::SPEC,
        link_fault::SPEC,
        marker_camera::SPEC,
        pilot::SPEC,
        quadrotor::SPEC,
        t265::SPEC,
    ]
}

/// A standard normal sample from the block's generator.
pub(crate) fn gauss(rng: &mut impl rand::Rng) -> f64 {
    dart_framework::math::gauss(rng)
}

/// A 3-vector of independent standard normal samples.
pub(crate) fn gauss3(rng: &mut impl rand::Rng) -> nalgebra::Vector3<f64> {
    let x = gauss(rng);
    let y = gauss(rng);
    let z = gauss(rng);
    nalgebra::Vector3::new(x, y, z)
}

/// The finite check every block applies to its inputs.
pub(crate) fn finite_state(s: &dart_framework::msg::BodyState) -> bool {
    s.p_fixed.iter().all(|v| v.is_finite())
        && s.v_fixed.iter().all(|v| v.is_finite())
        && s.q_fixed_body.coords.iter().all(|v| v.is_finite())
        && s.w_body.iter().all(|v| v.is_finite())
        && s.f_body.iter().all(|v| v.is_finite())
        && s.rotor_speed.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use dart_framework::exec::{Observer, Runtime};
    use dart_framework::graph::{MemSource, load_checked};
    use dart_framework::msg::{AnySlot, BodyState, MarkerDetections, Pose, fnv1a};
    use dart_framework::{Registry, Tick};

    /// A hovering DART-2 with every simulator block (no RC link blocks: the pilot
    /// feeds the FC directly).
    pub(crate) const HOVER_GRAPH: &str = r#"(
        blocks: {
            "pilot": (kind: "pilot", rate: 44),
            "fc": (kind: "flight_controller", rate: 500),
            "plant": (kind: "quadrotor", rate: 1000),
            "imu": (kind: "imu_sensor", rate: 200),
            "camera": (kind: "marker_camera", rate: 60, params: (gimbal: "3dof")),
            "t265": (kind: "t265", rate: 200),
        },
        wires: [
            "pilot.rc -> fc.rc",
            "plant.state -> fc.state",
            "fc.motors -> plant.motors",
            "plant.state -> imu.state",
            "plant.state -> camera.state",
            "plant.state -> t265.state",
        ],
    )"#;

    struct Hash(u64, u64, Vec<u8>);
    impl Observer for Hash {
        fn published(&mut self, tick: Tick, channel: usize, slot: &dyn AnySlot) {
            self.2.clear();
            slot.encode(&mut self.2);
            self.0 = self.0.rotate_left(5) ^ fnv1a(&self.2) ^ tick ^ (channel as u64);
            self.1 += 1;
        }
    }

    fn run(seed: u64, seconds: u64) -> (u64, u64, Runtime) {
        let reg = Registry::build(&[&crate::all()]).unwrap();
        let src = MemSource {
            files: vec![("hover.ron".into(), HOVER_GRAPH.into())],
        };
        let g = load_checked(&src, "hover.ron", &reg, &[]).unwrap_or_else(|e| {
            panic!("{:?}", e.iter().map(|e| e.to_string()).collect::<Vec<_>>())
        });
        assert_eq!(g.time.base_hz, 33_000);
        let mut rt = Runtime::new(g, seed).unwrap();
        let mut h = Hash(0, 0, Vec::new());
        rt.run_until(seconds * 33_000, &mut h);
        (h.0, h.1, rt)
    }

    #[test]
    fn simulated_hover_is_deterministic_and_stays_put() {
        let (a, n, rt) = run(1, 2);
        let (b, m, _) = run(1, 2);
        assert_eq!((a, n), (b, m), "same seed, same bits");
        let (c, _, _) = run(2, 2);
        assert_ne!(a, c, "the seed reaches the noise");
        let (s, _) = rt
            .read::<BodyState>(rt.channel("plant.state").unwrap())
            .unwrap();
        // open-loop hover through the RC quantisation: within a few cm after 2 s
        assert!(
            (s.p_fixed - nalgebra::Vector3::new(0.0, 0.0, 4.0)).norm() < 0.05,
            "{:?}",
            s.p_fixed
        );
        let (m, tick) = rt
            .read::<MarkerDetections>(rt.channel("camera.markers").unwrap())
            .unwrap();
        assert_eq!(tick - m.capture_tick, 4950, "0.15 s at 33 kHz");
        assert!(m.count == 1 || m.count == 0);
        let (p, _) = rt.read::<Pose>(rt.channel("t265.pose").unwrap()).unwrap();
        assert!(p.valid && (p.p_fixed - s.p_fixed).norm() < 0.02);
    }

    #[test]
    fn latency_that_is_not_whole_periods_is_a_build_error() {
        let reg = Registry::build(&[&crate::all()]).unwrap();
        let text = HOVER_GRAPH.replace(
            r#"rate: 60, params: (gimbal: "3dof")"#,
            r#"rate: 30, params: (gimbal: "3dof")"#,
        );
        let src = MemSource {
            files: vec![("hover.ron".into(), text)],
        };
        // the graph check builds every block, so the build error is a graph error
        let e = match load_checked(&src, "hover.ron", &reg, &[]) {
            Ok(_) => String::new(),
            Err(es) => es
                .iter()
                .map(|e| e.to_string())
                .collect::<Vec<_>>()
                .join("\n"),
        };
        assert!(e.contains("latency") && e.contains("4.500 periods"), "{e}");
    }
}
