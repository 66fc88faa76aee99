//! Block parameters: a schema per block kind ([`ParamSpec`]) and the validated
//! values of one instance ([`Params`]). Values are RON text from the graph file; the
//! schema gives type, range, unit and default, which `dart blocks` lists.

use nalgebra::Vector3;
use serde::de::DeserializeOwned;

/// The type and admissible values of a parameter.
#[derive(Clone, Copy, Debug)]
pub enum ParamKind {
    /// A real number in `min..=max`.
    Float {
        min: f64,
        max: f64,
    },
    /// An integer in `min..=max`.
    Int {
        min: i64,
        max: i64,
    },
    Bool,
    /// One of the listed strings (any string when the list is empty).
    Str {
        choices: &'static [&'static str],
    },
    /// A 3-vector `(x, y, z)` or `[x, y, z]`, each component in `min..=max`.
    Vec3 {
        min: f64,
        max: f64,
    },
    /// A list of reals, each in `min..=max`, with `len` entries when given.
    FloatList {
        len: Option<usize>,
        min: f64,
        max: f64,
    },
    /// A list of integers, each in `min..=max`.
    IntList {
        min: i64,
        max: i64,
    },
    /// A structured value the block deserialises itself (world descriptions...).
    Ron {
        type_name: &'static str,
        check: fn(&str) -> Result<(), ron::error::SpannedError>,
    },
}

impl ParamKind {
    /// A structured parameter of serde type `T`.
    pub const fn ron<T: DeserializeOwned>(type_name: &'static str) -> Self {
        Self::Ron {
            type_name,
            check: check_ron::<T>,
        }
    }
}

fn check_ron<T: DeserializeOwned>(text: &str) -> Result<(), ron::error::SpannedError> {
    ron::from_str::<T>(text).map(|_| ())
}

impl std::fmt::Display for ParamKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Float { min, max } => write!(f, "float in [{min}, {max}]"),
            Self::Int { min, max } => write!(f, "int in [{min}, {max}]"),
            Self::Bool => write!(f, "bool"),
            Self::Str { choices: [] } => write!(f, "string"),
            Self::Str { choices } => write!(f, "one of {}", choices.join("|")),
            Self::Vec3 { min, max } => write!(f, "(x, y, z), each in [{min}, {max}]"),
            Self::FloatList {
                len: Some(n),
                min,
                max,
            } => {
                write!(f, "[{n} floats in [{min}, {max}]]")
            }
            Self::FloatList {
                len: None,
                min,
                max,
            } => write!(f, "[floats in [{min}, {max}]]"),
            Self::IntList { min, max } => write!(f, "[ints in [{min}, {max}]]"),
            Self::Ron { type_name, .. } => write!(f, "{type_name}"),
        }
    }
}

/// One parameter of a block kind.
#[derive(Clone, Copy, Debug)]
pub struct ParamSpec {
    pub name: &'static str,
    pub kind: ParamKind,
    /// RON text of the default; `None` makes the parameter required.
    pub default: Option<&'static str>,
    /// SI unit (`"rad/s"`, `"m"`, `"1"` for dimensionless).
    pub unit: &'static str,
    pub doc: &'static str,
}

impl ParamSpec {
    pub const fn new(name: &'static str, kind: ParamKind, unit: &'static str) -> Self {
        Self {
            name,
            kind,
            default: None,
            unit,
            doc: "",
        }
    }
    pub const fn default(mut self, ron: &'static str) -> Self {
        self.default = Some(ron);
        self
    }
    pub const fn doc(mut self, doc: &'static str) -> Self {
        self.doc = doc;
        self
    }
}

/// A parameter problem found by validation or by a block's builder.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("parameter `{param}`: {message}")]
pub struct ParamError {
    pub param: String,
    pub message: String,
    /// Byte offset inside the parameter's RON text, where known.
    pub offset: Option<usize>,
}

impl ParamError {
    pub fn new(param: &str, message: impl Into<String>) -> Self {
        Self {
            param: param.to_string(),
            message: message.into(),
            offset: None,
        }
    }
}

