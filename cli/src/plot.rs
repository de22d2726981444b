//! Figures for the commands: line charts with labelled series, written as PNG and SVG at once.
//!
//! ```no_run
//! use ramp::plot::{LineChart, Series};
//! let chart = LineChart::new("Speed over the lap")
//!     .x_axis("path progress s", "m")
//!     .y_axis("speed v", "m/s")
//!     .series(Series::new("nominal MPC", [(0.0, 30.0), (100.0, 42.0)]))
//!     .series(Series::new("risk-averse MPC", [(0.0, 30.0), (100.0, 40.0)]).dashed());
//! let files = chart.save(std::path::Path::new("out"), "speed").unwrap();
//! println!("{}", files);
//! ```
//!
//! Several charts stacked in one figure (a column of panels sharing nothing but the file) go
//! through [`save_panels`]. A chart can also draw itself into any plotters drawing area
//! ([`LineChart::draw_on`]) for layouts this module does not offer.
//!
//! Text is drawn with DejaVu Sans compiled into the binary ([`register_fonts`] runs on first
//! use), so no system font or fontconfig is needed.

use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{Context, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

pub use plotters::chart::SeriesLabelPosition as LegendPosition;
pub use plotters::style::RGBColor;

/// Default figure size in pixels (PNG) and user units (SVG).
pub const DEFAULT_SIZE: (u32, u32) = (1200, 800);

/// The font family the charts use; [`register_fonts`] binds it to DejaVu Sans.
pub const FONT: &str = "sans-serif";

/// Series colors in order (Tableau 10): distinguishable, also in grey-scale print.
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Register DejaVu Sans as [`FONT`] (regular, bold, oblique). Idempotent; the chart functions
/// call it themselves.
pub fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for (style, bytes) in [
            (FontStyle::Normal, dejavu::sans::regular()),
            (FontStyle::Bold, dejavu::sans::bold()),
            (FontStyle::Oblique, dejavu::sans::oblique()),
            (FontStyle::Italic, dejavu::sans::oblique()),
        ] {
            // The bytes are a valid TrueType font shipped by the `dejavu` crate.
            if plotters::style::register_font(FONT, style, bytes).is_err() {
                panic!("the DejaVu Sans font bytes could not be parsed");
            }
        }
    });
}

/// One line of a chart: a label for the legend and its points `(x, y)` in axis units.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points in drawing order; non-finite points are skipped when drawing.
    pub points: Vec<(f64, f64)>,
    /// Dashed rather than solid.
    pub dashed: bool,
    /// Fixed color; `None` takes the next [`PALETTE`] color by position in the chart.
    pub color: Option<RGBColor>,
    /// Line width in pixels.
    pub width: u32,
    /// Also mark every point with a dot (for sparse data such as a sweep's grid).
    pub markers: bool,
}

impl Series {
    /// A solid line in the next palette color.
    pub fn new(label: impl Into<String>, points: impl IntoIterator<Item = (f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points: points.into_iter().collect(),
            dashed: false,
            color: None,
            width: 2,
            markers: false,
        }
    }

    /// Draw the line dashed.
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }

    /// Draw the line in `color` instead of the palette's.
    pub fn color(mut self, color: RGBColor) -> Self {
        self.color = Some(color);
        self
    }

    /// Mark every point with a dot.
    pub fn markers(mut self) -> Self {
        self.markers = true;
        self
    }

    /// Line width in pixels (default 2).
    pub fn width(mut self, width: u32) -> Self {
        self.width = width;
        self
    }
}

/// A line chart: title, axis labels with units, several labelled series, a legend.
#[derive(Clone, Debug)]
pub struct LineChart {
    /// Caption above the plot.
    pub title: String,
    /// X-axis label, `name [unit]`.
    pub x_label: String,
    /// Y-axis label, `name [unit]`.
    pub y_label: String,
    /// The lines, drawn in order.
    pub series: Vec<Series>,
    /// Fixed x range; `None` fits the data.
    pub x_range: Option<Range<f64>>,
    /// Fixed y range; `None` fits the data with a margin.
    pub y_range: Option<Range<f64>>,
    /// Where the legend goes (`None` leaves it out).
    pub legend: Option<LegendPosition>,
    /// Figure size for [`LineChart::save`] \[px\].
    pub size: (u32, u32),
}

/// `name [unit]`, the axis label convention (a unitless quantity takes `-`).
pub fn axis_label(name: &str, unit: &str) -> String {
    format!("{name} [{unit}]")
}

