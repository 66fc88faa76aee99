//! The graph files of `graphs/files/`, compiled into the binary so that `dart sim`
//! and `dart run NAME` work from any directory. On disk they are ordinary RON files:
//! `dart graph check graphs/files/*.ron`.

/// (file name, text) of every built-in graph.
pub const FILES: &[(&str, &str)] = &[
    (
        "dart10_fcf_cf.ron",
        include_str!("../files/dart10_fcf_cf.ron"),
    ),
    (
        "dart10_fcf_cf_rendered.ron",
        include_str!("../files/dart10_fcf_cf_rendered.ron"),
    ),
    (
        "dart10_fcf_mf.ron",
        include_str!("../files/dart10_fcf_mf.ron"),
    ),
    (
        "dart10_fcf_mf_rendered.ron",
        include_str!("../files/dart10_fcf_mf_rendered.ron"),
    ),
    (
        "dart11_scf_mf_2dof.ron",
        include_str!("../files/dart11_scf_mf_2dof.ron"),
    ),
    (
        "dart11_scf_mf_2dof_rendered.ron",
        include_str!("../files/dart11_scf_mf_2dof_rendered.ron"),
    ),
    (
        "dart12_scf_mf_3dof.ron",
        include_str!("../files/dart12_scf_mf_3dof.ron"),
    ),
    (
        "dart12_scf_mf_3dof_rendered.ron",
        include_str!("../files/dart12_scf_mf_3dof_rendered.ron"),
    ),
    ("dart1_nav.ron", include_str!("../files/dart1_nav.ron")),
    ("dart2_gates.ron", include_str!("../files/dart2_gates.ron")),
    (
        "dart2_gates_rendered.ron",
        include_str!("../files/dart2_gates_rendered.ron"),
    ),
    ("dart2_nav.ron", include_str!("../files/dart2_nav.ron")),
    (
        "example_hover.ron",
        include_str!("../files/example_hover.ron"),
    ),
    ("sim_dart1.ron", include_str!("../files/sim_dart1.ron")),
    ("sim_dart2.ron", include_str!("../files/sim_dart2.ron")),
    ("sim_hover.ron", include_str!("../files/sim_hover.ron")),
];
