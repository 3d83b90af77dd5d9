//! One orchestration for every real-time run — `aplomb run` on hardware, `aplomb pose`,
//! `aplomb follow`: opened [`Buses`] → [`run_realtime`] → the report folder.
//!
//! The folder gets `telemetry.jsonl`, `telemetry.csv` and `telemetry.mcap` (one record per
//! tick, the schema of `aplomb-report`; the MCAP file with every body's transform, computed
//! on the telemetry thread from the controller's model, for Foxglove), `summary.json` (how the
//! run ended, how torque went off, the loop's figures, every error per bus and per servo, the
//! foot-sensor boards, the IMU, what each bus's start-up found and did — `set_up`: power-up,
//! read mode, USB latency timer, servos — and what the hook adds) and
//! the plots. Telemetry is capped ([`SessionOptions::telemetry_cap`]): past half the cap the
//! files rotate to `telemetry.1.*`, so a long posing session keeps its last hours, not a full
//! disk; rotated records are counted in the summary. When a file cannot be written (a full
//! disk) the run goes on (the robot's safety comes first), the error names the file, and the
//! summary is still written where it can be — and printed either way.

use std::fs::{self, File};
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use aplomb_control::{Controller, TickRecord};
use aplomb_hal::ContactSet;
use aplomb_report::{write_json_line, write_plots_with, CsvWriter, Kinematics, McapWriter, Names, PlotOptions};

use crate::buses::{Buses, ContactReader};
use crate::realtime::{run_realtime, LoopHook, LoopOptions, LoopStats, RecordSink, Stop};
use crate::scenario::Scenario;

/// Options of [`run_to_folder`].
#[derive(Clone, Debug)]
pub struct SessionOptions {
    /// The report folder (created).
    pub folder: PathBuf,
    /// Most bytes of telemetry kept on disk (JSON lines and CSV together, current and rotated
    /// files); at least 1 MiB.
    pub telemetry_cap: u64,
    /// The plots' options (guard margin, joint limits).
    pub plots: PlotOptions,
}

impl SessionOptions {
    /// A folder with the default cap (2 GiB).
    pub fn new(folder: impl Into<PathBuf>) -> Self {
        Self { folder: folder.into(), telemetry_cap: 2 << 30, plots: PlotOptions::default() }
    }
}

/// What a session did: the loop's figures and where its files are.
#[derive(Clone, Debug)]
pub struct SessionSummary {
    /// The loop's figures, outcome and faults.
    pub stats: LoopStats,
    /// The summary as written to `summary.json`.
    pub json: serde_json::Value,
    /// The summary file, or why it could not be written (naming it).
    pub summary_file: Result<PathBuf, String>,
}

impl SessionSummary {
    /// The process exit code of the run (see [`LoopStats::exit_code`]); 1 too when the
    /// summary could not be written.
    pub fn exit_code(&self) -> i32 {
        match (self.stats.exit_code(), &self.summary_file) {
            (0, Err(_)) => 1,
            (code, _) => code,
        }
    }
}

/// Why a session could not run (nothing was sent to a servo).
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The folder or its telemetry files could not be created.
    #[error("{path}: {error}")]
    Folder {
        /// The path.
        path: PathBuf,
        /// What failed.
        error: io::Error,
    },
    /// The loop's options are out of range, or its thread could not start.
    #[error("{0}")]
    Loop(io::Error),
}

