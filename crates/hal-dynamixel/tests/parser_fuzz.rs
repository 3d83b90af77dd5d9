//! The packet parser against arbitrary bytes: it never panics, and its answers are consistent.

use aplomb_hal_dynamixel::protocol::{self, Decoded};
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
            Decoded::BadCrc { consumed, .. } | Decoded::TooLong { consumed } => prop_assert!(consumed <= bytes.len()),
            Decoded::Packet { consumed, param_len, .. } => {
                prop_assert!(consumed <= bytes.len());
                prop_assert!(param_len <= cap && param_len + protocol::OVERHEAD <= consumed);
            }
        }
    }

    #[test]
    fn a_stream_of_noise_and_packets_yields_every_packet(noise in proptest::collection::vec(any::<u8>(), 0..40),
                                                       params in proptest::collection::vec(any::<u8>(), 0..60),
                                                       id in 0u8..=252) {
        // Noise, then a packet: decoding to exhaustion finds the packet with its parameters,
        // unless the noise itself happens to open a longer frame that swallows it.
        let mut packet = Vec::new();
        protocol::encode(&mut packet, id, 0x55, &params);
        let mut stream = noise.clone();
        stream.extend_from_slice(&packet);
        let mut out = vec![0u8; 256];
        let mut at = 0;
        let mut found = false;
        while at < stream.len() {
            match protocol::decode(&stream[at..], &mut out) {
                Decoded::NeedMore => break,
                Decoded::Garbage { skip } => at += skip,
                Decoded::BadCrc { .. } | Decoded::TooLong { .. } => at += 1,
                Decoded::Packet { consumed, id: got, param_len, .. } => {
                    if got == id && out[..param_len] == params[..] && at + consumed == stream.len() {
                        found = true;
                    }
                    at += consumed;
                }
            }
        }
        let noise_has_header = protocol::find_header(&noise).is_some()
            || noise.ends_with(&[0xFF]) || noise.ends_with(&[0xFF, 0xFF]) || noise.ends_with(&[0xFF, 0xFF, 0xFD]);
        prop_assert!(found || noise_has_header);
    }

    #[test]
    fn encode_then_decode_round_trips(params in proptest::collection::vec(prop_oneof![Just(0xFFu8), Just(0xFD), any::<u8>()], 0..80),
                                      id in 0u8..=253, instruction in any::<u8>()) {
        let mut packet = Vec::new();
        protocol::encode(&mut packet, id, instruction, &params);
        let mut out = vec![0u8; 200];
        let decoded = protocol::decode(&packet, &mut out);
        prop_assert_eq!(decoded, Decoded::Packet { consumed: packet.len(), id, instruction, param_len: params.len() });
        prop_assert_eq!(&out[..params.len()], &params[..]);
        // After stuffing, no FF FF FD is followed by anything but FD inside the body.
        let body = &packet[8..packet.len() - 2];
        for w in body.windows(4) {
            if w[..3] == [0xFF, 0xFF, 0xFD] {
                prop_assert_eq!(w[3], 0xFD);
            }
        }
    }

    #[test]
    fn fast_block_check_never_panics(anchor in any::<u16>(), block in proptest::collection::vec(any::<u8>(), 0..30)) {
        let _ = protocol::check_fast_block(anchor, &block);
        let _ = protocol::fast_block_anchors(anchor, &block);
    }
}
