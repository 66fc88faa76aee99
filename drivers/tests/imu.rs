//! The AltIMU-10 drivers (LSM6DS33/LSM6DSO, LIS3MDL, LPS25H/LPS22DF) against
//! embedded-hal-mock transaction scripts: the exact bytes a real bus would carry.

use dart_drivers::i2c::{I2cDeviceError, I2cRecord, LoggingI2c, RecordKind, format_log, parse_log};
use dart_drivers::lis3mdl::{Lis3mdl, Lis3mdlConfig, MagRange};
use dart_drivers::lps::{Lps, LpsChip, LpsConfig};
use dart_drivers::lsm6::{AccelRange, G0, GyroRange, Lsm6, Lsm6Chip, Lsm6Config, Odr};
use dart_drivers::mounting::Mounting;
use embedded_hal::i2c::{ErrorKind, NoAcknowledgeSource};
use embedded_hal_mock::eh1::i2c::{Mock, Transaction as T};
use nalgebra::Vector3;

const A: u8 = 0x6B;
const NACK: ErrorKind = ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address);

/// The init script of an LSM6 with the default configuration: WHO_AM_I, CTRL3_C = 0x44,
/// CTRL1_XL = 0x54 (ODR 208 Hz = 0101, FS ±16 g = 01), CTRL2_G = 0x5C (0101, 2000 dps =
/// 11), then the three read back in one burst from CTRL1_XL.
fn init_script(who: u8) -> Vec<T> {
    vec![
        T::write_read(A, vec![0x0F], vec![who]),
        T::write(A, vec![0x12, 0x44]),
        T::write(A, vec![0x10, 0x54]),
        T::write(A, vec![0x11, 0x5C]),
        T::write_read(A, vec![0x10], vec![0x54, 0x5C, 0x44]),
    ]
}

fn le(words: [i16; 6]) -> Vec<u8> {
    words.iter().flat_map(|w| w.to_le_bytes()).collect()
}

fn close(a: Vector3<f64>, b: Vector3<f64>, tol: f64) -> bool {
    (a - b).abs().max() <= tol
}

#[test]
fn identifies_both_chips_and_writes_the_configuration() {
    for (who, chip) in [(0x69, Lsm6Chip::Lsm6ds33), (0x6C, Lsm6Chip::Lsm6dso)] {
        let mut bus = Mock::new(&init_script(who));
        let imu = Lsm6::new(&mut bus, Lsm6Config::default()).unwrap();
        assert_eq!(imu.chip(), chip);
        assert_eq!(imu.counters().bus_errors, 0);
        bus.done();
    }
    // Another configuration: 104 Hz (0100), ±4 g (10), 500 dps (01).
    let cfg = Lsm6Config {
        odr: Odr::Hz104,
        accel_range: AccelRange::G4,
        gyro_range: GyroRange::Dps500,
        ..Lsm6Config::default()
    };
    assert_eq!(cfg.ctrl_bytes(), [0x48, 0x44, 0x44]);
    let mut bus = Mock::new(&[
        T::write_read(A, vec![0x0F], vec![0x6C]),
        T::write(A, vec![0x12, 0x44]),
        T::write(A, vec![0x10, 0x48]),
        T::write(A, vec![0x11, 0x44]),
        T::write_read(A, vec![0x10], vec![0x48, 0x44, 0x44]),
    ]);
    Lsm6::new(&mut bus, cfg).unwrap();
    bus.done();
}

#[test]
fn a_wrong_chip_is_a_clear_error_naming_address_and_value() {
    // An AltIMU-10 v4 has an L3GD20H gyro (WHO_AM_I 0xD7) at 0x6B.
    let mut bus = Mock::new(&[T::write_read(A, vec![0x0F], vec![0xD7])]);
    let err = Lsm6::new(&mut bus, Lsm6Config::default()).err().unwrap();
    assert_eq!(
        err.to_string(),
        "LSM6 at I2C address 0x6b: WHO_AM_I (register 0x0f) reads 0xd7, expected 0x69 \
         (LSM6DS33) or 0x6c (LSM6DSO) (another chip at this address?)"
    );
    bus.done();
    // Nothing there: the bus floats high.
    let mut bus = Mock::new(&[T::write_read(A, vec![0x0F], vec![0xFF])]);
    let err = Lsm6::new(&mut bus, Lsm6Config::default()).err().unwrap();
    assert!(err.to_string().contains("reads 0xff"), "{err}");
    assert!(err.to_string().contains("check wiring"), "{err}");
    bus.done();
    // Nothing acknowledges the address at all.
    let mut bus = Mock::new(&[T::write_read(A, vec![0x0F], vec![0]).with_error(NACK)]);
    let err = Lsm6::new(&mut bus, Lsm6Config::default()).err().unwrap();
    assert_eq!(
        err.to_string(),
        "LSM6 at I2C address 0x6b: reading WHO_AM_I failed: nack-address"
    );
    bus.done();
}