/// Byte offset of a ron error position (1-based line/col) inside `text`.
pub fn offset_of(text: &str, pos: ron::error::Position) -> usize {
    let mut off = 0;
    for (i, line) in text.split_inclusive('\n').enumerate() {
        if i + 1 == pos.line {
            let col: usize = line
                .char_indices()
                .nth(pos.col.saturating_sub(1))
                .map_or(line.len(), |(b, _)| b);
            return off + col;
        }
        off += line.len();
    }
    text.len()
}

fn parse<T: DeserializeOwned>(name: &str, text: &str, what: &str) -> Result<T, ParamError> {
    ron::from_str::<T>(text).map_err(|e| ParamError {
        param: name.to_string(),
        message: format!("expected {what}: {}", e.code),
        offset: Some(offset_of(text, e.span.start)),
    })
}

fn parse_f64(name: &str, text: &str) -> Result<f64, ParamError> {
    match ron::from_str::<f64>(text) {
        Ok(v) => Ok(v),
        Err(e) => match ron::from_str::<i64>(text) {
            Ok(v) => Ok(v as f64),
            Err(_) => Err(ParamError {
                param: name.to_string(),
                message: format!("expected a number, found `{}`", text.trim()),
                offset: Some(offset_of(text, e.span.start)),
            }),
        },
    }
}

fn in_range<T: PartialOrd + Shown>(name: &str, v: T, min: T, max: T) -> Result<(), ParamError> {
    if v >= min && v <= max {
        Ok(())
    } else {
        Err(ParamError::new(
            name,
            format!(
                "value {} is outside [{}, {}]",
                v.shown(),
                min.shown(),
                max.shown()
            ),
        ))
    }
}

/// A number as an error message shows it: `1e300`, not its 301 decimal digits.
trait Shown {
    fn shown(&self) -> String;
}

impl Shown for f64 {
    fn shown(&self) -> String {
        let a = self.abs();
        if a == 0.0 || !a.is_finite() || (1e-6..1e16).contains(&a) {
            format!("{self}")
        } else {
            format!("{self:e}")
        }
    }
}

impl Shown for i64 {
    fn shown(&self) -> String {
        self.to_string()
    }
}

/// A NaN or infinite component is not "outside" a range: it is not a number to compare.
fn finite_in_range(name: &str, v: f64, min: f64, max: f64) -> Result<(), ParamError> {
    if v.is_finite() {
        in_range(name, v, min, max)
    } else {
        Err(ParamError::new(
            name,
            format!(
                "value {v} must be finite (in [{}, {}])",
                min.shown(),
                max.shown()
            ),
        ))
    }
}

/// How many numbers a tuple or list of numbers of any length holds (None: not one).
fn count_numbers(text: &str) -> Option<usize> {
    match ron::from_str::<ron::Value>(text).ok()? {
        ron::Value::Seq(items) => items
            .iter()
            .all(|v| matches!(v, ron::Value::Number(_)))
            .then_some(items.len()),
        ron::Value::Number(_) => Some(1),
        _ => None,
    }
}

fn parse_vec(name: &str, text: &str) -> Result<Vec<f64>, ParamError> {
    if let Ok(v) = ron::from_str::<Vec<f64>>(text) {
        return Ok(v);
    }
    if let Ok((x, y, z)) = ron::from_str::<(f64, f64, f64)>(text) {
        return Ok(vec![x, y, z]);
    }
    // integers in lists are common in hand-written files: `[0, 0, 1]`
    parse::<Vec<i64>>(name, text, "a list of numbers")
        .map(|v| v.iter().map(|x| *x as f64).collect())
}

