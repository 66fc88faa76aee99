//! Messages of the gate mission's supervisor (thesis 5.5-5.6.1): the current target, as
//! the display overlay of Fig. 5.8 shows it (current gate id and its endpoints E1, E2).
//! Frames as in [`super::frames`]: every position is in the fixed frame (x horizontal,
//! y altitude up, z from the origin marker towards the drone).

use super::Message;
use nalgebra::Vector3;

/// The phase of the gate mission's supervisor (5.6.1, Fig. 5.7): the one definition.
/// `planner_core`'s supervisor runs on it; [`GateTarget::phase`] carries its
/// [`Phase::code`] (a message field is plain data, so a `u8`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Phase {
    /// Mission off: glide to the hover point and hold there.
    Off = 0,
    /// Mission on, the current gate not in the map: hover (5.6.1).
    Waiting = 1,
    /// Flying to E1 of the current gate.
    Approach = 2,
    /// Flying E1 → E2 through the gate.
    Cross = 3,
    /// Past the last gate: hover at its E2.
    Complete = 4,
}

impl Phase {
    /// Every phase, in code order.
    pub const ALL: [Phase; 5] = [
        Phase::Off,
        Phase::Waiting,
        Phase::Approach,
        Phase::Cross,
        Phase::Complete,
    ];

    /// The code written to [`GateTarget::phase`].
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The phase of a code (`None` for a code no phase has).
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.code() == code)
    }

    /// Short name (`off`, `waiting`, `approach`, `cross`, `complete`).
    pub const fn name(self) -> &'static str {
        match self {
            Phase::Off => "off",
            Phase::Waiting => "waiting",
            Phase::Approach => "approach",
            Phase::Cross => "cross",
            Phase::Complete => "complete",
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
    /// Supervisor phase: a [`Phase::code`] (0 off, 1 waiting, 2 approach, 3 cross,
    /// 4 complete).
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
        // codes are 0..5 in order, and each names its phase
        for (i, p) in Phase::ALL.into_iter().enumerate() {
            assert_eq!(usize::from(p.code()), i);
            assert_eq!(Phase::from_code(p.code()), Some(p));
        }
        assert_eq!(Phase::from_code(3).map(Phase::name), Some("cross"));
        assert_eq!(Phase::from_code(5), None);
    }
}