#[test]
fn a_configuration_that_does_not_stick_is_an_error() {
    let mut script = init_script(0x69);
    // CTRL2_G reads back 0x00: the write was lost.
    script[4] = T::write_read(A, vec![0x10], vec![0x54, 0x00, 0x44]);
    let mut bus = Mock::new(&script);
    let err = Lsm6::new(&mut bus, Lsm6Config::default()).err().unwrap();
    assert_eq!(
        err,
        I2cDeviceError::ConfigMismatch {
            device: "LSM6DS33",
            address: A,
            register: 0x11,
            wrote: 0x5C,
            read: 0x00
        }
    );
    bus.done();
}

#[test]
fn a_burst_converts_to_si_by_the_datasheet_sensitivities() {
    // Raw chip frame: gyro (1000, -2000, 300), accel (100, -50, 2049).
    let raw = [1000, -2000, 300, 100, -50, 2049];
    let mut script = init_script(0x69);
    script.push(T::write_read(A, vec![0x1E], vec![0x03]));
    script.push(T::write_read(A, vec![0x22], le(raw)));
    let mut bus = Mock::new(&script);
    let cfg = Lsm6Config {
        mounting: Mounting::IDENTITY,
        ..Lsm6Config::default()
    };
    let mut imu = Lsm6::new(&mut bus, cfg).unwrap();
    let r = imu.poll().unwrap().expect("data ready");
    assert_eq!(r.raw, raw);
    // 2000 dps: 70 mdps/LSB, so 1000 LSB = 70 dps.
    let dps = |d: f64| d * std::f64::consts::PI / 180.0;
    let gyro = Vector3::new(dps(70.0), dps(-140.0), dps(21.0));
    // ±16 g: 0.488 mg/LSB, so 2049 LSB = 0.999912 g.
    let mg = 0.488e-3 * G0;
    let accel = Vector3::new(100.0 * mg, -50.0 * mg, 2049.0 * mg);
    assert!(close(r.sample.gyro, gyro, 1e-12), "{:?}", r.sample.gyro);
    assert!(close(r.sample.accel, accel, 1e-12), "{:?}", r.sample.accel);
    assert!((r.sample.accel.z - 9.80586).abs() < 1e-4);
    let c = imu.counters();
    assert_eq!((c.frames_ok, c.bus_errors), (1, 0));
    assert_eq!(c.last_arrival_ns, r.capture_ns);
    bus.done();
}

#[test]
fn the_other_ranges_scale_by_their_sensitivities() {
    // ±2 g: 0.061 mg/LSB, a level board reads 1 g ≈ 16393 LSB. 250 dps: 8.75 mdps/LSB.
    let cfg = Lsm6Config {
        accel_range: AccelRange::G2,
        gyro_range: GyroRange::Dps250,
        mounting: Mounting::IDENTITY,
        ..Lsm6Config::default()
    };
    let [c1, c2, c3] = cfg.ctrl_bytes();
    assert_eq!([c1, c2, c3], [0x50, 0x50, 0x44]);
    let raw = [-8000, 0, 1, 0, 0, 16393];
    let mut bus = Mock::new(&[
        T::write_read(A, vec![0x0F], vec![0x6C]),
        T::write(A, vec![0x12, c3]),
        T::write(A, vec![0x10, c1]),
        T::write(A, vec![0x11, c2]),
        T::write_read(A, vec![0x10], vec![c1, c2, c3]),
        T::write_read(A, vec![0x1E], vec![0x07]),
        T::write_read(A, vec![0x22], le(raw)),
    ]);
    let mut imu = Lsm6::new(&mut bus, cfg).unwrap();
    let s = imu.poll().unwrap().unwrap().sample;
    assert!((s.gyro.x - (-70.0f64).to_radians()).abs() < 1e-12);
    assert!((s.gyro.z - 8.75e-3f64.to_radians()).abs() < 1e-15);
    assert!((s.accel.z - 16393.0 * 0.061e-3 * G0).abs() < 1e-12);
    assert!((s.accel.z - G0).abs() / G0 < 1e-4);
    bus.done();
}