/// Checks one value against its schema.
pub fn validate(spec: &ParamSpec, text: &str) -> Result<(), ParamError> {
    let n = spec.name;
    match spec.kind {
        ParamKind::Float { min, max } => finite_in_range(n, parse_f64(n, text)?, min, max),
        ParamKind::Int { min, max } => in_range(n, parse::<i64>(n, text, "an integer")?, min, max),
        ParamKind::Bool => parse::<bool>(n, text, "true or false").map(|_| ()),
        ParamKind::Str { choices } => {
            let s = parse::<String>(n, text, "a string")?;
            if choices.is_empty() || choices.contains(&s.as_str()) {
                Ok(())
            } else {
                Err(ParamError::new(
                    n,
                    format!("\"{s}\" is not one of {}", choices.join(", ")),
                ))
            }
        }
        ParamKind::Vec3 { min, max } => {
            const THREE: &str = "a Vec3 takes three numbers, (x, y, z) or [x, y, z]";
            let v = parse_vec(n, text).map_err(|e| match count_numbers(text) {
                Some(k) => ParamError::new(n, format!("{THREE}; got {k}")),
                None => ParamError {
                    message: format!("{THREE}: {}", e.message),
                    ..e
                },
            })?;
            if v.len() != 3 {
                return Err(ParamError::new(n, format!("{THREE}; got {}", v.len())));
            }
            v.iter().try_for_each(|c| finite_in_range(n, *c, min, max))
        }
        ParamKind::FloatList { len, min, max } => {
            let v = parse_vec(n, text)?;
            if let Some(len) = len.filter(|l| *l != v.len()) {
                return Err(ParamError::new(
                    n,
                    format!("expected {len} values, got {}", v.len()),
                ));
            }
            v.iter().try_for_each(|c| finite_in_range(n, *c, min, max))
        }
        ParamKind::IntList { min, max } => parse::<Vec<i64>>(n, text, "a list of integers")?
            .iter()
            .try_for_each(|c| in_range(n, *c, min, max)),
        ParamKind::Ron { type_name, check } => check(text).map_err(|e| ParamError {
            param: n.to_string(),
            message: format!("invalid {type_name}: {}", e.code),
            offset: Some(offset_of(text, e.span.start)),
        }),
    }
}

/// The validated parameter values of one block instance (defaults filled in).
#[derive(Clone, Debug, Default)]
pub struct Params {
    values: Vec<(String, String)>,
}

impl Params {
    /// Values as (name, RON text); used by the graph loader and tests.
    pub fn from_pairs(values: Vec<(String, String)>) -> Self {
        Self { values }
    }

    /// Fills defaults and validates `given` against `specs` (tests and tools).
    pub fn resolve(specs: &[ParamSpec], given: &[(&str, &str)]) -> Result<Self, ParamError> {
        let mut values = Vec::new();
        for (name, _) in given {
            if !specs.iter().any(|s| s.name == *name) {
                return Err(ParamError::new(name, "unknown parameter"));
            }
        }
        for s in specs {
            let text = match given.iter().find(|(n, _)| *n == s.name) {
                Some((_, t)) => t.to_string(),
                None => s
                    .default
                    .ok_or_else(|| ParamError::new(s.name, "missing required parameter"))?
                    .to_string(),
            };
            validate(s, &text)?;
            values.push((s.name.to_string(), text));
        }
        Ok(Self { values })
    }

    pub fn iter(&self) -> impl Iterator<Item = (&str, &str)> {
        self.values.iter().map(|(n, t)| (n.as_str(), t.as_str()))
    }

