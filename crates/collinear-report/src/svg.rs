//! A small SVG plotting module: linear axes with "nice" ticks, lines, markers, arrows, heat maps
//! with colour maps and colour bars. Everything is drawn as explicit SVG primitives (no
//! `<marker>` or `id`s), so any number of plots can sit in one HTML page without their
//! identifiers clashing, and the page needs no script to draw them.
//!
//! Data coordinates go through a [`LinearScale`] per axis; sensor plots pass a y domain that
//! grows downwards (v down, pixel (0, 0) at the centre of the top-left pixel).

use std::fmt::Write as _;

use crate::html::escape;

/// Maps a data interval `domain` linearly onto a screen interval `range` (either may be
/// decreasing: a y axis pointing up has range (bottom, top)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearScale {
    pub domain: (f64, f64),
    pub range: (f64, f64),
}

impl LinearScale {
    /// A scale; a degenerate or non-finite domain is widened to a unit interval around its
    /// start so that mapping never divides by zero.
    pub fn new(domain: (f64, f64), range: (f64, f64)) -> LinearScale {
        let (mut d0, mut d1) = domain;
        if !d0.is_finite() || !d1.is_finite() {
            (d0, d1) = (0.0, 1.0);
        }
        if (d1 - d0).abs() < f64::EPSILON * d0.abs().max(1.0) {
            (d0, d1) = (d0 - 0.5, d0 + 0.5);
        }
        LinearScale {
            domain: (d0, d1),
            range,
        }
    }

    /// Screen coordinate of data value `v`.
    pub fn map(&self, v: f64) -> f64 {
        let (d0, d1) = self.domain;
        let (r0, r1) = self.range;
        r0 + (v - d0) / (d1 - d0) * (r1 - r0)
    }

    /// Screen length of a data length `dv` (signed).
    pub fn map_length(&self, dv: f64) -> f64 {
        self.map(self.domain.0 + dv) - self.range.0
    }
}

/// Tick values covering [lo, hi]: multiples of a step of 1, 2, 2.5 or 5 times a power of ten,
/// the smallest such step that puts at most `max_ticks` ticks inside the interval; when that
/// leaves fewer than two, the next smaller step (two ticks are needed to read a scale).
/// Returns (ticks, step).
pub fn nice_ticks(lo: f64, hi: f64, max_ticks: usize) -> (Vec<f64>, f64) {
    let (lo, hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
    let span = hi - lo;
    if !span.is_finite() || span <= 0.0 || max_ticks < 2 {
        return (vec![lo], 1.0);
    }
    let magnitude = 10f64.powf((span / max_ticks as f64).log10().floor() - 1.0);
    let ticks_for = |step: f64| {
        let first = (lo / step - 1e-9).ceil() as i64;
        let last = (hi / step + 1e-9).floor() as i64;
        (first..=last)
            // -0 would print as "-0".
            .map(|k| if k == 0 { 0.0 } else { k as f64 * step })
            .collect::<Vec<f64>>()
    };
    let mut previous: Option<(Vec<f64>, f64)> = None;
    for decade in 0..4 {
        for m in [1.0, 2.0, 2.5, 5.0] {
            let step = m * magnitude * 10f64.powi(decade);
            let ticks = ticks_for(step);
            if ticks.len() <= max_ticks {
                if ticks.len() < 2 {
                    if let Some(p) = previous {
                        return p;
                    }
                }
                return (ticks, step);
            }
            previous = Some((ticks, step));
        }
    }
    previous.unwrap_or((vec![lo], 1.0))
}

/// A tick label: as many decimals as the step needs (0.25 needs two), no more.
pub fn format_tick(value: f64, step: f64) -> String {
    let decimals = if step > 0.0 && step.is_finite() {
        (0..=12)
            .find(|d| {
                let scaled = step * 10f64.powi(*d);
                (scaled - scaled.round()).abs() < 1e-6 * scaled.max(1.0)
            })
            .unwrap_or(12) as usize
    } else {
        0
    };
    if value.abs() >= 1e6 || (value != 0.0 && value.abs() < 1e-4 && decimals > 6) {
        return format!("{value:.1e}");
    }
    format!("{value:.decimals$}")
}

/// An RGB colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    /// `#rrggbb`.
    pub fn hex(&self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }
}

