//! ST LSM6DS33 (Pololu AltIMU-10 v5) and LSM6DSO (AltIMU-10 v6) gyroscope +
//! accelerometer over I2C, register level, on the embedded-hal 1.0 [`I2c`] trait.
//!
//! The two chips share what this driver uses (LSM6DS33 datasheet DocID026899, LSM6DSO
//! DS12140; checked against ST's `lsm6dso_reg.c` and Pololu's `lsm6-arduino`, which
//! drives both with the same writes):
//!
//! | register | addr | use here |
//! |---|---|---|
//! | WHO_AM_I | 0x0F | 0x69 = LSM6DS33, 0x6C = LSM6DSO |
//! | CTRL1_XL | 0x10 | ODR_XL[7:4], FS_XL[3:2]: 00 ±2 g, 10 ±4 g, 11 ±8 g, 01 ±16 g |
//! | CTRL2_G  | 0x11 | ODR_G[7:4], FS_G[3:2]: 00 250 dps (245 on the DS33), 01 500, 10 1000, 11 2000 |
//! | CTRL3_C  | 0x12 | BDU bit 6, IF_INC bit 2: written 0x44 |
//! | STATUS_REG | 0x1E | XLDA bit 0, GDA bit 1 (new data) |
//! | OUTX_L_G | 0x22 | gyro x, y, z then (0x28, OUTX_L_XL/OUTX_L_A) accel x, y, z: 12 bytes, little-endian i16 |
//!
//! ODR codes 1..8 are 12.5, 26, 52, 104, 208, 416 (DSO: 417), 833, 1666 (DSO: 1667) Hz
//! for both sensors. Sensitivities, identical on both chips (ST's
//! `lsm6dso_from_fs*_to_*`; LSM6DS33 datasheet table 3): gyro 8.75 / 17.5 / 35 / 70
//! mdps/LSB, accelerometer 0.061 / 0.122 / 0.244 / 0.488 mg/LSB (1 g = 9.80665 m/s²).
//!
//! BDU (block data update) keeps the low and high bytes of a sample together while it is
//! read; IF_INC (on at reset, written anyway) lets one 12-byte burst from OUTX_L_G read
//! gyro and accelerometer of the same sample. The output is converted to SI and rotated
//! into the body frame FRD by a [`Mounting`].
//!
//! Timing: user-space I2C has no data-ready interrupt here, so [`Lsm6::poll`] reads
//! STATUS_REG and returns a sample only when both are new; the caller polls faster than
//! the ODR (e.g. every 2 ms for 208 Hz) and the sample is stamped with CLOCK_MONOTONIC
//! when the burst read returned (the sample was taken at most one ODR period earlier).

use crate::clock::monotonic_ns;
use crate::i2c::{I2cDeviceError, Regs, words};
use crate::mounting::Mounting;
use crate::stats::DriverStats;
use dart_framework::msg::ImuSample;
use embedded_hal::i2c::I2c;
use nalgebra::Vector3;

/// I2C address with SA0 high (the AltIMU-10 pulls it high).
pub const ADDRESS_SA0_HIGH: u8 = 0x6B;
/// I2C address with SA0 low.
pub const ADDRESS_SA0_LOW: u8 = 0x6A;

pub const WHO_AM_I: u8 = 0x0F;
pub const CTRL1_XL: u8 = 0x10;
pub const CTRL2_G: u8 = 0x11;
pub const CTRL3_C: u8 = 0x12;
pub const STATUS_REG: u8 = 0x1E;
pub const OUTX_L_G: u8 = 0x22;
/// CTRL3_C: BDU (bit 6) | IF_INC (bit 2).
pub const CTRL3_C_BDU_IF_INC: u8 = 0x44;
/// STATUS_REG: accelerometer (bit 0) and gyroscope (bit 1) data available.
pub const STATUS_XLDA_GDA: u8 = 0x03;

/// Standard gravity, the "g" of the datasheets' mg/LSB.
pub const G0: f64 = 9.80665;