    /// RON text of a parameter.
    pub fn text(&self, name: &str) -> Result<&str, ParamError> {
        self.values
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, t)| t.as_str())
            .ok_or_else(|| ParamError::new(name, "not declared by this block kind"))
    }

    pub fn f64(&self, name: &str) -> Result<f64, ParamError> {
        parse_f64(name, self.text(name)?)
    }

    pub fn i64(&self, name: &str) -> Result<i64, ParamError> {
        parse(name, self.text(name)?, "an integer")
    }

    pub fn u32(&self, name: &str) -> Result<u32, ParamError> {
        let v = self.i64(name)?;
        u32::try_from(v).map_err(|_| ParamError::new(name, format!("{v} does not fit in u32")))
    }

    pub fn bool(&self, name: &str) -> Result<bool, ParamError> {
        parse(name, self.text(name)?, "true or false")
    }

    pub fn string(&self, name: &str) -> Result<String, ParamError> {
        parse(name, self.text(name)?, "a string")
    }

    pub fn vec3(&self, name: &str) -> Result<Vector3<f64>, ParamError> {
        let v = parse_vec(name, self.text(name)?)?;
        match v.as_slice() {
            [x, y, z] => Ok(Vector3::new(*x, *y, *z)),
            _ => Err(ParamError::new(
                name,
                "a Vec3 takes three numbers, (x, y, z) or [x, y, z]",
            )),
        }
    }

    pub fn f64_list(&self, name: &str) -> Result<Vec<f64>, ParamError> {
        parse_vec(name, self.text(name)?)
    }

    pub fn i64_list(&self, name: &str) -> Result<Vec<i64>, ParamError> {
        parse(name, self.text(name)?, "a list of integers")
    }

    /// A structured parameter deserialised with serde.
    pub fn parse<T: DeserializeOwned>(&self, name: &str) -> Result<T, ParamError> {
        parse(name, self.text(name)?, "a valid value")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPECS: &[ParamSpec] = &[
        ParamSpec::new("beta", ParamKind::Float { min: 0.0, max: 1.0 }, "1").default("0.1"),
        ParamSpec::new("n", ParamKind::Int { min: 1, max: 10 }, "1"),
        ParamSpec::new(
            "q_cb",
            ParamKind::Vec3 {
                min: -1.0,
                max: 1.0,
            },
            "m",
        )
        .default("(0, 0, 0.1)"),
    ];

    #[test]
    fn defaults_and_ranges() {
        let p = Params::resolve(SPECS, &[("n", "3")]).unwrap();
        assert_eq!(p.f64("beta").unwrap(), 0.1);
        assert_eq!(p.i64("n").unwrap(), 3);
        assert_eq!(p.vec3("q_cb").unwrap(), Vector3::new(0.0, 0.0, 0.1));
        let e = Params::resolve(SPECS, &[("n", "11")]).unwrap_err();
        assert_eq!(e.param, "n");
        assert!(e.message.contains("outside [1, 10]"), "{e}");
        assert!(
            Params::resolve(SPECS, &[])
                .unwrap_err()
                .message
                .contains("missing")
        );
        // huge and tiny values are shown as they were written, not as 300 digits
        let e = Params::resolve(SPECS, &[("n", "2"), ("beta", "1e308")]).unwrap_err();
        assert_eq!(e.message, "value 1e308 is outside [0, 1]");
        let e = Params::resolve(SPECS, &[("n", "2"), ("q_cb", "(0, -2.5e-9, 3e20)")]).unwrap_err();
        assert_eq!(e.message, "value 3e20 is outside [-1, 1]");
        let e = Params::resolve(SPECS, &[("n", "2"), ("beta", "-0.25")]).unwrap_err();
        assert_eq!(e.message, "value -0.25 is outside [0, 1]");
        // a Vec3 of two numbers says what it takes and how many it got
        for two in ["(1, 2)", "[1, 2]", "(0.5, -1.0)"] {
            let e = Params::resolve(SPECS, &[("n", "2"), ("q_cb", two)]).unwrap_err();
            assert_eq!(
                e.message, "a Vec3 takes three numbers, (x, y, z) or [x, y, z]; got 2",
                "{two}"
            );
        }
        let e = Params::resolve(SPECS, &[("n", "2"), ("q_cb", "(1, \"a\", 2)")]).unwrap_err();
        assert!(
            e.message
                .starts_with("a Vec3 takes three numbers, (x, y, z) or [x, y, z]: "),
            "{e}"
        );
        // NaN and infinities are not "outside" a range
        for (p, v) in [
            ("beta", "NaN"),
            ("q_cb", "(0, NaN, 0)"),
            ("q_cb", "[inf, 0, 0]"),
        ] {
            let e = Params::resolve(SPECS, &[("n", "2"), (p, v)]).unwrap_err();
            assert!(e.message.contains("must be finite"), "{v}: {e}");
            assert!(!e.message.contains("outside"), "{v}: {e}");
        }
        let e = Params::resolve(SPECS, &[("n", "2"), ("beta", "\"x\"")]).unwrap_err();
        assert!(e.message.contains("expected a number"), "{e}");
        assert!(Params::resolve(SPECS, &[("n", "2"), ("b", "1")]).is_err());
        // integers are accepted where a float is expected
        assert_eq!(
            Params::resolve(SPECS, &[("n", "2"), ("beta", "1")])
                .unwrap()
                .f64("beta")
                .unwrap(),
            1.0
        );
    }

    #[test]
    fn offsets_follow_lines_and_columns() {
        let t = "ab\ncdé\nf";
        assert_eq!(offset_of(t, ron::error::Position { line: 2, col: 3 }), 5);
        assert_eq!(offset_of(t, ron::error::Position { line: 3, col: 1 }), 8);
    }
}
