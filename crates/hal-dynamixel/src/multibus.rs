//! [`MultiBus`]: several Dynamixel buses run concurrently, one thread per bus, as one
//! [`ServoBus`].

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

use aplomb_hal::{ErrorKind, ErrorType, ServoBus, ServoCommand, ServoId, ServoInfo, ServoReading};

use crate::bus::{DynamixelBus, RebootReport, SetUpReport};
use crate::opencr::ImuReading;
use crate::transport::Transport;
use crate::Error;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Job {
    Idle,
    Read,
    Write,
    Torque(bool),
    Ping(ServoId),
    Reboot(ServoId, u32),
    ClearWatchdog,
    Exit,
}

enum Output {
    Done,
    Info(ServoInfo),
    Rebooted(RebootReport),
}

struct Mailbox {
    job: Job,
    readings: Vec<ServoReading>,
    targets: Vec<ServoCommand>,
    result: Option<Result<Output, Error>>,
}

struct Shared {
    mailbox: Mutex<Mailbox>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Mailbox> {
        self.mailbox.lock().unwrap_or_else(|e| e.into_inner())
    }
}

struct Worker {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    /// First slot of this bus in the combined order.
    offset: usize,
    ids: Vec<ServoId>,
}

/// Several [`DynamixelBus`]es behind one [`ServoBus`]: slots are bus 0's servos, then bus
/// 1's, …; each group read and write runs on every bus at once (one thread per bus, started
/// at construction), so a cycle takes as long as the slowest bus. No allocation per cycle:
/// the threads hand over preallocated buffers under a mutex.
pub struct MultiBus {
    workers: Vec<Worker>,
    ids: Vec<ServoId>,
    reports: Vec<SetUpReport>,
    imu: Vec<Arc<Mutex<ImuReading>>>,
}

impl MultiBus {
    /// Runs `buses` concurrently. Ids must be unique across buses.
    pub fn new<T: Transport + 'static>(buses: Vec<DynamixelBus<T>>) -> Result<Self, Error> {
        let mut ids: Vec<ServoId> = Vec::new();
        for bus in &buses {
            for &id in bus.servo_ids() {
                if ids.contains(&id) {
                    return Err(Error::Config {
                        port: Arc::clone(bus_port(bus)),
                        what: format!("servo id {id} is on two buses"),
                    });
                }
                ids.push(id);
            }
        }
        let reports = buses.iter().map(|bus| bus.set_up_report().clone()).collect();
        let imu = buses.iter().filter_map(DynamixelBus::imu).collect();
        let mut workers = Vec::with_capacity(buses.len());
        let mut offset = 0;
        for (index, bus) in buses.into_iter().enumerate() {
            let n = bus.servo_ids().len();
            let shared = Arc::new(Shared {
                mailbox: Mutex::new(Mailbox {
                    job: Job::Idle,
                    readings: vec![Err(ErrorKind::NoResponse); n],
                    targets: vec![ServoCommand::default(); n],
                    result: None,
                }),
                changed: Condvar::new(),
            });
            let worker_ids = bus.servo_ids().to_vec();
            let thread = {
                let shared = Arc::clone(&shared);
                std::thread::Builder::new()
                    .name(format!("dxl-bus-{index}"))
                    .spawn(move || run(bus, &shared))
                    .map_err(|e| Error::Io { port: Arc::from(format!("bus {index}").as_str()), source: e })?
            };
            workers.push(Worker { shared, thread: Some(thread), offset, ids: worker_ids });
            offset += n;
        }
        Ok(Self { workers, ids, reports, imu })
    }

    /// Number of buses.
    pub fn bus_count(&self) -> usize {
        self.workers.len()
    }

    /// What each bus's start-up found and did, in bus order.
    pub fn set_up_reports(&self) -> &[SetUpReport] {
        &self.reports
    }

    /// The IMU readings of the buses that read an OpenCR.
    pub fn imu(&self) -> &[Arc<Mutex<ImuReading>>] {
        &self.imu
    }

    /// Reboots servo `id` on its bus and applies its set-up again, up to `tries` times (see
    /// [`DynamixelBus::reboot_servo`]); the other buses are not held up.
    pub fn reboot_servo(&mut self, id: ServoId, tries: u32) -> Result<RebootReport, Error> {
        match self.one(id, Job::Reboot(id, tries))? {
            Output::Rebooted(report) => Ok(report),
            _ => unreachable!("a reboot answers with its report"),
        }
    }

    /// Clears a tripped Bus Watchdog on every bus (see [`DynamixelBus::clear_watchdog`]).
    pub fn clear_watchdog(&mut self) -> Result<(), Error> {
        self.all(Job::ClearWatchdog)
    }

    fn post(&self, index: usize, job: Job) {
        let shared = &self.workers[index].shared;
        let mut mailbox = shared.lock();
        mailbox.job = job;
        mailbox.result = None;
        shared.changed.notify_all();
    }

    fn wait(&self, index: usize) -> MutexGuard<'_, Mailbox> {
        let shared = &self.workers[index].shared;
        let mut mailbox = shared.lock();
        while mailbox.result.is_none() {
            if self.workers[index].thread.as_ref().is_none_or(|t| t.is_finished()) {
                mailbox.result = Some(Err(Error::WorkerGone { index }));
                break;
            }
            mailbox = shared.changed.wait(mailbox).unwrap_or_else(|e| e.into_inner());
        }
        mailbox
    }

    /// Runs `job` on every bus at once; the first error wins.
    fn all(&mut self, job: Job) -> Result<(), Error> {
        for index in 0..self.workers.len() {
            self.post(index, job);
        }
        let mut first_error = None;
        for index in 0..self.workers.len() {
            if let Some(Err(e)) = self.wait(index).result.take() {
                first_error.get_or_insert(e);
            }
        }
        first_error.map_or(Ok(()), Err)
    }

    fn bus_of(&self, id: ServoId) -> Option<usize> {
        self.workers.iter().position(|w| w.ids.contains(&id))
    }

    fn one(&mut self, id: ServoId, job: Job) -> Result<Output, Error> {
        let index = self.bus_of(id).ok_or(Error::UnknownServo { port: Arc::from("multibus"), id })?;
        self.post(index, job);
        self.wait(index).result.take().unwrap_or(Err(Error::WorkerGone { index }))
    }
}

