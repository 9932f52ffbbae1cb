//! Control table of a Pengrui actuator node, defined in one place.
//!
//! Addresses and sizes follow the DYNAMIXEL X-series wherever the X-series has the field, so tools
//! made for those servos (DYNAMIXEL Wizard, the SDK examples) read and write the right registers.
//! Units differ where a stepper has its own natural unit, and are given per field: positions are
//! motor microsteps (`i32`), velocities steps/s, accelerations steps/s². Addresses below 64 are the
//! EEPROM area (writable only with torque off, as on the X-series); 64 and above are RAM.
//!
//! One vendor field lives outside every X-series table: [`SIM_ADVANCE_US`], written only to an
//! emulated node to advance its clock in lock-step with the host (a real node does not have it).

/// Who may access a field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    Read,
    ReadWrite,
    Write,
}

/// One register: name, address, size in bytes, access.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    pub addr: u16,
    pub size: u16,
    pub access: Access,
}

impl Field {
    /// First address after this field.
    pub const fn end(&self) -> u16 {
        self.addr + self.size
    }
}

const fn f(name: &'static str, addr: u16, size: u16, access: Access) -> Field {
    Field {
        name,
        addr,
        size,
        access,
    }
}

use Access::*;

/// Model number of a Pengrui actuator node ("GP" little-endian).
pub const PENGRUI_MODEL_NUMBER: u16 = 0x5047;
/// Firmware version the emulator reports.
pub const PENGRUI_FIRMWARE: u8 = 1;

pub const MODEL_NUMBER: Field = f("model_number", 0, 2, Read);
pub const MODEL_INFORMATION: Field = f("model_information", 2, 4, Read);
pub const FIRMWARE_VERSION: Field = f("firmware_version", 6, 1, Read);
pub const ID: Field = f("id", 7, 1, ReadWrite);
/// X-series baud codes: 0 9600, 1 57600, 2 115200, 3 1M, 4 2M, 5 3M, 6 4M, 7 4.5M.
pub const BAUD_RATE: Field = f("baud_rate", 8, 1, ReadWrite);
/// Delay before a status reply, in 2 µs units (X-series default 250; Pengrui default 0).
pub const RETURN_DELAY_TIME: Field = f("return_delay_time", 9, 1, ReadWrite);
pub const DRIVE_MODE: Field = f("drive_mode", 10, 1, ReadWrite);
/// 4 = extended position control (X-series code), the only mode of a Pengrui node.
pub const OPERATING_MODE: Field = f("operating_mode", 11, 1, ReadWrite);
pub const HOMING_OFFSET: Field = f("homing_offset", 20, 4, ReadWrite);
/// Upper bound for Profile Acceleration, steps/s² (address of the X-series Acceleration Limit, firmware ≤ 38).
pub const ACCELERATION_LIMIT: Field = f("acceleration_limit", 40, 4, ReadWrite);
/// Upper bound for Profile Velocity, steps/s.
pub const VELOCITY_LIMIT: Field = f("velocity_limit", 44, 4, ReadWrite);
/// Goal positions are clamped to [min, max] position limit (steps).
pub const MAX_POSITION_LIMIT: Field = f("max_position_limit", 48, 4, ReadWrite);
pub const MIN_POSITION_LIMIT: Field = f("min_position_limit", 52, 4, ReadWrite);
pub const TORQUE_ENABLE: Field = f("torque_enable", 64, 1, ReadWrite);
pub const LED: Field = f("led", 65, 1, ReadWrite);
pub const STATUS_RETURN_LEVEL: Field = f("status_return_level", 68, 1, ReadWrite);
/// Bits as on the X-series: 0 input voltage, 2 overheating, 3 encoder (stall / lost steps),
/// 4 electrical shock, 5 overload.
pub const HARDWARE_ERROR_STATUS: Field = f("hardware_error_status", 70, 1, Read);
/// Bus Watchdog (X-series): 0 off (writing 0 also clears a watchdog error), 1..=127 armed in
/// units of [`BUS_WATCHDOG_UNIT_MS`]; reads [`BUS_WATCHDOG_ERROR`] (-1) after it fired: the node
/// stopped, and refuses goal writes until the host writes 0.
pub const BUS_WATCHDOG: Field = f("bus_watchdog", 98, 1, ReadWrite);
/// Unit of [`BUS_WATCHDOG`], ms.
pub const BUS_WATCHDOG_UNIT_MS: u64 = 20;
/// [`BUS_WATCHDOG`] after it fired (-1 as a byte).
pub const BUS_WATCHDOG_ERROR: u8 = 0xFF;
/// Max (48) and Min (52) Position Limit as one 8-byte block, for writing and reading both at once.
/// Not in [`FIELDS`] (it spans two fields).
pub const POSITION_LIMITS: Field = f("position_limits", 48, 8, ReadWrite);
/// Trapezoidal profile acceleration, steps/s² (0 = the node's acceleration limit).
pub const PROFILE_ACCELERATION: Field = f("profile_acceleration", 108, 4, ReadWrite);
/// Trapezoidal profile velocity, steps/s (0 = the node's velocity limit).
pub const PROFILE_VELOCITY: Field = f("profile_velocity", 112, 4, ReadWrite);
/// Goal position, steps.
pub const GOAL_POSITION: Field = f("goal_position", 116, 4, ReadWrite);
/// Node clock in ms, wraps at 32768 (X-series Realtime Tick).
pub const REALTIME_TICK: Field = f("realtime_tick", 120, 2, Read);
/// 1 while the profile has not reached the goal.
pub const MOVING: Field = f("moving", 122, 1, Read);
pub const MOVING_STATUS: Field = f("moving_status", 123, 1, Read);
pub const PRESENT_PWM: Field = f("present_pwm", 124, 2, Read);
pub const PRESENT_LOAD: Field = f("present_load", 126, 2, Read);
/// Present velocity, steps/s.
pub const PRESENT_VELOCITY: Field = f("present_velocity", 128, 4, Read);
/// Present position, steps (encoder feedback on a real node).
pub const PRESENT_POSITION: Field = f("present_position", 132, 4, Read);
pub const PRESENT_INPUT_VOLTAGE: Field = f("present_input_voltage", 144, 2, Read);
pub const PRESENT_TEMPERATURE: Field = f("present_temperature", 146, 1, Read);
/// Vendor, emulator only: writing N advances the emulated node's clock by N µs.
pub const SIM_ADVANCE_US: Field = f("sim_advance_us", 1024, 4, Write);