#[test]
fn polling_waits_for_both_data_ready_flags() {
    let raw = [1, 2, 3, 4, 5, 6];
    let mut script = init_script(0x69);
    // Nothing new; accelerometer only; gyro only; both (with the temperature flag too).
    for status in [0x00, 0x01, 0x02] {
        script.push(T::write_read(A, vec![0x1E], vec![status]));
    }
    script.push(T::write_read(A, vec![0x1E], vec![0x07]));
    script.push(T::write_read(A, vec![0x22], le(raw)));
    let mut bus = Mock::new(&script);
    let mut imu = Lsm6::new(&mut bus, Lsm6Config::default()).unwrap();
    for _ in 0..3 {
        assert_eq!(imu.poll().unwrap(), None);
    }
    assert_eq!(imu.poll().unwrap().map(|r| r.raw), Some(raw));
    assert_eq!(imu.counters().frames_ok, 1);
    bus.done();
}

#[test]
fn bus_errors_are_counted_the_sample_dropped_and_polling_goes_on() {
    let raw = [10, 20, 30, 40, 50, 60];
    let mut script = init_script(0x69);
    script.push(T::write_read(A, vec![0x1E], vec![0]).with_error(NACK));
    script.push(T::write_read(A, vec![0x1E], vec![0x03]));
    script.push(T::write_read(A, vec![0x22], vec![0; 12]).with_error(ErrorKind::Bus));
    script.push(T::write_read(A, vec![0x1E], vec![0x03]));
    script.push(T::write_read(A, vec![0x22], le(raw)));
    let mut bus = Mock::new(&script);
    let mut imu = Lsm6::new(&mut bus, Lsm6Config::default()).unwrap();
    let e = imu.poll().unwrap_err();
    assert_eq!(
        e.to_string(),
        "LSM6DS33 at I2C address 0x6b: reading STATUS_REG failed: nack-address"
    );
    let e = imu.poll().unwrap_err();
    assert!(matches!(
        e,
        I2cDeviceError::Bus {
            kind: ErrorKind::Bus,
            op: "reading the 12-byte output burst",
            ..
        }
    ));
    assert_eq!(imu.poll().unwrap().map(|r| r.raw), Some(raw));
    let c = imu.counters();
    assert_eq!((c.frames_ok, c.bus_errors), (1, 2));
    bus.done();
}

/// Reads one sample with the default (DART) mounting from raw chip words.
fn body(raw: [i16; 6]) -> dart_framework::msg::ImuSample {
    let mut script = init_script(0x69);
    script.push(T::write_read(A, vec![0x1E], vec![0x03]));
    script.push(T::write_read(A, vec![0x22], le(raw)));
    let mut bus = Mock::new(&script);
    let mut imu = Lsm6::new(&mut bus, Lsm6Config::default()).unwrap();
    let s = imu.poll().unwrap().unwrap().sample;
    bus.done();
    s
}

