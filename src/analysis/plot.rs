//! Multi-panel line plots rendered to PNG for analysis reports.
//!
//! A [`Figure`] is a title above a vertical stack of [`Panel`]s; each panel
//! holds [`Line`]s (solid, dashed or faint) and shaded x intervals
//! ([`Band`]s, e.g. "tracking lost"). [`render_png`] draws the figure with
//! the `plotters` bitmap backend and writes one PNG file.
//!
//! Invariants and conventions:
//! - All sizes (figure width, panel height, font sizes, stroke widths) are in
//!   pixels; the output image is exactly `width_px` x (title strip +
//!   `panels.len() * panel_height_px`) pixels. Data coordinates are whatever
//!   unit the caller plots (seconds, metres, ...); the module never rescales.
//! - A point with a non-finite x or y is a gap: the line is broken there and
//!   the point is never drawn (in particular never as 0). Automatic ranges use
//!   finite values only; a panel with no finite data inside its x range
//!   renders as an empty frame reading "no data" instead of failing.
//! - Lines and bands are clipped to the panel's ranges in data space, because
//!   plotters clamps out-of-range points onto the frame, which would draw
//!   bogus segments along the border.
//! - Series longer than 4 × the image width are reduced to the first, min,
//!   max and last point of every pixel column before drawing, which keeps
//!   the visible envelope and the gaps while bounding the drawing cost
//!   (the cost follows the image width, not the series length).
//! - Text uses DejaVu Sans embedded in the binary (registered once as the
//!   "sans-serif" family), so rendering needs no system font libraries.
//! - Drawing order: bands, then faint lines (thin, translucent), then solid
//!   lines, then dashed lines, each group in the caller's order.
//! - The legend sits in the upper right; with an automatic y range the top
//!   of the range is raised until no point lies under the legend box.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// DejaVu Sans (see `assets/fonts/LICENSE-DejaVu`). The path is anchored at
/// the crate root so this file can live at any depth under `src/`.
static FONT_BYTES: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/fonts/DejaVuSans.ttf"
));
/// Family name plotters uses for its own default text (legend, mesh), so
/// registering under it covers every text element, including defaults.
const FONT_FAMILY: &str = "sans-serif";

const FIGURE_TITLE_PX: u32 = 34;
const FIGURE_TITLE_STRIP_PX: u32 = 60;
const PANEL_TITLE_PX: u32 = 28;
const AXIS_DESC_PX: u32 = 24;
const TICK_LABEL_PX: u32 = 20;
const LEGEND_PX: u32 = 20;
const NO_DATA_PX: u32 = 30;
const PANEL_CAPTION_STRIP_PX: u32 = 44;
const X_LABEL_AREA_PX: u32 = 66;
const LEGEND_MARGIN_PX: u32 = 10;
const LEGEND_SWATCH_AREA_PX: u32 = 40;
const DASH_ON_PX: f64 = 12.0;
const DASH_OFF_PX: f64 = 7.0;
const LINE_PX: u32 = 2;
const FAINT_LINE_PX: u32 = 1;
const FAINT_ALPHA: f64 = 0.3;
const BAND_ALPHA: f64 = 0.22;
const MAX_X_TICKS: usize = 12;
const MAX_Y_TICKS: usize = 8;
/// Decimate a series when it has more points than this many per pixel column.
const POINTS_PER_COLUMN: usize = 4;
/// Smallest sizes at which the fixed margins and label areas still leave a
/// usable plot area; the upper bound keeps the RGB buffer under ~1.2 GB.
const MIN_WIDTH_PX: u32 = 400;
const MIN_PANEL_HEIGHT_PX: u32 = 200;
const MAX_SIDE_PX: u32 = 20_000;

/// An sRGB colour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    // Okabe–Ito palette: distinguishable under the common colour-vision
    // deficiencies, so runs stay tellable apart in printed reports.
    pub const BLUE: Rgb = Rgb(0x00, 0x72, 0xB2);
    pub const ORANGE: Rgb = Rgb(0xE6, 0x9F, 0x00);
    pub const GREEN: Rgb = Rgb(0x00, 0x9E, 0x73);
    pub const VERMILLION: Rgb = Rgb(0xD5, 0x5E, 0x00);
    pub const PURPLE: Rgb = Rgb(0xCC, 0x79, 0xA7);
    pub const SKY: Rgb = Rgb(0x56, 0xB4, 0xE9);
    pub const YELLOW: Rgb = Rgb(0xF0, 0xE4, 0x42);
    pub const BLACK: Rgb = Rgb(0x00, 0x00, 0x00);
    /// Neutral grey, the default band colour.
    pub(crate) const GREY: Rgb = Rgb(0x80, 0x80, 0x80);
    /// The Okabe–Ito colours in the order to assign them to series.
    pub const PALETTE: [Rgb; 8] = [
        Rgb::BLUE,
        Rgb::ORANGE,
        Rgb::GREEN,
        Rgb::VERMILLION,
        Rgb::PURPLE,
        Rgb::SKY,
        Rgb::YELLOW,
        Rgb::BLACK,
    ];

    /// The `i`-th palette colour, cycling.
    pub fn palette(i: usize) -> Rgb {
        Rgb::PALETTE[i % Rgb::PALETTE.len()]
    }

    fn to_plotters(self) -> RGBColor {
        RGBColor(self.0, self.1, self.2)
    }
}

/// One polyline of a panel.
#[derive(Clone, Debug, PartialEq)]
pub struct Line {
    /// Legend entry; empty means no legend entry.
    pub label: String,
    /// `(x, y)` in data units; a non-finite x or y breaks the line.
    pub points: Vec<(f64, f64)>,
    pub color: Rgb,
    /// Thin and translucent, behind the other lines (overlays of many runs).
    pub faint: bool,
    /// Dashed, e.g. for commanded / setpoint curves.
    pub dashed: bool,
    /// A shaded interval around the line, `(x, low, high)` per point (e.g. a 95 %
    /// confidence band), in the line's colour under every line; a non-finite value breaks it.
    pub interval: Vec<(f64, f64, f64)>,
}