/// A colour map from [0, 1] to colours, piecewise linear between control colours.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ColourMap {
    /// Perceptually ordered dark blue -> green -> yellow (viridis' control points), for
    /// magnitudes.
    Viridis,
    /// Blue -> white -> red, for signed values such as correlations (0.5 is white).
    Diverging,
}

const VIRIDIS: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (71, 44, 122),
    (59, 81, 139),
    (44, 113, 142),
    (33, 144, 141),
    (39, 173, 129),
    (92, 200, 99),
    (170, 220, 50),
    (253, 231, 37),
];

const DIVERGING: [(u8, u8, u8); 5] = [
    (33, 102, 172),
    (146, 197, 222),
    (247, 247, 247),
    (244, 165, 130),
    (178, 24, 43),
];

impl ColourMap {
    /// Colour at `t` (clamped to [0, 1]; NaN gives the lowest colour).
    pub fn at(&self, t: f64) -> Rgb {
        let stops: &[(u8, u8, u8)] = match self {
            ColourMap::Viridis => &VIRIDIS,
            ColourMap::Diverging => &DIVERGING,
        };
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        let x = t * (stops.len() - 1) as f64;
        let i = (x.floor() as usize).min(stops.len() - 2);
        let f = x - i as f64;
        let lerp = |a: u8, b: u8| (f64::from(a) + f * (f64::from(b) - f64::from(a))).round() as u8;
        let (a, b) = (stops[i], stops[i + 1]);
        Rgb(lerp(a.0, b.0), lerp(a.1, b.1), lerp(a.2, b.2))
    }
}

/// How values map to colours: a colour map over [vmin, vmax], continuous or in `levels`
/// discrete bands (the contour-like look of a filled contour plot).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColourScale {
    pub map: ColourMap,
    pub vmin: f64,
    pub vmax: f64,
    /// `Some(n)`: n equal bands; `None`: continuous.
    pub levels: Option<usize>,
}

impl ColourScale {
    /// The scale over the finite values of `values` (a unit interval when there are none).
    pub fn over(map: ColourMap, values: impl IntoIterator<Item = f64>) -> ColourScale {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in values.into_iter().filter(|v| v.is_finite()) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if !lo.is_finite() {
            (lo, hi) = (0.0, 1.0);
        }
        if hi <= lo {
            hi = lo + 1.0;
        }
        ColourScale {
            map,
            vmin: lo,
            vmax: hi,
            levels: None,
        }
    }

    /// Position of `v` in [0, 1], quantised to the band centres when there are levels.
    pub fn fraction(&self, v: f64) -> f64 {
        let t = ((v - self.vmin) / (self.vmax - self.vmin)).clamp(0.0, 1.0);
        match self.levels {
            Some(n) if n > 0 => {
                let band = ((t * n as f64).floor() as usize).min(n - 1);
                (band as f64 + 0.5) / n as f64
            }
            _ => t,
        }
    }

    /// Colour of value `v`.
    pub fn colour(&self, v: f64) -> Rgb {
        self.map.at(self.fraction(v))
    }
}

/// Space around the plot area for tick labels, axis labels and a colour bar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Margins {
    pub left: f64,
    pub right: f64,
    pub top: f64,
    pub bottom: f64,
}

impl Default for Margins {
    fn default() -> Self {
        Margins {
            left: 64.0,
            right: 24.0,
            top: 16.0,
            bottom: 48.0,
        }
    }
}

