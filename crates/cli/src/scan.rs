//! `aplomb scan`: lists serial ports and finds the Dynamixel servos on them.
//!
//! For each port: its USB vendor/product where known and, for a Linux USB-serial adapter
//! (FTDI: the U2D2), its latency timer, with a warning, the fix and the cycle rate to expect
//! when it is above 1 ms (the factory 16 ms caps a read-back loop at ≈ 60 Hz). Opening a port
//! to scan it lowers the timer to 1 ms where the kernel lets this process write it, and says
//! so. Then, at one or every baud rate, a broadcast ping, falling back to one ping per id when
//! the broadcast finds nothing or its replies collide; each device found is printed with id,
//! model number and name, firmware, and whether that firmware answers Fast Sync Read.
//!
//! Without `--port`, every USB serial port found is scanned (other ports are only listed:
//! pinging a modem or a console is not harmless).

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};
use aplomb_hal::ServoInfo;
use aplomb_hal_dynamixel::latency::{LatencyOutcome, LatencyTimer, SYSFS_USB_SERIAL};
use aplomb_hal_dynamixel::serialport::{self, SerialPortType};
use aplomb_hal_dynamixel::table::{Model, BAUD_RATES};
use aplomb_hal_dynamixel::{bus, opencr, Link, LinkConfig, SerialTransport};

/// Arguments of `aplomb scan`.
#[derive(clap::Args)]
pub struct Args {
    /// Scan only this port (a path such as /dev/ttyUSB0, or an emulator's pty).
    #[arg(long)]
    port: Option<String>,
    /// Baud rate to scan at, or `all` for every Dynamixel rate (factory default: 57600).
    #[arg(long, default_value = "57600")]
    baud: String,
    /// Silence in ms after which a ping counts as unanswered.
    #[arg(long, default_value_t = 20)]
    timeout_ms: u64,
    /// Lowest id pinged.
    #[arg(long, default_value_t = 0)]
    first_id: u16,
    /// Highest id pinged (at most 252).
    #[arg(long, default_value_t = 252)]
    last_id: u16,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let bauds: Vec<u32> = if args.baud.eq_ignore_ascii_case("all") {
        BAUD_RATES.to_vec()
    } else {
        vec![args.baud.parse().with_context(|| format!("--baud {}: not a number or `all`", args.baud))?]
    };
    let ports = list_ports();
    let to_scan: Vec<String> = match &args.port {
        Some(port) => vec![port.clone()],
        None => ports.iter().filter(|p| p.usb.is_some()).map(|p| p.name.clone()).collect(),
    };
    if to_scan.is_empty() {
        println!("no USB serial port to scan (use --port PATH to scan another)");
    }
    let ids = args.first_id..=args.last_id.min(252);
    let mut total = 0;
    for port in &to_scan {
        for &baud in &bauds {
            let transport = match SerialTransport::open(port, baud) {
                Ok(transport) => transport,
                Err(e) => {
                    println!("{port} @ {baud}: cannot open: {e}");
                    continue;
                }
            };
            let latency = transport.latency().clone();
            let config = LinkConfig { baud, reply_timeout: Duration::from_millis(args.timeout_ms) };
            let mut link = Link::new(transport, port, config);
            let found = bus::scan(&mut link, ids.clone());
            println!("{port} @ {baud} baud: {} device(s); {}", found.len(), latency_line(&latency));
            for info in &found {
                println!("  {}", describe(info));
            }
            total += found.len();
        }
    }
    if args.port.is_some() && total == 0 {
        println!("no servo answered: check power, wiring, baud rate (--baud all) and ids");
    }
    Ok(())
}

struct PortInfo {
    name: String,
    usb: Option<String>,
}

