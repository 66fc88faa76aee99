//! Stable binary encoding of messages: plain little-endian CDR (XCDR1, the ROS 2
//! wire encoding), with a `ros2msg` schema per message type ([`ros2msg_schema`],
//! `dart_msgs/msg/Pose` with nested `dart_msgs/Vector3` ...). The ROS 2 tool chain
//! (`mcap-ros2-support`, the `mcap` tools, Foxglove, PlotJuggler) decodes these MCAP
//! channels without any DART plug-in; `tests/ros2_decoder.rs` checks it with the
//! reference Python decoder.
//!
//! Layout (OMG DDS-XTypes 1.3, 7.4.3 "XCDR1", the encoding ROS 2's Fast-CDR writes
//! by default): 4-byte encapsulation header `00 01 00 00` (CDR_LE), then every leaf in
//! declaration order, each aligned to its own size (at most 8) relative to the end of
//! the header; `bool` is one byte (0 or 1); fixed arrays (byte buffers `uint8[N]`,
//! `uint16[16]`, arrays of structs) have no length prefix; a nested struct is its
//! fields in order, with no alignment of its own. Logs recorded before the schemas
//! were nested (a flat schema with one line per leaf) have the same bytes.

use super::fields::{Fields, Leaf, LeafMut, ScalarKind, Shape, Walker, WalkerMut};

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

/// The ROS 2 package of every DART message type (schema names `dart_msgs/msg/Pose`).
pub const ROS2_PACKAGE: &str = "dart_msgs";

/// The line between concatenated definitions of a `ros2msg` schema (as rosbag2 writes).
pub const SEPARATOR: &str =
    "================================================================================";

/// The ROS 2 type name of the message named `name`: `dart_msgs/msg/NAME`.
pub fn ros2_type_name(name: &str) -> String {
    format!("{ROS2_PACKAGE}/msg/{name}")
}

/// The `ros2msg` schema of `T` (named [`ros2_type_name`]`(T::NAME)`): the message's own
/// definition, then each nested type once, after a [`SEPARATOR`] line and a
/// `MSG: dart_msgs/Type` line, the form rosbag2 writes and `mcap-ros2-support`, the
/// `mcap` tools and Foxglove read. Field types follow the walk ([`Fields::shape`]):
/// scalars as `float64`, `uint32`, ...; [`super::Bytes`] and arrays of scalars as fixed
/// arrays `uint8[N]`, `uint16[16]`; nested structs (`Vector3`, `QuaternionWxyz`,
/// derived structs, messages inside messages) as `dart_msgs/Type`, arrays of them as
/// `dart_msgs/Type[N]`.
///
/// Its CDR layout is exactly what [`encode`] writes: XCDR1 (plain CDR, the ROS 2
/// default) aligns each primitive to its own size (8 at most) from the end of the
/// encapsulation header, and gives a nested struct or a fixed array no header, length
/// or alignment of its own: its fields in order. Text for a type that
/// [`check_schema`] refuses carries the reason as a comment.
pub fn ros2msg_schema<T: Fields>() -> String {
    ros2msg(&T::describe()).unwrap_or_else(|e| format!("# not a valid ROS 2 schema: {e}\n"))
}

/// Checks that `T`'s schema exists and describes exactly what its walk encodes: the
/// same leaves, in the same order, of the same types; ROS 2 names for every type
/// (`[A-Z][A-Za-z0-9]*`) and field (`[a-z][a-z0-9_]*`, no `__`, no trailing `_`); one
/// definition per nested type name. Run for every port type when the registry is built.
pub fn check_schema<T: Fields + Default>() -> Result<(), String> {
    let shape = T::describe();
    let walked: Vec<(String, Option<ScalarKind>)> = {
        struct Kinds {
            path: Vec<String>,
            out: Vec<(String, Option<ScalarKind>)>,
        }
        impl Walker for Kinds {
            fn enter(&mut self, name: &str) {
                self.path.push(name.to_string());
            }
            fn leave(&mut self) {
                self.path.pop();
            }
            fn leaf(&mut self, leaf: Leaf<'_>) {
                self.out.push((self.path.join("."), ScalarKind::of(&leaf)));
            }
        }
        let mut k = Kinds {
            path: Vec::new(),
            out: Vec::new(),
        };
        T::default().walk(&mut k);
        k.out
    };
    let described = shape.leaves();
    if let Some(i) =
        (0..walked.len().max(described.len())).find(|&i| walked.get(i) != described.get(i))
    {
        let show = |l: Option<&(String, Option<ScalarKind>)>| match l {
            Some((n, Some(k))) => format!("`{n}` ({})", k.ros2()),
            Some((n, None)) => format!("`{n}` (bytes)"),
            None => "nothing".to_string(),
        };
        return Err(format!(
            "its describe() disagrees with its walk at leaf {i}: the walk visits {}, the shape \
             describes {}",
            show(walked.get(i)),
            show(described.get(i))
        ));
    }
    ros2msg(&shape).map(|_| ())
}

