//! A tiny reflection of message fields: every message is a tree of named fields
//! whose leaves are fixed-size scalars (or fixed byte arrays). One walker gives the
//! CDR codec, CSV columns, schema text and human-readable dumps, so no message
//! needs hand-written encoders.

use nalgebra::{Quaternion, UnitQuaternion, Vector2, Vector3};

/// A read-only view of one leaf.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Leaf<'a> {
    F64(f64),
    F32(f32),
    U8(u8),
    U16(u16),
    U32(u32),
    U64(u64),
    I32(i32),
    I64(i64),
    Bool(bool),
    Bytes(&'a [u8]),
}

/// A mutable view of one leaf.
pub enum LeafMut<'a> {
    F64(&'a mut f64),
    F32(&'a mut f32),
    U8(&'a mut u8),
    U16(&'a mut u16),
    U32(&'a mut u32),
    U64(&'a mut u64),
    I32(&'a mut i32),
    I64(&'a mut i64),
    Bool(&'a mut bool),
    Bytes(&'a mut [u8]),
}

/// Visits fields in declaration order.
pub trait Walker {
    fn enter(&mut self, name: &str);
    fn leave(&mut self);
    fn leaf(&mut self, leaf: Leaf<'_>);
}

/// Visits fields in declaration order, mutably.
pub trait WalkerMut {
    fn enter(&mut self, name: &str);
    fn leave(&mut self);
    fn leaf(&mut self, leaf: LeafMut<'_>);
}

/// A value made of named fields with scalar leaves. Derive it (`#[derive(Fields)]`, or
/// `#[derive(Message)]` for a message) so that every field is walked, in declaration order.
pub trait Fields {
    fn walk(&self, w: &mut dyn Walker);
    fn walk_mut(&mut self, w: &mut dyn WalkerMut);
    /// The type's structure (struct and field names, arrays, leaf types), the source of
    /// its ROS 2 schema ([`super::cdr::ros2msg_schema`]). It must describe exactly what
    /// [`walk`](Self::walk) visits; [`super::cdr::check_schema`] checks that for every
    /// port type when the registry is built.
    fn describe() -> Shape
    where
        Self: Sized;
}

/// The scalar types of a leaf, named as in ROS 2 (`float64`, `uint32`, ...).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScalarKind {
    F64,
    F32,
    U8,
    U16,
    U32,
    U64,
    I32,
    I64,
    Bool,
}

impl ScalarKind {
    /// The ROS 2 primitive type.
    pub fn ros2(self) -> &'static str {
        match self {
            Self::F64 => "float64",
            Self::F32 => "float32",
            Self::U8 => "uint8",
            Self::U16 => "uint16",
            Self::U32 => "uint32",
            Self::U64 => "uint64",
            Self::I32 => "int32",
            Self::I64 => "int64",
            Self::Bool => "bool",
        }
    }

    /// The kind of a leaf (`None` for a byte buffer).
    pub fn of(leaf: &Leaf<'_>) -> Option<Self> {
        Some(match leaf {
            Leaf::F64(_) => Self::F64,
            Leaf::F32(_) => Self::F32,
            Leaf::U8(_) => Self::U8,
            Leaf::U16(_) => Self::U16,
            Leaf::U32(_) => Self::U32,
            Leaf::U64(_) => Self::U64,
            Leaf::I32(_) => Self::I32,
            Leaf::I64(_) => Self::I64,
            Leaf::Bool(_) => Self::Bool,
            Leaf::Bytes(_) => return None,
        })
    }
}

/// The static structure of a [`Fields`] type.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Shape {
    /// One scalar leaf.
    Scalar(ScalarKind),
    /// A [`Bytes<N>`] buffer: one leaf of N bytes (`uint8[N]`).
    Bytes(usize),
    /// A fixed array `[T; N]`, elements walked as fields `0`, `1`, ...
    Array(Box<Shape>, usize),
    /// A struct: its type name (a message's NAME, a derived struct's name, `Vector3`) and
    /// its fields in declaration order.
    Struct {
        name: &'static str,
        fields: Vec<(&'static str, Shape)>,
    },
}

impl Shape {
    /// The dotted leaf names and kinds this shape walks, in order (the names of
    /// [`leaves`]; `None` for a byte buffer).
    pub fn leaves(&self) -> Vec<(String, Option<ScalarKind>)> {
        fn go(s: &Shape, path: &mut Vec<String>, out: &mut Vec<(String, Option<ScalarKind>)>) {
            match s {
                Shape::Scalar(k) => out.push((path.join("."), Some(*k))),
                Shape::Bytes(_) => out.push((path.join("."), None)),
                Shape::Array(inner, n) => {
                    for i in 0..*n {
                        path.push(index_name(i).to_string());
                        go(inner, path, out);
                        path.pop();
                    }
                }
                Shape::Struct { fields, .. } => {
                    for (name, f) in fields {
                        path.push((*name).to_string());
                        go(f, path, out);
                        path.pop();
                    }
                }
            }
        }
        let mut out = Vec::new();
        go(self, &mut Vec::new(), &mut out);
        out
    }
}

/// Plain data: a `Copy` value with a fixed layout (`#[repr(C)]` or a primitive) and no
/// pointer, reference, handle or index into memory outside itself, so that its bytes mean
/// the same in another process. `#[derive(Message)]` and `#[derive(Fields)]` implement it
/// after checking `#[repr(C)]` and that every field is `PlainData`; this is what makes
/// their `ZeroCopySend` sound.
///
/// # Safety
/// Implement it only for types that satisfy the above.
#[diagnostic::on_unimplemented(
    message = "`{Self}` is not plain data (PlainData)",
    note = "message fields must be scalars, fixed arrays, `Bytes<N>`, nalgebra `Vector2/3`, `Quaternion` or `UnitQuaternion` of f64, or `#[derive(Fields)]` structs"
)]
pub unsafe trait PlainData: Copy + 'static {}

// SAFETY: primitives without pointers; arrays and `Bytes` of plain data are plain data.
unsafe impl<T: PlainData, const N: usize> PlainData for [T; N] {}
unsafe impl<const N: usize> PlainData for Bytes<N> {}
// SAFETY (nalgebra 0.35 source): `Matrix` is `#[repr(C)] { data: S, _phantoms:
// PhantomData }`, `ArrayStorage` is `#[repr(transparent)]` over `[[T; R]; C]`,
// `Quaternion` is `#[repr(C)] { coords: Vector4<T> }` and `Unit` is
// `#[repr(transparent)] { value: T }`: with T = f64, arrays of f64 and nothing else.
unsafe impl PlainData for Vector2<f64> {}
unsafe impl PlainData for Vector3<f64> {}
unsafe impl PlainData for Quaternion<f64> {}
unsafe impl PlainData for UnitQuaternion<f64> {}

macro_rules! scalar {
    ($t:ty, $v:ident) => {
        // SAFETY: a primitive scalar.
        unsafe impl PlainData for $t {}
        impl Fields for $t {
            fn walk(&self, w: &mut dyn Walker) {
                w.leaf(Leaf::$v(*self));
            }
            fn walk_mut(&mut self, w: &mut dyn WalkerMut) {
                w.leaf(LeafMut::$v(self));
            }
            fn describe() -> Shape {
                Shape::Scalar(ScalarKind::$v)
            }
        }
    };
}
scalar!(f64, F64);
scalar!(f32, F32);
scalar!(u8, U8);
scalar!(u16, U16);
scalar!(u32, U32);
scalar!(u64, U64);
scalar!(i32, I32);
scalar!(i64, I64);
scalar!(bool, Bool);

/// Fixed byte buffers (image rows, serial frames) are one leaf, not N.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C)]
pub struct Bytes<const N: usize>(pub [u8; N]);

impl<const N: usize> Default for Bytes<N> {
    fn default() -> Self {
        Self([0; N])
    }
}

impl<const N: usize> Fields for Bytes<N> {
    fn walk(&self, w: &mut dyn Walker) {
        w.leaf(Leaf::Bytes(&self.0));
    }
    fn walk_mut(&mut self, w: &mut dyn WalkerMut) {
        w.leaf(LeafMut::Bytes(&mut self.0));
    }
    fn describe() -> Shape {
        Shape::Bytes(N)
    }
}

/// Arrays of fields are named by index: `corners.0.x`.
impl<T: Fields, const N: usize> Fields for [T; N] {
    fn walk(&self, w: &mut dyn Walker) {
        for (i, item) in self.iter().enumerate() {
            w.enter(index_name(i));
            item.walk(w);
            w.leave();
        }
    }
    fn walk_mut(&mut self, w: &mut dyn WalkerMut) {
        for (i, item) in self.iter_mut().enumerate() {
            w.enter(index_name(i));
            item.walk_mut(w);
            w.leave();
        }
    }
    fn describe() -> Shape {
        Shape::Array(Box::new(T::describe()), N)
    }
}

/// The field name of element `i` of an array: `0` .. `31`, then `n` (longer arrays of
/// scalars belong in [`Bytes`] or a struct).
fn index_name(i: usize) -> &'static str {
    INDEX_NAMES.get(i).copied().unwrap_or("n")
}

const INDEX_NAMES: [&str; 32] = [
    "0", "1", "2", "3", "4", "5", "6", "7", "8", "9", "10", "11", "12", "13", "14", "15", "16",
    "17", "18", "19", "20", "21", "22", "23", "24", "25", "26", "27", "28", "29", "30", "31",
];

fn walk_named(w: &mut dyn Walker, names: &[&str], values: &[f64]) {
    for (n, v) in names.iter().zip(values) {
        w.enter(n);
        w.leaf(Leaf::F64(*v));
        w.leave();
    }
}

fn walk_named_mut(w: &mut dyn WalkerMut, names: &[&str], values: &mut [&mut f64]) {
    for (n, v) in names.iter().zip(values.iter_mut()) {
        w.enter(n);
        w.leaf(LeafMut::F64(v));
        w.leave();
    }
}

impl Fields for Vector3<f64> {
    fn walk(&self, w: &mut dyn Walker) {
        walk_named(w, &["x", "y", "z"], self.as_slice());
    }
    fn walk_mut(&mut self, w: &mut dyn WalkerMut) {
        let [x, y, z] = self.as_mut_slice() else {
            return;
        };
        walk_named_mut(w, &["x", "y", "z"], &mut [x, y, z]);
    }
    fn describe() -> Shape {
        named_shape("Vector3", &["x", "y", "z"])
    }
}

impl Fields for Vector2<f64> {
    fn walk(&self, w: &mut dyn Walker) {
        walk_named(w, &["x", "y"], self.as_slice());
    }
    fn walk_mut(&mut self, w: &mut dyn WalkerMut) {
        let [x, y] = self.as_mut_slice() else {
            return;
        };
        walk_named_mut(w, &["x", "y"], &mut [x, y]);
    }
    fn describe() -> Shape {
        named_shape("Vector2", &["x", "y"])
    }
}

/// Quaternions are walked as `w, x, y, z` (scalar first, as the thesis writes them).
impl Fields for Quaternion<f64> {
    fn walk(&self, w: &mut dyn Walker) {
        walk_named(w, &["w", "x", "y", "z"], &[self.w, self.i, self.j, self.k]);
    }
    fn walk_mut(&mut self, w: &mut dyn WalkerMut) {
        let c = &mut self.coords; // storage order i, j, k, w
        let [i, j, k, s] = c.as_mut_slice() else {
            return;
        };
        walk_named_mut(w, &["w", "x", "y", "z"], &mut [s, i, j, k]);
    }
    /// `QuaternionWxyz`, not ROS's `geometry_msgs/Quaternion`, which orders x, y, z, w.
    fn describe() -> Shape {
        named_shape("QuaternionWxyz", &["w", "x", "y", "z"])
    }
}

impl Fields for UnitQuaternion<f64> {
    fn walk(&self, w: &mut dyn Walker) {
        self.as_ref().walk(w);
    }
    fn walk_mut(&mut self, w: &mut dyn WalkerMut) {
        self.as_mut_unchecked().walk_mut(w);
    }
    fn describe() -> Shape {
        Quaternion::<f64>::describe()
    }
}

fn named_shape(name: &'static str, fields: &[&'static str]) -> Shape {
    Shape::Struct {
        name,
        fields: fields
            .iter()
            .map(|f| (*f, Shape::Scalar(ScalarKind::F64)))
            .collect(),
    }
}

/// Dotted leaf names (`gyro.x`) with their values, for CSV and dumps.
pub fn leaves<T: Fields + ?Sized>(value: &T) -> Vec<(String, LeafValue)> {
    struct Collect {
        path: Vec<String>,
        out: Vec<(String, LeafValue)>,
    }
    impl Walker for Collect {
        fn enter(&mut self, name: &str) {
            self.path.push(name.to_string());
        }
        fn leave(&mut self) {
            self.path.pop();
        }
        fn leaf(&mut self, leaf: Leaf<'_>) {
            self.out.push((self.path.join("."), LeafValue::from(leaf)));
        }
    }
    let mut c = Collect {
        path: Vec::new(),
        out: Vec::new(),
    };
    value.walk(&mut c);
    c.out
}

/// An owned leaf value, for dumps and comparisons outside the hot path.
#[derive(Clone, Debug, PartialEq)]
pub enum LeafValue {
    Float(f64),
    Int(i128),
    Bool(bool),
    Bytes(Vec<u8>),
}

impl From<Leaf<'_>> for LeafValue {
    fn from(l: Leaf<'_>) -> Self {
        match l {
            Leaf::F64(v) => Self::Float(v),
            Leaf::F32(v) => Self::Float(f64::from(v)),
            Leaf::U8(v) => Self::Int(v.into()),
            Leaf::U16(v) => Self::Int(v.into()),
            Leaf::U32(v) => Self::Int(v.into()),
            Leaf::U64(v) => Self::Int(v.into()),
            Leaf::I32(v) => Self::Int(v.into()),
            Leaf::I64(v) => Self::Int(v.into()),
            Leaf::Bool(v) => Self::Bool(v),
            Leaf::Bytes(b) => Self::Bytes(b.to_vec()),
        }
    }
}

impl std::fmt::Display for LeafValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Float(v) => write!(f, "{v:?}"),
            Self::Int(v) => write!(f, "{v}"),
            Self::Bool(v) => write!(f, "{v}"),
            Self::Bytes(b) => write!(f, "<{} bytes, fnv1a {:016x}>", b.len(), fnv1a(b)),
        }
    }
}

impl LeafValue {
    /// The value as a CSV cell.
    pub fn as_f64(&self) -> f64 {
        match self {
            Self::Float(v) => *v,
            Self::Int(v) => *v as f64,
            Self::Bool(v) => f64::from(u8::from(*v)),
            Self::Bytes(_) => f64::NAN,
        }
    }
}

/// FNV-1a, 64 bit: stable across platforms and Rust releases (unlike `DefaultHasher`).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Sets every numeric leaf from `get(dotted name)`; returns the names `get` had no
/// value for (those leaves keep their value). Byte buffers are skipped.
pub fn set_leaves<T: Fields + ?Sized>(
    value: &mut T,
    get: &mut dyn FnMut(&str) -> Option<f64>,
) -> Vec<String> {
    struct Set<'g> {
        path: Vec<String>,
        get: &'g mut dyn FnMut(&str) -> Option<f64>,
        missing: Vec<String>,
    }
    impl WalkerMut for Set<'_> {
        fn enter(&mut self, name: &str) {
            self.path.push(name.to_string());
        }
        fn leave(&mut self) {
            self.path.pop();
        }
        fn leaf(&mut self, leaf: LeafMut<'_>) {
            if let LeafMut::Bytes(_) = leaf {
                return;
            }
            let name = self.path.join(".");
            let Some(v) = (self.get)(&name) else {
                self.missing.push(name);
                return;
            };
            match leaf {
                LeafMut::F64(x) => *x = v,
                LeafMut::F32(x) => *x = v as f32,
                LeafMut::U8(x) => *x = v as u8,
                LeafMut::U16(x) => *x = v as u16,
                LeafMut::U32(x) => *x = v as u32,
                LeafMut::U64(x) => *x = v as u64,
                LeafMut::I32(x) => *x = v as i32,
                LeafMut::I64(x) => *x = v as i64,
                LeafMut::Bool(x) => *x = v != 0.0,
                LeafMut::Bytes(_) => {}
            }
        }
    }
    let mut s = Set {
        path: Vec::new(),
        get,
        missing: Vec::new(),
    };
    value.walk_mut(&mut s);
    s.missing
}

