//! The fixed-rate loop for real (or emulated) hardware: a dedicated thread with absolute
//! deadlines, tick statistics in fixed memory, telemetry written off the hot path, and a safe
//! stop on every way out.
//!
//! Timing is a dedicated thread rather than a tokio interval: tokio's timer has a resolution
//! of 1 ms, too coarse for 200–1000 Hz. The thread sleeps in slices of at most 5 ms (so a stop
//! is seen within 5 ms whatever the rate) to 200 µs before each deadline and spins the rest. A
//! tick that starts more than one period late is skipped (counted), never burst: the next
//! deadline is the next multiple of the period after now.
//!
//! Ways out, each ending with torque off on every bus ([`LoopStats::safe_stop`] says how):
//! - the duration ends, or [`Stop`] is raised — by SIGINT, SIGTERM, SIGHUP or SIGQUIT
//!   ([`stop_on_signals`]) or by a hook — : the safe stop ramps to rest, then torque goes off;
//! - the controller has no complete reading within [`LoopOptions::start_timeout`]: nothing was
//!   commanded; torque goes off (the run failed, and says which joints did not answer);
//! - a panic anywhere in a tick (the controller, the scenario, a hook) is caught: the safe
//!   stop runs on; a second panic, or a ramp that does not finish within
//!   [`LoopOptions::stop_grace`], switches torque off at once.
//!
//! Telemetry: the loop copies each tick's record into one of a pool of preallocated records
//! and hands it to a writer thread, which gives it to a [`RecordSink`] and returns the record
//! to the pool. Nothing allocates in the loop; if the pool ran dry a record would be counted
//! as dropped, and a sink that fails (a full disk) has its first error and the records it
//! lost counted, never silently. Every fault the controller records is tallied per bus and
//! per servo ([`FaultTally`]) with its first and last time.

use std::any::Any;
use std::io;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use aplomb_control::{Bus, Controller, Event, HoldReason, Mode, TickRecord};
use aplomb_hal::{ContactSet, ErrorKind, FaultFlags};
use aplomb_report::Names;

use crate::scenario::{Player, Scenario};
use crate::stats::TimeHistogram;

/// Timing, telemetry and outcome of a real-time run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct LoopStats {
    /// Rate asked for, Hz.
    pub rate: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Deadlines skipped because a tick started more than a period late.
    pub skipped: u64,
    /// Tick compute-time budget, s (the period unless configured).
    pub budget: f64,
    /// Ticks whose compute time exceeded the budget.
    pub overruns: u64,
    /// Tick compute time, s.
    pub compute: Percentiles,
    /// Lateness of tick starts against their deadlines, s.
    pub jitter: Percentiles,
    /// Telemetry records written.
    pub records_written: u64,
    /// Telemetry records dropped because the pool ran dry (0: none).
    pub records_dropped: u64,
    /// Telemetry records the sink could not write (a full disk), and its first error.
    pub records_lost: u64,
    /// The sink's first error, naming the file.
    pub telemetry_error: Option<String>,
    /// Why the loop ended: `duration`, `signal SIGHUP`, `stop requested`, `panic: …`, `not
    /// started: …`.
    pub ended_by: String,
    /// The first fault that started the controller's fault policy, if any.
    pub fault: Option<String>,
    /// How torque went off: `ramped to rest, then torque off`, `torque off at once (…)`, or
    /// the buses that refused.
    pub safe_stop: String,
    /// Mode of the controller at the end.
    pub final_mode: String,
    /// Ticks whose code panicked (caught; their record is missing and counted here).
    pub panicked_ticks: u64,
    /// Errors per bus and per servo.
    pub faults: FaultReport,
}

/// p50, p99 and the maximum of a duration, s.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

impl From<[f64; 3]> for Percentiles {
    fn from([p50, p99, max]: [f64; 3]) -> Self {
        Self { p50, p99, max }
    }
}

