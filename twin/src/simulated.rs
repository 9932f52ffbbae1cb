//! [`SimulatedFace`]: what the twin can do beyond [`FaceBus`] (feature `sim`).
//!
//! A real robot can only be commanded and waited for; a simulated face can also be put back to
//! its rest pose at time 0, settled on its goals at once (the travel time skipped, optionally
//! from a predicted equilibrium), saved and restored, and looked at through its simulation. A
//! caller that needs these takes a `SimulatedFace`; one that does not takes any [`FaceBus`], so
//! the same collection or imitation code drives the twin and the robot, and the twin-only steps
//! are visible in its signature rather than in a `TwinBus`/`dyn FaceBus` pair.
//!
//! The operations act on the simulation directly, below any safety layer: a `Safe<TwinBus>`
//! reaches them through [`crate::Safe::inner_mut`], and sees their effect at its next step.

use facetwin_sim::{EquilibriumPredictor, FaceSim, SettleOptions, SettleReport};

use crate::bus::FaceBus;
use crate::error::Result;
use crate::twin_bus::{TwinBus, TwinState};

/// A face behind [`FaceBus`] that is a simulation (the twin).
pub trait SimulatedFace: FaceBus {
    /// A saved state, to come back to with [`SimulatedFace::restore_state`].
    type State: Clone;

    /// Back to the neutral rest pose at time 0 (calibration and limits kept).
    fn reset(&mut self) -> Result<()>;
    /// Puts every actuator on its goal at once and steps the simulation until the skin is at
    /// rest (or out of budget); with a `predictor`, the settle starts from the equilibrium it
    /// predicts for the goals.
    fn settle(
        &mut self,
        opts: &SettleOptions,
        predictor: Option<&EquilibriumPredictor>,
    ) -> Result<SettleReport>;
    /// The whole state: simulation and actuators.
    fn save_state(&self) -> Self::State;
    /// Puts back a state saved by [`SimulatedFace::save_state`] of this face.
    fn restore_state(&mut self, state: &Self::State) -> Result<()>;
    /// The simulation (skin, landmarks, camera).
    fn sim(&self) -> &FaceSim;
    /// The simulation, mutable (rendering, appearance).
    fn sim_mut(&mut self) -> &mut FaceSim;
}

impl SimulatedFace for TwinBus {
    type State = TwinState;

    fn reset(&mut self) -> Result<()> {
        TwinBus::reset(self)
    }
    fn settle(
        &mut self,
        opts: &SettleOptions,
        predictor: Option<&EquilibriumPredictor>,
    ) -> Result<SettleReport> {
        match predictor {
            Some(p) => self.settle_at_goals_warm(opts, p),
            None => self.settle_at_goals(opts),
        }
    }
    fn save_state(&self) -> TwinState {
        TwinBus::save_state(self)
    }
    fn restore_state(&mut self, state: &TwinState) -> Result<()> {
        TwinBus::restore_state(self, state)
    }
    fn sim(&self) -> &FaceSim {
        TwinBus::sim(self)
    }
    fn sim_mut(&mut self) -> &mut FaceSim {
        TwinBus::sim_mut(self)
    }
}
