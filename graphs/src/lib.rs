//! The graph files of `graphs/files/`, compiled into the binary so that `dart sim`
//! and `dart run NAME` work from any directory. On disk they are ordinary RON files:
//! `dart graph check graphs/files/*.ron`.

/// (file name, text) of every built-in graph.
pub const FILES: &[(&str, &str)] = &[
    (
        "example_hover.ron",
        include_str!("../files/example_hover.ron"),
    ),
    ("sim_hover.ron", include_str!("../files/sim_hover.ron")),
];
