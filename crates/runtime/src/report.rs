//! The report folder of a run: summary, lossless telemetry (JSON lines and CSV) and SVG plots.

use std::fmt::Write as _;
use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::Path;

use aplomb_control::TickRecord;

use crate::run::{Run, RunSummary};

/// Writes `summary.json`, `telemetry.jsonl`, `telemetry.csv`, `margin.svg`, `support.svg`,
/// `reach.svg` and `joints.svg` into `dir` (created if needed).
pub fn write_report(run: &Run, dir: &Path, engage_margin: f64) -> io::Result<()> {
    fs::create_dir_all(dir)?;
    fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&run.summary)? + "\n")?;
    write_jsonl(run, &dir.join("telemetry.jsonl"))?;
    write_csv(run, &dir.join("telemetry.csv"))?;
    let t: Vec<f64> = run.records.iter().map(|r| r.time).collect();
    let margin: Vec<f64> = run.records.iter().map(|r| r.margin * 1e3).collect();
    fs::write(
        dir.join("margin.svg"),
        line_chart(
            "Balance margin of the CoM projection",
            "time (s)",
            "margin (mm)",
            &t,
            &[("margin", &margin)],
            &[("guard engages", engage_margin * 1e3), ("edge", 0.0)],
        ),
    )?;
    let reach: Vec<(String, Vec<f64>)> = run
        .effectors
        .iter()
        .enumerate()
        .map(|(k, name)| (name.clone(), run.records.iter().map(|r| r.reach_error[k] * 1e3).collect()))
        .filter(|(_, v): &(String, Vec<f64>)| v.iter().any(|x| x.is_finite()))
        .collect();
    let series: Vec<(&str, &[f64])> = reach.iter().map(|(n, v)| (n.as_str(), v.as_slice())).collect();
    fs::write(
        dir.join("reach.svg"),
        line_chart("Distance of each effector to its target", "time (s)", "error (mm)", &t, &series, &[]),
    )?;
    // joint commands as a fraction of their range: ±1 are the limits
    let joints: Vec<(String, Vec<f64>)> = run
        .joints
        .iter()
        .enumerate()
        .filter(|(j, _)| run.limits[*j][0].is_finite() && run.limits[*j][1].is_finite())
        .map(|(j, name)| {
            let [lo, hi] = run.limits[j];
            let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
            (name.clone(), run.records.iter().map(|r| (r.q_command[j] - mid) / half).collect())
        })
        .collect();
    let series: Vec<(&str, &[f64])> = joints.iter().map(|(n, v)| (n.as_str(), v.as_slice())).collect();
    fs::write(
        dir.join("joints.svg"),
        line_chart(
            "Joint commands against their limits",
            "time (s)",
            "command / half range",
            &t,
            &series,
            &[("upper limit", 1.0), ("lower limit", -1.0)],
        ),
    )?;
    fs::write(dir.join("support.svg"), support_plot(&run.records))?;
    Ok(())
}

fn write_jsonl(run: &Run, path: &Path) -> io::Result<()> {
    let mut out = BufWriter::new(fs::File::create(path)?);
    for r in &run.records {
        serde_json::to_writer(&mut out, &telemetry_line(&run.joints, &run.effectors, r))?;
        out.write_all(b"\n")?;
    }
    out.flush()
}

