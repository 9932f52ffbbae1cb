//! Imitation runs (`facetwin imitate --rerun FILE.rrd`): one frame per input image.
//!
//! | entity path | what | when |
//! |---|---|---|
//! | `readme` | `TextDocument`: this layout, in short | static |
//! | `input/image` | `EncodedImage`: the input frame as read (PNG bytes) | every frame |
//! | `twin/image` | `Image` (RGB8): the twin's face after the command | frames rendered on the twin |
//! | `expression/<name>` | `Scalars`: the EDM's reading fed to the ETM (AUs relative to neutral, jaw in rad) | every frame |
//! | `commands/<actuator>` | `Scalars`: the ETM's normalised command (0..1), as sent | every frame |
//! | `positions/<actuator>` | `Scalars`: position reached, SI (m or rad) | every frame |
//!
//! Timelines: `frame` (a sequence, the frame's index in the run) and `sim_time` (a duration,
//! the bus's own clock: simulation time on the twin). Nothing depends on the wall clock, so
//! the same frames through the same models give the same recording; latencies, which do, go
//! to the run's `latency.json` instead.

use facetwin_mjcf::ACTUATORS;
use rerun::{EncodedImage, Image, Scalars, SeriesLines, TextDocument, TimeCell};

use super::actuator_series::{log_actuator_series, log_actuators};
use super::blueprint;
use super::logger::{RerunLogger, bad, rerun_err};
pub use super::names::TIMELINE_FRAME;
use super::names::{TIMELINE_SIM_TIME, path2, paths};
use crate::error::Result;

pub const INPUT_IMAGE: &str = "input/image";
pub const TWIN_IMAGE: &str = "twin/image";
pub const EXPRESSION: &str = "expression";

/// One frame of an imitation run.
pub struct ImitationFrame<'a> {
    pub frame: u64,
    /// The bus's clock when the face was read (s).
    pub time_secs: f64,
    /// The input frame, PNG bytes.
    pub input_png: &'a [u8],
    /// The twin's rendered face: RGB8 bytes, width, height.
    pub twin_rgb: Option<(&'a [u8], u32, u32)>,
    /// The expression reading, one value per name given to [`RerunLogger::log_imitation_static`].
    pub expression: &'a [f64],
    /// Normalised commands, one per actuator.
    pub command: &'a [f64],
    /// Positions reached, SI, one per actuator (or empty).
    pub positions_si: &'a [f64],
}

impl RerunLogger {
    /// Logs the static part of an imitation run: the readme and the series names of the
    /// expression (`expression_names`, in the order of [`ImitationFrame::expression`]),
    /// commands and positions.
    pub fn log_imitation_static(&self, expression_names: &[String]) -> Result<()> {
        let rec = self.stream();
        let err = |e| rerun_err("log_imitation_static", e);
        rec.log_static(paths::README, &TextDocument::from_markdown(README))
            .map_err(err)?;
        for name in expression_names {
            rec.log_static(
                path2(EXPRESSION, name),
                &SeriesLines::new().with_names([name.clone()]),
            )
            .map_err(err)?;
        }
        log_actuator_series(rec).map_err(err)?;
        blueprint::send(rec, &blueprint::imitation_blueprint())?;
        let _ = self.expression_names.set(expression_names.to_vec());
        Ok(())
    }

    /// Logs one imitation frame at `frame`, `sim_time` (module docs).
    ///
    /// Errors: [`RecordingsError::BadSample`] (the frame index in `index`) when the expression
    /// does not match the static names, the commands or positions are not one per actuator, or
    /// the twin image is not `width × height × 3` bytes; [`RecordingsError::Rerun`] when the SDK
    /// refuses the data.
    pub fn log_imitation_frame(&self, f: &ImitationFrame) -> Result<()> {
        let names = self
            .expression_names
            .get()
            .map(Vec::as_slice)
            .unwrap_or_default();
        if f.expression.len() != names.len() {
            return Err(bad(
                f.frame,
                "expression",
                format!("{} values (log_imitation_static names)", names.len()),
                f.expression.len(),
            ));
        }
        if f.command.len() != ACTUATORS.len() {
            return Err(bad(
                f.frame,
                "command",
                ACTUATORS.len().to_string(),
                f.command.len(),
            ));
        }
        if !f.positions_si.is_empty() && f.positions_si.len() != ACTUATORS.len() {
            return Err(bad(
                f.frame,
                "positions_si",
                format!("{} or 0", ACTUATORS.len()),
                f.positions_si.len(),
            ));
        }
        if let Some((rgb, w, h)) = f.twin_rgb
            && rgb.len() != w as usize * h as usize * 3
        {
            return Err(bad(
                f.frame,
                "twin_rgb",
                format!("{w} × {h} × 3 bytes"),
                rgb.len(),
            ));
        }
        let rec = self.stream();
        let err = |e| rerun_err(&format!("frame {}", f.frame), e);
        let sequence =
            i64::try_from(f.frame).map_err(|_| bad(f.frame, "frame", "< 2^63", f.frame))?;
        rec.set_time(TIMELINE_FRAME, TimeCell::from_sequence(sequence));
        rec.set_time(
            TIMELINE_SIM_TIME,
            TimeCell::from_duration_nanos((f.time_secs * 1e9).round() as i64),
        );
        rec.log(
            INPUT_IMAGE,
            &EncodedImage::new(f.input_png.to_vec()).with_media_type(rerun::MediaType::png()),
        )
        .map_err(err)?;
        if let Some((rgb, w, h)) = f.twin_rgb {
            rec.log(TWIN_IMAGE, &Image::from_rgb24(rgb.to_vec(), [w, h]))
                .map_err(err)?;
        }
        for (name, &v) in names.iter().zip(f.expression) {
            rec.log(path2(EXPRESSION, name), &Scalars::single(v))
                .map_err(err)?;
        }
        log_actuators(rec, f.command, f.positions_si).map_err(err)?;
        Ok(())
    }
}

const README: &str = "# facetwin imitation run

Each frame: the input image (`input/image`), the EDM's expression reading fed to the ETM
(`expression/*`), the ETM's commands (`commands/*`, normalised 0..1), the positions the face
reached (`positions/*`, SI) and, on the twin, the face it made (`twin/image`).

Timelines: `frame` (input frame index) and `sim_time` (the bus clock). Latencies are in the
run's `latency.json`, not here: they depend on the machine.
";