impl LoopStats {
    /// `true` when the run went as asked: it ended by its duration or a requested stop
    /// (SIGINT, SIGTERM, a client), no fault policy ran, nothing panicked, the safe stop
    /// switched torque off everywhere and no telemetry record was lost.
    pub fn clean(&self) -> bool {
        self.exit_code() == 0
    }

    /// The process exit code for this run: 0 when clean; 128 + n after SIGHUP or SIGQUIT (the
    /// session was lost or killed, not stopped by its user); 1 for a fault, a panic, a run that
    /// never started, torque that could not be switched off, or lost telemetry.
    pub fn exit_code(&self) -> i32 {
        let failed = self.fault.is_some()
            || self.panicked_ticks > 0
            || self.ended_by.starts_with("not started")
            || self.ended_by.starts_with("panic")
            || self.safe_stop.contains("FAILED")
            || !self.safe_stop.starts_with("ramped") && !self.safe_stop.starts_with("nothing")
            || self.records_dropped + self.records_lost > 0;
        match self.ended_by.as_str() {
            _ if failed => 1,
            "signal SIGHUP" => 128 + SIGHUP,
            "signal SIGQUIT" => 128 + SIGQUIT,
            _ => 0,
        }
    }
}

impl std::fmt::Display for LoopStats {
    /// The figures as a table for the terminal, times in µs.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let us = |x: f64| x * 1e6;
        writeln!(f, "ended by      {}", self.ended_by)?;
        if let Some(fault) = &self.fault {
            writeln!(f, "fault         {fault}")?;
        }
        writeln!(f, "safe stop     {}", self.safe_stop)?;
        writeln!(f, "final mode    {}", self.final_mode)?;
        writeln!(
            f,
            "ticks         {} at {} Hz, {} skipped, {} over the {:.0} µs budget",
            self.ticks,
            self.rate,
            self.skipped,
            self.overruns,
            self.budget * 1e6
        )?;
        for (name, p) in [("tick compute", self.compute), ("start jitter", self.jitter)] {
            writeln!(f, "{name:13} p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs", us(p.p50), us(p.p99), us(p.max))?;
        }
        for bus in &self.faults.buses {
            writeln!(
                f,
                "bus errors    `{}`: {} failed transactions, {:.3}–{:.3} s",
                bus.bus, bus.errors, bus.first, bus.last
            )?;
        }
        for s in &self.faults.servos {
            let kinds: Vec<String> = s.kinds.iter().map(|(k, n)| format!("{n} {k}")).collect();
            let mut flags =
                if s.fault_flags.is_empty() { String::new() } else { format!("; faults {}", s.fault_flags.join("|")) };
            if s.reboots + s.reboots_failed > 0 {
                flags += &format!("; rebooted {} time(s), {} failed", s.reboots + s.reboots_failed, s.reboots_failed);
            }
            writeln!(
                f,
                "servo errors  `{}` ({} on `{}`): {} ({}){flags}, {:.3}–{:.3} s",
                s.joint,
                s.servo,
                s.bus,
                s.errors,
                kinds.join(", "),
                s.first,
                s.last
            )?;
        }
        if let Some(e) = &self.telemetry_error {
            writeln!(f, "telemetry     ERROR {e}; {} records lost", self.records_lost)?;
        }
        write!(f, "telemetry     {} records written, {} dropped", self.records_written, self.records_dropped)
    }
}

const SIGHUP: i32 = signal_hook::consts::SIGHUP;
const SIGQUIT: i32 = signal_hook::consts::SIGQUIT;
const SIGINT: i32 = signal_hook::consts::SIGINT;
const SIGTERM: i32 = signal_hook::consts::SIGTERM;

/// Where the loop's time comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LoopClock {
    /// The monotonic clock: ticks at their deadlines.
    #[default]
    Wall,
    /// Simulated time: each tick runs at its deadline at once, without waiting (tests, and
    /// the simulated backend faster than real time).
    Simulated,
}

