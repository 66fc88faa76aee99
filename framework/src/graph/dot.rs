//! Graphviz view of a checked graph: blocks with kind and rate, wires with types.

use super::Graph;

pub fn to_dot(g: &Graph) -> String {
    let mut s = String::from(
        "digraph dart {\n  rankdir=LR;\n  node [shape=record, fontname=\"Helvetica\"];\n",
    );
    s.push_str(&format!("  label=\"base tick {} Hz\";\n", g.time.base_hz));
    for b in &g.blocks {
        let proc = b
            .process
            .as_deref()
            .map(|p| format!("\\nprocess {p}"))
            .unwrap_or_default();
        s.push_str(&format!(
            "  \"{}\" [label=\"{}|{}\\n{} Hz{}\"];\n",
            b.name, b.name, b.kind, b.rate_hz, proc
        ));
    }
    for w in &g.wires {
        let (f, t) = (&g.blocks[w.from], &g.blocks[w.to]);
        let (op, ip) = (&f.spec.outputs[w.from_port], &t.spec.inputs[w.to_port]);
        s.push_str(&format!(
            "  \"{}\" -> \"{}\" [label=\"{} -> {}\\n{}\"];\n",
            f.name, t.name, op.name, ip.name, op.msg.name
        ));
    }
    s.push_str("}\n");
    s
}