/// Runs `controller` on `buses` in real time until the duration, a stop or a fault ends it,
/// and writes the report folder. The buses' contact sensors (simulated contacts, foot-sensor
/// boards) and their IMU (an OpenCR's, attached to the controller here) feed the controller;
/// `hook` adds what comes from outside the loop.
#[allow(clippy::too_many_arguments)] // the loop's parts, each a different borrow
pub fn run_to_folder(
    controller: &mut Controller,
    buses: &mut Buses,
    names: &Names,
    scenario: Option<&Scenario>,
    stop: &Stop,
    options: &LoopOptions,
    session: &SessionOptions,
    hook: &mut dyn LoopHook,
) -> Result<SessionSummary, SessionError> {
    options.check().map_err(|e| SessionError::Loop(io::Error::new(io::ErrorKind::InvalidInput, e)))?;
    let folder = &session.folder;
    fs::create_dir_all(folder).map_err(|error| SessionError::Folder { path: folder.clone(), error })?;
    let kinematics = Kinematics::new(controller.model(), controller.spec());
    let sink = TelemetryFiles::create_with(folder, names.clone(), session.telemetry_cap, Some(kinematics.clone()))?;
    let boards_before = buses.board_figures().len();
    buses.attach_imus(controller).map_err(|e| SessionError::Loop(io::Error::new(io::ErrorKind::InvalidInput, e)))?;
    let (mut dyn_buses, contacts) = buses.split();
    let mut with_contacts = WithContacts { hook, contacts };
    let (stats, sink) =
        run_realtime(controller, &mut dyn_buses, scenario, stop, options, names, sink, &mut with_contacts)
            .map_err(SessionError::Loop)?;
    drop(dyn_buses);
    let hook_summary = with_contacts.hook.summary();
    let boards = buses.board_figures();
    debug_assert_eq!(boards.len(), boards_before);
    let mut json = serde_json::json!({
        "ended_by": stats.ended_by,
        "fault": stats.fault,
        "safe_stop": stats.safe_stop,
        "exit_code": stats.exit_code(),
        "loop": stats,
        "contact_boards": boards,
        "imu": buses.imu_figures(controller),
        "set_up": buses.set_up_json(),
        "telemetry": {
            "files": sink.files(),
            "records_rotated_out": sink.rotated_out,
            "cap_bytes": session.telemetry_cap,
        },
    });
    if let (Some(serde_json::Value::Object(extra)), Some(top)) = (hook_summary, json.as_object_mut()) {
        top.extend(extra);
    }
    let path = folder.join("summary.json");
    let summary_file = serde_json::to_string_pretty(&json)
        .map_err(io::Error::other)
        .and_then(|text| fs::write(&path, text + "\n"))
        .map(|()| path.clone())
        .map_err(|e| format!("{}: {e}", path.display()));
    // the plots last: a full disk may refuse them, never the summary before them
    if let Err(e) = write_plots_with(folder, &sink.kept, names, &session.plots, Some(&kinematics)) {
        eprintln!("aplomb: the plots in {} could not be written: {e}", folder.display());
    }
    Ok(SessionSummary { stats, json, summary_file })
}

/// The caller's hook with the buses' contacts: the sensors the robot file declares come first.
struct WithContacts<'a, 'b> {
    hook: &'a mut dyn LoopHook,
    contacts: ContactReader<'b>,
}

impl LoopHook for WithContacts<'_, '_> {
    fn before_tick(&mut self, controller: &mut Controller, now: f64, stop: &Stop) {
        self.contacts.feed_imu(controller, now);
        self.hook.before_tick(controller, now, stop);
    }
    fn contacts(&mut self, out: &mut ContactSet, now: f64) -> bool {
        self.contacts.read(out) || self.hook.contacts(out, now)
    }
    fn after_tick(&mut self, record: &TickRecord) {
        self.hook.after_tick(record);
    }
    fn summary(&self) -> Option<serde_json::Value> {
        self.hook.summary()
    }
}

/// The records kept in memory for the plots: at most this many, evenly spread over the run.
const KEPT: usize = 4000;

/// The telemetry files of a folder (`telemetry.jsonl`, `telemetry.csv`, `telemetry.mcap`),
/// rotated to `telemetry.1.*` at half the cap, and a sample of the records kept for the plots:
/// the [`RecordSink`] of [`run_to_folder`], for loops that drive their own buses.
pub struct TelemetryFiles {
    names: Names,
    folder: PathBuf,
    jsonl: BufWriter<File>,
    csv: CsvWriter<BufWriter<File>>,
    mcap: Option<McapWriter<CountedFile>>,
    mcap_bytes: Arc<AtomicU64>,
    kinematics: Option<Kinematics>,
    bytes: u64,
    cap: u64,
    rotated: bool,
    /// Records deleted by rotations (written, then replaced by newer ones).
    rotated_out: u64,
    /// Records in the current files and in the `.1` files.
    in_current: u64,
    in_previous: u64,
    kept: Vec<TickRecord>,
    stride: u64,
    seen: u64,
}

