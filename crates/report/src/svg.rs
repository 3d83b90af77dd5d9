//! SVG plots of a run: line charts against time, the support polygon and the CoM path seen
//! from above. Plain text output, no dependency; every plot is a standalone SVG file.

use std::fmt::Write as _;

use aplomb_control::TickRecord;

const PALETTE: [&str; 10] =
    ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];

/// A line chart of `series` against `x`, with horizontal reference lines, as SVG.
pub fn line_chart(
    title: &str,
    x_label: &str,
    y_label: &str,
    x: &[f64],
    series: &[(&str, &[f64])],
    hlines: &[(&str, f64)],
) -> String {
    let (w, h, left, right, top, bottom) = (900.0, 420.0, 70.0, 170.0, 40.0, 50.0);
    let finite = |v: &&f64| v.is_finite();
    let xs = (x.iter().copied().fold(f64::INFINITY, f64::min), x.iter().copied().fold(f64::NEG_INFINITY, f64::max));
    let mut ys = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, v) in series {
        for &y in v.iter().filter(finite) {
            ys = (ys.0.min(y), ys.1.max(y));
        }
    }
    for &(_, y) in hlines {
        ys = (ys.0.min(y), ys.1.max(y));
    }
    if !ys.0.is_finite() {
        ys = (0.0, 1.0);
    }
    let pad = ((ys.1 - ys.0) * 0.05).max(1e-9);
    let ys = (ys.0 - pad, ys.1 + pad);
    let xs = if xs.1 > xs.0 { xs } else { (xs.0, xs.0 + 1.0) };
    let px = |v: f64| left + (v - xs.0) / (xs.1 - xs.0) * (w - left - right);
    let py = |v: f64| top + (ys.1 - v) / (ys.1 - ys.0) * (h - top - bottom);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{}" y="22" font-size="15" text-anchor="middle">{}</text>"#,
        (left + w - right) / 2.0,
        escape(title)
    );
    let _ = writeln!(
        s,
        r#"<rect x="{left}" y="{top}" width="{}" height="{}" fill="none" stroke="black"/>"#,
        w - left - right,
        h - top - bottom
    );
    for k in 0..=5 {
        let xv = xs.0 + (xs.1 - xs.0) * k as f64 / 5.0;
        let yv = ys.0 + (ys.1 - ys.0) * k as f64 / 5.0;
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            px(xv),
            h - bottom + 16.0,
            tick(xv)
        );
        let _ =
            writeln!(s, r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"#, left - 6.0, py(yv) + 4.0, tick(yv));
        let _ = writeln!(
            s,
            r##"<line x1="{left}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="#eee"/>"##,
            w - right,
            py(yv),
            py(yv)
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
        (left + w - right) / 2.0,
        h - 10.0,
        escape(x_label)
    );
    let _ = writeln!(
        s,
        r#"<text transform="translate(16 {}) rotate(-90)" text-anchor="middle">{}</text>"#,
        (top + h - bottom) / 2.0,
        escape(y_label)
    );
    for (k, &(name, y)) in hlines.iter().enumerate() {
        let _ = writeln!(
            s,
            r##"<line x1="{left}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="#555" stroke-dasharray="6 4"/><text x="{:.1}" y="{:.1}" fill="#555">{}</text>"##,
            w - right,
            py(y),
            py(y),
            w - right + 6.0,
            py(y) + 4.0 + 12.0 * (k as f64 % 2.0),
            escape(name)
        );
    }
    for (k, (name, v)) in series.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        let mut path = String::new();
        let mut pen_up = true;
        let step = (x.len() / 1500).max(1);
        for (i, (&xv, &yv)) in x.iter().zip(v.iter()).enumerate() {
            if i % step != 0 {
                continue;
            }
            if !yv.is_finite() {
                pen_up = true;
                continue;
            }
            let _ = write!(path, "{}{:.1},{:.1} ", if pen_up { "M" } else { "L" }, px(xv), py(yv));
            pen_up = false;
        }
        let _ = writeln!(s, r#"<path d="{path}" fill="none" stroke="{colour}" stroke-width="1.5"/>"#);
        if k < 24 {
            let ly = top + 14.0 * k as f64 + 30.0;
            let _ = writeln!(
                s,
                r#"<line x1="{:.1}" x2="{:.1}" y1="{ly:.1}" y2="{ly:.1}" stroke="{colour}" stroke-width="2"/><text x="{:.1}" y="{:.1}">{}</text>"#,
                w - right + 6.0,
                w - right + 24.0,
                w - right + 28.0,
                ly + 4.0,
                escape(name)
            );
        }
    }
    s.push_str("</svg>\n");
    s
}

/// Top view: the support polygon at the start, at the end, and the path of the CoM projection.
pub fn support_plot(records: &[TickRecord]) -> String {
    let (w, h, m) = (600.0, 600.0, 50.0);
    let mut pts: Vec<[f64; 2]> = Vec::new();
    for r in records {
        pts.extend_from_slice(&r.support);
        if r.com[0].is_finite() {
            pts.push([r.com[0], r.com[1]]);
        }
    }
    if pts.is_empty() {
        return "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"10\" height=\"10\"/>\n".into();
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &pts {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-3) * 1.1;
    let c = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    // x forward is up the page, y left is left
    let px =
        |p: &[f64; 2]| (w / 2.0 - (p[1] - c[1]) / span * (w - 2.0 * m), h / 2.0 - (p[0] - c[0]) / span * (h - 2.0 * m));
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{}" y="22" font-size="15" text-anchor="middle">Support polygon and CoM projection (top view, x forward up)</text>"#,
        w / 2.0
    );
    let polygon = |hull: &[[f64; 2]], colour: &str, label: &str, y: f64| {
        let points: Vec<String> = hull.iter().map(&px).map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
        format!(
            r#"<polygon points="{}" fill="{colour}" fill-opacity="0.15" stroke="{colour}"/><text x="10" y="{y}" fill="{colour}">{label}</text>"#,
            points.join(" ")
        )
    };
    if let Some(first) = records.iter().find(|r| !r.support.is_empty()) {
        let _ = writeln!(s, "{}", polygon(&first.support, "#1f77b4", "support at start", h - 30.0));
    }
    if let Some(last) = records.iter().rev().find(|r| !r.support.is_empty()) {
        let _ = writeln!(s, "{}", polygon(&last.support, "#2ca02c", "support at end", h - 14.0));
    }
    let path: Vec<String> = records
        .iter()
        .filter(|r| r.com[0].is_finite())
        .map(|r| px(&[r.com[0], r.com[1]]))
        .map(|(x, y)| format!("{x:.1},{y:.1}"))
        .collect();
    let _ = writeln!(s, r##"<polyline points="{}" fill="none" stroke="#d62728" stroke-width="1.5"/>"##, path.join(" "));
    let _ = writeln!(
        s,
        r##"<text x="{}" y="{}" fill="#d62728" text-anchor="end">CoM projection</text>"##,
        w - 10.0,
        h - 14.0
    );
    s.push_str("</svg>\n");
    s
}

fn tick(v: f64) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}
