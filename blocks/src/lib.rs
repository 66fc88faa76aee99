//! The DART navigation stack's algorithms as pure blocks (thesis chapters 3-5), one
//! file per algorithm, named after it. Each file exports `pub const SPEC: BlockSpec`
//! and is listed in [`all`].

use dart_framework::BlockSpec;

pub mod fcf_cf;
pub mod fcf_mf;
pub mod hover;
pub mod latency_filter;
pub mod position_common;
pub mod scf_mf_2dof;
pub mod scf_mf_3dof;

/// Every block kind of this crate.
pub fn all() -> Vec<BlockSpec> {
    vec![
        hover::SPEC,
        fcf_cf::SPEC,
        fcf_mf::SPEC,
        scf_mf_2dof::SPEC,
        scf_mf_3dof::SPEC,
        latency_filter::SPEC,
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
