//! Sources and sinks (DESIGN.md §2 "Edges"): the only impure code.
