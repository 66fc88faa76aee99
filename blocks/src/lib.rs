//! The DART navigation stack's algorithms as pure blocks (thesis chapters 3-5), one
//! file per algorithm, named after it. Each file exports `pub const SPEC: BlockSpec`
//! and is listed in [`all`].

use dart_framework::BlockSpec;

pub mod camera_model;
pub mod complementary_attitude;
pub mod control_routine;
pub mod gate_endpoints;
pub mod go_to_point;
pub mod hover;
pub mod line_trajectory;
pub mod madgwick;
pub mod pid;
pub mod pid3d;
pub mod planner_core;
pub mod update_map;

/// Every block kind of this crate.
pub fn all() -> Vec<BlockSpec> {
    vec![
        hover::SPEC,
        madgwick::SPEC,
        complementary_attitude::SPEC,
        planner_core::SPEC,
        control_routine::SPEC,
        line_trajectory::SPEC,
    ]
}

#[cfg(test)]
mod tests {
    #[test]
    fn registry_is_consistent() {
        let r = dart_framework::Registry::new().with(&super::all());
        r.self_check().unwrap();
        assert_eq!(r.iter().count(), super::all().len(), "duplicate kind names");
    }
}
