//! `facetwin generate`: the main job. Sample commands, drive the twin (or a robot over its bus,
//! with a camera command), settle, observe, write a dataset of MCAP shards (+ Rerun). The work
//! is `facetwin_collect::generate`.

use std::path::PathBuf;

use anyhow::{Result, bail};
use facetwin_collect::generate;
use facetwin_mjcf::Description;
use facetwin_sim::SettleOptions;

use crate::args::{BusArg, ModelArg, RerunArg, StrategyArg};
use crate::bus;
use crate::context::RunContext;

#[derive(clap::Args)]
pub struct GenerateCmd {
    #[command(flatten)]
    pub model: ModelArg,
    /// Number of samples.
    #[arg(long, default_value_t = 300)]
    pub samples: u64,
    /// Output dataset folder.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads, one simulation each (default: the number of cores). Does not change the output.
    #[arg(long)]
    pub workers: Option<usize>,
    /// Complete an interrupted dataset in --out (same config required).
    #[arg(long)]
    pub resume: bool,
    /// Delete the dataset in --out and start over.
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
    /// How commands are drawn.
    #[arg(long, value_enum, default_value_t = StrategyArg::from(generate::sampler::SamplerConfig::default().strategy))]
    pub strategy: StrategyArg,
    /// Actuators that vary (comma-separated names; default: the 23 facial ones, eyes and neck at neutral).
    #[arg(long, value_delimiter = ',')]
    pub vary: Vec<String>,
    /// Sparse strategy: most actuators active at once.
    #[arg(long, default_value_t = generate::sampler::SamplerConfig::default().sparse_max_active)]
    pub sparse_max_active: usize,
    /// Mixture strategy: noise (standard deviation) on the preset mixture.
    #[arg(long, default_value_t = generate::sampler::SamplerConfig::default().mixture_noise)]
    pub mixture_noise: f64,
    /// Trajectory strategy: a new waypoint every this many samples.
    #[arg(long, default_value_t = generate::sampler::SamplerConfig::default().trajectory_waypoint_every)]
    pub waypoint_every: u64,
    /// Trajectory strategy: observation period (s of simulated time).
    #[arg(long, default_value_t = generate::sampler::SamplerConfig::default().trajectory_dt_secs)]
    pub trajectory_dt_secs: f64,
    /// Image size (square, pixels).
    #[arg(long, default_value_t = 224)]
    pub size: u32,
    /// Multisample anti-aliasing samples (0 = off: about 2x faster rendering on a CPU; the model's default is 4).
    #[arg(long, default_value_t = 0)]
    pub antialias: u32,
    /// Also record depth images.
    #[arg(long)]
    pub depth: bool,
    /// Also record the skin's vertices.
    #[arg(long)]
    pub skin: bool,
    /// Domain randomisation (comma-separated): all, lighting, camera, albedo, background, noise, blur, jpeg, stiffness, anchors.
    #[arg(long, value_delimiter = ',')]
    pub randomise: Vec<String>,
    /// Samples per shard (the unit of work, resume and merge).
    #[arg(long, default_value_t = 100)]
    pub shard_size: u64,
    /// Do only part K of N of the shards (`K/N`), or `N` with K from SLURM_ARRAY_TASK_ID / JOB_COMPLETION_INDEX.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Settle budget per sample (simulation steps).
    #[arg(long, default_value_t = 200)]
    pub settle_max_steps: usize,
    /// Settle each sample from the pose of the one before (as a robot collecting without pause
    /// does) instead of from the settled neutral face. The face reached is the same within the
    /// settle criterion (the skin has one equilibrium per command), but the bytes then depend on
    /// the order of the samples; the default is as fast. The trajectory strategy is always
    /// sequential.
    #[arg(long)]
    pub sequential: bool,
    /// Settle each sample from the neutral face itself, not from the predicted equilibrium of its
    /// command (the same face within the settle criterion, about twice the steps).
    #[arg(long)]
    pub no_warm_start: bool,
    /// The face: the twin (default), or `serial:PATH` / `mock` with --camera-cmd for a real collection.
    #[command(flatten)]
    pub bus: BusArg,
    /// Real collection: shell command that writes one PNG/JPEG of the face to stdout per call.
    #[arg(long)]
    pub camera_cmd: Option<String>,
    #[command(flatten)]
    pub rerun: RerunArg,
}

impl GenerateCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        let g = self;
        let spec = bus::BusSpec::parse(&g.bus.bus)?;
        if spec != bus::BusSpec::Twin && g.camera_cmd.is_none() {
            bail!(
                "--bus {}: a real collection needs a camera source: --camera-cmd CMD (a shell command that writes one PNG or JPEG to stdout)",
                g.bus.bus
            );
        }
        let src = match (&g.model.model, &g.model.description) {
            (Some(m), _) => generate::ModelSource::Xml(m.clone()),
            (None, Some(d)) => {
                generate::ModelSource::Description(Box::new(Description::from_file(d)?))
            }
            (None, None) => generate::ModelSource::Description(Box::new(Description::embedded())),
        };
        let cfg = generate::GenConfig {
            sampler: generate::sampler::SamplerConfig {
                strategy: g.strategy.into(),
                vary: if g.vary.is_empty() {
                    generate::sampler::SamplerConfig::default_vary()
                } else {
                    g.vary.clone()
                },
                sparse_max_active: g.sparse_max_active,
                mixture_noise: g.mixture_noise,
                trajectory_waypoint_every: g.waypoint_every,
                trajectory_dt_secs: g.trajectory_dt_secs,
            },
            image_size_px: g.size,
            antialias_samples: g.antialias,
            depth: g.depth,
            skin: g.skin,
            settle_max_steps: g.settle_max_steps,
            from_rest: !g.sequential,
            warm_start: !g.no_warm_start,
            settle_disp_tol_m: SettleOptions::default().disp_tol_m,
            randomise: generate::randomise::RandomiseConfig::parse(&g.randomise)?,
            model: String::new(),
        };
        let workers = g
            .workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        if workers == 0 {
            bail!("--workers must be at least 1");
        }
        let opts = generate::RunOptions {
            out: g.out.clone(),
            workers,
            resume: g.resume,
            force: g.force,
            partition: generate::parse_partition(g.shard.as_deref())?,
            rerun: g.rerun.sink(),
            cache_dir: ctx.cache_dir.clone(),
        };
        if let (Some(cmd), true) = (&g.camera_cmd, spec != bus::BusSpec::Twin) {
            let face = bus::open_bus(
                &spec,
                g.bus.bus_clock,
                g.bus.baud,
                g.bus.bus_timeout_ms,
                || bail!("not the twin"),
            )?;
            generate::collect::run(face, cmd, cfg, g.seed, g.samples, g.shard_size, &opts)?;
            return Ok(());
        }
        generate::run(cfg, g.seed, g.samples, g.shard_size, &src, &opts)?;
        g.rerun.print_where();
        Ok(())
    }
}
