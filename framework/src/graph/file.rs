//! One graph file as written, before includes are merged. Every value is kept as
//! the RON text it was written with (a `RawValue` borrowed from the file), so that
//! each error can point at its exact line and column ([`FileCtx`]).
//!
//! ```ron
//! (
//!     include: ["base.ron"],
//!     process: "nav",
//!     recorder: "log",
//!     blocks: {
//!         "imu":    (kind: "sim_imu", rate: 200),
//!         "fusion": (kind: "madgwick", rate: 200, params: (beta: 0.05)),
//!     },
//!     drivers: {
//!         "link": (kind: "serial_link", rate: 200, params: (path: "/dev/ttyACM0")),
//!     },
//!     wires: ["imu.sample -> fusion.imu"],
//!     remove: ["logger"],
//!     values: {"beta": 0.05},
//! )
//! ```

use super::source::LineIndex;
use super::{GraphError, Loc};
use ron::value::RawValue;
use serde::Deserialize;
use serde::de::{Deserializer, MapAccess, Visitor};
use std::sync::Arc;

#[derive(Deserialize)]
#[serde(deny_unknown_fields, rename = "Graph")]
pub struct RawFile<'a> {
    #[serde(default, borrow)]
    pub include: Vec<&'a RawValue>,
    #[serde(default, borrow)]
    pub blocks: Entries<'a, &'a RawValue, RawBlock<'a>, true>,
    /// Driver nodes (`crate::driver`): the same entries as blocks, without `deadline`
    /// and `wcet`.
    #[serde(default, borrow)]
    pub drivers: Entries<'a, &'a RawValue, RawBlock<'a>, true>,
    #[serde(default, borrow)]
    pub wires: Vec<&'a RawValue>,
    #[serde(default, borrow)]
    pub remove: Vec<&'a RawValue>,
    /// A base file meant to be included: unconnected required inputs are allowed.
    #[serde(default)]
    pub partial: bool,
    /// Default process of the blocks this file declares.
    #[serde(default, borrow)]
    pub process: Option<&'a RawValue>,
    /// The process that records a multi-process run (`dart launch --record`): one
    /// without blocks of its own.
    #[serde(default, borrow)]
    pub recorder: Option<&'a RawValue>,
    /// Named values, which a parameter refers to by writing `"$name"` as its value.
    #[serde(default, borrow)]
    pub values: Entries<'a, &'a RawValue, &'a RawValue, true>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, rename = "Block")]
pub struct RawBlock<'a> {
    #[serde(default, borrow)]
    pub kind: Option<&'a RawValue>,
    #[serde(default, borrow)]
    pub rate: Option<&'a RawValue>,
    #[serde(default, borrow)]
    pub deadline: Option<&'a RawValue>,
    #[serde(default, borrow)]
    pub process: Option<&'a RawValue>,
    /// Worst-case execution time of one step, seconds (for `dart graph check --rta`).
    #[serde(default, borrow)]
    pub wcet: Option<&'a RawValue>,
    #[serde(default, borrow)]
    pub params: Option<Entries<'a, &'a str, &'a RawValue, false>>,
}

/// The entries of a RON map `{k: v}` (`MAP`) or struct `(k: v)`, in file order,
/// duplicates kept (so that they can be reported).
pub struct Entries<'a, K, V, const MAP: bool>(pub Vec<(K, V)>, std::marker::PhantomData<&'a ()>);

impl<K, V, const MAP: bool> Default for Entries<'_, K, V, MAP> {
    fn default() -> Self {
        Self(Vec::new(), std::marker::PhantomData)
    }
}

impl<'de: 'a, 'a, K: Deserialize<'de>, V: Deserialize<'de>, const MAP: bool> Deserialize<'de>
    for Entries<'a, K, V, MAP>
{
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V2<'a, K, V, const M: bool>(std::marker::PhantomData<(&'a (), K, V)>);
        impl<'de, 'a, K: Deserialize<'de>, V: Deserialize<'de>, const M: bool> Visitor<'de>
            for V2<'a, K, V, M>
        {
            type Value = Entries<'a, K, V, M>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                if M {
                    f.write_str("a map `{ \"name\": (...), ... }`")
                } else {
                    f.write_str("a struct `( name: value, ... )`")
                }
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<Self::Value, A::Error> {
                let mut v = Vec::new();
                while let Some(k) = m.next_key::<K>()? {
                    v.push((k, m.next_value::<V>()?));
                }
                Ok(Entries(v, std::marker::PhantomData))
            }
        }
        if MAP {
            d.deserialize_map(V2::<K, V, MAP>(std::marker::PhantomData))
        } else {
            // `deserialize_struct` with no declared fields yields the `(name: value)` pairs
            d.deserialize_struct("params", &[], V2::<K, V, MAP>(std::marker::PhantomData))
        }
    }
}

/// A value as written, with where it was written.
#[derive(Clone, Debug)]
pub(super) struct Item {
    pub text: String,
    pub loc: Loc,
}

/// One file's text, for locating the values borrowed from it.
pub(super) struct FileCtx<'t> {
    pub name: Arc<str>,
    pub text: &'t str,
    lines: LineIndex<'t>,
}

impl<'t> FileCtx<'t> {
    pub fn new(name: Arc<str>, text: &'t str) -> Self {
        Self {
            name,
            text,
            lines: LineIndex::new(text),
        }
    }

    /// The location of `s`, a slice of this file's text.
    pub fn loc_of(&self, s: &str) -> Loc {
        let off = (s.as_ptr() as usize).saturating_sub(self.text.as_ptr() as usize);
        self.loc_at(off)
    }
    pub fn loc_at(&self, off: usize) -> Loc {
        let (line, col) = self.lines.line_col(off);
        Loc {
            file: self.name.clone(),
            line,
            col,
        }
    }
    pub fn item(&self, raw: &RawValue) -> Item {
        Item {
            text: raw.get_ron().to_string(),
            loc: self.loc_of(raw.get_ron()),
        }
    }
    /// A string value: its contents, located at its first character inside the quotes.
    pub fn string(&self, raw: &RawValue, what: &str) -> Result<Item, GraphError> {
        let loc = self.loc_of(raw.get_ron());
        let text = raw
            .into_rust::<String>()
            .map_err(|_| GraphError::at(&loc, format!("{what} must be a string")))?;
        Ok(Item {
            text,
            loc: self.loc_of(&raw.get_ron()[1.min(raw.get_ron().len())..]),
        })
    }
}
