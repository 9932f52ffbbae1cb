//! `facetwin generate --bus serial:PATH --camera-cmd CMD`: the same job on a real robot (or on
//! `facetwin emulate`), through the same collection loop as the twin ([`super::run_loop`]).
//! Commands go through the safety layer to the serial bus; each sample waits until the actuators
//! report they stopped (bounded), reads the bus state, and takes a picture with a
//! [`ShellCamera`] (a shell command that writes one PNG or JPEG to stdout, e.g.
//! `ffmpeg -loglevel error -f v4l2 -i /dev/video0 -frames:v 1 -f image2pipe -vcodec png -`).
//!
//! Differences from the twin: one robot, so one worker, on the calling thread; no landmarks
//! (marked not visible; a detector fills them later) and no depth or skin; time stamps are the
//! bus's clock; the dataset's model hash is the SHA-256 of the bus calibration in use. The robot
//! cannot be reset or restored, so a sample "from rest" goes back to neutral and waits there. The
//! same sampler, shards, manifest, resume and verify apply, so a real collection and a synthetic
//! one are read by the same code.
//!
//! Safety: the command stored is the one the robot was given (after the safety layer's range and
//! coupling clamps). A sample waits until every actuator is at rest *on its goal* (a jammed actuator is a
//! stall, not a settled sample). A sample during which the safety layer did anything (watchdog,
//! stall, a failed bus cycle) is stored with status `safety` and the events, never as `ok`. While
//! the camera runs, the bus keeps cycling (paced to the wall clock), so the devices' bus watchdog
//! only fires when this process is gone. When the emergency stop latches, the collection stops
//! with an error that lists what happened; the unfinished shard is not recorded (resume redoes it).

use facetwin_mjcf::actuators::ACTUATOR_COUNT;
use facetwin_mjcf::landmarks::LANDMARK_COUNT;
use facetwin_recordings::{CameraIntrinsics, DatasetSpec, Manifest, Sample, SampleStatus};
use facetwin_twin::bus::run_until_settled;
use facetwin_twin::{
    Camera, Command, CommandReport, FaceBus, Safe, SafetyConfig, SafetyEvent, ShellCamera,
    TwinError,
};

use super::config::{GenConfig, RunOptions};
use super::randomise::RandomiseConfig;
use super::run_loop::{self, Sampling, Station, Stations, Timings, Unmade};
use super::sampler::Strategy;
use super::shard_plan;
use crate::error::{CollectError, Result};

/// The robot's control period (bus time, s).
const DT_SECS: f64 = 0.01;
/// How long a wait for the actuators to arrive may last (bus time, s).
const ARRIVE_TIMEOUT_SECS: f64 = 10.0;

/// One step; a failed cycle that did not latch the emergency stop is an event of the sample
/// (already recorded by the safety layer), not the end of the collection.
fn step_tolerating_transients(safe: &mut Safe<Box<dyn FaceBus>>, dt_secs: f64) -> Result<()> {
    match safe.step(dt_secs) {
        Err(e) if safe.emergency_stopped().is_some() => Err(stopped(safe, e)),
        _ => Ok(()),
    }
}

/// Waits (bounded) until every actuator is on its goal, or a stall; transient bus faults are
/// events of the sample. Returns whether all arrived.
fn wait_arrived(safe: &mut Safe<Box<dyn FaceBus>>) -> Result<bool> {
    let t0 = safe.time_secs();
    let mut failures = 0u32;
    loop {
        let left = ARRIVE_TIMEOUT_SECS - (safe.time_secs() - t0);
        if left <= 0.0 {
            return Ok(false);
        }
        match safe.run_until_arrived(DT_SECS, left) {
            Ok(arrived) => return Ok(arrived),
            Err(e) if safe.emergency_stopped().is_some() => return Err(stopped(safe, e)),
            Err(e) => {
                failures += 1;
                if failures > 100 {
                    return Err(CollectError::BusKeepsFailing(e));
                }
            }
        }
    }
}

/// The command the robot was actually given: the safety layer's clamps (range, coupling limits)
/// replace the drawn values, so a sample's command is the one its picture shows.
fn applied(a: &mut [f64], report: CommandReport) {
    for c in report.clamped {
        if let Some(v) = a.get_mut(c.index) {
            *v = c.applied;
        }
    }
}

/// The error that ends a collection at a latched emergency stop: what happened, in order.
fn stopped(safe: &Safe<Box<dyn FaceBus>>, e: TwinError) -> CollectError {
    let events: Vec<String> = safe.events().iter().map(SafetyEvent::to_string).collect();
    CollectError::EmergencyStop {
        events: events.join("; "),
        source: Box::new(e),
    }
}

/// The robot as a station of the collection loop: the bus behind the safety layer, and the
/// camera.
struct RobotStation<'a> {
    safe: Safe<Box<dyn FaceBus>>,
    camera: ShellCamera,
    cfg: &'a GenConfig,
    seed: u64,
    model_hash: String,
}

/// How sample `i` reached its command on the robot.
struct RobotReached {
    command: [f64; ACTUATOR_COUNT],
    status: SampleStatus,
}