impl Line {
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>, color: Rgb) -> Line {
        Line {
            label: label.into(),
            points,
            color,
            faint: false,
            dashed: false,
            interval: Vec::new(),
        }
    }

    pub fn interval(mut self, interval: Vec<(f64, f64, f64)>) -> Line {
        self.interval = interval;
        self
    }

    pub(crate) fn faint(mut self) -> Line {
        self.faint = true;
        self
    }

    pub(crate) fn dashed(mut self) -> Line {
        self.dashed = true;
        self
    }
}

/// An x interval `[start, end]` shaded across the panel's full height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Band {
    pub start: f64,
    pub end: f64,
}

/// One chart of a figure.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub lines: Vec<Line>,
    pub bands: Vec<Band>,
    /// Legend entry for the bands, if any.
    pub band_label: Option<String>,
    pub band_color: Rgb,
    /// `None`: from the finite data inside the x range, padded 5 % per side.
    pub y_range: Option<(f64, f64)>,
    /// `None`: from the finite data, unpadded (time axes run edge to edge).
    pub x_range: Option<(f64, f64)>,
}

impl Panel {
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Panel {
        Panel {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            lines: Vec::new(),
            bands: Vec::new(),
            band_label: None,
            band_color: Rgb::GREY,
            y_range: None,
            x_range: None,
        }
    }

    pub fn line(mut self, line: Line) -> Panel {
        self.lines.push(line);
        self
    }

    pub fn band(mut self, start: f64, end: f64) -> Panel {
        self.bands.push(Band { start, end });
        self
    }

    pub fn band_label(mut self, label: impl Into<String>) -> Panel {
        self.band_label = Some(label.into());
        self
    }

    pub fn band_color(mut self, color: Rgb) -> Panel {
        self.band_color = color;
        self
    }

    pub fn x_range(mut self, lo: f64, hi: f64) -> Panel {
        self.x_range = Some((lo, hi));
        self
    }

    pub fn y_range(mut self, lo: f64, hi: f64) -> Panel {
        self.y_range = Some((lo, hi));
        self
    }
}

/// A title above panels stacked vertically, all sharing the width.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// Drawn above the panels; empty means no title strip.
    pub title: String,
    pub panels: Vec<Panel>,
    pub width_px: u32,
    pub panel_height_px: u32,
}

impl Figure {
    pub fn new(title: impl Into<String>) -> Figure {
        Figure {
            title: title.into(),
            panels: Vec::new(),
            width_px: 1600,
            panel_height_px: 450,
        }
    }

    pub fn panel(mut self, panel: Panel) -> Figure {
        self.panels.push(panel);
        self
    }

    /// Total image size in pixels, `None` if it overflows `u32`.
    pub(crate) fn size_px(&self) -> Option<(u32, u32)> {
        let panels = u32::try_from(self.panels.len()).ok()?;
        let body = self.panel_height_px.checked_mul(panels)?;
        Some((self.width_px, body.checked_add(self.title_strip_px())?))
    }

    fn title_strip_px(&self) -> u32 {
        if self.title.is_empty() {
            0
        } else {
            FIGURE_TITLE_STRIP_PX
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("figure {title:?} has no panels")]
    NoPanels { title: String },
    #[error(
        "{}: figure size {width}x{height} px is outside the supported range \
         (width >= {MIN_WIDTH_PX}, panel height >= {MIN_PANEL_HEIGHT_PX}, \
         each side <= {MAX_SIDE_PX})",
        path.display()
    )]
    BadSize {
        path: PathBuf,
        width: u32,
        height: u64,
    },
    #[error("{}: panel {panel:?}: invalid {axis} range [{lo}, {hi}] (need finite lo < hi)", path.display())]
    BadRange {
        path: PathBuf,
        panel: String,
        axis: &'static str,
        lo: f64,
        hi: f64,
    },
    #[error("cannot load the embedded font (DejaVu Sans)")]
    Font,
    #[error("{}: cannot draw the plot: {reason}", path.display())]
    Draw { path: PathBuf, reason: String },
}

/// Render `figure` to a PNG file at `path` (overwritten if present; the
/// parent directory must exist).
pub fn render_png(figure: &Figure, path: &Path) -> Result<(), PlotError> {
    if figure.panels.is_empty() {
        return Err(PlotError::NoPanels {
            title: figure.title.clone(),
        });
    }
    let height = u64::from(figure.panel_height_px) * figure.panels.len() as u64
        + u64::from(figure.title_strip_px());
    let (width, height) = match figure.size_px() {
        Some((w, h))
            if w >= MIN_WIDTH_PX
                && figure.panel_height_px >= MIN_PANEL_HEIGHT_PX
                && w <= MAX_SIDE_PX
                && h <= MAX_SIDE_PX =>
        {
            (w, h)
        }
        _ => {
            return Err(PlotError::BadSize {
                path: path.to_path_buf(),
                width: figure.width_px,
                height,
            });
        }
    };
    let prepared = figure
        .panels
        .iter()
        .map(|p| prepare_panel(p, width, path))
        .collect::<Result<Vec<_>, _>>()?;
    register_font_once()?;

    let draw_err = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    draw_figure(&root, figure, &prepared).map_err(|e| draw_err(&e))?;
    // Without an explicit present() the file is written on drop and a write
    // error (missing directory, permissions) would be silently lost.
    root.present().map_err(|e| draw_err(&e))
}

fn register_font_once() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        // Normal is the fallback for every other style of the family, so
        // one registration serves bold/italic requests too.
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

/// A panel reduced to what gets drawn: resolved ranges, and each line cut
/// into clipped, decimated runs of finite points.
struct PreparedPanel<'a> {
    panel: &'a Panel,
    x: (f64, f64),
    y: (f64, f64),
    has_data: bool,
    /// Same order as `panel.lines`; one entry per line.
    runs: Vec<Vec<Vec<(f64, f64)>>>,
}

