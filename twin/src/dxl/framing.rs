//! Packets <-> bytes: encoding with byte stuffing, and an incremental decoder.
//!
//! Frame layout (Protocol 2.0):
//!
//! ```text
//! FF FF FD 00 | id | len_lo len_hi | instruction | [error] params... | crc_lo crc_hi
//! ```
//!
//! `len` counts the bytes after it: instruction, (stuffed) parameters and the two CRC bytes. The CRC
//! covers everything before it, header included. Byte stuffing: inside the instruction+parameter
//! region, every `FF FF FD` is followed by an extra `FD`, so that a header never appears inside a
//! packet; the decoder removes it again. A status packet is instruction [`STATUS`] (0x55), whose first
//! parameter is the error byte.

use super::crc;

/// Packet header.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// Instruction byte of a status (reply) packet.
pub const STATUS: u8 = 0x55;
/// Broadcast id: every node executes, none answers (except ping, sync read and bulk read).
pub const BROADCAST_ID: u8 = 0xFE;
/// Highest id a node can have.
pub const MAX_ID: u8 = 0xFC;
/// Largest value of the length field the decoder accepts (the SDK's receive buffer is 1024 bytes;
/// a full 32-node sync write of 8 bytes each is under 300).
pub const MAX_LENGTH_FIELD: usize = 1024;
/// Bytes before the instruction: header, id, length.
const PREFIX: usize = 7;

/// What can be wrong with a frame. The decoder reports these and resynchronises; it never panics.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error(
        "frame from id {id}: bad CRC, expected {expected:#06x} (computed), got {got:#06x} (received)"
    )]
    BadCrc { id: u8, expected: u16, got: u16 },
    #[error("frame from id {id}: length field {length} outside 3..={max}", max = MAX_LENGTH_FIELD)]
    BadLength { id: u8, length: usize },
    #[error("frame with invalid id {id:#04x}")]
    BadId { id: u8 },
    #[error("status packet from id {id} has no error byte")]
    MissingErrorByte { id: u8 },
    #[error("truncated frame: need {needed} bytes, have {got}")]
    Truncated { needed: usize, got: usize },
    #[error("packet too long to encode: {params} parameter bytes")]
    TooLong { params: usize },
}

/// One decoded packet (parameters already unstuffed).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Packet {
    /// Host -> node.
    Instruction {
        id: u8,
        instruction: u8,
        params: Vec<u8>,
    },
    /// Node -> host: `error` is the status error byte (bit 7 = hardware alert, low 7 bits = result fault).
    Status { id: u8, error: u8, params: Vec<u8> },
}

impl Packet {
    /// Id of the sender (status) or addressee (instruction).
    pub fn id(&self) -> u8 {
        match self {
            Packet::Instruction { id, .. } | Packet::Status { id, .. } => *id,
        }
    }

    /// Encodes this packet into a fresh byte vector.
    pub fn encode(&self) -> Result<Vec<u8>, FrameError> {
        let mut out = Vec::new();
        match self {
            Packet::Instruction {
                id,
                instruction,
                params,
            } => encode_into(&mut out, *id, *instruction, &[], params)?,
            Packet::Status { id, error, params } => {
                encode_into(&mut out, *id, STATUS, &[*error], params)?
            }
        }
        Ok(out)
    }
}

/// Appends one complete frame to `out`: header, id, length, `instruction`, then `head` and `params`
/// (concatenated, stuffed), CRC. `head` lets status packets put their error byte first without copying.
pub fn encode_into(
    out: &mut Vec<u8>,
    id: u8,
    instruction: u8,
    head: &[u8],
    params: &[u8],
) -> Result<(), FrameError> {
    let start = out.len();
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&[0, 0]); // length, patched below
    let region_start = out.len();
    out.push(instruction);
    // Stuffing over instruction + params: after each FF FF FD emit an extra FD (SDK `addStuffing`).
    // A stuffing FD never completes another FF FF FD, so looking at the output is equivalent.
    for &b in head.iter().chain(params.iter()) {
        out.push(b);
        if b == 0xFD
            && out.len() - region_start >= 3
            && out[out.len() - 3..out.len() - 1] == [0xFF, 0xFF]
        {
            out.push(0xFD);
        }
    }
    let body = out.len() - start - PREFIX; // instruction + stuffed params
    let length = body + 2;
    if length > MAX_LENGTH_FIELD {
        out.truncate(start);
        return Err(FrameError::TooLong {
            params: head.len() + params.len(),
        });
    }
    let len = (length as u16).to_le_bytes();
    out[start + 5] = len[0];
    out[start + 6] = len[1];
    let c = crc::crc16(&out[start..]);
    out.extend_from_slice(&c.to_le_bytes());
    Ok(())
}

