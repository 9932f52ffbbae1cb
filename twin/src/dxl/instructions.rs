//! Instruction builders and status parsers (Protocol 2.0 instruction set subset).
//!
//! Builders append one frame to a caller-owned buffer, so a control loop can reuse its buffer and
//! allocate nothing per cycle.

use super::framing::{BROADCAST_ID, FrameError, Packet, encode_into};

/// Ping: any node answers with its model number and firmware version.
pub const PING: u8 = 0x01;
/// Read `len` bytes from `addr`.
pub const READ: u8 = 0x02;
/// Write bytes at `addr`.
pub const WRITE: u8 = 0x03;
/// Reboot the node (clears hardware errors, RAM area back to defaults).
pub const REBOOT: u8 = 0x08;
/// Sync read: one instruction, each listed node answers in list order.
pub const SYNC_READ: u8 = 0x82;
/// Sync write: one instruction carrying data for many nodes; no answer.
pub const SYNC_WRITE: u8 = 0x83;

/// Status error byte bit 7: the node has a hardware error (read Hardware Error Status for details).
pub const ERROR_ALERT: u8 = 0x80;

/// Result fault in the low 7 bits of a status error byte.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ResultFault {
    /// 0x01: the instruction failed.
    ResultFail,
    /// 0x02: undefined instruction, or reg/action misuse.
    InstructionError,
    /// 0x03: the node received a packet whose CRC did not match.
    CrcError,
    /// 0x04: data out of range for the field.
    DataRangeError,
    /// 0x05: data shorter than the field.
    DataLengthError,
    /// 0x06: data beyond a limit (e.g. position limits).
    DataLimitError,
    /// 0x07: read-only / write-only / undefined address, or EEPROM written with torque on.
    AccessError,
    /// Any other code.
    Other(u8),
}

impl ResultFault {
    /// The fault encoded in a status error byte, or `None` when its low 7 bits are 0.
    pub fn from_error_byte(error: u8) -> Option<Self> {
        Some(match error & 0x7F {
            0 => return None,
            1 => Self::ResultFail,
            2 => Self::InstructionError,
            3 => Self::CrcError,
            4 => Self::DataRangeError,
            5 => Self::DataLengthError,
            6 => Self::DataLimitError,
            7 => Self::AccessError,
            c => Self::Other(c),
        })
    }

    /// The code this fault is sent as.
    pub fn code(self) -> u8 {
        match self {
            Self::ResultFail => 1,
            Self::InstructionError => 2,
            Self::CrcError => 3,
            Self::DataRangeError => 4,
            Self::DataLengthError => 5,
            Self::DataLimitError => 6,
            Self::AccessError => 7,
            Self::Other(c) => c & 0x7F,
        }
    }
}

impl std::fmt::Display for ResultFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{self:?} (0x{:02X})", self.code())
    }
}

/// Appends a ping frame.
pub fn ping(out: &mut Vec<u8>, id: u8) -> Result<(), FrameError> {
    encode_into(out, id, PING, &[], &[])
}

/// Appends a read frame.
pub fn read(out: &mut Vec<u8>, id: u8, addr: u16, len: u16) -> Result<(), FrameError> {
    let a = addr.to_le_bytes();
    let l = len.to_le_bytes();
    encode_into(out, id, READ, &[a[0], a[1], l[0], l[1]], &[])
}

/// Appends a write frame.
pub fn write(out: &mut Vec<u8>, id: u8, addr: u16, data: &[u8]) -> Result<(), FrameError> {
    encode_into(out, id, WRITE, &addr.to_le_bytes(), data)
}

/// Appends a reboot frame.
pub fn reboot(out: &mut Vec<u8>, id: u8) -> Result<(), FrameError> {
    encode_into(out, id, REBOOT, &[], &[])
}

/// Appends a sync read frame (broadcast): nodes `ids` answer, in that order, with `len` bytes at `addr`.
pub fn sync_read(out: &mut Vec<u8>, addr: u16, len: u16, ids: &[u8]) -> Result<(), FrameError> {
    let a = addr.to_le_bytes();
    let l = len.to_le_bytes();
    encode_into(out, BROADCAST_ID, SYNC_READ, &[a[0], a[1], l[0], l[1]], ids)
}

