//! The port, health-counter and parameter tables of docs/*.md are generated from the
//! registry (`dart::docs`): this test fails when a generated section differs from what
//! the registry gives now, or when a block kind has no section. `cargo xtask docs`
//! (this test with `DART_BLESS_DOCS=1`) rewrites the sections.

use std::path::Path;

fn pages() -> Vec<(std::path::PathBuf, String)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs");
    let mut v: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .map(|p| {
            let t = std::fs::read_to_string(&p).unwrap();
            (p, t)
        })
        .collect();
    v.sort();
    v
}

#[test]
fn generated_doc_sections_match_the_registry() {
    let reg = dart::registry().unwrap();
    let bless = std::env::var_os("DART_BLESS_DOCS").is_some();
    let mut stale = Vec::new();
    for (path, text) in pages() {
        let synced =
            dart::docs::sync(&text, &reg).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        if synced != text {
            if bless {
                std::fs::write(&path, &synced).unwrap();
            } else {
                stale.push(path.display().to_string());
            }
        }
    }
    assert!(
        stale.is_empty(),
        "generated sections differ from the registry in {stale:?}: run `cargo xtask docs`"
    );
}

#[test]
fn every_block_and_driver_kind_has_a_generated_section() {
    let reg = dart::registry().unwrap();
    let documented: Vec<String> = pages()
        .iter()
        .flat_map(|(_, t)| dart::docs::kinds(t))
        .collect();
    let missing: Vec<&str> = reg
        .iter()
        .map(|s| s.kind)
        .chain(reg.drivers().map(|d| d.kind))
        .filter(|k| !documented.iter().any(|d| d == k))
        .collect();
    assert!(
        missing.is_empty(),
        "no `<!-- generated: KIND -->` section in docs/*.md for {missing:?}"
    );
    let mut sorted = documented.clone();
    sorted.sort();
    sorted.dedup();
    assert_eq!(sorted.len(), documented.len(), "a kind has two sections");
}

#[test]
fn sync_rewrites_a_section_and_reports_mistakes() {
    let reg = dart::registry().unwrap();
    let hover = reg.get("hover").unwrap();
    let text = "intro\n<!-- generated: hover -->\nold table\n<!-- end generated -->\nrest\n";
    let synced = dart::docs::sync(text, &reg).unwrap();
    assert_eq!(
        synced,
        format!(
            "intro\n<!-- generated: hover -->\n\n{}\n<!-- end generated -->\nrest\n",
            dart::docs::markdown(hover)
        )
    );
    // the generated text lists every port and parameter of the spec
    for name in hover
        .outputs
        .iter()
        .map(|p| p.name)
        .chain(hover.params.iter().map(|p| p.name))
    {
        assert!(synced.contains(&format!("| `{name}` |")), "{name}");
    }
    let e = dart::docs::sync("a\n<!-- generated: hovr -->\n", &reg).unwrap_err();
    assert_eq!(e.to_string(), "line 2: unknown block kind `hovr`");
    let e = dart::docs::sync("<!-- generated: hover -->\nx\n", &reg).unwrap_err();
    assert_eq!(
        e.to_string(),
        "line 1: `<!-- generated: hover -->` without `<!-- end generated -->`"
    );
    // one table for kinds that are identical, an error for kinds that are not
    let four =
        "<!-- generated: fcf_cf fcf_mf scf_mf_2dof scf_mf_3dof -->\n<!-- end generated -->\n";
    let t = dart::docs::sync(four, &reg).unwrap();
    assert!(
        t.contains("`fcf_cf`, `fcf_mf`, `scf_mf_2dof`, `scf_mf_3dof` (identical"),
        "{t}"
    );
    let e = dart::docs::sync(
        "<!-- generated: fcf_cf hover -->\n<!-- end generated -->\n",
        &reg,
    )
    .unwrap_err();
    assert_eq!(
        e,
        dart::docs::DocsError::Group {
            line: 1,
            source: dart::docs::GroupError::Differ {
                first: "fcf_cf".into(),
                other: "hover".into()
            }
        }
    );
    assert!(
        e.to_string()
            .starts_with("line 1: `fcf_cf` and `hover` differ"),
        "{e}"
    );
}

#[test]
fn the_readme_shows_the_compiled_block_file_verbatim() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let file = std::fs::read_to_string(root.join("blocks/tests/readme_block.rs")).unwrap();
    assert!(
        readme.contains(&format!("```rust\n{file}```\n")),
        "README.md's block example differs from blocks/tests/readme_block.rs"
    );
    // and it names the files a new block touches
    for f in [
        "blocks/src/lib.rs",
        "docs/FAMILY.md",
        "graphs/files/",
        "cargo xtask docs",
    ] {
        assert!(readme.contains(f), "README does not mention {f}");
    }
}
