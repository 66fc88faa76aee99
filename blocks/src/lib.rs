//! The DART navigation stack's algorithms as pure blocks (thesis chapters 3-5), one
//! file per algorithm, named after it. Each file exports `pub const SPEC: BlockSpec`
//! and is listed in [`all`].

use dart_framework::BlockSpec;

pub mod hover;
pub mod sim;

/// Every block kind of this crate.
pub fn all() -> Vec<BlockSpec> {
    vec![
        hover::SPEC,
        sim::quadrotor::SPEC,
        sim::flight_controller::SPEC,
        sim::imu_sensor::SPEC,
        sim::marker_camera::SPEC,
        sim::t265::SPEC,
        sim::pilot::SPEC,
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
