//! Frame and codec parsers on arbitrary input: they return errors, never panic, and what they
//! accept re-encodes to what they read.

use std::io::{Read, Write};
use std::time::Duration;

use aplomb_hal_can::mit::{self, MitCommand, MitFrame};
use aplomb_hal_can::motor::{MotorModel, ReplyFormat};
use aplomb_hal_can::slcan::{self, AckMode, SlcanConfig, SlcanPort, SlcanTransport};
use aplomb_hal_can::{CanFrame, CanTransport, TransportError};
use proptest::prelude::*;

fn model() -> impl Strategy<Value = MotorModel> {
    proptest::sample::select(MotorModel::ALL.to_vec())
}

fn format() -> impl Strategy<Value = ReplyFormat> {
    proptest::sample::select(vec![ReplyFormat::MiniCheetah, ReplyFormat::CubeMars, ReplyFormat::Damiao])
}

/// An in-memory slcan adapter: it answers the set-up commands (CR, or nothing when `acks` is
/// false, as the stock CANable firmware; `V` either way), and once opened with `O` delivers
/// `input`; reads time out when it runs dry.
struct MemoryPort {
    acks: bool,
    answers: Vec<u8>,
    line: Vec<u8>,
    open: bool,
    input: Vec<u8>,
    at: usize,
    chunk: usize,
}

impl MemoryPort {
    fn new(acks: bool, input: Vec<u8>, chunk: usize) -> Self {
        Self { acks, answers: Vec::new(), line: Vec::new(), open: false, input, at: 0, chunk }
    }
}