#[test]
fn the_default_mounting_maps_chip_axes_to_body_frd() {
    // 1 g on one chip axis at ±16 g: 1 / 0.488e-3 = 2049 LSB (to 0.01 %).
    let g = 2049i16;
    let one_g = f64::from(g) * 0.488e-3 * G0;
    // Level and still, board flat and face up: the chip's z reads +1 g; in FRD the
    // specific force is (0, 0, -g), the convention of ImuSample.
    let s = body([0, 0, 0, 0, 0, g]);
    assert!(
        close(s.accel, Vector3::new(0.0, 0.0, -one_g), 1e-12),
        "{:?}",
        s.accel
    );
    // Nose pointing straight down: body x is down, the specific force points up, along
    // −x_body; the chip's x (forward) reads −1 g.
    let s = body([0, 0, 0, -g, 0, 0]);
    assert!(close(s.accel, Vector3::new(-one_g, 0.0, 0.0), 1e-12));
    // Rolled 90° right (right side down): body y is down, so the specific force is along
    // −y_body; the chip's y points left = up and reads +1 g.
    let s = body([0, 0, 0, 0, g, 0]);
    assert!(close(s.accel, Vector3::new(0.0, -one_g, 0.0), 1e-12));
    // Rates: 1000 LSB = 70 dps. Rolling right is +p about x forward: the chip's x sees +.
    // Pitching nose up is +q about y right = a negative rate about the chip's y (left).
    // Turning the nose right (clockwise seen from above) is +r about z down = negative
    // about the chip's z (up).
    let w = 70.0f64.to_radians();
    let s = body([1000, 0, 0, 0, 0, 0]);
    assert!(close(s.gyro, Vector3::new(w, 0.0, 0.0), 1e-12));
    let s = body([0, -1000, 0, 0, 0, 0]);
    assert!(close(s.gyro, Vector3::new(0.0, w, 0.0), 1e-12));
    let s = body([0, 0, -1000, 0, 0, 0]);
    assert!(close(s.gyro, Vector3::new(0.0, 0.0, w), 1e-12));
}

#[test]
fn a_configured_mounting_rotates_the_sample() {
    // Board mounted on its edge: chip x forward, chip y up, chip z right, so body y =
    // chip z and body z = -chip y: "x,z,-y" (and "x,z,y" is its mirror image).
    let mounting = Mounting::parse("x,z,-y").unwrap();
    let mut script = init_script(0x69);
    script.push(T::write_read(A, vec![0x1E], vec![0x03]));
    // Level and still: up is the chip's +y, so the chip's y reads +1 g.
    script.push(T::write_read(A, vec![0x22], le([0, 0, 0, 0, 2049, 0])));
    let mut bus = Mock::new(&script);
    let cfg = Lsm6Config {
        mounting,
        ..Lsm6Config::default()
    };
    let mut imu = Lsm6::new(&mut bus, cfg).unwrap();
    let s = imu.poll().unwrap().unwrap().sample;
    assert!(close(
        s.accel,
        Vector3::new(0.0, 0.0, -2049.0 * 0.488e-3 * G0),
        1e-12
    ));
    bus.done();
    assert!(Mounting::parse("x,z,y").is_err());
}

/// A recording replayed as the mock's script (the drivers only write and write_read).
fn script_of(records: &[I2cRecord]) -> Vec<T> {
    records
        .iter()
        .map(|r| {
            let t = match r.kind {
                RecordKind::Write => T::write(r.address, r.write.clone()),
                RecordKind::Read => T::read(r.address, r.read.clone()),
                RecordKind::WriteRead => T::write_read(r.address, r.write.clone(), r.read.clone()),
            };
            match r.error {
                Some(k) => t.with_error(k),
                None => t,
            }
        })
        .collect()
}

#[test]
fn a_recorded_session_replays_with_the_same_samples_counts_and_bytes() {
    let text = include_str!("data/altimu_v5_at_rest.i2c");
    let records = parse_log(text).unwrap();
    // What the recording holds, counted independently of the driver.
    let status_polls = records.iter().filter(|r| r.write == [0x1E]).count();
    let bursts_ok = records
        .iter()
        .filter(|r| r.write == [0x22] && r.error.is_none())
        .count();
    let errors = records.iter().filter(|r| r.error.is_some()).count();
    assert_eq!((bursts_ok, errors), (38, 2));

    let mut bus = Mock::new(&script_of(&records));
    // Re-record the replay through the logging wrapper.
    let mut log = LoggingI2c::new(&mut bus, 10_000);
    let mut imu = Lsm6::new(&mut log, Lsm6Config::default()).unwrap();
    let mut samples = Vec::new();
    let mut failed = 0;
    for _ in 0..status_polls {
        match imu.poll() {
            Ok(Some(r)) => samples.push(r.sample),
            Ok(None) => {}
            Err(_) => failed += 1,
        }
    }
    let c = imu.counters();
    assert_eq!((samples.len(), failed), (bursts_ok, errors));
    assert_eq!((c.frames_ok, c.bus_errors), (38, 2));
    // The wrapper saw exactly the recorded transfers.
    assert_eq!(log.records(), &records[..]);
    assert_eq!(log.lost(), 0);
    let again = format_log(log.records());
    assert_eq!(parse_log(&again).unwrap(), records);
    bus.done();

    // A board at rest, level: mean specific force (0, 0, -g) within 0.1 %, tilt under
    // 0.6° (the synthesized offsets are 15 and -10 LSB), gyro bias under 0.5 dps.
    let n = samples.len() as f64;
    let a = samples.iter().map(|s| s.accel).sum::<Vector3<f64>>() / n;
    let w = samples.iter().map(|s| s.gyro).sum::<Vector3<f64>>() / n;
    assert!((a.norm() - G0).abs() / G0 < 1e-3, "{a:?}");
    let tilt = libm::atan(a.xy().norm() / -a.z).to_degrees();
    assert!(a.z < 0.0 && tilt < 0.6, "{a:?} tilt {tilt}");
    assert!(w.norm().to_degrees() < 0.5, "{w:?}");
}

