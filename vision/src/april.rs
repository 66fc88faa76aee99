//! A thin safe wrapper over the AprilTag 3 C library (Debian `libapriltag-dev` 3.3,
//! linked through `apriltag-sys` 0.3 with pkg-config; its pre-generated bindings are of
//! 3.2, whose structs have the same layout as 3.3's: `refine_edges`/`debug` became
//! `bool` in 3.3 at the same offsets, and we only write 0/1 to them).
//!
//! The detector runs single-threaded (`nthreads = 1`: the library's worker pool then
//! runs in the calling thread), so a block using it stays a deterministic computation
//! on its input frame. The library allocates internally (C heap) during detection;
//! the Rust side allocates nothing per frame.
//!
//! Corner order returned by the library: `p[0..4]` are the tag's corners
//! (−1, +1), (+1, +1), (+1, −1), (−1, −1) of its homography's tag coordinates, whose y
//! points *down* in the upright tag image: bottom-left, bottom-right, top-right,
//! top-left of the upright tag. [`AprilDetector::detect`] reorders them to the DART
//! order (top-left, top-right, bottom-right, bottom-left), test
//! `tests::corner_order_and_accuracy_apriltag` in `detector.rs`.
//!
//! Pixel convention: the library puts (0, 0) at the top-left *corner* of the top-left
//! pixel (pixel centres at +0.5; measured on rendered frames: a mean offset of
//! (0.49, 0.51) px); we subtract 0.5 so that (0, 0) is the centre of the top-left pixel,
//! the convention of `camera_model` and OpenCV.

use apriltag_sys as sys;
use std::ptr::NonNull;

/// The file name of the AprilTag library this process runs (its version:
/// `libapriltag.so.3.3.0`), from the dynamic linker.
pub fn library_file() -> String {
    let mut info: libc::Dl_info = unsafe { std::mem::zeroed() };
    let f = sys::apriltag_detector_create as *const libc::c_void;
    // SAFETY: dladdr only reads the loader's tables; info is a valid out-pointer.
    let ok = unsafe { libc::dladdr(f, &mut info) } != 0 && !info.dli_fname.is_null();
    if !ok {
        return "unknown".into();
    }
    // SAFETY: dli_fname is a NUL-terminated path owned by the loader.
    let path = unsafe { std::ffi::CStr::from_ptr(info.dli_fname) }.to_string_lossy();
    let real = std::fs::canonicalize(path.as_ref()).unwrap_or_else(|_| path.as_ref().into());
    real.file_name()
        .map_or_else(|| path.to_string(), |n| n.to_string_lossy().into_owned())
}

/// Families supported by name.
pub const FAMILIES: &[&str] = &["apriltag_36h11", "apriltag_25h9", "apriltag_16h5"];

/// A tag family of the library (codes and layout).
pub struct Family {
    ptr: NonNull<sys::apriltag_family_t>,
    destroy: unsafe extern "C" fn(*mut sys::apriltag_family_t),
}

// SAFETY: the family is immutable after creation; the library only reads it.
unsafe impl Send for Family {}

impl Family {
    /// `apriltag_36h11`, `apriltag_25h9` or `apriltag_16h5`.
    pub fn new(name: &str) -> Option<Self> {
        // SAFETY: the create functions return a fresh family or null.
        let (ptr, destroy): (*mut sys::apriltag_family_t, unsafe extern "C" fn(_)) = unsafe {
            match name {
                "apriltag_36h11" => (sys::tag36h11_create(), sys::tag36h11_destroy),
                "apriltag_25h9" => (sys::tag25h9_create(), sys::tag25h9_destroy),
                "apriltag_16h5" => (sys::tag16h5_create(), sys::tag16h5_destroy),
                _ => return None,
            }
        };
        NonNull::new(ptr).map(|ptr| Self { ptr, destroy })
    }

    /// Number of codes (valid ids are `0..ncodes`).
    pub fn ncodes(&self) -> u32 {
        // SAFETY: valid pointer for the lifetime of self.
        unsafe { self.ptr.as_ref().ncodes }
    }

    /// Width of the black square in cells (8 for 36h11).
    pub fn width_at_border(&self) -> u32 {
        // SAFETY: as above.
        unsafe { self.ptr.as_ref().width_at_border.max(0) as u32 }
    }