/// Options of [`run_realtime`]; [`LoopOptions::check`] refuses values out of range.
#[derive(Clone, Debug)]
pub struct LoopOptions {
    /// Control rate, Hz (1–2000).
    pub rate: f64,
    /// Stop (safely) after this long, s (at most 30 days); `None` runs until the stop flag.
    pub duration: Option<f64>,
    /// After a stop is asked for, give the safe stop this long before torque goes off at once, s.
    pub stop_grace: f64,
    /// Give up when the controller has no complete reading after this long, s.
    pub start_timeout: f64,
    /// Telemetry records in the pool.
    pub pool: usize,
    /// Compute-time budget of one tick, s; a tick over it counts as an overrun. `None`: the
    /// period.
    pub budget: Option<f64>,
    /// Where time comes from.
    pub clock: LoopClock,
    /// Test hook: panic inside tick number N (0-based), to prove the safe stop after a panic.
    #[doc(hidden)]
    pub panic_at_tick: Option<u64>,
}

impl Default for LoopOptions {
    fn default() -> Self {
        Self {
            rate: 200.0,
            duration: None,
            stop_grace: 5.0,
            start_timeout: 3.0,
            pool: 4096,
            budget: None,
            clock: LoopClock::Wall,
            panic_at_tick: None,
        }
    }
}

/// The longest run the loop takes, s (30 days).
pub const MAX_DURATION: f64 = 30.0 * 86_400.0;

impl LoopOptions {
    /// Checks every option; the message names the option as the command line spells it.
    pub fn check(&self) -> Result<(), String> {
        if !(self.rate.is_finite() && (1.0..=2000.0).contains(&self.rate)) {
            return Err(format!("--rate {}: expected a rate from 1 to 2000 Hz", self.rate));
        }
        if let Some(d) = self.duration {
            if !(d.is_finite() && d > 0.0 && d <= MAX_DURATION) {
                return Err(format!("--duration {d}: expected a time in (0, {MAX_DURATION}] s"));
            }
        }
        if let Some(b) = self.budget {
            if !(b.is_finite() && b > 0.0 && b <= 1.0) {
                return Err(format!("--budget-ms {}: expected a budget in (0, 1000] ms", b * 1e3));
            }
        }
        for (name, x) in [("stop grace", self.stop_grace), ("start timeout", self.start_timeout)] {
            if !(x.is_finite() && x > 0.0 && x <= 3600.0) {
                return Err(format!("{name} {x}: expected a time in (0, 3600] s"));
            }
        }
        if !(2..=1 << 20).contains(&self.pool) {
            return Err(format!("telemetry pool {}: expected 2 to 1048576 records", self.pool));
        }
        Ok(())
    }
}

/// Why a stop was asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopCause {
    /// A signal (its number).
    Signal(i32),
    /// The program (a hook, a client, the caller).
    Requested,
}

/// The stop flag of a loop: raised by signals, hooks or the caller; the loop runs the safe
/// stop when it sees it. Cheap to clone (one shared atomic).
#[derive(Clone, Debug, Default)]
pub struct Stop(Arc<AtomicUsize>);

const REQUESTED: usize = 1 << 16;

impl Stop {
    /// A flag not raised.
    pub fn new() -> Self {
        Self::default()
    }
    /// Asks for the safe stop.
    pub fn request(&self) {
        let _ = self.0.compare_exchange(0, REQUESTED, Ordering::SeqCst, Ordering::SeqCst);
    }
    /// Why a stop was asked for, if it was.
    pub fn cause(&self) -> Option<StopCause> {
        match self.0.load(Ordering::SeqCst) {
            0 => None,
            REQUESTED => Some(StopCause::Requested),
            n => Some(StopCause::Signal(n as i32)),
        }
    }
    /// `true` once a stop was asked for.
    pub fn is_raised(&self) -> bool {
        self.cause().is_some()
    }
}

