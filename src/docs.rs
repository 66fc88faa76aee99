//! Port, health-counter and parameter tables of the block docs, generated from the
//! registry so that they cannot drift from the code.
//!
//! A doc page holds, for each block kind it documents, a marked section
//!
//! ```text
//! <!-- generated: KIND -->
//! ...
//! <!-- end generated -->
//! ```
//!
//! whose body is [`markdown`] of the kind's spec (`dart blocks KIND --markdown` prints
//! it). A section may name several kinds (`<!-- generated: fcf_cf fcf_mf -->`) whose
//! ports, counters, parameters and rates are identical: the table is shown once, and a
//! difference is an error. `tests/docs.rs` fails when a section differs; `cargo xtask
//! docs` rewrites them.

use dart_framework::{BlockSpec, DriverSpec, PortSpec, Registry};

/// The opening marker of a generated section, before the kind.
pub const BEGIN: &str = "<!-- generated: ";
/// The closing marker.
pub const END: &str = "<!-- end generated -->";

/// The tables of one block kind: ports (with CSV columns), health counters, parameters.
pub fn markdown(s: &BlockSpec) -> String {
    format!(
        "`{}`: default rate {} Hz, allowed {}. {}\n\n{}",
        s.kind,
        s.default_rate,
        s.rates,
        cell(s.doc),
        tables(s)
    )
}

/// Why a section cannot be generated.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum GroupError {
    #[error("no block kind named")]
    NoKind,
    #[error(
        "`{first}` and `{other}` differ in ports, counters, parameters or rates: give each its own section"
    )]
    Differ { first: String, other: String },
}

/// Why a document's generated sections cannot be synchronised; `line` is 1-based.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum DocsError {
    #[error("line {line}: unknown block kind `{kind}`")]
    UnknownKind { line: usize, kind: String },
    #[error("line {line}: {source}")]
    Group { line: usize, source: GroupError },
    #[error("line {line}: `{BEGIN}{kinds} -->` without `{END}`")]
    Unterminated { line: usize, kinds: String },
}

/// The tables of one driver kind (`dart drivers KIND --markdown`): ports (outputs fed
/// from the device, inputs drained to it), health counters, parameters.
pub fn driver_markdown(d: &DriverSpec) -> String {
    let streams = if d.streams.is_empty() {
        String::new()
    } else {
        let s: Vec<String> = d.streams.iter().map(|s| format!("`{s}`")).collect();
        format!(
            " Byte streams (every sample matters; readers run at the driver's rate or faster): {}.",
            s.join(", ")
        )
    };
    format!(
        "Driver `{}`: at most {} publications per second per output by default (allowed {}).{streams} {}\n\n{}",
        d.kind,
        d.default_rate,
        d.rates,
        cell(d.doc),
        tables(&d.block_spec())
    )
}

/// One table for kinds with identical ports, counters, parameters and rates.
pub fn markdown_group(specs: &[&BlockSpec]) -> Result<String, GroupError> {
    let [first, rest @ ..] = specs else {
        return Err(GroupError::NoKind);
    };
    if rest.is_empty() {
        return Ok(markdown(first));
    }
    let head = |s: &BlockSpec| format!("{} Hz, allowed {}", s.default_rate, s.rates);
    for s in rest {
        if tables(s) != tables(first) || head(s) != head(first) {
            return Err(GroupError::Differ {
                first: first.kind.to_string(),
                other: s.kind.to_string(),
            });
        }
    }
    let names: Vec<String> = specs.iter().map(|s| format!("`{}`", s.kind)).collect();
    Ok(format!(
        "{} (identical ports and parameters): default rate {}.\n\n{}",
        names.join(", "),
        head(first),
        tables(first)
    ))
}

