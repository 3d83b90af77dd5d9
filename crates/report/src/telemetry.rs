//! The telemetry schema: one record per tick as a JSON object (a line of `telemetry.jsonl`)
//! and as a CSV row, with joints, effectors, stances, buses and servos by *name*.
//!
//! A record is the controller's [`TickRecord`] seen through the [`Names`] of the robot it
//! drives ([`Line`]); events are data (`{"kind": "servo_fault", "joint": "r_ank_roll", "bus":
//! "legs", "servo": 17, "flags": ["overload"]}`), never `Debug` text. Non-finite numbers are
//! written as `null` in JSON and as an empty cell in CSV.
//!
//! ```
//! use aplomb_control::{Event, TickRecord};
//! use aplomb_hal::FaultFlags;
//! use aplomb_report::{Line, Names};
//!
//! let names = Names {
//!     joints: vec!["knee".into()],
//!     effectors: vec![],
//!     stances: vec!["base".into()],
//!     buses: vec!["legs".into()],
//!     servos: vec![(0, 13)],
//! };
//! let mut record = TickRecord::new(1, 0, 1);
//! record.events.push(Event::ServoFault { joint: 0, flags: FaultFlags::OVERLOAD });
//! let json = serde_json::to_value(Line::new(&names, &record)).unwrap();
//! assert_eq!(
//!     json["events"][0],
//!     serde_json::json!({"kind": "servo_fault", "joint": "knee", "bus": "legs", "servo": 13, "flags": ["overload"]})
//! );
//! assert_eq!(json["stance"], "base");
//! ```

use std::io::{self, Write};

use aplomb_control::{Event, HoldReason, Mode, TickRecord};
use aplomb_hal::ErrorKind;
use serde::ser::{SerializeMap, SerializeSeq};
use serde::{Serialize, Serializer};

/// The names a record's indices stand for.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Names {
    /// Joint names, in the model's order (nq).
    pub joints: Vec<String>,
    /// Effector names, in the controller's order.
    pub effectors: Vec<String>,
    /// Stance names, in the controller's order.
    pub stances: Vec<String>,
    /// Bus names, in the controller's order.
    pub buses: Vec<String>,
    /// The servo of each joint: (bus index, servo id on that bus) (nq).
    pub servos: Vec<(usize, u16)>,
}

impl Names {
    fn joint(&self, j: usize) -> &str {
        self.joints.get(j).map_or("?", String::as_str)
    }
    fn bus(&self, b: usize) -> &str {
        self.buses.get(b).map_or("?", String::as_str)
    }
    fn stance(&self, s: usize) -> &str {
        self.stances.get(s).map_or("?", String::as_str)
    }
}

/// One tick's record by name, ready to serialise (a `#[derive(Serialize)]` view of a
/// [`TickRecord`]; nothing is copied).
#[derive(Serialize)]
pub struct Line<'a> {
    /// Tick number from 0.
    pub tick: u64,
    /// Time of the tick, s.
    pub time: f64,
    /// The controller's mode (`running`, `holding`, …).
    pub mode: &'static str,
    /// Why it holds or stops, in the modes that have a reason.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<Reason<'a>>,
    /// Balance guard engaged.
    pub guard: bool,
    /// The active stance's name.
    pub stance: &'a str,
    /// Signed balance margin, m.
    #[serde(serialize_with = "finite")]
    pub margin: f64,
    /// Signed margin of the extrapolated CoM, m.
    #[serde(serialize_with = "finite")]
    pub xcom_margin: f64,
    /// The extrapolated CoM, world x-y, m.
    #[serde(serialize_with = "finite_pair")]
    pub xcom: [f64; 2],
    /// Whole-body centre of mass, world frame, m.
    pub com: [f64; 3],
    /// Support polygon hull, world x-y, m.
    pub support: &'a [[f64; 2]],
    /// Whether the support came from measured contacts.
    pub measured_contacts: bool,
    /// Measured joint positions, rad.
    pub q_measured: ByName<'a, f64>,
    /// Commands sent, rad.
    pub q_command: ByName<'a, f64>,
    /// The solver's solution, rad.
    pub q_solution: ByName<'a, f64>,
    /// Distance of each effector with a target to it, m.
    pub reach_error: FiniteByName<'a>,
    /// Each effector's estimated position, world frame, m.
    pub effectors: ByName<'a, [f64; 3]>,
    /// Each effector's target, world frame, m (effectors with a target only).
    pub targets: TargetsByName<'a>,
    /// Residual norm per solver level.
    pub residuals: &'a [f64],
    /// Solver status, when it ran.
    pub solver_status: Option<&'static str>,
    /// Solver iterations this tick.
    pub iterations: usize,
    /// Joints without a fresh state this tick, and why.
    pub joint_errors: JointErrors<'a>,
    /// Events of this tick.
    pub events: Events<'a>,
    /// Events that did not fit in the record.
    pub events_dropped: usize,
    /// Compute time of the tick, s.
    pub compute_time: f64,
}

