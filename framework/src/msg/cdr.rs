//! Stable binary encoding of messages: plain little-endian CDR (XCDR1, the ROS 2
//! wire encoding), with a flat `ros2msg` schema. Foxglove Studio and PlotJuggler
//! decode and plot these MCAP channels without any DART plug-in.
//!
//! Layout: 4-byte encapsulation header `00 01 00 00` (CDR_LE), then every leaf in
//! declaration order, each aligned to its own size relative to the end of the header;
//! `bool` is one byte (0 or 1); byte buffers are fixed `uint8[N]` arrays without a
//! length prefix.

use super::fields::{Fields, Leaf, LeafMut, Walker, WalkerMut};

pub const ENCAPSULATION: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a payload did not decode.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("payload truncated: needed {needed} bytes at offset {offset}, have {len}")]
    Truncated {
        needed: usize,
        offset: usize,
        len: usize,
    },
    #[error("bad encapsulation header {0:02x?} (expected CDR little-endian 00 01 00 00)")]
    Header([u8; 4]),
    #[error("invalid bool byte {0} at offset {1}")]
    Bool(u8, usize),
    #[error("{0} trailing bytes after the last field")]
    Trailing(usize),
}

struct Encoder<'a> {
    out: &'a mut Vec<u8>,
}

impl Encoder<'_> {
    fn put(&mut self, bytes: &[u8]) {
        let body = self.out.len() - ENCAPSULATION.len();
        let align = bytes.len().min(8);
        let pad = (align - body % align) % align;
        self.out.extend(std::iter::repeat_n(0u8, pad));
        self.out.extend_from_slice(bytes);
    }
}

impl Walker for Encoder<'_> {
    fn enter(&mut self, _: &str) {}
    fn leave(&mut self) {}
    fn leaf(&mut self, leaf: Leaf<'_>) {
        match leaf {
            Leaf::F64(v) => self.put(&v.to_le_bytes()),
            Leaf::F32(v) => self.put(&v.to_le_bytes()),
            Leaf::U8(v) => self.put(&[v]),
            Leaf::U16(v) => self.put(&v.to_le_bytes()),
            Leaf::U32(v) => self.put(&v.to_le_bytes()),
            Leaf::U64(v) => self.put(&v.to_le_bytes()),
            Leaf::I32(v) => self.put(&v.to_le_bytes()),
            Leaf::I64(v) => self.put(&v.to_le_bytes()),
            Leaf::Bool(v) => self.put(&[u8::from(v)]),
            Leaf::Bytes(b) => self.out.extend_from_slice(b),
        }
    }
}

/// Appends the CDR encoding of `value` (header included) to `out`.
pub fn encode<T: Fields + ?Sized>(value: &T, out: &mut Vec<u8>) {
    out.extend_from_slice(&ENCAPSULATION);
    value.walk(&mut Encoder { out });
}

struct Decoder<'a> {
    input: &'a [u8],
    pos: usize,
    err: Option<DecodeError>,
}

impl Decoder<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut buf = [0u8; N];
        if self.err.is_some() {
            return buf;
        }
        let body = self.pos - ENCAPSULATION.len();
        let align = N.min(8);
        let start = self.pos + (align - body % align) % align;
        match self.input.get(start..start + N) {
            Some(s) => {
                buf.copy_from_slice(s);
                self.pos = start + N;
            }
            None => {
                self.err = Some(DecodeError::Truncated {
                    needed: N,
                    offset: start,
                    len: self.input.len(),
                })
            }
        }
        buf
    }
}

