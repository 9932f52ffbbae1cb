//! The face the frame loop drives ([`Driven`]): the safety layer over the twin or over a serial
//! bus, and how the host holds it while it does something else.
//!
//! A real robot's bus must not fall silent while the host reads a frame (dlib's detector and the
//! EDM take hundreds of ms on a loaded CPU) or waits for a video frame's time: the devices' bus
//! watchdog would stop them, and the safety layer's would send the face to neutral. So on a face
//! on the wall clock, [`held`] runs the work on a thread of its own while this thread keeps the
//! bus cycling every [`HOLD_DT_SECS`], the face held where it is, as `ShellCamera` does while
//! the robot's camera takes a picture. The twin runs on its own clock and waits for nothing.

use std::time::{Duration, Instant};

use crate::error::Result;
use facetwin_sim::{RgbImage, SettleOptions};
use facetwin_twin::bus::run_until_settled;
use facetwin_twin::{Camera, FaceBus, Safe, SimulatedFace, TwinBus, TwinCamera};

/// The face the frame loop drives, behind the safety layer: how it holds a command until it
/// settles, whether it shows itself, and whose clock it runs on.
pub(super) trait Driven: FaceBus {
    /// Holds the face on its command until it settles; whether it did.
    fn settle(&mut self) -> Result<bool>;
    /// A `width × height` picture of the face (the twin's render), or `None` (a serial bus: no
    /// camera here).
    fn picture(&mut self, width: u32, height: u32) -> Result<Option<RgbImage>>;
    /// The face runs on the wall clock (a real robot), so each frame waits for its time.
    fn on_wall_clock(&self) -> bool;
    /// The host is alive and holds the face where it is ([`Safe::keep_alive`]).
    fn keep_alive(&mut self);
    /// Whether the safety layer has latched its emergency stop.
    fn emergency_stopped(&self) -> bool;
}

/// The twin settles at once, below the safety layer (which sees the result at its next step).
impl Driven for Safe<TwinBus> {
    fn keep_alive(&mut self) {
        Safe::keep_alive(self);
    }
    fn emergency_stopped(&self) -> bool {
        Safe::emergency_stopped(self).is_some()
    }
    fn settle(&mut self) -> Result<bool> {
        Ok(self
            .inner_mut()
            .settle(&SettleOptions::default(), None)?
            .settled)
    }
    fn picture(&mut self, width: u32, height: u32) -> Result<Option<RgbImage>> {
        let shot = TwinCamera::rgb(width, height).capture(self.inner_mut())?;
        Ok(Some(shot.rgb))
    }
    fn on_wall_clock(&self) -> bool {
        false
    }
}

/// A serial bus is stepped until no actuator moves (bounded).
impl Driven for Safe<Box<dyn FaceBus>> {
    fn keep_alive(&mut self) {
        Safe::keep_alive(self);
    }
    fn emergency_stopped(&self) -> bool {
        Safe::emergency_stopped(self).is_some()
    }
    fn settle(&mut self) -> Result<bool> {
        Ok(run_until_settled(self, 0.01, 10.0)?)
    }
    fn picture(&mut self, _width: u32, _height: u32) -> Result<Option<RgbImage>> {
        Ok(None)
    }
    fn on_wall_clock(&self) -> bool {
        true
    }
}

/// The bus's control period while the host holds the face (wall time): well inside the devices'
/// bus watchdog and the safety layer's.
pub(super) const HOLD_DT_SECS: f64 = 0.02;

/// One hold cycle: the face stays where it is and the bus sees a live host. A failed cycle that
/// does not latch the emergency stop is the safety layer's event (it counts and escalates);
/// one that latches it ends the run.
fn hold_cycle(face: &mut dyn Driven) -> Result<()> {
    face.keep_alive();
    if let Err(e) = face.step(HOLD_DT_SECS)
        && face.emergency_stopped()
    {
        return Err(e.into());
    }
    std::thread::sleep(Duration::from_secs_f64(HOLD_DT_SECS));
    Ok(())
}

/// Runs `work`; on a face on the wall clock (a real robot's bus) the bus keeps cycling beside it.
pub(super) fn held<T: Send>(face: &mut dyn Driven, work: impl FnOnce() -> T + Send) -> Result<T> {
    if !face.on_wall_clock() {
        return Ok(work());
    }
    std::thread::scope(|s| {
        let worker = s.spawn(work);
        while !worker.is_finished() {
            hold_cycle(face)?;
        }
        worker
            .join()
            .map_err(|_| crate::error::invalid!("the frame's reading panicked"))
    })
}

/// Holds the face, cycling its bus, until `deadline` on the wall clock.
pub(super) fn hold_until(face: &mut dyn Driven, deadline: Instant) -> Result<()> {
    while Instant::now() + Duration::from_secs_f64(HOLD_DT_SECS) < deadline {
        hold_cycle(face)?;
    }
    if let Some(rest) = deadline.checked_duration_since(Instant::now()) {
        std::thread::sleep(rest);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use facetwin_twin::{MockBus, SafetyConfig};

    fn bus_face() -> Safe<Box<dyn FaceBus>> {
        let bus: Box<dyn FaceBus> = Box::new(MockBus::new());
        Safe::new(bus, SafetyConfig::default()).unwrap()
    }

    #[test]
    fn a_slow_frame_on_a_real_bus_keeps_the_bus_cycling() {
        let mut face = bus_face();
        let t0 = face.time_secs();
        let got = held(&mut face, || {
            std::thread::sleep(Duration::from_millis(300));
            7
        })
        .unwrap();
        assert_eq!(got, 7);
        let cycles = (face.time_secs() - t0) / HOLD_DT_SECS;
        // 15 at 20 ms; a loaded host sleeps longer, but never leaves 300 ms without a cycle.
        assert!(
            cycles >= 3.0,
            "the bus cycled {cycles:.0} times while the frame was read"
        );
        assert!(face.events().is_empty(), "{:?}", face.events());
    }

    #[test]
    fn waiting_for_a_frames_time_keeps_the_bus_cycling() {
        let mut face = bus_face();
        let t0 = face.time_secs();
        let start = Instant::now();
        hold_until(&mut face, start + Duration::from_millis(200)).unwrap();
        assert!(start.elapsed() >= Duration::from_millis(200));
        assert!((face.time_secs() - t0) / HOLD_DT_SECS >= 2.0);
    }

    #[test]
    fn a_panicking_reading_is_an_error_not_a_crash() {
        let mut face = bus_face();
        let r = held(&mut face, || -> u8 { panic!("boom") });
        assert!(r.is_err());
    }
}