/// One plot: a plot area with an x and a y scale, drawn into an SVG document.
#[derive(Clone, Debug)]
pub struct Plot {
    pub width: f64,
    pub height: f64,
    pub margins: Margins,
    pub x: LinearScale,
    pub y: LinearScale,
    body: String,
}

/// Rounds screen coordinates to 0.1 px: plenty for display, and it keeps the page small.
fn r(v: f64) -> String {
    let v = (v * 10.0).round() / 10.0;
    if v == 0.0 {
        "0".to_string()
    } else {
        format!("{v}")
    }
}

impl Plot {
    /// A plot of `width` x `height` screen pixels; the y axis points up (data `y_domain.0` at
    /// the bottom).
    pub fn new(
        width: f64,
        height: f64,
        margins: Margins,
        x_domain: (f64, f64),
        y_domain: (f64, f64),
    ) -> Plot {
        let x = LinearScale::new(x_domain, (margins.left, width - margins.right));
        let y = LinearScale::new(y_domain, (height - margins.bottom, margins.top));
        Plot {
            width,
            height,
            margins,
            x,
            y,
            body: String::new(),
        }
    }

    /// A plot of an image of `w` x `h` pixels: u right, v down, pixel (0, 0) at the centre of
    /// the top-left pixel, so the sensor spans [-0.5, w - 0.5] x [-0.5, h - 0.5]; the screen
    /// height follows from `width` and the sensor's aspect ratio.
    pub fn sensor(width: f64, margins: Margins, w: f64, h: f64) -> Plot {
        let inner_w = width - margins.left - margins.right;
        let inner_h = inner_w * h / w.max(1.0);
        let height = inner_h + margins.top + margins.bottom;
        let x = LinearScale::new((-0.5, w - 0.5), (margins.left, width - margins.right));
        let y = LinearScale::new((-0.5, h - 0.5), (margins.top, margins.top + inner_h));
        Plot {
            width,
            height,
            margins,
            x,
            y,
            body: String::new(),
        }
    }

    /// Screen point of data point (x, y).
    pub fn at(&self, x: f64, y: f64) -> (f64, f64) {
        (self.x.map(x), self.y.map(y))
    }

    /// Appends raw SVG (already escaped) to the plot body.
    pub fn raw(&mut self, svg: &str) {
        self.body.push_str(svg);
    }

    /// The plot area's frame, ticks, tick labels and axis labels.
    pub fn axes(&mut self, x_label: &str, y_label: &str) {
        self.draw_axes(x_label, Some(y_label));
    }

    /// The frame and the x axis only (for charts whose rows are labelled by name).
    pub fn x_axis_only(&mut self, x_label: &str) {
        self.draw_axes(x_label, None);
    }

    fn draw_axes(&mut self, x_label: &str, y_label: Option<&str>) {
        let (x0, x1) = (self.margins.left, self.width - self.margins.right);
        let (y0, y1) = (self.margins.top, self.height - self.margins.bottom);
        let _ = write!(
            self.body,
            "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#333\"/>",
            r(x0),
            r(y0),
            r(x1 - x0),
            r(y1 - y0)
        );
        let max_x = (((x1 - x0) / 70.0) as usize).clamp(2, 10);
        let (ticks, step) = nice_ticks(self.x.domain.0, self.x.domain.1, max_x);
        for t in ticks {
            let sx = self.x.map(t);
            let _ = write!(
                self.body,
                "<line x1=\"{0}\" y1=\"{1}\" x2=\"{0}\" y2=\"{2}\" stroke=\"#333\"/>\
                 <text x=\"{0}\" y=\"{3}\" text-anchor=\"middle\" font-size=\"11\">{4}</text>",
                r(sx),
                r(y1),
                r(y1 + 4.0),
                r(y1 + 16.0),
                format_tick(t, step)
            );
        }
        let Some(y_label) = y_label else {
            let _ = write!(
                self.body,
                "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\" font-size=\"12\">{}</text>",
                r((x0 + x1) / 2.0),
                r(self.height - 8.0),
                escape(x_label)
            );
            return;
        };
        let max_y = (((y1 - y0) / 40.0) as usize).clamp(2, 10);
        let (ticks, step) = nice_ticks(self.y.domain.0, self.y.domain.1, max_y);
        for t in ticks {
            let sy = self.y.map(t);
            let _ = write!(
                self.body,
                "<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\" stroke=\"#333\"/>\
                 <text x=\"{3}\" y=\"{4}\" text-anchor=\"end\" font-size=\"11\">{5}</text>",
                r(x0 - 4.0),
                r(sy),
                r(x0),
                r(x0 - 6.0),
                r(sy + 4.0),
                format_tick(t, step)
            );
        }
        let _ = write!(
            self.body,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\" font-size=\"12\">{}</text>\
             <text transform=\"translate({},{}) rotate(-90)\" text-anchor=\"middle\" \
             font-size=\"12\">{}</text>",
            r((x0 + x1) / 2.0),
            r(self.height - 8.0),
            escape(x_label),
            r(14.0),
            r((y0 + y1) / 2.0),
            escape(y_label)
        );
    }

