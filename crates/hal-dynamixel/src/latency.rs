//! The USB-serial adapter's latency timer, read (and lowered) at every open of a port.
//!
//! FTDI chips, the U2D2 among them, hand received bytes to the host only when their buffer
//! is full (62 data bytes per USB packet) or when the latency timer runs out, 16 ms by
//! default (FTDI application note AN232B-04, "Data Throughput, Latency and Handshaking").
//! Linux shows the timer as `/sys/bus/usb-serial/devices/ttyUSBn/latency_timer`
//! (`drivers/usb/serial/ftdi_sio.c`); ROBOTIS' U2D2 page and its SDK ask for 1 ms. A status
//! packet shorter than 62 bytes can wait up to the whole timer in the adapter, so each group
//! read of a cycle can cost it: at 16 ms a bus cannot run faster than ≈ 60 Hz.
//!
//! [`LatencyTimer::apply`] reads the value, writes 1 when it is higher and the file is
//! writable, and returns what happened as a [`LatencyOutcome`] a command-line tool can print.

use std::path::{Path, PathBuf};

/// Where the kernel lists USB-serial ports (each with its `latency_timer` file).
pub const SYSFS_USB_SERIAL: &str = "/sys/bus/usb-serial/devices";

/// How to treat the latency timer when a port is opened.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LatencyTimer {
    /// The folder holding one sub-folder per USB-serial tty (`ttyUSB0/latency_timer`, …);
    /// [`SYSFS_USB_SERIAL`] on Linux, a test folder in tests.
    pub sysfs: PathBuf,
    /// Write 1 ms when the timer is higher (and the file writable).
    pub lower: bool,
}

/// The environment variable that moves [`SYSFS_USB_SERIAL`] (a system that lists its
/// USB-serial ports elsewhere, or a test's folder of `TTY/latency_timer` files).
pub const SYSFS_ENV: &str = "APLOMB_USB_SERIAL_SYSFS";

impl Default for LatencyTimer {
    /// Lowers the timer, in [`SYSFS_USB_SERIAL`] or where [`SYSFS_ENV`] says.
    fn default() -> Self {
        let sysfs = std::env::var_os(SYSFS_ENV).map_or_else(|| PathBuf::from(SYSFS_USB_SERIAL), PathBuf::from);
        Self { sysfs, lower: true }
    }
}

/// What was found, and done, about one port's latency timer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LatencyOutcome {
    /// The port has no latency timer in sysfs (a pty, a CDC-ACM adapter, another OS).
    NotApplicable,
    /// The timer was already at 1 ms.
    AlreadyLow {
        /// The tty name (`ttyUSB0`).
        tty: String,
    },
    /// The timer was higher and is now 1 ms.
    Lowered {
        /// The tty name.
        tty: String,
        /// The value found, ms.
        from_ms: u32,
    },
    /// The timer is above 1 ms and stays so (not writable by this process, or not asked to).
    High {
        /// The tty name.
        tty: String,
        /// The value, ms.
        ms: u32,
        /// Why it was not changed.
        reason: String,
    },
}

impl LatencyOutcome {
    /// The timer in ms after the open, where there is one.
    pub fn ms(&self) -> Option<u32> {
        match self {
            LatencyOutcome::NotApplicable => None,
            LatencyOutcome::AlreadyLow { .. } | LatencyOutcome::Lowered { .. } => Some(1),
            LatencyOutcome::High { ms, .. } => Some(*ms),
        }
    }

    /// The highest cycle rate in Hz the timer allows one bus (each cycle's read can wait one
    /// whole period in the adapter), where there is a timer.
    pub fn max_rate_hz(&self) -> Option<f64> {
        self.ms().map(|ms| 1000.0 / ms.max(1) as f64)
    }

    /// `true` when the timer slows the bus down (above 1 ms).
    pub fn is_warning(&self) -> bool {
        matches!(self, LatencyOutcome::High { .. })
    }

    /// One line for a report: what was found and done, and for a high timer the exact fix.
    pub fn message(&self) -> String {
        match self {
            LatencyOutcome::NotApplicable => "no USB latency timer (not a USB-serial adapter)".to_string(),
            LatencyOutcome::AlreadyLow { tty } => format!("{tty}: USB latency timer 1 ms"),
            LatencyOutcome::Lowered { tty, from_ms } => {
                format!("{tty}: USB latency timer was {from_ms} ms, set to 1 ms")
            }
            LatencyOutcome::High { tty, ms, reason } => format!(
                "warning: {tty}: USB latency timer is {ms} ms ({reason}): every read can wait {ms} ms in the \
                 adapter, expect at most {:.0} Hz per bus. Fix now: `echo 1 | sudo tee {SYSFS_USB_SERIAL}/{tty}/latency_timer`; \
                 for good, a udev rule in /etc/udev/rules.d/99-usb-serial-latency.rules: \
                 `ACTION==\"add\", SUBSYSTEM==\"tty\", KERNEL==\"ttyUSB*\", DRIVERS==\"ftdi_sio\", ATTR{{device/latency_timer}}=\"1\"`",
                1000.0 / (*ms).max(1) as f64
            ),
        }
    }
}

impl LatencyTimer {
    /// A policy that only reads the timer of ports listed under `sysfs`.
    pub fn read_only(sysfs: impl Into<PathBuf>) -> Self {
        Self { sysfs: sysfs.into(), lower: false }
    }

