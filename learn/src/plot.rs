//! Every figure of the project, drawn with `plotters` (bitmap backend, no system fonts): line charts with optional
//! error bars, scatter panels with a legend per class, and contact sheets of images with their landmarks.
//!
//! Every figure gets axes, ticks, axis labels, a title and a legend, as a reader of a paper expects. Text is
//! rasterised with `ab_glyph` from the DejaVu Sans font embedded in the binary (`assets/fonts/`), so a figure
//! looks the same on every machine and the same inputs give the same PNG bytes (no font lookup, no
//! anti-aliasing that depends on the system). The functions return `RgbImage`s; `save_png` writes one.

use crate::error::{Context, Result, invalid};
use facetwin_sim::RgbImage;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::Path;
use std::sync::OnceLock;

/// The font family every figure uses; registered once from the embedded file.
const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Colours for series and classes, in order (Tableau 10: distinct in print and for most colour blindness).
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn register_font() -> Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(invalid!(
            "the embedded font assets/fonts/DejaVuSans.ttf is not a valid font"
        ))
    }
}

fn draw_err<E: std::error::Error + Send + Sync>(
    e: DrawingAreaErrorKind<E>,
) -> crate::error::LearnError {
    invalid!("cannot draw the figure: {e}")
}

/// A white RGB canvas of `width` × `height` pixels, drawn by `draw`, returned as an image.
fn canvas(
    width: u32,
    height: u32,
    draw: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> Result<()>,
) -> Result<RgbImage> {
    register_font()?;
    let mut data = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut data, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        draw(&root)?;
        root.present().map_err(draw_err)?;
    }
    Ok(RgbImage {
        width,
        height,
        data,
    })
}

/// Writes `img` as a PNG file.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    let bytes = facetwin_sim::encode_png(img)?;
    std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

/// One point of a line series; `spread` is the interval drawn around `y` (e.g. ± one standard deviation,
/// or a confidence interval), as `(low, high)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub spread: Option<(f64, f64)>,
}

impl Point {
    pub fn new(x: f64, y: f64) -> Self {
        Self { x, y, spread: None }
    }
    pub fn with_spread(x: f64, y: f64, low: f64, high: f64) -> Self {
        Self {
            x,
            y,
            spread: Some((low, high)),
        }
    }
}

/// How a series' spread is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Spread {
    /// Whiskers at each point.
    ErrorBars,
}

/// A named line series. Points with a non-finite `y` are left out (a gap, not a zero).
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    pub points: Vec<Point>,
    /// `None`: the palette colour of the series' position.
    pub colour: Option<RGBColor>,
}

/// The x axis of a line chart.
#[derive(Clone, Debug, PartialEq)]
pub enum XAxis {
    /// Evenly spaced named positions: a point's `x` is the index into these names (e.g. k = 0, 50, 200, 1000
    /// drawn as equal steps).
    Categories(Vec<String>),
}

/// A line chart: title, axis labels, series with markers, optional spread, a legend.
#[derive(Clone, Debug)]
pub struct LineChart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub x_axis: XAxis,
    /// Start the y axis at 0 (errors, counts) instead of just below the smallest value.
    pub y_from_zero: bool,
    pub series: Vec<Series>,
    pub spread: Spread,
    pub width_px: u32,
    pub height_px: u32,
}

impl LineChart {
    /// A 640 × 420 chart with error bars and the y axis from 0.
    pub fn new(
        title: &str,
        x_label: &str,
        y_label: &str,
        x_axis: XAxis,
        series: Vec<Series>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            x_axis,
            y_from_zero: true,
            series,
            spread: Spread::ErrorBars,
            width_px: 640,
            height_px: 420,
        }
    }
}

/// The range `[lo, hi]` padded by 5 % on each side (1 if it is a single value).
fn padded(lo: f64, hi: f64) -> (f64, f64) {
    let span = if hi > lo { hi - lo } else { lo.abs().max(1.0) };
    (lo - 0.05 * span, hi + 0.05 * span)
}

fn finite_points(s: &Series) -> impl Iterator<Item = &Point> {
    s.points
        .iter()
        .filter(|p| p.x.is_finite() && p.y.is_finite())
}