    /// A polyline through the finite data points (a gap at every non-finite one).
    pub fn line(&mut self, points: &[(f64, f64)], colour: &str, width: f64, dashed: bool) {
        let dash = if dashed {
            " stroke-dasharray=\"5,4\""
        } else {
            ""
        };
        for run in points.split(|(x, y)| !(x.is_finite() && y.is_finite())) {
            if run.len() < 2 {
                continue;
            }
            let pts: Vec<String> = run
                .iter()
                .map(|&(x, y)| {
                    let (sx, sy) = self.at(x, y);
                    format!("{},{}", r(sx), r(sy))
                })
                .collect();
            let _ = write!(
                self.body,
                "<polyline points=\"{}\" fill=\"none\" stroke=\"{colour}\" \
                 stroke-width=\"{width}\"{dash}/>",
                pts.join(" ")
            );
        }
    }

    /// A filled polygon through data points (non-finite points are skipped).
    pub fn polygon(&mut self, points: &[(f64, f64)], fill: &str, opacity: f64) {
        let pts: Vec<String> = points
            .iter()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .map(|&(x, y)| {
                let (sx, sy) = self.at(x, y);
                format!("{},{}", r(sx), r(sy))
            })
            .collect();
        if pts.len() >= 3 {
            let _ = write!(
                self.body,
                "<polygon points=\"{}\" fill=\"{fill}\" fill-opacity=\"{opacity}\" \
                 stroke=\"none\"/>",
                pts.join(" ")
            );
        }
    }

    /// A dot of screen radius `radius` at a data point.
    pub fn circle(&mut self, x: f64, y: f64, radius: f64, fill: &str, stroke: &str) {
        if !(x.is_finite() && y.is_finite()) {
            return;
        }
        let (sx, sy) = self.at(x, y);
        let _ = write!(
            self.body,
            "<circle cx=\"{}\" cy=\"{}\" r=\"{radius}\" fill=\"{fill}\" stroke=\"{stroke}\"/>",
            r(sx),
            r(sy)
        );
    }

    /// A "+" of half-size `size` screen pixels at a data point.
    pub fn plus(&mut self, x: f64, y: f64, size: f64, colour: &str) {
        if !(x.is_finite() && y.is_finite()) {
            return;
        }
        let (sx, sy) = self.at(x, y);
        let _ = write!(
            self.body,
            "<path d=\"M{} {}H{}M{} {}V{}\" stroke=\"{colour}\" stroke-width=\"1.5\"/>",
            r(sx - size),
            r(sy),
            r(sx + size),
            r(sx),
            r(sy - size),
            r(sy + size)
        );
    }