impl TelemetryFiles {
    /// The records kept for the plots (at most 4000, evenly spread over the run).
    pub fn kept(&self) -> &[TickRecord] {
        &self.kept
    }

    /// Records deleted by rotations.
    pub fn rotated_out(&self) -> u64 {
        self.rotated_out
    }

    /// Creates the files in `folder` (which must exist) for records named by `names`, keeping
    /// at most `cap` bytes (at least 1 MiB).
    pub fn create(folder: &Path, names: Names, cap: u64) -> Result<Self, SessionError> {
        Self::create_with(folder, names, cap, None)
    }

    /// [`create`](Self::create), with the kinematics that place every body in the MCAP file
    /// (without: no `/tf` and no links there).
    pub fn create_with(
        folder: &Path,
        names: Names,
        cap: u64,
        kinematics: Option<Kinematics>,
    ) -> Result<Self, SessionError> {
        let (jsonl, csv) = open_files(folder, &names)?;
        let mcap_bytes = Arc::new(AtomicU64::new(0));
        let mcap = open_mcap(folder, &names, kinematics.clone(), &mcap_bytes)?;
        Ok(Self {
            names,
            folder: folder.to_path_buf(),
            jsonl,
            csv,
            mcap: Some(mcap),
            mcap_bytes,
            kinematics,
            bytes: 0,
            cap: cap.max(1 << 20),
            rotated: false,
            rotated_out: 0,
            in_current: 0,
            in_previous: 0,
            kept: Vec::with_capacity(KEPT),
            stride: 1,
            seen: 0,
        })
    }

    /// The files written (current and rotated), relative to the folder.
    pub fn files(&self) -> Vec<String> {
        let mut files = vec!["telemetry.jsonl".to_string(), "telemetry.csv".to_string(), "telemetry.mcap".to_string()];
        if self.rotated {
            files.extend(["telemetry.1.jsonl", "telemetry.1.csv", "telemetry.1.mcap"].map(String::from));
        }
        files
    }

    fn named(&self, file: &str, e: io::Error) -> io::Error {
        io::Error::new(e.kind(), format!("{}: {e}", self.folder.join(file).display()))
    }

    /// Moves the current files to `telemetry.1.*` (replacing older ones) and starts new ones.
    fn rotate(&mut self) -> io::Result<()> {
        self.jsonl.flush().map_err(|e| self.named("telemetry.jsonl", e))?;
        self.csv.flush().map_err(|e| self.named("telemetry.csv", e))?;
        self.finish_mcap()?;
        for ext in ["jsonl", "csv", "mcap"] {
            let (from, to) = (format!("telemetry.{ext}"), format!("telemetry.1.{ext}"));
            fs::rename(self.folder.join(&from), self.folder.join(&to)).map_err(|e| self.named(&to, e))?;
        }
        // the previous rotation's records are gone now
        self.rotated_out += self.in_previous;
        self.in_previous = self.in_current;
        self.in_current = 0;
        let (jsonl, csv) = open_files(&self.folder, &self.names).map_err(|e| match e {
            SessionError::Folder { error, .. } => error,
            SessionError::Loop(e) => e,
        })?;
        (self.jsonl, self.csv) = (jsonl, csv);
        self.mcap_bytes.store(0, Ordering::Relaxed);
        let mcap =
            open_mcap(&self.folder, &self.names, self.kinematics.clone(), &self.mcap_bytes).map_err(|e| match e {
                SessionError::Folder { error, .. } => error,
                SessionError::Loop(e) => e,
            })?;
        self.mcap = Some(mcap);
        self.rotated = true;
        self.bytes = 0;
        Ok(())
    }
}