/// Checks that the leaves of `T`'s [`Fields`] cover `T`'s bytes as its fields do: each
/// leaf lies inside the value, no two overlap, and no uncovered run of bytes is as long
/// as `T`'s alignment.
///
/// Why that catches a forgotten field: in a `#[repr(C)]` struct (and in any layout that
/// pads only for alignment) a field starts at the first offset aligned for it after the
/// previous field, and a struct ends at the first offset aligned for it after its last
/// field; alignments are powers of two, so the padding between the last byte of one leaf
/// and the first byte of the next (or the end) is shorter than the largest alignment
/// involved, which is at most `align_of::<T>()`. A run of at least that many uncovered
/// bytes is therefore not padding but a field that the walker skipped. A forgotten `f64`,
/// `u64` or vector of them leaves at least 8 uncovered bytes, and `T` containing it has
/// an alignment of at most 8: always caught. (A forgotten `u8` can hide in padding.)
pub fn check_coverage<T: Fields + Default>() -> Result<(), String> {
    struct Spans {
        base: usize,
        path: Vec<String>,
        spans: Vec<(usize, usize, String)>,
    }
    impl WalkerMut for Spans {
        fn enter(&mut self, name: &str) {
            self.path.push(name.to_string());
        }
        fn leave(&mut self) {
            self.path.pop();
        }
        fn leaf(&mut self, leaf: LeafMut<'_>) {
            fn at<V>(r: &V) -> (usize, usize) {
                (r as *const V as usize, size_of::<V>())
            }
            let (addr, len) = match leaf {
                LeafMut::F64(r) => at(r),
                LeafMut::F32(r) => at(r),
                LeafMut::U8(r) => at(r),
                LeafMut::U16(r) => at(r),
                LeafMut::U32(r) => at(r),
                LeafMut::U64(r) => at(r),
                LeafMut::I32(r) => at(r),
                LeafMut::I64(r) => at(r),
                LeafMut::Bool(r) => at(r),
                LeafMut::Bytes(b) => (b.as_ptr() as usize, b.len()),
            };
            let off = addr.wrapping_sub(self.base);
            let name = match self.path.join(".") {
                n if n.is_empty() => "(value)".to_string(),
                n => n,
            };
            self.spans.push((off, off.saturating_add(len), name));
        }
    }
    let mut value = Box::<T>::default();
    let mut s = Spans {
        base: &*value as *const T as usize,
        path: Vec::new(),
        spans: Vec::new(),
    };
    value.walk_mut(&mut s);
    let (size, align) = (size_of::<T>(), align_of::<T>());
    s.spans.sort();
    let mut end = 0;
    let mut prev = "the start".to_string();
    for (a, b, name) in &s.spans {
        if *b > size {
            return Err(format!(
                "leaf `{name}` lies outside the value ({size} bytes)"
            ));
        }
        if *a < end {
            return Err(format!("leaves {prev} and `{name}` overlap"));
        }
        if a - end >= align {
            return Err(format!(
                "bytes {end}..{a} (between {prev} and `{name}`) are not walked: a field is missing from its Fields"
            ));
        }
        end = *b;
        prev = format!("`{name}`");
    }
    if size - end >= align {
        return Err(format!(
            "bytes {end}..{size} (after {prev}) are not walked: a field is missing from its Fields"
        ));
    }
    Ok(())
}
