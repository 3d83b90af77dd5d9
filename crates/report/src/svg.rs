//! SVG plots of a run: line charts against time, small multiples (one panel per joint), the
//! support polygon and the CoM path seen from above. Plain text output, no dependency; every
//! plot is a standalone SVG file.
//!
//! Axes get round tick values (steps of 1, 2 or 5 × 10ⁿ, printed with the decimals the step
//! needs); labels of reference lines and markers are placed so that they never overprint.

use std::fmt::Write as _;

use aplomb_control::TickRecord;

const PALETTE: [&str; 10] =
    ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];

/// Round ticks covering `[lo, hi]`: about `n` of them, and the decimals their labels need.
pub fn nice_ticks(lo: f64, hi: f64, n: usize) -> (Vec<f64>, usize) {
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo {
        return (vec![lo], 0);
    }
    let raw = (hi - lo) / n.max(1) as f64;
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * magnitude).find(|&s| s >= raw).unwrap_or(10.0 * magnitude);
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    let ticks = (first..=last).map(|k| k as f64 * step).map(|v| if v == 0.0 { 0.0 } else { v }).collect();
    (ticks, decimals)
}

fn label(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
        s[1..].to_string()
    } else {
        s
    }
}

/// Spreads label positions (sorted by value) so that neighbours are at least `gap` apart,
/// keeping them within `[lo, hi]` where they fit.
fn spread(mut ys: Vec<(usize, f64)>, gap: f64, lo: f64, hi: f64) -> Vec<(usize, f64)> {
    ys.sort_by(|a, b| a.1.total_cmp(&b.1));
    for k in 1..ys.len() {
        if ys[k].1 < ys[k - 1].1 + gap {
            ys[k].1 = ys[k - 1].1 + gap;
        }
    }
    // pushed past the bottom: shift the whole run back up
    if let Some(last) = ys.last().map(|l| l.1) {
        if last > hi {
            let shift = last - hi;
            for y in &mut ys {
                y.1 = (y.1 - shift).max(lo);
            }
        }
    }
    ys
}

/// A line chart of series against one x axis, with horizontal reference lines and vertical
/// markers (stance changes, …).
#[derive(Clone, Copy, Debug)]
pub struct Chart<'a> {
    /// Title over the plot.
    pub title: &'a str,
    /// Label of the x axis.
    pub x_label: &'a str,
    /// Label of the y axis.
    pub y_label: &'a str,
    /// The x values shared by every series.
    pub x: &'a [f64],
    /// Named series (NaN: no point).
    pub series: &'a [(&'a str, &'a [f64])],
    /// Horizontal reference lines: name, y.
    pub hlines: &'a [(&'a str, f64)],
    /// Vertical markers: name, x.
    pub vlines: &'a [(&'a str, f64)],
}

/// A line chart of `series` against `x`, with horizontal reference lines, as SVG.
pub fn line_chart(
    title: &str,
    x_label: &str,
    y_label: &str,
    x: &[f64],
    series: &[(&str, &[f64])],
    hlines: &[(&str, f64)],
) -> String {
    chart(&Chart { title, x_label, y_label, x, series, hlines, vlines: &[] })
}

fn range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    (lo <= hi).then_some((lo, hi))
}

/// A plot frame: where the axes are, and the mapping of values to pixels.
struct Frame {
    left: f64,
    top: f64,
    width: f64,
    height: f64,
    xs: (f64, f64),
    ys: (f64, f64),
}

impl Frame {
    fn px(&self, v: f64) -> f64 {
        self.left + (v - self.xs.0) / (self.xs.1 - self.xs.0) * self.width
    }
    fn py(&self, v: f64) -> f64 {
        self.top + (self.ys.1 - v) / (self.ys.1 - self.ys.0) * self.height
    }

