//! Line, step and scatter charts written as PNG and SVG with plotters. One drawing
//! function serves both back ends.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Draws `text` at `pos` (pixels) in the sans-serif font of `size`, with a hat over each
/// θ̂: the combining circumflex (U+0302) is not composed by the raster text renderer,
/// which would print "θˆ", so the hat is drawn as its own glyph above the θ.
pub fn draw_text<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    size: u32,
    pos: (i32, i32),
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let font = ("sans-serif", size).into_font().color(&BLACK);
    let mut x = pos.0;
    let mut parts = text.split("θ\u{302}").peekable();
    while let Some(part) = parts.next() {
        if !part.is_empty() {
            area.draw(&Text::new(part.to_owned(), (x, pos.1), font.clone()))?;
            x += area.estimate_text_size(part, &font)?.0 as i32;
        }
        if parts.peek().is_some() {
            area.draw(&Text::new("θ", (x, pos.1), font.clone()))?;
            let w = area.estimate_text_size("θ", &font)?.0 as i32;
            let hat_w = area.estimate_text_size("^", &font)?.0 as i32;
            area.draw(&Text::new("^", (x + (w - hat_w) / 2, pos.1 - (size as i32) / 3), font.clone()))?;
            x += w;
        }
    }
    Ok(())
}

/// Width and height of every figure, pixels.
pub const SIZE: (u32, u32) = (1000, 560);

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Style {
    Line,
    /// Held value: horizontal from each point to the next (a zero-order hold).
    Step,
    Points,
    /// Larger, outlined markers (a highlighted point).
    Marker,
    /// A short tick at the bottom of the plot at each x (a rug: where the events are).
    Rug,
    /// A text glyph centred on each point (`●`, `■`, `▲`, `◆`, `✚`): one shape per
    /// category, the colour another.
    Glyph(&'static str),
}

#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub style: Style,
    pub colour: RGBColor,
}

impl Series {
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>, style: Style, colour: RGBColor) -> Self {
        Self { name: name.into(), points, style, colour }
    }
}

/// A chart: title, axis labels with units, series, and vertical marker lines.
#[derive(Debug, Clone, Default)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Vertical dashed lines, each labelled on the plot (e.g. the bound 2·Tc).
    pub vlines: Vec<VLine>,
    /// Fixed y range; computed from the data when None.
    pub y_range: Option<(f64, f64)>,
}

/// A vertical marker line: its x, its label (written beside it, at the top), its colour.
#[derive(Debug, Clone)]
pub struct VLine {
    pub x: f64,
    pub label: String,
    pub colour: RGBColor,
}

/// Why a chart could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ChartError {
    #[error("drawing {path}: {message}")]
    Draw { path: PathBuf, message: String },
    #[error("chart {0:?} has no finite data")]
    Empty(String),
}

/// The palette (colour-blind safe, Okabe–Ito).
pub const BLUE: RGBColor = RGBColor(0, 114, 178);
pub const ORANGE: RGBColor = RGBColor(230, 159, 0);
pub const GREEN: RGBColor = RGBColor(0, 158, 115);
pub const RED: RGBColor = RGBColor(213, 94, 0);
pub const PURPLE: RGBColor = RGBColor(204, 121, 167);
pub const GREY: RGBColor = RGBColor(120, 120, 120);

/// Registers the embedded DejaVu Sans as plotters' "sans-serif" (ab_glyph needs one).
fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font is a valid TrueType file; a failure would only lose text.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold());
    });
}

fn padded(lo: f64, hi: f64) -> (f64, f64) {
    let span = (hi - lo).abs().max(1e-12);
    (lo - 0.05 * span, hi + 0.05 * span)
}