/// One telemetry record as a JSON object, joints and effectors by name.
pub(crate) fn telemetry_line(joints: &[String], effectors: &[String], r: &TickRecord) -> serde_json::Value {
    let q = |v: &[f64]| -> serde_json::Map<String, serde_json::Value> {
        joints.iter().zip(v).map(|(n, x)| (n.clone(), serde_json::json!(x))).collect()
    };
    let reach: serde_json::Map<String, serde_json::Value> = effectors
        .iter()
        .zip(&r.reach_error)
        .filter(|(_, e)| e.is_finite())
        .map(|(n, e)| (n.clone(), serde_json::json!(e)))
        .collect();
    let errors: serde_json::Map<String, serde_json::Value> = joints
        .iter()
        .zip(&r.joint_error)
        .filter_map(|(n, e)| e.map(|e| (n.clone(), serde_json::json!(e.to_string()))))
        .collect();
    serde_json::json!({
        "tick": r.tick,
        "time": r.time,
        "mode": r.mode.name(),
        "guard": r.guard_active,
        "stance": r.stance,
        "margin": finite(r.margin),
        "com": r.com,
        "support": r.support,
        "measured_contacts": r.measured_contacts,
        "q_measured": q(&r.q_measured),
        "q_command": q(&r.q_command),
        "q_solution": q(&r.q_solution),
        "reach_error": reach,
        "effectors": effectors.iter().zip(&r.effector_position).map(|(n, p)| (n.clone(), serde_json::json!(p))).collect::<serde_json::Map<_, _>>(),
        "targets": effectors
            .iter()
            .zip(&r.effector_target)
            .filter(|(_, t)| t.iter().all(|x| x.is_finite()))
            .map(|(n, t)| (n.clone(), serde_json::json!(t)))
            .collect::<serde_json::Map<_, _>>(),
        "residuals": r.residuals,
        "solver_status": r.solver_status.map(|s| format!("{s:?}")),
        "iterations": r.iterations,
        "joint_errors": errors,
        "events": r.events.iter().map(|e| format!("{e:?}")).collect::<Vec<_>>(),
        "events_dropped": r.events_dropped,
        "compute_time": r.compute_time,
    })
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

fn write_csv(run: &Run, path: &Path) -> io::Result<()> {
    let mut out = BufWriter::new(fs::File::create(path)?);
    let mut header = String::from("tick,time,mode,guard,stance,margin,com_x,com_y,com_z");
    for e in &run.effectors {
        write!(header, ",reach_error_{e}").ok();
    }
    for j in &run.joints {
        write!(header, ",q_measured_{j}").ok();
    }
    for j in &run.joints {
        write!(header, ",q_command_{j}").ok();
    }
    writeln!(out, "{header},events")?;
    for r in &run.records {
        let mut line = format!(
            "{},{},{},{},{},{},{},{},{}",
            r.tick,
            r.time,
            r.mode.name(),
            r.guard_active as u8,
            r.stance,
            r.margin,
            r.com[0],
            r.com[1],
            r.com[2]
        );
        for e in r.reach_error.iter().chain(&r.q_measured).chain(&r.q_command) {
            write!(line, ",{e}").ok();
        }
        writeln!(out, "{line},{}", r.events.len() + r.events_dropped)?;
    }
    out.flush()
}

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
fn support_plot(records: &[TickRecord]) -> String {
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

/// The run summary as a table for the terminal.
pub fn summary_table(summary: &RunSummary) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "scenario      {}", summary.scenario);
    let _ = writeln!(s, "robot         {}", summary.robot);
    let _ = writeln!(s, "ticks         {} at {} Hz", summary.ticks, summary.rate);
    for (name, e) in &summary.final_reach_error {
        let _ = writeln!(s, "reach error   {name}: {:.2} mm (final, measured on the simulated robot)", e * 1e3);
    }
    if summary.min_margin.is_finite() {
        let _ = writeln!(s, "min margin    {:.1} mm (after the soft start)", summary.min_margin * 1e3);
    }
    let _ = writeln!(s, "guard         engaged {} times", summary.guard_engaged);
    let _ = writeln!(s, "faults        {}", summary.faults.len());
    let [p50, p99, max] = summary.tick_time;
    let _ = writeln!(
        s,
        "tick compute  p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; {} overruns",
        p50 * 1e6,
        p99 * 1e6,
        max * 1e6,
        summary.overruns
    );
    let _ = writeln!(
        s,
        "verdict       {}",
        if summary.passed() { "PASS".to_string() } else { format!("FAIL: {}", summary.failures.join("; ")) }
    );
    s
}

/// Writes the CSV export of a JSON-lines telemetry log (as [`write_report`] writes for
/// simulated runs): one row per record, joints by name.
pub fn telemetry_csv(jsonl: &Path, csv: &Path) -> io::Result<usize> {
    let text = fs::read_to_string(jsonl)?;
    let mut out = BufWriter::new(fs::File::create(csv)?);
    let mut joints: Vec<String> = Vec::new();
    let mut rows = 0;
    for (k, line) in text.lines().enumerate() {
        let v: serde_json::Value = serde_json::from_str(line)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, format!("{}:{}: {e}", jsonl.display(), k + 1)))?;
        if k == 0 {
            joints = v["q_measured"].as_object().map(|o| o.keys().cloned().collect()).unwrap_or_default();
            let mut header = String::from("tick,time,mode,guard,stance,margin,com_x,com_y,com_z");
            for j in &joints {
                write!(header, ",q_measured_{j}").ok();
            }
            for j in &joints {
                write!(header, ",q_command_{j}").ok();
            }
            writeln!(out, "{header},events")?;
        }
        let num = |x: &serde_json::Value| x.as_f64().map_or(String::new(), |f| f.to_string());
        let mut row = format!(
            "{},{},{},{},{},{},{},{},{}",
            v["tick"],
            num(&v["time"]),
            v["mode"].as_str().unwrap_or(""),
            v["guard"].as_bool().unwrap_or(false) as u8,
            v["stance"],
            num(&v["margin"]),
            num(&v["com"][0]),
            num(&v["com"][1]),
            num(&v["com"][2])
        );
        for key in ["q_measured", "q_command"] {
            for j in &joints {
                write!(row, ",{}", num(&v[key][j])).ok();
            }
        }
        writeln!(out, "{row},{}", v["events"].as_array().map_or(0, |e| e.len()))?;
        rows += 1;
    }
    out.flush()?;
    Ok(rows)
}
