//! What every study's figures share: the font, embedded so a PNG's text
//! renders on a machine without fonts installed.

use plotters::style::FontStyle;

/// Registers DejaVu Sans as `sans-serif` (once per process).
pub(crate) fn font_setup() {
    use std::sync::Once;
    static FONT: Once = Once::new();
    FONT.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
        let _ = plotters::style::register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold());
    });
}
