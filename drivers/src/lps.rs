//! ST LPS25H (AltIMU-10 v5) and LPS22DF (AltIMU-10 v6) barometers over I2C, register
//! level. Both answer at 0x5D on the AltIMU (SA0 pulled high) and are told apart by
//! WHO_AM_I (0x0F): 0xBD = LPS25H, 0xB4 = LPS22DF (Pololu's `lps-arduino`; ST's
//! `lps22df_reg.h`).
//!
//! | | LPS25H | LPS22DF |
//! |---|---|---|
//! | control | CTRL_REG1 0x20: PD[7], ODR[6:4] (001 1 Hz, 100 25 Hz), BDU[2] | CTRL_REG1 0x10: ODR[6:3] (0001 1 Hz, 0100 25 Hz), AVG[2:0]; CTRL_REG2 0x11: BDU[3]; CTRL_REG3 0x12: IF_ADD_INC[0] |
//! | STATUS 0x27 | P_DA bit 1, T_DA bit 0 | P_DA bit 0, T_DA bit 1 |
//! | output | PRESS_OUT_XL 0x28..H 0x2A, TEMP_OUT_L 0x2B..H 0x2C | the same |
//! | multi-byte read | sub-address MSB: **0xA8**, not 0x28 | IF_ADD_INC (on at reset): 0x28 |
//! | pressure | raw24 / 4096 hPa | raw24 / 4096 hPa |
//! | temperature | 42.5 + raw16 / 480 °C | raw16 / 100 °C |
//!
//! The pressure is a signed 24-bit two's-complement word, XL first. DART's blocks do not
//! use the barometer yet.

use crate::clock::monotonic_ns;
use crate::i2c::{I2cDeviceError, Regs};
use crate::stats::DriverStats;
use embedded_hal::i2c::I2c;

/// I2C address with SA0 high (the AltIMU-10).
pub const ADDRESS_SA0_HIGH: u8 = 0x5D;
/// I2C address with SA0 low.
pub const ADDRESS_SA0_LOW: u8 = 0x5C;
pub const WHO_AM_I: u8 = 0x0F;
pub const STATUS: u8 = 0x27;
pub const PRESS_OUT_XL: u8 = 0x28;

/// Which barometer answered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LpsChip {
    /// WHO_AM_I 0xBD.
    Lps25h,
    /// WHO_AM_I 0xB4.
    Lps22df,
}

impl LpsChip {
    pub fn name(self) -> &'static str {
        match self {
            Self::Lps25h => "LPS25H",
            Self::Lps22df => "LPS22DF",
        }
    }

    /// STATUS bit flagging new pressure data.
    fn p_da(self) -> u8 {
        match self {
            Self::Lps25h => 0x02,
            Self::Lps22df => 0x01,
        }
    }

    /// Sub-address that reads PRESS_OUT_XL..TEMP_OUT_H in one burst.
    fn burst_address(self) -> u8 {
        match self {
            Self::Lps25h => PRESS_OUT_XL | 0x80,
            Self::Lps22df => PRESS_OUT_XL,
        }
    }
}

/// Output data rate (the two both chips have).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BaroOdr {
    Hz1,
    Hz25,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LpsConfig {
    pub address: u8,
    pub odr: BaroOdr,
}

impl Default for LpsConfig {
    fn default() -> Self {
        Self {
            address: ADDRESS_SA0_HIGH,
            odr: BaroOdr::Hz25,
        }
    }
}

/// One barometer sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaroReading {
    /// Static pressure, Pa.
    pub pressure_pa: f64,
    /// Die temperature, °C.
    pub temperature_c: f64,
    /// CLOCK_MONOTONIC when the read returned, ns.
    pub capture_ns: u64,
    pub raw_pressure: i32,
    pub raw_temperature: i16,
}

/// An identified and configured LPS25H or LPS22DF.
pub struct Lps<I> {
    regs: Regs<I>,
    chip: LpsChip,
}

impl<I: I2c> Lps<I> {
    /// Checks WHO_AM_I (either chip), writes the control registers, reads them back.
    pub fn new(i2c: I, config: LpsConfig) -> Result<Self, I2cDeviceError> {
        let mut regs = Regs {
            i2c,
            device: "LPS",
            address: config.address,
            counters: DriverStats::default(),
        };
        let id = regs.identify(WHO_AM_I, &[0xBD, 0xB4], "0xbd (LPS25H) or 0xb4 (LPS22DF)")?;
        let chip = if id == 0xBD {
            LpsChip::Lps25h
        } else {
            LpsChip::Lps22df
        };
        regs.device = chip.name();
        match chip {
            LpsChip::Lps25h => {
                let odr = match config.odr {
                    BaroOdr::Hz1 => 0b001,
                    BaroOdr::Hz25 => 0b100,
                };
                // Power on, ODR, BDU.
                let c1 = 0x80 | odr << 4 | 0x04;
                regs.write(0x20, c1, "writing CTRL_REG1")?;
                regs.verify(0x20, 0x20, &[c1])?;
            }
            LpsChip::Lps22df => {
                let odr = match config.odr {
                    BaroOdr::Hz1 => 0b0001,
                    BaroOdr::Hz25 => 0b0100,
                };
                // BDU and IF_ADD_INC before starting conversions; 4-sample average.
                regs.write(0x11, 0x08, "writing CTRL_REG2")?;
                regs.write(0x12, 0x01, "writing CTRL_REG3")?;
                let c1 = odr << 3;
                regs.write(0x10, c1, "writing CTRL_REG1")?;
                regs.verify(0x10, 0x10, &[c1, 0x08, 0x01])?;
            }
        }
        Ok(Self { regs, chip })
    }

    pub fn chip(&self) -> LpsChip {
        self.chip
    }

    pub fn counters(&self) -> DriverStats {
        self.regs.counters
    }

    pub fn release(self) -> I {
        self.regs.i2c
    }

    /// Pressure (Pa) and temperature (°C) from the raw words.
    pub fn convert(&self, raw_pressure: i32, raw_temperature: i16) -> (f64, f64) {
        let hpa = f64::from(raw_pressure) / 4096.0;
        let t = match self.chip {
            LpsChip::Lps25h => 42.5 + f64::from(raw_temperature) / 480.0,
            LpsChip::Lps22df => f64::from(raw_temperature) / 100.0,
        };
        (hpa * 100.0, t)
    }

    /// `Ok(None)` until STATUS flags new pressure data, then the sample (5 bytes).
    /// Failed transfers are counted and returned; the sample is dropped.
    pub fn poll(&mut self) -> Result<Option<BaroReading>, I2cDeviceError> {
        if self.regs.read_u8(STATUS, "reading STATUS")? & self.chip.p_da() == 0 {
            return Ok(None);
        }
        let mut b = [0u8; 5];
        self.regs.read(
            self.chip.burst_address(),
            &mut b,
            "reading PRESS_OUT_XL..TEMP_OUT_H",
        )?;
        // Sign-extend the 24-bit pressure word.
        let raw_pressure = i32::from_le_bytes([b[0], b[1], b[2], 0]) << 8 >> 8;
        let raw_temperature = i16::from_le_bytes([b[3], b[4]]);
        let (pressure_pa, temperature_c) = self.convert(raw_pressure, raw_temperature);
        let capture_ns = monotonic_ns();
        let c = &mut self.regs.counters;
        c.frames_ok += 1;
        c.last_arrival_ns = capture_ns;
        Ok(Some(BaroReading {
            pressure_pa,
            temperature_c,
            capture_ns,
            raw_pressure,
            raw_temperature,
        }))
    }
}
