//! # facetwin-twin: one control interface for the face twin and the real robot
//!
//! **For:** driving the 32 stepper actuators of the Pengrui face through one trait, [`FaceBus`],
//! whatever is behind it: the MuJoCo twin (`TwinBus`, feature `sim`, over the `sim` crate), the real robot
//! over a DYNAMIXEL Protocol 2.0 serial bus ([`SerialBus`]), or a [`MockBus`] for tests. Around that
//! trait: the [`Safe`] wrapper (NaN rejection, range clamping, coupling limits, speed/acceleration
//! limits, stall detection, watchdog, fault escalation, emergency stop), [`calibration`] (versioned
//! file, validation, normalisation) and [`calibrate`] (the sweep), the trapezoidal stepper
//! [`profile`] every backend follows, and the device side of the protocol ([`emulator`]) so the
//! real-bus code path runs end to end against a virtual robot on a pseudo-terminal. What the twin
//! can do beyond the trait (settle at once, save, restore) is [`SimulatedFace`] (feature `sim`),
//! and a picture of either face is a [`Camera`]'s ([`ShellCamera`]: a shell command, the bus kept
//! alive while it runs; `TwinCamera`: the twin's render), so one loop drives both faces.
//!
//! **Not for:** physics, rendering or skin simulation (that is `sim`), the robot description
//! (`mjcf`), learning (`models`) or the command line (the root crate). Nothing here reads the wall
//! clock except bounded I/O timeouts, the emulator's optional real-time clock and the shell camera's
//! hold period (the bus cycles on wall time while the camera command runs).
//!
//! ## Layering
//!
//! ```text
//! callers (generate, imitate, calibrate, CLI)
//!    │ normalised commands, BusState
//! safety::Safe<B: FaceBus>          NaN, clamp, coupling, limits, stall, watchdog, e-stop
//!    │ FaceBus
//! MockBus │ TwinBus (sim) │ serial_bus::SerialBus<P: Port>     normalised <-> steps, one cycle per step,
//!                               │                               goals clamped to the calibration, bus watchdog armed
//!                               │ dxl::instructions   ping/read/write/sync read/sync write/reboot
//!                               │ dxl::framing        header, length, stuffing, CRC, decoder
//!                               │ port::Port          mem pipe │ pty │ serial device
//!                               ╎ (the wire)
//!                          emulator::Emulator<P, A: VirtualActuators>   32 nodes, kinematic stepper model
//! ```
//!
//! Units: everything public above the bus is normalised or SI (`position_si`, `dt_secs`); motor
//! steps appear only in bus code and on the wire ([`dxl::control_table`]).

pub mod bus;
pub mod calibrate;
pub mod calibration;
pub mod camera;
pub mod coupling;
pub mod dxl;
pub mod emulator;
pub mod error;
pub mod mock_bus;
pub mod port;
pub mod profile;
pub mod safety;
pub mod serial_bus;
#[cfg(feature = "sim")]
pub mod simulated;
pub mod steps;
#[cfg(feature = "sim")]
pub mod twin_bus;

pub use bus::{
    ActuatorFault, ActuatorState, BusDescription, BusState, Clamped, Command, CommandReport,
    FaceBus, StopMode,
};
pub use calibrate::{CalibrationConfig, calibrate};
pub use calibration::Calibration;
pub use camera::{Camera, EncodedPicture, ShellCamera};
#[cfg(feature = "sim")]
pub use camera::{Rendered, TwinCamera};
pub use coupling::CouplingLimits;
pub use emulator::{EmulatorClock, KinematicActuators, VirtualActuators, spawn_emulator};
pub use error::{Result, TwinError};
pub use mock_bus::MockBus;
pub use port::{MemPort, Port, mem_pipe};
pub use profile::{ProfileLimits, StepperBank, StepperProfile};
pub use safety::{Safe, SafetyConfig, SafetyEvent, StallConfig};
pub use serial_bus::{SerialBus, SerialBusConfig, SerialClock};
#[cfg(feature = "sim")]
pub use simulated::SimulatedFace;
#[cfg(feature = "sim")]
pub use twin_bus::{TwinActuators, TwinBus, TwinState};
