//! `dart sim --compare GRAPH...`: every variant flies exactly the run that `dart sim
//! GRAPH` flies alone (same scenario, seed, options), so the comparison table holds
//! each variant's own figures; the Fig. 4.14 plot is written.

mod common;
use common::{dart, json_f64, sim_json, tmp};

#[test]
fn compare_flies_each_variant_as_a_single_run_would() {
    let dir = tmp("compare", "report");
    let variants = ["dart10_fcf_cf", "dart12_scf_mf_3dof"];
    let common = ["--scenario", "line", "--duration", "12", "--seed", "4"];
    let mut args = vec!["sim", "--compare"];
    args.extend(variants);
    args.extend(common);
    args.extend(["--report", dir.to_str().unwrap(), "--json"]);
    let (code, out, err) = dart(&args);
    // a 12 s window of the line mission does not complete it: exit 1, like `dart sim`
    assert_eq!(code, 1, "{out}{err}");
    let all: serde_json::Value =
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}{err}"));
    let all = all.as_array().unwrap();
    assert_eq!(all.len(), 2);
    for (g, v) in variants.iter().zip(all) {
        let mut single = vec![*g];
        single.extend(common);
        let (_, alone) = sim_json(&single);
        for path in [
            ["sigma_estimate_cm", "x"],
            ["sigma_estimate_cm", "y"],
            ["sigma_estimate_cm", "z"],
            ["sigma_truth_cm", "y"],
        ] {
            assert_eq!(json_f64(v, &path), json_f64(&alone, &path), "{g} {path:?}");
        }
        assert_eq!(v["samples"], alone["samples"], "{g}");
        assert_eq!(v["graph"], alone["graph"]);
    }
    // the thesis's ordering (4.6.2): SCF-MF-3DOF holds the altitude better than FCF-CF
    assert!(
        json_f64(&all[1], &["sigma_estimate_cm", "y"])
            < json_f64(&all[0], &["sigma_estimate_cm", "y"]),
        "{out}"
    );
    let png = std::fs::read(dir.join("compare.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 1200);
    // the table: one row per variant, the same figures
    let mut args = vec!["sim", "--compare"];
    args.extend(variants);
    args.extend(common);
    args.extend(["--report", dir.to_str().unwrap()]);
    let (_, table, _) = dart(&args);
    for (g, v) in variants.iter().zip(all) {
        let row = table
            .lines()
            .find(|l| l.starts_with(&format!("{g}.ron")) || l.starts_with(g))
            .unwrap_or_else(|| panic!("{g}:\n{table}"));
        let y: f64 = row.split_whitespace().nth(2).unwrap().parse().unwrap();
        assert!(
            (y - json_f64(v, &["sigma_estimate_cm", "y"])).abs() < 5e-4,
            "{row}"
        );
    }
    // a positional graph next to --compare is refused with a word on why
    let (code, _, err) = dart(&["sim", "dart10_fcf_cf", "--compare", "dart10_fcf_mf"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("--compare takes the graphs to compare itself"),
        "{err}"
    );
    assert!(
        table.starts_with("comparison of 2 variants, line scenario, seed 4"),
        "{table}"
    );
    // graphs of different missions are not compared (the scenario is the graphs')
    let (code, _, err) = dart(&["sim", "--compare", "dart10_fcf_mf", "dart2_gates"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("dart10_fcf_mf flies the line mission and dart2_gates the gates"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