/// Raises `stop` on SIGINT (Ctrl-C), SIGTERM, SIGHUP (a terminal or SSH session that goes
/// away) and SIGQUIT, each remembered by its number. The handlers only store an integer;
/// the loop does the rest. After this the process no longer dies of these signals: the loop
/// runs its safe stop and returns (SIGKILL still kills it).
pub fn stop_on_signals(stop: &Stop) -> io::Result<()> {
    for signal in [SIGINT, SIGTERM, SIGHUP, SIGQUIT] {
        signal_hook::flag::register_usize(signal, stop.0.clone(), signal as usize)?;
    }
    Ok(())
}

fn signal_name(n: i32) -> String {
    match n {
        SIGINT => "SIGINT".into(),
        SIGTERM => "SIGTERM".into(),
        SIGHUP => "SIGHUP".into(),
        SIGQUIT => "SIGQUIT".into(),
        n => format!("signal {n}"),
    }
}

/// What a caller adds to each tick of [`run_realtime`]: commands from outside the loop (a
/// teleoperation server), measured contacts (a foot-sensor board), a look at each record.
/// Every method but [`summary`](Self::summary) runs on the loop's thread, inside the tick's
/// budget: none may block or allocate.
pub trait LoopHook {
    /// Before the tick, after the scenario's events: change the controller's goals. A hook
    /// that raises `stop` asks for the safe stop.
    fn before_tick(&mut self, controller: &mut Controller, now: f64, stop: &Stop) {
        let _ = (controller, now, stop);
    }
    /// The measured ground contacts of this tick, written into `out` (cleared on entry);
    /// `false` when there is no contact sensor (the controller then uses its soles).
    fn contacts(&mut self, out: &mut ContactSet, now: f64) -> bool {
        let _ = (out, now);
        false
    }
    /// After the tick, with its record.
    fn after_tick(&mut self, record: &TickRecord) {
        let _ = record;
    }
    /// What the hook has to add to the run's summary, after the run.
    fn summary(&self) -> Option<serde_json::Value> {
        None
    }
}

/// A [`LoopHook`] that adds nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoHook;

impl LoopHook for NoHook {}

/// Where the loop's records go, on the writer thread (it may block and allocate there).
pub trait RecordSink: Send + 'static {
    /// Writes one record.
    fn write(&mut self, record: &TickRecord) -> io::Result<()>;
    /// Flushes at the end of the run.
    fn finish(&mut self) -> io::Result<()>;
}

/// A sink that keeps nothing (tests).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoSink;

impl RecordSink for NoSink {
    fn write(&mut self, _: &TickRecord) -> io::Result<()> {
        Ok(())
    }
    fn finish(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// Errors of one bus over a run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct BusTally {
    /// The bus.
    pub bus: String,
    /// Failed group transactions.
    pub errors: u64,
    /// Time of the first and the last, s.
    pub first: f64,
    /// See `first`.
    pub last: f64,
}

/// Errors and faults of one servo over a run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ServoTally {
    /// Its joint.
    pub joint: String,
    /// Its bus.
    pub bus: String,
    /// Its id on the bus.
    pub servo: u16,
    /// Ticks without a valid state from it.
    pub errors: u64,
    /// Those ticks by cause (`timeout`, `checksum`, `out_of_range`, …).
    pub kinds: std::collections::BTreeMap<String, u64>,
    /// Ticks in which it reported a hardware fault.
    pub faults: u64,
    /// The hardware faults it reported.
    pub fault_flags: Vec<String>,
    /// Reboots by the fault policy after which it answered again, and those it did not.
    pub reboots: u64,
    /// See `reboots`.
    pub reboots_failed: u64,
    /// Time of the first and the last error or fault, s.
    pub first: f64,
    /// See `first`.
    pub last: f64,
}

/// Errors per bus and per servo (only those with any).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct FaultReport {
    /// Per bus.
    pub buses: Vec<BusTally>,
    /// Per servo.
    pub servos: Vec<ServoTally>,
}

/// The running tally behind a [`FaultReport`], indexed, in memory taken before the loop.
#[derive(Clone, Debug)]
pub struct FaultTally {
    bus: Vec<(u64, f64, f64)>,
    /// per joint: error count per kind (KINDS), faults, flags, first, last
    joint: Vec<([u64; KINDS], u64, FaultFlags, f64, f64)>,
    /// per joint: reboots that worked, and that did not
    reboots: Vec<(u64, u64)>,
}

