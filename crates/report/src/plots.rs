//! The plots of a report folder, from a run's records.

use std::fs;
use std::io;
use std::path::Path;

use aplomb_control::TickRecord;

use crate::svg::{line_chart, support_plot};
use crate::telemetry::Names;

/// What the plots mark besides the records.
#[derive(Clone, Debug, Default)]
pub struct PlotOptions {
    /// The balance guard's engage margin, m (drawn on the margin plot).
    pub engage_margin: f64,
    /// Joint limits (nq), for the joints plot.
    pub limits: Vec<[f64; 2]>,
}

/// Writes `margin.svg` (robots with a support polygon), `support.svg`, `reach.svg` and
/// `joints.svg` into `dir`.
pub fn write_plots(dir: &Path, records: &[TickRecord], names: &Names, options: &PlotOptions) -> io::Result<()> {
    let t: Vec<f64> = records.iter().map(|r| r.time).collect();
    let margin: Vec<f64> = records.iter().map(|r| r.margin * 1e3).collect();
    let xcom: Vec<f64> = records.iter().map(|r| r.xcom_margin * 1e3).collect();
    fs::write(
        dir.join("margin.svg"),
        line_chart(
            "Balance margin of the CoM projection and of the extrapolated CoM",
            "time (s)",
            "margin (mm)",
            &t,
            &[("CoM", &margin), ("extrapolated CoM", &xcom)],
            &[("guard engages", options.engage_margin * 1e3), ("edge", 0.0)],
        ),
    )?;
    let reach: Vec<(String, Vec<f64>)> = names
        .effectors
        .iter()
        .enumerate()
        .map(|(k, name)| (name.clone(), records.iter().map(|r| r.reach_error[k] * 1e3).collect()))
        .filter(|(_, v): &(String, Vec<f64>)| v.iter().any(|x| x.is_finite()))
        .collect();
    let series: Vec<(&str, &[f64])> = reach.iter().map(|(n, v)| (n.as_str(), v.as_slice())).collect();
    fs::write(
        dir.join("reach.svg"),
        line_chart("Distance of each effector to its target", "time (s)", "error (mm)", &t, &series, &[]),
    )?;
    // joint commands as a fraction of their range: ±1 are the limits
    let joints: Vec<(String, Vec<f64>)> = names
        .joints
        .iter()
        .enumerate()
        .filter(|(j, _)| options.limits.get(*j).is_some_and(|l| l[0].is_finite() && l[1].is_finite()))
        .map(|(j, name)| {
            let [lo, hi] = options.limits[j];
            let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
            (name.clone(), records.iter().map(|r| (r.q_command[j] - mid) / half).collect())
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
    fs::write(dir.join("support.svg"), support_plot(records))?;
    Ok(())
}