    /// The box, the grid and the round ticks of both axes.
    fn axes(&self, s: &mut String, nx: usize, ny: usize) {
        let (right, bottom) = (self.left + self.width, self.top + self.height);
        let _ = writeln!(
            s,
            r#"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="none" stroke="black"/>"#,
            self.left, self.top, self.width, self.height
        );
        let (ticks, decimals) = nice_ticks(self.ys.0, self.ys.1, ny);
        for v in ticks {
            let y = self.py(v);
            let _ = writeln!(
                s,
                r##"<line x1="{:.1}" x2="{right:.1}" y1="{y:.1}" y2="{y:.1}" stroke="#e8e8e8"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
                self.left,
                self.left - 5.0,
                y + 4.0,
                label(v, decimals)
            );
        }
        let (ticks, decimals) = nice_ticks(self.xs.0, self.xs.1, nx);
        for v in ticks {
            let x = self.px(v);
            let _ = writeln!(
                s,
                r##"<line x1="{x:.1}" x2="{x:.1}" y1="{bottom:.1}" y2="{:.1}" stroke="black"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
                bottom + 4.0,
                bottom + 16.0,
                label(v, decimals)
            );
        }
    }

    /// The series as a path of at most about `points` points.
    fn path(&self, x: &[f64], y: &[f64], points: usize) -> String {
        let mut path = String::new();
        let mut pen_up = true;
        let step = (x.len() / points.max(1)).max(1);
        for (i, (&xv, &yv)) in x.iter().zip(y.iter()).enumerate() {
            if i % step != 0 {
                continue;
            }
            if !yv.is_finite() || !xv.is_finite() {
                pen_up = true;
                continue;
            }
            let _ = write!(path, "{}{:.1},{:.1} ", if pen_up { "M" } else { "L" }, self.px(xv), self.py(yv));
            pen_up = false;
        }
        path
    }

    /// Vertical markers with their labels in rows above the plot, never overprinting.
    fn markers(&self, s: &mut String, vlines: &[(&str, f64)], rows: usize) {
        let mut row_end = vec![f64::NEG_INFINITY; rows.max(1)];
        for &(name, xv) in vlines {
            if !(xv >= self.xs.0 && xv <= self.xs.1) {
                continue;
            }
            let x = self.px(xv);
            let _ = writeln!(
                s,
                r##"<line x1="{x:.1}" x2="{x:.1}" y1="{:.1}" y2="{:.1}" stroke="#9467bd" stroke-dasharray="3 3"/>"##,
                self.top,
                self.top + self.height
            );
            let width = 6.5 * name.chars().count() as f64;
            if let Some(row) = row_end.iter().position(|&end| x > end + 4.0) {
                row_end[row] = x + width;
                let _ = writeln!(
                    s,
                    r##"<text x="{:.1}" y="{:.1}" fill="#9467bd" font-size="10">{}</text>"##,
                    x + 2.0,
                    self.top - 4.0 - 11.0 * row as f64,
                    escape(name)
                );
            }
        }
    }
}