impl WalkerMut for Decoder<'_> {
    fn enter(&mut self, _: &str) {}
    fn leave(&mut self) {}
    fn leaf(&mut self, leaf: LeafMut<'_>) {
        match leaf {
            LeafMut::F64(v) => *v = f64::from_le_bytes(self.take()),
            LeafMut::F32(v) => *v = f32::from_le_bytes(self.take()),
            LeafMut::U8(v) => *v = self.take::<1>()[0],
            LeafMut::U16(v) => *v = u16::from_le_bytes(self.take()),
            LeafMut::U32(v) => *v = u32::from_le_bytes(self.take()),
            LeafMut::U64(v) => *v = u64::from_le_bytes(self.take()),
            LeafMut::I32(v) => *v = i32::from_le_bytes(self.take()),
            LeafMut::I64(v) => *v = i64::from_le_bytes(self.take()),
            LeafMut::Bool(v) => {
                let at = self.pos;
                match self.take::<1>()[0] {
                    0 => *v = false,
                    1 => *v = true,
                    b if self.err.is_none() => self.err = Some(DecodeError::Bool(b, at)),
                    _ => {}
                }
            }
            LeafMut::Bytes(b) => {
                if self.err.is_some() {
                    return;
                }
                match self.input.get(self.pos..self.pos + b.len()) {
                    Some(s) => {
                        b.copy_from_slice(s);
                        self.pos += b.len();
                    }
                    None => {
                        self.err = Some(DecodeError::Truncated {
                            needed: b.len(),
                            offset: self.pos,
                            len: self.input.len(),
                        })
                    }
                }
            }
        }
    }
}

/// Decodes a CDR payload written by [`encode`] into `value`.
pub fn decode<T: Fields + ?Sized>(input: &[u8], value: &mut T) -> Result<(), DecodeError> {
    let header: [u8; 4] =
        input
            .get(..4)
            .and_then(|h| h.try_into().ok())
            .ok_or(DecodeError::Truncated {
                needed: 4,
                offset: 0,
                len: input.len(),
            })?;
    if header != ENCAPSULATION {
        return Err(DecodeError::Header(header));
    }
    let mut d = Decoder {
        input,
        pos: 4,
        err: None,
    };
    value.walk_mut(&mut d);
    if let Some(e) = d.err {
        return Err(e);
    }
    match input.len() - d.pos {
        0 => Ok(()),
        // CDR may pad the end to 4 or 8 bytes; accept zero padding only
        n if n < 8 && input[d.pos..].iter().all(|b| *b == 0) => Ok(()),
        n => Err(DecodeError::Trailing(n)),
    }
}

/// The flat `ros2msg` schema of a message: one field per leaf, dots become `_`.
pub fn ros2msg_schema<T: Fields + ?Sized>(value: &T) -> String {
    struct Schema {
        path: Vec<String>,
        out: String,
    }
    impl Walker for Schema {
        fn enter(&mut self, name: &str) {
            self.path.push(name.to_string());
        }
        fn leave(&mut self) {
            self.path.pop();
        }
        fn leaf(&mut self, leaf: Leaf<'_>) {
            let ty = match leaf {
                Leaf::F64(_) => "float64".to_string(),
                Leaf::F32(_) => "float32".to_string(),
                Leaf::U8(_) => "uint8".to_string(),
                Leaf::U16(_) => "uint16".to_string(),
                Leaf::U32(_) => "uint32".to_string(),
                Leaf::U64(_) => "uint64".to_string(),
                Leaf::I32(_) => "int32".to_string(),
                Leaf::I64(_) => "int64".to_string(),
                Leaf::Bool(_) => "bool".to_string(),
                Leaf::Bytes(b) => format!("uint8[{}]", b.len()),
            };
            let name = self.path.join("_");
            let name = if name.is_empty() {
                "value".into()
            } else {
                name
            };
            self.out.push_str(&format!("{ty} {}\n", field_ident(&name)));
        }
    }
    let mut s = Schema {
        path: Vec::new(),
        out: String::new(),
    };
    value.walk(&mut s);
    s.out
}

