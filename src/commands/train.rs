//! `facetwin train etm-inv|etm|edm`: the learned modules (the work is `facetwin_learn::etm` and
//! `facetwin_learn::edm`).

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use facetwin_learn::{edm, etm};

use crate::args::{EtmArg, ModelArg};
use crate::context::RunContext;

#[derive(Subcommand)]
pub enum TrainCmd {
    /// ETM-INV (a → e) on a twin dataset; targets from the landmark fit. Writes model + targets.json.
    EtmInv {
        #[command(flatten)]
        model: ModelArg,
        dataset: PathBuf,
        /// Where e comes from: `fit` (the landmark fit on the twin's exact landmarks) or `edm` (the EDM on each image).
        #[arg(long, default_value = "fit")]
        target: String,
        /// The EDM for `--target edm`.
        #[arg(long)]
        edm: Option<PathBuf>,
        /// Start from this ETM-INV (fine-tuning a twin-pretrained model).
        #[arg(long)]
        init: Option<PathBuf>,
        #[arg(long, default_value = "etm_inv")]
        out: PathBuf,
        #[command(flatten)]
        etm: EtmArg,
    },
    /// ETM ([e, m_robot] → a) through the frozen ETM-INV (L_com + λ·L_rec, λ = 1).
    Etm {
        /// The ETM-INV folder (its targets.json gives the pairs and the test split).
        #[arg(long)]
        inv: PathBuf,
        #[arg(long, default_value = "etm")]
        out: PathBuf,
        /// Human faces (`faces generate`, never the ones an evaluation tests on) whose EDM
        /// readings join the training as unpaired L_rec rows, so the ETM learns what to do with
        /// a human's reading, not only with the robot's own (ETM-INV with `--target edm` only).
        #[arg(long)]
        human_faces: Option<PathBuf>,
        #[command(flatten)]
        etm: EtmArg,
    },
    /// The EDM (image → e, p, m), self-supervised by the landmark loss through the head model.
    Edm(TrainEdmArgs),
}

/// `train edm`'s arguments.
#[derive(clap::Args)]
pub struct TrainEdmArgs {
    /// Faces folder(s) (`faces generate`, `faces import`, `faces from-dataset`); several are
    /// trained on together (e.g. synthetic humans and the robot's own frames with
    /// `--fit-truth`, the paper run's domain adaptation). Truth must cover all or none.
    #[arg(required = true, num_args = 1..)]
    faces: Vec<PathBuf>,
    #[arg(long, default_value = "edm")]
    out: PathBuf,
    /// ResNet depth: 18, 34 or 50 (the paper's).
    #[arg(long, default_value_t = 18)]
    depth: usize,
    /// Channels of the first stage (64 in the paper; 16 trains in minutes on a CPU).
    #[arg(long, default_value_t = 16)]
    width: usize,
    /// Input size (pixels).
    #[arg(long, default_value_t = 64)]
    size: usize,
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    #[arg(long, default_value_t = 32)]
    batch: usize,
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Weight of a supervised loss on the faces' true expression, morphology and jaw (faces
    /// from `faces generate` have them); 0 = the paper's landmark-only training.
    #[arg(long, default_value_t = 0.0)]
    supervised: f64,
    /// Continue an interrupted training in OUT (a checkpoint is saved after every epoch).
    #[arg(long, conflicts_with = "force")]
    resume: bool,
    /// Overwrite a model already in OUT.
    #[arg(long)]
    force: bool,
}

impl TrainEdmArgs {
    fn train_args(&self) -> edm::TrainArgs {
        edm::TrainArgs {
            depth: self.depth,
            width: self.width,
            size: self.size,
            epochs: self.epochs,
            batch: self.batch,
            lr: self.lr,
            seed: self.seed,
            supervised: self.supervised,
            resume: self.resume,
            force: self.force,
        }
    }
}

impl TrainCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        match self {
            TrainCmd::Edm(a) => edm::train(&a.faces, &a.out, &a.train_args())?,
            TrainCmd::EtmInv {
                model,
                dataset,
                target,
                edm,
                init,
                out,
                etm,
            } => {
                let mut twin = ctx.load(&model)?;
                etm::train_inv(
                    &dataset,
                    &target,
                    edm.as_deref(),
                    init.as_deref(),
                    &out,
                    &etm.args(),
                    &mut twin,
                )?
            }
            TrainCmd::Etm {
                inv,
                out,
                human_faces,
                etm,
            } => etm::train_etm(&inv, &out, &etm.args(), human_faces.as_deref())?,
        }
        Ok(())
    }
}
