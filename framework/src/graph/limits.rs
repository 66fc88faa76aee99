//! Bounds on a graph, so that no input can make loading or checking take unbounded
//! memory or time (`dart graph check /dev/zero`, files that include each other
//! thousands of times). Each bound is named in the error that reports it.

/// Largest graph file, bytes (1 MiB; the built-in graphs are 1-3 kB). The merged
/// graph (`dart graph expand`, the text stored in logs) must fit it too, so that it is
/// itself a graph file.
pub const MAX_FILE_BYTES: u64 = 1 << 20;

/// Most bytes read for one graph, all its files together (8 MiB).
pub const MAX_TOTAL_BYTES: u64 = 8 << 20;

/// Most distinct files in one graph (a file included several times counts once).
pub const MAX_FILES: usize = 64;

/// Most `include` entries followed for one graph, repeats included.
pub const MAX_INCLUDE_ENTRIES: usize = 256;

/// Most blocks in one graph.
pub const MAX_BLOCKS: usize = 1024;

/// Most wires in one graph.
pub const MAX_WIRES: usize = 8192;

/// `1 MiB`, `8 MiB`.
pub fn mib(bytes: u64) -> String {
    format!("{} MiB", bytes >> 20)
}
