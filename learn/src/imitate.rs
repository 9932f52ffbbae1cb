//! `facetwin imitate`: image → EDM → `e` → ETM → `a` → any `FaceBus` (through the safety layer).
//! The ETM's command is refined through its frozen ETM-INV when the ETM folder's `refine.json`
//! (the checked-in default models have one) or `--refine-steps N` asks ([`crate::transfer`]).
//!
//! The EDM's expression (20 AUs, the human face's own, zero = neutral) and its jaw angle form the
//! ETM's input, as the fit's representation does on the twin (AUs relative to the robot's
//! neutral face, plus the jaw): zero means neutral in both.
//!
//! Two ways to run the face:
//! * default: each frame's command is held until the face settles (one picture per pose);
//! * `--frame-secs S`: the frames are a video at `1/S` frames per second; each frame's command
//!   is sent and the face runs for `S` seconds of its own clock, settled or not, as the robot
//!   would be driven from a camera. On a serial bus each frame also waits for its time on the
//!   wall clock, so the face moves at the video's pace however fast the files are read.
//!
//! With the twin (`--bus twin`, the default) each frame's face is rendered; the input and the
//! face are written side by side as `<frame>_imitated.png` by a writer thread, off the frame
//! loop. On a serial bus the command is sent and the reached state printed.
//!
//! One frame loop drives either face: a `Driven` face (`driven`) is the safety layer over the
//! twin or over a serial bus, and what only the twin can do (settle at once, its render) comes
//! through the twin crate's `SimulatedFace` and `TwinCamera`, the same pair the dataset
//! generation drives. On a serial bus the bus keeps cycling, the face held, while a frame is read
//! and while it waits for its time, so a slow frame never trips the devices' bus watchdog.
//!
//! A photograph is first framed as the EDM's training faces were (`--crop detect`, the default;
//! [`crate::face_crop`]): dlib's detector finds the face, and the picture is warped so that its
//! landmarks sit where they sit on the head model's mean face. The picture written beside the
//! twin's face is that crop, what the EDM saw. `--crop none` reads the picture as it is.
//!
//! Latency is measured per stage and frame and written to `latency.json`. The figure to hold
//! against a camera's frame period is **image → command** (read + decode, EDM, ETM and its
//! refinement, the bus write); the face's own motion and the rendering come after it.
//! `--rerun FILE.rrd` records each frame (input, expression, commands, positions, the twin's face; layout in
//! `facetwin_recordings::rerun_log::imitation`), without the latencies, so the recording
//! depends only on the frames and the models.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, mpsc};
use std::time::{Duration, Instant};

use crate::error::{Context, Result, bail};
use facetwin_mjcf::FACIAL_COUNT;
use facetwin_models::artefacts::EtmFolder;
use facetwin_recordings::rerun_log::{ImitationFrame, RerunLogger, RerunSink};
use facetwin_sim::RgbImage;
use facetwin_twin::{Command, FaceBus, Safe, SafetyConfig, TwinBus};
use serde::Serialize;

mod driven;
use driven::{Driven, held, hold_until};

/// The ETM must have been trained on `e` as this EDM reads it (`train etm-inv --target edm --edm
/// THIS_EDM`, then `train etm`): an ETM trained on landmark-fit targets, or on another EDM's
/// reading, maps a different representation and makes nearly one face for every input.
fn check_same_edm(etm_dir: &Path, edm_dir: &Path) -> Result<()> {
    let inv = EtmFolder::read(etm_dir)?.inv()?;
    let retrain = format!(
        "retrain with `facetwin train etm-inv DATASET --target edm --edm {}` and `facetwin train etm`",
        edm_dir.display()
    );
    let Some(trained_edm) = inv.targets_edm() else {
        bail!(
            "{}: this ETM was trained on `{}` targets, not on e as the EDM {} reads it; {retrain}",
            etm_dir.display(),
            inv.config.target.name(),
            edm_dir.display()
        );
    };
    let hash = crate::edm::weights_identity;
    if hash(trained_edm)? != hash(edm_dir)? {
        bail!(
            "{}: this ETM was trained on e read by the EDM {}, not by {}; {retrain}",
            etm_dir.display(),
            trained_edm.display(),
            edm_dir.display()
        );
    }
    Ok(())
}

pub enum Target {
    Twin(Box<TwinBus>),
    Bus(Box<dyn FaceBus>),
}

pub struct Options {
    /// `None`: settle on each frame's command; `Some(s)`: run the face `s` seconds per frame.
    pub frame_secs: Option<f64>,
    pub rerun: Option<RerunSink>,
    /// Refinement steps and expression gain (`None`: as the ETM folder's `refine.json` says).
    pub mapping: crate::transfer::MappingOverride,
    /// Frame each picture as the EDM's training faces were ([`crate::face_crop`]), with the
    /// training faces of this twin (its MJCF), or (`None`) read each picture as it is.
    pub crop_for_twin: Option<PathBuf>,
    /// Read the input and the twin's face with the outside expression judge
    /// ([`facetwin_judging::faces`]), printed per frame and written to `judged.json`.
    pub judge: bool,
}

