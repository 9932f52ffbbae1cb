//! The `commands/<actuator>` and `positions/<actuator>` series, the part both layouts (a dataset's
//! and an imitation run's) share: their static names and one time's values.

use facetwin_mjcf::ACTUATORS;
use rerun::{RecordingStream, Scalars, SeriesLines};

use super::names::{path2, paths};

/// The series names of `commands/<actuator>` and `positions/<actuator>` (static).
pub(super) fn log_actuator_series(
    rec: &RecordingStream,
) -> std::result::Result<(), rerun::RecordingStreamError> {
    for a in ACTUATORS.iter() {
        rec.log_static(
            path2(paths::COMMANDS, a.name),
            &SeriesLines::new().with_names([format!("{} (command 0..1)", a.name)]),
        )?;
        rec.log_static(
            path2(paths::POSITIONS, a.name),
            &SeriesLines::new().with_names([format!("{} ({})", a.name, a.motion.unit())]),
        )?;
    }
    Ok(())
}

/// One time's `commands/<actuator>` (normalised) and `positions/<actuator>` (SI; may be empty).
pub(super) fn log_actuators(
    rec: &RecordingStream,
    command: &[f64],
    positions_si: &[f64],
) -> std::result::Result<(), rerun::RecordingStreamError> {
    for (a, &v) in ACTUATORS.iter().zip(command) {
        rec.log(path2(paths::COMMANDS, a.name), &Scalars::single(v))?;
    }
    for (a, &v) in ACTUATORS.iter().zip(positions_si) {
        rec.log(path2(paths::POSITIONS, a.name), &Scalars::single(v))?;
    }
    Ok(())
}
