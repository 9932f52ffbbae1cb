//! e → command, the way `imitate` and `eval imitation` map a reading to the robot: the ETM, then
//! (if the ETM folder or the command line asks for it) the refinement of each command through
//! the ETM's frozen ETM-INV ([`facetwin_models::refine`]).
//!
//! The refinement's step count is chosen on the validation prototypes by `experiment paper`,
//! which writes it beside the chosen ETM as `refine.json`; `--refine-steps N` overrides it and
//! `--refine-steps 0` maps with the ETM alone.
//!
//! `refine.json` may also hold an **expression gain** `g` (default 1), chosen the same way: the
//! ETM and the refinement are asked for `g · e` instead of the reading `e` (a deviation from the
//! neutral face, so `g` scales how far from neutral the robot is asked to go). Physically it
//! stands for the robot's weaker expressions: its skin moves less for an expression than a human
//! face does, so a human's reading asked for literally lands near neutral; `g > 1` asks for more
//! and lets the safety layer's limits and the actuators' travel cap it. The imitation is still
//! judged against the human's reading itself, not `g · e` (`eval imitation`).
//!
//! Also loads an ETM folder for mapping: its config and ETM-INV through
//! [`facetwin_models::artefacts::EtmFolder`] (which resolves a relative ETM-INV folder), the
//! robot morphology it is conditioned on and how its dataset's images were rendered
//! ([`Transfer::observation`]).

use std::path::{Path, PathBuf};

use crate::error::{Context, Result};
use facetwin_models::artefacts::EtmFolder;
use facetwin_models::etm::{self, DenseLayer, EtmConfig, Mlp};
use facetwin_models::refine::{RefineOptions, forward, refine};
use serde::{Deserialize, Serialize};

use facetwin_collect::observation::Observation;

/// The file beside an ETM's weights that says how its commands are refined.
pub const REFINE_FILE: &str = "refine.json";

/// What `refine.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefineRecord {
    pub steps: usize,
    pub learning_rate: f64,
    /// How the step count was chosen (for the reader of the folder).
    #[serde(default)]
    pub chosen_by: String,
    /// The readings are multiplied by this before the ETM and as the refinement's target.
    #[serde(default = "unit_gain")]
    pub expression_gain: f64,
}

fn unit_gain() -> f64 {
    1.0
}

/// Overrides of what an ETM folder's `refine.json` asks for (`None`: as the folder says).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MappingOverride {
    /// Refinement steps through ETM-INV (0: the ETM alone).
    pub refine_steps: Option<usize>,
    /// Expression gain (module docs).
    pub expression_gain: Option<f64>,
}

/// The largest expression gain accepted: a guard against a mistyped value, not a measured limit
/// (the largest gain measured, 3, already imitated worse than 2 on the validation prototypes).
pub const MAX_EXPRESSION_GAIN: f64 = 5.0;

/// Refuses a gain that is not a finite number in `(0, MAX_EXPRESSION_GAIN]`; `what` names where
/// it came from.
pub fn check_gain(gain: f64, what: &str) -> Result<()> {
    crate::error::ensure!(
        gain.is_finite() && gain > 0.0 && gain <= MAX_EXPRESSION_GAIN,
        "{what}: expression gain {gain} must be in (0, {MAX_EXPRESSION_GAIN}] (1 = the reading as it is)"
    );
    Ok(())
}

/// The refinement and the expression gain an ETM folder asks for (none and 1 without
/// `refine.json`).
pub fn read_mapping(etm_dir: &Path) -> Result<(RefineOptions, f64)> {
    let path = etm_dir.join(REFINE_FILE);
    if !path.exists() {
        return Ok((RefineOptions::default(), 1.0));
    }
    let r: RefineRecord = serde_json::from_str(
        &std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?,
    )
    .with_context(|| {
        format!(
            "{}: expected {{\"steps\": N, \"learning_rate\": LR}}",
            path.display()
        )
    })?;
    crate::error::ensure!(
        r.learning_rate.is_finite() && r.learning_rate > 0.0,
        "{}: learning_rate {} must be positive",
        path.display(),
        r.learning_rate
    );
    check_gain(r.expression_gain, &path.display().to_string())?;
    Ok((
        RefineOptions {
            steps: r.steps,
            learning_rate: r.learning_rate,
        },
        r.expression_gain,
    ))
}

