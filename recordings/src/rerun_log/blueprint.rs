//! The viewer layouts sent with every recording (Rerun blueprints, built with the Rust SDK's
//! `rerun::blueprint` builder, so no `.rbl` file has to be kept in step with the entity layout):
//!
//! * a dataset (`generate --rerun`, `view`): the camera image with its landmarks as the main view, the 3D
//!   skin and landmarks beside it, one time-series plot of the varied commands and one of their positions
//!   reached; timeline `sample`;
//! * an imitation run (`imitate --rerun`): input and twin images side by side, the expression, the
//!   commands and the positions; timeline `frame`.
//!
//! Automatic views are off, so the viewer adds no view per series and no duplicate image view. The
//! blueprint is sent as the recording's default and active one; a user's own changes in the viewer
//! still win for that session.

use rerun::RecordingStream;
use rerun::blueprint::{
    Blueprint, BlueprintActivation, Horizontal, Spatial2DView, Spatial3DView, TimePanel,
    TimeSeriesView, Vertical,
};

use super::logger::rerun_err;
use super::names::{TIMELINE_FRAME, TIMELINE_SAMPLE, paths};
use crate::error::Result;

/// The dataset layout; `varied` names the actuators whose series are plotted (e.g. the dataset's
/// `sampler.vary`; empty: all 32).
pub fn dataset_blueprint(varied: &[&str]) -> Blueprint {
    let names: Vec<&str> = if varied.is_empty() {
        facetwin_mjcf::ACTUATORS.iter().map(|a| a.name).collect()
    } else {
        varied.to_vec()
    };
    let series = |root: &str| {
        names
            .iter()
            .map(|n| format!("+ {root}/{n}"))
            .collect::<Vec<_>>()
    };
    let camera = Spatial2DView::new("camera image and landmarks")
        .with_origin(paths::CAMERA)
        .with_contents([
            format!("+ {}", paths::IMAGE),
            format!("+ {}", paths::LANDMARKS_2D),
        ]);
    let skin = Spatial3DView::new("skin and landmarks (3D)")
        .with_origin(paths::WORLD)
        .with_contents([
            format!("+ {}", paths::SKIN),
            format!("+ {}", paths::LANDMARKS_3D),
        ]);
    let commands = TimeSeriesView::new("commands (varied actuators, 0..1)")
        .with_contents(series(paths::COMMANDS));
    let positions =
        TimeSeriesView::new("positions reached (m or rad)").with_contents(series(paths::POSITIONS));
    Blueprint::new(
        Horizontal::new([
            camera.into(),
            Vertical::new([skin.into(), commands.into(), positions.into()])
                .with_row_shares([0.4, 0.3, 0.3])
                .into(),
        ])
        .with_column_shares([0.55, 0.45]),
    )
    .with_auto_views(false)
    .with_auto_layout(false)
    .with_time_panel(TimePanel::new().with_timeline(TIMELINE_SAMPLE))
}

/// The imitation layout (see [`super::imitation`] for the entities).
pub fn imitation_blueprint() -> Blueprint {
    let input = Spatial2DView::new("input").with_origin("input");
    let twin = Spatial2DView::new("twin").with_origin("twin");
    let expression = TimeSeriesView::new("expression (EDM)").with_origin("expression");
    let commands = TimeSeriesView::new("commands (ETM, 0..1)").with_origin(paths::COMMANDS);
    let positions =
        TimeSeriesView::new("positions reached (m or rad)").with_origin(paths::POSITIONS);
    Blueprint::new(Vertical::new([
        Horizontal::new([input.into(), twin.into()]).into(),
        Horizontal::new([expression.into(), commands.into(), positions.into()]).into(),
    ]))
    .with_auto_views(false)
    .with_auto_layout(false)
    .with_time_panel(TimePanel::new().with_timeline(TIMELINE_FRAME))
}

/// Sends `blueprint` as the recording's default and active layout.
pub fn send(rec: &RecordingStream, blueprint: &Blueprint) -> Result<()> {
    blueprint
        .send(
            rec,
            BlueprintActivation {
                make_active: true,
                make_default: true,
            },
        )
        .map_err(|e| rerun_err("blueprint", e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rerun::log::LogMsg;

    fn sent(blueprint: &Blueprint) -> Vec<LogMsg> {
        let (rec, storage) = rerun::RecordingStreamBuilder::new("facetwin-test")
            .memory()
            .unwrap();
        send(&rec, blueprint).unwrap();
        rec.flush_blocking().unwrap();
        storage.take()
    }

    /// A viewer that opens the recording gets the layout as its default and active one: blueprint data
    /// first, then the activation command for that same blueprint.
    #[test]
    fn dataset_and_imitation_layouts_are_sent_as_the_active_default_blueprint() {
        for msgs in [
            sent(&dataset_blueprint(&["jaw_open", "lip_press"])),
            sent(&imitation_blueprint()),
        ] {
            let mut blueprint_ids: Vec<_> = msgs
                .iter()
                .filter_map(|m| match m {
                    LogMsg::SetStoreInfo(info) if info.info.store_id.is_blueprint() => {
                        Some(info.info.store_id.clone())
                    }
                    _ => None,
                })
                .collect();
            blueprint_ids.dedup();
            assert_eq!(blueprint_ids.len(), 1, "one blueprint store");
            let chunks = msgs
                .iter()
                .filter(|m| matches!(m, LogMsg::ArrowMsg(id, _) if id.is_blueprint()))
                .count();
            assert!(
                chunks >= 4,
                "viewport, container(s), views: {chunks} chunks"
            );
            let activation = msgs.iter().find_map(|m| match m {
                LogMsg::BlueprintActivationCommand(c) => Some(c),
                _ => None,
            });
            let c = activation.expect("an activation command");
            assert!(c.make_active && c.make_default);
            assert_eq!(c.blueprint_id, blueprint_ids[0]);
        }
    }
}