/// The chart as SVG.
pub fn chart(c: &Chart) -> String {
    let (w, h, left, right, bottom) = (900.0, 440.0, 70.0, 170.0, 50.0);
    let top = 50.0 + if c.vlines.is_empty() { 0.0 } else { 12.0 };
    let xs = range(c.x.iter().copied()).unwrap_or((0.0, 1.0));
    let xs = if xs.1 > xs.0 { xs } else { (xs.0, xs.0 + 1.0) };
    let ys = range(c.series.iter().flat_map(|(_, v)| v.iter().copied()).chain(c.hlines.iter().map(|h| h.1)))
        .unwrap_or((0.0, 1.0));
    // a flat series gets a range around its value, not a sliver that would need 10 decimals
    let pad = if ys.1 - ys.0 > 1e-9 { (ys.1 - ys.0) * 0.05 } else { 0.1 * ys.0.abs().max(1.0) };
    let frame =
        Frame { left, top, width: w - left - right, height: h - top - bottom, xs, ys: (ys.0 - pad, ys.1 + pad) };
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{}" y="20" font-size="15" text-anchor="middle">{}</text>"#,
        (left + w - right) / 2.0,
        escape(c.title)
    );
    frame.axes(&mut s, 8, 6);
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
        (left + w - right) / 2.0,
        h - 10.0,
        escape(c.x_label)
    );
    let _ = writeln!(
        s,
        r#"<text transform="translate(16 {}) rotate(-90)" text-anchor="middle">{}</text>"#,
        (top + h - bottom) / 2.0,
        escape(c.y_label)
    );
    frame.markers(&mut s, c.vlines, 1);
    // reference lines, labelled inside the plot at its right end, spread apart
    let labels = spread(
        c.hlines.iter().enumerate().map(|(k, &(_, y))| (k, frame.py(y) - 3.0)).collect(),
        13.0,
        top + 10.0,
        h - bottom - 2.0,
    );
    for &(_, y) in c.hlines {
        let _ = writeln!(
            s,
            r##"<line x1="{left}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="#555" stroke-dasharray="6 4"/>"##,
            w - right,
            frame.py(y),
            frame.py(y)
        );
    }
    for (k, ly) in labels {
        let _ = writeln!(
            s,
            r##"<text x="{:.1}" y="{ly:.1}" fill="#555" text-anchor="end" font-size="11">{}</text>"##,
            w - right - 4.0,
            escape(c.hlines[k].0)
        );
    }
    // the legend in the right margin, one row each; past what fits, a count
    let rows = ((h - top - bottom) / 15.0).floor() as usize;
    for (k, (name, v)) in c.series.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        let dash = if k >= PALETTE.len() { r#" stroke-dasharray="5 3""# } else { "" };
        let _ = writeln!(
            s,
            r#"<path d="{}" fill="none" stroke="{colour}" stroke-width="1.5"{dash}/>"#,
            frame.path(c.x, v, 1500)
        );
        if k < rows {
            let ly = top + 15.0 * k as f64 + 8.0;
            let _ = writeln!(
                s,
                r#"<line x1="{:.1}" x2="{:.1}" y1="{ly:.1}" y2="{ly:.1}" stroke="{colour}" stroke-width="2"{dash}/><text x="{:.1}" y="{:.1}">{}</text>"#,
                w - right + 8.0,
                w - right + 26.0,
                w - right + 30.0,
                ly + 4.0,
                escape(&truncate(name, 20))
            );
        } else if k == rows {
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}">… {} more</text>"#,
                w - right + 8.0,
                top + 15.0 * k as f64 + 12.0,
                c.series.len() - rows
            );
        }
    }
    s.push_str("</svg>\n");
    s
}

fn truncate(name: &str, n: usize) -> String {
    if name.chars().count() <= n {
        name.to_string()
    } else {
        name.chars().take(n - 1).collect::<String>() + "…"
    }
}

/// One panel of [`small_multiples`]: a title and its series against the shared x.
pub type Panel<'a> = (&'a str, Vec<(&'a str, &'a [f64])>);