fn prepare_panel<'a>(
    panel: &'a Panel,
    width: u32,
    path: &Path,
) -> Result<PreparedPanel<'a>, PlotError> {
    let check = |axis: &'static str, r: Option<(f64, f64)>| match r {
        Some((lo, hi)) if !(lo.is_finite() && hi.is_finite() && lo < hi) => {
            Err(PlotError::BadRange {
                path: path.to_path_buf(),
                panel: panel.title.clone(),
                axis,
                lo,
                hi,
            })
        }
        _ => Ok(()),
    };
    check("x", panel.x_range)?;
    check("y", panel.y_range)?;

    // The intervals' ends count as data for the automatic ranges: a band is never cut off.
    let finite = || {
        panel
            .lines
            .iter()
            .flat_map(|l| {
                l.points.iter().copied().chain(
                    l.interval
                        .iter()
                        .flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)]),
                )
            })
            .filter(|(x, y)| x.is_finite() && y.is_finite())
    };
    let x = panel
        .x_range
        .or_else(|| auto_range(finite().map(|p| p.0), 0.0))
        .unwrap_or((0.0, 1.0));
    let in_x = || finite().filter(|p| p.0 >= x.0 && p.0 <= x.1);
    let has_data = in_x().next().is_some();
    let y = panel
        .y_range
        .or_else(|| auto_range(in_x().map(|p| p.1), 0.05))
        .unwrap_or((0.0, 1.0));

    // The plot area is narrower than the image; the image width is a safe
    // upper bound for the column count (at most ~1.3x too many points).
    let columns = width as usize;
    let runs = panel
        .lines
        .iter()
        .map(|l| {
            let pts = if l.points.len() > POINTS_PER_COLUMN * columns {
                decimate(&l.points, x, columns)
            } else {
                l.points.clone()
            };
            split_and_clip(&pts, x, y)
        })
        .collect();
    Ok(PreparedPanel {
        panel,
        x,
        y,
        has_data,
        runs,
    })
}

/// Range of the finite `values`, padded by `pad` × span per side; a
/// degenerate (constant) range is widened so the axis has a real extent.
/// `None` when there is no finite value.
fn auto_range(values: impl Iterator<Item = f64>, pad: f64) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold(None, |acc: Option<(f64, f64)>, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })?;
    let span = hi - lo;
    let scale = lo.abs().max(hi.abs());
    // Also treat rounding-noise spans as constant: plotters cannot place
    // ticks on a range narrower than the float resolution of its values.
    if span <= scale * 1e-12 {
        let c = (lo + hi) / 2.0;
        let half = if c == 0.0 { 1.0 } else { c.abs() * 0.05 };
        return Some((c - half, c + half));
    }
    Some((lo - span * pad, hi + span * pad))
}

/// Keep at most the first, min-y, max-y and last point (in input order) of
/// each run of consecutive points that fall into the same pixel column of
/// `x_range` split into `columns`. Non-finite points are kept as a single
/// `(NaN, NaN)` gap marker so the line stays broken there.
fn decimate(points: &[(f64, f64)], x_range: (f64, f64), columns: usize) -> Vec<(f64, f64)> {
    let columns = columns.max(1);
    let scale = columns as f64 / (x_range.1 - x_range.0);
    let mut out = Vec::with_capacity(POINTS_PER_COLUMN * columns + 16);
    // (column, first, min, max, last) as indices into `points`.
    let mut bucket: Option<(i64, usize, usize, usize, usize)> = None;
    let flush = |b: Option<(i64, usize, usize, usize, usize)>, out: &mut Vec<(f64, f64)>| {
        if let Some((_, first, min, max, last)) = b {
            let mut idx = [first, min, max, last];
            idx.sort_unstable();
            let mut prev = None;
            for i in idx {
                if prev != Some(i) {
                    out.push(points[i]);
                    prev = Some(i);
                }
            }
        }
    };
    for (i, &(x, y)) in points.iter().enumerate() {
        if !(x.is_finite() && y.is_finite()) {
            flush(bucket.take(), &mut out);
            if out.last().is_some_and(|p: &(f64, f64)| !p.0.is_nan()) {
                out.push((f64::NAN, f64::NAN));
            }
            continue;
        }
        // Saturating float->int cast: far-away points just get their own
        // out-of-range bucket and are clipped later.
        let col = ((x - x_range.0) * scale).floor() as i64;
        match &mut bucket {
            Some((c, _, min, max, last)) if *c == col => {
                if y < points[*min].1 {
                    *min = i;
                }
                if y > points[*max].1 {
                    *max = i;
                }
                *last = i;
            }
            _ => {
                flush(bucket.take(), &mut out);
                bucket = Some((col, i, i, i, i));
            }
        }
    }
    flush(bucket, &mut out);
    out
}

/// Split at non-finite points, then clip every segment to the rectangle
/// `x` × `y`; returns runs of consecutive visible points. A run of one point
/// is an isolated sample (drawn as a dot so it does not vanish).
fn split_and_clip(points: &[(f64, f64)], x: (f64, f64), y: (f64, f64)) -> Vec<Vec<(f64, f64)>> {
    let inside = |p: (f64, f64)| p.0 >= x.0 && p.0 <= x.1 && p.1 >= y.0 && p.1 <= y.1;
    let mut runs = Vec::new();
    for seg in points.split(|p| !(p.0.is_finite() && p.1.is_finite())) {
        match seg {
            [] => {}
            [p] => {
                if inside(*p) {
                    runs.push(vec![*p]);
                }
            }
            _ => {
                let mut run: Vec<(f64, f64)> = Vec::new();
                for w in seg.windows(2) {
                    match clip_segment(w[0], w[1], x, y) {
                        None => {
                            if run.len() > 1 {
                                runs.push(std::mem::take(&mut run));
                            }
                            run.clear();
                        }
                        Some((a, b)) => {
                            if run.last() != Some(&a) {
                                if run.len() > 1 {
                                    runs.push(std::mem::take(&mut run));
                                }
                                run.clear();
                                run.push(a);
                            }
                            run.push(b);
                            if b != w[1] {
                                // Left the rectangle: the run ends here.
                                runs.push(std::mem::take(&mut run));
                            }
                        }
                    }
                }
                if run.len() > 1 {
                    runs.push(run);
                }
            }
        }
    }
    runs
}

/// Liang–Barsky: the part of segment `a`–`b` inside `x` × `y`, if any.
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    x: (f64, f64),
    y: (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - x.0),
        (dx, x.1 - a.0),
        (-dy, a.1 - y.0),
        (dy, y.1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    // Return the original endpoints when unclipped so callers can detect
    // continuity with exact comparisons.
    let at = |t: f64, end: (f64, f64)| {
        if t == 0.0 {
            a
        } else if t == 1.0 {
            end
        } else {
            (a.0 + t * dx, a.1 + t * dy)
        }
    };
    Some((at(t0, b), at(t1, b)))
}