/// Draws `chart`. Errors: no finite point at all, a log axis with x ≤ 0, or a drawing failure.
pub fn line_chart(chart: &LineChart) -> Result<RgbImage> {
    let pts: Vec<&Point> = chart.series.iter().flat_map(finite_points).collect();
    if pts.is_empty() {
        return Err(invalid!(
            "the chart \"{}\" has no finite value to draw",
            chart.title
        ));
    }
    let (mut ylo, mut yhi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut xlo, mut xhi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in &pts {
        let (lo, hi) = p
            .spread
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .unwrap_or((p.y, p.y));
        ylo = ylo.min(lo.min(p.y));
        yhi = yhi.max(hi.max(p.y));
        xlo = xlo.min(p.x);
        xhi = xhi.max(p.x);
    }
    let (mut y0, y1) = padded(ylo, yhi);
    if chart.y_from_zero && ylo >= 0.0 {
        y0 = 0.0;
    }
    canvas(chart.width_px, chart.height_px, |root| {
        let mut builder = ChartBuilder::on(root);
        builder
            .caption(&chart.title, (FONT, 20))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64);
        match &chart.x_axis {
            XAxis::Categories(names) => {
                let n = names.len().max(1);
                let mut c = builder
                    .build_cartesian_2d(-0.4..(n as f64 - 0.6), y0..y1)
                    .map_err(draw_err)?;
                let label = |x: &f64| {
                    let i = x.round();
                    if (x - i).abs() < 1e-6 && i >= 0.0 {
                        names.get(i as usize).cloned().unwrap_or_default()
                    } else {
                        String::new()
                    }
                };
                c.configure_mesh()
                    .x_desc(&chart.x_label)
                    .y_desc(&chart.y_label)
                    .x_labels(n)
                    .x_label_formatter(&label)
                    .disable_x_mesh()
                    .label_style((FONT, 13))
                    .axis_desc_style((FONT, 15))
                    .light_line_style(WHITE.mix(0.0))
                    .draw()
                    .map_err(draw_err)?;
                draw_series(&mut c, chart)
            }
        }
    })
}

fn draw_series<'a, X>(
    c: &mut ChartContext<
        'a,
        BitMapBackend<'a>,
        Cartesian2d<X, plotters::coord::types::RangedCoordf64>,
    >,
    chart: &LineChart,
) -> Result<()>
where
    X: Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
{
    for (i, s) in chart.series.iter().enumerate() {
        let colour = s.colour.unwrap_or(PALETTE[i % PALETTE.len()]);
        let pts: Vec<&Point> = finite_points(s).collect();
        let spread: Vec<(f64, f64, f64)> = pts
            .iter()
            .filter_map(|p| {
                p.spread
                    .filter(|(a, b)| a.is_finite() && b.is_finite())
                    .map(|(a, b)| (p.x, a, b))
            })
            .collect();
        match chart.spread {
            Spread::ErrorBars => {
                c.draw_series(spread.iter().map(|&(x, lo, hi)| {
                    ErrorBar::new_vertical(x, lo, (lo + hi) / 2.0, hi, colour.stroke_width(1), 8)
                }))
                .map_err(draw_err)?;
            }
        }
        c.draw_series(LineSeries::new(
            pts.iter().map(|p| (p.x, p.y)),
            colour.stroke_width(2),
        ))
        .map_err(draw_err)?
        .label(&s.label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], colour.stroke_width(2)));
        c.draw_series(
            pts.iter()
                .map(|p| Circle::new((p.x, p.y), 4, colour.filled())),
        )
        .map_err(draw_err)?;
    }
    c.configure_series_labels()
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.5))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(draw_err)?;
    Ok(())
}

/// One panel of a scatter figure: points in 2D with one class index each.
#[derive(Clone, Debug)]
pub struct ScatterPanel<'a> {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub points: &'a [[f64; 2]],
    pub class: &'a [usize],
}

