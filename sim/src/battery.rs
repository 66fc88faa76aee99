//! Battery sag: a LiPo pack as an open-circuit voltage that falls with the charge
//! drawn plus an internal resistance (the Thevenin model without its RC pair, as in
//! Chen & Rincón-Mora, "Accurate electrical battery model capable of predicting
//! runtime and I-V performance", IEEE Trans. Energy Conversion 21(2), 2006), and the
//! thrust of a fixed throttle scaling with the square of the voltage:
//!
//! ```text
//! V   = n_s · OCV(SoC) − I R                     pack terminal voltage
//! SoC' = −I / (3600 C)                          C in Ah
//! I   = Σ_i I_m (T_i / T_m)^b                   motor current, a power law through the
//!                                               manufacturer's table (thesis Fig. 3.9, 3.10)
//! T_i = k_f Ω_i² · (V / V₀)²                   thrust at a given throttle
//! ```
//!
//! The last line: an ESC sets a duty cycle, the motor's speed at that duty is
//! proportional to the supply voltage (Ω ≈ kV · duty · V for a lightly loaded
//! brushless motor) and the thrust to the square of the speed, so T ∝ V² at a fixed
//! throttle. V₀ is the terminal voltage of the first release: the pilot trims the hover
//! before handing over to the autopilot, so the airframe's figures (and the preset's
//! hover throttle) hold at the start of the flight, and the thrust falls from there as
//! the pack discharges and as the current (the commanded thrust) rises.
//!
//! OCV: the per-cell open-circuit voltage of a LiPo against its state of charge, the
//! table printed with most LiPo chargers and tutorials (4.20 V full, 3.85 V at 50 %,
//! 3.27 V empty at rest), linear in between.
//!
//! Tables (per motor), the law through the rows where the drone hovers: DART-1.0 (3S,
//! 5045, Fig. 3.9; hover 250 g): 200 g at 2.8 A, 400 g at 5.8 A, 11.1 V: b =
//! ln(5.8/2.8)/ln 2 = 1.05 (its 570 g full-throttle row draws 13.2 A, more than the law's
//! 8.3 A: the motor is past its efficient range there). DART-1.1/2.x (4S, GF7042, Fig.
//! 3.10; hover 343 g): 330.7 g at 3.26 A (50 %), 1182.52 g at 17.89 A (100 %), 15.68 V:
//! b = 1.34, within 5 % of the 70 % row (620 g, 7.23 A).

/// LiPo open-circuit voltage per cell against the state of charge (0 → 1).
pub const OCV: [(f64, f64); 11] = [
    (0.0, 3.27),
    (0.1, 3.69),
    (0.2, 3.73),
    (0.3, 3.77),
    (0.4, 3.80),
    (0.5, 3.84),
    (0.6, 3.87),
    (0.7, 3.95),
    (0.8, 4.02),
    (0.9, 4.11),
    (1.0, 4.20),
];

/// Open-circuit voltage of one cell at `soc` (clamped to [0, 1]).
pub fn ocv(soc: f64) -> f64 {
    let s = soc.clamp(0.0, 1.0);
    for w in OCV.windows(2) {
        let ((s0, v0), (s1, v1)) = (w[0], w[1]);
        if s <= s1 {
            return v0 + (v1 - v0) * (s - s0) / (s1 - s0);
        }
    }
    OCV[OCV.len() - 1].1
}

/// A motor's current law and the voltage of its table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorTable {
    /// Thrust of the table's top row, N.
    pub thrust: f64,
    /// Current at that thrust, A.
    pub current: f64,
    /// Exponent b of I ∝ T^b.
    pub exponent: f64,
    /// Supply voltage of the table, V.
    pub v_ref: f64,
    /// Cells in series of the airframe's pack.
    pub cells: u32,
}

const G0: f64 = super::airframe::G0;

/// DART-1.0, thesis Fig. 3.9 (LiPo×3 / 5045).
pub const DART1_MOTOR: MotorTable = MotorTable {
    thrust: 0.400 * G0,
    current: 5.8,
    exponent: 1.050_626_073_4, // ln(5.8/2.8) / ln 2
    v_ref: 11.1,
    cells: 3,
};

/// DART-1.1..2.x, thesis Fig. 3.10 (GF7042, 4S).
pub const DART2_MOTOR: MotorTable = MotorTable {
    thrust: 1.18252 * G0,
    current: 17.89,
    exponent: 1.336_153_017_5, // ln(17.89/3.26) / ln(1182.52/330.70)
    v_ref: 15.68,
    cells: 4,
};

impl MotorTable {
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "dart1" => Some(DART1_MOTOR),
            "dart2" => Some(DART2_MOTOR),
            _ => None,
        }
    }

    /// Current drawn by one motor producing `thrust` (N).
    pub fn current_at(&self, thrust: f64) -> f64 {
        if thrust <= 0.0 {
            return 0.0;
        }
        self.current * libm::pow(thrust / self.thrust, self.exponent)
    }
}

