//! Framing: round trips over random packets, stuffing edge cases, and properties over arbitrary
//! bytes (the decoder never panics and never accepts a frame whose CRC does not match).

use facetwin_twin::dxl::crc::crc16;
use facetwin_twin::dxl::framing::{Decoder, FrameError, HEADER, Packet, stuff, unstuff};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Bytes biased toward the ones stuffing is about.
fn biased_byte(rng: &mut ChaCha8Rng) -> u8 {
    match rng.random_range(0..4) {
        0 => 0xFF,
        1 => 0xFD,
        2 => 0x00,
        _ => rng.random(),
    }
}

fn random_packet(rng: &mut ChaCha8Rng) -> Packet {
    let id = if rng.random_bool(0.1) {
        0xFE
    } else {
        rng.random_range(0..=0xFC)
    };
    let n = rng.random_range(0..300);
    let params: Vec<u8> = (0..n).map(|_| biased_byte(rng)).collect();
    if rng.random_bool(0.5) {
        Packet::Status {
            id,
            error: biased_byte(rng),
            params,
        }
    } else {
        let instruction = loop {
            let i = biased_byte(rng);
            if i != 0x55 {
                break i;
            }
        };
        Packet::Instruction {
            id,
            instruction,
            params,
        }
    }
}

fn valid_frame(frame: &[u8]) -> bool {
    frame.len() >= 10
        && frame[..4] == HEADER
        && u16::from_le_bytes([frame[frame.len() - 2], frame[frame.len() - 1]])
            == crc16(&frame[..frame.len() - 2])
}

#[test]
fn random_packets_round_trip_through_garbage_and_chunking() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5EED);
    for _ in 0..300 {
        let packets: Vec<Packet> = (0..rng.random_range(1..6))
            .map(|_| random_packet(&mut rng))
            .collect();
        let mut stream = vec![];
        for p in &packets {
            // Garbage without a header in it between frames.
            for _ in 0..rng.random_range(0..8) {
                stream.push(rng.random_range(0..0xFD));
            }
            stream.extend(p.encode().unwrap());
        }
        let mut d = Decoder::new();
        let mut got = vec![];
        let mut i = 0;
        while i < stream.len() {
            let n = rng.random_range(1..64).min(stream.len() - i);
            d.push(&stream[i..i + n]);
            i += n;
            while let Some(r) = d.next_packet() {
                let p = r.expect("valid frames decode");
                assert!(valid_frame(d.last_frame()));
                got.push(p);
            }
        }
        assert_eq!(got, packets);
    }
}

#[test]
fn encoded_frames_never_contain_a_header_after_their_own() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..2000 {
        let bytes = random_packet(&mut rng).encode().unwrap();
        // Stuffing guarantees no FF FF FD inside instruction+params, so no false header.
        let body = &bytes[7..bytes.len() - 2];
        for w in body.windows(4) {
            assert_ne!(w, [0xFF, 0xFF, 0xFD, 0x00]);
        }
        assert_eq!(
            u16::from_le_bytes([bytes[5], bytes[6]]) as usize,
            bytes.len() - 7
        );
    }
}

#[test]
fn stuffing_round_trips_random_regions() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..5000 {
        let n = rng.random_range(0..40);
        let region: Vec<u8> = (0..n).map(|_| biased_byte(&mut rng)).collect();
        let s = stuff(&region);
        assert_eq!(unstuff(&s), region);
        let runs = region
            .windows(3)
            .filter(|w| *w == [0xFF, 0xFF, 0xFD])
            .count();
        assert_eq!(s.len(), region.len() + runs);
    }
}

