//! `aplomb scan`: lists serial ports and finds the Dynamixel (or, with `--protocol feetech`,
//! the Feetech) servos on them.
//!
//! For each port: its USB vendor/product where known and, for a Linux USB-serial adapter
//! (FTDI: the U2D2), its latency timer, with a warning and the fix when it is above 1 ms (the
//! default 16 ms caps a read-back loop at ≈ 50 Hz, servo-buses.md 5). Then, at one or every
//! baud rate, a broadcast ping, falling back to one ping per id when the broadcast finds
//! nothing or its replies collide; each servo found is printed with id, model and firmware.
//!
//! Without `--port`, every USB serial port found is scanned (other ports are only listed:
//! pinging a modem or a console is not harmless).
//!
//! Feetech servos (the SO-100/SO-101 arms' STS3215, on a CH34x adapter) answer at 1 Mbps
//! from the factory; a servo found is printed with id, model, firmware and baud rate
//! ([`crate::feetech::scan_port`]).

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};
use aplomb_hal_dynamixel::serialport::{self, SerialPortType};
use aplomb_hal_dynamixel::table::{Model, BAUD_RATES};
use aplomb_hal_dynamixel::{bus, Link, LinkConfig, SerialTransport};

/// The servo protocols a scan speaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Protocol {
    /// Dynamixel Protocol 2.0.
    Dynamixel,
    /// Feetech SCS/STS.
    Feetech,
}

/// Arguments of `aplomb scan`.
#[derive(clap::Args)]
pub struct Args {
    /// Scan only this port (a path such as /dev/ttyUSB0, or an emulator's pty).
    #[arg(long)]
    port: Option<String>,
    /// The servos' protocol.
    #[arg(long, value_enum, default_value = "dynamixel")]
    protocol: Protocol,
    /// Baud rate to scan at, or `all` for every rate of the protocol (default: the factory
    /// rate, Dynamixel 57600, Feetech 1000000).
    #[arg(long)]
    baud: Option<String>,
    /// Silence in ms after which a ping counts as unanswered.
    #[arg(long, default_value_t = 20)]
    timeout_ms: u64,
    /// Lowest id pinged.
    #[arg(long, default_value_t = 0)]
    first_id: u16,
    /// Highest id pinged (at most 252 for Dynamixel, 253 for Feetech).
    #[arg(long, default_value_t = 253)]
    last_id: u16,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let feetech = args.protocol == Protocol::Feetech;
    let baud = args.baud.clone().unwrap_or_else(|| if feetech { "1000000" } else { "57600" }.to_string());
    let bauds: Vec<u32> = if feetech {
        crate::feetech::bauds(&baud)?
    } else if baud.eq_ignore_ascii_case("all") {
        BAUD_RATES.to_vec()
    } else {
        vec![baud.parse().with_context(|| format!("--baud {baud}: not a number or `all`"))?]
    };
    let ports = list_ports();
    let to_scan: Vec<String> = match &args.port {
        Some(port) => vec![port.clone()],
        None => ports.iter().filter(|p| p.usb.is_some()).map(|p| p.name.clone()).collect(),
    };
    if to_scan.is_empty() {
        println!("no USB serial port to scan (use --port PATH to scan another)");
    }
    let ids = args.first_id..=args.last_id.min(if feetech { 253 } else { 252 });
    let mut total = 0;
    for port in &to_scan {
        if feetech {
            total += crate::feetech::scan_port(port, &bauds, ids.clone(), args.timeout_ms);
            continue;
        }
        for &baud in &bauds {
            let transport = match SerialTransport::open(port, baud) {
                Ok(transport) => transport,
                Err(e) => {
                    println!("{port} @ {baud}: cannot open: {e}");
                    continue;
                }
            };
            let config = LinkConfig { baud, reply_timeout: Duration::from_millis(args.timeout_ms) };
            let mut link = Link::new(transport, port, config);
            let found = bus::scan(&mut link, ids.clone());
            println!("{port} @ {baud} baud: {} servo(s)", found.len());
            for info in &found {
                let name = Model::from_number(info.model).map_or("unknown model", |m| m.name);
                println!("  id {:3}  model {:5} {:<14} firmware {}", info.id, info.model, name, info.firmware);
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
        if let Some(warning) = latency_warning(Path::new("/sys/bus/usb-serial/devices"), &port.port_name) {
            println!("    {warning}");
        }
        out.push(PortInfo { name: port.port_name, usb });
    }
    out
}

/// The latency timer in ms of a USB-serial tty, from `<sysfs>/<tty>/latency_timer`.
fn latency_timer_ms(sysfs: &Path, port: &str) -> Option<u32> {
    let tty = Path::new(port).file_name()?;
    std::fs::read_to_string(sysfs.join(tty).join("latency_timer")).ok()?.trim().parse().ok()
}

/// A warning with the fix when a port's latency timer is above 1 ms.
fn latency_warning(sysfs: &Path, port: &str) -> Option<String> {
    let ms = latency_timer_ms(sysfs, port)?;
    let tty = Path::new(port).file_name()?.to_string_lossy();
    (ms > 1).then(|| {
        format!(
            "warning: latency timer is {ms} ms: every read waits up to {ms} ms. Fix: \
             `echo 1 | sudo tee /sys/bus/usb-serial/devices/{tty}/latency_timer`, or for good a udev rule \
             `ACTION==\"add\", SUBSYSTEM==\"usb-serial\", DRIVER==\"ftdi_sio\", ATTR{{latency_timer}}=\"1\"`"
        )
    })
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
        assert_eq!(latency_timer_ms(&root, "/dev/ttyUSB0"), Some(16));
        let warning = latency_warning(&root, "/dev/ttyUSB0").unwrap();
        assert!(warning.contains("16 ms") && warning.contains("devices/ttyUSB0/latency_timer"), "{warning}");
        assert_eq!(latency_warning(&root, "/dev/ttyUSB1"), None);
        assert_eq!(latency_timer_ms(&root, "/dev/ttyACM0"), None);
        std::fs::remove_dir_all(root).unwrap();
    }
}