/// The outside judge's reading of one frame: the picture the EDM read, and the twin's face.
#[derive(Serialize)]
struct JudgedFrame {
    frame: String,
    labels: [&'static str; 7],
    /// `None` where the detector found no face.
    input: Option<[f32; 7]>,
    twin: Option<[f32; 7]>,
}

fn top_name(p: &Option<[f32; 7]>) -> String {
    match p {
        Some(p) => {
            let t = facetwin_judging::faces::top_class(p);
            format!("{} {:.2}", facetwin_instruments::EXPRESSIONS[t], p[t])
        }
        None => "no face found".into(),
    }
}

/// The stages of one frame, ms.
#[derive(Clone, Copy, Debug, Default, Serialize)]
struct Stages {
    decode_ms: f64,
    edm_ms: f64,
    etm_ms: f64,
    command_ms: f64,
    /// The face's motion: the settle, or the frame period on the bus's clock (on a serial bus
    /// in video mode this includes the wait for the frame's time).
    face_ms: f64,
    /// Rendering the twin's face (0 on a serial bus).
    render_ms: f64,
    /// Logging to Rerun and handing the picture to the writer thread.
    record_ms: f64,
}

const STAGE_NAMES: [&str; 8] = [
    "decode",
    "EDM",
    "ETM",
    "command",
    "image → command",
    "face",
    "render",
    "record",
];

impl Stages {
    /// The stages in [`STAGE_NAMES`] order, with image → command (the first four summed).
    fn values(&self) -> [f64; 8] {
        let image_to_command = self.decode_ms + self.edm_ms + self.etm_ms + self.command_ms;
        [
            self.decode_ms,
            self.edm_ms,
            self.etm_ms,
            self.command_ms,
            image_to_command,
            self.face_ms,
            self.render_ms,
            self.record_ms,
        ]
    }
}

fn ms(a: Instant, b: Instant) -> f64 {
    (b - a).as_secs_f64() * 1e3
}

/// `q`-quantile (nearest rank) of the sorted `v`.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// A picture for the writer thread: file, input, face.
type Job = (PathBuf, RgbImage, RgbImage);

/// Writes the side-by-side pictures off the frame loop; the first error is returned by `join`.
fn spawn_writer() -> (mpsc::Sender<Job>, std::thread::JoinHandle<Result<()>>) {
    let (tx, rx) = mpsc::channel::<Job>();
    let handle = std::thread::spawn(move || -> Result<()> {
        for (path, input, face) in rx {
            let sheet = crate::plot::landmark_sheet(
                &[
                    (input, Vec::new(), Vec::new()),
                    (face, Vec::new(), Vec::new()),
                ],
                2,
            )?;
            std::fs::write(&path, facetwin_sim::encode_png(&sheet)?)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        Ok(())
    });
    (tx, handle)
}

/// The detector and judge, for this thread.
fn locked(
    judge: &Mutex<facetwin_judging::faces::FaceJudge>,
) -> Result<MutexGuard<'_, facetwin_judging::faces::FaceJudge>> {
    judge
        .lock()
        .map_err(|_| crate::error::invalid!("the face detector's lock was poisoned by a panic"))
}

/// One frame as read: the file's bytes, the picture the EDM saw, its reading, the command, and
/// when each stage ended (start, decode + crop, EDM, ETM).
struct Perceived {
    bytes: Vec<u8>,
    img: RgbImage,
    e: Vec<f64>,
    cmd: [f64; facetwin_mjcf::ACTUATOR_COUNT],
    at: [Instant; 4],
}

pub fn run(
    images: &[PathBuf],
    edm_dir: &Path,
    etm_dir: &Path,
    target: Target,
    out: &Path,
    opts: &Options,
) -> Result<()> {
    if images.is_empty() {
        bail!("no input images (--image FILE or --dir DIR with PNG or JPEG files)");
    }
    if let Some(s) = opts.frame_secs
        && !(s.is_finite() && s > 0.0 && s <= 10.0)
    {
        bail!(
            "--frame-secs {s}: expected a frame period in (0, 10] s, e.g. 0.0333 for 30 frames per second"
        );
    }
    let edm = crate::edm::EdmReader::load(edm_dir)?;
    check_same_edm(etm_dir, edm_dir)?;
    let transfer = crate::transfer::Transfer::load(etm_dir, opts.mapping)?;
    let (etm_cfg, m_robot) = (&transfer.cfg, transfer.m_robot());
    if etm_cfg.e_dims != edm.saved.edm.expr_dims + 1 || etm_cfg.m_dims != m_robot.len() {
        bail!(
            "the ETM expects e of {} values (+{} morphology); the EDM gives {} AUs + jaw",
            etm_cfg.e_dims,
            etm_cfg.m_dims,
            edm.saved.edm.expr_dims
        );
    }
    // Every input must at least be a picture before anything is written.
    for path in images {
        let mut head = [0u8; 8];
        let n = std::fs::File::open(path)
            .and_then(|mut f| std::io::Read::read(&mut f, &mut head))
            .with_context(|| format!("cannot read {}", path.display()))?;
        let picture = head[..n].starts_with(b"\x89PNG") || head[..n].starts_with(&[0xff, 0xd8]);
        if !picture {
            bail!(
                "{}: not a PNG or JPEG picture ({n} bytes read)",
                path.display()
            );
        }
    }
    // One detector and judge for the crop and the judge's readings (dlib's detector may move to
    // the thread that reads a frame, but not be shared: a lock).
    let face_judge = if opts.crop_for_twin.is_some() || opts.judge {
        Some(Mutex::new(
            facetwin_judging::faces::FaceJudge::open_default()?,
        ))
    } else {
        None
    };
    let crop = match (&opts.crop_for_twin, &face_judge) {
        (Some(xml), Some(det)) => {
            let framing = crate::face_crop::Framing::of_training_faces(
                xml,
                u32::try_from(edm.saved.edm.image_size).unwrap_or(u32::MAX),
                &*locked(det)?,
            )?;
            Some((framing, det))
        }
        _ => None,
    };
    // A picture without a face fails before anything is written; the first frame's crop is kept.
    let mut first_crop = match (&crop, images.first()) {
        (Some((framing, det)), Some(path)) => {
            let bytes =
                std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
            let img = crate::image::decode(&bytes).with_context(|| {
                format!("{}: only PNG and JPEG frames are read", path.display())
            })?;
            Some(framing.crop(&img, &*locked(det)?, &path.display().to_string())?)
        }
        _ => None,
    };
    let judge = face_judge.as_ref().filter(|_| opts.judge);
    let mut judged = Vec::new();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let logger = match &opts.rerun {
        Some(sink) => {
            let l = RerunLogger::new("facetwin", "imitate", sink)?;
            let aus = facetwin_models::embedded::ACTION_UNITS;
            let mut names: Vec<String> = (0..edm.saved.edm.expr_dims)
                .map(|i| {
                    aus.get(i)
                        .map_or_else(|| format!("au{i}"), |(au, _)| au.to_string())
                })
                .collect();
            names.push("jaw_rad".into());
            l.log_imitation_static(&names)?;
            Some(l)
        }
        None => None,
    };
    let mut face: Box<dyn Driven> = match target {
        Target::Twin(t) => Box::new(Safe::new(*t, SafetyConfig::default())?),
        Target::Bus(b) => Box::new(Safe::new(b, SafetyConfig::default())?),
    };
    let (writer, writer_thread) = spawn_writer();
    let mut frames: Vec<Stages> = Vec::with_capacity(images.len());
    let run_start = Instant::now();
    for (k, path) in images.iter().enumerate() {
        let first = first_crop.take();
        // Reading the frame (the detector's crop, the EDM, the ETM) takes longer than a bus
        // cycle may stay silent: a real robot's bus keeps cycling meanwhile ([`held`]).
        let perceived = held(face.as_mut(), || -> Result<Perceived> {
            let t0 = Instant::now();
            let bytes =
                std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
            let img = crate::image::decode(&bytes).with_context(|| {
                format!("{}: only PNG and JPEG frames are read", path.display())
            })?;
            let img = match (&crop, first) {
                (Some(_), Some(cropped)) => cropped,
                (Some((framing, det)), None) => {
                    framing.crop(&img, &*locked(det)?, &path.display().to_string())?
                }
                (None, _) => img,
            };
            let t1 = Instant::now();
            let e = edm
                .read(std::slice::from_ref(&img))?
                .into_iter()
                .next()
                .context("no EDM prediction")?;
            let t2 = Instant::now();
            let a = transfer.commands(std::slice::from_ref(&e));
            let Some(a) = a.first() else {
                bail!("no ETM prediction")
            };
            let mut cmd = facetwin_mjcf::actuators::neutral_command();
            for (slot, v) in cmd.iter_mut().zip(a.iter()).take(FACIAL_COUNT) {
                *slot = f64::from(*v);
            }
            let t3 = Instant::now();
            Ok(Perceived {
                bytes,
                img,
                e,
                cmd,
                at: [t0, t1, t2, t3],
            })
        })??;
        let Perceived {
            bytes,
            img,
            e,
            cmd,
            at: [t0, t1, t2, t3],
        } = perceived;
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| format!("frame{k}"));
        face.command(&Command::all(&cmd))?;
        let t4 = Instant::now();
        let settled = match opts.frame_secs {
            None => face.settle()?,
            Some(s) => {
                // A real robot runs on the wall clock: hold each frame until its time comes, so
                // the face moves at the video's pace however fast the frames are read.
                if face.on_wall_clock() {
                    hold_until(
                        face.as_mut(),
                        run_start + Duration::from_secs_f64(s * (k + 1) as f64),
                    )?;
                }
                face.step(s)?;
                !face.state().any_moving()
            }
        };
        let t5 = Instant::now();
        let shot = face.picture(img.width, img.height)?;
        let t6 = Instant::now();
        if let Some(l) = &logger {
            let state = face.state();
            let positions_si: Vec<f64> = state.actuators.iter().map(|a| a.position_si).collect();
            l.log_imitation_frame(&ImitationFrame {
                frame: k as u64,
                time_secs: state.time_secs,
                input_png: &bytes,
                twin_rgb: shot
                    .as_ref()
                    .map(|f| (f.data.as_slice(), f.width, f.height)),
                expression: &e,
                command: &cmd,
                positions_si: &positions_si,
            })?;
        }
        match shot {
            Some(shot) => {
                let o = out.join(format!("{stem}_imitated.png"));
                println!("{}: {} (settled: {settled})", path.display(), o.display());
                if let Some(j) = judge {
                    let j = locked(j)?;
                    let f = JudgedFrame {
                        frame: stem.clone(),
                        labels: facetwin_instruments::EXPRESSIONS,
                        input: j.read(img.width, img.height, &img.data)?,
                        twin: j.read(shot.width, shot.height, &shot.data)?,
                    };
                    println!(
                        "  the expression judge reads the input as {}, the twin as {}",
                        top_name(&f.input),
                        top_name(&f.twin)
                    );
                    judged.push(f);
                }
                if writer.send((o, img, shot)).is_err() {
                    break; // the writer stopped on an error: `join` below reports it
                }
            }
            None => println!(
                "{}: sent to {} (settled: {settled})",
                path.display(),
                face.describe().backend
            ),
        }
        let t7 = Instant::now();
        frames.push(Stages {
            decode_ms: ms(t0, t1),
            edm_ms: ms(t1, t2),
            etm_ms: ms(t2, t3),
            command_ms: ms(t3, t4),
            face_ms: ms(t4, t5),
            render_ms: ms(t5, t6),
            record_ms: ms(t6, t7),
        });
    }
    drop(writer);
    writer_thread
        .join()
        .map_err(|_| crate::error::invalid!("the picture writer panicked"))??;
    if let Some(l) = &logger {
        l.flush()?;
    }
    if judge.is_some() {
        let path = out.join("judged.json");
        std::fs::write(&path, serde_json::to_string_pretty(&judged)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    report_latency(&frames, out)?;
    Ok(())
}

/// Prints the latency table (frames after the first; the first builds the render context and
/// warms the caches, so it is shown on its own) and writes `latency.json` with every frame.
fn report_latency(frames: &[Stages], out: &Path) -> Result<()> {
    let warm = if frames.len() > 1 {
        &frames[1..]
    } else {
        frames
    };
    println!(
        "latency per frame, ms ({} frame(s){}):",
        warm.len(),
        if frames.len() > 1 {
            " after the first"
        } else {
            ""
        }
    );
    println!(
        "  {:<16} {:>8} {:>8} {:>8} {:>8}",
        "stage", "mean", "p50", "p90", "first"
    );
    let mut summary = serde_json::Map::new();
    for (s, name) in STAGE_NAMES.iter().enumerate() {
        let mut v: Vec<f64> = warm.iter().map(|f| f.values()[s]).collect();
        let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
        v.sort_by(f64::total_cmp);
        let (p50, p90) = (quantile(&v, 0.5), quantile(&v, 0.9));
        let first = frames.first().map_or(f64::NAN, |f| f.values()[s]);
        println!("  {name:<16} {mean:>8.2} {p50:>8.2} {p90:>8.2} {first:>8.2}");
        summary.insert(
            name.to_string(),
            serde_json::json!({ "mean_ms": mean, "p50_ms": p50, "p90_ms": p90, "first_ms": first }),
        );
    }
    let path = out.join("latency.json");
    let doc = serde_json::json!({ "note": "wall-clock ms on this machine; the summary leaves out the first frame", "summary": summary, "frames": frames });
    std::fs::write(&path, serde_json::to_string_pretty(&doc)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}

/// The PNG and JPEG files of a folder, sorted (a frame sequence).
pub fn frames_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|e| {
                ["png", "jpg", "jpeg"]
                    .iter()
                    .any(|x| e.eq_ignore_ascii_case(x))
            })
        })
        .collect();
    v.sort();
    Ok(v)
}