/// Appends a sync write frame (broadcast). Every entry's data must be `len` bytes long.
pub fn sync_write<'a>(
    out: &mut Vec<u8>,
    addr: u16,
    len: u16,
    entries: impl IntoIterator<Item = (u8, &'a [u8])>,
    scratch: &mut Vec<u8>,
) -> Result<(), FrameError> {
    scratch.clear();
    let a = addr.to_le_bytes();
    let l = len.to_le_bytes();
    scratch.extend_from_slice(&[a[0], a[1], l[0], l[1]]);
    for (id, data) in entries {
        if data.len() != usize::from(len) {
            return Err(FrameError::Truncated {
                needed: usize::from(len),
                got: data.len(),
            });
        }
        scratch.push(id);
        scratch.extend_from_slice(data);
    }
    encode_into(out, BROADCAST_ID, SYNC_WRITE, &[], scratch)
}

/// Appends a status frame (device side).
pub fn status(out: &mut Vec<u8>, id: u8, error: u8, params: &[u8]) -> Result<(), FrameError> {
    encode_into(out, id, super::framing::STATUS, &[error], params)
}

/// Payload of a ping status.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PingStatus {
    pub id: u8,
    pub model_number: u16,
    pub firmware: u8,
    pub error: u8,
}

/// Parses a status packet answering a ping.
pub fn parse_ping_status(p: &Packet) -> Result<PingStatus, ParseError> {
    let (id, error, params) = status_parts(p)?;
    match params {
        [m0, m1, fw] => Ok(PingStatus {
            id,
            model_number: u16::from_le_bytes([*m0, *m1]),
            firmware: *fw,
            error,
        }),
        _ => Err(ParseError::Length {
            id,
            expected: 3,
            got: params.len(),
        }),
    }
}

/// Parses a status packet answering a read of `len` bytes: returns (id, error byte, data).
pub fn parse_read_status(p: &Packet, len: usize) -> Result<(u8, u8, &[u8]), ParseError> {
    let (id, error, params) = status_parts(p)?;
    if params.len() != len && ResultFault::from_error_byte(error).is_none() {
        return Err(ParseError::Length {
            id,
            expected: len,
            got: params.len(),
        });
    }
    Ok((id, error, params))
}

fn status_parts(p: &Packet) -> Result<(u8, u8, &[u8]), ParseError> {
    match p {
        Packet::Status { id, error, params } => Ok((*id, *error, params)),
        Packet::Instruction {
            id, instruction, ..
        } => Err(ParseError::NotStatus {
            id: *id,
            instruction: *instruction,
        }),
    }
}

/// Why a status packet could not be parsed as the expected answer.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ParseError {
    #[error("expected a status packet from id {id}, got instruction {instruction:#04x}")]
    NotStatus { id: u8, instruction: u8 },
    #[error("status from id {id}: expected {expected} parameter bytes, got {got}")]
    Length { id: u8, expected: usize, got: usize },
}

/// Parsed instruction parameters (device side).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Instruction<'a> {
    Ping,
    Read {
        addr: u16,
        len: u16,
    },
    Write {
        addr: u16,
        data: &'a [u8],
    },
    Reboot,
    SyncRead {
        addr: u16,
        len: u16,
        ids: &'a [u8],
    },
    /// `data` holds `(id, len bytes)` records back to back.
    SyncWrite {
        addr: u16,
        len: u16,
        data: &'a [u8],
    },
    Unknown {
        instruction: u8,
    },
    /// The parameter count does not fit the instruction.
    Malformed {
        instruction: u8,
    },
}

impl<'a> Instruction<'a> {
    /// Parses an instruction packet's instruction byte and parameters.
    pub fn parse(instruction: u8, params: &'a [u8]) -> Self {
        let u16_at = |i: usize| u16::from_le_bytes([params[i], params[i + 1]]);
        match instruction {
            PING if params.is_empty() => Self::Ping,
            READ if params.len() == 4 => Self::Read {
                addr: u16_at(0),
                len: u16_at(2),
            },
            WRITE if params.len() >= 2 => Self::Write {
                addr: u16_at(0),
                data: &params[2..],
            },
            REBOOT if params.is_empty() => Self::Reboot,
            SYNC_READ if params.len() >= 4 => Self::SyncRead {
                addr: u16_at(0),
                len: u16_at(2),
                ids: &params[4..],
            },
            SYNC_WRITE if params.len() >= 4 => {
                let len = u16_at(2);
                let data = &params[4..];
                if data.len().is_multiple_of(usize::from(len) + 1) {
                    Self::SyncWrite {
                        addr: u16_at(0),
                        len,
                        data,
                    }
                } else {
                    Self::Malformed { instruction }
                }
            }
            PING | READ | WRITE | REBOOT | SYNC_READ | SYNC_WRITE => {
                Self::Malformed { instruction }
            }
            other => Self::Unknown { instruction: other },
        }
    }
}