#[test]
fn the_logging_wrapper_keeps_its_limit() {
    let mut bus = Mock::new(&[
        T::write(A, vec![0x12, 0x44]),
        T::write_read(A, vec![0x0F], vec![0x69]),
        T::write(A, vec![0x10, 0x00]),
    ]);
    let mut log = LoggingI2c::new(&mut bus, 2);
    use embedded_hal::i2c::I2c;
    log.write(A, &[0x12, 0x44]).unwrap();
    let mut b = [0];
    log.write_read(A, &[0x0F], &mut b).unwrap();
    log.write(A, &[0x10, 0x00]).unwrap();
    assert_eq!(b, [0x69]);
    assert_eq!(log.records().len(), 2);
    assert_eq!(log.lost(), 1);
    bus.done();
}

const M: u8 = 0x1E;

#[test]
fn lis3mdl_identifies_configures_and_reads_tesla() {
    // CTRL_REG1 0x7C: OM = 11 (UHP), DO = 111 (80 Hz); CTRL_REG2 0x00: ±4 gauss;
    // CTRL_REG3 0x00: continuous; CTRL_REG4 0x0C: OMZ = 11; CTRL_REG5 0x40: BDU.
    let ctrl = vec![0x7C, 0x00, 0x00, 0x0C, 0x40];
    assert_eq!(Lis3mdlConfig::default().ctrl_bytes().to_vec(), ctrl);
    // 6842 LSB/gauss at ±4 gauss: (3421, -6842, 1000) LSB = (0.5, -1, 0.14616) gauss.
    let raw: [i16; 3] = [3421, -6842, 1000];
    let bytes: Vec<u8> = raw.iter().flat_map(|w| w.to_le_bytes()).collect();
    let mut script = vec![T::write_read(M, vec![0x0F], vec![0x3D])];
    for (i, &v) in ctrl.iter().enumerate() {
        script.push(T::write(M, vec![0x20 + i as u8, v]));
    }
    script.push(T::write_read(M, vec![0xA0], ctrl.clone()));
    script.push(T::write_read(M, vec![0x27], vec![0x07])); // x, y, z but not ZYXDA
    script.push(T::write_read(M, vec![0x27], vec![0x0F]));
    // Multi-byte read: sub-address MSB set, 0xA8.
    script.push(T::write_read(M, vec![0xA8], bytes));
    let mut bus = Mock::new(&script);
    let mut mag = Lis3mdl::new(&mut bus, Lis3mdlConfig::default()).unwrap();
    assert_eq!(mag.poll().unwrap(), None);
    let r = mag.poll().unwrap().unwrap();
    assert_eq!(r.raw, raw);
    // Default mounting x,-y,-z; 1 gauss = 1e-4 T.
    let chip = Vector3::new(0.5e-4, -1e-4, 1000.0 / 6842.0 * 1e-4);
    let want = Vector3::new(chip.x, -chip.y, -chip.z);
    assert!(close(r.field_t, want, 1e-18), "{:?}", r.field_t);
    bus.done();
    assert_eq!(MagRange::Gauss16.ctrl2(), 0x60);
}