/// Writes `refine.json` into `etm_dir`.
pub fn write_refinement(
    etm_dir: &Path,
    opts: &RefineOptions,
    expression_gain: f64,
    chosen_by: &str,
) -> Result<()> {
    check_gain(expression_gain, "refine.json")?;
    let r = RefineRecord {
        steps: opts.steps,
        learning_rate: opts.learning_rate,
        chosen_by: chosen_by.into(),
        expression_gain,
    };
    let path = etm_dir.join(REFINE_FILE);
    std::fs::write(&path, serde_json::to_string_pretty(&r)?)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// A loaded ETM with its ETM-INV and the robot's morphology: readings in, commands out.
pub struct Transfer {
    etm: Mlp,
    /// The frozen ETM-INV as plain layers: the refinement and [`Transfer::expected`] run it.
    inv: Vec<DenseLayer>,
    m_robot: Vec<f32>,
    pub cfg: EtmConfig,
    pub refine: RefineOptions,
    /// The readings are multiplied by this before the ETM and the refinement (module docs).
    pub expression_gain: f64,
    /// How the images of the dataset behind ETM-INV were rendered: recorded in its targets, or
    /// read from that dataset for folders from before it was recorded; `None` when neither is
    /// there (then only `imitate`, which does not read the twin, can use the folder).
    pub observation: Option<Observation>,
}

impl Transfer {
    /// Loads `etm_dir` (reading its ETM-INV's targets once); `over` overrides the refinement and
    /// the gain its folder asks for.
    pub fn load(etm_dir: &Path, over: MappingOverride) -> Result<Self> {
        let (cfg, inv_dir) = etm_config_and_inv(etm_dir)?;
        let targets = crate::etm::read_targets(&inv_dir)?;
        let etm = etm::load(etm_dir, &cfg.etm_dims())?;
        let inv = etm::load(&inv_dir, &cfg.inv_dims())
            .with_context(|| format!("the ETM-INV of {}", etm_dir.display()))?
            .dense_layers()?;
        let (mut refine, mut expression_gain) = read_mapping(etm_dir)?;
        if let Some(s) = over.refine_steps {
            refine.steps = s;
        }
        if let Some(g) = over.expression_gain {
            check_gain(g, "--expression-gain")?;
            expression_gain = g;
        }
        Ok(Self {
            etm,
            inv,
            m_robot: targets.m_robot.iter().map(|x| *x as f32).collect(),
            cfg,
            refine,
            expression_gain,
            observation: targets.observation_or_dataset().ok(),
        })
    }

    /// The robot's morphology the ETM is conditioned on.
    pub fn m_robot(&self) -> &[f32] {
        &self.m_robot
    }

    /// What the robot is asked to show for readings `e`: `expression_gain · e`.
    pub fn targets(&self, e: &[Vec<f64>]) -> Vec<Vec<f32>> {
        e.iter()
            .map(|row| {
                row.iter()
                    .map(|x| (self.expression_gain * x) as f32)
                    .collect()
            })
            .collect()
    }

    /// The ETM's commands for readings `e` (`[AUs, jaw]` rows), in `[0, 1]`, unrefined (the gain
    /// applied).
    pub fn etm_commands(&self, e: &[Vec<f64>]) -> Vec<Vec<f32>> {
        self.etm_commands_for(&self.targets(e))
    }

    fn etm_commands_for(&self, targets: &[Vec<f32>]) -> Vec<Vec<f32>> {
        let q: Vec<Vec<f32>> = targets
            .iter()
            .map(|row| row.iter().chain(self.m_robot.iter()).copied().collect())
            .collect();
        etm::predict(&self.etm, &q, true)
    }

    /// The commands for readings `e`: the ETM's, refined as [`Transfer::refine`] says (both
    /// for the targets `expression_gain · e`).
    pub fn commands(&self, e: &[Vec<f64>]) -> Vec<Vec<f32>> {
        let targets = self.targets(e);
        let a = self.etm_commands_for(&targets);
        if self.refine.steps == 0 {
            return a;
        }
        a.iter()
            .zip(&targets)
            .map(|(a0, target)| refine(&self.inv, a0, target, &self.refine))
            .collect()
    }

    /// What the frozen ETM-INV predicts the twin shows for `commands`.
    pub fn expected(&self, commands: &[Vec<f32>]) -> Vec<Vec<f32>> {
        commands
            .iter()
            .map(|a| {
                let clamped: Vec<f32> = a.iter().map(|x| x.clamp(0.0, 1.0)).collect();
                forward(&self.inv, &clamped)
            })
            .collect()
    }
}

/// An ETM folder's sizes and its ETM-INV folder (as [`EtmFolder::read`] resolves it).
fn etm_config_and_inv(dir: &Path) -> Result<(EtmConfig, PathBuf)> {
    let folder = EtmFolder::read(dir).with_context(|| {
        format!(
            "{}: not an ETM; train one with `facetwin train etm`",
            dir.display()
        )
    })?;
    Ok((folder.config.etm, folder.inv_dir))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn transfer(gain: f64, steps: usize) -> Transfer {
        let cfg = EtmConfig {
            a_dims: 4,
            e_dims: 3,
            m_dims: 2,
            hidden: vec![8],
            lambda_rec: 1.0,
        };
        let device = facetwin_models::tensors::compute_device();
        Transfer {
            etm: Mlp::seeded(&cfg.etm_dims(), 1, &device),
            inv: Mlp::seeded(&cfg.inv_dims(), 2, &device)
                .dense_layers()
                .unwrap(),
            m_robot: vec![0.1, -0.2],
            cfg,
            refine: RefineOptions {
                steps,
                learning_rate: 0.03,
            },
            expression_gain: gain,
            observation: None,
        }
    }

    /// The gain scales the reading the ETM and the refinement are asked for, nothing else: a
    /// gain of g on e maps like gain 1 on g·e, and gain 1 leaves the reading as it is.
    #[test]
    fn the_expression_gain_asks_for_the_scaled_reading() {
        let e = vec![vec![0.2, -0.1, 0.05], vec![0.0, 0.3, -0.2]];
        let scaled: Vec<Vec<f64>> = e
            .iter()
            .map(|r| r.iter().map(|x| 1.5 * x).collect())
            .collect();
        for steps in [0, 10] {
            let (g, one) = (transfer(1.5, steps), transfer(1.0, steps));
            assert_eq!(g.commands(&e), one.commands(&scaled), "{steps} steps");
            assert_eq!(g.etm_commands(&e), one.etm_commands(&scaled));
            assert_ne!(g.commands(&e), one.commands(&e), "{steps} steps");
        }
    }

    #[test]
    fn a_folder_without_refine_json_is_not_refined_and_one_with_it_is() {
        let dir = std::env::temp_dir().join(format!("facetwin-refine-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let _ = std::fs::remove_file(dir.join(REFINE_FILE));
        assert_eq!(read_mapping(&dir).unwrap(), (RefineOptions::default(), 1.0));
        let opts = RefineOptions {
            steps: 25,
            learning_rate: 0.03,
        };
        write_refinement(&dir, &opts, 1.5, "test").unwrap();
        assert_eq!(read_mapping(&dir).unwrap(), (opts, 1.5));
        // A file from before the gain existed maps the reading as it is.
        std::fs::write(
            dir.join(REFINE_FILE),
            "{\"steps\": 25, \"learning_rate\": 0.03}",
        )
        .unwrap();
        assert_eq!(read_mapping(&dir).unwrap(), (opts, 1.0));
        for bad in ["0", "-1", "7"] {
            std::fs::write(
                dir.join(REFINE_FILE),
                format!("{{\"steps\": 3, \"learning_rate\": 0.03, \"expression_gain\": {bad}}}"),
            )
            .unwrap();
            let err = format!("{:#}", read_mapping(&dir).unwrap_err());
            assert!(err.contains("expression gain"), "{bad}: {err}");
        }
        // A malformed file is an error that names it, not a silent default.
        std::fs::write(dir.join(REFINE_FILE), "{\"steps\": -1}").unwrap();
        let err = format!("{:#}", read_mapping(&dir).unwrap_err());
        assert!(err.contains(REFINE_FILE), "{err}");
        std::fs::write(
            dir.join(REFINE_FILE),
            "{\"steps\": 3, \"learning_rate\": 0}",
        )
        .unwrap();
        assert!(read_mapping(&dir).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
