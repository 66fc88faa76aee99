//! The parts of the `dart` command line that tests, benches and tools share: the full
//! block registry of the binary (flight blocks, vision, simulator) and the built-in
//! graph files.

use dart_framework::Registry;
use dart_framework::graph::MemSource;
use dart_framework::record::Platform;

/// Every block kind of the binary: the flight code (`dart-blocks`, `dart-vision`) and
/// the simulator (`dart-sim`), which is kept apart from what flies.
pub fn registry() -> Registry {
    Registry::new()
        .with(&dart_blocks::all())
        .with(&dart_vision::all())
        .with(&dart_sim::all())
}

/// The graph files compiled into the binary (`graphs/files/`).
pub fn builtin_graphs() -> MemSource {
    MemSource {
        files: dart_graphs::FILES
            .iter()
            .map(|(n, t)| (n.to_string(), t.to_string()))
            .collect(),
    }
}

/// This machine as the logs record it and replay compares it (docs/determinism.md):
/// architecture and CPU features, plus the libraries of the non-portable
/// `marker_detector` and how their math is computed.
pub fn platform() -> Platform {
    dart_vision::platform_libraries()
        .into_iter()
        .fold(Platform::current(), |p, (k, v)| p.with(k, v))
}
