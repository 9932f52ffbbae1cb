//! `facetwin eval …`: the paper's evaluation tables and the twin's face judged from outside (the
//! work is `facetwin_learn`'s `table3`, `eval_imitation`, `mapping_choice`, `eval`,
//! `eval_perceived` and `eval_expressions`).

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;
use facetwin_learn::{eval, eval_imitation, mapping_choice, table3, transfer};

use crate::args::{EtmArg, ModelArg};
use crate::context::RunContext;

#[derive(Subcommand)]
pub enum EvalCmd {
    /// Each facial actuator at full command as dlib's landmark detector sees it, against the detector's noise floor.
    Perceived {
        #[command(flatten)]
        model: ModelArg,
        #[command(flatten)]
        cmd: super::eval_perceived::EvalPerceivedCmd,
    },
    /// The expression presets and a random-command sweep as the FER-2013 classifier reads them.
    Expressions {
        #[command(flatten)]
        model: ModelArg,
        #[command(flatten)]
        cmd: super::eval_expressions::EvalExpressionsCmd,
    },
    /// Table III: command MSE/MAE on the held-out 20 % for the ETM and the RI, RI-10, NN and RG+ETM baselines.
    Etm {
        #[command(flatten)]
        model: ModelArg,
        #[arg(long)]
        inv: PathBuf,
        #[arg(long)]
        etm: PathBuf,
        #[arg(long, default_value = "eval_etm")]
        out: PathBuf,
        /// Test samples to run in closed loop on the twin, per method.
        #[arg(long, default_value_t = 200)]
        closed_loop: usize,
        #[command(flatten)]
        args: EtmArg,
    },
    /// Human → robot imitation on a prototype face set no model trained on: expression error,
    /// recognisability (nearest centroid over e, confusion matrix), morphology independence,
    /// baselines (NN in landmark space, RG, neutral), a picture grid.
    Imitation {
        #[command(flatten)]
        model: ModelArg,
        /// Folder of `facetwin faces generate --prototypes M` (other morphologies than the EDM's).
        #[arg(long)]
        faces: PathBuf,
        #[command(flatten)]
        models: crate::default_models::ModelsArg,
        /// A twin dataset with landmarks for the NN-in-landmark-space baseline.
        #[arg(long)]
        dataset: Option<PathBuf>,
        /// Refinement steps of each command through ETM-INV (default: the ETM folder's
        /// `refine.json`, none without it; 0 = the ETM alone).
        #[arg(long)]
        refine_steps: Option<usize>,
        /// Ask the ETM for the human's reading times this (default: the ETM folder's
        /// `refine.json`, 1 without it); the imitation is still judged against the reading.
        #[arg(long)]
        expression_gain: Option<f64>,
        #[arg(long, default_value = "eval_imitation")]
        out: PathBuf,
    },
    /// Choose an ETM's refinement steps and expression gain on VALIDATION prototypes (never the test ones): `eval imitation` at every pair, the most accurate wins; a gain above 1 only where the FER-2013 judge recognises more imitations than at gain 1.
    ChooseMapping {
        #[command(flatten)]
        model: ModelArg,
        /// Validation prototypes (`facetwin faces generate --prototypes M`), of other
        /// morphologies than the test prototypes and the EDM's training faces.
        #[arg(long)]
        faces: PathBuf,
        #[command(flatten)]
        models: crate::default_models::ModelsArg,
        /// Refinement step counts to try.
        #[arg(long, value_delimiter = ',', default_values_t = vec![0usize, 25, 100])]
        steps: Vec<usize>,
        /// Expression gains to try (1 = the reading as it is).
        #[arg(long, value_delimiter = ',', default_values_t = vec![1.0f64, 1.5, 2.0])]
        gains: Vec<f64>,
        /// Record the choice in the ETM folder's `refine.json` (what `imitate` follows).
        #[arg(long)]
        write: bool,
        #[arg(long, default_value = "mapping_choice")]
        out: PathBuf,
    },
    /// Tables I and II (CV per class, MSE/MAE vs truth, RG baseline) and t-SNE on a prototype face set.
    Representations {
        /// Folder of `facetwin faces generate --prototypes M`.
        faces: PathBuf,
        #[arg(long, default_value = "eval")]
        out: PathBuf,
        /// Also evaluate this EDM (a folder written by `facetwin train edm`).
        #[arg(long)]
        edm: Option<PathBuf>,
    },
}

impl EvalCmd {
    pub fn run(self, ctx: &RunContext) -> Result<()> {
        match self {
            EvalCmd::Etm {
                model,
                inv,
                etm,
                out,
                closed_loop,
                args,
            } => {
                let mut twin = ctx.load(&model)?;
                table3::eval(&inv, &etm, &out, &args.args(), &mut twin, closed_loop)?
            }
            EvalCmd::Imitation {
                model,
                faces,
                models,
                dataset,
                refine_steps,
                expression_gain,
                out,
            } => {
                let (edm, etm) = models.resolve(|| ctx.default_models_dir())?;
                let mut twin = ctx.load(&model)?;
                eval_imitation::run(
                    &faces,
                    &edm,
                    &etm,
                    dataset.as_deref(),
                    transfer::MappingOverride {
                        refine_steps,
                        expression_gain,
                    },
                    &mut twin,
                    &out,
                )?;
            }
            EvalCmd::ChooseMapping {
                model,
                faces,
                models,
                steps,
                gains,
                write,
                out,
            } => {
                let (edm, etm) = models.resolve(|| ctx.default_models_dir())?;
                let mut twin = ctx.load(&model)?;
                let c = mapping_choice::choose_mapping(
                    &steps, &gains, &etm, &faces, &edm, &out, &mut twin,
                )?;
                println!(
                    "chosen on {}: {} refinement steps, expression gain {} ({:.1} % accuracy, e MSE {:.4}); every candidate in {}",
                    faces.display(),
                    c.steps,
                    c.expression_gain,
                    100.0 * c.accuracy,
                    c.error,
                    out.join("choice.json").display()
                );
                if write {
                    mapping_choice::write_into_etm(
                        &etm,
                        &c,
                        &format!(
                            "facetwin eval choose-mapping on {} (imitation accuracy; {})",
                            faces.display(),
                            out.join("choice.json").display()
                        ),
                    )?;
                    println!("wrote {}", etm.join(transfer::REFINE_FILE).display());
                }
            }
            EvalCmd::Representations { faces, out, edm } => {
                eval::representations(&faces, &out, edm.as_deref())?
            }
            EvalCmd::Perceived { model, cmd } => {
                cmd.run(ctx.load(&model)?)?;
            }
            EvalCmd::Expressions { model, cmd } => {
                cmd.run(ctx.load(&model)?)?;
            }
        }
        Ok(())
    }
}