/// Which LSM6 answered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lsm6Chip {
    /// WHO_AM_I 0x69 (AltIMU-10 v5).
    Lsm6ds33,
    /// WHO_AM_I 0x6C (AltIMU-10 v6).
    Lsm6dso,
}

impl Lsm6Chip {
    pub fn who_am_i(self) -> u8 {
        match self {
            Self::Lsm6ds33 => 0x69,
            Self::Lsm6dso => 0x6C,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Lsm6ds33 => "LSM6DS33",
            Self::Lsm6dso => "LSM6DSO",
        }
    }
}

/// Output data rate of both sensors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Odr {
    Hz12_5,
    Hz26,
    Hz52,
    Hz104,
    Hz208,
    Hz416,
    Hz833,
    Hz1666,
}

impl Odr {
    /// The ODR_XL / ODR_G field value (bits 7:4).
    pub fn code(self) -> u8 {
        self as u8 + 1
    }

    /// Nominal rate, Hz.
    pub fn hz(self) -> f64 {
        [12.5, 26.0, 52.0, 104.0, 208.0, 416.0, 833.0, 1666.0][self as usize]
    }
}

/// Gyroscope full scale.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GyroRange {
    /// ±250 dps (±245 on the LSM6DS33), 8.75 mdps/LSB.
    Dps250,
    /// ±500 dps, 17.5 mdps/LSB.
    Dps500,
    /// ±1000 dps, 35 mdps/LSB.
    Dps1000,
    /// ±2000 dps, 70 mdps/LSB.
    Dps2000,
}

impl GyroRange {
    /// FS_G field (bits 3:2 of CTRL2_G).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// Sensitivity, mdps/LSB.
    pub fn mdps_per_lsb(self) -> f64 {
        [8.75, 17.5, 35.0, 70.0][self as usize]
    }
}

/// Accelerometer full scale.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AccelRange {
    /// ±2 g, 0.061 mg/LSB.
    G2,
    /// ±4 g, 0.122 mg/LSB.
    G4,
    /// ±8 g, 0.244 mg/LSB.
    G8,
    /// ±16 g, 0.488 mg/LSB.
    G16,
}

impl AccelRange {
    /// FS_XL field (bits 3:2 of CTRL1_XL): note ±16 g is 01, not 11.
    pub fn code(self) -> u8 {
        [0b00, 0b10, 0b11, 0b01][self as usize]
    }

    /// Sensitivity, mg/LSB.
    pub fn mg_per_lsb(self) -> f64 {
        [0.061, 0.122, 0.244, 0.488][self as usize]
    }
}

/// LSM6 parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lsm6Config {
    pub address: u8,
    pub odr: Odr,
    pub gyro_range: GyroRange,
    pub accel_range: AccelRange,
    pub mounting: Mounting,
}

impl Default for Lsm6Config {
    /// AltIMU-10 address, 208 Hz (the thesis's 200 Hz fusion rate, 4.4.1), ±2000 dps,
    /// ±16 g, board flat with x forward.
    fn default() -> Self {
        Self {
            address: ADDRESS_SA0_HIGH,
            odr: Odr::Hz208,
            gyro_range: GyroRange::Dps2000,
            accel_range: AccelRange::G16,
            mounting: Mounting::default(),
        }
    }
}

impl Lsm6Config {
    /// The three configuration bytes written to CTRL1_XL, CTRL2_G, CTRL3_C.
    pub fn ctrl_bytes(&self) -> [u8; 3] {
        let odr = self.odr.code() << 4;
        [
            odr | self.accel_range.code() << 2,
            odr | self.gyro_range.code() << 2,
            CTRL3_C_BDU_IF_INC,
        ]
    }
}

/// One sample with its stamp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuReading {
    /// In the body frame FRD, SI.
    pub sample: ImuSample,
    /// CLOCK_MONOTONIC when the burst read returned, ns.
    pub capture_ns: u64,
    /// Raw chip-frame words: gyro x, y, z, accel x, y, z.
    pub raw: [i16; 6],
}

