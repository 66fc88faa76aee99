//! The merged graph written back as one self-contained RON file: no includes, no
//! removals, every override applied, each block's process written on the block, the
//! driver nodes in a `drivers:` section, and no named values (each reference replaced
//! by its value), except in a partial base: there the values and the references stay,
//! so that a file including the merged base can still give a value again and have
//! every use follow.
//! `dart graph expand` prints it and logs store it; loading it gives the same graph
//! (same blocks in the same order, parameters, rates, deadlines, placement), so it
//! checks and runs identically.

use super::merge::Merged;

impl Merged {
    /// The merged graph as a single RON file with no includes.
    pub fn to_ron(&self) -> String {
        let mut s = String::from("// merged by dart: includes and overrides applied\n(\n");
        if self.partial {
            s.push_str("    partial: true,\n");
            if !self.values.is_empty() {
                s.push_str("    values: {\n");
                for v in &self.values {
                    s.push_str(&format!(
                        "        {:?}: {},\n",
                        v.name.text,
                        value(&v.value.text)
                    ));
                }
                s.push_str("    },\n");
            }
        }
        if let Some(r) = &self.recorder {
            s.push_str(&format!("    recorder: {:?},\n", r.text));
        }
        s.push_str("    blocks: {\n");
        self.entries_ron(&mut s, false);
        if self.decls.iter().any(|d| d.driver) {
            s.push_str("    },\n    drivers: {\n");
            self.entries_ron(&mut s, true);
        }
        s.push_str("    },\n    wires: [\n");
        for w in &self.wires {
            s.push_str(&format!(
                "        \"{}.{} -> {}.{}\",\n",
                w.from.0.text, w.from.1.text, w.to.0.text, w.to.1.text
            ));
        }
        s.push_str("    ],\n)\n");
        s
    }

    /// The `blocks:` (or `drivers:`) entries, in graph order.
    fn entries_ron(&self, s: &mut String, drivers: bool) {
        for d in self.decls.iter().filter(|d| d.driver == drivers) {
            s.push_str(&format!(
                "        {:?}: (kind: {:?}",
                d.name.text, d.kind.text
            ));
            if let Some(r) = &d.rate {
                s.push_str(&format!(", rate: {}", value(&r.text)));
            }
            if let Some(r) = &d.deadline {
                s.push_str(&format!(", deadline: {}", value(&r.text)));
            }
            if let Some(p) = self.process_of(d) {
                s.push_str(&format!(", process: {:?}", p.text));
            }
            if let Some(w) = &d.wcet {
                s.push_str(&format!(", wcet: {}", value(&w.text)));
            }
            if !d.params.is_empty() {
                s.push_str(", params: (");
                let ps: Vec<String> = d
                    .params
                    .iter()
                    .map(|(k, v)| {
                        let v = match self.partial {
                            true => v,
                            false => self.resolve(v).unwrap_or(v),
                        };
                        format!("{}: {}", k.text, value(&v.text))
                    })
                    .collect();
                s.push_str(&ps.join(", "));
                s.push(')');
            }
            s.push_str("),\n");
        }
    }
}

/// A value as written; one that may end in a line comment (a `--param` value such as
/// `4.0 // four`) gets a line break, so that the comment does not swallow what follows.
fn value(text: &str) -> String {
    if text.contains("//") {
        format!("{text}\n           ")
    } else {
        text.to_string()
    }
}