/// Scatter panels side by side (each `panel_px` square), coloured by class, with the class names as a legend
/// in every panel. Errors: a panel whose points and classes differ in length, or no finite point.
pub fn scatter_panels(
    panels: &[ScatterPanel],
    class_names: &[String],
    panel_px: u32,
) -> Result<RgbImage> {
    for p in panels {
        if p.points.len() != p.class.len() {
            return Err(invalid!(
                "scatter \"{}\": {} points but {} classes",
                p.title,
                p.points.len(),
                p.class.len()
            ));
        }
    }
    let n = panels.len().max(1) as u32;
    canvas(panel_px * n, panel_px, |root| {
        let areas = root.split_evenly((1, n as usize));
        for (panel, area) in panels.iter().zip(&areas) {
            let fin: Vec<&[f64; 2]> = panel
                .points
                .iter()
                .filter(|p| p[0].is_finite() && p[1].is_finite())
                .collect();
            if fin.is_empty() {
                return Err(invalid!("scatter \"{}\" has no finite point", panel.title));
            }
            let lim = |k: usize| {
                let lo = fin.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min);
                let hi = fin.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max);
                padded(lo, hi)
            };
            let ((x0, x1), (y0, y1)) = (lim(0), lim(1));
            let mut c = ChartBuilder::on(area)
                .caption(&panel.title, (FONT, 17))
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(48)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(draw_err)?;
            c.configure_mesh()
                .x_desc(&panel.x_label)
                .y_desc(&panel.y_label)
                .label_style((FONT, 11))
                .axis_desc_style((FONT, 13))
                .light_line_style(WHITE.mix(0.0))
                .draw()
                .map_err(draw_err)?;
            let classes = panel.class.iter().copied().max().map_or(0, |m| m + 1);
            for k in 0..classes {
                let colour = PALETTE[k % PALETTE.len()];
                let name = class_names
                    .get(k)
                    .cloned()
                    .unwrap_or_else(|| format!("class {k}"));
                c.draw_series(
                    panel
                        .points
                        .iter()
                        .zip(panel.class)
                        .filter(|(p, c)| **c == k && p[0].is_finite() && p[1].is_finite())
                        .map(|(p, _)| Circle::new((p[0], p[1]), 3, colour.mix(0.85).filled())),
                )
                .map_err(draw_err)?
                .label(name)
                .legend(move |(x, y)| Circle::new((x + 6, y), 4, colour.filled()));
            }
            c.configure_series_labels()
                .label_font((FONT, 11))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.5))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(draw_err)?;
        }
        Ok(())
    })
}

/// One image of a contact sheet with its landmarks (pixels) and whether each is visible.
pub type SheetItem = (RgbImage, Vec<[f64; 2]>, Vec<bool>);

/// Images side by side, `cols` per row, with their landmarks drawn as 3 × 3 px dots (green visible, red
/// hidden), each dot clipped to its own image: the contact sheets of `faces`, `import`, `imitate`, `paper` and
/// `eval imitation`. No gaps or captions, so a sheet of one image is that image with its dots. An empty list
/// gives a 1 × 1 white image.
pub fn landmark_sheet(items: &[SheetItem], cols: usize) -> Result<RgbImage> {
    let Some((first, _, _)) = items.first() else {
        return Ok(RgbImage {
            width: 1,
            height: 1,
            data: vec![255; 3],
        });
    };
    let cols = cols.max(1);
    let (w, h) = (first.width, first.height);
    for (k, (img, _, _)) in items.iter().enumerate() {
        if (img.width, img.height) != (w, h) || img.data.len() != w as usize * h as usize * 3 {
            return Err(invalid!(
                "contact sheet image {k} is {}x{} with {} bytes; the first is {w}x{h}",
                img.width,
                img.height,
                img.data.len()
            ));
        }
    }
    let rows = items.len().div_ceil(cols) as u32;
    let (sw, sh) = (w * cols.min(items.len()) as u32, h * rows);
    canvas(sw, sh, |root| {
        for (k, (img, px, vis)) in items.iter().enumerate() {
            let (ox, oy) = ((k % cols) as u32 * w, (k / cols) as u32 * h);
            let cell = root.clone().shrink((ox, oy), (w, h));
            let bitmap = BitMapElement::<_>::with_ref((0, 0), (w, h), &img.data)
                .ok_or_else(|| invalid!("contact sheet image {k} cannot be drawn"))?;
            cell.draw(&bitmap).map_err(draw_err)?;
            for (p, v) in px.iter().zip(vis) {
                let colour = if *v {
                    RGBColor(40, 220, 60)
                } else {
                    RGBColor(230, 40, 40)
                };
                let (cx, cy) = (p[0].round() as i32, p[1].round() as i32);
                cell.draw(&Rectangle::new(
                    [(cx - 1, cy - 1), (cx + 2, cy + 2)], // filled: the far corner is exclusive
                    colour.filled(),
                ))
                .map_err(draw_err)?;
            }
        }
        Ok(())
    })
}