#[test]
fn lis3mdl_wrong_chip_and_bus_error() {
    // An LSM303D (WHO_AM_I 0x49, AltIMU-10 v4) at 0x1E.
    let mut bus = Mock::new(&[T::write_read(M, vec![0x0F], vec![0x49])]);
    let err = Lis3mdl::new(&mut bus, Lis3mdlConfig::default())
        .err()
        .unwrap();
    assert!(
        err.to_string().starts_with(
            "LIS3MDL at I2C address 0x1e: WHO_AM_I (register 0x0f) reads 0x49, expected 0x3d"
        ),
        "{err}"
    );
    bus.done();
    let mut bus = Mock::new(&[
        T::write_read(M, vec![0x0F], vec![0x3D]),
        T::write(M, vec![0x20, 0x7C]).with_error(ErrorKind::Bus),
    ]);
    let err = Lis3mdl::new(&mut bus, Lis3mdlConfig::default())
        .err()
        .unwrap();
    assert_eq!(
        err.to_string(),
        "LIS3MDL at I2C address 0x1e: writing CTRL_REG1 failed: bus"
    );
    bus.done();
}

const P: u8 = 0x5D;

#[test]
fn lps25h_reads_with_the_auto_increment_bit_and_converts() {
    // CTRL_REG1 = PD | ODR 100 (25 Hz) | BDU = 0xC4.
    // 1013.25 hPa = 4 150 272 LSB (x 4096) = 0x3F5400; 20 °C = (20 - 42.5) x 480 = -10800 LSB.
    let p = 4_150_272i32;
    let t = -10_800i16;
    let pb = p.to_le_bytes();
    let tb = t.to_le_bytes();
    let mut bus = Mock::new(&[
        T::write_read(P, vec![0x0F], vec![0xBD]),
        T::write(P, vec![0x20, 0xC4]),
        T::write_read(P, vec![0x20], vec![0xC4]),
        T::write_read(P, vec![0x27], vec![0x01]), // temperature only
        T::write_read(P, vec![0x27], vec![0x03]),
        T::write_read(P, vec![0xA8], vec![pb[0], pb[1], pb[2], tb[0], tb[1]]),
    ]);
    let mut baro = Lps::new(&mut bus, LpsConfig::default()).unwrap();
    assert_eq!(baro.chip(), LpsChip::Lps25h);
    assert_eq!(baro.poll().unwrap(), None);
    let r = baro.poll().unwrap().unwrap();
    assert_eq!((r.raw_pressure, r.raw_temperature), (p, t));
    assert!(
        (r.pressure_pa - 101_325.0).abs() < 1e-9,
        "{}",
        r.pressure_pa
    );
    assert!((r.temperature_c - 20.0).abs() < 1e-12);
    bus.done();
}

#[test]
fn lps22df_is_recognised_and_its_negative_words_sign_extend() {
    // A 24-bit word with the sign bit set: 0xFFF000 = -4096 LSB = -1 hPa (out of range
    // physically, but it proves the sign extension); temperature 25.5 °C = 2550 LSB.
    let tb = 2550i16.to_le_bytes();
    let mut bus = Mock::new(&[
        T::write_read(P, vec![0x0F], vec![0xB4]),
        T::write(P, vec![0x11, 0x08]),
        T::write(P, vec![0x12, 0x01]),
        T::write(P, vec![0x10, 0x20]),
        T::write_read(P, vec![0x10], vec![0x20, 0x08, 0x01]),
        T::write_read(P, vec![0x27], vec![0x02]), // T_DA only
        T::write_read(P, vec![0x27], vec![0x03]),
        T::write_read(P, vec![0x28], vec![0x00, 0xF0, 0xFF, tb[0], tb[1]]),
    ]);
    let mut baro = Lps::new(&mut bus, LpsConfig::default()).unwrap();
    assert_eq!(baro.chip(), LpsChip::Lps22df);
    assert_eq!(baro.poll().unwrap(), None);
    let r = baro.poll().unwrap().unwrap();
    assert_eq!(r.raw_pressure, -4096);
    assert!((r.pressure_pa + 100.0).abs() < 1e-12);
    assert!((r.temperature_c - 25.5).abs() < 1e-12);
    bus.done();
}