/// Number of decimals that tick labels need on an axis of `span` with at
/// most `max_ticks` ticks: plotters' tick step is a 1/2/5 × 10^k value no
/// smaller than `span / max_ticks`.
fn tick_decimals(span: f64, max_ticks: usize) -> usize {
    let step = span / max_ticks as f64;
    (-step.log10().floor()).clamp(0.0, 12.0) as usize
}

/// Tick label: fixed decimals with trailing zeros trimmed ("2.50" -> "2.5",
/// "10.0" -> "10"), and no "-0".
fn format_tick(v: f64, decimals: usize) -> String {
    let mut s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.truncate(s.trim_end_matches('0').trim_end_matches('.').len());
    }
    if s == "-0" { "0".to_string() } else { s }
}

fn font(px: u32) -> FontDesc<'static> {
    (FONT_FAMILY, px).into_font()
}

fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    figure: &Figure,
    panels: &[PreparedPanel],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (width, _) = root.dim_in_pixel();
    let strip = figure.title_strip_px();
    let (title_area, body) = root.split_vertically(strip);
    if strip > 0 {
        let style = TextStyle::from(font(FIGURE_TITLE_PX))
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Center));
        title_area.draw_text(&figure.title, &style, (width as i32 / 2, strip as i32 / 2))?;
    }
    // One y label area width for all panels, so the plot areas line up and
    // a shared time axis reads straight down the stack.
    let mut y_area = 0;
    for p in panels {
        y_area = y_area.max(y_label_area_px(root, p.y)?);
    }
    for (area, panel) in body.split_evenly((panels.len(), 1)).iter().zip(panels) {
        draw_panel(area, panel, y_area)?;
    }
    Ok(())
}

/// The chart type of every panel: f64 data on both axes.
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Build the chart frame for `area` (draws nothing until the mesh is drawn).
fn build_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    y_label_area: u32,
) -> Result<Chart<'a, DB>, DrawingAreaErrorKind<DB::ErrorType>> {
    ChartBuilder::on(area)
        .margin_top(8)
        .margin_bottom(6)
        .margin_left(10)
        // Room for an x tick label centred on the right edge.
        .margin_right(36)
        .x_label_area_size(X_LABEL_AREA_PX)
        .y_label_area_size(y_label_area)
        .build_cartesian_2d(x0..x1, y0..y1)
}

/// Width of the y label area that fits the widest tick label of `y` (the
/// ends and the middle are the longest candidates) plus the rotated axis
/// description, so labels are neither clipped nor far from that text.
fn y_label_area_px<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    (y0, y1): (f64, f64),
) -> Result<u32, DrawingAreaErrorKind<DB::ErrorType>> {
    let y_dec = tick_decimals(y1 - y0, MAX_Y_TICKS);
    let tick_style = TextStyle::from(font(TICK_LABEL_PX));
    let mut tick_w = 0;
    for v in [y0, y1, (y0 + y1) / 2.0] {
        let (w, _) = area.estimate_text_size(&format_tick(v, y_dec), &tick_style)?;
        tick_w = tick_w.max(w);
    }
    Ok(tick_w + AXIS_DESC_PX + 24)
}

/// Pixel size (w, h) of plotters' legend box for `labels`, mirroring its
/// layout: rows 1.25 font sizes apart, swatch area plus margin on each side.
fn legend_box_px<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    labels: &[&str],
) -> Result<(i32, i32), DrawingAreaErrorKind<DB::ErrorType>> {
    let style = TextStyle::from(font(LEGEND_PX));
    let mut w = 0;
    for l in labels {
        w = w.max(area.estimate_text_size(l, &style)?.0 as i32);
    }
    let rows = labels.len().saturating_sub(1) as f64 * f64::from(LEGEND_PX) * 1.25
        + f64::from(LEGEND_PX) / 1.24;
    let m = 2 * LEGEND_MARGIN_PX as i32;
    Ok((w + LEGEND_SWATCH_AREA_PX as i32 + m, rows.ceil() as i32 + m))
}

/// New top of an automatic y range so that no point lies under the legend
/// box in the upper right: the box covers the top `legend.1` pixels of the
/// rightmost `legend.0` pixels of a `plot` area of that size (plus the 5 px
/// plotters offset and a small gap). Returns `y.1` when nothing collides or
/// the legend is too tall for headroom to help.
fn legend_headroom(
    runs: &[Vec<Vec<(f64, f64)>>],
    x: (f64, f64),
    y: (f64, f64),
    plot: (u32, u32),
    legend: (i32, i32),
) -> f64 {
    const GAP_PX: f64 = 5.0 + 6.0;
    let (w, h) = (f64::from(plot.0.max(1)), f64::from(plot.1.max(1)));
    let x_left = x.1 - (f64::from(legend.0) + GAP_PX) / w * (x.1 - x.0);
    let f = (f64::from(legend.1) + GAP_PX) / h;
    if f >= 0.5 {
        return y.1;
    }
    let top = runs
        .iter()
        .flatten()
        .flatten()
        .filter(|p| p.0 >= x_left)
        .map(|p| p.1)
        .fold(f64::NEG_INFINITY, f64::max);
    let bottom = y.1 - f * (y.1 - y.0);
    if top <= bottom {
        y.1
    } else {
        (top - f * y.0) / (1.0 - f)
    }
}