/// An identified and configured LSM6DS33 or LSM6DSO.
pub struct Lsm6<I> {
    regs: Regs<I>,
    chip: Lsm6Chip,
    config: Lsm6Config,
    /// rad/s per LSB.
    gyro_scale: f64,
    /// m/s² per LSB.
    accel_scale: f64,
}

impl<I: I2c> Lsm6<I> {
    /// Checks WHO_AM_I (either chip), writes CTRL3_C (BDU + IF_INC), CTRL1_XL, CTRL2_G and
    /// reads the three back.
    pub fn new(i2c: I, config: Lsm6Config) -> Result<Self, I2cDeviceError> {
        let mut regs = Regs {
            i2c,
            device: "LSM6",
            address: config.address,
            counters: DriverStats::default(),
        };
        let id = regs.identify(WHO_AM_I, &[0x69, 0x6C], "0x69 (LSM6DS33) or 0x6c (LSM6DSO)")?;
        let chip = if id == 0x69 {
            Lsm6Chip::Lsm6ds33
        } else {
            Lsm6Chip::Lsm6dso
        };
        regs.device = chip.name();
        let [c1, c2, c3] = config.ctrl_bytes();
        regs.write(CTRL3_C, c3, "writing CTRL3_C")?;
        regs.write(CTRL1_XL, c1, "writing CTRL1_XL")?;
        regs.write(CTRL2_G, c2, "writing CTRL2_G")?;
        regs.verify(CTRL1_XL, CTRL1_XL, &[c1, c2, c3])?;
        Ok(Self {
            regs,
            chip,
            config,
            gyro_scale: config.gyro_range.mdps_per_lsb() * 1e-3 * std::f64::consts::PI / 180.0,
            accel_scale: config.accel_range.mg_per_lsb() * 1e-3 * G0,
        })
    }

    pub fn chip(&self) -> Lsm6Chip {
        self.chip
    }

    pub fn config(&self) -> &Lsm6Config {
        &self.config
    }

    pub fn counters(&self) -> DriverStats {
        self.regs.counters
    }

    /// Gives the bus back.
    pub fn release(self) -> I {
        self.regs.i2c
    }

    /// STATUS_REG.
    pub fn status(&mut self) -> Result<u8, I2cDeviceError> {
        self.regs.read_u8(STATUS_REG, "reading STATUS_REG")
    }

    /// The 12-byte burst from OUTX_L_G: gyro x, y, z, accel x, y, z (chip frame, LSB).
    pub fn read_raw(&mut self) -> Result<[i16; 6], I2cDeviceError> {
        let mut b = [0u8; 12];
        self.regs
            .read(OUTX_L_G, &mut b, "reading the 12-byte output burst")?;
        Ok(words::<6>(&b))
    }

    /// Raw words to an SI sample in the body frame.
    pub fn convert(&self, raw: &[i16; 6]) -> ImuSample {
        let v = |i: usize, s: f64| {
            Vector3::new(
                f64::from(raw[i]),
                f64::from(raw[i + 1]),
                f64::from(raw[i + 2]),
            ) * s
        };
        ImuSample {
            gyro: self.config.mounting.to_body(v(0, self.gyro_scale)),
            accel: self.config.mounting.to_body(v(3, self.accel_scale)),
        }
    }

    /// One poll: `Ok(None)` while STATUS_REG does not flag both a new gyro and a new
    /// accelerometer sample, else reads, converts and stamps it. A failed transfer is
    /// counted in `bus_errors` and returned; the sample is dropped and the next poll
    /// starts over.
    pub fn poll(&mut self) -> Result<Option<ImuReading>, I2cDeviceError> {
        if self.status()? & STATUS_XLDA_GDA != STATUS_XLDA_GDA {
            return Ok(None);
        }
        let raw = self.read_raw()?;
        let capture_ns = monotonic_ns();
        let c = &mut self.regs.counters;
        c.frames_ok += 1;
        c.last_arrival_ns = capture_ns;
        Ok(Some(ImuReading {
            sample: self.convert(&raw),
            capture_ns,
            raw,
        }))
    }
}
