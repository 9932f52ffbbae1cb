//! The names of the Rerun layouts: the timelines and the entity paths (the module docs of
//! `rerun_log` and of `rerun_log::imitation` say what each holds), and the one way a
//! `<root>/<name>` path is built. Imports nothing of `rerun_log`: the other files read their names
//! here.

use rerun::{EntityPath, EntityPathPart};

/// The sequence timeline holding [`Sample::index`](crate::Sample::index).
pub const TIMELINE_SAMPLE: &str = "sample";
/// The duration timeline holding [`Sample::time_ns`](crate::Sample::time_ns) (simulation time).
pub const TIMELINE_SIM_TIME: &str = "sim_time";
/// The sequence timeline of an imitation run.
pub const TIMELINE_FRAME: &str = "frame";

/// Entity paths of the fixed entities (the `rerun_log` module docs give the whole layout).
pub mod paths {
    pub const README: &str = "readme";
    pub const ACTUATORS: &str = "actuators";
    pub const WORLD: &str = "world";
    pub const CAMERA: &str = "world/camera";
    pub const IMAGE: &str = "world/camera/image";
    pub const LANDMARKS_2D: &str = "world/camera/image/landmarks";
    pub const DEPTH: &str = "world/camera/depth";
    pub const LANDMARKS_3D: &str = "world/landmarks";
    pub const SKIN: &str = "world/skin";
    pub const COMMANDS: &str = "commands";
    pub const POSITIONS: &str = "positions";
    pub const SETTLE_STEPS: &str = "settle/steps";
    pub const SETTLE_MAX_SPEED: &str = "settle/max_speed_si_per_s";
    pub const STATUS: &str = "status";
    pub const STATUS_CODE: &str = "status/code";
    pub const RANDOMISATION: &str = "randomisation";
}

/// The entity `<first>/<second>`, `second` one path part whatever it holds (e.g. a `/`).
pub(super) fn path2(first: &str, second: &str) -> EntityPath {
    EntityPath::new(vec![
        EntityPathPart::from(first),
        EntityPathPart::from(second),
    ])
}
