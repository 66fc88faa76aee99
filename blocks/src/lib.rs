//! The DART navigation stack's algorithms as pure blocks (thesis chapters 3-5), one
//! file per algorithm, named after it. Each file exports `pub const SPEC: BlockSpec`
//! and is listed in [`all`].

use dart_framework::BlockSpec;

pub mod hover;
pub mod hybrid_mixer;
pub mod mixer_link;
pub mod ppm;
pub mod rc_encoding;
pub mod sbus;

/// Every block kind of this crate.
pub fn all() -> Vec<BlockSpec> {
    vec![
        hover::SPEC,
        rc_encoding::SPEC,
        hybrid_mixer::SPEC,
        ppm::ENCODE_SPEC,
        ppm::DECODE_SPEC,
        sbus::ENCODE_SPEC,
        sbus::DECODE_SPEC,
        mixer_link::ENCODE_SPEC,
        mixer_link::DECODE_SPEC,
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
