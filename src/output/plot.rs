//! PNG line plots (plotters, bitmap backend, encoded with the `image` crate).
//!
//! Text is drawn with `ab_glyph` and a TrueType font read at run time from the system (a list of
//! common paths, or the file named by `SEMSEQ_FONT`); none is bundled. Without a font the plot
//! is drawn without any text (no title, tick labels or legend) and [`write_png`] says so.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;

use crate::error::{Error, Result};

/// Where a sans-serif TrueType font is commonly installed.
const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation/LiberationSans-Regular.ttf",
    "/Library/Fonts/Arial.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "C:\\Windows\\Fonts\\arial.ttf",
];

const FONT: &str = "sans-serif";

/// Whether a font is registered for the plots (loaded once per process).
pub fn font_available() -> bool {
    static LOADED: OnceLock<bool> = OnceLock::new();
    *LOADED.get_or_init(|| {
        let candidates =
            std::env::var_os("SEMSEQ_FONT").map(PathBuf::from).into_iter().chain(FONT_PATHS.iter().map(PathBuf::from));
        for path in candidates {
            if let Ok(bytes) = std::fs::read(&path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(FONT, FontStyle::Normal, bytes).is_ok() {
                    log::debug!("plot font {}", crate::display::display_path(&path));
                    return true;
                }
            }
        }
        log::warn!("no TrueType font found (set SEMSEQ_FONT): plots are drawn without text");
        false
    })
}

/// One line of a plot.
#[derive(Debug, Clone)]
pub struct Series {
    /// The legend entry (e.g. the method's name).
    pub label: String,
    /// The (x, y) points, joined in order.
    pub points: Vec<(f64, f64)>,
    /// Index into the palette.
    pub colour: usize,
    /// Drawn dashed (e.g. the lab-condition counterpart of a curve).
    pub dashed: bool,
}

/// A figure of line series.
#[derive(Debug, Clone)]
pub struct Figure {
    /// The caption above the plot.
    pub title: String,
    /// The x axis's label.
    pub x_label: String,
    /// The y axis's label.
    pub y_label: String,
    /// The x values shown.
    pub x_range: Range<f64>,
    /// The y values shown.
    pub y_range: Range<f64>,
    /// Tick label of an x value (e.g. `2^x` for a log2 axis).
    pub x_format: fn(&f64) -> String,
    /// The lines, drawn in order.
    pub series: Vec<Series>,
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// Lines with more points (PR curves) get no point markers.
const MAX_MARKERS: usize = 50;

/// Width of every plot in pixels.
pub const WIDTH: u32 = 900;
/// Height of every plot in pixels.
pub const HEIGHT: u32 = 600;

fn draw(fig: &Figure, buf: &mut [u8], text: bool) -> std::result::Result<(), String> {
    let root = BitMapBackend::with_buffer(buf, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut builder = ChartBuilder::on(&root);
    builder.margin(20);
    if text {
        builder.caption(&fig.title, (FONT, 24)).x_label_area_size(45).y_label_area_size(60);
    }
    let mut chart = builder.build_cartesian_2d(fig.x_range.clone(), fig.y_range.clone()).map_err(|e| e.to_string())?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc(&fig.x_label).y_desc(&fig.y_label).x_label_formatter(&fig.x_format).label_style((FONT, 15));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(|e| e.to_string())?;
    for s in &fig.series {
        let colour = PALETTE[s.colour % PALETTE.len()];
        let style = colour.stroke_width(if s.points.len() > MAX_MARKERS { 1 } else { 2 });
        let anno = if s.dashed {
            chart
                .draw_series(DashedLineSeries::new(s.points.iter().copied(), 8, 5, style))
                .map_err(|e| e.to_string())?
        } else {
            chart.draw_series(LineSeries::new(s.points.iter().copied(), style)).map_err(|e| e.to_string())?
        };
        if text {
            anno.label(&s.label).legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2)));
        }
        if s.points.len() <= MAX_MARKERS {
            chart
                .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(|e| e.to_string())?;
        }
    }
    if text && !fig.series.is_empty() {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 14))
            .position(SeriesLabelPosition::LowerLeft)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

/// Render `fig` to RGB pixels (`WIDTH x HEIGHT`); `text` draws title, ticks and legend.
pub fn render(fig: &Figure, text: bool) -> std::result::Result<Vec<u8>, String> {
    let mut buf = vec![0u8; (WIDTH * HEIGHT * 3) as usize];
    draw(fig, &mut buf, text && font_available())?;
    Ok(buf)
}

/// Write `fig` as a PNG. Returns whether text was drawn.
pub fn write_png(path: &Path, fig: &Figure) -> Result<bool> {
    let text = font_available();
    let buf = render(fig, text).map_err(|reason| Error::Plot { path: path.to_path_buf(), reason })?;
    let img = image::RgbImage::from_raw(WIDTH, HEIGHT, buf).expect("buffer has WIDTH x HEIGHT x 3 bytes");
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| Error::Plot { path: path.to_path_buf(), reason: e.to_string() })?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fig() -> Figure {
        Figure {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            x_range: 0.0..1.0,
            y_range: 0.0..1.0,
            x_format: |x| format!("{x:.1}"),
            series: vec![
                Series { label: "a".into(), points: vec![(0.0, 1.0), (1.0, 0.5)], colour: 0, dashed: false },
                Series { label: "b".into(), points: vec![(0.0, 0.2), (1.0, 0.9)], colour: 1, dashed: true },
            ],
        }
    }

    #[test]
    fn renders_with_and_without_text() {
        for text in [false, true] {
            let px = render(&fig(), text).unwrap();
            assert_eq!(px.len(), (WIDTH * HEIGHT * 3) as usize);
            assert!(px.iter().any(|&v| v != 255), "something is drawn");
        }
        if font_available() {
            assert_ne!(render(&fig(), true).unwrap(), render(&fig(), false).unwrap(), "text drawn");
        }
    }
}