/// Cut a pixel polyline into dashes `on` px long with `off` px gaps,
/// measured along the path so the pattern flows across vertices instead of
/// restarting at every (possibly sub-pixel-spaced) sample.
fn dash_pieces(pts: &[(i32, i32)], on: f64, off: f64) -> Vec<Vec<(i32, i32)>> {
    let to_f = |p: (i32, i32)| (f64::from(p.0), f64::from(p.1));
    let to_i = |p: (f64, f64)| (p.0.round() as i32, p.1.round() as i32);
    let mut out = Vec::new();
    let Some(&first) = pts.first() else {
        return out;
    };
    let (mut solid, mut left) = (true, on);
    let mut cur = vec![first];
    for w in pts.windows(2) {
        let (mut pos, b) = (to_f(w[0]), to_f(w[1]));
        let mut len = (b.0 - pos.0).hypot(b.1 - pos.1);
        while len > 1e-9 {
            let step = left.min(len);
            let t = step / len;
            pos = (pos.0 + (b.0 - pos.0) * t, pos.1 + (b.1 - pos.1) * t);
            len -= step;
            left -= step;
            if solid && cur.last() != Some(&to_i(pos)) {
                cur.push(to_i(pos));
            }
            if left <= 1e-9 {
                if solid {
                    out.push(std::mem::take(&mut cur));
                } else {
                    cur = vec![to_i(pos)];
                }
                solid = !solid;
                left = if solid { on } else { off };
            }
        }
    }
    if solid && cur.len() > 1 {
        out.push(cur);
    }
    out
}

/// Pixel offsets stamped to widen an anti-aliased 1 px line to `width`.
/// plotters polygonizes paths wider than 1 px with miter joins, which on
/// noisy or min/max-decimated data (sharp zigzags) leaves holes and spikes;
/// stamping 1 px strokes has neither problem.
fn brush(width: u32) -> &'static [(i32, i32)] {
    match width {
        0 | 1 => &[(0, 0)],
        2 => &[(0, 0), (1, 0), (0, 1), (1, 1)],
        _ => &[(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)],
    }
}

/// Legend rows in drawing order: one per distinct non-empty line label
/// (runs sharing a label, or unlabelled runs, must not flood the legend),
/// then the bands. Lines with nothing visible (`visible[i]` false) get no
/// entry: the legend must not claim a series the plot does not show.
/// Items: (label, line index or None for the bands).
fn legend_entries<'a>(panel: &'a Panel, visible: &[bool]) -> Vec<(&'a str, Option<usize>)> {
    let mut out: Vec<(&str, Option<usize>)> = Vec::new();
    for i in draw_order(panel) {
        let l = panel.lines[i].label.as_str();
        if !l.is_empty() && visible[i] && !out.iter().any(|e| e.0 == l) {
            out.push((l, Some(i)));
        }
    }
    if let Some(l) = panel.band_label.as_deref()
        && !l.is_empty()
        && !panel.bands.is_empty()
    {
        out.push((l, None));
    }
    out
}

/// Faint lines first (they are context, drawn underneath), then solid
/// lines, then dashed ones (a dashed setpoint under a noisy measurement would
/// vanish, while its gaps let the solid line show through); each group in
/// the caller's order.
fn draw_order(panel: &Panel) -> impl Iterator<Item = usize> + '_ {
    let rank = |l: &Line| match (l.faint, l.dashed) {
        (true, _) => 0,
        (false, false) => 1,
        (false, true) => 2,
    };
    (0..3).flat_map(move |r| (0..panel.lines.len()).filter(move |&i| rank(&panel.lines[i]) == r))
}

fn line_style(line: &Line) -> (RGBAColor, u32) {
    if line.faint {
        (line.color.to_plotters().mix(FAINT_ALPHA), FAINT_LINE_PX)
    } else {
        (line.color.to_plotters().mix(1.0), LINE_PX)
    }
}

/// One panel: its caption, the chart frame and mesh, the bands, the lines,
/// the "no data" note and the legend, in that order (see the module note).
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    prep: &PreparedPanel,
    y_label_area: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let panel = prep.panel;
    let area = draw_caption(area, &panel.title)?;

    let visible: Vec<bool> = prep.runs.iter().map(|r| !r.is_empty()).collect();
    let entries = legend_entries(panel, &visible);
    let (x0, x1) = prep.x;
    let (y0, mut y1) = prep.y;
    if panel.y_range.is_none() && prep.has_data && !entries.is_empty() {
        let labels: Vec<&str> = entries.iter().map(|e| e.0).collect();
        let legend = legend_box_px(&area, &labels)?;
        let dims = build_chart(&area, prep.x, prep.y, y_label_area)?
            .plotting_area()
            .dim_in_pixel();
        y1 = legend_headroom(&prep.runs, prep.x, prep.y, dims, legend);
    }

    let mut chart = build_chart(&area, (x0, x1), (y0, y1), y_label_area)?;
    draw_mesh(&mut chart, panel, (x0, x1), (y0, y1))?;

    // Bands first so every line is drawn over them.
    let band_fill = panel.band_color.to_plotters().mix(BAND_ALPHA).filled();
    chart.draw_series(panel.bands.iter().filter_map(|b| {
        let (lo, hi) = (b.start.min(b.end), b.start.max(b.end));
        let (lo, hi) = (lo.max(x0), hi.min(x1));
        (lo < hi).then(|| Rectangle::new([(lo, y0), (hi, y1)], band_fill))
    }))?;

    draw_intervals(&chart, panel, (x0, x1), (y0, y1))?;
    draw_lines(&chart, prep)?;

    if !prep.has_data {
        let style = TextStyle::from(font(NO_DATA_PX))
            .color(&RGBColor(0x77, 0x77, 0x77))
            .pos(Pos::new(HPos::Center, VPos::Center));
        chart.plotting_area().draw(&Text::new(
            "no data",
            ((x0 + x1) / 2.0, (y0 + y1) / 2.0),
            style,
        ))?;
    }

    if entries.is_empty() {
        return Ok(());
    }
    draw_legend(&mut chart, panel, &entries, band_fill)
}

/// Each line's interval as a translucent polygon per run of finite points, clamped to the
/// panel's ranges (a band that leaves the panel is cut at its edge).
fn draw_intervals<DB: DrawingBackend>(
    chart: &Chart<'_, DB>,
    panel: &Panel,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    for line in &panel.lines {
        let fill = line.color.to_plotters().mix(BAND_ALPHA).filled();
        let finite = |p: &(f64, f64, f64)| p.0.is_finite() && p.1.is_finite() && p.2.is_finite();
        for run in line.interval.split(|p| !finite(p)) {
            if run.len() < 2 {
                continue;
            }
            let clamp = |x: f64, y: f64| (x.clamp(x0, x1), y.clamp(y0, y1));
            let polygon: Vec<(f64, f64)> = run
                .iter()
                .map(|&(x, _, hi)| clamp(x, hi))
                .chain(run.iter().rev().map(|&(x, lo, _)| clamp(x, lo)))
                .collect();
            chart.plotting_area().draw(&Polygon::new(polygon, fill))?;
        }
    }
    Ok(())
}

