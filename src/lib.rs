//! The parts of the `dart` command line that tests, benches and tools share: the full
//! block registry of the binary (flight blocks, vision, simulator) and the built-in
//! graph files, and the CSV engine of `dart block` (in the library so that the fuzz
//! targets of `fuzz/` reach it).

pub mod block_csv;

pub mod docs;

use dart_framework::Registry;
use dart_framework::graph::MemSource;
use dart_framework::record::Platform;
use dart_framework::registry::RegistryError;

/// Every block kind of the binary: the flight code (`dart-blocks`, `dart-vision`) and
/// the simulator (`dart-sim`), which is kept apart from what flies. Checked
/// ([`Registry::build`]) on every start: a spec whose port list is out of order stops
/// the binary before anything runs.
pub fn registry() -> Result<Registry, RegistryError> {
    Registry::build(&[&dart_blocks::all(), &dart_vision::all(), &dart_sim::all()])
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