/// Stuffs a byte region the way the SDK's `addStuffing` does (for tests and tools).
pub fn stuff(region: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(region.len() + 4);
    for &b in region {
        out.push(b);
        let n = out.len();
        if n >= 3 && out[n - 3..] == [0xFF, 0xFF, 0xFD] {
            // Only count an FD that is not itself a stuffing byte: handled because we look at `out`
            // after pushing, and a stuffing FD follows an FD, so `FF FF FD FD` cannot re-match.
            out.push(0xFD);
        }
    }
    out
}

/// Removes stuffing: drops the `FD` after each `FF FF FD`.
pub fn unstuff(region: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(region.len());
    let mut i = 0;
    while i < region.len() {
        let b = region[i];
        out.push(b);
        let n = out.len();
        if n >= 3 && out[n - 3..] == [0xFF, 0xFF, 0xFD] && region.get(i + 1) == Some(&0xFD) {
            i += 1; // skip the stuffing byte
        }
        i += 1;
    }
    out
}

/// Incremental decoder: feed bytes as they arrive with [`Decoder::push`], take packets with
/// [`Decoder::next_packet`]. Bytes before a header are skipped (and counted); a frame is taken only
/// when complete and its CRC matches.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    start: usize,
    skipped: u64,
    last_frame: Vec<u8>,
}

impl Decoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 && self.start >= self.buf.len() / 2 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Forgets everything buffered (after a timeout or before a retry).
    pub fn clear(&mut self) {
        self.buf.clear();
        self.start = 0;
    }

    /// Bytes buffered and not yet consumed.
    pub fn pending(&self) -> &[u8] {
        &self.buf[self.start..]
    }

    /// Total bytes skipped so far because they were not part of a valid frame.
    pub fn skipped_bytes(&self) -> u64 {
        self.skipped
    }

    /// The raw bytes (as received, stuffed, with CRC) of the last packet returned.
    pub fn last_frame(&self) -> &[u8] {
        &self.last_frame
    }

    /// If the buffer holds an incomplete frame after a header, how many bytes the frame needs and
    /// how many are there (for "short frame" errors after a timeout).
    pub fn partial_frame(&self) -> Option<FrameError> {
        let p = self.pending();
        let h = find_header(p)?;
        let p = &p[h..];
        let needed = if p.len() >= PREFIX {
            PREFIX + u16::from_le_bytes([p[5], p[6]]) as usize
        } else {
            PREFIX
        };
        (p.len() < needed).then_some(FrameError::Truncated {
            needed,
            got: p.len(),
        })
    }

    /// Next packet, if a complete one is buffered. `Some(Err(_))` reports a bad frame that was
    /// dropped; call again to continue after it. `None`: need more bytes.
    pub fn next_packet(&mut self) -> Option<Result<Packet, FrameError>> {
        loop {
            let p = &self.buf[self.start..];
            let Some(h) = find_header(p) else {
                // Keep up to 3 trailing bytes that could begin a header.
                let keep = trailing_header_prefix(p);
                let drop = p.len() - keep;
                self.skipped += drop as u64;
                self.start += drop;
                return None;
            };
            self.skipped += h as u64;
            self.start += h;
            let p = &self.buf[self.start..];
            if p.len() < PREFIX {
                return None;
            }
            let id = p[4];
            let length = u16::from_le_bytes([p[5], p[6]]) as usize;
            if id > MAX_ID && id != BROADCAST_ID {
                self.drop_header();
                return Some(Err(FrameError::BadId { id }));
            }
            if !(3..=MAX_LENGTH_FIELD).contains(&length) {
                self.drop_header();
                return Some(Err(FrameError::BadLength { id, length }));
            }
            let total = PREFIX + length;
            if p.len() < total {
                return None;
            }
            let frame = &p[..total];
            let expected = crc::crc16(&frame[..total - 2]);
            let got = u16::from_le_bytes([frame[total - 2], frame[total - 1]]);
            if expected != got {
                self.drop_header();
                return Some(Err(FrameError::BadCrc { id, expected, got }));
            }
            let region = unstuff(&frame[PREFIX..total - 2]);
            self.last_frame.clear();
            self.last_frame.extend_from_slice(frame);
            self.start += total;
            let Some((&instruction, rest)) = region.split_first() else {
                continue; // impossible: length >= 3 leaves at least the instruction byte
            };
            if instruction == STATUS {
                let Some((&error, params)) = rest.split_first() else {
                    return Some(Err(FrameError::MissingErrorByte { id }));
                };
                return Some(Ok(Packet::Status {
                    id,
                    error,
                    params: params.to_vec(),
                }));
            }
            return Some(Ok(Packet::Instruction {
                id,
                instruction,
                params: rest.to_vec(),
            }));
        }
    }

    /// Skips the first byte of the current header so that the search resumes after it.
    fn drop_header(&mut self) {
        self.start += 1;
        self.skipped += 1;
    }
}

fn find_header(p: &[u8]) -> Option<usize> {
    p.windows(HEADER.len()).position(|w| w == HEADER)
}

