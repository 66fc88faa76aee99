//! Debian's libapriltag 3.3 keeps the image helpers (`image_u8_destroy`, used to free
//! the tag bitmaps of `apriltag_to_image`) in libapriltag-utils.
fn main() {
    println!("cargo:rustc-link-lib=apriltag-utils");
}
