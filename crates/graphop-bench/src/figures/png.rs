//! PNG copies of the SVG figures, rendered in-process by resvg so that the report reads in
//! any viewer.
//!
//! Text needs a font: the system's fonts are loaded once (fontconfig's directories) and
//! the SVG's `sans-serif` is the first of [`SANS_FAMILIES`] installed. Without any of them
//! rendering fails with an error saying what to install, rather than writing figures whose
//! labels silently vanish; on Debian `fonts-dejavu-core` provides DejaVu Sans.

use std::sync::{Arc, OnceLock};

use resvg::tiny_skia;
use resvg::usvg::{self, fontdb};

use crate::error::{Result, invalid};

/// Pixels per SVG unit of the PNGs (2: sharp on high-density screens).
pub const PNG_SCALE: f32 = 2.0;

/// Font families tried for `sans-serif`, in order.
pub const SANS_FAMILIES: [&str; 4] = ["DejaVu Sans", "Liberation Sans", "Noto Sans", "FreeSans"];

/// The system font database with `sans-serif` set, loaded on first use.
fn fonts() -> Result<Arc<fontdb::Database>> {
    static FONTS: OnceLock<std::result::Result<Arc<fontdb::Database>, String>> = OnceLock::new();
    FONTS
        .get_or_init(|| {
            let mut db = fontdb::Database::new();
            db.load_system_fonts();
            let family = SANS_FAMILIES.into_iter().find(|f| {
                db.faces()
                    .any(|face| face.families.iter().any(|(name, _)| name == f))
            });
            let Some(family) = family else {
                return Err(format!(
                    "no sans-serif font for the PNG figures: none of {} among the {} system \
                     font faces (on Debian: apt-get install fonts-dejavu-core)",
                    SANS_FAMILIES.join(", "),
                    db.len()
                ));
            };
            db.set_sans_serif_family(family);
            Ok(Arc::new(db))
        })
        .clone()
        .map_err(|e| invalid!("{e}"))
}

/// `svg` rendered at [`PNG_SCALE`] on its own white background, as PNG bytes.
pub(crate) fn render(svg: &str) -> Result<Vec<u8>> {
    let db = fonts()?;
    let resolver = usvg::FontdbResolver::new(move || db);
    let resolvers = usvg::Resolvers {
        font: &resolver,
        ..usvg::Resolvers::default()
    };
    let tree = usvg::Tree::from_str(svg, &usvg::Options::default(), &resolvers)?;
    let size = tree.size().to_int_size();
    let too_large = || {
        invalid!(
            "figure of {}×{} px is too large",
            size.width(),
            size.height()
        )
    };
    let scaled = size.scale_by(PNG_SCALE).ok_or_else(too_large)?;
    let mut pixmap =
        tiny_skia::Pixmap::new(scaled.width(), scaled.height()).ok_or_else(too_large)?;
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(
        &tree,
        tiny_skia::Transform::from_scale(PNG_SCALE, PNG_SCALE),
        &mut pixmap.as_mut(),
    );
    pixmap
        .encode_png()
        .map_err(|e| invalid!("encoding the PNG: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_text_with_a_system_font() {
        let svg = |text: &str| {
            format!(
                r#"<svg width="60" height="20" xmlns="http://www.w3.org/2000/svg"><text x="2" y="15" font-family="sans-serif" font-size="12">{text}</text></svg>"#
            )
        };
        let (blank, text) = (render(&svg("")).unwrap(), render(&svg("0.01")).unwrap());
        assert_eq!(&text[1..4], b"PNG");
        // 2× the SVG size: the IHDR's width and height.
        assert_eq!(text[16..24], [0, 0, 0, 120, 0, 0, 0, 40]);
        assert_ne!(blank, text, "the label was not drawn");
    }
}