/// Prints every serial port and returns them.
fn list_ports() -> Vec<PortInfo> {
    let ports = match serialport::available_ports() {
        Ok(ports) => ports,
        Err(e) => {
            println!("cannot list serial ports: {e}");
            return Vec::new();
        }
    };
    println!("serial ports: {}", ports.len());
    let mut out = Vec::new();
    for port in ports {
        let usb = match &port.port_type {
            SerialPortType::UsbPort(usb) => Some(format!(
                "USB {:04x}:{:04x} {} {}{}",
                usb.vid,
                usb.pid,
                usb.manufacturer.as_deref().unwrap_or("?"),
                usb.product.as_deref().unwrap_or("?"),
                usb.serial_number.as_deref().map(|s| format!(" (serial {s})")).unwrap_or_default()
            )),
            _ => None,
        };
        let kind = match &port.port_type {
            SerialPortType::UsbPort(_) => usb.clone().unwrap_or_default(),
            SerialPortType::PciPort => "PCI".to_string(),
            SerialPortType::BluetoothPort => "Bluetooth".to_string(),
            SerialPortType::Unknown => "unknown type".to_string(),
        };
        println!("  {}  {kind}", port.port_name);
        if let Some(warning) = latency_warning(Path::new(SYSFS_USB_SERIAL), &port.port_name) {
            println!("    {warning}");
        }
        out.push(PortInfo { name: port.port_name, usb });
    }
    out
}

/// One line for a device found: id, model number and name, firmware, Fast Sync Read.
fn describe(info: &ServoInfo) -> String {
    if info.model == opencr::MODEL_NUMBER {
        return format!(
            "id {:3}  model {:5} {:<14} firmware {:<3}  (servo power switch and IMU)",
            info.id, info.model, "OpenCR (OP3)", info.firmware
        );
    }
    let Some(model) = Model::from_number(info.model) else {
        return format!("id {:3}  model {:5} {:<14} firmware {}", info.id, info.model, "unknown model", info.firmware);
    };
    let fast = match model.fast_read_firmware {
        Some(_) if model.has_fast_read(info.firmware) => "Fast Sync Read: yes".to_string(),
        Some(min) => format!("Fast Sync Read: no (needs firmware {min}+; Sync Read is used)"),
        None => "Fast Sync Read: no (not on this model; Sync Read is used)".to_string(),
    };
    format!("id {:3}  model {:5} {:<14} firmware {:<3}  {fast}", info.id, info.model, model.name, info.firmware)
}

/// The latency timer as a scan reports it: what it is, and what opening the port did.
fn latency_line(outcome: &LatencyOutcome) -> String {
    match outcome {
        LatencyOutcome::NotApplicable => "no USB latency timer".to_string(),
        other => other.message(),
    }
}

/// A warning with the fix when a port's latency timer is above 1 ms (read only: listing a
/// port does not open it).
fn latency_warning(sysfs: &Path, port: &str) -> Option<String> {
    let outcome = LatencyTimer::read_only(sysfs).apply(Path::new(port), 0);
    outcome.is_warning().then(|| outcome.message())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_latency_timer_is_read_from_sysfs_and_warned_about_above_1_ms() {
        let root = std::env::temp_dir().join(format!("aplomb-scan-test-{}", std::process::id()));
        for (tty, value) in [("ttyUSB0", "16\n"), ("ttyUSB1", "1\n")] {
            std::fs::create_dir_all(root.join(tty)).unwrap();
            std::fs::write(root.join(tty).join("latency_timer"), value).unwrap();
        }
        let warning = latency_warning(&root, "/dev/ttyUSB0").unwrap();
        assert!(warning.contains("16 ms") && warning.contains("devices/ttyUSB0/latency_timer"), "{warning}");
        assert!(warning.contains("ATTR{device/latency_timer}"), "{warning}");
        // listing does not change it
        assert_eq!(std::fs::read_to_string(root.join("ttyUSB0").join("latency_timer")).unwrap(), "16\n");
        assert_eq!(latency_warning(&root, "/dev/ttyUSB1"), None);
        assert_eq!(latency_warning(&root, "/dev/ttyACM0"), None);
        std::fs::remove_dir_all(root).unwrap();
    }

    #[test]
    fn a_device_is_described_with_its_model_firmware_and_fast_sync_read() {
        let line = describe(&ServoInfo { id: 3, model: 1020, firmware: 44 });
        assert!(
            line.contains("XM430-W350") && line.contains("firmware 44") && line.contains("needs firmware 45+"),
            "{line}"
        );
        let line = describe(&ServoInfo { id: 3, model: 1200, firmware: 46 });
        assert!(line.contains("XL330-M288") && line.contains("Fast Sync Read: yes"), "{line}");
        assert!(describe(&ServoInfo { id: 1, model: 311, firmware: 45 }).contains("not on this model"));
        assert!(describe(&ServoInfo { id: 200, model: 0x7400, firmware: 2 }).contains("OpenCR"));
    }
}
