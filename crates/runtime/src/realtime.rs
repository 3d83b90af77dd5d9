//! The fixed-rate loop for real (or emulated) hardware: a dedicated thread with absolute
//! deadlines, tick statistics, lossless telemetry written off the hot path, and the safe stop
//! on Ctrl-C or SIGTERM.
//!
//! Timing is a dedicated thread rather than a tokio interval: tokio's timer has a resolution
//! of 1 ms, too coarse for 200–1000 Hz. The thread sleeps to 200 µs before each deadline and
//! spins the rest. A tick that starts more than one period late is skipped (counted), never
//! burst: the next deadline is the next multiple of the period after now. tokio waits for the
//! signals and raises the stop flag; it computes nothing.
//!
//! Telemetry: the loop copies each tick's record into one of a pool of preallocated records
//! and hands it to a writer thread, which writes one JSON line per record and returns the
//! record to the pool. Nothing allocates in the loop; if the pool ever ran dry the record
//! would be counted as dropped and reported in the summary, never lost silently. The log is
//! flushed on every way out.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use aplomb_control::{Bus, Controller, Mode, TickRecord};
use aplomb_hal::ContactSet;

use crate::report::telemetry_line;
use crate::run::Player;
use crate::scenario::Scenario;

/// Timing and telemetry figures of a real-time run.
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
    /// Tick compute time, s: p50, p99, max.
    pub compute: [f64; 3],
    /// Lateness of tick starts against their deadlines, s: p50, p99, max.
    pub jitter: [f64; 3],
    /// Telemetry records written.
    pub records_written: u64,
    /// Telemetry records dropped (pool exhausted); 0 means the log is complete.
    pub records_dropped: u64,
    /// Why the loop ended.
    pub ended_by: String,
    /// Mode of the controller at the end.
    pub final_mode: String,
}

impl std::fmt::Display for LoopStats {
    /// The figures as a table for the terminal, times in µs.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let us = |x: f64| x * 1e6;
        writeln!(f, "ended by      {}", self.ended_by)?;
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
        for (name, [p50, p99, max]) in [("tick compute", self.compute), ("start jitter", self.jitter)] {
            writeln!(f, "{name:13} p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs", us(p50), us(p99), us(max))?;
        }
        write!(f, "telemetry     {} records written, {} dropped", self.records_written, self.records_dropped)
    }
}

/// Options of [`run_realtime`].
#[derive(Clone, Debug)]
pub struct LoopOptions {
    /// Control rate, Hz.
    pub rate: f64,
    /// Stop (safely) after this long, s; `None` runs until the stop flag.
    pub duration: Option<f64>,
    /// After a stop is asked for, give the safe stop this long before leaving, s.
    pub stop_grace: f64,
    /// Telemetry records in the pool.
    pub pool: usize,
    /// Compute-time budget of one tick, s; a tick over it counts as an overrun. `None`: the
    /// period.
    pub budget: Option<f64>,
}

impl Default for LoopOptions {
    fn default() -> Self {
        Self { rate: 200.0, duration: None, stop_grace: 5.0, pool: 4096, budget: None }
    }
}

/// What a caller adds to each tick of [`run_realtime`]: commands from outside the loop (a
/// teleoperation server), measured contacts (a foot-sensor board), a look at each record.
/// Every method runs on the loop's thread, inside the tick's budget: none may block or
/// allocate.
pub trait LoopHook {
    /// Before the tick, after the scenario's events: change the controller's goals. A hook
    /// that raises `stop` asks for the safe stop.
    fn before_tick(&mut self, controller: &mut Controller, now: f64, stop: &AtomicBool) {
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
}

/// A [`LoopHook`] that adds nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoHook;

impl LoopHook for NoHook {}

/// Raises `flag` on Ctrl-C or SIGTERM, from a small tokio runtime on its own thread.
pub fn stop_on_signals(flag: Arc<AtomicBool>) -> io::Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    std::thread::Builder::new().name("aplomb-signals".into()).spawn(move || {
        runtime.block_on(async move {
            #[cfg(unix)]
            let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(_) => return,
            };
            #[cfg(unix)]
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
            #[cfg(not(unix))]
            let _ = tokio::signal::ctrl_c().await;
            flag.store(true, Ordering::SeqCst);
        })
    })?;
    Ok(())
}

