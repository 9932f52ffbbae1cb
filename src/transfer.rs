//! e → command, the way `imitate` and `eval imitation` map a reading to the robot: the ETM, then
//! (if the ETM folder or the command line asks for it) the refinement of each command through
//! the ETM's frozen ETM-INV ([`facetwin_models::refine`]).
//!
//! The refinement's step count is chosen on the validation prototypes by `experiment paper`,
//! which writes it beside the chosen ETM as `refine.json`; `--refine-steps N` overrides it and
//! `--refine-steps 0` maps with the ETM alone.
//!
//! Also the one reader of an ETM folder: its config, its ETM-INV (a relative path in the
//! checked-in default models is relative to the ETM's folder), the robot morphology it is
//! conditioned on and how its dataset's images were rendered ([`Transfer::observation`]).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use facetwin_models::etm::{self, DenseLayer, EtmConfig, Mlp};
use facetwin_models::refine::{RefineOptions, forward, refine};
use serde::{Deserialize, Serialize};

use crate::observation::Observation;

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
}

/// The refinement an ETM folder asks for (none without `refine.json`).
pub fn read_refinement(etm_dir: &Path) -> Result<RefineOptions> {
    let path = etm_dir.join(REFINE_FILE);
    if !path.exists() {
        return Ok(RefineOptions::default());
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
    anyhow::ensure!(
        r.learning_rate.is_finite() && r.learning_rate > 0.0,
        "{}: learning_rate {} must be positive",
        path.display(),
        r.learning_rate
    );
    Ok(RefineOptions {
        steps: r.steps,
        learning_rate: r.learning_rate,
    })
}

/// Writes `refine.json` into `etm_dir`.
pub fn write_refinement(etm_dir: &Path, opts: &RefineOptions, chosen_by: &str) -> Result<()> {
    let r = RefineRecord {
        steps: opts.steps,
        learning_rate: opts.learning_rate,
        chosen_by: chosen_by.into(),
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
    /// How the images of the dataset behind ETM-INV were rendered: recorded in its targets, or
    /// read from that dataset for folders from before it was recorded; `None` when neither is
    /// there (then only `imitate`, which does not read the twin, can use the folder).
    pub observation: Option<Observation>,
}

impl Transfer {
    /// Loads `etm_dir` (reading its ETM-INV's targets once); `steps` overrides the refinement its
    /// folder asks for.
    pub fn load(etm_dir: &Path, steps: Option<usize>) -> Result<Self> {
        let (cfg, inv_dir) = etm_config_and_inv(etm_dir)?;
        let targets = crate::etm_cmd::read_targets(&inv_dir)?;
        let etm = etm::load(etm_dir, &cfg.etm_dims())?;
        let inv = etm::load(&inv_dir, &cfg.inv_dims())
            .with_context(|| format!("the ETM-INV of {}", etm_dir.display()))?
            .dense_layers()?;
        let mut refine = read_refinement(etm_dir)?;
        if let Some(s) = steps {
            refine.steps = s;
        }
        Ok(Self {
            etm,
            inv,
            m_robot: targets.m_robot.iter().map(|x| *x as f32).collect(),
            cfg,
            refine,
            observation: targets.observation_or_dataset().ok(),
        })
    }

    /// The robot's morphology the ETM is conditioned on.
    pub fn m_robot(&self) -> &[f32] {
        &self.m_robot
    }

    /// The ETM's commands for readings `e` (`[AUs, jaw]` rows), in `[0, 1]`, unrefined.
    pub fn etm_commands(&self, e: &[Vec<f64>]) -> Vec<Vec<f32>> {
        let q: Vec<Vec<f32>> = e
            .iter()
            .map(|row| {
                row.iter()
                    .map(|x| *x as f32)
                    .chain(self.m_robot.iter().copied())
                    .collect()
            })
            .collect();
        etm::predict(&self.etm, &q, true)
    }

    /// The commands for readings `e`: the ETM's, refined as [`Transfer::refine`] says.
    pub fn commands(&self, e: &[Vec<f64>]) -> Vec<Vec<f32>> {
        let a = self.etm_commands(e);
        if self.refine.steps == 0 {
            return a;
        }
        a.iter()
            .zip(e)
            .map(|(a0, row)| {
                let target: Vec<f32> = row.iter().map(|x| *x as f32).collect();
                refine(&self.inv, a0, &target, &self.refine)
            })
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

/// An ETM folder's sizes and its ETM-INV folder.
fn etm_config_and_inv(dir: &Path) -> Result<(etm::EtmConfig, PathBuf)> {
    let cfg_path = dir.join("config.json");
    let v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&cfg_path)
            .with_context(|| format!("cannot read {}", cfg_path.display()))?,
    )?;
    if v["kind"] != "etm" {
        bail!(
            "{}: not an ETM (kind {}); train one with `facetwin train etm`",
            dir.display(),
            v["kind"]
        );
    }
    // A relative ETM-INV folder (the checked-in default models) is relative to the ETM's.
    let inv = PathBuf::from(
        v["inv"]
            .as_str()
            .context("ETM config without its ETM-INV folder")?,
    );
    let inv = if inv.is_relative() {
        dir.join(inv)
    } else {
        inv
    };
    let cfg = serde_json::from_value(v["etm"].clone()).context("ETM config")?;
    Ok((cfg, inv))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_without_refine_json_is_not_refined_and_one_with_it_is() {
        let dir = std::env::temp_dir().join(format!("facetwin-refine-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let _ = std::fs::remove_file(dir.join(REFINE_FILE));
        assert_eq!(read_refinement(&dir).unwrap().steps, 0);
        let opts = RefineOptions {
            steps: 25,
            learning_rate: 0.03,
        };
        write_refinement(&dir, &opts, "test").unwrap();
        assert_eq!(read_refinement(&dir).unwrap(), opts);
        // A malformed file is an error that names it, not a silent default.
        std::fs::write(dir.join(REFINE_FILE), "{\"steps\": -1}").unwrap();
        let err = format!("{:#}", read_refinement(&dir).unwrap_err());
        assert!(err.contains(REFINE_FILE), "{err}");
        std::fs::write(
            dir.join(REFINE_FILE),
            "{\"steps\": 3, \"learning_rate\": 0}",
        )
        .unwrap();
        assert!(read_refinement(&dir).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
