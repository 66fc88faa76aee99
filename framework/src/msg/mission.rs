//! Messages of the gate mission's supervisor (thesis 5.5-5.6.1): the current target, as
//! the display overlay of Fig. 5.8 shows it (current gate id and its endpoints E1, E2).
//! Frames as in [`super::frames`]: every position is in the fixed frame (x horizontal,
//! y altitude up, z from the origin marker towards the drone).

use super::Message;
use nalgebra::Vector3;

/// Supervisor phase codes of [`GateTarget::phase`] (`planner_core::Phase`).
pub mod phase {
    pub const OFF: u8 = 0;
    pub const WAITING: u8 = 1;
    pub const APPROACH: u8 = 2;
    pub const CROSS: u8 = 3;
    pub const COMPLETE: u8 = 4;

    /// Short name of a phase code (`?` for an unknown code).
    pub fn name(code: u8) -> &'static str {
        match code {
            OFF => "off",
            WAITING => "waiting",
            APPROACH => "approach",
            CROSS => "cross",
            COMPLETE => "complete",
            _ => "?",
        }
    }
}

/// The gate the supervisor is flying to, with the endpoints of its map entry.
#[derive(Clone, Copy, Debug, Default, PartialEq, Message)]
#[repr(C)]
#[message(name = "GateTarget")]
pub struct GateTarget {
    /// Id of the current gate (u32::MAX when none: the mission is complete).
    pub gate_id: u32,
    /// The current gate is in the mission map: the fields below are meaningful.
    pub known: bool,
    /// Supervisor phase, one of [`phase`].
    pub phase: u8,
    /// E1^f: first endpoint of the gate (5.5), m, fixed frame.
    pub e1_fixed: Vector3<f64>,
    /// E2^f: second endpoint, m, fixed frame.
    pub e2_fixed: Vector3<f64>,
    /// ψ_d^f: the crossing heading, rad.
    pub psi_d: f64,
    /// P_id^f: the gate tag centre, m, fixed frame.
    pub p_gate_fixed: Vector3<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::MsgType;

    #[test]
    fn columns_and_phase_names() {
        let c = MsgType::of::<GateTarget>().columns();
        assert_eq!(&c[..4], ["gate_id", "known", "phase", "e1_fixed.x"]);
        assert_eq!(c.last().map(String::as_str), Some("p_gate_fixed.z"));
        assert_eq!(phase::name(phase::CROSS), "cross");
        assert_eq!(phase::name(9), "?");
    }
}
