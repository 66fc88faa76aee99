//! The machine a run happens on, as far as the bits of its outputs can depend on it
//! (docs/determinism.md): recorded in every log (`dart.platform` metadata record) and
//! compared by replay.
//!
//! Blocks written in Rust compute every transcendental function through the `libm`
//! crate and never contract `a * b + c`, so they give the same bits on every machine.
//! A block whose spec says `portable: false` (third-party C code: the AprilTag library
//! and OpenCV behind `marker_detector`, built by Debian per architecture, where GCC
//! contracts `a * b + c` into FMA instructions on aarch64 and OpenCV picks SIMD code by
//! the CPU) reproduces its outputs only on the same architecture, CPU features and
//! library builds; replay compares it only there.

use std::collections::BTreeMap;

/// Architecture, OS, CPU features and the libraries of non-portable blocks.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Platform {
    /// `std::env::consts::ARCH`: x86_64, aarch64, ...
    pub arch: String,
    /// `std::env::consts::OS`.
    pub os: String,
    /// The CPU features detected at run time (cpuid / HWCAP), in a fixed order.
    pub cpu_features: Vec<String>,
    /// Name → version or mode of what non-portable blocks run on (set by the binary,
    /// e.g. `opencv` → `4.6.0`, `c_libm` → `libm crate (interposed)`).
    pub libraries: BTreeMap<String, String>,
}

impl Platform {
    /// This machine: architecture, OS and CPU features (no libraries: see [`with`]).
    ///
    /// [`with`]: Platform::with
    pub fn current() -> Self {
        Self {
            arch: std::env::consts::ARCH.to_string(),
            os: std::env::consts::OS.to_string(),
            cpu_features: cpu_features(),
            libraries: BTreeMap::new(),
        }
    }

    /// Adds (or replaces) a library entry.
    pub fn with(mut self, name: &str, value: impl Into<String>) -> Self {
        self.libraries.insert(name.to_string(), value.into());
        self
    }

    /// The metadata record's map: `arch`, `os`, `cpu_features` (space-separated),
    /// `lib.NAME` per library.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::from([
            ("arch".to_string(), self.arch.clone()),
            ("os".to_string(), self.os.clone()),
            ("cpu_features".to_string(), self.cpu_features.join(" ")),
        ]);
        for (k, v) in &self.libraries {
            m.insert(format!("lib.{k}"), v.clone());
        }
        m
    }

    /// Reads a `dart.platform` record.
    pub fn from_metadata(m: &BTreeMap<String, String>) -> Result<Self, String> {
        let get = |k: &str| {
            m.get(k)
                .cloned()
                .ok_or(format!("platform metadata `{k}` missing"))
        };
        Ok(Self {
            arch: get("arch")?,
            os: get("os")?,
            cpu_features: get("cpu_features")?
                .split_whitespace()
                .map(str::to_string)
                .collect(),
            libraries: m
                .iter()
                .filter_map(|(k, v)| Some((k.strip_prefix("lib.")?.to_string(), v.clone())))
                .collect(),
        })
    }

    /// What differs between the recording platform `self` and `here`, one phrase each
    /// (empty when they are the same).
    pub fn differences(&self, here: &Platform) -> Vec<String> {
        let mut d = Vec::new();
        if self.arch != here.arch {
            d.push(format!("architecture {} (here {})", self.arch, here.arch));
        }
        if self.os != here.os {
            d.push(format!("OS {} (here {})", self.os, here.os));
        }
        let missing: Vec<&str> = self
            .cpu_features
            .iter()
            .filter(|f| !here.cpu_features.contains(f))
            .map(String::as_str)
            .collect();
        let extra: Vec<&str> = here
            .cpu_features
            .iter()
            .filter(|f| !self.cpu_features.contains(f))
            .map(String::as_str)
            .collect();
        if !missing.is_empty() || !extra.is_empty() {
            let mut s = "CPU features".to_string();
            if !missing.is_empty() {
                s += &format!(" recorded with {}", missing.join(" "));
            }
            if !extra.is_empty() {
                s += &format!(" {} here", extra.join(" "));
            }
            d.push(s);
        }
        let names: std::collections::BTreeSet<&String> =
            self.libraries.keys().chain(here.libraries.keys()).collect();
        for n in names {
            let (a, b) = (self.libraries.get(n), here.libraries.get(n));
            if a != b {
                let show = |v: Option<&String>| v.map_or("none".to_string(), |v| v.clone());
                d.push(format!("{n} {} (here {})", show(a), show(b)));
            }
        }
        d
    }
}

impl std::fmt::Display for Platform {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {} [{}]",
            self.arch,
            self.os,
            self.cpu_features.join(" ")
        )?;
        for (k, v) in &self.libraries {
            write!(f, ", {k} {v}")?;
        }
        Ok(())
    }
}

/// The CPU features that select code paths in the platform's libraries (glibc's libm
/// variants, OpenCV's dispatch) or could in a compiler's output.
#[cfg(target_arch = "x86_64")]
fn cpu_features() -> Vec<String> {
    let mut v = Vec::new();
    macro_rules! detect {
        ($($f:tt),*) => {
            $(if std::arch::is_x86_feature_detected!($f) {
                v.push($f.to_string());
            })*
        };
    }
    detect!(
        "sse3", "ssse3", "sse4.1", "sse4.2", "popcnt", "avx", "avx2", "fma", "f16c", "bmi1",
        "bmi2", "avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"
    );
    v
}

/// As on x86_64.
#[cfg(target_arch = "aarch64")]
fn cpu_features() -> Vec<String> {
    let mut v = Vec::new();
    macro_rules! detect {
        ($($f:tt),*) => {
            $(if std::arch::is_aarch64_feature_detected!($f) {
                v.push($f.to_string());
            })*
        };
    }
    detect!(
        "neon", "fp16", "fcma", "rdm", "dotprod", "i8mm", "bf16", "sve", "sve2"
    );
    v
}

/// No run-time detection on other architectures.
#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
fn cpu_features() -> Vec<String> {
    Vec::new()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_round_trips_and_differences_name_each_change() {
        let here = Platform::current().with("opencv", "4.6.0");
        let back = Platform::from_metadata(&here.to_metadata()).unwrap();
        assert_eq!(back, here);
        assert!(here.differences(&back).is_empty());
        let mut drone = here.clone().with("opencv", "4.5.1");
        drone.arch = "aarch64".into();
        drone.cpu_features = vec!["neon".into(), "fp16".into()];
        let d = drone.differences(&here);
        assert_eq!(d.len(), 3, "{d:?}");
        assert_eq!(d[0], format!("architecture aarch64 (here {})", here.arch));
        assert!(
            d[1].starts_with("CPU features recorded with neon fp16"),
            "{}",
            d[1]
        );
        assert_eq!(d[2], "opencv 4.5.1 (here 4.6.0)");
    }
}