/// ROS 2 field names: `[a-z][a-z0-9_]*`, no `__`, no trailing `_` (rosidl's rule).
pub fn valid_field_name(n: &str) -> bool {
    n.starts_with(|c: char| c.is_ascii_lowercase())
        && n.chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        && !n.contains("__")
        && !n.ends_with('_')
}

/// ROS 2 message type names: `[A-Z][A-Za-z0-9]*`.
pub fn valid_type_name(n: &str) -> bool {
    n.starts_with(|c: char| c.is_ascii_uppercase()) && n.chars().all(|c| c.is_ascii_alphanumeric())
}

/// (type name, definition body) of each struct, in order of first use.
type Definitions = Vec<(&'static str, String)>;

fn ros2msg(shape: &Shape) -> Result<String, String> {
    let mut defs = Definitions::new();
    match shape {
        Shape::Struct { name, fields } => {
            struct_type(name, fields, &mut defs)?;
        }
        // a hand-written message that is one leaf: a struct with one field `value`
        other => {
            defs.push(("", String::new()));
            let line = format!("{} value\n", field_type(other, &mut defs)?);
            defs[0].1 = line;
        }
    }
    let mut out = String::new();
    for (i, (name, body)) in defs.iter().enumerate() {
        if i > 0 {
            out.push_str(&format!("{SEPARATOR}\nMSG: {ROS2_PACKAGE}/{name}\n"));
        }
        out.push_str(body);
    }
    Ok(out)
}

fn struct_type(
    name: &'static str,
    fields: &[(&'static str, Shape)],
    defs: &mut Definitions,
) -> Result<String, String> {
    if !valid_type_name(name) {
        return Err(format!(
            "type name `{name}` is not a ROS 2 message name ([A-Z][A-Za-z0-9]*)"
        ));
    }
    let known = defs.iter().position(|(n, _)| *n == name);
    let at = known.unwrap_or_else(|| {
        defs.push((name, String::new()));
        defs.len() - 1
    });
    let mut body = String::new();
    if fields.is_empty() {
        return Err(format!("type `{name}` has no fields"));
    }
    for (f, s) in fields {
        if !valid_field_name(f) {
            return Err(format!(
                "field `{f}` of `{name}` is not a ROS 2 field name ([a-z][a-z0-9_]*, no `__`, \
                 no trailing `_`)"
            ));
        }
        body.push_str(&format!("{} {f}\n", field_type(s, defs)?));
    }
    match known {
        Some(_) if defs[at].1 != body => {
            return Err(format!(
                "two different types are named `{name}`: ROS 2 needs one definition per name"
            ));
        }
        Some(_) => {}
        None => defs[at].1 = body,
    }
    Ok(format!("{ROS2_PACKAGE}/{name}"))
}

fn field_type(s: &Shape, defs: &mut Definitions) -> Result<String, String> {
    Ok(match s {
        Shape::Scalar(k) => k.ros2().to_string(),
        Shape::Bytes(n) => format!("uint8[{n}]"),
        Shape::Array(inner, n) => match &**inner {
            Shape::Scalar(k) => format!("{}[{n}]", k.ros2()),
            Shape::Struct { name, fields } => format!("{}[{n}]", struct_type(name, fields, defs)?),
            Shape::Bytes(_) | Shape::Array(..) => {
                return Err(
                    "an array of arrays has no ROS 2 form: wrap the inner array in a \
                     #[derive(Fields)] struct"
                        .into(),
                );
            }
        },
        Shape::Struct { name, fields } => struct_type(name, fields, defs)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{
        GrayFrame, ImuSample, MarkerDetections, MarkerPose, Message, Pose, RcChannels,
    };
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
    fn schemas_are_nested_ros2msg_definitions() {
        assert_eq!(
            ros2msg_schema::<ImuSample>(),
            format!(
                "dart_msgs/Vector3 gyro\ndart_msgs/Vector3 accel\n{SEPARATOR}\n\
                 MSG: dart_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
            )
        );
        assert_eq!(ros2_type_name(ImuSample::NAME), "dart_msgs/msg/ImuSample");
        let s = ros2msg_schema::<GrayFrame>();
        assert_eq!(
            s,
            "uint64 capture_tick\nuint32 width\nuint32 height\nuint8[435600] pixels\n"
        );
        let s = ros2msg_schema::<RcChannels>();
        assert_eq!(s, "uint16[16] us\nuint8 count\nbool failsafe\n");
        // a message inside a message, an array of it, and each nested type defined once
        let s = ros2msg_schema::<MarkerDetections>();
        let defs: Vec<&str> = s.split(&format!("{SEPARATOR}\n")).collect();
        assert_eq!(
            defs,
            [
                "uint64 capture_tick\nuint32 count\ndart_msgs/MarkerPose[8] markers\n",
                "MSG: dart_msgs/MarkerPose\nuint32 id\ndart_msgs/Vector3 p_marker_cam\n\
                 dart_msgs/QuaternionWxyz q_cam_marker\n",
                "MSG: dart_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
                "MSG: dart_msgs/QuaternionWxyz\nfloat64 w\nfloat64 x\nfloat64 y\nfloat64 z\n",
            ]
        );
    }

    #[test]
    fn every_framework_message_has_a_valid_schema_matching_its_walk() {
        use crate::msg::*;
        fn ok<T: Message>() {
            assert_eq!(check_schema::<T>(), Ok(()), "{}", T::NAME);
            assert!(!ros2msg_schema::<T>().starts_with('#'), "{}", T::NAME);
        }
        ok::<ImuSample>();
        ok::<Attitude>();
        ok::<MarkerPose>();
        ok::<MarkerDetections>();
        ok::<Pose>();
        ok::<Setpoint>();
        ok::<AttitudeCommand>();
        ok::<RcChannels>();
        ok::<SerialFrame>();
        ok::<FlightMode>();
        ok::<MissionStatus>();
        ok::<Scalar>();
        ok::<GrayFrame>();
        ok::<LatencyFilterStatus>();
        ok::<Health>();
        ok::<MotorCommands>();
        ok::<BodyState>();
        ok::<CameraPose>();
        ok::<TagCorners>();
        ok::<TagDetections>();
        ok::<MixerStatus>();
        ok::<MixerTelemetry>();
        ok::<LinkStats>();
        ok::<GateTarget>();
    }

    /// A hand-written Fields whose shape says f32 where the walk writes f64, one whose
    /// shape forgets a field, and names ROS 2 refuses.
    #[test]
    fn schema_disagreeing_with_the_walk_or_badly_named_is_refused() {
        #[derive(Default)]
        struct Wrong(f64, u8);
        impl Fields for Wrong {
            fn walk(&self, w: &mut dyn Walker) {
                w.enter("a");
                w.leaf(Leaf::F64(self.0));
                w.leave();
                w.enter("b");
                w.leaf(Leaf::U8(self.1));
                w.leave();
            }
            fn walk_mut(&mut self, _: &mut dyn WalkerMut) {}
            fn describe() -> Shape {
                Shape::Struct {
                    name: "Wrong",
                    fields: vec![("a", Shape::Scalar(ScalarKind::F32))],
                }
            }
        }
        assert_eq!(
            check_schema::<Wrong>(),
            Err(
                "its describe() disagrees with its walk at leaf 0: the walk visits `a` \
                 (float64), the shape describes `a` (float32)"
                    .into()
            )
        );
        let named = |name: &'static str, field: &'static str| {
            ros2msg(&Shape::Struct {
                name,
                fields: vec![(field, Shape::Scalar(ScalarKind::U8))],
            })
        };
        assert!(named("Ok", "a_1").is_ok());
        for (t, f) in [("lower", "a"), ("Under_score", "a"), ("Ok", "Caps")] {
            assert!(named(t, f).is_err(), "{t} {f}");
        }
        for f in ["a__b", "trailing_", "_lead", "9x"] {
            let e = named("Ok", f).unwrap_err();
            assert!(e.contains("not a ROS 2 field name"), "{f}: {e}");
        }
        // two types of one name with different definitions
        let two = Shape::Struct {
            name: "Outer",
            fields: vec![
                ("a", Vector3::<f64>::describe()),
                (
                    "b",
                    Shape::Struct {
                        name: "Vector3",
                        fields: vec![("x", Shape::Scalar(ScalarKind::F32))],
                    },
                ),
            ],
        };
        assert!(
            ros2msg(&two)
                .unwrap_err()
                .contains("two different types are named `Vector3`")
        );
        // arrays of arrays have no ROS 2 form
        let nested = Shape::Struct {
            name: "Grid",
            fields: vec![("m", <[[f64; 2]; 2]>::describe())],
        };
        assert!(ros2msg(&nested).unwrap_err().contains("array of arrays"));
    }
}