impl Read for MemoryPort {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if !self.answers.is_empty() {
            let n = buf.len().min(self.chunk).min(self.answers.len());
            buf[..n].copy_from_slice(&self.answers[..n]);
            self.answers.drain(..n);
            return Ok(n);
        }
        if !self.open || self.at == self.input.len() {
            return Err(std::io::ErrorKind::TimedOut.into());
        }
        let n = buf.len().min(self.chunk).min(self.input.len() - self.at);
        buf[..n].copy_from_slice(&self.input[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

impl Write for MemoryPort {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        for &b in buf {
            if b != b'\r' {
                self.line.push(b);
                continue;
            }
            let command = std::mem::take(&mut self.line);
            match (command.as_slice(), self.acks) {
                (b"V", true) => self.answers.extend_from_slice(b"V1013\r"),
                (b"V", false) => self.answers.extend_from_slice(b"3f1c0a2e github.com/normaldotcom/canable2-fw.git\r"),
                (b"S9", true) => self.answers.push(0x07),
                (_, true) => self.answers.push(b'\r'),
                (_, false) => {}
            }
            self.open |= command == b"O";
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl SlcanPort for MemoryPort {
    fn set_read_timeout(&mut self, _: Duration) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn the_set_up_finds_out_whether_the_adapter_acknowledges_and_reads_its_version() {
    let config = SlcanConfig { setup_timeout: 0.05, ..SlcanConfig::new("memory", 1_000_000) };
    let frame = b"t0123ABCDEF\r".to_vec();
    for acks in [true, false] {
        let mut t = SlcanTransport::with_port(MemoryPort::new(acks, frame.clone(), 7), &config).unwrap();
        let (mode, version) = if acks {
            (AckMode::Acknowledging, "V1013")
        } else {
            (AckMode::Silent, "3f1c0a2e github.com/normaldotcom/canable2-fw.git")
        };
        assert_eq!((t.ack_mode(), t.firmware()), (mode, Some(version)));
        let got = t.receive(Duration::ZERO).unwrap().expect("the frame after O");
        assert_eq!((got.id(), got.data()), (0x012, &[0xAB, 0xCD, 0xEF][..]));
    }
    // An acknowledging adapter's BEL is an error; S9 is 83.3 kbit/s.
    let config = SlcanConfig { bitrate: 83_333, ..config };
    let err = SlcanTransport::with_port(MemoryPort::new(true, Vec::new(), 7), &config).err().expect("refused");
    assert!(matches!(err, TransportError::Refused { command: "S9", reason: "BEL" }), "{err}");
    // A silent one cannot refuse: the set-up goes on (the motors would not answer).
    assert!(SlcanTransport::with_port(MemoryPort::new(false, Vec::new(), 7), &config).is_ok());
}

proptest! {
    #[test]
    fn slcan_lines_of_any_bytes_parse_or_fail_cleanly(line in proptest::collection::vec(any::<u8>(), 0..40)) {
        if let Ok((frame, ts)) = slcan::parse_frame(&line) {
            // Whatever parses re-encodes to the same frame.
            let mut out = [0u8; 32];
            let n = slcan::encode_frame(&frame, ts, &mut out);
            prop_assert_eq!(slcan::parse_frame(&out[..n - 1]).unwrap(), (frame, ts));
        }
    }

    #[test]
    fn every_frame_survives_the_slcan_round_trip(
        id in 0u32..=0x1FFF_FFFF, extended: bool, remote: bool,
        data in proptest::collection::vec(any::<u8>(), 0..=8), ts in proptest::option::of(any::<u16>()),
    ) {
        let id = if extended { id } else { id & 0x7FF };
        let frame = if remote { CanFrame::remote(id, extended, data.len() as u8) } else { CanFrame::new(id, extended, false, &data) }.unwrap();
        let mut out = [0u8; 32];
        let n = slcan::encode_frame(&frame, ts, &mut out);
        prop_assert!(n <= slcan::MAX_LINE);
        prop_assert_eq!(slcan::parse_frame(&out[..n - 1]).unwrap(), (frame, ts));
    }

    #[test]
    fn replies_and_commands_of_any_bytes_decode_or_fail_cleanly(
        model in model(), format in format(), data in proptest::collection::vec(any::<u8>(), 0..12),
    ) {
        let ranges = model.ranges();
        if let Ok(reply) = mit::decode_reply(format, &ranges, &data) {
            prop_assert!(reply.position >= ranges.position.min - 1e-9 && reply.position <= ranges.position.max + 1e-9);
            prop_assert!(reply.velocity.abs() <= ranges.velocity.max + 1e-9);
            prop_assert!(reply.torque.abs() <= ranges.torque.max + 1e-9);
            let _ = reply.fault();
        }
        if let Ok(MitFrame::Command(command)) = mit::decode_command(&data, &ranges) {
            // A decoded command re-encodes to the bytes it came from.
            prop_assert_eq!(&mit::encode_command(&command, &ranges).unwrap()[..], &data[..]);
        }
    }

    #[test]
    fn any_command_encodes_in_range_or_is_refused(
        model in model(),
        fields in proptest::array::uniform5(prop_oneof![any::<f64>(), -1e3f64..1e3]),
    ) {
        let ranges = model.ranges();
        let command = MitCommand { position: fields[0], velocity: fields[1], kp: fields[2], kd: fields[3], torque: fields[4] };
        match mit::encode_command(&command, &ranges) {
            Ok(data) => {
                let MitFrame::Command(back) = mit::decode_command(&data, &ranges).unwrap() else {
                    return Err(TestCaseError::fail("a command decoded as a special frame"));
                };
                let (clamped, _) = command.clamped(&ranges);
                let q = mit::quantum(ranges.position, 16);
                prop_assert!((back.position - clamped.position).abs() <= q / 2.0 + 1e-9);
                prop_assert!(back.kp >= 0.0 && back.kp <= ranges.kp.max + 1e-9);
            }
            Err(_) => prop_assert!(fields.iter().any(|x| !x.is_finite())),
        }
    }

    #[test]
    fn the_slcan_receive_path_survives_any_byte_stream(
        noise in proptest::collection::vec(any::<u8>(), 0..600), chunk in 1usize..64,
    ) {
        // After the set-up: noise with a valid frame at the end.
        let mut input = noise.clone();
        input.extend_from_slice(b"\rt0123ABCDEF\r");
        let port = MemoryPort::new(true, input, chunk);
        let mut t = SlcanTransport::with_port(port, &SlcanConfig::new("memory", 1_000_000)).unwrap();
        let mut frames = 0;
        while let Some(frame) = t.receive(Duration::ZERO).unwrap() {
            frames += 1;
            prop_assert!(frames < 600);
            let _ = frame.data();
        }
        // The noise may swallow nothing but its own line: the final frame is always read.
        prop_assert!(frames >= 1);
    }
}