fn tables(s: &BlockSpec) -> String {
    let mut t = String::new();
    t.push_str(
        "| port | dir | type | required | meaning | CSV columns |\n|---|---|---|---|---|---|\n",
    );
    for (dir, ports) in [("in", s.inputs), ("out", s.outputs)] {
        for p in ports {
            let req = match (dir, p.required) {
                ("in", true) => "yes",
                ("in", false) => "no",
                _ => "",
            };
            t.push_str(&format!(
                "| `{}` | {dir} | `{}` | {req} | {} | {} |\n",
                p.name,
                p.msg.name,
                cell(p.doc),
                columns(p)
            ));
        }
    }
    if let Some(h) = s.health().filter(|h| !h.counters.is_empty()) {
        t.push_str(&format!(
            "\nHealth counters (`{}.counts.i`, published when one grows):\n\n| i | counter | counts |\n|---|---|---|\n",
            h.name
        ));
        for c in h.counters {
            t.push_str(&format!(
                "| {} | `{}` | {} |\n",
                c.index,
                c.name,
                cell(c.doc)
            ));
        }
    }
    if s.params.is_empty() {
        t.push_str("\nNo parameters.\n");
    } else {
        t.push_str("\n| parameter | type | unit | default | meaning |\n|---|---|---|---|---|\n");
        for p in s.params {
            let default = match p.default {
                None => "required".to_string(),
                Some(d) if d.len() > 48 => "see text".to_string(),
                Some(d) => format!("`{}`", d.replace('|', "\\|")),
            };
            t.push_str(&format!(
                "| `{}` | {} | {} | {default} | {} |\n",
                p.name,
                cell(&p.kind.to_string()),
                cell(p.unit),
                cell(p.doc)
            ));
        }
    }
    t
}

/// Text safe in a table cell: one line, pipes escaped.
fn cell(s: &str) -> String {
    s.split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .replace('|', "\\|")
}

/// The CSV columns of a port, compressed: array indices become `N`, and sibling leaves
/// are grouped (`pose.p_fixed.{x,y,z}`).
fn columns(p: &PortSpec) -> String {
    let mut seen: Vec<String> = Vec::new();
    for c in p.msg.columns() {
        let c = c
            .split('.')
            .map(|seg| {
                if seg.chars().all(|ch| ch.is_ascii_digit()) {
                    "N"
                } else {
                    seg
                }
            })
            .collect::<Vec<_>>()
            .join(".");
        if !seen.contains(&c) {
            seen.push(c);
        }
    }
    let mut groups: Vec<(String, Vec<String>)> = Vec::new();
    for c in seen {
        let (head, leaf) = match c.rsplit_once('.') {
            Some((h, l)) => (format!("{}.{h}", p.name), l.to_string()),
            None => (p.name.to_string(), c.clone()),
        };
        match groups.last_mut() {
            Some((h, leaves)) if *h == head && head != p.name => leaves.push(leaf),
            _ => groups.push((head, vec![leaf])),
        }
    }
    groups
        .iter()
        .map(|(h, leaves)| match leaves.as_slice() {
            [one] => format!("`{h}.{one}`"),
            many => format!("`{h}.{{{}}}`", many.join(",")),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// `text` with every generated section replaced by the registry's tables; an error
/// names the line of an unknown kind or an unterminated section.
pub fn sync(text: &str, reg: &Registry) -> Result<String, DocsError> {
    let mut out = String::new();
    let mut lines = text.split_inclusive('\n').enumerate();
    while let Some((n, line)) = lines.next() {
        out.push_str(line);
        let Some(rest) = line.trim_end().strip_prefix(BEGIN) else {
            continue;
        };
        let kind = rest.strip_suffix("-->").map(str::trim).unwrap_or("");
        if let Some(d) = reg.driver(kind) {
            let body = driver_markdown(d);
            loop {
                match lines.next() {
                    Some((_, l)) if l.trim_end() == END => {
                        out.push('\n');
                        out.push_str(&body);
                        out.push('\n');
                        out.push_str(l);
                        break;
                    }
                    Some(_) => {}
                    None => {
                        return Err(DocsError::Unterminated {
                            line: n + 1,
                            kinds: kind.to_string(),
                        });
                    }
                }
            }
            continue;
        }
        let specs = kind
            .split_whitespace()
            .map(|k| {
                reg.get(k).ok_or_else(|| DocsError::UnknownKind {
                    line: n + 1,
                    kind: k.to_string(),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let body = markdown_group(&specs).map_err(|source| DocsError::Group {
            line: n + 1,
            source,
        })?;
        loop {
            match lines.next() {
                Some((_, l)) if l.trim_end() == END => {
                    out.push('\n');
                    out.push_str(&body);
                    out.push('\n');
                    out.push_str(l);
                    break;
                }
                Some(_) => {}
                None => {
                    return Err(DocsError::Unterminated {
                        line: n + 1,
                        kinds: kind.to_string(),
                    });
                }
            }
        }
    }
    Ok(out)
}

/// The kinds with a generated section in `text`.
pub fn kinds(text: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| l.trim_end().strip_prefix(BEGIN))
        .filter_map(|r| r.strip_suffix("-->"))
        .flat_map(|k| k.split_whitespace().map(str::to_string))
        .collect()
}