#[test]
fn every_single_bit_flip_after_the_length_is_rejected() {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    for _ in 0..40 {
        let frame = random_packet(&mut rng).encode().unwrap();
        for byte in 7..frame.len() {
            for bit in 0..8 {
                let mut bad = frame.clone();
                bad[byte] ^= 1 << bit;
                let mut d = Decoder::new();
                d.push(&bad);
                let mut accepted = 0;
                let mut crc_errors = 0;
                while let Some(r) = d.next_packet() {
                    match r {
                        Ok(_) => {
                            assert!(valid_frame(d.last_frame()));
                            accepted += 1;
                        }
                        Err(FrameError::BadCrc { .. }) => crc_errors += 1,
                        Err(_) => {}
                    }
                }
                assert_eq!(accepted, 0, "flip of bit {bit} in byte {byte} accepted");
                assert!(crc_errors >= 1);
            }
        }
    }
}

fn config() -> Config {
    Config {
        cases: 2000,
        rng_seed: RngSeed::Fixed(0xFACE),
        failure_persistence: None,
        ..Config::default()
    }
}

proptest! {
    #![proptest_config(config())]

    /// Arbitrary bytes in arbitrary chunks: no panic, and whatever is accepted is a complete frame
    /// with a matching CRC that occurs in the input.
    #[test]
    fn decoder_never_panics_nor_accepts_bad_crc(
        bytes in proptest::collection::vec(any::<u8>(), 0..600),
        chunk in 1usize..50,
        seed_header in any::<bool>(),
    ) {
        let mut input = bytes.clone();
        if seed_header && input.len() > 8 {
            // Make header-looking prefixes common, so the length/CRC paths are exercised.
            input[..4].copy_from_slice(&HEADER);
        }
        let mut d = Decoder::new();
        for c in input.chunks(chunk) {
            d.push(c);
            while let Some(r) = d.next_packet() {
                if r.is_ok() {
                    let f = d.last_frame().to_vec();
                    prop_assert!(valid_frame(&f));
                    prop_assert!(input.windows(f.len()).any(|w| w == f.as_slice()));
                }
            }
        }
        let _ = d.partial_frame();
    }

    /// A valid frame with arbitrary corruption of its bytes after the header is never accepted
    /// unless the corrupted bytes still form a frame with a matching CRC.
    #[test]
    fn corrupted_frames_rejected(
        params in proptest::collection::vec(any::<u8>(), 0..64),
        flips in proptest::collection::vec((any::<usize>(), 1u8..=255), 1..4),
    ) {
        let frame = Packet::Instruction { id: 3, instruction: 0x03, params }.encode().unwrap();
        let mut bad = frame.clone();
        for (pos, mask) in flips {
            let i = 4 + pos % (bad.len() - 4);
            bad[i] ^= mask;
        }
        let mut d = Decoder::new();
        d.push(&bad);
        while let Some(r) = d.next_packet() {
            if r.is_ok() {
                prop_assert!(valid_frame(d.last_frame()));
            }
        }
    }

    /// Arbitrary received cycle-read bytes and ticks (any u16, not only < 32768): decoding and the
    /// tick unwrapping never panic, also in a debug build with overflow checks, and the unwrapped
    /// step is always below one wrap.
    #[test]
    fn received_cycle_bytes_never_panic(
        block in proptest::collection::vec(any::<u8>(), 0..24),
        last in any::<u16>(),
        tick in any::<u16>(),
    ) {
        let r = facetwin_twin::serial_bus::CycleRecord::parse(&block);
        if block.len() >= 16 {
            prop_assert_eq!(r.tick_ms, u16::from_le_bytes([block[0], block[1]]));
        }
        let d = facetwin_twin::serial_bus::tick_delta_ms(last, tick);
        prop_assert!(d < 32768);
        prop_assert_eq!(d, (u64::from(tick % 32768) + 32768 - u64::from(last % 32768)) % 32768);
    }
}

#[test]
fn tick_at_or_above_32768_unwraps_without_overflow() {
    use facetwin_twin::serial_bus::tick_delta_ms;
    assert_eq!(tick_delta_ms(32767, 0), 1);
    assert_eq!(tick_delta_ms(40000, 40005), 5);
    assert_eq!(tick_delta_ms(u16::MAX, 0), 1);
}