const KINDS: usize = 8;
const KIND_NAMES: [&str; KINDS] =
    ["timeout", "no_response", "checksum", "servo_fault", "bus", "protocol", "out_of_range", "other"];

fn kind_index(kind: ErrorKind) -> usize {
    match kind {
        ErrorKind::Timeout => 0,
        ErrorKind::NoResponse => 1,
        ErrorKind::Checksum => 2,
        ErrorKind::ServoFault(_) => 3,
        ErrorKind::Bus => 4,
        ErrorKind::Protocol => 5,
        _ => 7,
    }
}

impl FaultTally {
    /// A tally for `nbus` buses and `nq` joints.
    pub fn new(nbus: usize, nq: usize) -> Self {
        Self {
            bus: vec![(0, f64::NAN, f64::NAN); nbus],
            joint: vec![([0; KINDS], 0, FaultFlags::NONE, f64::NAN, f64::NAN); nq],
            reboots: vec![(0, 0); nq],
        }
    }

    /// Counts what `record` reports. Allocates nothing.
    pub fn observe(&mut self, record: &TickRecord) {
        let t = record.time;
        let stamp = |first: &mut f64, last: &mut f64| {
            if first.is_nan() {
                *first = t;
            }
            *last = t;
        };
        for e in &record.events {
            match *e {
                Event::BusError { bus, .. } => {
                    if let Some((n, first, last)) = self.bus.get_mut(bus) {
                        *n += 1;
                        stamp(first, last);
                    }
                }
                Event::ServoFault { joint, flags } => {
                    if let Some((_, faults, all, first, last)) = self.joint.get_mut(joint) {
                        *faults += 1;
                        *all |= flags;
                        stamp(first, last);
                    }
                }
                Event::ServoRebooted { joint, ok } => {
                    if let Some((worked, failed)) = self.reboots.get_mut(joint) {
                        *if ok { worked } else { failed } += 1;
                    }
                    if let Some((_, _, _, first, last)) = self.joint.get_mut(joint) {
                        stamp(first, last);
                    }
                }
                _ => {}
            }
        }
        for (j, error) in record.joint_error.iter().enumerate() {
            let Some(kind) = error else { continue };
            let Some((kinds, _, _, first, last)) = self.joint.get_mut(j) else { continue };
            let out_of_range =
                record.events.iter().any(|e| matches!(*e, Event::OutOfRange { joint, .. } if joint == j));
            kinds[if out_of_range { 6 } else { kind_index(*kind) }] += 1;
            stamp(first, last);
        }
    }

    /// The tally by name.
    pub fn report(&self, names: &Names) -> FaultReport {
        let bus_name = |b: usize| names.buses.get(b).cloned().unwrap_or_else(|| format!("bus {b}"));
        let buses = self
            .bus
            .iter()
            .enumerate()
            .filter(|(_, t)| t.0 > 0)
            .map(|(b, &(errors, first, last))| BusTally { bus: bus_name(b), errors, first, last })
            .collect();
        let servos = self
            .joint
            .iter()
            .enumerate()
            .filter(|(j, t)| t.0.iter().sum::<u64>() + t.1 + self.reboots[*j].0 + self.reboots[*j].1 > 0)
            .map(|(j, (kinds, faults, flags, first, last))| {
                let (bus, servo) = names.servos.get(j).copied().unwrap_or((usize::MAX, 0));
                ServoTally {
                    joint: names.joints.get(j).cloned().unwrap_or_else(|| format!("joint {j}")),
                    bus: bus_name(bus),
                    servo,
                    errors: kinds.iter().sum(),
                    kinds: KIND_NAMES
                        .iter()
                        .zip(kinds)
                        .filter(|(_, &n)| n > 0)
                        .map(|(k, &n)| (k.to_string(), n))
                        .collect(),
                    faults: *faults,
                    fault_flags: flags.names().map(String::from).collect(),
                    reboots: self.reboots[j].0,
                    reboots_failed: self.reboots[j].1,
                    first: *first,
                    last: *last,
                }
            })
            .collect();
        FaultReport { buses, servos }
    }
}

