//! The C math functions of the process, from the `libm` crate (docs/determinism.md).
//!
//! The detector's C libraries (Debian's libapriltag 3.3, OpenCV 4.6) call `sin`,
//! `acos`, `exp`, `sincos`, `atan2f`, `sincosf`, ... through the dynamic linker, and
//! glibc's libm picks an FMA or AVX2 variant of each at run time by the CPU: the last
//! bit of a result changes between machines (measured here: 0.02-0.07 % of random
//! arguments of `sin`, `acos`, `exp`, `atan2`, `pow` give another double with
//! `GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA`).
//!
//! This module defines those functions with the C ABI, computed by the pure-Rust `libm`
//! crate. An executable that links it defines them itself, so the static linker binds
//! the executable's own references to them and, because the shared libraries on its link
//! line (libapriltag, libopencv_*) import them, exports them in its dynamic symbol table
//! (`nm -D target/release/dart | grep -w sin` shows `T sin`). The dynamic linker
//! searches the executable first, so the C libraries' calls (versioned references such
//! as `exp@GLIBC_2.29` included: an unversioned definition satisfies them) resolve here:
//! the same bits on every CPU, whatever glibc would have chosen.
//!
//! A binary gets this only if it links the module's object: [`linked`] references every
//! function, and the detector's constructors (`TagDetector::new`, `PoseSolver::new`) and
//! [`c_libm`] call it, so every binary that can run the detector (the `dart` executable,
//! this crate's test binaries, the simulator's rendered-detector tests) has it. [`not_interposed`] checks at run time that the dynamic linker's
//! global lookup finds these definitions, for the log's platform record.
//!
//! `sqrt` and `sqrtf` are left to glibc: IEEE 754 requires them correctly rounded, and
//! every variant is.

use std::hint::black_box;

macro_rules! c_math {
    ($(fn $name:ident($($a:ident),+) -> $t:ty = $f:path;)*) => {
        $(
            #[doc = concat!("C `", stringify!($name), "`, computed by `", stringify!($f), "`.")]
            #[unsafe(no_mangle)]
            pub extern "C" fn $name($($a: $t),+) -> $t {
                $f($($a),+)
            }
        )*
        /// Every function defined here but `sincos`/`sincosf`: (C name, address).
        fn table() -> Vec<(&'static str, usize)> {
            vec![$((stringify!($name), $name as extern "C" fn($($a: $t),+) -> $t as usize)),*]
        }
    };
}

c_math! {
    fn sin(x) -> f64 = libm::sin;
    fn cos(x) -> f64 = libm::cos;
    fn tan(x) -> f64 = libm::tan;
    fn asin(x) -> f64 = libm::asin;
    fn acos(x) -> f64 = libm::acos;
    fn atan(x) -> f64 = libm::atan;
    fn atan2(y, x) -> f64 = libm::atan2;
    fn sinh(x) -> f64 = libm::sinh;
    fn cosh(x) -> f64 = libm::cosh;
    fn tanh(x) -> f64 = libm::tanh;
    fn asinh(x) -> f64 = libm::asinh;
    fn acosh(x) -> f64 = libm::acosh;
    fn atanh(x) -> f64 = libm::atanh;
    fn exp(x) -> f64 = libm::exp;
    fn exp2(x) -> f64 = libm::exp2;
    fn expm1(x) -> f64 = libm::expm1;
    fn log(x) -> f64 = libm::log;
    fn log2(x) -> f64 = libm::log2;
    fn log10(x) -> f64 = libm::log10;
    fn log1p(x) -> f64 = libm::log1p;
    fn pow(x, y) -> f64 = libm::pow;
    fn cbrt(x) -> f64 = libm::cbrt;
    fn hypot(x, y) -> f64 = libm::hypot;
    fn sinf(x) -> f32 = libm::sinf;
    fn cosf(x) -> f32 = libm::cosf;
    fn tanf(x) -> f32 = libm::tanf;
    fn asinf(x) -> f32 = libm::asinf;
    fn acosf(x) -> f32 = libm::acosf;
    fn atanf(x) -> f32 = libm::atanf;
    fn atan2f(y, x) -> f32 = libm::atan2f;
    fn sinhf(x) -> f32 = libm::sinhf;
    fn coshf(x) -> f32 = libm::coshf;
    fn tanhf(x) -> f32 = libm::tanhf;
    fn expf(x) -> f32 = libm::expf;
    fn exp2f(x) -> f32 = libm::exp2f;
    fn expm1f(x) -> f32 = libm::expm1f;
    fn logf(x) -> f32 = libm::logf;
    fn log2f(x) -> f32 = libm::log2f;
    fn log10f(x) -> f32 = libm::log10f;
    fn log1pf(x) -> f32 = libm::log1pf;
    fn powf(x, y) -> f32 = libm::powf;
    fn cbrtf(x) -> f32 = libm::cbrtf;
    fn hypotf(x, y) -> f32 = libm::hypotf;
}