/// Runs `controller` on `buses` at `options.rate` until the duration ends or `stop` is
/// raised, then runs the safe stop (ramp to rest, torque off) and returns the figures.
/// Telemetry goes to `telemetry` as JSON lines, one per tick; `hook` runs around each tick.
pub fn run_realtime(
    controller: &mut Controller,
    buses: &mut [&mut dyn Bus],
    scenario: Option<&Scenario>,
    stop: &AtomicBool,
    options: &LoopOptions,
    telemetry: &Path,
    hook: &mut dyn LoopHook,
) -> io::Result<LoopStats> {
    let period = 1.0 / options.rate;
    let joints = controller.model().joint_name.clone();
    let effectors: Vec<String> = controller.spec().effectors.iter().map(|e| e.name.clone()).collect();
    let template = controller.record().clone();

    // the telemetry pool and its writer
    let (free_tx, free_rx) = mpsc::channel::<Box<TickRecord>>();
    let (full_tx, full_rx) = mpsc::channel::<Box<TickRecord>>();
    for _ in 0..options.pool.max(2) {
        let _ = free_tx.send(Box::new(template.clone()));
    }
    let file = BufWriter::new(File::create(telemetry)?);
    let every = options.rate.round().max(1.0) as u64;
    let writer = std::thread::Builder::new().name("aplomb-telemetry".into()).spawn(move || -> io::Result<u64> {
        use std::io::IsTerminal as _;
        let progress = std::io::stderr().is_terminal();
        let mut file = file;
        let mut written = 0u64;
        for record in full_rx {
            serde_json::to_writer(&mut file, &telemetry_line(&joints, &effectors, &record))?;
            file.write_all(b"\n")?;
            written += 1;
            // a progress line once a second, from this thread, never from the loop
            if progress && written.is_multiple_of(every) {
                eprint!(
                    "\rt = {:7.1} s  {:16}  margin {:7.1} mm  ticks {written}",
                    record.time,
                    record.mode.name(),
                    record.margin * 1e3
                );
            }
            let _ = free_tx.send(record);
        }
        file.flush()?;
        if progress {
            eprintln!();
        }
        Ok(written)
    })?;

    let mut player = scenario.map(|s| Player::new(s, controller.spec()));
    let capacity = options.duration.map_or(1 << 16, |d| (d * options.rate) as usize + 16);
    let mut compute = Vec::with_capacity(capacity);
    let mut lateness = Vec::with_capacity(capacity);
    let budget = options.budget.unwrap_or(period);
    let mut stats = LoopStats { rate: options.rate, budget, ..Default::default() };
    let start = Instant::now();
    let mut deadline = 0.0f64;
    let mut stop_asked: Option<f64> = None;
    let mut contacts = ContactSet::default();
    loop {
        // wait for the deadline: sleep, then spin the last 200 µs
        loop {
            let now = start.elapsed().as_secs_f64();
            let left = deadline - now;
            if left <= 0.0 {
                break;
            }
            if left > 2e-4 {
                std::thread::sleep(Duration::from_secs_f64(left - 2e-4));
            } else {
                std::hint::spin_loop();
            }
        }
        let now = start.elapsed().as_secs_f64();
        let late = now - deadline;
        if late > period {
            // skip, never burst
            let missed = (late / period).floor();
            stats.skipped += missed as u64;
            deadline += missed * period;
        }
        lateness.push(now - deadline);

        if stop_asked.is_none() && (stop.load(Ordering::SeqCst) || options.duration.is_some_and(|d| now >= d)) {
            stop_asked = Some(now);
            stats.ended_by = if stop.load(Ordering::SeqCst) { "stop signal".into() } else { "duration".into() };
            controller.request_stop(now);
        }
        if let (Some(p), Some(s)) = (player.as_mut(), scenario) {
            if stop_asked.is_none() {
                p.play(s, controller, None, now);
            }
        }
        let tick_start = Instant::now();
        if stop_asked.is_none() {
            hook.before_tick(controller, now, stop);
        }
        contacts.clear();
        let measured = hook.contacts(&mut contacts, now);
        let record = controller.tick(buses, measured.then_some(&contacts), now);
        hook.after_tick(record);
        let elapsed = tick_start.elapsed().as_secs_f64();
        match free_rx.try_recv() {
            Ok(mut slot) => {
                slot.copy_from(record);
                let _ = full_tx.send(slot);
            }
            Err(_) => stats.records_dropped += 1,
        }
        compute.push(elapsed);
        if elapsed > budget {
            stats.overruns += 1;
        }
        stats.ticks += 1;
        let done = match (controller.mode(), stop_asked) {
            (Mode::TorqueOff(_), _) => true,
            (Mode::Holding(_), Some(_)) => true,
            (_, Some(t)) => now - t > options.stop_grace,
            _ => false,
        };
        if done {
            break;
        }
        deadline += period;
    }
    stats.final_mode = controller.mode().name().into();
    drop(full_tx);
    stats.records_written = writer.join().map_err(|_| io::Error::other("telemetry writer panicked"))??;
    stats.compute = percentiles(&mut compute);
    stats.jitter = percentiles(&mut lateness);
    Ok(stats)
}

fn percentiles(v: &mut [f64]) -> [f64; 3] {
    v.sort_by(f64::total_cmp);
    let pick = |p: f64| v.get(((v.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(0.0);
    [pick(0.5), pick(0.99), pick(1.0)]
}