/// Length of the longest suffix of `p` that is a proper prefix of the header.
fn trailing_header_prefix(p: &[u8]) -> usize {
    (1..HEADER.len())
        .rev()
        .find(|&k| p.len() >= k && p[p.len() - k..] == HEADER[..k])
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode_all(bytes: &[u8]) -> Vec<Result<Packet, FrameError>> {
        let mut d = Decoder::new();
        d.push(bytes);
        std::iter::from_fn(|| d.next_packet()).collect()
    }

    #[test]
    fn ping_id1_vector() {
        let p = Packet::Instruction {
            id: 1,
            instruction: 0x01,
            params: vec![],
        };
        assert_eq!(
            p.encode().unwrap(),
            [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E]
        );
    }

    #[test]
    fn stuffing_matches_reference() {
        assert_eq!(stuff(&[0xFF, 0xFF, 0xFD]), [0xFF, 0xFF, 0xFD, 0xFD]);
        assert_eq!(
            stuff(&[0xFF, 0xFF, 0xFF, 0xFD]),
            [0xFF, 0xFF, 0xFF, 0xFD, 0xFD]
        );
        assert_eq!(
            stuff(&[0xFF, 0xFD, 0xFF, 0xFF, 0xFD, 0x01]),
            [0xFF, 0xFD, 0xFF, 0xFF, 0xFD, 0xFD, 0x01]
        );
        assert_eq!(
            stuff(&[0xFF, 0xFF, 0xFD, 0xFD]),
            [0xFF, 0xFF, 0xFD, 0xFD, 0xFD]
        );
        for case in [
            &[0xFF, 0xFF, 0xFD][..],
            &[0xFF, 0xFF, 0xFD, 0xFD],
            &[1, 0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD],
        ] {
            assert_eq!(unstuff(&stuff(case)), case);
        }
    }

    #[test]
    fn encoder_stuffs_like_reference() {
        // Write 0xFFFFFDxx style data: instruction + params FF FF FD must get a stuffing FD.
        let params = [0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00];
        let p = Packet::Instruction {
            id: 1,
            instruction: 0x03,
            params: params.to_vec(),
        };
        let bytes = p.encode().unwrap();
        let mut region = vec![0x03];
        region.extend_from_slice(&params);
        assert_eq!(&bytes[7..bytes.len() - 2], stuff(&region).as_slice());
        assert_eq!(
            u16::from_le_bytes([bytes[5], bytes[6]]) as usize,
            stuff(&region).len() + 2
        );
        assert_eq!(decode_all(&bytes), vec![Ok(p)]);
    }

    #[test]
    fn instruction_ff_starts_a_run() {
        let p = Packet::Instruction {
            id: 3,
            instruction: 0xFF,
            params: vec![0xFF, 0xFD, 7],
        };
        let bytes = p.encode().unwrap();
        assert_eq!(&bytes[7..11], &[0xFF, 0xFF, 0xFD, 0xFD]);
        assert_eq!(decode_all(&bytes), vec![Ok(p)]);
    }

    #[test]
    fn garbage_split_and_bad_crc() {
        let good = Packet::Status {
            id: 7,
            error: 0,
            params: vec![1, 2, 3],
        };
        let mut bytes = vec![0x00, 0xFF, 0x12, 0xFF, 0xFF];
        bytes.extend(good.encode().unwrap());
        let mut bad = good.encode().unwrap();
        let n = bad.len();
        bad[n - 1] ^= 0x01;
        bytes.extend(&bad);
        bytes.extend(good.encode().unwrap());
        let mut d = Decoder::new();
        let mut out = vec![];
        for chunk in bytes.chunks(3) {
            d.push(chunk);
            while let Some(r) = d.next_packet() {
                out.push(r);
            }
        }
        assert_eq!(out.len(), 3);
        assert_eq!(out[0], Ok(good.clone()));
        assert!(matches!(out[1], Err(FrameError::BadCrc { id: 7, .. })));
        assert_eq!(out[2], Ok(good));
    }

    #[test]
    fn partial_frame_reported() {
        let bytes = Packet::Status {
            id: 2,
            error: 0,
            params: vec![9; 10],
        }
        .encode()
        .unwrap();
        let mut d = Decoder::new();
        d.push(&bytes[..12]);
        assert!(d.next_packet().is_none());
        assert_eq!(
            d.partial_frame(),
            Some(FrameError::Truncated {
                needed: bytes.len(),
                got: 12
            })
        );
    }

    #[test]
    fn bad_length_resyncs() {
        let good = Packet::Instruction {
            id: 1,
            instruction: 1,
            params: vec![],
        }
        .encode()
        .unwrap();
        let mut bytes = vec![0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x01, 0x00];
        bytes.extend(&good);
        let out = decode_all(&bytes);
        assert!(matches!(
            out[0],
            Err(FrameError::BadLength { id: 1, length: 1 })
        ));
        assert!(out[1].is_ok());
    }
}
