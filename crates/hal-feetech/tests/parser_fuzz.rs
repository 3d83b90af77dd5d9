//! The packet parser and the Sync Read against arbitrary bytes: they never panic, and their
//! answers are consistent.

use aplomb_hal_feetech::protocol::{self, Decoded};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig { cases: 4000, ..ProptestConfig::default() })]

    #[test]
    fn decode_never_panics_and_consumes_within_the_input(bytes in proptest::collection::vec(any::<u8>(), 0..300),
                                                          cap in 0usize..300) {
        let mut params = vec![0u8; cap];
        match protocol::decode(&bytes, &mut params) {
            Decoded::NeedMore => {}
            Decoded::Garbage { skip } => prop_assert!(skip >= 1 && skip <= bytes.len()),
            Decoded::BadChecksum { consumed, .. } | Decoded::TooLong { consumed } => {
                prop_assert!(consumed >= protocol::OVERHEAD && consumed <= bytes.len())
            }
            Decoded::Packet { consumed, param_len, .. } => {
                prop_assert!(consumed <= bytes.len());
                prop_assert!(param_len <= cap && param_len + protocol::OVERHEAD == consumed);
            }
        }
    }

    #[test]
    fn a_stream_of_noise_and_packets_yields_every_packet(noise in proptest::collection::vec(any::<u8>(), 0..40),
                                                       params in proptest::collection::vec(any::<u8>(), 0..60),
                                                       id in 0u8..=253) {
        // Noise, then a packet: decoding to exhaustion, dropping only the header of a frame
        // with a bad checksum, finds the packet with its parameters, unless the noise itself
        // opens a frame that swallows it: one whose length reaches past the stream, or (one
        // chance in 256) whose checksum happens to hold.
        let mut packet = Vec::new();
        protocol::encode(&mut packet, id, 0x00, &params);
        let mut stream = noise.clone();
        stream.extend_from_slice(&packet);
        let mut out = vec![0u8; 256];
        let mut at = 0;
        let mut found = false;
        let mut swallowed = false;
        while at < stream.len() {
            match protocol::decode(&stream[at..], &mut out) {
                Decoded::NeedMore => {
                    // a frame opened in the noise whose length reaches past the stream
                    swallowed |= at < noise.len();
                    break;
                }
                Decoded::Garbage { skip } => at += skip,
                Decoded::BadChecksum { .. } => at += 2,
                Decoded::TooLong { consumed } => at += consumed,
                Decoded::Packet { consumed, id: got, param_len, .. } => {
                    if got == id && out[..param_len] == params[..] && at + consumed == stream.len() {
                        found = true;
                    } else if at + consumed > noise.len() {
                        swallowed = true;
                    }
                    at += consumed;
                }
            }
        }
        prop_assert!(found || swallowed, "noise {noise:02x?}");
    }

    #[test]
    fn encode_then_decode_round_trips(params in proptest::collection::vec(prop_oneof![Just(0xFFu8), any::<u8>()], 0..200),
                                      id in 0u8..=253, first in any::<u8>()) {
        let mut packet = Vec::new();
        protocol::encode(&mut packet, id, first, &params);
        prop_assert_eq!(packet.len(), params.len() + protocol::OVERHEAD);
        let mut out = vec![0u8; 256];
        let decoded = protocol::decode(&packet, &mut out);
        prop_assert_eq!(decoded, Decoded::Packet { consumed: packet.len(), id, first, param_len: params.len() });
        prop_assert_eq!(&out[..params.len()], &params[..]);
    }

    #[test]
    fn sign_magnitude_round_trips_within_its_field(value in -40_000i32..40_000, bit in prop_oneof![Just(10u8), Just(11), Just(15)]) {
        let max = (1i32 << bit) - 1;
        let raw = protocol::to_sign_magnitude(value, bit);
        prop_assert_eq!(protocol::from_sign_magnitude(raw, bit), value.clamp(-max, max));
    }
}

/// A transport that answers the first instruction with scripted chunks, then stays silent.
struct Scripted {
    chunks: std::collections::VecDeque<Vec<u8>>,
    sent: bool,
}

