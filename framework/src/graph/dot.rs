//! Graphviz view of a checked graph: blocks with kind and rate, driver nodes filled,
//! wires with types; with
//! more than one process, one cluster per process and the wires between processes
//! dashed, bold and red.

use super::Graph;

pub fn to_dot(g: &Graph) -> String {
    let mut s = String::from(
        "digraph dart {\n  rankdir=LR;\n  node [shape=record, fontname=\"Helvetica\"];\n",
    );
    s.push_str(&format!("  label=\"base tick {} Hz\";\n", g.time.base_hz));
    let node = |bi: usize| {
        let b = &g.blocks[bi];
        if b.driver.is_some() {
            // the edges of the graph: devices
            format!(
                "\"{}\" [label=\"{}|driver {}\\n{} Hz\", style=filled, fillcolor=\"#fff2cc\"];",
                b.name, b.name, b.kind, b.rate_hz
            )
        } else {
            format!(
                "\"{}\" [label=\"{}|{}\\n{} Hz\"];",
                b.name, b.name, b.kind, b.rate_hz
            )
        }
    };
    let processes = g.processes();
    if processes.len() > 1 {
        for (pi, p) in processes.iter().enumerate() {
            s.push_str(&format!(
                "  subgraph \"cluster_{pi}\" {{\n    label=\"process {p}\";\n    style=rounded;\n"
            ));
            for bi in (0..g.blocks.len()).filter(|&bi| g.process(bi) == *p) {
                s.push_str(&format!("    {}\n", node(bi)));
            }
            s.push_str("  }\n");
        }
    } else {
        for bi in 0..g.blocks.len() {
            s.push_str(&format!("  {}\n", node(bi)));
        }
    }
    for w in &g.wires {
        let (f, t) = (&g.blocks[w.from], &g.blocks[w.to]);
        let (op, ip) = (&f.spec.outputs[w.from_port], &t.spec.inputs[w.to_port]);
        let cross = if g.process(w.from) != g.process(w.to) {
            ", style=\"dashed,bold\", color=red"
        } else {
            ""
        };
        s.push_str(&format!(
            "  \"{}\" -> \"{}\" [label=\"{} -> {}\\n{}\"{cross}];\n",
            f.name, t.name, op.name, ip.name, op.msg.name
        ));
    }
    s.push_str("}\n");
    s
}