/// Runs `controller` on `buses` at `options.rate` until the duration ends or `stop` is
/// raised, then runs the safe stop (ramp to rest, torque off) and returns the figures and the
/// sink. `scenario` plays its events; `hook` runs around each tick; `names` name the buses and
/// servos in the fault report. Refuses options out of range before anything is sent.
#[allow(clippy::too_many_arguments)] // the loop's parts, each a different borrow
pub fn run_realtime<S: RecordSink>(
    controller: &mut Controller,
    buses: &mut [&mut dyn Bus],
    scenario: Option<&Scenario>,
    stop: &Stop,
    options: &LoopOptions,
    names: &Names,
    sink: S,
    hook: &mut dyn LoopHook,
) -> io::Result<(LoopStats, S)> {
    options.check().map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
    let period = 1.0 / options.rate;
    let writer = Writer::start(controller.record(), options, sink)?;
    let mut player = scenario.map(|s| Player::new(s, controller));
    let mut tally = FaultTally::new(buses.len(), controller.model().nq);
    let (mut compute, mut lateness) = (TimeHistogram::default(), TimeHistogram::default());
    let budget = options.budget.unwrap_or(period);
    let mut stats = LoopStats { rate: options.rate, budget, ..Default::default() };
    let start = Instant::now();
    let clock_now = |deadline: f64| match options.clock {
        LoopClock::Wall => start.elapsed().as_secs_f64(),
        LoopClock::Simulated => deadline,
    };
    let mut deadline = 0.0f64;
    let mut stop_asked: Option<f64> = None;
    let mut contacts = ContactSet::default();
    let mut panics = 0u32;
    let mut forced_off: Option<&'static str> = None;
    loop {
        if options.clock == LoopClock::Wall {
            // a stop not yet seen ends the wait early; once it is, ticks keep their rate
            wait_until(start, deadline, stop_asked.is_none().then_some(stop));
        }
        let now = clock_now(deadline);
        let late = now - deadline;
        if late > period {
            // skip, never burst
            let missed = (late / period).floor();
            stats.skipped += missed as u64;
            deadline += missed * period;
        }
        lateness.record(now - deadline);

        if stop_asked.is_none() {
            let why = match stop.cause() {
                Some(StopCause::Signal(n)) => Some(format!("signal {}", signal_name(n))),
                Some(StopCause::Requested) => Some("stop requested".to_string()),
                None if options.duration.is_some_and(|d| now >= d) => Some("duration".to_string()),
                None if controller.mode() == Mode::WaitingForStates && now >= options.start_timeout => {
                    Some(format!("not started: {}", why_not_started(controller.record(), names, options.start_timeout)))
                }
                None => None,
            };
            if let Some(why) = why {
                stop_asked = Some(now);
                stats.ended_by = why;
                controller.request_stop(now);
            }
        }
        let tick_start = Instant::now();
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            if let (Some(p), Some(s), None) = (player.as_mut(), scenario, stop_asked) {
                p.play(s, controller, None, now);
            }
            if stop_asked.is_none() {
                hook.before_tick(controller, now, stop);
            }
            contacts.clear();
            let measured = hook.contacts(&mut contacts, now);
            if options.panic_at_tick == Some(stats.ticks) {
                panic!("injected panic at tick {} (test hook)", stats.ticks);
            }
            let record = controller.tick(buses, measured.then_some(&contacts), now);
            hook.after_tick(record);
        }));
        let elapsed = tick_start.elapsed().as_secs_f64();
        stats.ticks += 1;
        match outcome {
            Ok(()) => {
                let record = controller.record();
                tally.observe(record);
                if stats.fault.is_none() {
                    stats.fault = first_fault(record, names);
                }
                writer.send(record, &mut stats);
            }
            Err(payload) => {
                stats.panicked_ticks += 1;
                panics += 1;
                let message = panic_message(&*payload);
                if panics == 1 {
                    eprintln!("aplomb: a tick panicked ({message}); running the safe stop");
                    if stop_asked.is_none() {
                        stop_asked = Some(now);
                        stats.ended_by = format!("panic: {message}");
                    }
                    if catch_unwind(AssertUnwindSafe(|| controller.request_stop(now))).is_err() {
                        forced_off = Some("torque off at once (the controller panicked again)");
                        break;
                    }
                } else {
                    forced_off = Some("torque off at once (a tick panicked again during the safe stop)");
                    break;
                }
            }
        }
        compute.record(elapsed);
        if elapsed > budget {
            stats.overruns += 1;
        }
        let done = match (controller.mode(), stop_asked) {
            (Mode::TorqueOff(_), _) => true,
            (_, Some(t)) if now - t > options.stop_grace => {
                forced_off = Some("torque off at once (the ramp to rest did not finish within the stop grace)");
                true
            }
            _ => false,
        };
        if done {
            if stats.ended_by.is_empty() {
                // the controller's own fault policy ended in torque off
                stats.ended_by = "fault policy (torque off)".to_string();
            }
            break;
        }
        deadline += period;
    }
    stats.safe_stop = safe_stop(controller, buses, forced_off, names);
    stats.final_mode = controller.mode().name().into();
    stats.compute = compute.summary().into();
    stats.jitter = lateness.summary().into();
    stats.faults = tally.report(names);
    let sink = writer.finish(&mut stats)?;
    Ok((stats, sink))
}