impl LineChart {
    /// An empty chart with a title; axes unlabelled until [`Self::x_axis`]/[`Self::y_axis`].
    pub fn new(title: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            x_label: String::new(),
            y_label: String::new(),
            series: Vec::new(),
            x_range: None,
            y_range: None,
            legend: Some(LegendPosition::UpperRight),
            size: DEFAULT_SIZE,
        }
    }

    /// Label the x axis `name [unit]`.
    pub fn x_axis(mut self, name: &str, unit: &str) -> Self {
        self.x_label = axis_label(name, unit);
        self
    }

    /// Label the y axis `name [unit]`.
    pub fn y_axis(mut self, name: &str, unit: &str) -> Self {
        self.y_label = axis_label(name, unit);
        self
    }

    /// Fix the x range instead of fitting it to the data.
    pub fn x_range(mut self, lo: f64, hi: f64) -> Self {
        self.x_range = Some(lo..hi);
        self
    }

    /// Fix the y range instead of fitting it to the data.
    pub fn y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y_range = Some(lo..hi);
        self
    }

    /// Put the legend at `pos`, or leave it out with `None`.
    pub fn legend(mut self, pos: Option<LegendPosition>) -> Self {
        self.legend = pos;
        self
    }

    /// Figure size for [`Self::save`] \[px\].
    pub fn size(mut self, width: u32, height: u32) -> Self {
        self.size = (width, height);
        self
    }

    /// Add a series.
    pub fn series(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    /// Add a series to a chart held by reference.
    pub fn push(&mut self, s: Series) {
        self.series.push(s);
    }

    /// The x and y ranges the chart will use: the fixed ones, or the data's extent (y padded
    /// by 5 % each side; a flat or empty extent is widened so the axis is never degenerate).
    pub fn ranges(&self) -> (Range<f64>, Range<f64>) {
        let finite = || {
            self.series
                .iter()
                .flat_map(|s| s.points.iter())
                .filter(|(x, y)| x.is_finite() && y.is_finite())
        };
        let extent = |vals: &mut dyn Iterator<Item = f64>| {
            vals.fold(None, |acc: Option<(f64, f64)>, v| match acc {
                None => Some((v, v)),
                Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
            })
        };
        let widen = |e: Option<(f64, f64)>, pad: f64| {
            let (lo, hi) = e.unwrap_or((0.0, 1.0));
            let span = hi - lo;
            if span > 0.0 {
                (lo - pad * span)..(hi + pad * span)
            } else {
                let d = if lo == 0.0 { 1.0 } else { 0.05 * lo.abs() };
                (lo - d)..(hi + d)
            }
        };
        let x = self
            .x_range
            .clone()
            .unwrap_or_else(|| widen(extent(&mut finite().map(|p| p.0)), 0.0));
        let y = self
            .y_range
            .clone()
            .unwrap_or_else(|| widen(extent(&mut finite().map(|p| p.1)), 0.05));
        (x, y)
    }

    /// Draw the chart into `area` (any plotters backend), filling it with white first.
    pub fn draw_on<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> anyhow::Result<()> {
        register_fonts();
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing `{}`: {e}", self.title);
        area.fill(&WHITE).map_err(e)?;
        let (xr, yr) = self.ranges();
        let (x_span, y_span) = (xr.end - xr.start, yr.end - yr.start);
        let (w, h) = area.dim_in_pixel();
        // Text sizes scale with the figure, but not below 3/4 of a full-size figure's.
        let unit = (f64::from(w.min(h * 3 / 2)) / 1200.0).max(0.75);
        let px = |p: f64| (p * unit).round().max(10.0);
        let mut chart = ChartBuilder::on(area)
            .caption(&self.title, (FONT, px(30.0)))
            .margin(px(16.0) as i32)
            .x_label_area_size(px(60.0) as i32)
            .y_label_area_size(px(90.0) as i32)
            .build_cartesian_2d(xr, yr)
            .map_err(e)?;
        let (x_fmt, y_fmt) = (tick_formatter(&x_span), tick_formatter(&y_span));
        chart
            .configure_mesh()
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .label_style((FONT, px(18.0)))
            .axis_desc_style((FONT, px(22.0)))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(200, 200, 200))
            .draw()
            .map_err(e)?;
        for (i, s) in self.series.iter().enumerate() {
            let color = s.color.unwrap_or(PALETTE[i % PALETTE.len()]);
            let style = ShapeStyle {
                color: color.to_rgba(),
                filled: false,
                stroke_width: s.width,
            };
            if s.markers {
                let r = (4.0 * unit).round().max(3.0) as i32;
                let dots = s
                    .points
                    .iter()
                    .filter(|p| p.0.is_finite() && p.1.is_finite());
                chart
                    .draw_series(dots.map(|&p| Circle::new(p, r, style.filled())))
                    .map_err(e)?;
            }
            // A non-finite point breaks the line into pieces rather than poisoning the chart.
            let mut pieces: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
            for &p in &s.points {
                if p.0.is_finite() && p.1.is_finite() {
                    pieces.last_mut().expect("never empty").push(p);
                } else if !pieces.last().expect("never empty").is_empty() {
                    pieces.push(Vec::new());
                }
            }
            for (k, piece) in pieces.into_iter().enumerate() {
                let ann = if s.dashed {
                    let dash = px(10.0) as u32;
                    chart.draw_series(DashedLineSeries::new(piece, dash, dash * 2 / 3, style))
                } else {
                    chart.draw_series(LineSeries::new(piece, style))
                }
                .map_err(e)?;
                if k == 0 && !s.label.is_empty() {
                    let (dashed, len) = (s.dashed, px(20.0) as i32);
                    ann.label(&s.label).legend(move |(x, y)| {
                        let pts = if dashed {
                            vec![(x, y), (x + len / 3, y), (x + len * 2 / 3, y), (x + len, y)]
                        } else {
                            vec![(x, y), (x + len, y)]
                        };
                        PathElement::new(pts, style)
                    });
                }
            }
        }
        if let Some(pos) = self.legend.clone() {
            chart
                .configure_series_labels()
                .position(pos)
                .label_font((FONT, px(18.0)))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(160, 160, 160))
                .draw()
                .map_err(e)?;
        }
        Ok(())
    }

    /// Write `dir/stem.png` and `dir/stem.svg` (the directory must exist).
    pub fn save(&self, dir: &Path, stem: &str) -> anyhow::Result<Saved> {
        save_panels(dir, stem, std::slice::from_ref(self), self.size)
    }
}

