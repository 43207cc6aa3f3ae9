//! Figures as data, and one renderer that draws them to SVG and PNG with plotters.
//!
//! A [`Chart`] is a grid of [`Panel`]s; a panel holds lines, markers and shaded bands in
//! data coordinates. The report builds charts from results (tested as data); `save`
//! draws them. Text uses an embedded DejaVu Sans, so the output does not depend on the
//! machine's fonts, and the same chart gives the same files.

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde::Serialize;
use std::path::Path;

/// Colours by index (the Tableau 10 palette, readable on white and in grey print).
pub const PALETTE: [(u8, u8, u8); 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
];

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Style {
    Line,
    Dashed,
    Markers,
    LineMarkers,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Series {
    /// Legend entry; None: not in the legend.
    pub label: Option<String>,
    pub points: Vec<(f64, f64)>,
    pub style: Style,
    /// Index into [`PALETTE`].
    pub color: usize,
    /// Error bars: each point's +- half-width in y (an SD), drawn where finite; empty:
    /// none.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub errors: Vec<f64>,
}

impl Series {
    pub fn new(
        label: impl Into<String>,
        points: Vec<(f64, f64)>,
        style: Style,
        color: usize,
    ) -> Self {
        Self {
            label: Some(label.into()),
            points,
            style,
            color,
            errors: Vec::new(),
        }
    }

    pub fn unlabelled(points: Vec<(f64, f64)>, style: Style, color: usize) -> Self {
        Self {
            label: None,
            points,
            style,
            color,
            errors: Vec::new(),
        }
    }

    /// With error bars, one half-width per point (NaN: none at that point).
    pub fn with_errors(mut self, errors: Vec<f64>) -> Self {
        debug_assert_eq!(errors.len(), self.points.len());
        self.errors = errors;
        self
    }

    /// The points with their error bars' ends, for the axis ranges.
    fn extent(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        let bars = self
            .errors
            .iter()
            .zip(&self.points)
            .filter(|(e, _)| e.is_finite());
        self.points
            .iter()
            .copied()
            .chain(bars.flat_map(|(e, &(x, y))| [(x, y - e), (x, y + e)]))
    }
}

/// A shaded rectangle in data coordinates (a reference range).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Band {
    pub label: String,
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub color: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Axis ranges; None: fitted to the data with a margin.
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
    pub series: Vec<Series>,
    pub bands: Vec<Band>,
}

impl Panel {
    pub fn new(title: impl Into<String>, x_label: &str, y_label: &str) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            x_range: None,
            y_range: None,
            series: Vec::new(),
            bands: Vec::new(),
        }
    }

    pub fn with(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    #[cfg(test)]
    pub fn series(&self, label: &str) -> Option<&Series> {
        self.series
            .iter()
            .find(|s| s.label.as_deref() == Some(label))
    }

    /// The axis ranges drawn: given, or the data's (and bands') extent plus 5%.
    pub fn ranges(&self) -> ((f64, f64), (f64, f64)) {
        let pts = self.series.iter().flat_map(Series::extent);
        let band_pts = self
            .bands
            .iter()
            .flat_map(|b| [(b.x.0, b.y.0), (b.x.1, b.y.1)]);
        let all: Vec<(f64, f64)> = pts
            .chain(band_pts)
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        let fit = |v: Vec<f64>| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if !lo.is_finite() {
                return (0.0, 1.0);
            }
            let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 };
            (lo - pad, hi + pad)
        };
        (
            self.x_range
                .unwrap_or_else(|| fit(all.iter().map(|p| p.0).collect())),
            self.y_range
                .unwrap_or_else(|| fit(all.iter().map(|p| p.1).collect())),
        )
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Chart {
    pub title: String,
    /// Grid shape: panels fill it row by row.
    pub rows: usize,
    pub cols: usize,
    pub panels: Vec<Panel>,
    pub size: (u32, u32),
}

const FONT: &str = "sans-serif";

fn register_font() -> Result<()> {
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *ONCE.get_or_init(|| {
        plotters::style::register_font(
            FONT,
            FontStyle::Normal,
            include_bytes!("../../assets/DejaVuSans.ttf"),
        )
        .is_ok()
    });
    ok.then_some(())
        .ok_or_else(|| anyhow!("the embedded font did not load"))
}

fn color(i: usize) -> RGBColor {
    let (r, g, b) = PALETTE[i % PALETTE.len()];
    RGBColor(r, g, b)
}

/// Draw a chart to `<dir>/<stem>.svg` and `<dir>/<stem>.png`.
pub fn save(chart: &Chart, dir: &Path, stem: &str) -> Result<()> {
    register_font()?;
    let svg = dir.join(format!("{stem}.svg"));
    draw(chart, SVGBackend::new(&svg, chart.size).into_drawing_area())?;
    let png = dir.join(format!("{stem}.png"));
    draw(
        chart,
        BitMapBackend::new(&png, chart.size).into_drawing_area(),
    )?;
    Ok(())
}