impl aplomb_hal_feetech::Transport for Scripted {
    fn send(&mut self, _bytes: &[u8]) -> std::io::Result<()> {
        self.sent = true;
        Ok(())
    }
    fn receive(&mut self, buf: &mut [u8], _timeout: std::time::Duration) -> std::io::Result<usize> {
        if !self.sent {
            return Ok(0);
        }
        let Some(mut chunk) = self.chunks.pop_front() else { return Ok(0) };
        let n = chunk.len().min(buf.len());
        buf[..n].copy_from_slice(&chunk[..n]);
        if n < chunk.len() {
            chunk.drain(..n);
            self.chunks.push_front(chunk);
        }
        Ok(n)
    }
    fn discard_input(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn link(chunks: std::collections::VecDeque<Vec<u8>>) -> aplomb_hal_feetech::Link<Scripted> {
    let config = aplomb_hal_feetech::LinkConfig { baud: 1_000_000, reply_timeout: std::time::Duration::ZERO };
    aplomb_hal_feetech::Link::new(Scripted { chunks, sent: false }, "scripted", config)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1500, ..ProptestConfig::default() })]

    /// Whatever comes back, a Sync Read reports every slot exactly once and never panics.
    #[test]
    fn sync_reads_report_every_slot_once_whatever_the_reply(
        chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..64), 0..6),
        header in any::<bool>(), count in 1usize..8)
    {
        let ids: Vec<u8> = (1..=count as u8).collect();
        let mut chunks: std::collections::VecDeque<Vec<u8>> = chunks.into();
        if header {
            // Make the noise start like a real reply so that the frame parser runs.
            chunks.push_front(vec![0xFF, 0xFF, 0x01, 0x11, 0x00]);
        }
        let mut seen = vec![0u32; count];
        link(chunks).sync_read(56, 15, &ids, |k, _| seen[k] += 1).unwrap();
        prop_assert!(seen.iter().all(|&n| n == 1), "{seen:?}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// The emulator's replies, cut into arbitrary chunks and with arbitrary servos corrupted or
    /// silent, come out of a Sync Read slot by slot: intact ones as data, the others as errors.
    #[test]
    fn replies_split_anywhere_keep_every_intact_servo(
        cuts in proptest::collection::vec(0usize..400, 0..8),
        fates in proptest::collection::vec(0u8..6, 1..12))
    {
        use aplomb_hal::ErrorKind;
        use aplomb_hal_feetech::emulator::{Emulator, EmulatorConfig, Faults};
        use aplomb_hal_feetech::table::Model;

        let ids: Vec<u8> = (1..=fates.len() as u8).collect();
        let mut emulator = Emulator::new(EmulatorConfig::new(&ids, Model::STS3215));
        for (&id, &fate) in ids.iter().zip(&fates) {
            // 0: corrupted, 1: silent, otherwise intact.
            let faults = Faults { corrupt_next: (fate == 0) as u32, drop_next: (fate == 1) as u32, ..Default::default() };
            emulator.set_faults(id, faults);
        }
        let mut instruction = Vec::new();
        protocol::begin(&mut instruction, 0xFE, 0x82);
        instruction.extend_from_slice(&[56, 2]);
        instruction.extend_from_slice(&ids);
        protocol::finish(&mut instruction);
        let mut reply = Vec::new();
        emulator.handle_bytes(&instruction, &mut reply);
        let mut points: Vec<usize> = cuts.into_iter().map(|c| c.min(reply.len())).collect();
        points.push(0);
        points.push(reply.len());
        points.sort_unstable();
        // No empty chunk: that would be silence, which rightly ends the read.
        points.dedup();
        let chunks = points.windows(2).map(|w| reply[w[0]..w[1]].to_vec()).collect();
        let mut results = vec![None; ids.len()];
        link(chunks).sync_read(56, 2, &ids, |k, r| results[k] = Some(r.map(|(err, data)| (err, data.to_vec())))).unwrap();
        for (k, &fate) in fates.iter().enumerate() {
            let result = results[k].clone().unwrap();
            match fate {
                0 => prop_assert_eq!(result, Err(ErrorKind::Checksum), "slot {}", k),
                1 => prop_assert_eq!(result, Err(ErrorKind::NoResponse), "slot {}", k),
                _ => prop_assert_eq!(result, Ok((0u8, 2048u16.to_le_bytes().to_vec())), "slot {}", k),
            }
        }
    }
}