/// Tick labels for an axis spanning `span`: as many decimals as its finest tick step can need,
/// trailing zeros trimmed, and no `-0`.
fn tick_formatter(span: &f64) -> impl Fn(&f64) -> String + use<> {
    let decimals = if *span > 0.0 && span.is_finite() {
        (-(span / 10.0).log10().floor()).clamp(0.0, 12.0) as usize
    } else {
        3
    };
    move |v: &f64| {
        let s = format!("{v:.decimals$}");
        let s = if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.')
        } else {
            &s
        };
        if s == "-0" {
            "0".to_owned()
        } else {
            s.to_owned()
        }
    }
}

/// The two files a figure was written to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Saved {
    pub png: PathBuf,
    pub svg: PathBuf,
}

impl fmt::Display for Saved {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} and {}", self.png.display(), self.svg.display())
    }
}

/// Write `charts` stacked top to bottom, each `panel` pixels in size, to `dir/stem.png` and
/// `dir/stem.svg` (the directory must exist).
pub fn save_panels(
    dir: &Path,
    stem: &str,
    charts: &[LineChart],
    panel: (u32, u32),
) -> anyhow::Result<Saved> {
    anyhow::ensure!(!charts.is_empty(), "figure {stem}: no charts to draw");
    let n = u32::try_from(charts.len()).context("too many panels")?;
    let size = (panel.0, panel.1 * n);
    let saved = Saved {
        png: dir.join(format!("{stem}.png")),
        svg: dir.join(format!("{stem}.svg")),
    };
    {
        let root = BitMapBackend::new(&saved.png, size).into_drawing_area();
        draw_panels(&root, charts).with_context(|| format!("{}", saved.png.display()))?;
        root.present()
            .map_err(|e| anyhow!("writing {}: {e}", saved.png.display()))?;
    }
    {
        let root = SVGBackend::new(&saved.svg, size).into_drawing_area();
        draw_panels(&root, charts).with_context(|| format!("{}", saved.svg.display()))?;
        root.present()
            .map_err(|e| anyhow!("writing {}: {e}", saved.svg.display()))?;
    }
    Ok(saved)
}

fn draw_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    charts: &[LineChart],
) -> anyhow::Result<()> {
    let areas = root.split_evenly((charts.len(), 1));
    for (chart, area) in charts.iter().zip(&areas) {
        chart.draw_on(area)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_fit_data_and_survive_flat_or_empty_series() {
        let c = LineChart::new("t").series(Series::new("a", [(0.0, 1.0), (2.0, 3.0)]));
        let (x, y) = c.ranges();
        assert_eq!(x, 0.0..2.0);
        assert!((y.start - 0.9).abs() < 1e-12 && (y.end - 3.1).abs() < 1e-12);
        let flat = LineChart::new("t").series(Series::new("a", [(1.0, 5.0), (1.0, 5.0)]));
        let (x, y) = flat.ranges();
        assert!(x.start < x.end && y.start < 5.0 && y.end > 5.0);
        let (x, y) = LineChart::new("empty").ranges();
        assert!(x.start < x.end && y.start < y.end);
        let nan = LineChart::new("t").series(Series::new("a", [(0.0, f64::NAN), (1.0, 2.0)]));
        assert!(nan.ranges().1.start.is_finite());
    }

    #[test]
    fn tick_labels_are_short_and_never_negative_zero() {
        let f = tick_formatter(&0.6);
        assert_eq!(f(&-0.0), "0");
        assert_eq!(f(&-1e-17), "0");
        assert_eq!(f(&0.30000000000000004), "0.3");
        assert_eq!(f(&-0.25), "-0.25");
        let f = tick_formatter(&600.0);
        assert_eq!(f(&100.0), "100");
        assert_eq!(f(&-0.0), "0");
    }

    #[test]
    fn axis_labels_carry_units() {
        let c = LineChart::new("t").x_axis("slip angle α", "rad");
        assert_eq!(c.x_label, "slip angle α [rad]");
    }
}