/// Draws a non-empty panel title in a strip at the top of `area` and
/// returns the rest. The caption is drawn by hand rather than by
/// ChartBuilder::caption so that the chart can be built twice (to measure
/// the plot area for the legend headroom) without drawing the title twice.
fn draw_caption<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<DrawingArea<DB, Shift>, DrawingAreaErrorKind<DB::ErrorType>> {
    if title.is_empty() {
        return Ok(area.clone());
    }
    let (caption, rest) = area.split_vertically(PANEL_CAPTION_STRIP_PX);
    let style = TextStyle::from(font(PANEL_TITLE_PX))
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Center));
    let (w, h) = caption.dim_in_pixel();
    caption.draw_text(title, &style, (w as i32 / 2, h as i32 / 2 + 4))?;
    Ok(rest)
}

/// The axes, their descriptions, tick labels and the major grid.
fn draw_mesh<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    panel: &Panel,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let x_dec = tick_decimals(x1 - x0, MAX_X_TICKS);
    let y_dec = tick_decimals(y1 - y0, MAX_Y_TICKS);
    let x_fmt = |v: &f64| format_tick(*v, x_dec);
    let y_fmt = |v: &f64| format_tick(*v, y_dec);
    chart
        .configure_mesh()
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .axis_desc_style(font(AXIS_DESC_PX))
        .label_style(font(TICK_LABEL_PX))
        .x_labels(MAX_X_TICKS)
        .y_labels(MAX_Y_TICKS)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .bold_line_style(RGBColor(0xE0, 0xE0, 0xE0))
        // Major grid only: a minor grid made dense data hard to read.
        .light_line_style(TRANSPARENT)
        .axis_style(RGBColor(0x55, 0x55, 0x55))
        .draw()
}

/// The panel's lines in [`draw_order`], drawn in pixel space on the bare
/// plot area (see `brush`): dashed lines cut by [`dash_pieces`], isolated
/// samples as dots.
fn draw_lines<DB: DrawingBackend>(
    chart: &Chart<'_, DB>,
    prep: &PreparedPanel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let panel = prep.panel;
    let plot = chart.plotting_area().strip_coord_spec();
    let base = plot.get_base_pixel();
    let to_px = |p: &(f64, f64)| {
        let b = chart.backend_coord(p);
        (b.0 - base.0, b.1 - base.1)
    };
    for i in draw_order(panel) {
        let line = &panel.lines[i];
        let (color, width) = line_style(line);
        let thin = ShapeStyle {
            color,
            filled: false,
            stroke_width: 1,
        };
        for run in &prep.runs[i] {
            let mut px: Vec<(i32, i32)> = run.iter().map(to_px).collect();
            px.dedup();
            if run.len() == 1 {
                // An isolated sample between gaps: a dot, or it would vanish.
                plot.draw(&Circle::new(px[0], width + 1, color.filled()))?;
                continue;
            }
            let pieces = if line.dashed {
                dash_pieces(&px, DASH_ON_PX, DASH_OFF_PX)
            } else {
                vec![px]
            };
            for piece in &pieces {
                for &(dx, dy) in brush(width) {
                    let shifted: Vec<_> = piece.iter().map(|p| (p.0 + dx, p.1 + dy)).collect();
                    plot.draw(&PathElement::new(shifted, thin))?;
                }
            }
        }
    }
    Ok(())
}