fn bus_port<T: Transport>(bus: &DynamixelBus<T>) -> &Arc<str> {
    bus.link().port()
}

fn run<T: Transport>(mut bus: DynamixelBus<T>, shared: &Shared) {
    let mut mailbox = shared.lock();
    loop {
        while mailbox.job == Job::Idle {
            mailbox = shared.changed.wait(mailbox).unwrap_or_else(|e| e.into_inner());
        }
        let job = std::mem::replace(&mut mailbox.job, Job::Idle);
        if job == Job::Exit {
            return;
        }
        let mut readings = std::mem::take(&mut mailbox.readings);
        let targets = std::mem::take(&mut mailbox.targets);
        drop(mailbox);
        let result = match job {
            Job::Read => bus.read_states(&mut readings).map(|()| Output::Done),
            Job::Write => bus.write_targets(&targets).map(|()| Output::Done),
            Job::Torque(on) => bus.set_torque(on).map(|()| Output::Done),
            Job::Ping(id) => bus.ping(id).map(Output::Info),
            Job::Reboot(id, tries) => bus.reboot_servo(id, tries).map(Output::Rebooted),
            Job::ClearWatchdog => bus.clear_watchdog().map(|()| Output::Done),
            Job::Idle | Job::Exit => unreachable!(),
        };
        mailbox = shared.lock();
        mailbox.readings = readings;
        mailbox.targets = targets;
        mailbox.result = Some(result);
        shared.changed.notify_all();
    }
}

impl Drop for MultiBus {
    fn drop(&mut self) {
        for index in 0..self.workers.len() {
            self.post(index, Job::Exit);
        }
        for worker in &mut self.workers {
            if let Some(thread) = worker.thread.take() {
                let _ = thread.join();
            }
        }
    }
}

impl ErrorType for MultiBus {
    type Error = Error;
}

impl ServoBus for MultiBus {
    fn servo_ids(&self) -> &[ServoId] {
        &self.ids
    }

    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), Error> {
        assert_eq!(out.len(), self.ids.len(), "read_states: one slot per servo");
        let result = self.all(Job::Read);
        for index in 0..self.workers.len() {
            let (offset, n) = (self.workers[index].offset, self.workers[index].ids.len());
            let mailbox = self.workers[index].shared.lock();
            out[offset..offset + n].copy_from_slice(&mailbox.readings);
        }
        result
    }

    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), Error> {
        assert_eq!(targets.len(), self.ids.len(), "write_targets: one target per servo");
        for worker in &self.workers {
            let n = worker.ids.len();
            worker.shared.lock().targets.copy_from_slice(&targets[worker.offset..worker.offset + n]);
        }
        self.all(Job::Write)
    }

    fn set_torque(&mut self, enable: bool) -> Result<(), Error> {
        self.all(Job::Torque(enable))
    }

    fn ping(&mut self, id: ServoId) -> Result<ServoInfo, Error> {
        match self.one(id, Job::Ping(id))? {
            Output::Info(info) => Ok(info),
            _ => unreachable!("ping answers with an info"),
        }
    }

    fn reboot(&mut self, id: ServoId) -> Result<(), Error> {
        self.reboot_servo(id, 1).map(|_| ())
    }
}