/// One image of a captioned sheet, its landmark dots (pixels, with colours) and its caption lines.
pub struct CaptionedItem {
    pub image: RgbImage,
    pub dots: Vec<([f64; 2], RGBColor)>,
    pub caption: Vec<String>,
}

/// Images side by side, `cols` per row, each with its dots (3 × 3 px) and its caption lines under it
/// (14 px text): the pictures of `eval perceived` and `eval expressions`, where a reader has to know
/// which face is which. All images must have the first one's size.
pub fn captioned_sheet(items: &[CaptionedItem], cols: usize) -> Result<RgbImage> {
    let Some(first) = items.first() else {
        return Ok(RgbImage {
            width: 1,
            height: 1,
            data: vec![255; 3],
        });
    };
    let cols = cols.max(1);
    let (w, h) = (first.image.width, first.image.height);
    let lines = items.iter().map(|i| i.caption.len()).max().unwrap_or(0) as u32;
    let line_px = 16u32;
    let cell_h = h + lines * line_px + 4;
    for (k, it) in items.iter().enumerate() {
        let img = &it.image;
        if (img.width, img.height) != (w, h) || img.data.len() != w as usize * h as usize * 3 {
            return Err(invalid!(
                "sheet image {k} is {}x{} with {} bytes; the first is {w}x{h}",
                img.width,
                img.height,
                img.data.len()
            ));
        }
    }
    let rows = items.len().div_ceil(cols) as u32;
    let (sw, sh) = (w * cols.min(items.len()) as u32, cell_h * rows);
    canvas(sw, sh, |root| {
        let font = (FONT, 14).into_font().color(&BLACK);
        for (k, it) in items.iter().enumerate() {
            let (ox, oy) = ((k % cols) as u32 * w, (k / cols) as u32 * cell_h);
            let cell = root.clone().shrink((ox, oy), (w, cell_h));
            let bitmap = BitMapElement::<_>::with_ref((0, 0), (w, h), &it.image.data)
                .ok_or_else(|| invalid!("sheet image {k} cannot be drawn"))?;
            cell.draw(&bitmap).map_err(draw_err)?;
            for (p, colour) in &it.dots {
                let (cx, cy) = (p[0].round() as i32, p[1].round() as i32);
                if cx < 0 || cy < 0 || cx >= w as i32 || cy >= h as i32 {
                    continue;
                }
                cell.draw(&Rectangle::new(
                    [(cx - 1, cy - 1), (cx + 2, cy + 2)],
                    colour.filled(),
                ))
                .map_err(draw_err)?;
            }
            for (l, text) in it.caption.iter().enumerate() {
                cell.draw(&Text::new(
                    text.clone(),
                    (4, (h + 2 + l as u32 * line_px) as i32),
                    font.clone(),
                ))
                .map_err(draw_err)?;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ink(img: &RgbImage) -> usize {
        img.data.chunks(3).filter(|p| p != &[255, 255, 255]).count()
    }

    /// With `FACETWIN_PLOT_TEST_DIR` set, the figures are written there to be looked at.
    fn dump(img: &RgbImage, name: &str) {
        if let Some(dir) = std::env::var_os("FACETWIN_PLOT_TEST_DIR") {
            save_png(img, &Path::new(&dir).join(format!("{name}.png"))).unwrap();
        }
    }

    fn has_colour(img: &RgbImage, c: RGBColor) -> bool {
        img.data.chunks(3).any(|p| p == [c.0, c.1, c.2])
    }

    #[test]
    fn line_chart_draws_both_series_with_error_bars_and_is_deterministic() {
        let series = vec![
            Series {
                label: "pretrained + fine-tuned".into(),
                points: vec![
                    Point::with_spread(0.0, 0.067, 0.06, 0.074),
                    Point::with_spread(1.0, 0.02, 0.018, 0.022),
                    Point::new(2.0, 0.0115),
                ],
                colour: None,
            },
            Series {
                label: "variant alone".into(),
                points: vec![
                    Point::new(0.0, f64::NAN),
                    Point::new(1.0, 0.05),
                    Point::new(2.0, 0.026),
                ],
                colour: None,
            },
        ];
        let chart = LineChart::new(
            "sim-to-real",
            "k variant samples",
            "expression MSE",
            XAxis::Categories(vec!["0".into(), "50".into(), "200".into()]),
            series,
        );
        let a = line_chart(&chart).unwrap();
        assert_eq!((a.width, a.height), (640, 420));
        assert!(
            has_colour(&a, PALETTE[0]) && has_colour(&a, PALETTE[1]),
            "both series drawn in their colours"
        );
        assert!(
            ink(&a) > 5_000,
            "axes, ticks, labels and lines: {} px of ink",
            ink(&a)
        );
        dump(&a, "line");
        let b = line_chart(&chart).unwrap();
        assert_eq!(a.data, b.data, "same inputs, same pixels");
    }

    #[test]
    fn line_chart_refuses_nothing_to_draw() {
        let empty = LineChart::new(
            "t",
            "x",
            "y",
            XAxis::Categories(vec!["0".into()]),
            vec![Series {
                label: "s".into(),
                points: vec![Point::new(0.0, f64::NAN)],
                colour: None,
            }],
        );
        assert!(
            line_chart(&empty)
                .unwrap_err()
                .to_string()
                .contains("no finite value")
        );
    }

    #[test]
    fn scatter_colours_each_class_and_checks_lengths() {
        let pts: Vec<[f64; 2]> = (0..40)
            .map(|i| [f64::from(i % 10), f64::from(i / 10)])
            .collect();
        let class: Vec<usize> = (0..40).map(|i| i / 20).collect();
        let panel = ScatterPanel {
            title: "t-SNE".into(),
            x_label: "t-SNE 1".into(),
            y_label: "t-SNE 2".into(),
            points: &pts,
            class: &class,
        };
        let img = scatter_panels(
            &[panel.clone(), panel.clone()],
            &["neutral".into(), "happy".into()],
            300,
        )
        .unwrap();
        dump(&img, "scatter");
        assert_eq!((img.width, img.height), (600, 300));
        assert!(has_colour(&img, PALETTE[0]) && has_colour(&img, PALETTE[1]));
        let bad = ScatterPanel {
            class: &class[..3],
            ..panel
        };
        assert!(scatter_panels(&[bad], &[], 300).is_err());
    }

    #[test]
    fn landmark_sheet_tiles_images_and_clips_dots_to_their_own_image() {
        let grey = |v: u8| RgbImage {
            width: 20,
            height: 10,
            data: vec![v; 600],
        };
        // A visible dot in the middle of image 0 and a hidden one on image 1's right edge.
        let items = vec![
            (grey(100), vec![[10.0, 5.0]], vec![true]),
            (grey(150), vec![[19.0, 0.0]], vec![false]),
            (grey(200), vec![], vec![]),
        ];
        let sheet = landmark_sheet(&items, 2).unwrap();
        dump(&sheet, "sheet");
        assert_eq!((sheet.width, sheet.height), (40, 20));
        let px = |x: usize, y: usize| {
            let o = (y * 40 + x) * 3;
            [sheet.data[o], sheet.data[o + 1], sheet.data[o + 2]]
        };
        assert_eq!(px(10, 5), [40, 220, 60], "visible dot");
        assert_eq!(
            sheet.data.chunks(3).filter(|p| p == &[40, 220, 60]).count(),
            9,
            "a 3x3 dot"
        );
        // The hidden dot at (19, 0) of image 1 covers x 18..=19, y 0..=1 there: 4 px, not image 0's.
        assert_eq!(
            sheet.data.chunks(3).filter(|p| p == &[230, 40, 40]).count(),
            4
        );
        assert_eq!(
            px(20, 0),
            [150, 150, 150],
            "clipped at the cell's left edge"
        );
        assert_eq!(px(5, 15), [200, 200, 200], "third image on the second row");
        assert_eq!(px(25, 15), [255, 255, 255], "empty cell stays white");
        let odd = (
            RgbImage {
                width: 5,
                height: 5,
                data: vec![0; 75],
            },
            vec![],
            vec![],
        );
        assert!(landmark_sheet(&[items[0].clone(), odd], 2).is_err());
    }
}