/// The legend box in the upper right, one row per [`legend_entries`] item:
/// a line swatch (dashed lines with a gap) or the band colour.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    panel: &Panel,
    entries: &[(&str, Option<usize>)],
    band_fill: ShapeStyle,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    // The legend is built from series annotations; empty series carry them
    // because the lines themselves were drawn outside the series API.
    for &(label, line) in entries {
        let anno = chart.draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())?;
        anno.label(label);
        match line {
            Some(i) => {
                let (mut color, _) = line_style(&panel.lines[i]);
                // Bolder than the faint line itself, or a 0.3-alpha 1 px
                // swatch is barely visible in the legend.
                color.3 = color.3.max(0.6);
                let swatch = ShapeStyle {
                    color,
                    filled: false,
                    stroke_width: LINE_PX,
                };
                let (gap_l, gap_r) = if panel.lines[i].dashed {
                    (10, 17)
                } else {
                    (14, 14)
                };
                anno.legend(move |(x, y)| {
                    let seg = |a: i32, b: i32| PathElement::new(vec![(a, 0), (b, 0)], swatch);
                    // Same element type either way: solid is two halves.
                    EmptyElement::at((x, y)) + seg(0, gap_l) + seg(gap_r, 28)
                });
            }
            None => {
                anno.legend(move |(x, y)| Rectangle::new([(x, y - 8), (x + 28, y + 8)], band_fill));
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .margin(LEGEND_MARGIN_PX)
        .legend_area_size(LEGEND_SWATCH_AREA_PX)
        .label_font(font(LEGEND_PX))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(0xAA, 0xAA, 0xAA))
        .draw()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png_size(path: &Path) -> (u32, u32) {
        let bytes = std::fs::read(path).expect("read png");
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
        assert_eq!(&bytes[12..16], b"IHDR");
        let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
        (be(&bytes[16..20]), be(&bytes[20..24]))
    }

    fn sample_figure() -> Figure {
        let t: Vec<f64> = (0..600).map(|i| f64::from(i) * 0.1).collect();
        let mut top = Panel::new("error", "time [s]", "error [m]")
            .band(10.0, 14.0)
            .band(40.0, 70.0) // extends past the data: must be clipped
            .band_label("tracking lost");
        for k in 0..10 {
            let pts = t
                .iter()
                .map(|&x| (x, (x * 0.2 + f64::from(k)).sin() * 0.1))
                .collect();
            top = top.line(Line::new("", pts, Rgb::GREY).faint());
        }
        let mut with_gap: Vec<(f64, f64)> = t.iter().map(|&x| (x, 0.02 * x)).collect();
        with_gap[200].1 = f64::NAN;
        top = top.line(Line::new("ours", with_gap, Rgb::BLUE));
        let bottom = Panel::new("speed", "time [s]", "v [m/s]")
            .line(
                Line::new(
                    "setpoint",
                    t.iter().map(|&x| (x, 1.0)).collect(),
                    Rgb::BLACK,
                )
                .dashed(),
            )
            .line(Line::new(
                "measured",
                t.iter().map(|&x| (x, 1.0 - (-x).exp())).collect(),
                Rgb::ORANGE,
            ));
        Figure::new("test figure").panel(top).panel(bottom)
    }

    #[test]
    fn renders_png_of_expected_size() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fig.png");
        let mut fig = sample_figure();
        fig.width_px = 900;
        fig.panel_height_px = 300;
        render_png(&fig, &path).unwrap();
        assert_eq!(png_size(&path), (900, 2 * 300 + FIGURE_TITLE_STRIP_PX));
    }

    #[test]
    fn default_size_and_empty_panel_render() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.png");
        let nan_only = Line::new("x", vec![(f64::NAN, 1.0), (2.0, f64::INFINITY)], Rgb::BLUE);
        let fig = Figure::new("").panel(Panel::new("nothing", "t", "y").line(nan_only));
        render_png(&fig, &path).unwrap();
        assert_eq!(png_size(&path), (1600, 450));
    }

    #[test]
    fn empty_figure_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let err = render_png(&Figure::new("nothing here"), &dir.path().join("x.png")).unwrap_err();
        assert!(matches!(err, PlotError::NoPanels { .. }), "{err:?}");
        assert_eq!(err.to_string(), "figure \"nothing here\" has no panels");
        assert!(!dir.path().join("x.png").exists());
    }

    #[test]
    fn bad_inputs_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.png");
        let fig = Figure::new("f").panel(Panel::new("p", "x", "y").y_range(1.0, 1.0));
        let err = render_png(&fig, &path).unwrap_err();
        assert!(
            matches!(err, PlotError::BadRange { axis: "y", .. }),
            "{err:?}"
        );
        assert!(err.to_string().contains("bad.png"), "{err}");

        let mut fig = Figure::new("f").panel(Panel::new("p", "x", "y"));
        fig.width_px = 10;
        assert!(matches!(
            render_png(&fig, &path),
            Err(PlotError::BadSize { .. })
        ));

        let fig = Figure::new("f").panel(Panel::new("p", "x", "y"));
        let missing = dir.path().join("no-such-dir").join("a.png");
        let err = render_png(&fig, &missing).unwrap_err();
        assert!(matches!(err, PlotError::Draw { .. }), "{err:?}");
        assert!(
            err.to_string()
                .starts_with(&format!("{}: cannot draw", missing.display()))
        );
    }

    /// Draw into memory and return the RGB buffer, to inspect pixels.
    fn render_rgb(fig: &Figure) -> Vec<u8> {
        let (w, h) = fig.size_px().unwrap();
        let prepared: Vec<_> = fig
            .panels
            .iter()
            .map(|p| prepare_panel(p, w, Path::new("mem")).unwrap())
            .collect();
        register_font_once().unwrap();
        let mut buf = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            draw_figure(&root, fig, &prepared).unwrap();
            root.present().unwrap();
        }
        buf
    }

    #[test]
    fn nan_is_a_gap_not_zero() {
        // y = 1 everywhere except a NaN run in the middle; y range [-1, 2]
        // puts a would-be "NaN as 0" segment well away from the line.
        let mut pts: Vec<(f64, f64)> = (0..=100).map(|i| (f64::from(i), 1.0)).collect();
        for p in &mut pts[40..=60] {
            p.1 = f64::NAN;
        }
        let panel = Panel::new("", "", "")
            .line(Line::new("", pts, Rgb::VERMILLION))
            .y_range(-1.0, 2.0);
        let mut fig = Figure::new("").panel(panel);
        fig.width_px = 600;
        fig.panel_height_px = 300;
        let buf = render_rgb(&fig);
        let is_line = |px: &[u8]| px == [0xD5, 0x5E, 0x00];
        // Per pixel column, whether the line colour appears anywhere in it.
        let cols: Vec<bool> = (0..600usize)
            .map(|x| (0..300usize).any(|y| is_line(&buf[(y * 600 + x) * 3..][..3])))
            .collect();
        let first = cols.iter().position(|&c| c).expect("line drawn");
        let last = cols.iter().rposition(|&c| c).unwrap();
        let span = (last - first) as f64;
        // Data 0..100 maps onto first..last; 45..55 must be empty.
        let gap = (first + (span * 0.45) as usize)..(first + (span * 0.55) as usize);
        assert!(
            cols[gap.clone()].iter().all(|&c| !c),
            "line drawn inside the gap {gap:?}"
        );
        assert!(cols[first + (span * 0.2) as usize] && cols[first + (span * 0.8) as usize]);
    }

    #[test]
    fn decimation_keeps_min_max_per_column_and_gaps() {
        // 10 columns over [0, 10), 100 points each, with a spike in column 3
        // and a NaN run in column 7.
        let mut pts: Vec<(f64, f64)> = (0..1000)
            .map(|i| {
                let x = f64::from(i) * 0.01;
                (x, (x * 37.0).sin())
            })
            .collect();
        pts[350].1 = 5.0;
        pts[351].1 = -5.0;
        for p in &mut pts[720..730] {
            p.1 = f64::NAN;
        }
        let out = decimate(&pts, (0.0, 10.0), 10);
        assert!(out.len() <= 4 * 11 + 2, "not reduced: {}", out.len());
        // Exactly one gap marker, between the points before and after it.
        let gaps: Vec<usize> = out
            .iter()
            .enumerate()
            .filter(|(_, p)| p.1.is_nan())
            .map(|(i, _)| i)
            .collect();
        assert_eq!(gaps.len(), 1, "{out:?}");
        assert!(out[gaps[0] - 1].0 < 7.2 && out[gaps[0] + 1].0 >= 7.3);
        // Every column's finite min and max survive.
        for c in 0..10 {
            let in_col = |p: &&(f64, f64)| p.1.is_finite() && (p.0.floor() as i64) == c;
            let ys = |v: &[(f64, f64)]| v.iter().filter(in_col).map(|p| p.1).collect::<Vec<_>>();
            let (orig, kept) = (ys(&pts), ys(&out));
            let max = |v: &[f64]| v.iter().copied().fold(f64::MIN, f64::max);
            let min = |v: &[f64]| v.iter().copied().fold(f64::MAX, f64::min);
            assert_eq!(max(&orig), max(&kept), "max of column {c}");
            assert_eq!(min(&orig), min(&kept), "min of column {c}");
        }
        assert!(out.contains(&pts[350]) && out.contains(&pts[351]));
        // Order is preserved (x increasing apart from the gap marker).
        let xs: Vec<f64> = out.iter().map(|p| p.0).filter(|x| x.is_finite()).collect();
        assert!(xs.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn large_series_renders_quickly_enough() {
        let pts: Vec<(f64, f64)> = (0..200_000)
            .map(|i| (f64::from(i) * 1e-3, (f64::from(i) * 1e-2).sin()))
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.png");
        let fig = Figure::new("big").panel(Panel::new("p", "t", "y").line(Line::new(
            "s",
            pts,
            Rgb::BLUE,
        )));
        let prepared = prepare_panel(&fig.panels[0], 1600, &path).unwrap();
        let kept: usize = prepared.runs[0].iter().map(Vec::len).sum();
        assert!(kept <= 4 * 1601, "decimation not applied: {kept} points");
        render_png(&fig, &path).unwrap();
    }

    #[test]
    fn auto_range_ignores_non_finite_and_widens_constants() {
        let r = auto_range(
            [1.0, f64::NAN, 3.0, f64::INFINITY, f64::NEG_INFINITY].into_iter(),
            0.05,
        );
        let (lo, hi) = r.unwrap();
        assert!(
            (lo - 0.9).abs() < 1e-12 && (hi - 3.1).abs() < 1e-12,
            "{lo} {hi}"
        );

        let (lo, hi) = auto_range([5.0; 4].into_iter(), 0.05).unwrap();
        assert!(
            lo < 5.0 && hi > 5.0 && (hi - lo - 0.5).abs() < 1e-12,
            "{lo} {hi}"
        );
        let (lo, hi) = auto_range([0.0; 3].into_iter(), 0.05).unwrap();
        assert_eq!((lo, hi), (-1.0, 1.0));
        assert_eq!(auto_range([f64::NAN].into_iter(), 0.05), None);
    }

    #[test]
    fn clipping_cuts_at_the_frame() {
        let runs = split_and_clip(
            &[
                (-1.0, 0.5),
                (0.5, 0.5),
                (2.0, 0.5),
                (f64::NAN, 0.0),
                (0.2, 0.1),
                (0.3, 0.2),
            ],
            (0.0, 1.0),
            (0.0, 1.0),
        );
        assert_eq!(
            runs,
            vec![
                vec![(0.0, 0.5), (0.5, 0.5), (1.0, 0.5)],
                vec![(0.2, 0.1), (0.3, 0.2)]
            ]
        );
    }

    #[test]
    fn dashes_follow_the_path_across_vertices() {
        // An L-shaped path: 15 px right then 15 px down, dashes 10 on / 5 off.
        let pieces = dash_pieces(&[(0, 0), (15, 0), (15, 15)], 10.0, 5.0);
        assert_eq!(pieces, vec![vec![(0, 0), (10, 0)], vec![(15, 0), (15, 10)]]);
        assert!(dash_pieces(&[(3, 3)], 10.0, 5.0).is_empty());
    }

    #[test]
    fn legend_headroom_clears_the_legend_box() {
        // Plot 1000 x 400 px, y in [0, 1]; legend 200 x 100 px in the upper
        // right. A point at (0.95, 0.9) lies under it.
        let runs = vec![vec![vec![(0.0, 0.0), (0.95, 0.9)]]];
        let top = legend_headroom(&runs, (0.0, 1.0), (0.0, 1.0), (1000, 400), (200, 100));
        let f = (100.0 + 11.0) / 400.0;
        assert!(top > 1.0, "{top}");
        assert!(
            (top - f * top - 0.9).abs() < 1e-9,
            "legend bottom must sit at 0.9"
        );
        // A point left of the box needs no headroom.
        let runs = vec![vec![vec![(0.0, 0.0), (0.5, 0.99)]]];
        assert_eq!(
            legend_headroom(&runs, (0.0, 1.0), (0.0, 1.0), (1000, 400), (200, 100)),
            1.0
        );
    }

    #[test]
    fn legend_skips_empty_labels_duplicates_and_invisible_lines() {
        let mut p = Panel::new("p", "x", "y").band(1.0, 2.0).band_label("lost");
        for _ in 0..30 {
            p = p.line(Line::new("", vec![(0.0, 0.0), (1.0, 1.0)], Rgb::GREY).faint());
        }
        p = p.line(Line::new("runs", vec![(0.0, 0.0), (1.0, 1.0)], Rgb::GREY).faint());
        p = p.line(Line::new("runs", vec![(0.0, 0.0), (1.0, 1.0)], Rgb::GREY).faint());
        p = p.line(Line::new("cmd", vec![(0.0, 0.0), (1.0, 1.0)], Rgb::BLACK).dashed());
        p = p.line(Line::new("gone", vec![(0.0, f64::NAN)], Rgb::BLUE));
        p = p.line(Line::new("ours", vec![(0.0, 0.0), (1.0, 1.0)], Rgb::BLUE));
        let prep = prepare_panel(&p, 800, Path::new("t.png")).unwrap();
        let visible: Vec<bool> = prep.runs.iter().map(|r| !r.is_empty()).collect();
        let labels: Vec<&str> = legend_entries(&p, &visible).iter().map(|e| e.0).collect();
        assert_eq!(labels, ["runs", "ours", "cmd", "lost"]);
    }

    #[test]
    fn tick_labels_are_trimmed() {
        assert_eq!(format_tick(10.0, 1), "10");
        assert_eq!(format_tick(2.5, 2), "2.5");
        assert_eq!(format_tick(-0.0001, 2), "0");
        assert_eq!(tick_decimals(58.0, 12), 0);
        assert_eq!(tick_decimals(0.5, 8), 2);
    }
}
