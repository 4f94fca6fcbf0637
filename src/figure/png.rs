//! A figure's SVG as a PNG (resvg), for slides and documents that take no
//! SVG. The text is set in the system's fonts: plotters writes
//! `font-family="sans-serif"`, mapped to the first of DejaVu Sans, Liberation
//! Sans, Arial or Helvetica installed (else any font there is); on a machine
//! with no fonts at all the PNG has the lines and no text, and says so.

use std::path::Path;

use resvg::{tiny_skia, usvg};

/// Pixels per SVG unit: 2 gives a sharp picture at the SVG's size.
const SCALE: f32 = 2.0;

/// Renders the SVG file `svg` to the PNG file `png`. Returns whether text
/// could be set (a font was found).
pub fn render(svg: &Path, png: &Path) -> anyhow::Result<bool> {
    let data =
        std::fs::read(svg).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", svg.display()))?;
    let mut fonts = usvg::fontdb::Database::new();
    fonts.load_system_fonts();
    let has_fonts = fonts.faces().next().is_some();
    let family = ["DejaVu Sans", "Liberation Sans", "Arial", "Helvetica"]
        .into_iter()
        .map(str::to_string)
        .find(|want| {
            fonts
                .faces()
                .any(|f| f.families.iter().any(|(name, _)| name == want))
        })
        .or_else(|| {
            fonts
                .faces()
                .next()
                .and_then(|f| f.families.first().map(|(n, _)| n.clone()))
        });
    if let Some(f) = family {
        fonts.set_sans_serif_family(f);
    }
    let resolver = usvg::FontdbResolver::new(move || fonts);
    let resolvers = usvg::Resolvers {
        font: &resolver,
        ..Default::default()
    };
    let opt = usvg::Options::default();
    let tree = usvg::Tree::from_data(&data, &opt, &resolvers)
        .map_err(|e| anyhow::anyhow!("cannot read back {}: {e}", svg.display()))?;
    let size = tree.size();
    let (w, h) = (
        (size.width() * SCALE).ceil() as u32,
        (size.height() * SCALE).ceil() as u32,
    );
    let mut pixmap = tiny_skia::Pixmap::new(w, h)
        .ok_or_else(|| anyhow::anyhow!("{}: a {w}×{h} picture is too large", svg.display()))?;
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(
        &tree,
        tiny_skia::Transform::from_scale(SCALE, SCALE),
        &mut pixmap.as_mut(),
    );
    pixmap
        .save_png(png)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", png.display()))?;
    Ok(has_fonts)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A red square on white, rendered at twice its size: the pixels are
    /// where the SVG puts them.
    #[test]
    fn the_png_holds_the_svgs_shapes_at_twice_its_size() {
        let dir = tempfile::tempdir().unwrap();
        let (svg, png) = (dir.path().join("a.svg"), dir.path().join("a.png"));
        std::fs::write(
            &svg,
            r##"<svg xmlns="http://www.w3.org/2000/svg" width="40" height="20"><rect x="20" y="0" width="20" height="20" fill="#ff0000"/></svg>"##,
        )
        .unwrap();
        render(&svg, &png).unwrap();
        let p = tiny_skia::Pixmap::load_png(&png).unwrap();
        assert_eq!((p.width(), p.height()), (80, 40));
        let at = |x: u32, y: u32| {
            let c = p.pixel(x, y).unwrap();
            (c.red(), c.green(), c.blue())
        };
        assert_eq!(at(10, 20), (255, 255, 255));
        assert_eq!(at(60, 20), (255, 0, 0));
    }
}
