//! DYNAMIXEL Protocol 2.0, byte-compatible with the official DYNAMIXEL SDK.
//!
//! Layers, each usable and testable alone (lowest first):
//!
//! 1. [`crc`]: the CRC-16 (polynomial 0x8005, initial value 0) every packet ends with.
//! 2. [`framing`]: one packet <-> bytes: header `FF FF FD 00`, id, little-endian length, instruction,
//!    parameters with byte stuffing, CRC; plus an incremental [`framing::Decoder`] that finds frames in
//!    a byte stream, skips garbage and never accepts a frame whose CRC does not match.
//! 3. [`instructions`]: builders for ping, read, write, reboot, sync read and sync write, and parsers
//!    for the status packets that answer them (error byte, ping payload).
//! 4. [`control_table`]: the register map of a Pengrui actuator node, with DYNAMIXEL X-series
//!    addresses and sizes wherever the X-series has the field.
//!
//! Nothing here knows about actuators, SI units or time; positions are raw motor steps (`i32`).
//! The serial bus ([`crate::serial_bus`]) and the device-side emulator ([`crate::emulator`]) sit on top.

pub mod control_table;
pub mod crc;
pub mod framing;
pub mod instructions;

pub use framing::{Decoder, FrameError, Packet};
