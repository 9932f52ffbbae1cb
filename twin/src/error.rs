//! The crate's one error type. Every variant carries the context needed to act on it: which
//! actuator (name and node id), what was expected and what came, which port or file.

use crate::dxl::FrameError;
use crate::dxl::instructions::ResultFault;

/// Result alias of this crate.
pub type Result<T, E = TwinError> = std::result::Result<T, E>;

/// Everything that can go wrong in facetwin-twin.
#[derive(Debug, thiserror::Error)]
pub enum TwinError {
    /// A command value is NaN or infinite; nothing of that command was applied.
    #[error("actuator {name} (id {id}): command value {value} is not finite; command rejected")]
    NotFinite {
        name: &'static str,
        id: u8,
        value: f64,
    },
    /// A command names an actuator that does not exist.
    #[error("unknown actuator {name:?}")]
    UnknownActuator { name: String },
    /// An actuator index outside 0..32.
    #[error("actuator index {index} out of range 0..{count}", count = facetwin_mjcf::actuators::ACTUATOR_COUNT)]
    BadIndex { index: usize },
    /// A slice of the wrong length where one value per actuator was expected.
    #[error("{what}: expected {expected} values, got {got}")]
    WrongCount {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// A time step that is not finite and positive.
    #[error("time step {dt_secs} s is not finite and positive")]
    BadTimeStep { dt_secs: f64 },
    /// The emergency stop is latched; call `reset_emergency_stop` first.
    #[error("emergency stop latched ({reason}); reset it explicitly before commanding")]
    EmergencyStop { reason: String },

    /// A frame from the port failed to decode (bad CRC, bad length, ...).
    #[error("on {port}, waiting for {expected}: {source}")]
    Frame {
        port: String,
        expected: String,
        source: FrameError,
    },
    /// Nothing (or not enough) came within the bounded timeout.
    #[error(
        "on {port}: timeout after {waited_ms} ms waiting for {expected} from id {id} ({name}); \
         {received} bytes received, {skipped} skipped as garbage"
    )]
    Timeout {
        port: String,
        id: u8,
        name: &'static str,
        expected: String,
        waited_ms: u64,
        received: usize,
        skipped: u64,
    },
    /// A node did not answer its turn of a sync read; the next node in the chain did.
    #[error(
        "on {port}: id {id} ({name}) did not answer {expected}; id {answered} answered in its place"
    )]
    NoReply {
        port: String,
        id: u8,
        name: &'static str,
        expected: String,
        answered: u8,
    },
    /// A frame started but stopped short before the timeout.
    #[error(
        "on {port}: short frame from id {id} ({name}) waiting for {expected}: need {needed} bytes, got {got}"
    )]
    ShortFrame {
        port: String,
        id: u8,
        name: &'static str,
        expected: String,
        needed: usize,
        got: usize,
    },
    /// A well-formed packet that is not the answer expected (wrong id, wrong size, an instruction).
    #[error("on {port}: unexpected reply, expected {expected}, got {got}")]
    UnexpectedReply {
        port: String,
        expected: String,
        got: String,
    },
    /// The node answered with a result fault in its status error byte.
    #[error("actuator {name} (id {id}) answered {expected} with status error {fault}")]
    Status {
        id: u8,
        name: &'static str,
        expected: String,
        fault: ResultFault,
    },
    /// The node reports a hardware error (alert bit; Hardware Error Status bits given).
    #[error("actuator {name} (id {id}) reports hardware error status {bits:#04x} ({desc}); reboot it to clear",
        desc = describe_hardware_error(*bits))]
    Hardware {
        id: u8,
        name: &'static str,
        bits: u8,
    },
    /// A node answered a ping with a model this bus does not drive.
    #[error("actuator {name} (id {id}): model number {got:#06x}, expected {expected:#06x}")]
    WrongModel {
        id: u8,
        name: &'static str,
        expected: u16,
        got: u16,
    },
    /// The port went away (device unplugged, emulator killed, pipe closed).
    #[error("port {port} is gone ({reason}): is the device connected, and is the path right?")]
    PortGone { port: String, reason: String },
    /// Other I/O failure on a port or file.
    #[error("I/O on {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    /// The operation is not available on this backend or port.
    #[error("{what} is not supported by {by}")]
    Unsupported { what: &'static str, by: String },

    /// A calibration file is malformed or does not match the robot.
    #[error("calibration {path}: {reason}")]
    CalibrationFile { path: String, reason: String },
    /// Calibration could not find a usable range for an actuator.
    #[error("calibration of {name} (id {id}): {reason}")]
    Calibration {
        name: &'static str,
        id: u8,
        reason: String,
    },
    /// An actuator did not reach its goal within the time its profile allows.
    #[error(
        "actuator {name} (id {id}) did not reach goal {goal_steps} steps within {within_secs:.3} s (at {at_steps})"
    )]
    NotSettled {
        name: &'static str,
        id: u8,
        goal_steps: i32,
        at_steps: i32,
        within_secs: f64,
    },
    /// A coupling rule names no actuator or has an unusable budget.
    #[error("coupling rule {rule}: {reason}")]
    BadCoupling { rule: String, reason: String },
    /// A node's Bus Watchdog fired (the host was silent for longer than it allows): the node
    /// stopped and refuses goals until the host re-initialises the bus (`reconnect`).
    #[error(
        "actuator {name} (id {id}): its bus watchdog fired (no instruction for more than \
         {timeout_ms} ms); it stopped and refuses goals until the bus is re-initialised"
    )]
    BusWatchdog {
        id: u8,
        name: &'static str,
        timeout_ms: u64,
    },
    /// The position limits read back from a node are not the ones written from the calibration.
    #[error(
        "actuator {name} (id {id}): position limits read back as {got_min}..{got_max} steps, \
         wrote {expected_min}..{expected_max}"
    )]
    PositionLimits {
        id: u8,
        name: &'static str,
        expected_min: i32,
        expected_max: i32,
        got_min: i32,
        got_max: i32,
    },
    /// A camera's shell command could not be started.
    #[error("camera command `{cmd}` did not start")]
    CameraDidNotStart {
        cmd: String,
        #[source]
        source: std::io::Error,
    },
    /// A camera's shell command exited with an error.
    #[error("camera command `{cmd}` failed ({status}): {stderr}")]
    CameraFailed {
        cmd: String,
        status: String,
        stderr: String,
    },
    /// A camera's shell command wrote something that is not a picture.
    #[error("camera command `{cmd}` wrote {got_bytes} bytes that are neither PNG nor JPEG")]
    CameraNotAnImage { cmd: String, got_bytes: usize },
    /// The thread running a camera's shell command panicked.
    #[error("camera command `{cmd}` panicked")]
    CameraPanicked { cmd: String },
    /// The twin's simulation failed (diverged, bad command, render error).
    #[cfg(feature = "sim")]
    #[error("twin simulation: {0}")]
    Sim(#[from] facetwin_sim::SimError),
}

/// Human-readable list of the hardware error bits (X-series meanings).
pub fn describe_hardware_error(bits: u8) -> String {
    const NAMES: [(u8, &str); 5] = [
        (0x01, "input voltage"),
        (0x04, "overheating"),
        (0x08, "encoder/stall"),
        (0x10, "electrical shock"),
        (0x20, "overload"),
    ];
    let v: Vec<&str> = NAMES
        .iter()
        .filter(|(b, _)| bits & b != 0)
        .map(|(_, n)| *n)
        .collect();
    if v.is_empty() {
        "unknown".into()
    } else {
        v.join(", ")
    }
}

/// Name of the actuator at node id `id` (1..=32), or `"?"`.
pub fn name_of_id(id: u8) -> &'static str {
    usize::from(id)
        .checked_sub(1)
        .and_then(|i| facetwin_mjcf::actuators::ACTUATORS.get(i))
        .map_or("?", |a| a.name)
}