    /// The upright tag image of `id` (`total_width`² cells, row-major, 0 black,
    /// 255 white, including the one-cell white border), from `apriltag_to_image`.
    pub fn bitmap(&self, id: u32) -> Option<(usize, Vec<u8>)> {
        if id >= self.ncodes() {
            return None;
        }
        // SAFETY: id < ncodes; the image is freed below.
        unsafe {
            let img = sys::apriltag_to_image(self.ptr.as_ptr(), id as i32);
            let img = NonNull::new(img)?;
            let im = img.as_ref();
            let (w, h, stride) = (im.width as usize, im.height as usize, im.stride as usize);
            let mut out = Vec::with_capacity(w * h);
            for r in 0..h {
                let row = std::slice::from_raw_parts(im.buf.add(r * stride), w);
                out.extend_from_slice(row);
            }
            sys::image_u8_destroy(img.as_ptr());
            (w == h).then_some((w, out))
        }
    }
}

impl Drop for Family {
    fn drop(&mut self) {
        // SAFETY: created by the matching create function; the detector holding it is
        // dropped first (field order of AprilDetector).
        unsafe { (self.destroy)(self.ptr.as_ptr()) }
    }
}

/// Detector settings (the library's names).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AprilParams {
    pub quad_decimate: f32,
    pub quad_sigma: f32,
    pub refine_edges: bool,
    pub decode_sharpening: f64,
    /// Largest number of corrected bits accepted.
    pub max_hamming: u32,
    /// `qtp.min_white_black_diff`: tiles whose grey range is below this are not
    /// segmented (flat, noisy background costs nothing then).
    pub min_white_black_diff: u8,
}

/// Largest side of an image the AprilTag library segments (its `threshold` asserts
/// `w < 32768` and `h < 32768` on the decimated image, and aborts the process).
pub const MAX_SIDE: usize = 32767;

/// Smallest side of the decimated image: the library reads out of bounds (a segfault
/// here) on images of fewer than 3 rows; 8 px hold no tag anyway (a tag36h11 is 10
/// cells wide).
pub const MIN_SIDE: usize = 8;

/// Most pixels of an image given to the detector (64 Mpx: the library's buffers take
/// about 20 bytes per pixel).
pub const MAX_PIXELS: usize = 1 << 26;

/// Largest `quad_decimate`.
pub const MAX_DECIMATE: f32 = 16.0;

impl AprilParams {
    /// Checks the settings before they reach the C library: `quad_decimate` is 1, 1.5
    /// or a whole number up to [`MAX_DECIMATE`] (the library decimates by the integer
    /// part, except 1.5, but scales the corners back by the value itself, so 2.5
    /// would give corners 25 % off; 0 and NaN silently mean 1, 1e308 segfaults);
    /// `quad_sigma` within [0, 5] px; `decode_sharpening` within [0, 10].
    pub fn validate(&self) -> Result<(), BadSetting> {
        let bad = |field, message: String| Err(BadSetting { field, message });
        let d = self.quad_decimate;
        let whole = d.fract() == 0.0 && (1.0..=MAX_DECIMATE).contains(&d);
        if !(whole || d == 1.5) {
            return bad(
                "quad_decimate",
                format!("{d}: must be 1, 1.5 or a whole number from 2 to {MAX_DECIMATE}"),
            );
        }
        if !(0.0..=5.0).contains(&self.quad_sigma) {
            return bad(
                "quad_sigma",
                format!("{}: must be within 0..5 px", self.quad_sigma),
            );
        }
        if !(0.0..=10.0).contains(&self.decode_sharpening) {
            return bad(
                "decode_sharpening",
                format!("{}: must be within 0..10", self.decode_sharpening),
            );
        }
        Ok(())
    }

    /// Size of the image the library segments after decimation (its
    /// `image_u8_decimate`: 2/3 of each side for 1.5, else `1 + (n - 1) / factor`).
    pub fn decimated(&self, width: usize, height: usize) -> (usize, usize) {
        let d = self.quad_decimate;
        if d <= 1.0 {
            (width, height)
        } else if d == 1.5 {
            (width / 3 * 2, height / 3 * 2)
        } else {
            let f = d as usize;
            (
                1 + width.saturating_sub(1) / f,
                1 + height.saturating_sub(1) / f,
            )
        }
    }

