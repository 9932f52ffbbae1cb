//! The typed files of the model folders the pipeline writes: one serde type per folder's
//! `config.json`, with one writer and one reader each, so that no command picks keys out of a
//! [`serde_json::Value`] or resolves a recorded path for itself.
//!
//! * [`etm_inv_folder`]: an ETM-INV (`facetwin train etm-inv`), [`EtmInvConfig`] read back as
//!   an [`EtmInvFolder`];
//! * [`etm_folder`]: an ETM (`facetwin train etm`) and its λ sweep, [`EtmFolderConfig`] read
//!   back as an [`EtmFolder`];
//! * the EDM's folder is [`crate::edm_train::SavedConfig`] (one network) and
//!   [`crate::edm_ensemble`] (several), which these types follow.
//!
//! A config records the folders it was trained from (the ETM's ETM-INV, the ETM-INV's EDM) as
//! training saw them: absolute, or, in the checked-in default models, relative to the folder
//! holding the config (`../etm_inv`). The folder types' `read` resolves them once, against that
//! folder; nobody else does. Every file is read and written by [`json_file`]: its errors are
//! [`crate::ModelsError::Storage`] naming the file, a config of another `kind` is refused, and
//! what it writes has its keys sorted at every level, as the untyped writers before these types
//! wrote them, so the checked-in folders read and rewrite unchanged.

pub mod etm_folder;
pub mod etm_inv_folder;
pub mod json_file;