    /// An arrow from data point (x, y) along the data vector (dx, dy) multiplied by `scale`
    /// (the vector's tip is at (x + scale dx, y + scale dy) in data units), with a head drawn
    /// as a small triangle.
    pub fn arrow(&mut self, x: f64, y: f64, dx: f64, dy: f64, scale: f64, colour: &str) {
        let (sx, sy) = self.at(x, y);
        let (ex, ey) = self.at(x + scale * dx, y + scale * dy);
        self.screen_arrow((sx, sy), (ex, ey), colour);
    }

    /// An arrow between two screen points.
    pub fn screen_arrow(&mut self, from: (f64, f64), to: (f64, f64), colour: &str) {
        let (sx, sy) = from;
        let (ex, ey) = to;
        if ![sx, sy, ex, ey].iter().all(|v| v.is_finite()) {
            return;
        }
        let (vx, vy) = (ex - sx, ey - sy);
        let len = (vx * vx + vy * vy).sqrt();
        if len < 0.05 {
            return;
        }
        let head = (len * 0.35).min(5.0);
        let (ux, uy) = (vx / len, vy / len);
        let (bx, by) = (ex - ux * head, ey - uy * head);
        let (px, py) = (-uy * head * 0.5, ux * head * 0.5);
        let _ = write!(
            self.body,
            "<path d=\"M{} {}L{} {}\" stroke=\"{colour}\" stroke-width=\"1\"/>\
             <path d=\"M{} {}L{} {}L{} {}Z\" fill=\"{colour}\"/>",
            r(sx),
            r(sy),
            r(bx),
            r(by),
            r(ex),
            r(ey),
            r(bx + px),
            r(by + py),
            r(bx - px),
            r(by - py)
        );
    }