impl TelemetryFiles {
    /// Completes the MCAP file (summary, footer) and flushes it.
    fn finish_mcap(&mut self) -> io::Result<()> {
        if let Some(mut mcap) = self.mcap.take() {
            mcap.finish().map_err(|e| self.named("telemetry.mcap", e))?;
            mcap.into_inner().inner.flush().map_err(|e| self.named("telemetry.mcap", e))?;
        }
        Ok(())
    }
}

/// A buffered file that counts the bytes written to it (shared with the sink, for the cap).
struct CountedFile {
    inner: BufWriter<File>,
    bytes: Arc<AtomicU64>,
}

impl Write for CountedFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for CountedFile {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        self.inner.seek(to)
    }
}

fn open_mcap(
    folder: &Path,
    names: &Names,
    kinematics: Option<Kinematics>,
    bytes: &Arc<AtomicU64>,
) -> Result<McapWriter<CountedFile>, SessionError> {
    let path = folder.join("telemetry.mcap");
    let file = File::create(&path).map_err(|error| SessionError::Folder { path: path.clone(), error })?;
    let out = CountedFile { inner: BufWriter::new(file), bytes: bytes.clone() };
    McapWriter::new(out, names, kinematics).map_err(|error| SessionError::Folder { path, error })
}

fn open_files(folder: &Path, names: &Names) -> Result<(BufWriter<File>, CsvWriter<BufWriter<File>>), SessionError> {
    let create = |name: &str| {
        let path = folder.join(name);
        File::create(&path).map(BufWriter::new).map_err(|error| SessionError::Folder { path, error })
    };
    let jsonl = create("telemetry.jsonl")?;
    let csv = CsvWriter::new(create("telemetry.csv")?, names)
        .map_err(|error| SessionError::Folder { path: folder.join("telemetry.csv"), error })?;
    Ok((jsonl, csv))
}

/// Counts the bytes written through it.
struct Counting<'a, W> {
    inner: &'a mut W,
    bytes: u64,
}

impl<W: Write> Write for Counting<'_, W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl RecordSink for TelemetryFiles {
    fn write(&mut self, record: &TickRecord) -> io::Result<()> {
        // the plots' sample: every stride-th record; when full, every other one goes
        if self.seen.is_multiple_of(self.stride) {
            if self.kept.len() == KEPT {
                let mut k = 0;
                self.kept.retain(|_| {
                    k += 1;
                    k % 2 == 1
                });
                self.stride *= 2;
            }
            if self.seen.is_multiple_of(self.stride) {
                self.kept.push(record.clone());
            }
        }
        self.seen += 1;
        let mut counted = Counting { inner: &mut self.jsonl, bytes: 0 };
        let result = write_json_line(&mut counted, &self.names, record);
        let bytes = counted.bytes;
        result.map_err(|e| self.named("telemetry.jsonl", e))?;
        self.csv.write(&self.names, record).map_err(|e| self.named("telemetry.csv", e))?;
        let before = self.mcap_bytes.load(Ordering::Relaxed);
        if let Some(mcap) = &mut self.mcap {
            let result = mcap.write(&self.names, record);
            result.map_err(|e| self.named("telemetry.mcap", e))?;
        }
        let mcap = self.mcap_bytes.load(Ordering::Relaxed).saturating_sub(before);
        // the CSV row is about a quarter of the JSON line; the MCAP file counts what it wrote
        self.bytes += bytes + bytes / 4 + mcap;
        self.in_current += 1;
        if self.bytes > self.cap / 2 {
            self.rotate()?;
        }
        Ok(())
    }

    fn finish(&mut self) -> io::Result<()> {
        self.jsonl.flush().map_err(|e| self.named("telemetry.jsonl", e))?;
        self.csv.flush().map_err(|e| self.named("telemetry.csv", e))?;
        self.finish_mcap()
    }
}
