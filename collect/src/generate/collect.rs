//! `facetwin generate --bus serial:PATH --camera-cmd CMD`: the same job on a real robot (or on
//! `facetwin emulate`). Commands go through the safety layer to the serial bus; each sample waits
//! until the actuators report they stopped (bounded), reads the bus state, and takes a picture by
//! running `CMD` (a shell command that writes one PNG or JPEG to stdout, e.g.
//! `ffmpeg -loglevel error -f v4l2 -i /dev/video0 -frames:v 1 -f image2pipe -vcodec png -`).
//!
//! Differences from the twin: one robot, so one worker; no landmarks (marked not visible; a
//! detector fills them later) and no depth or skin; time stamps are the bus's clock; the dataset's
//! model hash is the SHA-256 of the bus calibration in use. The same sampler, shards, manifest,
//! resume and verify apply, so a real collection and a synthetic one are read by the same code.
//!
//! Safety: the command stored is the one the robot was given (after the safety layer's range and
//! coupling clamps). A sample waits until every actuator is at rest *on its goal* (a jammed actuator is a
//! stall, not a settled sample). A sample during which the safety layer did anything (watchdog,
//! stall, a failed bus cycle) is stored with status `safety` and the events, never as `ok`. While
//! the camera runs, the bus keeps cycling (paced to the wall clock), so the devices' bus watchdog
//! only fires when this process is gone. When the emergency stop latches, the collection stops
//! with an error that lists what happened; the unfinished shard is not recorded (resume redoes it).

use std::process::{Command as Shell, Stdio};

use facetwin_mjcf::landmarks::LANDMARK_COUNT;
use facetwin_recordings::{CameraIntrinsics, DatasetSpec, Manifest, Sample, SampleStatus};
use facetwin_twin::bus::run_until_settled;
use facetwin_twin::{Command, CommandReport, FaceBus, Safe, SafetyConfig, SafetyEvent};

use super::sampler::{PURPOSE_COMMAND, PURPOSE_WAYPOINT, Strategy, draw_command, sample_rng};
use super::shard_plan;
use super::{GenConfig, RunOptions};
use crate::error::{CollectError, Result};