/// Small multiples: one panel per entry of `panels` (its own title and series, the shared
/// `x`, the same y range `ys` and reference lines), in a grid of `columns`, one legend for
/// all (the series' names of the first panel), vertical markers on every panel.
#[allow(clippy::too_many_arguments)] // the parts of one figure, each of its own kind
pub fn small_multiples(
    title: &str,
    x_label: &str,
    x: &[f64],
    ys: (f64, f64),
    panels: &[Panel],
    hlines: &[(&str, f64)],
    vlines: &[(&str, f64)],
    columns: usize,
) -> String {
    let columns = columns.max(1);
    let rows = panels.len().div_ceil(columns).max(1);
    let (pw, ph) = (230.0, 150.0);
    let (w, h) = (columns as f64 * pw + 40.0, rows as f64 * ph + 90.0);
    let xs = range(x.iter().copied()).unwrap_or((0.0, 1.0));
    let xs = if xs.1 > xs.0 { xs } else { (xs.0, xs.0 + 1.0) };
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="10">"#
    );
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(s, r#"<text x="{}" y="20" font-size="15" text-anchor="middle">{}</text>"#, w / 2.0, escape(title));
    if let Some((_, series)) = panels.first() {
        for (k, (name, _)) in series.iter().enumerate() {
            let x0 = 20.0 + 150.0 * k as f64;
            let _ = writeln!(
                s,
                r#"<line x1="{x0}" x2="{}" y1="38" y2="38" stroke="{}" stroke-width="2"/><text x="{}" y="42" font-size="12">{}</text>"#,
                x0 + 18.0,
                PALETTE[k % PALETTE.len()],
                x0 + 22.0,
                escape(name)
            );
        }
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle" font-size="12">{}</text>"#,
        w / 2.0,
        h - 8.0,
        escape(x_label)
    );
    for (p, (name, series)) in panels.iter().enumerate() {
        let (col, row) = ((p % columns) as f64, (p / columns) as f64);
        let frame = Frame {
            left: 20.0 + col * pw + 40.0,
            top: 60.0 + row * ph + 26.0,
            width: pw - 55.0,
            height: ph - 58.0,
            xs,
            ys,
        };
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" font-size="11" font-weight="bold">{}</text>"#,
            frame.left,
            frame.top - 14.0,
            escape(name)
        );
        frame.axes(&mut s, 3, 3);
        for &(_, y) in hlines {
            let _ = writeln!(
                s,
                r##"<line x1="{:.1}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="#555" stroke-dasharray="4 3"/>"##,
                frame.left,
                frame.left + frame.width,
                frame.py(y),
                frame.py(y)
            );
        }
        for &(_, xv) in vlines {
            if xv >= xs.0 && xv <= xs.1 {
                let _ = writeln!(
                    s,
                    r##"<line x1="{0:.1}" x2="{0:.1}" y1="{1:.1}" y2="{2:.1}" stroke="#9467bd" stroke-dasharray="3 3"/>"##,
                    frame.px(xv),
                    frame.top,
                    frame.top + frame.height
                );
            }
        }
        for (k, (_, v)) in series.iter().enumerate() {
            let _ = writeln!(
                s,
                r#"<path d="{}" fill="none" stroke="{}" stroke-width="1.2"/>"#,
                frame.path(x, v, 300),
                PALETTE[k % PALETTE.len()]
            );
        }
    }
    s.push_str("</svg>\n");
    s
}

/// A foot's outline at the start and at the end of a run, world x-y, m.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Foot {
    /// The sole's name.
    pub name: String,
    /// Outline at the start.
    pub start: Vec<[f64; 2]>,
    /// Outline at the end.
    pub end: Vec<[f64; 2]>,
}

