//! Real-time scheduling of the control thread (`aplomb run --realtime`): CPU affinity, locked
//! memory, `SCHED_FIFO`.
//!
//! Each step either happens or fails with a message that names the step, the system's error and
//! the fix; none is skipped quietly, so a run asked to be real-time either is or does not
//! start. The steps, on the calling thread (the control loop's):
//! 1. `sched_setaffinity` to the CPUs asked for (the loop does not migrate);
//! 2. `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page of the process is swapped out or faulted
//!    in lazily during a tick (needs `RLIMIT_MEMLOCK` or `CAP_IPC_LOCK`);
//! 3. `sched_setscheduler(SCHED_FIFO, priority)`: the loop preempts every normal thread
//!    (needs `RLIMIT_RTPRIO` ≥ the priority, or `CAP_SYS_NICE`).
//!
//! Threads the loop starts afterwards inherit the policy; the telemetry writer goes back to
//! the normal policy ([`normal_priority`]), so a slow disk never competes with the loop.

/// What `--realtime` asks for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RealtimeOptions {
    /// `SCHED_FIFO` priority, 1–99.
    pub priority: i32,
    /// CPUs to run on (empty: every CPU, affinity left as it is).
    pub cpus: Vec<usize>,
}

/// What was done.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct RealtimeOutcome {
    /// The scheduling policy now in force.
    pub policy: &'static str,
    /// Its priority.
    pub priority: i32,
    /// `mlockall` succeeded.
    pub memory_locked: bool,
    /// The CPUs the loop may run on.
    pub cpus: Vec<usize>,
}

/// Applies `options` to the calling thread, in the order of the module doc; the first step
/// that fails ends it with its message.
#[cfg(target_os = "linux")]
pub fn apply(options: &RealtimeOptions) -> Result<RealtimeOutcome, String> {
    if !(1..=99).contains(&options.priority) {
        return Err(format!("--realtime {}: expected a SCHED_FIFO priority from 1 to 99", options.priority));
    }
    let online = std::thread::available_parallelism().map_or(1, |n| n.get());
    // SAFETY: plain system calls on the calling thread with values built here: a zeroed
    // cpu_set_t filled by CPU_SET, a sched_param on the stack; none keeps a pointer.
    unsafe {
        if !options.cpus.is_empty() {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &cpu in &options.cpus {
                if cpu >= libc::CPU_SETSIZE as usize {
                    return Err(format!("--cpus {cpu}: beyond the largest CPU number {}", libc::CPU_SETSIZE - 1));
                }
                libc::CPU_SET(cpu, &mut set);
            }
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                return Err(format!(
                    "CPU affinity {:?}: {} (this machine has {online} CPU(s) online, numbered from 0)",
                    options.cpus,
                    std::io::Error::last_os_error()
                ));
            }
        }
        if libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) != 0 {
            return Err(mlockall_message(&std::io::Error::last_os_error(), limit(libc::RLIMIT_MEMLOCK)));
        }
        let param = libc::sched_param { sched_priority: options.priority };
        if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) != 0 {
            let error = std::io::Error::last_os_error();
            libc::munlockall();
            return Err(fifo_message(options.priority, &error, limit(libc::RLIMIT_RTPRIO)));
        }
    }
    let cpus = if options.cpus.is_empty() { (0..online).collect() } else { options.cpus.clone() };
    Ok(RealtimeOutcome { policy: "SCHED_FIFO", priority: options.priority, memory_locked: true, cpus })
}

/// Not on this system.
#[cfg(not(target_os = "linux"))]
pub fn apply(_options: &RealtimeOptions) -> Result<RealtimeOutcome, String> {
    Err("--realtime: SCHED_FIFO, mlockall and CPU affinity are only supported on Linux".to_string())
}

/// Puts the calling thread back to the normal policy (`SCHED_OTHER`, always permitted); a
/// thread that is not real-time is left as it is.
pub fn normal_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: system calls on the calling thread with a sched_param on the stack.
    unsafe {
        if libc::sched_getscheduler(0) == libc::SCHED_FIFO {
            let param = libc::sched_param { sched_priority: 0 };
            libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
        }
    }
}

#[cfg(target_os = "linux")]
fn limit(resource: libc::__rlimit_resource_t) -> Option<u64> {
    let mut r = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit writes the struct on the stack.
    #[allow(clippy::unnecessary_cast)] // rlim_t is u32 on some targets
    (unsafe { libc::getrlimit(resource, &mut r) } == 0).then_some(r.rlim_cur as u64)
}

fn shown(limit: Option<u64>) -> String {
    match limit {
        Some(u64::MAX) => "unlimited".to_string(),
        Some(n) => n.to_string(),
        None => "unknown".to_string(),
    }
}

fn fifo_message(priority: i32, error: &std::io::Error, rtprio: Option<u64>) -> String {
    format!(
        "--realtime: SCHED_FIFO priority {priority} refused: {error} (RLIMIT_RTPRIO is {}). Allow it with \
         `ulimit -r {priority}` in the shell that starts aplomb (raise the hard limit with `@GROUP - rtprio 99` \
         in /etc/security/limits.conf), or give the binary the capability: \
         `sudo setcap cap_sys_nice,cap_ipc_lock+ep $(command -v aplomb)`; or run without --realtime",
        shown(rtprio)
    )
}

fn mlockall_message(error: &std::io::Error, memlock: Option<u64>) -> String {
    format!(
        "--realtime: mlockall refused: {error} (RLIMIT_MEMLOCK is {} bytes). Allow it with `ulimit -l unlimited` \
         (the hard limit: `@GROUP - memlock unlimited` in /etc/security/limits.conf), or \
         `sudo setcap cap_sys_nice,cap_ipc_lock+ep $(command -v aplomb)`; or run without --realtime",
        shown(memlock)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refusal_names_the_step_the_error_the_limit_and_the_fix() {
        let eperm = std::io::Error::from_raw_os_error(1);
        let m = fifo_message(80, &eperm, Some(0));
        for part in
            ["SCHED_FIFO priority 80", "Operation not permitted", "RLIMIT_RTPRIO is 0", "ulimit -r 80", "cap_sys_nice"]
        {
            assert!(m.contains(part), "{part}: {m}");
        }
        let m = mlockall_message(&std::io::Error::from_raw_os_error(12), Some(8 << 20));
        for part in ["mlockall", "Cannot allocate memory", "8388608 bytes", "ulimit -l unlimited", "cap_ipc_lock"] {
            assert!(m.contains(part), "{part}: {m}");
        }
        assert!(apply(&RealtimeOptions { priority: 0, cpus: vec![] }).unwrap_err().contains("from 1 to 99"));
        assert!(apply(&RealtimeOptions { priority: 100, cpus: vec![] }).unwrap_err().contains("from 1 to 99"));
    }
}