    /// A data-space rectangle [x0, x1] x [y0, y1] filled with `fill`.
    pub fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, fill: &str, stroke: &str) {
        let (ax, ay) = self.at(x0, y0);
        let (bx, by) = self.at(x1, y1);
        if ![ax, ay, bx, by].iter().all(|v| v.is_finite()) {
            return;
        }
        let _ = write!(
            self.body,
            "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"{fill}\" \
             stroke=\"{stroke}\"/>",
            r(ax.min(bx)),
            r(ay.min(by)),
            r((bx - ax).abs()),
            r((by - ay).abs())
        );
    }

    /// Text at a data point (escaped here).
    pub fn text(&mut self, x: f64, y: f64, text: &str, size: f64, anchor: &str, fill: &str) {
        let (sx, sy) = self.at(x, y);
        self.screen_text(sx, sy, text, size, anchor, fill);
    }

    /// Text at a screen point (escaped here).
    pub fn screen_text(
        &mut self,
        sx: f64,
        sy: f64,
        text: &str,
        size: f64,
        anchor: &str,
        fill: &str,
    ) {
        if !(sx.is_finite() && sy.is_finite()) {
            return;
        }
        let _ = write!(
            self.body,
            "<text x=\"{}\" y=\"{}\" font-size=\"{size}\" text-anchor=\"{anchor}\" \
             fill=\"{fill}\">{}</text>",
            r(sx),
            r(sy),
            escape(text)
        );
    }

    /// A heat map of a `cols` x `rows` grid of cells over the data rectangle
    /// [x0, x1] x [y0, y1] (row 0 at y0); `None` cells are left unpainted.
    pub fn heatmap(
        &mut self,
        cols: usize,
        rows: usize,
        values: &[Option<f64>],
        extent: ((f64, f64), (f64, f64)),
        scale: &ColourScale,
    ) {
        let ((x0, x1), (y0, y1)) = extent;
        if cols == 0 || rows == 0 {
            return;
        }
        let (cw, ch) = ((x1 - x0) / cols as f64, (y1 - y0) / rows as f64);
        for j in 0..rows {
            for i in 0..cols {
                let Some(Some(v)) = values.get(j * cols + i) else {
                    continue;
                };
                if !v.is_finite() {
                    continue;
                }
                let c = scale.colour(*v).hex();
                let (a, b) = (x0 + i as f64 * cw, y0 + j as f64 * ch);
                // A hairline of the same colour closes the anti-aliasing seams between cells.
                self.rect(a, b, a + cw, b + ch, &c, &c);
            }
        }
    }

    /// A vertical colour bar at the right of the plot area (the margin must leave room:
    /// [`Margins::right`] of about 80), with ticks and a label.
    pub fn colour_bar(&mut self, scale: &ColourScale, label: &str) {
        let x = self.width - self.margins.right + 14.0;
        let (top, bottom) = (self.margins.top, self.height - self.margins.bottom);
        let steps = match scale.levels {
            Some(n) if n > 0 => n,
            _ => 64,
        };
        let h = (bottom - top) / steps as f64;
        for k in 0..steps {
            let t = (k as f64 + 0.5) / steps as f64;
            let c = scale.map.at(t).hex();
            let y = bottom - (k as f64 + 1.0) * h;
            let _ = write!(
                self.body,
                "<rect x=\"{}\" y=\"{}\" width=\"14\" height=\"{}\" fill=\"{c}\" stroke=\"{c}\"/>",
                r(x),
                r(y),
                r(h)
            );
        }
        let _ = write!(
            self.body,
            "<rect x=\"{}\" y=\"{}\" width=\"14\" height=\"{}\" fill=\"none\" stroke=\"#333\"/>",
            r(x),
            r(top),
            r(bottom - top)
        );
        let bar = LinearScale::new((scale.vmin, scale.vmax), (bottom, top));
        let (ticks, step) = nice_ticks(scale.vmin, scale.vmax, 6);
        for t in ticks {
            let y = bar.map(t);
            let _ = write!(
                self.body,
                "<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\" stroke=\"#333\"/>\
                 <text x=\"{3}\" y=\"{4}\" font-size=\"10\">{5}</text>",
                r(x + 14.0),
                r(y),
                r(x + 18.0),
                r(x + 20.0),
                r(y + 3.5),
                format_tick(t, step)
            );
        }
        let _ = write!(
            self.body,
            "<text transform=\"translate({},{}) rotate(-90)\" text-anchor=\"middle\" \
             font-size=\"11\">{}</text>",
            r(self.width - 6.0),
            r((top + bottom) / 2.0),
            escape(label)
        );
    }

    /// The finished `<svg>` element (scales to the page width, keeps its aspect ratio).
    pub fn finish(self) -> String {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {} {}\" width=\"{}\" \
             height=\"{}\" font-family=\"sans-serif\" role=\"img\">{}</svg>",
            r(self.width),
            r(self.height),
            r(self.width),
            r(self.height),
            self.body
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Parses `svg` as XML: proves the markup is well-formed and escaped.
    fn parse(svg: &str) -> roxmltree::Document<'_> {
        roxmltree::Document::parse(svg).unwrap_or_else(|e| panic!("{e}\n{svg}"))
    }

    #[test]
    fn ticks_are_round_cover_the_interval_and_respect_the_count() {
        let (t, step) = nice_ticks(0.0, 1279.5, 8);
        assert_eq!(step, 200.0);
        assert_eq!(t, vec![0.0, 200.0, 400.0, 600.0, 800.0, 1000.0, 1200.0]);
        let (t, step) = nice_ticks(-0.013, 0.042, 6);
        // A step of 0.01 puts exactly six ticks in [-0.013, 0.042].
        assert_eq!(step, 0.01);
        assert_eq!(t.len(), 6);
        assert!((t[0] + 0.01).abs() < 1e-12 && (t[5] - 0.04).abs() < 1e-12);
        assert_eq!(nice_ticks(-0.013, 0.042, 5).1, 0.02);
        // Reversed bounds and many intervals: steps 1, 2, 2.5 or 5 x 10^k, never more ticks than asked.
        for (lo, hi, n) in [
            (3.7, -2.2, 5),
            (0.0, 7.3e-5, 4),
            (1e3, 1e3 + 3.0, 10),
            (0.1, 0.9, 3),
        ] {
            let (t, step) = nice_ticks(lo, hi, n);
            assert!(t.len() <= n && t.len() >= 2, "{lo} {hi} {n}: {t:?}");
            let mantissa = step / 10f64.powf(step.log10().floor());
            assert!(
                [1.0, 2.0, 2.5, 5.0]
                    .iter()
                    .any(|m| (mantissa - m).abs() < 1e-9),
                "{step}"
            );
            let (a, b) = (lo.min(hi), lo.max(hi));
            assert!(t.iter().all(|v| *v >= a - 1e-12 && *v <= b + 1e-12));
        }
        // Three ticks at most over [0.1, 0.9]: 0.5 would leave one, so 0.25.
        assert_eq!(nice_ticks(0.1, 0.9, 3), (vec![0.25, 0.5, 0.75], 0.25));
        // An empty interval gives one tick, no panic.
        assert_eq!(nice_ticks(2.0, 2.0, 5).0, vec![2.0]);
    }

    #[test]
    fn tick_labels_have_the_decimals_the_step_needs() {
        assert_eq!(format_tick(400.0, 200.0), "400");
        assert_eq!(format_tick(0.03, 0.01), "0.03");
        assert_eq!(format_tick(-0.5, 0.5), "-0.5");
        assert_eq!(format_tick(2.5e7, 5e6), "2.5e7");
        assert_eq!(format_tick(0.75, 0.25), "0.75");
        assert_eq!(format_tick(1.0, 0.25), "1.00");
    }

    #[test]
    fn scales_map_both_directions_and_survive_degenerate_domains() {
        let s = LinearScale::new((0.0, 10.0), (100.0, 0.0));
        assert_eq!(s.map(0.0), 100.0);
        assert_eq!(s.map(2.5), 75.0);
        assert_eq!(s.map_length(2.5), -25.0);
        let d = LinearScale::new((3.0, 3.0), (0.0, 10.0));
        assert!(d.map(3.0).is_finite());
        assert_eq!(d.map(3.0), 5.0);
    }

    #[test]
    fn colour_maps_hit_their_end_points_and_bands_quantise() {
        assert_eq!(ColourMap::Viridis.at(0.0), Rgb(68, 1, 84));
        assert_eq!(ColourMap::Viridis.at(1.0), Rgb(253, 231, 37));
        assert_eq!(ColourMap::Viridis.at(7.0), Rgb(253, 231, 37));
        assert_eq!(ColourMap::Viridis.at(f64::NAN), Rgb(68, 1, 84));
        assert_eq!(ColourMap::Diverging.at(0.5), Rgb(247, 247, 247));
        assert_eq!(Rgb(1, 171, 255).hex(), "#01abff");
        // Luminance-ish ordering: viridis gets brighter from 0 to 1.
        let lum = |c: Rgb| 0.3 * f64::from(c.0) + 0.59 * f64::from(c.1) + 0.11 * f64::from(c.2);
        let mut last = -1.0;
        for k in 0..=20 {
            let l = lum(ColourMap::Viridis.at(f64::from(k) / 20.0));
            assert!(l > last);
            last = l;
        }
        let s = ColourScale {
            map: ColourMap::Viridis,
            vmin: 0.0,
            vmax: 10.0,
            levels: Some(5),
        };
        assert_eq!(s.fraction(0.1), 0.1);
        assert_eq!(s.fraction(1.9), 0.1);
        assert_eq!(s.fraction(10.0), 0.9);
        assert_eq!(s.fraction(-3.0), 0.1);
        let o = ColourScale::over(ColourMap::Viridis, [f64::NAN, 2.0, 5.0, f64::INFINITY]);
        assert_eq!((o.vmin, o.vmax), (2.0, 5.0));
        let e = ColourScale::over(ColourMap::Viridis, []);
        assert_eq!((e.vmin, e.vmax), (0.0, 1.0));
    }

    #[test]
    fn a_plot_with_every_primitive_is_well_formed_svg() {
        let mut p = Plot::new(
            400.0,
            300.0,
            Margins {
                right: 80.0,
                ..Margins::default()
            },
            (0.0, 10.0),
            (-1.0, 1.0),
        );
        p.axes("radius <px> & \"more\"", "mean 'radial' residual");
        p.line(
            &[
                (0.0, 0.0),
                (5.0, 0.5),
                (f64::NAN, 0.0),
                (6.0, 0.1),
                (9.0, -0.2),
            ],
            "#c00",
            1.5,
            true,
        );
        p.polygon(&[(0.0, 0.0), (1.0, 1.0), (2.0, 0.0)], "#888", 0.3);
        p.circle(1.0, 0.2, 2.0, "#00f", "none");
        p.plus(2.0, 0.2, 3.0, "#f00");
        p.arrow(3.0, 0.0, 1.0, 0.5, 2.0, "#000");
        p.text(4.0, 0.0, "a < b", 10.0, "start", "#000");
        let scale = ColourScale::over(ColourMap::Viridis, [0.0, 3.0]);
        p.heatmap(
            2,
            2,
            &[Some(0.0), None, Some(3.0), Some(f64::NAN)],
            ((0.0, 10.0), (-1.0, 1.0)),
            &scale,
        );
        p.colour_bar(&scale, "sigma <px>");
        let svg = p.finish();
        let doc = parse(&svg);
        let root = doc.root_element();
        assert_eq!(root.tag_name().name(), "svg");
        let count = |tag: &str| root.descendants().filter(|n| n.has_tag_name(tag)).count();
        // Two line runs: the NaN splits the first polyline.
        assert_eq!(count("polyline"), 2);
        // Heat map: two painted cells (None and NaN are left out); colour bar: 64 + frame.
        assert_eq!(count("rect"), 1 + 2 + 64 + 1);
        let texts: Vec<String> = root
            .descendants()
            .filter(|n| n.has_tag_name("text"))
            .filter_map(|n| n.text().map(str::to_string))
            .collect();
        assert!(texts.contains(&"radius <px> & \"more\"".to_string()));
        assert!(texts.contains(&"a < b".to_string()));
        assert!(!svg.contains("NaN"), "no NaN may reach the SVG: {svg}");
    }

    #[test]
    fn sensor_plots_keep_the_aspect_ratio_and_put_v_down() {
        let m = Margins::default();
        let p = Plot::sensor(664.0, m, 1280.0, 960.0);
        let inner_w = 664.0 - m.left - m.right;
        assert!((p.height - m.top - m.bottom - inner_w * 0.75).abs() < 1e-9);
        let (_, top) = p.at(0.0, -0.5);
        let (_, bottom) = p.at(0.0, 959.5);
        assert!(top < bottom);
        assert_eq!(top, m.top);
    }

    #[test]
    fn arrows_end_where_the_scaled_vector_says() {
        let mut p = Plot::new(200.0, 200.0, Margins::default(), (0.0, 10.0), (0.0, 10.0));
        p.arrow(2.0, 2.0, 0.5, 0.0, 4.0, "#000");
        let svg = p.finish();
        let doc = parse(&svg);
        // The head's tip is the scaled end (2 + 4 * 0.5 = 4 in data units).
        let (ex, _) = (LinearScale::new((0.0, 10.0), (64.0, 176.0)).map(4.0), 0.0);
        let head = doc
            .descendants()
            .filter(|n| n.has_tag_name("path"))
            .nth(1)
            .and_then(|n| n.attribute("d"))
            .unwrap()
            .to_string();
        // The head is "M tip L corner L corner Z".
        let tip_x: f64 = head[1..].split(' ').next().unwrap().parse().unwrap();
        assert!((tip_x - ex).abs() < 0.051, "{head} vs {ex}");
    }
}