/// Runs the camera command once; returns the image bytes and their format.
fn capture(cmd: &str) -> Result<(Vec<u8>, &'static str)> {
    let out = Shell::new("sh")
        .arg("-c")
        .arg(cmd)
        .stdin(Stdio::null())
        .output()
        .map_err(|source| CollectError::CameraDidNotStart {
            cmd: cmd.to_string(),
            source,
        })?;
    if !out.status.success() {
        return Err(CollectError::CameraFailed {
            cmd: cmd.to_string(),
            status: out.status.to_string(),
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    let fmt = if out.stdout.starts_with(b"\x89PNG") {
        "png"
    } else if out.stdout.starts_with(&[0xFF, 0xD8]) {
        "jpeg"
    } else {
        return Err(CollectError::CameraNotAnImage {
            cmd: cmd.to_string(),
            got_bytes: out.stdout.len(),
        });
    };
    Ok((out.stdout, fmt))
}

/// Runs the camera command while the bus keeps cycling at `dt_secs` of wall time (holding the
/// face where it is), so the devices' bus watchdog sees a live host.
fn capture_holding(
    safe: &mut Safe<Box<dyn FaceBus>>,
    cmd: &str,
    dt_secs: f64,
) -> Result<(Vec<u8>, &'static str)> {
    let c = cmd.to_owned();
    let camera = std::thread::spawn(move || capture(&c));
    while !camera.is_finished() {
        safe.keep_alive();
        step_tolerating_transients(safe, dt_secs)?;
        std::thread::sleep(std::time::Duration::from_secs_f64(dt_secs));
    }
    match camera.join() {
        Ok(r) => r,
        Err(_) => Err(CollectError::CameraPanicked {
            cmd: cmd.to_string(),
        }),
    }
}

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
fn wait_arrived(
    safe: &mut Safe<Box<dyn FaceBus>>,
    dt_secs: f64,
    timeout_secs: f64,
) -> Result<bool> {
    let t0 = safe.time_secs();
    let mut failures = 0u32;
    loop {
        let left = timeout_secs - (safe.time_secs() - t0);
        if left <= 0.0 {
            return Ok(false);
        }
        match safe.run_until_arrived(dt_secs, left) {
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
fn stopped(safe: &Safe<Box<dyn FaceBus>>, e: facetwin_twin::TwinError) -> CollectError {
    let events: Vec<String> = safe.events().iter().map(SafetyEvent::to_string).collect();
    CollectError::EmergencyStop {
        events: events.join("; "),
        source: Box::new(e),
    }
}

/// Width and height from a PNG header (JPEG: the configured size).
fn png_size(bytes: &[u8]) -> Option<(u32, u32)> {
    (bytes.len() > 24 && bytes.starts_with(b"\x89PNG")).then(|| {
        (
            u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]),
            u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]),
        )
    })
}

pub fn run(
    bus: Box<dyn FaceBus>,
    camera_cmd: &str,
    mut cfg: GenConfig,
    seed: u64,
    samples: u64,
    shard_size: u64,
    opts: &RunOptions,
) -> Result<Manifest> {
    if samples == 0 || shard_size == 0 {
        return Err(CollectError::AtLeastOne {
            option: "--samples and --shard-size",
        });
    }
    let vary = cfg.sampler.vary_indices()?;
    if cfg.randomise != super::randomise::RandomiseConfig::default() || cfg.depth || cfg.skin {
        return Err(CollectError::TwinOnlyOptions);
    }
    // Fail before any motion if the camera does not work.
    capture(camera_cmd).map_err(|e| CollectError::TestPicture(Box::new(e)))?;
    super::prepare_out_dir(opts)?;
    let backend = bus.describe().backend;
    let mut safe =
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
    let shard_plan::ShardPlan {
        mut manifest,
        todo,
        todo_samples: total,
    } = shard_plan::plan(&opts.out, spec, opts.partition)?;
    let bar = indicatif::ProgressBar::new(total);
    let size = cfg.image_size_px;
    let dt = 0.01;
    for k in todo {
        safe.home()?;
        wait_arrived(&mut safe, dt, 10.0)?;
        safe.take_events(); // the shard starts from here
        let mut w = manifest.shard_writer(&opts.out, k)?;
        for i in manifest.shard_range(k) {
            let (command, status) = match cfg.sampler.strategy {
                Strategy::Trajectory => {
                    let mut a = draw_command(
                        &cfg.sampler,
                        &vary,
                        &mut sample_rng(
                            seed,
                            PURPOSE_WAYPOINT,
                            i / cfg.sampler.trajectory_waypoint_every,
                        ),
                    );
                    let report = safe.command(&Command::all(&a))?;
                    applied(&mut a, report);
                    let steps = (cfg.sampler.trajectory_dt_secs / dt).round().max(1.0) as usize;
                    for _ in 0..steps {
                        step_tolerating_transients(&mut safe, dt)?;
                    }
                    (a, SampleStatus::Ok)
                }
                _ => {
                    let mut a = draw_command(
                        &cfg.sampler,
                        &vary,
                        &mut sample_rng(seed, PURPOSE_COMMAND, i),
                    );
                    if cfg.from_rest {
                        // The robot cannot be reset: it goes back to neutral and waits there.
                        safe.home()?;
                        wait_arrived(&mut safe, dt, 10.0)?;
                    }
                    let report = safe.command(&Command::all(&a))?;
                    applied(&mut a, report);
                    let settled = wait_arrived(&mut safe, dt, 10.0)?;
                    (
                        a,
                        if settled {
                            SampleStatus::Ok
                        } else {
                            SampleStatus::NotSettled
                        },
                    )
                }
            };
            let state = safe.state().clone();
            let (image, fmt) = capture_holding(&mut safe, camera_cmd, dt)?;
            let (wpx, hpx) = png_size(&image).unwrap_or((size, size));
            // Anything the safety layer did since the last sample makes this one not `ok`.
            let safety_events: Vec<String> = safe
                .take_events()
                .iter()
                .map(SafetyEvent::to_string)
                .collect();
            let status = if safety_events.is_empty() {
                status
            } else {
                SampleStatus::Safety
            };
            let sample = Sample {
                seed,
                index: i,
                time_ns: (state.time_secs.max(0.0) * 1e9) as u64,
                status,
                settle_steps: 0,
                max_speed: state
                    .actuators
                    .iter()
                    .map(|a| a.velocity_si_per_s.abs())
                    .fold(0.0, f64::max),
                command: command.to_vec(),
                positions_si: state.actuators.iter().map(|a| a.position_si).collect(),
                positions_steps: state.actuators.iter().map(|a| a.position_steps).collect(),
                image,
                image_format: fmt.into(),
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
                model_hash: model_hash.clone(),
                safety_events,
            };
            w.write(&sample)?;
            bar.inc(1);
        }
        let info = w.finish()?;
        manifest.record_shard(&opts.out, info)?;
    }
    bar.finish_and_clear();
    safe.home()?;
    let _ = run_until_settled(&mut safe, dt, 10.0);
    println!(
        "collected {} of {} samples from {backend} into {} (camera: `{camera_cmd}`)",
        manifest.finished_samples(),
        manifest.total_samples,
        opts.out.display()
    );
    Ok(manifest)
}