/// Every field, in address order.
pub const FIELDS: &[Field] = &[
    MODEL_NUMBER,
    MODEL_INFORMATION,
    FIRMWARE_VERSION,
    ID,
    BAUD_RATE,
    RETURN_DELAY_TIME,
    DRIVE_MODE,
    OPERATING_MODE,
    HOMING_OFFSET,
    ACCELERATION_LIMIT,
    VELOCITY_LIMIT,
    MAX_POSITION_LIMIT,
    MIN_POSITION_LIMIT,
    TORQUE_ENABLE,
    LED,
    STATUS_RETURN_LEVEL,
    HARDWARE_ERROR_STATUS,
    BUS_WATCHDOG,
    PROFILE_ACCELERATION,
    PROFILE_VELOCITY,
    GOAL_POSITION,
    REALTIME_TICK,
    MOVING,
    MOVING_STATUS,
    PRESENT_PWM,
    PRESENT_LOAD,
    PRESENT_VELOCITY,
    PRESENT_POSITION,
    PRESENT_INPUT_VOLTAGE,
    PRESENT_TEMPERATURE,
    SIM_ADVANCE_US,
];

/// Size of a node's register image (covers every field).
pub const TABLE_LEN: usize = 1028;
/// First RAM address (fields below are EEPROM).
pub const RAM_START: u16 = 64;

/// The block the host sync-reads every control cycle: realtime tick .. present position, contiguous.
pub const CYCLE_READ_ADDR: u16 = REALTIME_TICK.addr;
/// Length of [`CYCLE_READ_ADDR`]'s block (16 bytes).
pub const CYCLE_READ_LEN: u16 = PRESENT_POSITION.end() - REALTIME_TICK.addr;

/// Offset of a field inside the cycle read block.
pub const fn cycle_offset(field: Field) -> usize {
    (field.addr - CYCLE_READ_ADDR) as usize
}

/// The field at `addr`, if one starts there.
pub fn field_at(addr: u16) -> Option<&'static Field> {
    FIELDS.iter().find(|f| f.addr == addr)
}

/// True if `[addr, addr+len)` covers only defined fields (partially is fine, as on the X-series,
/// where reading across gaps returns 0) and stays inside the table.
pub fn in_table(addr: u16, len: u16) -> bool {
    usize::from(addr) + usize::from(len) <= TABLE_LEN
}

/// True if a write to `[addr, addr+len)` is allowed: inside the table, and every overlapped field is writable.
pub fn writable(addr: u16, len: u16) -> bool {
    let end = u32::from(addr) + u32::from(len);
    in_table(addr, len)
        && FIELDS
            .iter()
            .filter(|f| u32::from(f.addr) < end && u32::from(f.end()) > u32::from(addr))
            .all(|f| f.access != Access::Read)
}

/// Reads a little-endian i32 at `off` of a byte slice (0 if short).
pub fn le_i32(b: &[u8], off: usize) -> i32 {
    b.get(off..off + 4)
        .map_or(0, |s| i32::from_le_bytes([s[0], s[1], s[2], s[3]]))
}

/// Reads a little-endian u16 at `off` of a byte slice (0 if short).
pub fn le_u16(b: &[u8], off: usize) -> u16 {
    b.get(off..off + 2)
        .map_or(0, |s| u16::from_le_bytes([s[0], s[1]]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn x_series_addresses() {
        assert_eq!((MODEL_NUMBER.addr, MODEL_NUMBER.size), (0, 2));
        assert_eq!((FIRMWARE_VERSION.addr, ID.addr, BAUD_RATE.addr), (6, 7, 8));
        assert_eq!((TORQUE_ENABLE.addr, HARDWARE_ERROR_STATUS.addr), (64, 70));
        assert_eq!(
            (
                PROFILE_ACCELERATION.addr,
                PROFILE_VELOCITY.addr,
                GOAL_POSITION.addr
            ),
            (108, 112, 116)
        );
        assert_eq!(
            (MOVING.addr, PRESENT_VELOCITY.addr, PRESENT_POSITION.addr),
            (122, 128, 132)
        );
        assert_eq!(CYCLE_READ_LEN, 16);
        assert_eq!(PROFILE_VELOCITY.addr, PROFILE_ACCELERATION.end());
    }

    #[test]
    fn fields_sorted_and_disjoint_and_in_table() {
        for w in FIELDS.windows(2) {
            assert!(
                w[0].end() <= w[1].addr,
                "{} overlaps {}",
                w[0].name,
                w[1].name
            );
        }
        assert!(FIELDS.iter().all(|f| in_table(f.addr, f.size)));
        assert!(!writable(PRESENT_POSITION.addr, 4));
        assert!(writable(GOAL_POSITION.addr, 4));
        assert!(writable(PROFILE_ACCELERATION.addr, 8));
    }
}