impl<'a> Line<'a> {
    /// The view of `record` through `names`.
    pub fn new(names: &'a Names, record: &'a TickRecord) -> Self {
        Self {
            tick: record.tick,
            time: record.time,
            mode: record.mode.name(),
            reason: reason_of(record.mode).map(|reason| Reason { names, reason }),
            guard: record.guard_active,
            stance: names.stance(record.stance),
            margin: record.margin,
            xcom_margin: record.xcom_margin,
            xcom: record.xcom,
            com: record.com,
            support: &record.support,
            measured_contacts: record.measured_contacts,
            q_measured: ByName(&names.joints, &record.q_measured),
            q_command: ByName(&names.joints, &record.q_command),
            q_solution: ByName(&names.joints, &record.q_solution),
            reach_error: FiniteByName(&names.effectors, &record.reach_error),
            effectors: ByName(&names.effectors, &record.effector_position),
            targets: TargetsByName(&names.effectors, &record.effector_target),
            residuals: &record.residuals,
            solver_status: record.solver_status.map(status_name),
            iterations: record.iterations,
            joint_errors: JointErrors { names, errors: &record.joint_error },
            events: Events { names, events: &record.events },
            events_dropped: record.events_dropped,
            compute_time: record.compute_time,
        }
    }
}

fn reason_of(mode: Mode) -> Option<HoldReason> {
    match mode {
        Mode::Holding(r) | Mode::RampingToRest(r) | Mode::TorqueOff(r) => Some(r),
        _ => None,
    }
}

fn status_name(status: aplomb_ik::Status) -> &'static str {
    match status {
        aplomb_ik::Status::Converged => "converged",
        aplomb_ik::Status::IterationBudget => "iteration_budget",
        aplomb_ik::Status::Singular => "singular",
        aplomb_ik::Status::Infeasible => "infeasible",
        aplomb_ik::Status::NonFinite => "non_finite",
    }
}

fn finite_pair<S: serde::Serializer>(pair: &[f64; 2], s: S) -> Result<S::Ok, S::Error> {
    pair.map(Finite).serialize(s)
}

fn finite<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    if x.is_finite() {
        s.serialize_f64(*x)
    } else {
        s.serialize_none()
    }
}

/// Values by name, as a JSON object in the names' order.
pub struct ByName<'a, T>(&'a [String], &'a [T]);

impl<T: Serialize> Serialize for ByName<'_, T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.0.len().min(self.1.len())))?;
        for (n, v) in self.0.iter().zip(self.1) {
            map.serialize_entry(n, v)?;
        }
        map.end()
    }
}

/// The finite values by name (NaN means "no target").
pub struct FiniteByName<'a>(&'a [String], &'a [f64]);

impl Serialize for FiniteByName<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(None)?;
        for (n, v) in self.0.iter().zip(self.1).filter(|(_, v)| v.is_finite()) {
            map.serialize_entry(n, v)?;
        }
        map.end()
    }
}

/// The targets by name, effectors without one left out.
pub struct TargetsByName<'a>(&'a [String], &'a [[f64; 3]]);

impl Serialize for TargetsByName<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(None)?;
        for (n, v) in self.0.iter().zip(self.1).filter(|(_, v)| v.iter().all(|x| x.is_finite())) {
            map.serialize_entry(n, v)?;
        }
        map.end()
    }
}

/// The joints without a fresh state, by name, with the error's name.
pub struct JointErrors<'a> {
    names: &'a Names,
    errors: &'a [Option<ErrorKind>],
}

impl Serialize for JointErrors<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(None)?;
        for (j, e) in self.errors.iter().enumerate() {
            if let Some(e) = e {
                map.serialize_entry(self.names.joint(j), &error_name(*e))?;
            }
        }
        map.end()
    }
}