impl Station for RobotStation<'_> {
    type Reached = RobotReached;

    fn start_shard(&mut self, _k: u64) -> Result<()> {
        self.safe.home()?;
        wait_arrived(&mut self.safe)?;
        self.safe.take_events(); // the shard starts from here
        Ok(())
    }

    fn reach(&mut self, _i: u64, mut command: [f64; ACTUATOR_COUNT]) -> Result<RobotReached> {
        let (safe, sampler) = (&mut self.safe, &self.cfg.sampler);
        let status = if sampler.strategy == Strategy::Trajectory {
            let report = safe.command(&Command::all(&command))?;
            applied(&mut command, report);
            let steps = (sampler.trajectory_dt_secs / DT_SECS).round().max(1.0) as usize;
            for _ in 0..steps {
                step_tolerating_transients(safe, DT_SECS)?;
            }
            SampleStatus::Ok
        } else {
            if self.cfg.from_rest {
                // The robot cannot be reset: it goes back to neutral and waits there.
                safe.home()?;
                wait_arrived(safe)?;
            }
            let report = safe.command(&Command::all(&command))?;
            applied(&mut command, report);
            if wait_arrived(safe)? {
                SampleStatus::Ok
            } else {
                SampleStatus::NotSettled
            }
        };
        Ok(RobotReached { command, status })
    }

    fn capture(&mut self, i: u64, r: RobotReached) -> Result<(Sample, Timings)> {
        let safe = &mut self.safe;
        let state = safe.state().clone();
        let picture = match self.camera.capture(safe) {
            Ok(p) => p,
            Err(e) if safe.emergency_stopped().is_some() => return Err(stopped(safe, e)),
            Err(e) => return Err(e.into()),
        };
        let size = self.cfg.image_size_px;
        let (wpx, hpx) = picture.png_size_px().unwrap_or((size, size));
        // Anything the safety layer did since the last sample makes this one not `ok`.
        let safety_events: Vec<String> = safe
            .take_events()
            .iter()
            .map(SafetyEvent::to_string)
            .collect();
        let status = if safety_events.is_empty() {
            r.status
        } else {
            SampleStatus::Safety
        };
        let sample = Sample {
            seed: self.seed,
            index: i,
            time_ns: (state.time_secs.max(0.0) * 1e9) as u64,
            status,
            settle_steps: 0,
            max_speed: state
                .actuators
                .iter()
                .map(|a| a.velocity_si_per_s.abs())
                .fold(0.0, f64::max),
            command: r.command.to_vec(),
            positions_si: state.actuators.iter().map(|a| a.position_si).collect(),
            positions_steps: state.actuators.iter().map(|a| a.position_steps).collect(),
            image: picture.bytes,
            image_format: picture.format.into(),
            camera: CameraIntrinsics {
                width_px: wpx,
                height_px: hpx,
                fx_px: 0.0,
                fy_px: 0.0,
                cx_px: f64::from(wpx) / 2.0,
                cy_px: f64::from(hpx) / 2.0,
            },
            world_from_camera_translation_m: [0.0; 3],
            world_from_camera_rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
            landmarks_px: vec![[0.0; 2]; LANDMARK_COUNT],
            landmarks_world_m: vec![[0.0; 3]; LANDMARK_COUNT],
            landmarks_visible: vec![false; LANDMARK_COUNT],
            skin_vertices_m: None,
            depth_m: None,
            randomisation: Default::default(),
            model_hash: self.model_hash.clone(),
            safety_events,
        };
        Ok((sample, Timings::default()))
    }
}

/// Runs the collection on `bus` with the camera command `camera_cmd`. Returns the manifest after
/// the run.
pub fn run(
    bus: Box<dyn FaceBus>,
    camera_cmd: &str,
    mut cfg: GenConfig,
    seed: u64,
    samples: u64,
    shard_size: u64,
    opts: &RunOptions,
) -> Result<Manifest> {
    shard_plan::check_counts(samples, shard_size)?;
    let vary = cfg.sampler.vary_indices()?;
    if cfg.randomise != RandomiseConfig::default() || cfg.depth || cfg.skin {
        return Err(CollectError::TwinOnlyOptions);
    }
    let camera = ShellCamera::new(camera_cmd, DT_SECS);
    // Fail before any motion if the camera does not work.
    camera
        .capture_once()
        .map_err(|e| CollectError::TestPicture(Box::new(e.into())))?;
    shard_plan::prepare_out_dir(opts)?;
    let backend = bus.describe().backend;
    let safe =
        Safe::new(bus, SafetyConfig::default()).map_err(|source| CollectError::SafetyLayer {
            backend: backend.clone(),
            source: Box::new(source),
        })?;
    let model_hash =
        facetwin_recordings::fsutil::sha256_hex(safe.calibration().to_json()?.as_bytes());
    cfg.model = model_hash.clone();
    let spec = DatasetSpec {
        config: serde_json::to_value(&cfg)?,
        seed,
        model_hashes: vec![model_hash.clone()],
        total_samples: samples,
        shard_size,
    };
    let plan = shard_plan::plan(&opts.out, spec, opts.partition)?;
    let mut station = RobotStation {
        safe,
        camera,
        cfg: &cfg,
        seed,
        model_hash,
    };
    let sampling = Sampling {
        sampler: &cfg.sampler,
        vary: &vary,
        seed,
        keep_skin: false,
    };
    let stations: Stations<'_, RobotStation, Unmade<RobotStation>> = Stations::Here(&mut station);
    let done = run_loop::run(plan, &opts.out, &sampling, stations, None)?;
    let safe = &mut station.safe;
    safe.home()?;
    let _ = run_until_settled(safe, DT_SECS, ARRIVE_TIMEOUT_SECS);
    println!(
        "collected {} of {} samples from {backend} into {} (camera: `{camera_cmd}`)",
        done.manifest.finished_samples(),
        done.manifest.total_samples,
        opts.out.display()
    );
    Ok(done.manifest)
}
