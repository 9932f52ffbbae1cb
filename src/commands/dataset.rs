//! `facetwin dataset verify|merge|export` and `facetwin view`: thin wrappers over
//! `facetwin-recordings` that print what a user needs and fail with a non-zero exit when
//! something is wrong.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use facetwin_recordings::rerun_log::{RerunLogger, RerunSink};
use facetwin_recordings::{Dataset, ExportOptions, ImageExport, LeRobotOptions, StatusFilter};

use clap::Subcommand;

use crate::context::RunContext;

fn filter(s: Option<&str>) -> Result<StatusFilter> {
    match s {
        None => Ok(StatusFilter::All),
        Some(s) => StatusFilter::parse(s).with_context(|| format!("status filter `{s}`: expected all, or a comma-separated list of ok, diverged, not_settled, safety")),
    }
}

pub fn run(cmd: DatasetCmd) -> Result<()> {
    match cmd {
        DatasetCmd::Verify { dir } => {
            let report = facetwin_recordings::verify::verify(&dir)?;
            print!("{report}");
            if !report.is_ok() {
                bail!("{}: the dataset has problems (listed above)", dir.display());
            }
            if !report.is_complete() {
                println!(
                    "valid but incomplete: {} shard(s) not generated yet (`facetwin generate --resume` completes it)",
                    report.missing_shards.len()
                );
            }
        }
        DatasetCmd::Landmarks { dir, from, detect } => {
            let from = match from {
                Some(f) if !detect => f,
                _ => {
                    let detector = facetwin_learn::detect::open_for_dataset(&dir)?;
                    let d = facetwin_learn::detect::detect_dataset(&detector, &dir, None)?;
                    println!(
                        "dlib's detector found a face in {} of {} frames ({} without: {:?})",
                        d.found,
                        d.found + d.without_face.len() as u64,
                        d.without_face.len(),
                        d.without_face
                    );
                    d.pts_dir
                }
            };
            let r = facetwin_collect::pts_landmarks::attach(&dir, &from)?;
            println!(
                "attached landmarks to {} of {} samples in {} ({} without a .pts file, {} .pts files matched no sample)",
                r.attached,
                r.attached + r.without_pts,
                dir.display(),
                r.without_pts,
                r.unused_pts
            );
        }
        DatasetCmd::Merge { out, inputs } => {
            let r = facetwin_recordings::merge(&inputs, &out)?;
            println!(
                "merged {} input(s) into {}: {} shards, {} samples",
                inputs.len(),
                out.display(),
                r.shards,
                r.samples
            );
            for d in &r.duplicates {
                println!("duplicate (identical, taken once): {d:?}");
            }
            if !r.missing.is_empty() {
                println!("missing sample indices: {:?}", r.missing);
            }
            print!("{}", r.verify);
            if !r.verify.is_ok() {
                bail!("the merged dataset does not verify");
            }
        }
        DatasetCmd::Export {
            dir,
            out,
            format: ExportFormat::Lerobot,
            status,
            ..
        } => {
            let ds = Dataset::open(&dir)?;
            let bar = indicatif::ProgressBar::new(ds.len());
            let t0 = std::time::Instant::now();
            let r = facetwin_recordings::export_lerobot(
                &dir,
                &out,
                &LeRobotOptions {
                    filter: filter(Some(&status))?,
                    ..LeRobotOptions::default()
                },
                |done| bar.set_position(done),
            )?;
            bar.finish_and_clear();
            println!(
                "wrote {} (LeRobot {}: {} episodes, {} frames, {} data file(s), fps {}, {:.1} MiB, {:.1} s)",
                r.dir.display(),
                facetwin_recordings::lerobot::CODEBASE_VERSION,
                r.episodes,
                r.frames,
                r.data_files,
                r.fps,
                r.bytes as f64 / 1048576.0,
                t0.elapsed().as_secs_f64()
            );
            println!(
                "python: from lerobot.datasets.lerobot_dataset import LeRobotDataset; ds = LeRobotDataset(\"facetwin/{}\", root={:?})",
                r.dir
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                r.dir.display().to_string()
            );
        }
        DatasetCmd::Export {
            dir,
            out,
            images,
            status,
            ..
        } => {
            let images = match images.as_str() {
                "none" => ImageExport::None,
                "png-folder" => ImageExport::PngFolder,
                "blob" => ImageExport::Blob,
                other => bail!("--images {other}: expected none, png-folder or blob"),
            };
            let r = facetwin_recordings::export_safetensors(
                &dir,
                &out,
                &ExportOptions {
                    filter: filter(Some(&status))?,
                    images,
                },
            )?;
            println!(
                "wrote {} ({} samples, {:.1} MiB){}",
                r.path.display(),
                r.samples,
                r.bytes as f64 / 1048576.0,
                r.images_dir
                    .map(|d| format!(", images in {}", d.display()))
                    .unwrap_or_default()
            );
            println!(
                "python: from safetensors.numpy import load_file; t = load_file({:?})",
                r.path.display().to_string()
            );
        }
    }
    Ok(())
}

