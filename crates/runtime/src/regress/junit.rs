//! The JUnit XML form of a [`BatchSummary`], as CI systems read it.
//!
//! ```xml
//! <testsuites>
//!   <testsuite name="aplomb regress scenarios" package="scenarios" id="0" timestamp="2026-01-01T12:00:00"
//!              hostname="node1,node2" tests="3" failures="1" errors="0" skipped="0" time="12.345">
//!     <properties>…aplomb.version, git.commit, plant, batch.sha256, shards, overruns…</properties>
//!     <testcase classname="scenarios.sub" name="sub/reach.yaml" time="1.234">
//!       <failure type="assertion" message="final reach error of `l_hand` 52.95 mm > 5.00 mm">…figures…</failure>
//!     </testcase>
//!     <system-out>3 scenarios: 2 passed, 1 failed, 0 errors, 0 skipped</system-out>
//!     <system-err/>
//!   </testsuite>
//! </testsuites>
//! ```
//!
//! One suite for the batch (or the merged shards): `timestamp` is the earliest shard's start
//! (UTC, no zone), `hostname` the hosts, `time` the wall time from the earliest start to the
//! latest end. A test case per scenario file: `name` is its path relative to the folder given,
//! `classname` the folder's name and the subfolders, dot-separated; `time` its wall time. A
//! failed assertion is a `<failure type="assertion">` (the robot falling too), a file that did
//! not run an `<error>` whose `type` says what stopped it (`scenario`, `robot` or `plant`, see
//! [`ScenarioResult::error`](super::ScenarioResult::error)), a
//! robot the plant cannot drive a `<skipped>`. The body of a failure gives every failed
//! assertion and the scenario's figures; compute-time overruns are among them, reported and
//! never asserted. The layout is that of the Ant JUnit schema (properties, test cases,
//! system-out, system-err; `package` and `id` on a suite inside `<testsuites>`), which
//! Jenkins' schema also accepts.

use std::fmt::Write as _;

use super::{BatchSummary, ScenarioResult, Status};

/// The report.
pub fn write(summary: &BatchSummary) -> String {
    let mut s = String::new();
    let _ = writeln!(s, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(s, "<testsuites>");
    let package = if summary.batch.name.trim().is_empty() { "scenarios" } else { summary.batch.name.as_str() };
    let _ = writeln!(
        s,
        r#"  <testsuite name="{}" package="{}" id="0" timestamp="{}" hostname="{}" tests="{}" failures="{}" errors="{}" skipped="{}" time="{}">"#,
        attr(&format!("aplomb regress {package}")),
        attr(package),
        attr(&summary.timestamp),
        attr(if summary.hostname.is_empty() { "localhost" } else { &summary.hostname }),
        summary.tests,
        summary.failed,
        summary.errors,
        summary.skipped,
        seconds(summary.wall_time),
    );
    let _ = writeln!(s, "    <properties>");
    let mut property = |name: &str, value: &str| {
        let _ = writeln!(s, r#"      <property name="{}" value="{}"/>"#, attr(name), attr(value));
    };
    property("aplomb.version", &summary.aplomb_version);
    if let Some(commit) = &summary.git_commit {
        property("git.commit", commit);
    }
    property("plant", &summary.plant);
    property("batch.files", &summary.batch.files.len().to_string());
    property("batch.sha256", &summary.batch.sha256);
    let shards: Vec<String> = summary.shards.iter().map(|r| r.shard.to_string()).collect();
    property("shards", &shards.join(","));
    property("overruns", "compute-time overruns are reported in each failure and in the JSON summary, never asserted");
    let _ = writeln!(s, "    </properties>");
    for r in &summary.scenarios {
        let _ = write!(
            s,
            r#"    <testcase classname="{}" name="{}" time="{}""#,
            attr(&classname(package, &r.file)),
            attr(&r.file),
            seconds(r.wall_time)
        );
        let message = attr(&r.messages.join("; "));
        match r.status {
            Status::Passed => {
                let _ = writeln!(s, "/>");
                continue;
            }
            Status::Failed => {
                let _ = write!(
                    s,
                    ">\n      <failure type=\"assertion\" message=\"{message}\">{}</failure>",
                    text(&figures(r))
                );
            }
            Status::Error => {
                let _ = write!(
                    s,
                    ">\n      <error type=\"{}\" message=\"{message}\">{}</error>",
                    attr(r.error.as_deref().unwrap_or("scenario")),
                    text(&r.messages.join("\n"))
                );
            }
            Status::Skipped => {
                let _ = write!(s, ">\n      <skipped message=\"{message}\"/>");
            }
        }
        let _ = writeln!(s, "\n    </testcase>");
    }
    let _ = writeln!(
        s,
        "    <system-out>{} scenarios: {} passed, {} failed, {} errors, {} skipped</system-out>",
        summary.tests, summary.passed, summary.failed, summary.errors, summary.skipped
    );
    let _ = writeln!(s, "    <system-err/>");
    let _ = writeln!(s, "  </testsuite>");
    let _ = writeln!(s, "</testsuites>");
    s
}

/// The folder's name and the file's subfolders, dot-separated.
fn classname(package: &str, file: &str) -> String {
    let mut parts = vec![package];
    if let Some((folders, _)) = file.rsplit_once('/') {
        parts.extend(folders.split('/'));
    }
    parts.join(".")
}

/// The failed assertions, then the scenario's figures.
fn figures(r: &ScenarioResult) -> String {
    let mut s = String::new();
    for m in &r.messages {
        let _ = writeln!(s, "{m}");
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "scenario      {} ({})", r.name, r.file);
    let _ = writeln!(s, "ticks         {}", r.ticks);
    for (name, e) in &r.final_reach_error {
        let _ = writeln!(s, "reach error   {name}: {:.2} mm (final)", e * 1e3);
    }
    if let Some(m) = r.min_margin {
        let _ = writeln!(s, "min margin    {:.1} mm (after the soft start)", m * 1e3);
    }
    let _ = writeln!(s, "guard         engaged {} times", r.guard_engaged);
    let _ = writeln!(s, "faults        {}", r.faults);
    if let Some(t) = r.tick_time {
        let _ = writeln!(
            s,
            "tick compute  p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; {} overruns (reported, never asserted)",
            t.p50 * 1e6,
            t.p99 * 1e6,
            t.max * 1e6,
            r.overruns
        );
    }
    if let Some(report) = &r.report {
        let _ = writeln!(s, "report        {report}");
    }
    s
}

/// Seconds with millisecond digits, as `xs:decimal` (no exponent, never NaN).
fn seconds(t: f64) -> String {
    format!("{:.3}", if t.is_finite() && t > 0.0 { t } else { 0.0 })
}

/// Text for an attribute: escaped, characters XML 1.0 cannot carry replaced.
fn attr(s: &str) -> String {
    text(s).replace('"', "&quot;").replace('\n', "&#10;").replace('\t', "&#9;")
}

/// Text content, escaped; characters XML 1.0 cannot carry become U+FFFD.
fn text(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '\t' | '\n' | '\r' => out.push(c),
            c if (c as u32) < 0x20 || c == '\u{fffe}' || c == '\u{ffff}' => out.push('\u{fffd}'),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_follow_folders_and_text_is_escaped() {
        assert_eq!(classname("scenarios", "a.yaml"), "scenarios");
        assert_eq!(classname("scenarios", "arm/left/a.yaml"), "scenarios.arm.left");
        assert_eq!(attr("a < b & \"c\"\nd\u{1}"), "a &lt; b &amp; &quot;c&quot;&#10;d\u{fffd}");
        assert_eq!(seconds(f64::NAN), "0.000");
    }
}