/// A short stable name of an error kind for telemetry.
pub fn error_name(kind: ErrorKind) -> &'static str {
    match kind {
        ErrorKind::Timeout => "timeout",
        ErrorKind::NoResponse => "no_response",
        ErrorKind::Checksum => "checksum",
        ErrorKind::ServoFault(_) => "servo_fault",
        ErrorKind::Bus => "bus",
        ErrorKind::Protocol => "protocol",
        _ => "other",
    }
}

/// A tick's events as data.
pub struct Events<'a> {
    names: &'a Names,
    events: &'a [Event],
}

impl Serialize for Events<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.events.len()))?;
        for e in self.events {
            seq.serialize_element(&EventView { names: self.names, event: e })?;
        }
        seq.end()
    }
}

/// One event as data, by name.
pub struct EventView<'a> {
    /// The names its indices stand for.
    pub names: &'a Names,
    /// The event.
    pub event: &'a Event,
}

impl Serialize for EventView<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let names = self.names;
        let mut map = s.serialize_map(None)?;
        let joint = |map: &mut S::SerializeMap, j: usize| -> Result<(), S::Error> {
            map.serialize_entry("joint", names.joint(j))?;
            if let Some(&(bus, id)) = names.servos.get(j) {
                map.serialize_entry("bus", names.bus(bus))?;
                map.serialize_entry("servo", &id)?;
            }
            Ok(())
        };
        match *self.event {
            Event::BusError { bus, kind } => {
                map.serialize_entry("kind", "bus_error")?;
                map.serialize_entry("bus", names.bus(bus))?;
                map.serialize_entry("error", error_name(kind))?;
            }
            Event::ServoError { joint: j, kind } => {
                map.serialize_entry("kind", "servo_error")?;
                joint(&mut map, j)?;
                map.serialize_entry("error", error_name(kind))?;
            }
            Event::ServoFault { joint: j, flags } => {
                map.serialize_entry("kind", "servo_fault")?;
                joint(&mut map, j)?;
                map.serialize_entry("flags", &flags.names().collect::<Vec<_>>())?;
            }
            Event::OutOfRange { joint: j, position } => {
                map.serialize_entry("kind", "out_of_range")?;
                joint(&mut map, j)?;
                map.serialize_entry("position", &Finite(position))?;
            }
            Event::StartRefused { joint: j, position } => {
                map.serialize_entry("kind", "start_refused")?;
                joint(&mut map, j)?;
                map.serialize_entry("position", &Finite(position))?;
            }
            Event::Stale { joint: j } => {
                map.serialize_entry("kind", "stale")?;
                joint(&mut map, j)?;
            }
            Event::NonFinite => map.serialize_entry("kind", "non_finite")?,
            Event::GuardEngaged { margin } => {
                map.serialize_entry("kind", "guard_engaged")?;
                map.serialize_entry("margin", &Finite(margin))?;
            }
            Event::GuardReleased { margin } => {
                map.serialize_entry("kind", "guard_released")?;
                map.serialize_entry("margin", &Finite(margin))?;
            }
            Event::ComTargetClamped { from, to } => {
                map.serialize_entry("kind", "com_target_clamped")?;
                map.serialize_entry("from", &from.map(Finite))?;
                map.serialize_entry("to", &to.map(Finite))?;
            }
            Event::PolicyStarted { reason } => {
                map.serialize_entry("kind", "policy_started")?;
                map.serialize_entry("reason", &Reason { names, reason })?;
            }
            Event::ModeChanged { mode } => {
                map.serialize_entry("kind", "mode_changed")?;
                map.serialize_entry("mode", mode.name())?;
                if let Some(reason) = reason_of(mode) {
                    map.serialize_entry("reason", &Reason { names, reason })?;
                }
            }
            Event::StanceChanged { stance } => {
                map.serialize_entry("kind", "stance_changed")?;
                map.serialize_entry("stance", names.stance(stance))?;
            }
            Event::TorqueOff => map.serialize_entry("kind", "torque_off")?,
            Event::ServoRebooted { joint: j, ok } => {
                map.serialize_entry("kind", "servo_rebooted")?;
                joint(&mut map, j)?;
                map.serialize_entry("ok", &ok)?;
            }
        }
        map.end()
    }
}

/// A number, `null` when not finite.
struct Finite(f64);

impl Serialize for Finite {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        finite(&self.0, s)
    }
}

/// Why the controller holds or stops, as data.
pub struct Reason<'a> {
    names: &'a Names,
    reason: HoldReason,
}

