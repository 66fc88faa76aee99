//! The font of the plots of `dart sim --report` and `dart log plot`: the embedded DejaVu
//! Sans, so that no system fonts are needed. A module of its own so that the two
//! commands share it without importing each other.

use plotters::style::FontStyle;

/// Registers the embedded DejaVu font as `sans-serif`, once.
pub fn register() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}