pub use etm_folder::{EtmFolder, EtmFolderConfig, HumanFaces, SweepEntry};
pub use etm_inv_folder::{EtmInvConfig, EtmInvFolder, Target};
pub use json_file::ModelConfig;

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    use super::*;
    use crate::error::ModelsError;
    use crate::etm::{Epoch, EtmConfig, FitOptions, Mlp};
    use crate::tensors::compute_device;

    fn default_models() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("default")
    }

    /// A fresh folder of this test's own under the system's temporary folder.
    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("facetwin-artefacts-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn etm_config(lambda_rec: f64) -> EtmConfig {
        EtmConfig {
            a_dims: 4,
            e_dims: 3,
            m_dims: 2,
            hidden: vec![8],
            lambda_rec,
        }
    }

    fn train() -> FitOptions {
        FitOptions {
            epochs: 7,
            batch: 32,
            learning_rate: 1e-3,
            seed: 3,
            patience: 2,
        }
    }

    fn history() -> Vec<Epoch> {
        vec![
            Epoch {
                epoch: 0,
                train_loss: 0.5,
                val_loss: 0.25,
            },
            Epoch {
                epoch: 1,
                train_loss: 0.125,
                val_loss: 0.0625,
            },
        ]
    }

    fn inv_config(edm: Option<&str>) -> EtmInvConfig {
        EtmInvConfig {
            etm: etm_config(1.0),
            train: train(),
            target: Target::Edm,
            edm: edm.map(String::from),
            dataset_manifest_sha256: "ab".repeat(32),
            init: None,
            history: history(),
        }
    }

    fn etm_folder_config(inv: &str, sweep: Option<Vec<SweepEntry>>) -> EtmFolderConfig {
        EtmFolderConfig {
            etm: etm_config(10.0),
            train: train(),
            target: Target::Edm,
            dataset_manifest_sha256: "cd".repeat(32),
            inv: inv.into(),
            history: history(),
            validation_command_mse: 0.045,
            human_faces: Some(HumanFaces {
                path: "/faces".into(),
                sha256: "ef".repeat(32),
                faces: 12,
            }),
            lambda_sweep: sweep,
        }
    }

    fn sweep() -> Vec<SweepEntry> {
        [0.0, 10.0]
            .iter()
            .map(|&l| SweepEntry {
                lambda_rec: l,
                dir: etm_folder::lambda_dir(l),
                validation_command_mse: 0.05 + l / 1000.0,
                epochs: 2,
            })
            .collect()
    }

    /// The path an error names, failing the test for any error that names none.
    fn path_of(e: &ModelsError) -> &Path {
        match e {
            ModelsError::Storage { path, .. } | ModelsError::Io { path, .. } => path,
            other => panic!("an error that names no file: {other}"),
        }
    }

    #[test]
    fn each_config_reads_back_as_it_was_written() {
        let dir = scratch("round-trip");
        let inv = inv_config(Some("/models/edm"));
        inv.write_config(&dir.join("inv")).unwrap();
        let read = EtmInvFolder::read(&dir.join("inv")).unwrap();
        assert_eq!(read.config, inv);
        let etm = etm_folder_config("/models/inv", Some(sweep()));
        etm.write_config(&dir.join("etm")).unwrap();
        assert_eq!(EtmFolder::read(&dir.join("etm")).unwrap().config, etm);
        // A swept model's own config has no sweep, and no `lambda_sweep` key (as before).
        let swept = etm_folder_config("/models/inv", None);
        swept.write_config(&dir.join("swept")).unwrap();
        let text =
            std::fs::read_to_string(dir.join("swept").join(etm_folder::CONFIG_FILE)).unwrap();
        assert!(!text.contains("lambda_sweep"), "{text}");
        let read = EtmFolder::read(&dir.join("swept")).unwrap();
        assert_eq!((read.config, read.sweep.len()), (swept, 0));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_saved_model_loads_with_the_sizes_its_config_records() {
        let dir = scratch("save");
        let device = compute_device();
        let inv = inv_config(None);
        let inv_model = Mlp::seeded(&inv.etm.inv_dims(), 1, &device);
        inv.save(&inv_model, &dir.join("inv")).unwrap();
        let etm = etm_folder_config("../inv", None);
        let etm_model = Mlp::seeded(&etm.etm.etm_dims(), 2, &device);
        etm.save(&etm_model, &dir.join("etm")).unwrap();
        let folder = EtmFolder::read(&dir.join("etm")).unwrap();
        let (x_etm, x_inv) = (vec![vec![0.1, -0.2, 0.3, 0.0, 0.5]], vec![vec![0.2; 4]]);
        assert_eq!(
            crate::etm::predict(&folder.load_model().unwrap(), &x_etm, true),
            crate::etm::predict(&etm_model, &x_etm, true)
        );
        let read_inv = folder.inv().unwrap();
        assert_eq!(read_inv.config, inv);
        assert_eq!(
            crate::etm::predict(&read_inv.load_model().unwrap(), &x_inv, false),
            crate::etm::predict(&inv_model, &x_inv, false)
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The checked-in default models read through the typed readers, their relative folders
    /// resolved, and rewrite byte for byte (the keys sorted as the files have them).
    #[test]
    fn the_checked_in_default_models_read_and_rewrite_unchanged() {
        let root = default_models();
        let etm = EtmFolder::read(&root.join("etm")).unwrap();
        assert_eq!(etm.config.inv, "../etm_inv");
        assert_eq!(etm.inv_dir, root.join("etm").join("../etm_inv"));
        assert_eq!(etm.config.target, Target::Edm);
        assert!(etm.config.human_faces.is_some());
        let inv = etm.inv().unwrap();
        assert_eq!(inv.config.edm.as_deref(), Some("../edm"));
        assert_eq!(
            inv.targets_edm(),
            Some(etm.inv_dir.join("../edm").as_path())
        );
        assert!(inv.targets_edm().unwrap().join("ensemble.json").is_file());
        assert_eq!(inv.config.etm.a_dims, etm.config.etm.a_dims);
        etm.load_model().unwrap();
        inv.load_model().unwrap();
        for (dir, text) in [
            (
                "etm",
                json_file::text(&etm.config, Some(etm_folder::KIND), &etm.dir).unwrap(),
            ),
            (
                "etm_inv",
                json_file::text(&inv.config, Some(etm_inv_folder::KIND), &inv.dir).unwrap(),
            ),
        ] {
            let file = std::fs::read_to_string(root.join(dir).join("config.json")).unwrap();
            assert!(text == file, "{dir}/config.json rewrites differently");
        }
    }

    #[test]
    fn a_config_of_another_kind_or_none_is_an_error_naming_its_file() {
        let dir = scratch("kind");
        inv_config(None).write_config(&dir.join("inv")).unwrap();
        etm_folder_config("../inv", None)
            .write_config(&dir.join("etm"))
            .unwrap();
        let e = EtmFolder::read(&dir.join("inv")).unwrap_err();
        assert!(matches!(e, ModelsError::Storage { .. }), "{e}");
        assert_eq!(path_of(&e), dir.join("inv").join("config.json"));
        assert!(e.to_string().contains("etm-inv"), "{e}");
        let e = EtmInvFolder::read(&dir.join("etm")).unwrap_err();
        assert_eq!(path_of(&e), dir.join("etm").join("config.json"));
        // No `kind` at all, and a file that is not JSON.
        let file = dir.join("none").join("config.json");
        std::fs::create_dir_all(file.parent().unwrap()).unwrap();
        std::fs::write(&file, "{\"inv\": \"../inv\"}").unwrap();
        let e = EtmFolder::read(&dir.join("none")).unwrap_err();
        assert_eq!(path_of(&e), file);
        assert!(e.to_string().contains("no kind"), "{e}");
        std::fs::write(&file, "not json").unwrap();
        assert_eq!(
            path_of(&EtmInvFolder::read(&dir.join("none")).unwrap_err()),
            file
        );
        // The right kind with a key missing.
        std::fs::write(&file, "{\"kind\": \"etm\", \"inv\": \"../inv\"}").unwrap();
        let e = EtmFolder::read(&dir.join("none")).unwrap_err();
        assert_eq!(path_of(&e), file);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_missing_config_is_an_error_naming_its_file() {
        let dir = scratch("missing");
        for e in [
            EtmFolder::read(&dir).unwrap_err(),
            EtmInvFolder::read(&dir).unwrap_err(),
        ] {
            assert_eq!(path_of(&e), dir.join("config.json"), "{e}");
        }
        // An ETM whose ETM-INV is gone: the error names the ETM-INV's file.
        etm_folder_config("../gone", None)
            .write_config(&dir.join("etm"))
            .unwrap();
        let e = EtmFolder::read(&dir.join("etm"))
            .unwrap()
            .inv()
            .unwrap_err();
        assert_eq!(
            path_of(&e),
            dir.join("etm").join("../gone").join("config.json")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn recorded_folders_resolve_against_the_folder_of_the_config() {
        let dir = scratch("resolve");
        let etm_dir = dir.join("etm");
        etm_folder_config("../inv", Some(sweep()))
            .write_config(&etm_dir)
            .unwrap();
        let etm = EtmFolder::read(&etm_dir).unwrap();
        assert_eq!(etm.inv_dir, etm_dir.join("../inv"));
        let dirs: Vec<PathBuf> = etm.sweep.iter().map(|(_, d)| d.clone()).collect();
        assert_eq!(dirs, [etm_dir.join("lambda-0"), etm_dir.join("lambda-10")]);
        // Absolute folders stay as they are.
        let abs = dir.join("elsewhere").join("inv");
        etm_folder_config(abs.to_str().unwrap(), None)
            .write_config(&etm_dir)
            .unwrap();
        assert_eq!(EtmFolder::read(&etm_dir).unwrap().inv_dir, abs);
        // The ETM-INV's EDM: relative, absolute, and none for fit targets.
        let inv_dir = dir.join("inv");
        inv_config(Some("../edm")).write_config(&inv_dir).unwrap();
        let inv = EtmInvFolder::read(&inv_dir).unwrap();
        assert_eq!(inv.targets_edm(), Some(inv_dir.join("../edm").as_path()));
        let abs_edm = dir.join("models").join("edm");
        inv_config(abs_edm.to_str()).write_config(&inv_dir).unwrap();
        assert_eq!(
            EtmInvFolder::read(&inv_dir).unwrap().targets_edm(),
            Some(abs_edm.as_path())
        );
        let fit = EtmInvConfig {
            target: Target::Fit,
            ..inv_config(Some("../edm"))
        };
        fit.write_config(&inv_dir).unwrap();
        let inv = EtmInvFolder::read(&inv_dir).unwrap();
        assert_eq!(inv.targets_edm(), None);
        assert_eq!(inv.edm_dir, Some(inv_dir.join("../edm")));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn targets_are_named_as_the_command_line_names_them() {
        for t in [Target::Fit, Target::Edm] {
            assert_eq!(Target::from_name(t.name()), Some(t));
            assert_eq!(
                serde_json::to_value(t).unwrap(),
                serde_json::Value::String(t.name().into())
            );
        }
        assert_eq!(Target::from_name("landmarks"), None);
    }
}
