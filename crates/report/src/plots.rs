//! The plots of a report folder, from a run's records.
//!
//! - `margin.svg` — the balance margin against time (robots with a support polygon only);
//! - `support.svg` — the support polygon, the feet and the CoM path from above (idem);
//! - `reach.svg` — each effector's distance to its target;
//! - `joints.svg` — one small panel per joint: command and measured position as a fraction
//!   of the joint's range (±1 are the limits).
//!
//! Every time plot marks the stance changes.

use std::fs;
use std::io;
use std::path::Path;

use aplomb_control::TickRecord;

use crate::mcap::{Kinematics, Placer};
use crate::svg::{chart, small_multiples, support_plot, Chart, Foot, Panel};
use crate::telemetry::Names;

/// What the plots mark besides the records.
#[derive(Clone, Debug, Default)]
pub struct PlotOptions {
    /// The balance guard's engage margin, m (drawn on the margin plot).
    pub engage_margin: f64,
    /// Joint limits (nq), for the joints plot.
    pub limits: Vec<[f64; 2]>,
}

/// Writes the plots of the module docs into `dir`; see [`write_plots_with`] for the feet.
pub fn write_plots(dir: &Path, records: &[TickRecord], names: &Names, options: &PlotOptions) -> io::Result<()> {
    write_plots_with(dir, records, names, options, None)
}

/// The stance changes of `records`: (the new stance's name, time).
fn stance_changes(records: &[TickRecord], names: &Names) -> Vec<(String, f64)> {
    records
        .windows(2)
        .filter(|w| w[0].stance != w[1].stance)
        .map(|w| {
            let name = names.stances.get(w[1].stance).cloned().unwrap_or_else(|| w[1].stance.to_string());
            (format!("stance {name}"), w[1].time)
        })
        .collect()
}

/// Each sole's outline at the first and the last record, world x-y.
fn feet(records: &[TickRecord], kinematics: &Kinematics) -> Vec<Foot> {
    let mut placer = Placer::new(kinematics.clone());
    let outlines = |placer: &Placer| -> Vec<Vec<[f64; 2]>> {
        kinematics
            .soles
            .iter()
            .map(|(body, vertices)| {
                vertices
                    .iter()
                    .map(|v| {
                        let p = placer.data.point_in_world(*body, v);
                        [p.x, p.y]
                    })
                    .collect()
            })
            .collect()
    };
    let mut start = None;
    for r in records {
        placer.place(r);
        if start.is_none() && !matches!(r.mode, aplomb_control::Mode::WaitingForStates) {
            start = Some(outlines(&placer));
        }
    }
    let end = outlines(&placer);
    let start = start.unwrap_or_else(|| end.clone());
    kinematics
        .sole_names
        .iter()
        .zip(start.into_iter().zip(end))
        .map(|(name, (start, end))| Foot { name: name.clone(), start, end })
        .collect()
}

/// [`write_plots`], with the kinematics that draw and name each foot on `support.svg`.
pub fn write_plots_with(
    dir: &Path,
    records: &[TickRecord],
    names: &Names,
    options: &PlotOptions,
    kinematics: Option<&Kinematics>,
) -> io::Result<()> {
    let t: Vec<f64> = records.iter().map(|r| r.time).collect();
    let changes = stance_changes(records, names);
    let vlines: Vec<(&str, f64)> = changes.iter().map(|(n, t)| (n.as_str(), *t)).collect();
    let has_support = records.iter().any(|r| !r.support.is_empty());
    let margin: Vec<f64> = records.iter().map(|r| r.margin * 1e3).collect();
    let xcom: Vec<f64> = records.iter().map(|r| r.xcom_margin * 1e3).collect();
    if has_support && margin.iter().any(|m| m.is_finite()) {
        fs::write(
            dir.join("margin.svg"),
            chart(&Chart {
                title: "Balance margin of the CoM projection and of the extrapolated CoM",
                x_label: "time (s)",
                y_label: "margin (mm)",
                x: &t,
                series: &[("CoM", &margin), ("extrapolated CoM", &xcom)],
                hlines: &[("guard engages", options.engage_margin * 1e3), ("edge", 0.0)],
                vlines: &vlines,
            }),
        )?;
    }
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
        chart(&Chart {
            title: "Distance of each effector to its target",
            x_label: "time (s)",
            y_label: "error (mm)",
            x: &t,
            series: &series,
            hlines: &[],
            vlines: &vlines,
        }),
    )?;
    // joints as a fraction of their range: ±1 are the limits; one panel each
    let fraction = |j: usize, q: &dyn Fn(&TickRecord) -> f64| -> Vec<f64> {
        let [lo, hi] = options.limits[j];
        let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
        records.iter().map(|r| (q(r) - mid) / half).collect()
    };
    let limited: Vec<usize> = (0..names.joints.len())
        .filter(|&j| options.limits.get(j).is_some_and(|l| l[0].is_finite() && l[1].is_finite() && l[1] > l[0]))
        .collect();
    let joints: Vec<(usize, Vec<f64>, Vec<f64>)> =
        limited.iter().map(|&j| (j, fraction(j, &|r| r.q_command[j]), fraction(j, &|r| r.q_measured[j]))).collect();
    let panels: Vec<Panel> = joints
        .iter()
        .map(|(j, command, measured)| {
            (names.joints[*j].as_str(), vec![("command", command.as_slice()), ("measured", measured.as_slice())])
        })
        .collect();
    fs::write(
        dir.join("joints.svg"),
        small_multiples(
            "Joints against their limits (command / half range; ±1 are the limits)",
            "time (s)",
            &t,
            (-1.1, 1.1),
            &panels,
            &[("upper limit", 1.0), ("lower limit", -1.0)],
            &vlines,
            4,
        ),
    )?;
    let feet = kinematics.map(|k| feet(records, k)).unwrap_or_default();
    if let Some(svg) = support_plot(records, &feet) {
        fs::write(dir.join("support.svg"), svg)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fixed_base_arm_gets_no_margin_or_support_plot_and_stance_changes_are_marked() {
        let names = Names {
            joints: vec!["shoulder".into()],
            effectors: vec!["tool".into()],
            stances: vec!["base".into(), "other".into()],
            buses: vec!["arm".into()],
            servos: vec![(0, 1)],
        };
        let records: Vec<TickRecord> = (0..20)
            .map(|k| {
                let mut r = TickRecord::new(1, 1, 1);
                r.time = k as f64 * 0.01;
                r.stance = usize::from(k >= 10);
                r.reach_error[0] = 0.001;
                r
            })
            .collect();
        let dir = std::env::temp_dir().join(format!("aplomb-report-arm-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        let options = PlotOptions { engage_margin: 0.01, limits: vec![[-1.0, 1.0]] };
        write_plots(&dir, &records, &names, &options).unwrap();
        assert!(!dir.join("margin.svg").exists() && !dir.join("support.svg").exists());
        let reach = fs::read_to_string(dir.join("reach.svg")).unwrap();
        let joints = fs::read_to_string(dir.join("joints.svg")).unwrap();
        assert!(reach.contains(">stance other</text>"), "{reach}");
        assert!(joints.contains(">shoulder</text>") && joints.contains("stroke-dasharray=\"3 3\""));
        fs::remove_dir_all(&dir).unwrap();
    }
}