/// Iterates the `(id, data)` records of a sync write's data block.
pub fn sync_write_records(data: &[u8], len: u16) -> impl Iterator<Item = (u8, &[u8])> {
    data.chunks_exact(usize::from(len) + 1)
        .filter_map(|c| c.split_first().map(|(id, d)| (*id, d)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dxl::framing::Decoder;

    fn one(bytes: &[u8]) -> Packet {
        let mut d = Decoder::new();
        d.push(bytes);
        d.next_packet().unwrap().unwrap()
    }

    #[test]
    fn sdk_vectors() {
        let mut b = vec![];
        ping(&mut b, 1).unwrap();
        assert_eq!(
            b,
            [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E]
        );
        // e-Manual: read present position (132, 4 bytes) of id 1.
        b.clear();
        read(&mut b, 1, 132, 4).unwrap();
        assert_eq!(
            b,
            [
                0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x02, 0x84, 0x00, 0x04, 0x00, 0x1D, 0x15
            ]
        );
        // e-Manual: write 512 to goal position (116) of id 1.
        b.clear();
        write(&mut b, 1, 116, &512u32.to_le_bytes()).unwrap();
        assert_eq!(
            b,
            [
                0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x09, 0x00, 0x03, 0x74, 0x00, 0x00, 0x02, 0x00, 0x00,
                0xCA, 0x89
            ]
        );
        // e-Manual: ping status of an XM430 (model 1030 = 0x0406, firmware 0x26) from id 1.
        b.clear();
        status(&mut b, 1, 0, &[0x06, 0x04, 0x26]).unwrap();
        assert_eq!(
            b,
            [
                0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x55, 0x00, 0x06, 0x04, 0x26, 0x65, 0x5D
            ]
        );
        // e-Manual: sync read of present position (132, 4) from ids 1 and 2.
        b.clear();
        sync_read(&mut b, 132, 4, &[1, 2]).unwrap();
        assert_eq!(
            b,
            [
                0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x09, 0x00, 0x82, 0x84, 0x00, 0x04, 0x00, 0x01, 0x02,
                0xCE, 0xFA
            ]
        );
        // e-Manual: sync write goal position 150 to id 1 and 170 to id 2.
        b.clear();
        let d1 = 150u32.to_le_bytes();
        let d2 = 170u32.to_le_bytes();
        sync_write(&mut b, 116, 4, [(1u8, &d1[..]), (2, &d2[..])], &mut vec![]).unwrap();
        assert_eq!(
            b,
            [
                0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x11, 0x00, 0x83, 0x74, 0x00, 0x04, 0x00, 0x01, 0x96,
                0x00, 0x00, 0x00, 0x02, 0xAA, 0x00, 0x00, 0x00, 0x82, 0x87
            ]
        );
        // e-Manual: reboot id 1.
        b.clear();
        reboot(&mut b, 1).unwrap();
        assert_eq!(
            b,
            [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x08, 0x2F, 0x4E]
        );
    }

    #[test]
    fn parse_round_trip() {
        let mut b = vec![];
        status(&mut b, 5, ERROR_ALERT, &[0x47, 0x50, 3]).unwrap();
        let s = parse_ping_status(&one(&b)).unwrap();
        assert_eq!(
            s,
            PingStatus {
                id: 5,
                model_number: 0x5047,
                firmware: 3,
                error: 0x80
            }
        );
        assert_eq!(ResultFault::from_error_byte(0x80), None);
        assert_eq!(
            ResultFault::from_error_byte(0x87),
            Some(ResultFault::AccessError)
        );
        b.clear();
        sync_read(&mut b, 120, 16, &[1, 2, 3]).unwrap();
        let Packet::Instruction {
            instruction,
            params,
            ..
        } = one(&b)
        else {
            panic!()
        };
        assert_eq!(
            Instruction::parse(instruction, &params),
            Instruction::SyncRead {
                addr: 120,
                len: 16,
                ids: &[1, 2, 3]
            }
        );
        assert_eq!(
            Instruction::parse(SYNC_WRITE, &[116, 0, 4, 0, 1, 2]),
            Instruction::Malformed {
                instruction: SYNC_WRITE
            }
        );
    }
}