    /// Checks an image size against the library's limits ([`MIN_SIDE`] after
    /// decimation, [`MAX_SIDE`], [`MAX_PIXELS`]).
    pub fn check_size(&self, width: usize, height: usize) -> Result<(), String> {
        if width > MAX_SIDE || height > MAX_SIDE || width.saturating_mul(height) > MAX_PIXELS {
            return Err(format!(
                "image of {width}x{height} px: the AprilTag detector takes at most \
                 {MAX_SIDE} px per side and {} Mpx",
                MAX_PIXELS >> 20
            ));
        }
        let (w, h) = self.decimated(width, height);
        if w < MIN_SIDE || h < MIN_SIDE {
            let after = if (w, h) == (width, height) {
                String::new()
            } else {
                format!(" is {w}x{h} px after decimate {}", self.quad_decimate)
            };
            return Err(format!(
                "image of {width}x{height} px{after}: the AprilTag detector needs at least \
                 {MIN_SIDE}x{MIN_SIDE} px"
            ));
        }
        Ok(())
    }
}

/// A setting of [`AprilParams`] the library cannot take: the field (the library's
/// name) and why, starting with the value.
#[derive(Clone, Debug, PartialEq)]
pub struct BadSetting {
    pub field: &'static str,
    pub message: String,
}

impl std::fmt::Display for BadSetting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {}", self.field, self.message)
    }
}

/// The `marker_detector` block's defaults (docs/vision.md, "AprilTag speed").
impl Default for AprilParams {
    fn default() -> Self {
        Self {
            quad_decimate: 2.0,
            quad_sigma: 0.0,
            refine_edges: true,
            decode_sharpening: 0.25,
            max_hamming: 1,
            min_white_black_diff: 20,
        }
    }
}

/// One raw detection (DART corner order).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RawTag {
    pub id: u32,
    pub hamming: u32,
    pub decision_margin: f32,
    pub corners: [[f64; 2]; 4],
}

/// The AprilTag 3 detector with its image buffer.
///
/// The family's decoding table (`apriltag_detector_add_family_bits`: about 65 000
/// entries at `max_hamming` 1, 2.3 M at 2, 76 M at 3) and the image buffer are made at
/// the first image, not in [`AprilDetector::new`]: a detector is built to validate its
/// settings too (`graph check` builds every block), and the table is the costly part.
/// The detector is the same either way.
pub struct AprilDetector {
    det: NonNull<sys::apriltag_detector_t>,
    /// Whether the family has been added to `det` (at the first image).
    family_added: bool,
    buf: Vec<u8>,
    width: usize,
    height: usize,
    max_hamming: u32,
    // dropped after the detector
    family: Family,
}

// SAFETY: the detector is used from one thread at a time (&mut self); nthreads = 1.
unsafe impl Send for AprilDetector {}

impl AprilDetector {
    /// A detector for `width x height` images; the settings and the size are checked
    /// first ([`AprilParams::validate`], [`AprilParams::check_size`]), so that nothing
    /// the C library cannot take reaches it.
    pub fn new(family: &str, p: &AprilParams, width: usize, height: usize) -> Result<Self, String> {
        p.validate().map_err(|e| e.to_string())?;
        p.check_size(width, height)?;
        let fam = Family::new(family).ok_or_else(|| format!("unknown family {family}"))?;
        // SAFETY: create returns a fresh detector or null; the family outlives it.
        let det = unsafe { NonNull::new(sys::apriltag_detector_create()) }
            .ok_or("apriltag_detector_create failed")?;
        unsafe {
            let d = &mut *det.as_ptr();
            d.nthreads = 1;
            d.quad_decimate = p.quad_decimate;
            d.quad_sigma = p.quad_sigma;
            d.refine_edges = i32::from(p.refine_edges);
            d.decode_sharpening = p.decode_sharpening;
            d.debug = 0;
            d.qtp.min_white_black_diff = i32::from(p.min_white_black_diff);
        }
        Ok(Self {
            det,
            family_added: false,
            buf: Vec::new(),
            width,
            height,
            max_hamming: p.max_hamming,
            family: fam,
        })
    }

