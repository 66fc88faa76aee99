//! How a sensor board is mounted: the rotation taking the chip's axes (printed on the
//! board) into the body frame FRD (x forward, y right, z down; `dart_framework::msg::frames`).
//!
//! ST's accelerometers and gyroscopes (LSM6DS33, LSM6DSO) and the LIS3MDL use right-handed
//! axes; the accelerometer reads specific force, so a chip lying flat, face up, reads
//! +1 g on its z axis (the support pushes it up). In FRD the same specific force of a
//! level body at rest is (0, 0, −9.81) m/s² (`ImuSample::accel`): with the board flat,
//! components up, and its x arrow forward, chip z = up = −z_body, chip x = x_body, and
//! (right-handed) chip y = left = −y_body. That is [`Mounting::ALTIMU_FLAT_X_FORWARD`],
//! "x,-y,-z", the default for DART-1: the thesis does not state the AltIMU's orientation,
//! so check it at bring-up (docs/drivers.md, "IMU").

use nalgebra::{Matrix3, Vector3};

/// A proper rotation made of axis swaps and sign flips: `body[i] = sign[i] * chip[axis[i]]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mounting {
    axis: [usize; 3],
    sign: [i8; 3],
}

/// A mounting specification that is not a proper rotation of the chip axes.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("mounting `{spec}`: {reason} (write the chip axis along body x, y, z, e.g. \"x,-y,-z\")")]
pub struct MountingError {
    pub spec: String,
    pub reason: &'static str,
}

impl Mounting {
    /// Chip axes are body axes.
    pub const IDENTITY: Mounting = Mounting {
        axis: [0, 1, 2],
        sign: [1, 1, 1],
    };

    /// The AltIMU-10 flat, components up, x arrow forward: "x,-y,-z".
    pub const ALTIMU_FLAT_X_FORWARD: Mounting = Mounting {
        axis: [0, 1, 2],
        sign: [1, -1, -1],
    };

    /// Parses "x,-y,-z": the chip axis (with sign) that points along body x, y and z.
    /// Refuses a repeated axis and a mirror (a left-handed map is a mistake, not a mounting).
    pub fn parse(spec: &str) -> Result<Mounting, MountingError> {
        let err = |reason| MountingError {
            spec: spec.to_string(),
            reason,
        };
        let parts: Vec<&str> = spec.split(',').map(str::trim).collect();
        if parts.len() != 3 {
            return Err(err("needs three axes"));
        }
        let mut axis = [0usize; 3];
        let mut sign = [1i8; 3];
        for (i, p) in parts.iter().enumerate() {
            let (s, name) = match p.strip_prefix('-') {
                Some(n) => (-1, n),
                None => (1, p.strip_prefix('+').unwrap_or(p)),
            };
            axis[i] = match name {
                "x" => 0,
                "y" => 1,
                "z" => 2,
                _ => return Err(err("each axis is x, y or z with an optional sign")),
            };
            sign[i] = s;
        }
        if axis[0] == axis[1] || axis[1] == axis[2] || axis[0] == axis[2] {
            return Err(err("an axis is used twice"));
        }
        let m = Mounting { axis, sign };
        if m.matrix().determinant() < 0.0 {
            return Err(err("this is a mirror image, not a rotation"));
        }
        Ok(m)
    }

    /// R_body_chip: `body = R * chip`.
    pub fn matrix(&self) -> Matrix3<f64> {
        let mut m = Matrix3::zeros();
        for i in 0..3 {
            m[(i, self.axis[i])] = f64::from(self.sign[i]);
        }
        m
    }

    /// A chip-frame vector in the body frame (exact: only swaps and sign flips).
    pub fn to_body(&self, chip: Vector3<f64>) -> Vector3<f64> {
        Vector3::from_fn(|i, _| f64::from(self.sign[i]) * chip[self.axis[i]])
    }
}

impl Default for Mounting {
    fn default() -> Self {
        Self::ALTIMU_FLAT_X_FORWARD
    }
}

impl std::fmt::Display for Mounting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names = ["x", "y", "z"];
        for i in 0..3 {
            let sep = if i > 0 { "," } else { "" };
            let s = if self.sign[i] < 0 { "-" } else { "" };
            write!(f, "{sep}{s}{}", names[self.axis[i]])?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn the_default_is_a_half_turn_about_x() {
        let m = Mounting::default();
        assert_eq!(m.to_string(), "x,-y,-z");
        let half_turn = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        assert!((m.matrix() - half_turn.matrix()).abs().max() < 1e-15);
        // A board lying flat reads +1 g on its z: level body at rest, FRD (0, 0, -g).
        let g = 9.80665;
        assert_eq!(
            m.to_body(Vector3::new(0.0, 0.0, g)),
            Vector3::new(0.0, 0.0, -g)
        );
    }

    #[test]
    fn every_proper_axis_map_parses_and_matches_its_matrix() {
        let names = ["x", "y", "z"];
        let mut proper = 0;
        for a in 0..3 {
            for b in 0..3 {
                for c in 0..3 {
                    for signs in 0..8 {
                        let s = |k: usize| if signs >> k & 1 == 1 { "-" } else { "" };
                        let spec = format!(
                            "{}{},{}{},{}{}",
                            s(0),
                            names[a],
                            s(1),
                            names[b],
                            s(2),
                            names[c]
                        );
                        match Mounting::parse(&spec) {
                            Ok(m) => {
                                proper += 1;
                                assert_eq!(m.to_string(), spec);
                                let r = m.matrix();
                                assert!(
                                    (r * r.transpose() - Matrix3::identity()).abs().max() == 0.0
                                );
                                assert_eq!(r.determinant(), 1.0);
                                let v = Vector3::new(1.5, -2.0, 7.25);
                                assert_eq!(m.to_body(v), r * v);
                            }
                            Err(e) => {
                                let distinct = a != b && b != c && a != c;
                                assert!(!distinct || e.reason.contains("mirror"), "{spec}: {e}");
                            }
                        }
                    }
                }
            }
        }
        // The 24 rotations of a cube, no more.
        assert_eq!(proper, 24);
    }

    #[test]
    fn bad_specs_say_what_is_wrong() {
        for (spec, needle) in [
            ("x,y", "three axes"),
            ("x,y,w", "x, y or z"),
            ("x,x,z", "used twice"),
            ("x,y,-z", "mirror"),
        ] {
            let e = Mounting::parse(spec).unwrap_err();
            assert!(e.to_string().contains(needle), "{e}");
            assert!(e.to_string().contains(spec), "{e}");
        }
    }
}