/// C `sincos` (GNU): GCC merges `sin(x)` and `cos(x)` of one argument into it.
///
/// # Safety
/// `s` and `c` are null or valid for writes, as the C contract requires.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sincos(x: f64, s: *mut f64, c: *mut f64) {
    let (sv, cv) = libm::sincos(x);
    // SAFETY: the caller's pointers, checked for null.
    unsafe {
        if let Some(s) = s.as_mut() {
            *s = sv;
        }
        if let Some(c) = c.as_mut() {
            *c = cv;
        }
    }
}

/// C `sincosf` (GNU).
///
/// # Safety
/// As [`sincos`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn sincosf(x: f32, s: *mut f32, c: *mut f32) {
    let (sv, cv) = libm::sincosf(x);
    // SAFETY: as in sincos.
    unsafe {
        if let Some(s) = s.as_mut() {
            *s = sv;
        }
        if let Some(c) = c.as_mut() {
            *c = cv;
        }
    }
}

/// The math functions Debian's libapriltag 3.3 and the OpenCV 4.6 modules this crate
/// links import (`nm -D --undefined-only`, less `sqrt`/`sqrtf`/`fmin`/`fmax`/`fmod`,
/// which are exact): the ones that must resolve here.
pub const C_LIBRARY_IMPORTS: &[&str] = &[
    "acos", "acosf", "asin", "atan", "atan2", "atan2f", "atanf", "cbrt", "cos", "cosf", "exp",
    "expf", "log", "log10", "log2f", "logf", "pow", "powf", "sin", "sincos", "sincosf", "sinf",
    "sinh", "tan",
];

/// References every function of this module, so that a binary calling it links them
/// all (and exports those its shared libraries import). Returns their number.
pub fn linked() -> usize {
    let extra = [sincos as *const () as usize, sincosf as *const () as usize];
    black_box(table()).len() + black_box(extra).len()
}

/// The address of this module's definition of C function `name`, if it has one.
fn ours(name: &str) -> Option<usize> {
    match name {
        "sincos" => Some(sincos as *const () as usize),
        "sincosf" => Some(sincosf as *const () as usize),
        _ => table()
            .into_iter()
            .find(|(n, _)| *n == name)
            .map(|(_, a)| a),
    }
}

/// The functions of [`C_LIBRARY_IMPORTS`] that the dynamic linker's global lookup (the
/// one that binds the C libraries' calls) does *not* resolve to this module: empty when
/// the interposition is in effect.
pub fn not_interposed() -> Vec<&'static str> {
    linked();
    C_LIBRARY_IMPORTS
        .iter()
        .copied()
        .filter(|name| {
            let Ok(c) = std::ffi::CString::new(*name) else {
                return true;
            };
            // SAFETY: dlsym with RTLD_DEFAULT and a NUL-terminated name only looks up.
            let found = unsafe { libc::dlsym(libc::RTLD_DEFAULT, c.as_ptr()) } as usize;
            Some(found) != ours(name)
        })
        .collect()
}

/// How the C libraries reach their math functions, for the log's platform record:
/// `libm crate (interposed)` or `platform libm` with what was not interposed.
pub fn c_libm() -> String {
    let missing = not_interposed();
    if missing.is_empty() {
        "libm crate (interposed)".into()
    } else {
        let tunables = std::env::var("GLIBC_TUNABLES").unwrap_or_default();
        format!(
            "platform libm for {} (GLIBC_TUNABLES={tunables})",
            missing.join(" ")
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_test_binary_interposes_every_function_the_c_libraries_import() {
        assert_eq!(not_interposed(), Vec::<&str>::new());
        assert_eq!(c_libm(), "libm crate (interposed)");
    }

    #[test]
    fn the_c_abi_functions_compute_what_libm_computes() {
        for k in -40..40 {
            let x = f64::from(k) * 0.37 + 0.01;
            assert_eq!(sin(x).to_bits(), libm::sin(x).to_bits());
            assert_eq!(atan2(x, 0.7).to_bits(), libm::atan2(x, 0.7).to_bits());
            assert_eq!(exp(x).to_bits(), libm::exp(x).to_bits());
            let (mut s, mut c) = (0.0, 0.0);
            // SAFETY: valid pointers.
            unsafe { sincos(x, &mut s, &mut c) };
            assert_eq!((s, c), libm::sincos(x));
            let xf = x as f32;
            assert_eq!(sinf(xf).to_bits(), libm::sinf(xf).to_bits());
            let (mut sf, mut cf) = (0.0f32, 0.0f32);
            // SAFETY: valid pointers; null ones are skipped.
            unsafe {
                sincosf(xf, &mut sf, &mut cf);
                sincosf(xf, std::ptr::null_mut(), std::ptr::null_mut());
            }
            assert_eq!((sf, cf), libm::sincosf(xf));
        }
    }
}