/// Waits until `deadline` (s after `start`): sleeps in slices of at most 5 ms, spins the last
/// 200 µs; returns early when `stop` is given and raised.
fn wait_until(start: Instant, deadline: f64, stop: Option<&Stop>) {
    loop {
        let left = deadline - start.elapsed().as_secs_f64();
        if left <= 0.0 || stop.is_some_and(Stop::is_raised) {
            return;
        }
        if left > 2e-4 {
            std::thread::sleep(Duration::from_secs_f64((left - 2e-4).min(5e-3)));
        } else {
            std::hint::spin_loop();
        }
    }
}

/// Makes sure torque is off at the end and says how it went off (and which buses refused).
fn safe_stop(controller: &mut Controller, buses: &mut [&mut dyn Bus], forced: Option<&str>, names: &Names) -> String {
    let how = if controller.is_torque_off() && forced.is_none() {
        if controller.has_started() {
            "ramped to rest, then torque off"
        } else {
            "nothing was commanded; torque off"
        }
    } else {
        let why = forced.unwrap_or("torque off at once");
        if catch_unwind(AssertUnwindSafe(|| controller.torque_off_now(buses))).is_err() {
            return format!("{why}; FAILED: switching torque off panicked");
        }
        why
    };
    let refused: Vec<String> = controller
        .torque_off_failures()
        .map(|(b, e)| format!("`{}` ({e})", names.buses.get(b).map_or("?", String::as_str)))
        .collect();
    if refused.is_empty() {
        how.into()
    } else {
        format!("{how}; FAILED on bus {}: its servos may still hold torque", refused.join(", "))
    }
}

/// Which joints kept the controller from starting, from its last record.
fn why_not_started(record: &TickRecord, names: &Names, timeout: f64) -> String {
    let mut parts: Vec<String> = record
        .events
        .iter()
        .filter_map(|e| match e {
            Event::StartRefused { .. } | Event::OutOfRange { .. } => Some(aplomb_report::describe(names, e)),
            _ => None,
        })
        .collect();
    let silent: Vec<&str> = record
        .joint_error
        .iter()
        .enumerate()
        .filter(|(_, e)| e.is_some_and(|k| k != ErrorKind::Protocol))
        .map(|(j, _)| names.joints.get(j).map_or("?", String::as_str))
        .collect();
    if !silent.is_empty() {
        parts.push(format!("no valid state from {}", silent.join(", ")));
    }
    if parts.is_empty() {
        parts.push("every servo answered, but not all within one watchdog period".into());
    }
    format!("no complete reading within {timeout} s ({})", parts.join("; "))
}

