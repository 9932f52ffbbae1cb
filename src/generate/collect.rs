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

use std::process::{Command as Shell, Stdio};

use anyhow::{Context, Result, bail};
use facetwin_mjcf::landmarks::LANDMARK_COUNT;
use facetwin_recordings::{CameraIntrinsics, DatasetSpec, Manifest, Sample, SampleStatus};
use facetwin_twin::bus::run_until_settled;
use facetwin_twin::{Command, FaceBus, Safe, SafetyConfig};

use super::sampler::{PURPOSE_COMMAND, PURPOSE_WAYPOINT, Strategy, draw_command, sample_rng};
use super::{GenConfig, RunOptions};

/// Runs the camera command once; returns the image bytes and their format.
fn capture(cmd: &str) -> Result<(Vec<u8>, &'static str)> {
    let out = Shell::new("sh")
        .arg("-c")
        .arg(cmd)
        .stdin(Stdio::null())
        .output()
        .with_context(|| format!("camera command `{cmd}` did not start"))?;
    if !out.status.success() {
        bail!(
            "camera command `{cmd}` failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let fmt = if out.stdout.starts_with(b"\x89PNG") {
        "png"
    } else if out.stdout.starts_with(&[0xFF, 0xD8]) {
        "jpeg"
    } else {
        bail!(
            "camera command `{cmd}` wrote {} bytes that are neither PNG nor JPEG",
            out.stdout.len()
        );
    };
    Ok((out.stdout, fmt))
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
        bail!("--samples and --shard-size must be at least 1");
    }
    let vary = cfg.sampler.vary_indices()?;
    if cfg.randomise != super::randomise::RandomiseConfig::default() || cfg.depth || cfg.skin {
        bail!(
            "--randomise, --depth and --skin are for the twin; a real collection records what the camera sees"
        );
    }
    // Fail before any motion if the camera does not work.
    capture(camera_cmd).context("test picture before the collection")?;
    super::prepare_out_dir(opts)?;
    let backend = bus.describe().backend;
    let mut safe = Safe::new(bus, SafetyConfig::default())
        .with_context(|| format!("safety layer on {backend}"))?;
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
    let mut manifest = if facetwin_recordings::manifest::manifest_path(&opts.out).exists() {
        Manifest::resume(&opts.out, &spec)?
    } else {
        Manifest::create(&opts.out, spec)?
    };
    let (part, parts) = opts.partition;
    let todo: Vec<u64> = manifest
        .missing_shards()
        .into_iter()
        .filter(|k| k % parts == part)
        .collect();
    let total: u64 = todo
        .iter()
        .map(|&k| manifest.shard_range(k).end - manifest.shard_range(k).start)
        .sum();
    let bar = indicatif::ProgressBar::new(total);
    let size = cfg.image_size_px;
    let dt = 0.01;
    for k in todo {
        safe.home()?;
        run_until_settled(&mut safe, dt, 10.0)?;
        let mut w = manifest.shard_writer(&opts.out, k)?;
        for i in manifest.shard_range(k) {
            let (command, status) = match cfg.sampler.strategy {
                Strategy::Trajectory => {
                    let a = draw_command(
                        &cfg.sampler,
                        &vary,
                        &mut sample_rng(
                            seed,
                            PURPOSE_WAYPOINT,
                            i / cfg.sampler.trajectory_waypoint_every,
                        ),
                    );
                    safe.command(&Command::all(&a))?;
                    let steps = (cfg.sampler.trajectory_dt_secs / dt).round().max(1.0) as usize;
                    for _ in 0..steps {
                        safe.step(dt)?;
                    }
                    (a, SampleStatus::Ok)
                }
                _ => {
                    let a = draw_command(
                        &cfg.sampler,
                        &vary,
                        &mut sample_rng(seed, PURPOSE_COMMAND, i),
                    );
                    if cfg.from_rest {
                        // The robot cannot be reset: it goes back to neutral and waits there.
                        safe.home()?;
                        run_until_settled(&mut safe, dt, 10.0)?;
                    }
                    safe.command(&Command::all(&a))?;
                    let settled = run_until_settled(&mut safe, dt, 10.0)?;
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
            let (image, fmt) = capture(camera_cmd)?;
            let (wpx, hpx) = png_size(&image).unwrap_or((size, size));
            let state = safe.state().clone();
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
