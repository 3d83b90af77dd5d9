//! `aplomb scan`: lists serial ports and finds the Dynamixel (or, with `--protocol feetech`,
//! the Feetech) servos on them.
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
//!
//! `--can slcan:PATH` or `--can socketcan:IFACE` scans a CAN bus for MIT-mode motors instead
//! (`aplomb_hal_can::scan`): ids, the family and models where the protocol tells, error state.
//! CubeMars and bgkatz drivers are asked with "exit motor mode": they end torque-off.
//! Feetech servos (the SO-100/SO-101 arms' STS3215, on a CH34x adapter) answer at 1 Mbps
//! from the factory; a servo found is printed with id, model, firmware and baud rate
//! ([`crate::feetech::scan_port`]).

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};
use aplomb_hal::ServoInfo;
use aplomb_hal_dynamixel::latency::{LatencyOutcome, LatencyTimer, SYSFS_USB_SERIAL};
use aplomb_hal_dynamixel::serialport::{self, SerialPortType};
use aplomb_hal_dynamixel::table::{Model, BAUD_RATES};
use aplomb_hal_dynamixel::{bus, opencr, Link, LinkConfig, SerialTransport};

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
    /// Highest id pinged (at most 252 for Dynamixel, 253 for Feetech; CAN: at most 0x7FF).
    #[arg(long, default_value_t = 253)]
    last_id: u16,
    /// Scan a CAN bus for MIT-mode motors instead: `slcan:PATH` or `socketcan:IFACE`. Motors
    /// other than Damiao are asked with "exit motor mode" and end torque-off.
    #[arg(long, value_name = "slcan:PATH|socketcan:IFACE")]
    can: Option<String>,
    /// Bitrate of the CAN bus, bit/s (an slcan adapter is set to it).
    #[arg(long, default_value_t = 1_000_000)]
    can_bitrate: u32,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    if let Some(spec) = &args.can {
        return scan_can(spec, &args);
    }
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

/// The CAN interface of `--can`: `slcan:PATH` (or a bare `/dev/…` path), `socketcan:IFACE`.
fn can_interface(spec: &str) -> Result<aplomb_hal_can::config::InterfaceConfig> {
    use aplomb_hal_can::config::InterfaceConfig;
    let slcan = |port: &str| InterfaceConfig::Slcan {
        port: port.into(),
        s7_bitrate: 800_000,
        serial_baud: 115_200,
        timestamps: false,
    };
    match spec.split_once(':') {
        Some(("slcan", path)) if !path.is_empty() => Ok(slcan(path)),
        Some(("socketcan", iface)) if !iface.is_empty() => Ok(InterfaceConfig::Socketcan { interface: iface.into() }),
        None if spec.starts_with('/') => Ok(slcan(spec)),
        _ => anyhow::bail!("--can {spec}: expected slcan:PATH or socketcan:IFACE"),
    }
}

/// `--can`: the MIT-mode motors that answer on the bus.
fn scan_can(spec: &str, args: &Args) -> Result<()> {
    use aplomb_hal_can::transport::AnyTransport;
    let interface = can_interface(spec)?;
    let mut transport =
        AnyTransport::open(&interface, args.can_bitrate).with_context(|| format!("--can {spec}: cannot open"))?;
    if let AnyTransport::Slcan(t) = &transport {
        let acks = match t.ack_mode() {
            aplomb_hal_can::slcan::AckMode::Acknowledging => "acknowledges commands",
            aplomb_hal_can::slcan::AckMode::Silent => "acknowledges nothing (stock CANable firmware)",
        };
        println!("{spec}: slcan adapter {acks}, firmware {:?}", t.firmware().unwrap_or("(no answer to V)"));
    }
    let ids = args.first_id.max(1)..=args.last_id.min(0x7FF);
    let found = aplomb_hal_can::scan::scan(&mut transport, ids, Duration::from_millis(args.timeout_ms))?;
    println!("{spec} @ {} bit/s: {} motor(s)", args.can_bitrate, found.len());
    for motor in &found {
        let temperature = motor.temperature.map(|t| format!("  {t:.0} °C")).unwrap_or_default();
        let fault = if motor.fault.is_empty() { "no fault".to_string() } else { format!("fault {}", motor.fault) };
        println!("  id {:4}  reply id {:#05x}  {}  {fault}{temperature}", motor.id, motor.reply_id, motor.describe());
    }
    #[cfg(target_os = "linux")]
    if let AnyTransport::SocketCan(t) = &transport {
        let stats = t.stats();
        println!(
            "  bus {:?}, {} error frame(s), TX/RX error counters {}/{}",
            stats.state, stats.error_frames, stats.tx_errors, stats.rx_errors
        );
    }
    if found.is_empty() {
        println!("no motor answered: check power, wiring, termination, bitrate (--can-bitrate) and ids");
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
    fn can_specs_name_an_slcan_port_or_a_socketcan_interface() {
        use aplomb_hal_can::config::InterfaceConfig;
        assert!(
            matches!(can_interface("slcan:/dev/ttyACM0").unwrap(), InterfaceConfig::Slcan { port, .. } if port == "/dev/ttyACM0")
        );
        assert!(matches!(can_interface("/dev/ttyACM1").unwrap(), InterfaceConfig::Slcan { .. }));
        assert_eq!(can_interface("socketcan:can0").unwrap(), InterfaceConfig::Socketcan { interface: "can0".into() });
        for bad in ["can0", "slcan:", "usb:/dev/x"] {
            assert!(can_interface(bad).unwrap_err().to_string().contains("slcan:PATH or socketcan:IFACE"), "{bad}");
        }
    }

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