/// The pack of one flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Battery {
    pub motor: MotorTable,
    /// Capacity, Ah.
    pub capacity: f64,
    /// Internal resistance of the pack, Ω.
    pub resistance: f64,
    /// State of charge, 0..1.
    pub soc: f64,
    /// Last current, A.
    pub current: f64,
    /// Last terminal voltage, V.
    pub voltage: f64,
    /// V₀: the terminal voltage of the first step (None before it).
    pub v0: Option<f64>,
}

impl Battery {
    pub fn new(motor: MotorTable, capacity: f64, resistance: f64, soc: f64) -> Self {
        let mut b = Self {
            motor,
            capacity,
            resistance,
            soc,
            current: 0.0,
            voltage: 0.0,
            v0: None,
        };
        b.voltage = b.terminal(0.0);
        b
    }

    /// Terminal voltage at current `i`.
    pub fn terminal(&self, i: f64) -> f64 {
        (f64::from(self.motor.cells) * ocv(self.soc) - i * self.resistance).max(0.0)
    }

    /// Draws the current of `thrusts` (N per rotor, before the voltage factor) for `dt`
    /// seconds; returns the thrust factor (V / V₀)² for the next interval.
    pub fn step(&mut self, thrusts: &[f64; 4], dt: f64) -> f64 {
        let i: f64 = thrusts.iter().map(|t| self.motor.current_at(*t)).sum();
        self.current = i;
        self.voltage = self.terminal(i);
        if self.v0.is_none() {
            self.v0 = Some(self.voltage);
        }
        self.soc = (self.soc - i * dt / (3600.0 * self.capacity)).max(0.0);
        self.gain()
    }

    /// (V / V₀)² (1 before the first step).
    pub fn gain(&self) -> f64 {
        match self.v0 {
            Some(v0) if v0 > 0.0 => {
                let r = self.voltage / v0;
                r * r
            }
            _ => 1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ocv_curve() {
        assert_eq!(ocv(1.0), 4.20);
        assert_eq!(ocv(0.0), 3.27);
        assert!((ocv(0.55) - 3.855).abs() < 1e-12);
        assert_eq!(ocv(2.0), 4.20);
        // monotonic
        for k in 0..100 {
            assert!(ocv(k as f64 / 100.0) < ocv((k + 1) as f64 / 100.0) + 1e-15);
        }
    }

    #[test]
    fn current_law_through_the_manufacturer_rows() {
        // Fig. 3.10: 330.70 g -> 3.26 A, 620.45 g -> 7.23 A (the law's middle row, within 5 %)
        let m = DART2_MOTOR;
        assert!((m.current_at(0.33070 * G0) - 3.26).abs() < 1e-6);
        assert!((m.current_at(m.thrust) - 17.89).abs() < 1e-12);
        assert!((m.current_at(0.62045 * G0) / 7.23 - 1.0).abs() < 0.05);
        // Fig. 3.9: 200 g -> 2.8 A, 400 g -> 5.8 A
        let m = DART1_MOTOR;
        assert!((m.current_at(0.2 * G0) - 2.8).abs() < 1e-6);
        assert!((m.current_at(0.4 * G0) - 5.8).abs() < 1e-12);
        // the exponents are the logarithmic slopes between the rows
        let b2 = libm::log(17.89 / 3.26) / libm::log(1182.52 / 330.70);
        assert!((DART2_MOTOR.exponent - b2).abs() < 1e-9);
        assert!((m.exponent - libm::log(5.8 / 2.8) / libm::log(2.0)).abs() < 1e-9);
    }

    #[test]
    fn sag_with_current_and_discharge() {
        // 4S, 0.1 Ω, 1.5 Ah, full; hover thrust of DART-2 (1.37 kg / 4 per rotor)
        let mut b = Battery::new(DART2_MOTOR, 1.5, 0.1, 1.0);
        let t = 1.37 * 9.81 / 4.0;
        let g = b.step(&[t; 4], 0.001);
        let i = 4.0 * DART2_MOTOR.current_at(t);
        assert!((b.voltage - (16.8 - 0.1 * i)).abs() < 1e-9, "{}", b.voltage);
        // the first step sets V0: factor 1
        assert_eq!(g, 1.0);
        let v0 = b.voltage;
        // 60 s of hover: the charge drawn is i · 60 / 3600 Ah
        for _ in 1..60_000 {
            b.step(&[t; 4], 0.001);
        }
        let drawn = i * 60.0 / 3600.0;
        assert!((b.soc - (1.0 - drawn / 1.5)).abs() < 1e-9, "{}", b.soc);
        assert!(b.voltage < 16.8 - 0.1 * i);
        // (the voltage of the last step is that of the charge before its draw)
        assert!((b.voltage - (4.0 * ocv(b.soc) - 0.1 * i)).abs() < 1e-5);
        assert!((b.gain() - (b.voltage / v0) * (b.voltage / v0)).abs() < 1e-12);
        assert!(b.gain() < 1.0);
    }
}
