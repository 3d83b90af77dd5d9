//! The report folder of a simulated run: summary, lossless telemetry (JSON lines and CSV) and
//! SVG plots, written by the schema and plots of `aplomb-report`.

use std::fmt::Write as _;
use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::Path;

use aplomb_report::{write_json_line, write_plots, CsvWriter, PlotOptions};

use crate::run::{Run, RunSummary};

/// Writes `summary.json`, `telemetry.jsonl`, `telemetry.csv` and the plots (`margin.svg`,
/// `support.svg`, `reach.svg`, `joints.svg`) into `dir` (created if needed). Every error
/// names the file.
pub fn write_report(run: &Run, dir: &Path, engage_margin: f64) -> io::Result<()> {
    let named = |path: &Path, e: io::Error| io::Error::new(e.kind(), format!("{}: {e}", path.display()));
    fs::create_dir_all(dir).map_err(|e| named(dir, e))?;
    let summary = dir.join("summary.json");
    fs::write(&summary, serde_json::to_string_pretty(&run.summary)? + "\n").map_err(|e| named(&summary, e))?;
    let jsonl = dir.join("telemetry.jsonl");
    let write_jsonl = || -> io::Result<()> {
        let mut out = BufWriter::new(fs::File::create(&jsonl)?);
        for r in &run.records {
            write_json_line(&mut out, &run.names, r)?;
        }
        out.flush()
    };
    write_jsonl().map_err(|e| named(&jsonl, e))?;
    let csv = dir.join("telemetry.csv");
    let write_csv = || -> io::Result<()> {
        let mut out = CsvWriter::new(BufWriter::new(fs::File::create(&csv)?), &run.names)?;
        for r in &run.records {
            out.write(&run.names, r)?;
        }
        out.flush()
    };
    write_csv().map_err(|e| named(&csv, e))?;
    let options = PlotOptions { engage_margin, limits: run.limits.clone() };
    write_plots(dir, &run.records, &run.names, &options).map_err(|e| named(dir, e))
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
        let _ = writeln!(
            s,
            "min margin    {:.1} mm static, {:.1} mm extrapolated CoM (after the soft start)",
            summary.min_margin * 1e3,
            summary.min_xcom_margin * 1e3
        );
    }
    let _ = writeln!(
        s,
        "guard         engaged {} times, {} CoM targets clamped",
        summary.guard_engaged, summary.com_target_clamped
    );
    let _ = writeln!(s, "faults        {}", summary.faults.len());
    let crate::run::TickTime { p50, p99, max } = summary.tick_time;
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