/// Logs every sample of a dataset to Rerun.
pub fn view(dir: &Path, sink: &RerunSink, status: Option<&str>, ctx: &RunContext) -> Result<()> {
    let ds = Dataset::open(dir)?;
    let m = ds.manifest();
    let logger = RerunLogger::new(
        "facetwin",
        &format!("{}-seed{}", m.dataset_id, m.seed),
        sink,
    )?;
    let mut faces_logged = false;
    let bar = indicatif::ProgressBar::new(ds.len());
    let mut n = 0u64;
    for s in ds.samples(filter(status)?) {
        let s = s?;
        if !faces_logged {
            // The layout's plots: the actuators this dataset varied. The skin topology is the
            // model's; without recorded skin vertices there is no mesh to show.
            let vary: Vec<&str> = m.config["sampler"]["vary"]
                .as_array()
                .map(|v| v.iter().filter_map(|x| x.as_str()).collect())
                .unwrap_or_default();
            let faces = if s.skin_vertices_m.is_some() {
                skin_faces(dir, ctx)?
            } else {
                Vec::new()
            };
            logger.log_static(&faces, &vary)?;
            faces_logged = true;
        }
        logger.log_sample(&s)?;
        bar.inc(1);
        n += 1;
    }
    bar.finish_and_clear();
    logger.flush()?;
    match sink {
        RerunSink::File(p) => println!(
            "wrote {} ({n} samples); open it with `rerun {}`",
            p.display(),
            p.display()
        ),
        _ => println!("streamed {n} samples"),
    }
    Ok(())
}

/// Skin triangles of the embedded face (the datasets' topology).
fn skin_faces(dir: &Path, ctx: &RunContext) -> Result<Vec<[u32; 3]>> {
    let xml = facetwin_sim::materialise(&facetwin_mjcf::Description::embedded(), &ctx.cache_dir)
        .with_context(|| format!("model for the skin mesh of {}", dir.display()))?;
    let sim = facetwin_sim::FaceSim::load(&xml)?;
    Ok(sim
        .skin_faces()
        .iter()
        .map(|f| f.map(|i| i as u32))
        .collect())
}

/// `facetwin dataset …`: its subcommands and their arguments.
#[derive(Subcommand)]
pub enum DatasetCmd {
    /// Read every shard back; check counts, checksums and indices against the manifest.
    Verify { dir: PathBuf },
    /// Join the folders of several `--shard K/N` runs into one dataset.
    Merge {
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Input dataset folders.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
    },
    /// Attach a detector's landmarks (iBUG 68-point .pts files, one per frame, named by sample index) to a dataset without them.
    Landmarks {
        dir: PathBuf,
        /// Folder of `.pts` files; a file's stem ends in the sample index (e.g. `000012.pts`).
        #[arg(
            long = "from",
            required_unless_present = "detect",
            conflicts_with = "detect"
        )]
        from: Option<PathBuf>,
        /// Run dlib's 68-point detector on the frames (`.pts` files into `DIR.pts/`) and attach its landmarks.
        #[arg(long)]
        detect: bool,
    },
    /// Export commands, landmarks, status (and images) for Python: a safetensors file, or a LeRobot v3.0 dataset folder.
    Export {
        dir: PathBuf,
        /// The safetensors file, or the LeRobot dataset folder (`--format lerobot`).
        #[arg(long)]
        out: PathBuf,
        /// safetensors: one file of tensors; lerobot: a LeRobot v3.0 dataset (parquet, images inside, one episode per shard).
        #[arg(long, value_enum, default_value = "safetensors")]
        format: ExportFormat,
        /// Images (safetensors only): none, png-folder (beside the file), blob (inside the file).
        #[arg(long, default_value = "png-folder")]
        images: String,
        /// Only samples with these statuses (comma-separated).
        #[arg(long, default_value = "ok")]
        status: String,
    },
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    Safetensors,
    Lerobot,
}