impl Chart {
    fn ranges(&self) -> Option<((f64, f64), (f64, f64))> {
        let finite = self.series.iter().flat_map(|s| s.points.iter()).filter(|(x, y)| x.is_finite() && y.is_finite());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for &(x, y) in finite {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if !x0.is_finite() {
            return None;
        }
        for v in &self.vlines {
            x0 = x0.min(v.x);
            x1 = x1.max(v.x);
        }
        let x = (x0, if x1 > x0 { x1 } else { x0 + 1.0 });
        Some((x, self.y_range.unwrap_or_else(|| padded(y0, y1))))
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>
    where
        DB::ErrorType: 'static,
    {
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        let ((x0, x1), (y0, y1)) = self.ranges().ok_or("no finite data")?;
        root.fill(&WHITE).map_err(e)?;
        // The title is drawn here, not as plotters' caption, so that θ̂ gets its hat.
        let (title_area, plot_area) = root.split_vertically(44);
        draw_text(&title_area, &self.title, 24, (16, 10)).map_err(e)?;
        let mut builder = ChartBuilder::on(&plot_area);
        builder.margin(16).x_label_area_size(48).y_label_area_size(72);
        let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(e)?;
        self.draw_series(&mut chart, y0, y1).map_err(e)?;
        self.legend(&mut chart).map_err(e)?;
        root.present().map_err(e)
    }

    fn draw_series<'a, DB: DrawingBackend + 'a>(
        &self,
        chart: &mut ChartContext<
            'a,
            DB,
            Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
        >,
        y0: f64,
        y1: f64,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        for v in &self.vlines {
            let (x, c) = (v.x, v.colour);
            chart
                .draw_series(DashedLineSeries::new([(x, y0), (x, y1)], 8, 5, c.stroke_width(2)))?
                .label(v.label.clone())
                .legend(move |(lx, ly)| PathElement::new([(lx, ly), (lx + 20, ly)], c.stroke_width(2)));
            // The label on the plot too, beside the line near the top.
            let at = (x, y1 - 0.04 * (y1 - y0));
            chart.draw_series(std::iter::once(Text::new(
                format!(" {}", v.label),
                at,
                ("sans-serif", 15).into_font().color(&c),
            )))?;
        }
        for s in &self.series {
            let c = s.colour;
            let pts = s.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite());
            let anno = match s.style {
                Style::Line => chart.draw_series(LineSeries::new(pts, c.stroke_width(2)))?,
                Style::Step => {
                    let v: Vec<_> = pts.collect();
                    let mut stepped = Vec::with_capacity(2 * v.len());
                    for w in v.windows(2) {
                        stepped.push(w[0]);
                        stepped.push((w[1].0, w[0].1));
                    }
                    if let Some(last) = v.last() {
                        stepped.push(*last);
                    }
                    chart.draw_series(LineSeries::new(stepped, c.stroke_width(2)))?
                }
                Style::Points => chart.draw_series(pts.map(|p| Circle::new(p, 3, c.filled())))?,
                Style::Marker => chart.draw_series(pts.map(|p| Circle::new(p, 9, c.stroke_width(3))))?,
                Style::Glyph(g) => {
                    let font = ("sans-serif", 18).into_font().color(&c).pos(Pos::new(HPos::Center, VPos::Center));
                    chart.draw_series(pts.map(|p| Text::new(g, p, font.clone())))?
                }
                Style::Rug => {
                    let h = 0.05 * (y1 - y0);
                    chart.draw_series(pts.map(|(x, _)| PathElement::new([(x, y0), (x, y0 + h)], c.stroke_width(1))))?
                }
            };
            if let Style::Glyph(g) = s.style {
                let font = ("sans-serif", 18).into_font().color(&c).pos(Pos::new(HPos::Center, VPos::Center));
                anno.label(s.name.clone()).legend(move |(lx, ly)| Text::new(g, (lx + 10, ly), font.clone()));
                continue;
            }
            anno.label(s.name.clone())
                .legend(move |(lx, ly)| Rectangle::new([(lx, ly - 5), (lx + 20, ly + 5)], c.filled()));
        }
        Ok(())
    }

    fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
        &self,
        chart: &mut ChartContext<'a, DB, CT>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
    }

    /// Writes `<stem>.png` and `<stem>.svg`; returns the two paths.
    pub fn write(&self, stem: &Path) -> Result<(PathBuf, PathBuf), ChartError> {
        fonts();
        if self.ranges().is_none() {
            return Err(ChartError::Empty(self.title.clone()));
        }
        let png = stem.with_extension("png");
        let svg = stem.with_extension("svg");
        let fail = |path: &Path| {
            let path = path.to_owned();
            move |message: String| ChartError::Draw { path: path.clone(), message }
        };
        self.draw(&BitMapBackend::new(&png, SIZE).into_drawing_area()).map_err(fail(&png))?;
        self.draw(&SVGBackend::new(&svg, SIZE).into_drawing_area()).map_err(fail(&svg))?;
        Ok((png, svg))
    }
}