impl Serialize for Reason<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let names = self.names;
        let mut map = s.serialize_map(None)?;
        let joint = |map: &mut S::SerializeMap, j: usize| -> Result<(), S::Error> {
            map.serialize_entry("joint", names.joint(j))?;
            if let Some(&(bus, id)) = names.servos.get(j) {
                map.serialize_entry("bus", names.bus(bus))?;
                map.serialize_entry("servo", &id)?;
            }
            Ok(())
        };
        match self.reason {
            HoldReason::StaleStates { joint: j } => {
                map.serialize_entry("kind", "stale_states")?;
                joint(&mut map, j)?;
            }
            HoldReason::ServoFault { joint: j, flags } => {
                map.serialize_entry("kind", "servo_fault")?;
                joint(&mut map, j)?;
                map.serialize_entry("flags", &flags.names().collect::<Vec<_>>())?;
            }
            HoldReason::BusErrors { bus } => {
                map.serialize_entry("kind", "bus_errors")?;
                map.serialize_entry("bus", names.bus(bus))?;
            }
            HoldReason::StopRequested => map.serialize_entry("kind", "stop_requested")?,
        }
        map.end()
    }
}

/// A human sentence for an event, for the terminal and summaries (names, not indices).
pub fn describe(names: &Names, event: &Event) -> String {
    let servo = |j: usize| match names.servos.get(j) {
        Some(&(bus, id)) => format!("`{}` (servo {id} on bus `{}`)", names.joint(j), names.bus(bus)),
        None => format!("`{}`", names.joint(j)),
    };
    match *event {
        Event::BusError { bus, kind } => format!("bus `{}`: {kind}", names.bus(bus)),
        Event::ServoError { joint, kind } => format!("{}: {kind}", servo(joint)),
        Event::ServoFault { joint, flags } => format!("{}: hardware fault {flags}", servo(joint)),
        Event::OutOfRange { joint, position } => {
            format!("{}: reads {position} rad, outside its range (calibration?)", servo(joint))
        }
        Event::StartRefused { joint, position } => {
            format!("{}: measured at {position} rad at start, outside its range: not started", servo(joint))
        }
        Event::Stale { joint } => format!("{}: state older than the watchdog allows, holding", servo(joint)),
        Event::NonFinite => "the solver produced a non-finite value; nothing of it was sent".into(),
        Event::GuardEngaged { margin } => format!("balance guard engaged at margin {:.1} mm", margin * 1e3),
        Event::GuardReleased { margin } => format!("balance guard released at margin {:.1} mm", margin * 1e3),
        Event::ComTargetClamped { from, to } => format!(
            "CoM target ({:.1}, {:.1}) mm clamped to ({:.1}, {:.1}) mm inside the support",
            from[0] * 1e3,
            from[1] * 1e3,
            to[0] * 1e3,
            to[1] * 1e3
        ),
        Event::PolicyStarted { reason } => format!("fault policy started: {}", describe_reason(names, reason)),
        Event::ModeChanged { mode } => format!("mode {}", mode.name()),
        Event::StanceChanged { stance } => format!("stance `{}`", names.stance(stance)),
        Event::TorqueOff => "torque off on every bus".into(),
        Event::ServoRebooted { joint, ok } => {
            format!("{} rebooted: {}", servo(joint), if ok { "it answered again" } else { "it did not come back" })
        }
    }
}

/// A human sentence for a hold reason.
pub fn describe_reason(names: &Names, reason: HoldReason) -> String {
    match reason {
        HoldReason::StaleStates { joint } => format!("stale state of `{}`", names.joint(joint)),
        HoldReason::ServoFault { joint, flags } => format!("hardware fault {flags} of `{}`", names.joint(joint)),
        HoldReason::BusErrors { bus } => format!("repeated failures on bus `{}`", names.bus(bus)),
        HoldReason::StopRequested => "stop requested".into(),
    }
}

/// Writes one record as a JSON line.
pub fn write_json_line<W: Write>(out: &mut W, names: &Names, record: &TickRecord) -> io::Result<()> {
    serde_json::to_writer(&mut *out, &Line::new(names, record))?;
    out.write_all(b"\n")
}

/// The CSV form of the records: one header, then one row per record: `tick, time, mode,
/// guard, stance, margin, xcom_margin, com_x, com_y, com_z`, then `reach_error_E` per effector,
/// `q_measured_J` and `q_command_J` per joint, and the number of events.
pub struct CsvWriter<W: Write> {
    out: csv::Writer<W>,
    row: Vec<String>,
}