fn draw<DB: DrawingBackend>(chart: &Chart, root: DrawingArea<DB, Shift>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing: {e:?}");
    root.fill(&WHITE).map_err(e)?;
    let area = root.titled(&chart.title, (FONT, 22)).map_err(e)?;
    let cells = area.split_evenly((chart.rows, chart.cols));
    for (panel, cell) in chart.panels.iter().zip(cells.iter()) {
        draw_panel(panel, cell).map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(
    p: &Panel,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let ((x0, x1), (y0, y1)) = p.ranges();
    let mut c = ChartBuilder::on(area)
        .caption(&p.title, (FONT, 16))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(58)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    c.configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style((FONT, 12))
        .axis_desc_style((FONT, 14))
        .light_line_style(RGBColor(246, 246, 246))
        .draw()?;
    for b in &p.bands {
        let col = color(b.color);
        c.draw_series(std::iter::once(Rectangle::new(
            [(b.x.0, b.y.0), (b.x.1, b.y.1)],
            col.mix(0.15).filled(),
        )))?
        .label(&b.label)
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 18, y + 5)], col.mix(0.3).filled()));
    }
    for s in &p.series {
        let col = color(s.color);
        let pts = s
            .points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite());
        let line = col.stroke_width(2);
        let bars = s.points.iter().zip(&s.errors);
        c.draw_series(
            bars.filter(|((x, y), e)| x.is_finite() && y.is_finite() && e.is_finite())
                .map(|(&(x, y), e)| {
                    ErrorBar::new_vertical(x, y - e, y, y + e, col.stroke_width(1), 8)
                }),
        )?;
        let drawn = match s.style {
            Style::Line => c.draw_series(LineSeries::new(pts, line))?,
            Style::Dashed => c.draw_series(DashedLineSeries::new(pts, 8, 5, line))?,
            Style::Markers => c.draw_series(pts.map(|q| Circle::new(q, 4, col.filled())))?,
            Style::LineMarkers => {
                c.draw_series(LineSeries::new(pts.clone(), line))?;
                c.draw_series(pts.map(|q| Circle::new(q, 4, col.filled())))?
            }
        };
        if let Some(label) = &s.label {
            let style = s.style;
            drawn.label(label).legend(move |(x, y)| match style {
                Style::Markers => Circle::new((x + 9, y), 4, col.filled()).into_dyn(),
                _ => PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2)).into_dyn(),
            });
        }
    }
    if p.series.iter().any(|s| s.label.is_some()) || !p.bands.is_empty() {
        c.configure_series_labels()
            .label_font((FONT, 12))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_fit_data_and_bands_with_a_margin() {
        let mut p = Panel::new("t", "x", "y").with(Series::new(
            "a",
            vec![(0.0, 1.0), (2.0, 3.0)],
            Style::Line,
            0,
        ));
        p.bands.push(Band {
            label: "b".into(),
            x: (1.0, 4.0),
            y: (0.0, 2.0),
            color: 1,
        });
        let ((x0, x1), (y0, y1)) = p.ranges();
        assert!((x0 - -0.2).abs() < 1e-12 && (x1 - 4.2).abs() < 1e-12);
        assert!((y0 - -0.15).abs() < 1e-12 && (y1 - 3.15).abs() < 1e-12);
        p.x_range = Some((0.0, 10.0));
        assert_eq!(p.ranges().0, (0.0, 10.0));
    }

    #[test]
    fn a_chart_renders_to_svg_and_png_deterministically() {
        let chart = Chart {
            title: "test".into(),
            rows: 1,
            cols: 2,
            size: (400, 200),
            panels: vec![
                Panel::new("one", "x (s)", "y (m)").with(Series::new(
                    "line",
                    vec![(0.0, 0.0), (1.0, 1.0)],
                    Style::LineMarkers,
                    0,
                )),
                Panel::new("two", "x", "y").with(Series::unlabelled(
                    vec![(0.0, 1.0), (1.0, f64::NAN), (2.0, 0.0)],
                    Style::Dashed,
                    3,
                )),
            ],
        };
        let dir = std::env::temp_dir().join(format!("felis-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        save(&chart, &dir, "a").unwrap();
        save(&chart, &dir, "b").unwrap();
        for ext in ["svg", "png"] {
            let a = std::fs::read(dir.join(format!("a.{ext}"))).unwrap();
            let b = std::fs::read(dir.join(format!("b.{ext}"))).unwrap();
            assert!(a.len() > 500, "{ext} too small");
            assert_eq!(a, b, "{ext} differs between two renders");
        }
        let svg = std::fs::read_to_string(dir.join("a.svg")).unwrap();
        assert!(svg.contains("x (s)") && svg.contains("line"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