    /// The latency timer file of `port` (`/dev/ttyUSB0` → `<sysfs>/ttyUSB0/latency_timer`).
    pub fn file(&self, port: &Path) -> Option<PathBuf> {
        let tty = port.file_name()?;
        let file = self.sysfs.join(tty).join("latency_timer");
        file.is_file().then_some(file)
    }

    /// Reads the timer of `port` and lowers it to 1 ms when asked to and allowed to.
    /// `_baud` is the rate the port is opened at (unused by the timer itself; kept so that a
    /// caller's report can pair both).
    pub fn apply(&self, port: &Path, _baud: u32) -> LatencyOutcome {
        let Some(file) = self.file(port) else { return LatencyOutcome::NotApplicable };
        let tty = port.file_name().map(|t| t.to_string_lossy().into_owned()).unwrap_or_default();
        let ms = match std::fs::read_to_string(&file) {
            Ok(text) => match text.trim().parse::<u32>() {
                Ok(ms) => ms,
                Err(_) => {
                    return LatencyOutcome::High {
                        tty,
                        ms: 16,
                        reason: format!("{} holds `{}`, not a number of ms", file.display(), text.trim()),
                    }
                }
            },
            Err(e) => {
                return LatencyOutcome::High { tty, ms: 16, reason: format!("cannot read {}: {e}", file.display()) }
            }
        };
        if ms <= 1 {
            return LatencyOutcome::AlreadyLow { tty };
        }
        if !self.lower {
            return LatencyOutcome::High { tty, ms, reason: "left as found".to_string() };
        }
        match std::fs::write(&file, "1") {
            Ok(()) => match std::fs::read_to_string(&file).map(|t| t.trim().parse::<u32>()) {
                Ok(Ok(1)) => LatencyOutcome::Lowered { tty, from_ms: ms },
                Ok(Ok(now)) => LatencyOutcome::High {
                    tty,
                    ms: now,
                    reason: format!("wrote 1 to {}, it reads {now}", file.display()),
                },
                _ => LatencyOutcome::High {
                    tty,
                    ms,
                    reason: format!("wrote 1 to {}, cannot read it back", file.display()),
                },
            },
            Err(e) => LatencyOutcome::High { tty, ms, reason: format!("{} is not writable: {e}", file.display()) },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(name: &str) -> PathBuf {
        let root = std::env::temp_dir().join(format!("aplomb-latency-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        root
    }

    fn timer(root: &Path, tty: &str, value: &str) -> PathBuf {
        std::fs::create_dir_all(root.join(tty)).unwrap();
        let file = root.join(tty).join("latency_timer");
        std::fs::write(&file, value).unwrap();
        file
    }

    #[test]
    fn a_writable_timer_is_lowered_to_one_ms_and_a_low_one_left_alone() {
        let root = folder("writable");
        let file = timer(&root, "ttyUSB0", "16\n");
        timer(&root, "ttyUSB1", "1\n");
        let policy = LatencyTimer { sysfs: root.clone(), lower: true };
        let outcome = policy.apply(Path::new("/dev/ttyUSB0"), 1_000_000);
        assert_eq!(outcome, LatencyOutcome::Lowered { tty: "ttyUSB0".into(), from_ms: 16 });
        assert_eq!(std::fs::read_to_string(&file).unwrap().trim(), "1");
        assert!(outcome.message().contains("was 16 ms, set to 1 ms"), "{}", outcome.message());
        assert_eq!(
            policy.apply(Path::new("/dev/ttyUSB1"), 1_000_000),
            LatencyOutcome::AlreadyLow { tty: "ttyUSB1".into() }
        );
        // a pty has no entry
        assert_eq!(policy.apply(Path::new("/dev/pts/3"), 1_000_000), LatencyOutcome::NotApplicable);
        std::fs::remove_dir_all(root).unwrap();
    }

    #[test]
    fn a_timer_that_cannot_be_written_gives_the_fix_and_the_rate_to_expect() {
        let root = folder("readonly");
        std::fs::create_dir_all(root.join("ttyUSB0")).unwrap();
        // a number no process may write, not even root: a read-only sysctl
        std::os::unix::fs::symlink("/proc/sys/kernel/ngroups_max", root.join("ttyUSB0").join("latency_timer")).unwrap();
        let found: u32 = std::fs::read_to_string("/proc/sys/kernel/ngroups_max").unwrap().trim().parse().unwrap();
        let policy = LatencyTimer { sysfs: root.clone(), lower: true };
        let outcome = policy.apply(Path::new("/dev/ttyUSB0"), 2_000_000);
        let LatencyOutcome::High { ms, reason, .. } = &outcome else { panic!("{outcome:?}") };
        assert_eq!(*ms, found);
        assert!(reason.contains("not writable"), "{reason}");
        let text = outcome.message();
        assert!(text.contains("ATTR{device/latency_timer}=\"1\""), "{text}");
        assert!(text.contains("devices/ttyUSB0/latency_timer"), "{text}");
        // the rate to expect at the factory 16 ms
        let factory = LatencyOutcome::High { tty: "ttyUSB0".into(), ms: 16, reason: String::new() };
        assert_eq!(factory.max_rate_hz(), Some(62.5));
        assert!(factory.message().contains("at most 62 Hz per bus"), "{}", factory.message());
        // asked only to read: left as found
        timer(&root, "ttyUSB1", "16\n");
        let outcome = LatencyTimer::read_only(&root).apply(Path::new("/dev/ttyUSB1"), 2_000_000);
        assert!(outcome.is_warning() && outcome.ms() == Some(16), "{outcome:?}");
        std::fs::remove_dir_all(root).unwrap();
    }
}