/// Top view: the support polygon at the start and at the end, each foot's outline with its
/// name, the path of the CoM projection from its start (circle) to its end (square), axes in
/// mm (x forward is up the page, y to the left) and a scale bar. `None` when the records
/// have no support polygon (a fixed-base arm).
pub fn support_plot(records: &[TickRecord], feet: &[Foot]) -> Option<String> {
    let (w, h, m) = (640.0, 680.0, 70.0);
    let mut pts: Vec<[f64; 2]> = Vec::new();
    for r in records {
        pts.extend_from_slice(&r.support);
    }
    if pts.is_empty() {
        return None;
    }
    for r in records {
        if r.com[0].is_finite() && r.com[1].is_finite() {
            pts.push([r.com[0], r.com[1]]);
        }
    }
    for f in feet {
        pts.extend_from_slice(&f.start);
        pts.extend_from_slice(&f.end);
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &pts {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-3) * 1.15;
    let c = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let side = w - 2.0 * m;
    let (top, left) = (60.0, m);
    // x forward is up the page, y left is to the left
    let px = |p: &[f64; 2]| {
        (left + side / 2.0 - (p[1] - c[1]) / span * side, top + side / 2.0 - (p[0] - c[0]) / span * side)
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{}" y="22" font-size="15" text-anchor="middle">Support polygon and CoM projection (top view)</text>"#,
        w / 2.0
    );
    let _ = writeln!(s, r#"<rect x="{left}" y="{top}" width="{side}" height="{side}" fill="none" stroke="black"/>"#);
    // axes: y (left is left) along the bottom, x (forward) along the left side, in mm
    let (y_lo, y_hi) = (c[1] - span / 2.0, c[1] + span / 2.0);
    let (x_lo, x_hi) = (c[0] - span / 2.0, c[0] + span / 2.0);
    let (ticks, decimals) = nice_ticks(y_lo * 1e3, y_hi * 1e3, 6);
    for v in ticks {
        let (x, _) = px(&[c[0], v / 1e3]);
        let _ = writeln!(
            s,
            r##"<line x1="{x:.1}" x2="{x:.1}" y1="{top}" y2="{:.1}" stroke="#eee"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
            top + side,
            top + side + 16.0,
            label(v, decimals)
        );
    }
    let (ticks, decimals) = nice_ticks(x_lo * 1e3, x_hi * 1e3, 6);
    for v in ticks {
        let (_, y) = px(&[v / 1e3, c[1]]);
        let _ = writeln!(
            s,
            r##"<line x1="{left}" x2="{:.1}" y1="{y:.1}" y2="{y:.1}" stroke="#eee"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
            left + side,
            left - 6.0,
            y + 4.0,
            label(v, decimals)
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">y (mm, left ←)</text><text transform="translate(18 {}) rotate(-90)" text-anchor="middle">x (mm, forward ↑)</text>"#,
        left + side / 2.0,
        top + side + 34.0,
        top + side / 2.0
    );
    // scale bar: the largest round length (1, 2 or 5 × 10ⁿ mm) within a fifth of the view
    let fifth = span * 1e3 / 5.0;
    let magnitude = 10f64.powf(fifth.log10().floor());
    let bar = [5.0, 2.0, 1.0].iter().map(|m| m * magnitude).find(|&b| b <= fifth).unwrap_or(magnitude);
    let bar_px = bar / 1e3 / span * side;
    let (bx, by) = (left + side - bar_px - 10.0, top + side - 12.0);
    let _ = writeln!(
        s,
        r#"<line x1="{bx:.1}" x2="{:.1}" y1="{by:.1}" y2="{by:.1}" stroke="black" stroke-width="3"/><text x="{:.1}" y="{:.1}" text-anchor="middle">{} mm</text>"#,
        bx + bar_px,
        bx + bar_px / 2.0,
        by - 6.0,
        label(bar, 0)
    );
    let points = |hull: &[[f64; 2]]| -> String {
        hull.iter().map(&px).map(|(x, y)| format!("{x:.1},{y:.1}")).collect::<Vec<_>>().join(" ")
    };
    for f in feet {
        if !f.start.is_empty() {
            let _ = writeln!(
                s,
                r##"<polygon points="{}" fill="none" stroke="#555" stroke-dasharray="4 3"/>"##,
                points(&f.start)
            );
        }
        if !f.end.is_empty() && f.end != f.start {
            let _ = writeln!(s, r##"<polygon points="{}" fill="none" stroke="#555"/>"##, points(&f.end));
        }
        let outline = if f.end.is_empty() { &f.start } else { &f.end };
        if !outline.is_empty() {
            // at the heel, clear of the CoM path that crosses the middle
            let n = outline.len() as f64;
            let heel = outline.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
            let centre = [heel + 0.012, outline.iter().map(|p| p[1]).sum::<f64>() / n];
            let (x, y) = px(&centre);
            let _ = writeln!(
                s,
                r##"<text x="{x:.1}" y="{y:.1}" text-anchor="middle" fill="#333" font-weight="bold">{}</text>"##,
                escape(&f.name)
            );
        }
    }
    let mut legend = Vec::new();
    if let Some(first) = records.iter().find(|r| !r.support.is_empty()) {
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="#1f77b4" fill-opacity="0.12" stroke="#1f77b4"/>"##,
            points(&first.support)
        );
        legend.push(("#1f77b4", "support at start"));
    }
    if let Some(last) = records.iter().rev().find(|r| !r.support.is_empty()) {
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="#2ca02c" fill-opacity="0.12" stroke="#2ca02c"/>"##,
            points(&last.support)
        );
        legend.push(("#2ca02c", "support at end"));
    }
    let path: Vec<(f64, f64)> = records
        .iter()
        .filter(|r| r.com[0].is_finite() && r.com[1].is_finite())
        .map(|r| px(&[r.com[0], r.com[1]]))
        .collect();
    if let (Some(&(x0, y0)), Some(&(x1, y1))) = (path.first(), path.last()) {
        let line: Vec<String> = path.iter().map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
        let _ =
            writeln!(s, r##"<polyline points="{}" fill="none" stroke="#d62728" stroke-width="1.5"/>"##, line.join(" "));
        let _ = writeln!(
            s,
            r##"<circle cx="{x0:.1}" cy="{y0:.1}" r="5" fill="white" stroke="#d62728" stroke-width="2"/>"##
        );
        let _ = writeln!(s, r##"<rect x="{:.1}" y="{:.1}" width="9" height="9" fill="#d62728"/>"##, x1 - 4.5, y1 - 4.5);
        legend.push(("#d62728", "CoM projection: ○ start, ■ end"));
    }
    for (k, (colour, text)) in legend.iter().enumerate() {
        let y = top + side + 56.0 + 16.0 * (k / 2) as f64;
        let x = left + 250.0 * (k % 2) as f64;
        let _ = writeln!(
            s,
            r#"<rect x="{x}" y="{}" width="14" height="10" fill="{colour}" fill-opacity="0.5" stroke="{colour}"/><text x="{}" y="{y}" fill="{colour}">{}</text>"#,
            y - 9.0,
            x + 20.0,
            escape(text)
        );
    }
    s.push_str("</svg>\n");
    Some(s)
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_printed_with_the_decimals_they_need() {
        let (ticks, d) = nice_ticks(-0.0123, 0.0371, 5);
        assert_eq!(d, 2);
        assert_eq!(ticks.iter().map(|&v| label(v, d)).collect::<Vec<_>>(), ["-0.01", "0.00", "0.01", "0.02", "0.03"]);
        let (ticks, d) = nice_ticks(0.0, 23.7, 5);
        assert_eq!((d, ticks.len(), ticks[1]), (0, 5, 5.0));
        let (ticks, d) = nice_ticks(-1.05, 1.05, 6);
        assert_eq!(ticks.iter().map(|&v| label(v, d)).collect::<Vec<_>>(), ["-1.0", "-0.5", "0.0", "0.5", "1.0"]);
        assert_eq!(label(-0.0001, 2), "0.00", "no -0");
    }

    #[test]
    fn reference_labels_and_markers_do_not_overprint() {
        let x: Vec<f64> = (0..100).map(|k| k as f64 * 0.01).collect();
        let y: Vec<f64> = x.iter().map(|v| v * 0.01).collect();
        // two lines 0.1 mm apart on a 10 mm scale: their labels would sit on one another
        let svg = chart(&Chart {
            title: "t",
            x_label: "x",
            y_label: "y",
            x: &x,
            series: &[("a", &y)],
            hlines: &[("boundary", 0.0), ("zone", 0.0001)],
            vlines: &[("left", 0.5), ("right", 0.51), ("double", 0.9)],
        });
        let label_y = |text: &str| -> f64 {
            let at = svg.find(&format!(">{text}</text>")).unwrap();
            let start = svg[..at].rfind(" y=\"").unwrap() + 4;
            svg[start..].split('"').next().unwrap().parse().unwrap()
        };
        assert!((label_y("boundary") - label_y("zone")).abs() >= 13.0, "{svg}");
        // two markers 10 ms apart: the second label goes to another row or is left out
        let rows: Vec<f64> =
            ["left", "right"].iter().filter(|t| svg.contains(&format!(">{t}</text>"))).map(|t| label_y(t)).collect();
        assert!(rows.len() < 2 || (rows[0] - rows[1]).abs() >= 10.0, "{svg}");
    }

    #[test]
    fn no_support_no_support_plot() {
        let record = TickRecord::new(2, 1, 1);
        assert!(support_plot(&[record], &[]).is_none());
    }
}