/// ros2msg field names must start with a letter.
fn field_ident(name: &str) -> String {
    if name.starts_with(|c: char| c.is_ascii_alphabetic()) {
        name.to_string()
    } else {
        format!("f_{name}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{GrayFrame, ImuSample, MarkerDetections, MarkerPose, Pose, RcChannels};
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn layout_is_plain_little_endian_cdr() {
        let imu = ImuSample {
            gyro: Vector3::new(1.0, 2.0, 3.0),
            accel: Vector3::new(-1.5, 0.0, 9.81),
        };
        let mut out = Vec::new();
        encode(&imu, &mut out);
        assert_eq!(out.len(), 4 + 6 * 8);
        assert_eq!(&out[..4], &ENCAPSULATION);
        assert_eq!(&out[4..12], &1.0f64.to_le_bytes());
        assert_eq!(&out[44..52], &9.81f64.to_le_bytes());
    }

    #[test]
    fn alignment_pads_to_field_size() {
        // RcChannels: 16 x u16 (32 bytes), u8 count, bool failsafe
        let rc = RcChannels::default();
        let mut out = Vec::new();
        encode(&rc, &mut out);
        assert_eq!(out.len(), 4 + 32 + 1 + 1);
        // Pose ends with f64 psi then a bool: no padding before the bool
        let mut p = Vec::new();
        encode(&Pose::default(), &mut p);
        assert_eq!(p.len(), 4 + (3 + 3 + 4 + 1) * 8 + 1);
        // MarkerDetections: u64, u32, then MarkerPose{u32, f64...}: the f64 after the
        // second u32 is aligned to 8
        let mut d = MarkerDetections::default();
        d.push(MarkerPose {
            id: 7,
            p_marker_cam: Vector3::new(0.1, 0.2, 3.0),
            q_cam_marker: UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
        });
        let mut out = Vec::new();
        encode(&d, &mut out);
        assert_eq!(out[4 + 8..4 + 12], 1u32.to_le_bytes());
        assert_eq!(out[4 + 12..4 + 16], 7u32.to_le_bytes());
        assert_eq!(out[4 + 16..4 + 24], 0.1f64.to_le_bytes());
    }

    #[test]
    fn round_trips_every_bit() {
        let mut d = MarkerDetections {
            capture_tick: 123_456_789,
            ..Default::default()
        };
        for i in 0..5 {
            d.push(MarkerPose {
                id: i,
                p_marker_cam: Vector3::new(f64::from(i), -0.0, f64::MIN_POSITIVE),
                q_cam_marker: UnitQuaternion::from_euler_angles(0.3, -0.2, f64::from(i)),
            });
        }
        let mut out = Vec::new();
        encode(&d, &mut out);
        let mut back = MarkerDetections::default();
        decode(&out, &mut back).unwrap();
        assert_eq!(back, d);
        let mut again = Vec::new();
        encode(&back, &mut again);
        assert_eq!(again, out);
    }

    #[test]
    fn large_frames_round_trip() {
        let mut f = GrayFrame::default();
        f.pixels.0[12345] = 200;
        f.capture_tick = 9;
        let mut out = Vec::new();
        encode(&f, &mut out);
        let mut back = GrayFrame::default();
        decode(&out, &mut back).unwrap();
        assert_eq!(back.pixels.0[12345], 200);
        assert_eq!(back.capture_tick, 9);
    }

    #[test]
    fn damaged_payloads_are_errors() {
        let mut out = Vec::new();
        encode(&RcChannels::default(), &mut out);
        let mut v = RcChannels::default();
        assert!(matches!(
            decode(&out[..10], &mut v),
            Err(DecodeError::Truncated { .. })
        ));
        assert!(matches!(
            decode(&out[..2], &mut v),
            Err(DecodeError::Truncated { .. })
        ));
        let mut bad = out.clone();
        bad[0] = 1;
        assert!(matches!(decode(&bad, &mut v), Err(DecodeError::Header(_))));
        let mut bad = out.clone();
        *bad.last_mut().unwrap() = 2;
        assert!(matches!(decode(&bad, &mut v), Err(DecodeError::Bool(2, _))));
        let mut long = out.clone();
        long.extend([1u8; 9]);
        assert!(matches!(
            decode(&long, &mut v),
            Err(DecodeError::Trailing(9))
        ));
    }

    #[test]
    fn schema_is_flat_ros2msg() {
        let s = ros2msg_schema(&ImuSample::default());
        assert_eq!(
            s,
            "float64 gyro_x\nfloat64 gyro_y\nfloat64 gyro_z\nfloat64 accel_x\nfloat64 accel_y\nfloat64 accel_z\n"
        );
        let s = ros2msg_schema(&GrayFrame::default());
        assert!(s.ends_with("uint8[435600] pixels\n"), "{s}");
        let s = ros2msg_schema(&RcChannels::default());
        assert!(s.starts_with("uint16 us_0\n"), "{s}");
    }
}
