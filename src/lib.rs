//! The parts of the `dart` command line that tests, benches and tools share: the full
//! block registry of the binary (flight blocks, vision, simulator) and the built-in
//! graph files, and the CSV engine of `dart block` (in the library so that the fuzz
//! targets of `fuzz/` reach it).

pub mod block_csv;

use dart_framework::Registry;
use dart_framework::graph::MemSource;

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
