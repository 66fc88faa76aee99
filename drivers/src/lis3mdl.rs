//! ST LIS3MDL magnetometer (on the AltIMU-10 v5 and v6) over I2C, register level.
//!
//! Registers (LIS3MDL datasheet DocID024204; ST's `lis3mdl_reg.h`; Pololu's
//! `lis3mdl-arduino`): WHO_AM_I 0x0F = 0x3D; CTRL_REG1 0x20 = TEMP_EN[7] OM[6:5] DO[4:2]
//! FAST_ODR[1] ST[0]; CTRL_REG2 0x21 = FS[6:5] (00 ±4, 01 ±8, 10 ±12, 11 ±16 gauss);
//! CTRL_REG3 0x22 = MD[1:0] (00 continuous); CTRL_REG4 0x23 = OMZ[3:2]; CTRL_REG5 0x24 =
//! BDU[6]; STATUS_REG 0x27 = ZYXDA[3]; OUT_X_L 0x28..0x2D, x, y, z little-endian. A
//! multi-byte read needs the sub-address MSB set (0xA8 for OUT_X_L), like the LPS25H.
//! Sensitivity 6842 / 3421 / 2281 / 1711 LSB/gauss (ST's `lis3mdl_from_fs*_to_gauss`);
//! 1 gauss = 10⁻⁴ T.
//!
//! Its axes on the AltIMU are taken to be the LSM6's (Pololu's heading example combines
//! the two without remapping); the [`Mounting`] is shared. DART's blocks do not use the
//! magnetometer yet (the thesis uses gyro + accelerometer only).

use crate::clock::monotonic_ns;
use crate::i2c::{I2cDeviceError, Regs, words};
use crate::mounting::Mounting;
use crate::stats::DriverStats;
use embedded_hal::i2c::I2c;
use nalgebra::Vector3;

/// I2C address with SA1 high (the AltIMU-10).
pub const ADDRESS_SA1_HIGH: u8 = 0x1E;
/// I2C address with SA1 low.
pub const ADDRESS_SA1_LOW: u8 = 0x1C;

pub const WHO_AM_I: u8 = 0x0F;
pub const WHO_AM_I_VALUE: u8 = 0x3D;
pub const CTRL_REG1: u8 = 0x20;
pub const STATUS_REG: u8 = 0x27;
pub const OUT_X_L: u8 = 0x28;
/// Sub-address MSB: auto-increment over a multi-byte read.
pub const AUTO_INCREMENT: u8 = 0x80;
/// STATUS_REG ZYXDA: a new x, y, z sample.
pub const STATUS_ZYXDA: u8 = 0x08;

/// Full scale.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MagRange {
    Gauss4,
    Gauss8,
    Gauss12,
    Gauss16,
}

impl MagRange {
    /// CTRL_REG2 value (FS in bits 6:5).
    pub fn ctrl2(self) -> u8 {
        (self as u8) << 5
    }

    pub fn lsb_per_gauss(self) -> f64 {
        [6842.0, 3421.0, 2281.0, 1711.0][self as usize]
    }
}

/// Output data rate (DO field) in ultra-high-performance mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MagOdr {
    Hz0_625,
    Hz1_25,
    Hz2_5,
    Hz5,
    Hz10,
    Hz20,
    Hz40,
    Hz80,
}

impl MagOdr {
    pub fn hz(self) -> f64 {
        [0.625, 1.25, 2.5, 5.0, 10.0, 20.0, 40.0, 80.0][self as usize]
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lis3mdlConfig {
    pub address: u8,
    pub odr: MagOdr,
    pub range: MagRange,
    pub mounting: Mounting,
}

impl Default for Lis3mdlConfig {
    /// AltIMU address, 80 Hz, ±4 gauss (the earth's field is about 0.25-0.65 gauss).
    fn default() -> Self {
        Self {
            address: ADDRESS_SA1_HIGH,
            odr: MagOdr::Hz80,
            range: MagRange::Gauss4,
            mounting: Mounting::default(),
        }
    }
}

impl Lis3mdlConfig {
    /// CTRL_REG1..CTRL_REG5: UHP x/y (OM = 11) and z (OMZ = 11), the ODR, the range,
    /// continuous conversion, BDU.
    pub fn ctrl_bytes(&self) -> [u8; 5] {
        [
            0b0110_0000 | (self.odr as u8) << 2,
            self.range.ctrl2(),
            0x00,
            0b0000_1100,
            0b0100_0000,
        ]
    }
}

/// One magnetometer sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MagReading {
    /// Magnetic flux density in the body frame FRD, tesla.
    pub field_t: Vector3<f64>,
    /// CLOCK_MONOTONIC when the read returned, ns.
    pub capture_ns: u64,
    /// Raw chip-frame words x, y, z.
    pub raw: [i16; 3],
}

/// An identified and configured LIS3MDL.
pub struct Lis3mdl<I> {
    regs: Regs<I>,
    config: Lis3mdlConfig,
    tesla_per_lsb: f64,
}

impl<I: I2c> Lis3mdl<I> {
    /// Checks WHO_AM_I, writes CTRL_REG1..5 and reads them back.
    pub fn new(i2c: I, config: Lis3mdlConfig) -> Result<Self, I2cDeviceError> {
        let mut regs = Regs {
            i2c,
            device: "LIS3MDL",
            address: config.address,
            counters: DriverStats::default(),
        };
        regs.identify(WHO_AM_I, &[WHO_AM_I_VALUE], "0x3d (LIS3MDL)")?;
        let ctrl = config.ctrl_bytes();
        const OPS: [&str; 5] = [
            "writing CTRL_REG1",
            "writing CTRL_REG2",
            "writing CTRL_REG3",
            "writing CTRL_REG4",
            "writing CTRL_REG5",
        ];
        for (i, &v) in ctrl.iter().enumerate() {
            regs.write(CTRL_REG1 + i as u8, v, OPS[i])?;
        }
        regs.verify(CTRL_REG1, CTRL_REG1 | AUTO_INCREMENT, &ctrl)?;
        Ok(Self {
            regs,
            config,
            tesla_per_lsb: 1e-4 / config.range.lsb_per_gauss(),
        })
    }

    pub fn counters(&self) -> DriverStats {
        self.regs.counters
    }

    pub fn release(self) -> I {
        self.regs.i2c
    }

    /// Raw words to tesla in the body frame.
    pub fn convert(&self, raw: &[i16; 3]) -> Vector3<f64> {
        let chip = Vector3::new(f64::from(raw[0]), f64::from(raw[1]), f64::from(raw[2]));
        self.config.mounting.to_body(chip * self.tesla_per_lsb)
    }

    /// `Ok(None)` until STATUS_REG flags ZYXDA, then the sample (6 bytes from 0xA8).
    /// Failed transfers are counted and returned; the sample is dropped.
    pub fn poll(&mut self) -> Result<Option<MagReading>, I2cDeviceError> {
        if self.regs.read_u8(STATUS_REG, "reading STATUS_REG")? & STATUS_ZYXDA == 0 {
            return Ok(None);
        }
        let mut b = [0u8; 6];
        self.regs
            .read(OUT_X_L | AUTO_INCREMENT, &mut b, "reading OUT_X_L..OUT_Z_H")?;
        let raw = words::<3>(&b);
        let capture_ns = monotonic_ns();
        let c = &mut self.regs.counters;
        c.frames_ok += 1;
        c.last_arrival_ns = capture_ns;
        Ok(Some(MagReading {
            field_t: self.convert(&raw),
            capture_ns,
            raw,
        }))
    }
}