    /// Detects tags in a `width x height` row-major grey image; calls `f` for each
    /// (DART corner order), in the library's order. Returns the number found, or None
    /// when the image has the wrong size.
    pub fn detect(&mut self, pixels: &[u8], mut f: impl FnMut(&RawTag)) -> Option<usize> {
        let n = self.width * self.height;
        let src = pixels.get(..n)?;
        if !self.family_added {
            // SAFETY: both pointers valid; the family outlives the detector (field order)
            unsafe {
                sys::apriltag_detector_add_family_bits(
                    self.det.as_ptr(),
                    self.family.ptr.as_ptr(),
                    self.max_hamming.min(3) as i32,
                );
            }
            self.family_added = true;
            self.buf = vec![0; n];
        }
        self.buf.copy_from_slice(src);
        let mut im = sys::image_u8_t {
            width: self.width as i32,
            height: self.height as i32,
            stride: self.width as i32,
            buf: self.buf.as_mut_ptr(),
        };
        let mut count = 0;
        // SAFETY: `im` points into our buffer for the duration of the call; the returned
        // array of detections is destroyed below.
        unsafe {
            let za = sys::apriltag_detector_detect(self.det.as_ptr(), &mut im);
            if za.is_null() {
                return Some(0);
            }
            let z = &*za;
            let len = z.size.max(0) as usize;
            let data = z.data as *const *mut sys::apriltag_detection_t;
            for i in 0..len {
                let d = &**data.add(i);
                if d.hamming < 0 || d.hamming as u32 > self.max_hamming || d.id < 0 {
                    continue;
                }
                // library p: bottom-left, bottom-right, top-right, top-left → DART order
                let t = RawTag {
                    id: d.id as u32,
                    hamming: d.hamming as u32,
                    decision_margin: d.decision_margin,
                    corners: [d.p[3], d.p[2], d.p[1], d.p[0]].map(|c| [c[0] - 0.5, c[1] - 0.5]),
                };
                f(&t);
                count += 1;
            }
            sys::apriltag_detections_destroy(za);
        }
        Some(count)
    }
}

impl Drop for AprilDetector {
    fn drop(&mut self) {
        // SAFETY: created by apriltag_detector_create; families are not freed by it.
        unsafe { sys::apriltag_detector_destroy(self.det.as_ptr()) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_decimate(d: f32) -> AprilParams {
        AprilParams {
            quad_decimate: d,
            ..AprilParams::default()
        }
    }

    #[test]
    fn settings_the_library_misreads_are_refused() {
        for d in [1.0, 1.5, 2.0, 3.0, 16.0] {
            assert_eq!(with_decimate(d).validate(), Ok(()), "{d}");
        }
        for d in [0.0, -1.0, 0.5, 2.5, 17.0, 1e30, f32::NAN, f32::INFINITY] {
            let e = with_decimate(d).validate().unwrap_err();
            assert_eq!(e.field, "quad_decimate");
            assert!(e.message.starts_with(&format!("{d}: ")), "{e}");
        }
        let p = AprilParams {
            quad_sigma: f32::NAN,
            ..AprilParams::default()
        };
        assert_eq!(
            p.validate().unwrap_err().to_string(),
            "quad_sigma NaN: must be within 0..5 px"
        );
    }

    #[test]
    fn decimated_sizes_follow_image_u8_decimate() {
        // image_u8_decimate: 1 + (n - 1) / factor; 1.5: n / 3 * 2
        assert_eq!(with_decimate(2.0).decimated(660, 659), (330, 330));
        assert_eq!(with_decimate(3.0).decimated(10, 9), (4, 3));
        assert_eq!(with_decimate(1.5).decimated(660, 10), (440, 6));
        assert_eq!(with_decimate(1.0).decimated(7, 7), (7, 7));
    }

    #[test]
    fn image_sizes_outside_the_librarys_limits_are_errors() {
        let p = with_decimate(1.0);
        assert_eq!(p.check_size(8, 8), Ok(()));
        assert_eq!(p.check_size(MAX_SIDE, 8), Ok(()));
        assert_eq!(
            p.check_size(2, 2).unwrap_err(),
            "image of 2x2 px: the AprilTag detector needs at least 8x8 px"
        );
        assert!(
            p.check_size(40000, 100)
                .unwrap_err()
                .contains("at most 32767 px per side")
        );
        assert!(p.check_size(10000, 10000).unwrap_err().contains("64 Mpx"));
        assert_eq!(
            with_decimate(16.0).check_size(100, 100).unwrap_err(),
            "image of 100x100 px is 7x7 px after decimate 16: the AprilTag detector needs at \
             least 8x8 px"
        );
        // the detector refuses them before the C library sees them
        assert!(AprilDetector::new("apriltag_36h11", &p, 1, 1).is_err());
        assert!(AprilDetector::new("apriltag_36h11", &with_decimate(f32::NAN), 100, 100).is_err());
        assert!(AprilDetector::new("apriltag_36h11", &p, 100, 100).is_ok());
    }
}