impl<W: Write> CsvWriter<W> {
    /// A writer for records named by `names`; writes the header.
    pub fn new(out: W, names: &Names) -> io::Result<Self> {
        let mut out = csv::Writer::from_writer(out);
        let mut header: Vec<String> =
            ["tick", "time", "mode", "guard", "stance", "margin", "xcom_margin", "com_x", "com_y", "com_z"]
                .map(String::from)
                .into();
        header.extend(names.effectors.iter().map(|e| format!("reach_error_{e}")));
        header.extend(names.joints.iter().map(|j| format!("q_measured_{j}")));
        header.extend(names.joints.iter().map(|j| format!("q_command_{j}")));
        header.push("events".into());
        out.write_record(&header)?;
        Ok(Self { row: Vec::with_capacity(header.len()), out })
    }

    /// Writes one record.
    pub fn write(&mut self, names: &Names, r: &TickRecord) -> io::Result<()> {
        let number = |x: f64| if x.is_finite() { x.to_string() } else { String::new() };
        self.row.clear();
        self.row.extend([
            r.tick.to_string(),
            r.time.to_string(),
            r.mode.name().to_string(),
            (r.guard_active as u8).to_string(),
            names.stance(r.stance).to_string(),
            number(r.margin),
            number(r.xcom_margin),
        ]);
        self.row.extend(r.com.iter().map(|&x| number(x)));
        self.row.extend(r.reach_error.iter().chain(&r.q_measured).chain(&r.q_command).map(|&x| number(x)));
        self.row.push((r.events.len() + r.events_dropped).to_string());
        self.out.write_record(&self.row)?;
        Ok(())
    }

    /// Flushes what is buffered.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aplomb_hal::FaultFlags;

    fn names() -> Names {
        Names {
            joints: vec!["r_ank_roll".into(), "head_pan".into()],
            effectors: vec!["hand".into()],
            stances: vec!["double".into(), "right".into()],
            buses: vec!["legs".into(), "upper".into()],
            servos: vec![(0, 17), (1, 19)],
        }
    }

    #[test]
    fn events_name_the_joint_its_bus_and_its_servo_id() {
        let names = names();
        let mut record = TickRecord::new(2, 1, 1);
        record.events.push(Event::ServoFault { joint: 0, flags: FaultFlags::OVERLOAD });
        record.events.push(Event::PolicyStarted { reason: HoldReason::BusErrors { bus: 1 } });
        record.events.push(Event::StanceChanged { stance: 1 });
        record.mode = Mode::Holding(HoldReason::ServoFault { joint: 1, flags: FaultFlags::OVERHEAT });
        let json = serde_json::to_value(Line::new(&names, &record)).unwrap();
        // the joint index 0 is r_ank_roll, servo 17 on legs — not servo 19, head_pan's
        assert_eq!(json["events"][0]["joint"], "r_ank_roll");
        assert_eq!(json["events"][0]["servo"], 17);
        assert_eq!(
            json["events"][1],
            serde_json::json!({"kind": "policy_started", "reason": {"kind": "bus_errors", "bus": "upper"}})
        );
        assert_eq!(json["events"][2]["stance"], "right");
        assert_eq!(json["reason"]["joint"], "head_pan");
        assert_eq!(json["reason"]["flags"], serde_json::json!(["overheat"]));
        // NaN margin and no target: null and left out
        assert!(json["margin"].is_null());
        assert_eq!(json["targets"], serde_json::json!({}));
    }

    #[test]
    fn the_csv_has_one_header_and_the_same_columns_in_every_row() {
        let names = names();
        let mut out = Vec::new();
        {
            let mut csv = CsvWriter::new(&mut out, &names).unwrap();
            let mut record = TickRecord::new(2, 1, 1);
            for k in 0..3 {
                record.tick = k;
                record.margin = if k == 1 { f64::NAN } else { 0.01 };
                csv.write(&names, &record).unwrap();
            }
            csv.flush().unwrap();
        }
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4);
        let width = lines[0].split(',').count();
        assert_eq!(width, 10 + 1 + 2 + 2 + 1);
        assert!(lines.iter().all(|l| l.split(',').count() == width), "{text}");
        assert!(lines[0].contains("q_measured_r_ank_roll") && lines[0].contains("reach_error_hand"));
        assert_eq!(lines[0].split(',').nth(6), Some("xcom_margin"));
        assert_eq!(lines[2].split(',').nth(5), Some(""), "a NaN margin is an empty cell");
    }
}