/// The fault that started the policy in this record, named.
fn first_fault(record: &TickRecord, names: &Names) -> Option<String> {
    record.events.iter().find_map(|e| match e {
        Event::PolicyStarted { reason } if *reason != HoldReason::StopRequested => {
            Some(format!("t = {:.3} s: {}", record.time, aplomb_report::describe_reason(names, *reason)))
        }
        _ => None,
    })
}

fn panic_message(payload: &(dyn Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// The telemetry writer thread and its pool of preallocated records.
struct Writer<S> {
    free: mpsc::Receiver<Box<TickRecord>>,
    full: Option<mpsc::SyncSender<Box<TickRecord>>>,
    wait: bool,
    thread: std::thread::JoinHandle<(S, u64, u64, Option<String>)>,
}

impl<S: RecordSink> Writer<S> {
    fn start(template: &TickRecord, options: &LoopOptions, mut sink: S) -> io::Result<Self> {
        // bounded channels: their slots are taken here, so a send in the loop never allocates
        let (free_tx, free) = mpsc::sync_channel::<Box<TickRecord>>(options.pool);
        let (full, full_rx) = mpsc::sync_channel::<Box<TickRecord>>(options.pool);
        for _ in 0..options.pool {
            let _ = free_tx.send(Box::new(template.clone()));
        }
        let every = options.rate.round().max(1.0) as u64;
        let thread = std::thread::Builder::new().name("aplomb-telemetry".into()).spawn(move || {
            // the writer inherits a real-time loop's policy: a slow disk must not compete with it
            crate::rt::normal_priority();
            use std::io::IsTerminal as _;
            let progress = std::io::stderr().is_terminal();
            let (mut written, mut lost, mut error) = (0u64, 0u64, None::<String>);
            for record in full_rx {
                match sink.write(&record) {
                    Ok(()) => written += 1,
                    Err(e) => {
                        lost += 1;
                        error.get_or_insert_with(|| e.to_string());
                    }
                }
                // a progress line once a second, from this thread, never from the loop
                if progress && (written + lost).is_multiple_of(every) {
                    eprint!(
                        "\rt = {:7.1} s  {:16}  margin {:7.1} mm  ticks {}",
                        record.time,
                        record.mode.name(),
                        record.margin * 1e3,
                        written + lost
                    );
                }
                let _ = free_tx.try_send(record);
            }
            if let Err(e) = sink.finish() {
                error.get_or_insert_with(|| e.to_string());
            }
            if progress {
                eprintln!();
            }
            (sink, written, lost, error)
        })?;
        Ok(Self { free, full: Some(full), thread, wait: options.clock == LoopClock::Simulated })
    }

    /// Hands a copy of `record` to the writer; in simulated time it waits for a free slot (no
    /// deadline to keep), in real time a record finding none is counted as dropped.
    fn send(&self, record: &TickRecord, stats: &mut LoopStats) {
        let slot = if self.wait { self.free.recv().map_err(|_| ()) } else { self.free.try_recv().map_err(|_| ()) };
        match (slot, &self.full) {
            (Ok(mut slot), Some(full)) => {
                slot.copy_from(record);
                if full.try_send(slot).is_err() {
                    stats.records_dropped += 1;
                }
            }
            _ => stats.records_dropped += 1,
        }
    }

    fn finish(mut self, stats: &mut LoopStats) -> io::Result<S> {
        drop(self.full.take());
        let (sink, written, lost, error) =
            self.thread.join().map_err(|_| io::Error::other("the telemetry writer panicked"))?;
        stats.records_written = written;
        stats.records_lost = lost;
        stats.telemetry_error = error;
        Ok(sink)
    }
}
