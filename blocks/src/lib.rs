//! The DART navigation stack's algorithms as pure blocks (thesis chapters 3-5), one
//! file per algorithm, named after it. Each block file exports a `pub const SPEC:
//! BlockSpec` (or several) and is listed in [`all`].

use dart_framework::BlockSpec;

pub mod autopilot_mode;
pub mod camera_model;
pub mod complementary_attitude;
pub mod control_routine;
pub mod fcf_cf;
pub mod fcf_mf;
pub mod gate_endpoints;
pub mod go_to_point;
pub mod hover;
pub mod hybrid_mixer;
pub mod latency_filter;
pub mod line_trajectory;
mod link_health;
pub mod link_mode;
pub mod madgwick;
pub mod mixer_link;
pub mod mixer_telemetry;
pub mod pid;
pub mod pid3d;
pub mod planner_core;
pub mod pose_ring;
pub mod position_common;
pub mod ppm;
pub mod rc_encoding;
pub mod sbus;
pub mod scf_mf_2dof;
pub mod scf_mf_3dof;
pub mod supervisor;
pub mod update_map;

/// Every block kind of this crate.
pub fn all() -> Vec<BlockSpec> {
    let v = vec![
        autopilot_mode::SPEC,
        complementary_attitude::SPEC,
        control_routine::SPEC,
        fcf_cf::SPEC,
        fcf_mf::SPEC,
        hover::SPEC,
        hybrid_mixer::SPEC,
        latency_filter::SPEC,
        line_trajectory::SPEC,
        link_mode::SPEC,
        madgwick::SPEC,
        mixer_link::ENCODE_SPEC,
        mixer_link::DECODE_SPEC,
        mixer_telemetry::SPEC,
        planner_core::SPEC,
        ppm::ENCODE_SPEC,
        ppm::DECODE_SPEC,
        rc_encoding::SPEC,
        sbus::ENCODE_SPEC,
        sbus::DECODE_SPEC,
        scf_mf_2dof::SPEC,
        scf_mf_3dof::SPEC,
    ];
    v
}

#[cfg(test)]
mod tests {
    #[test]
    fn registry_is_consistent() {
        let r = dart_framework::Registry::build(&[&super::all()]).unwrap();
        assert_eq!(r.iter().count(), super::all().len(), "duplicate kind names");
    }
}
