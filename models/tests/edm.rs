//! The EDM: its differentiable head model agrees with the reference one, training lowers the
//! landmark loss, and a saved model loads back to the same predictions.

use burn::prelude::*;
use facetwin_models::edm::{DiffLandmarks, EdmConfig};
use facetwin_models::edm_train::{self, SavedConfig, TrainData, TrainOptions};
use facetwin_models::embedded;
use facetwin_models::head::{JOINT_GLOBAL, JOINT_JAW};

#[test]
fn differentiable_landmarks_match_the_reference_head_model() {
    let m = embedded();
    let device = Device::flex();
    let lm = DiffLandmarks::new(&m, &device);
    let mut p = m.zero_params();
    p.shape[2] = 0.8;
    p.shape[11] = -1.1;
    p.expression[8] = 0.7;
    p.expression[0] = 0.4;
    p.pose.joints_aa_rad[JOINT_JAW] = [0.0, 0.15, 0.0];
    p.pose.joints_aa_rad[JOINT_GLOBAL] = [0.1, -0.2, 0.15];
    let (truth, _) = m.landmarks_3d(&p).unwrap();
    let t = |v: Vec<f64>, d: usize| {
        Tensor::<2>::from_data(
            TensorData::new(v.iter().map(|x| *x as f32).collect::<Vec<_>>(), [1, d]),
            &device,
        )
    };
    let pose = vec![0.1, -0.2, 0.15, 0.15];
    let out = lm.project(
        t(p.expression.clone(), 20),
        t(pose, 4),
        t(p.shape.clone(), 20),
    );
    let v: Vec<f32> = out.into_data().try_to_vec().unwrap();
    for k in 0..68 {
        let (u, w) = (f64::from(v[2 * k]), f64::from(v[2 * k + 1]));
        // The tensor version skins each landmark with its barycentric jaw weight instead of
        // skinning its three corners: identical off the jaw's blend zone, within 50 µm in it
        // (43 µm at the mouth corner, 48, of the anthropometric face).
        assert!(
            (u - truth[k][1]).abs() < 5e-5 && (w + truth[k][2]).abs() < 5e-5,
            "landmark {k}: ({u}, {w}) vs ({}, {})",
            truth[k][1],
            -truth[k][2]
        );
    }
}

fn tiny_data(n: usize, size: usize) -> TrainData {
    let m = embedded();
    let mut images = Vec::new();
    let mut landmarks = Vec::new();
    for i in 0..n {
        let mut p = m.zero_params();
        p.expression[8] = (i % 4) as f64 * 0.3; // AU12 in four steps
        let (l, _) = m.landmarks_3d(&p).unwrap();
        for c in 0..3 {
            for y in 0..size {
                for x in 0..size {
                    images.push(
                        ((x * (c + 1) + y + i * 7) % 17) as f32 / 17.0 * (1.0 + (i % 4) as f32)
                            / 4.0,
                    );
                }
            }
        }
        for q in l.iter().take(68) {
            landmarks.push((0.5 + 3.0 * q[1]) as f32);
            landmarks.push((0.55 - 3.0 * q[2]) as f32);
        }
    }
    TrainData {
        n,
        size,
        images,
        landmarks,
        visible: vec![1.0; n * 68],
        truth: None,
        sample_index: Vec::new(),
    }
}

#[test]
fn training_lowers_the_landmark_loss_and_the_model_round_trips() {
    let head = embedded();
    let cfg = EdmConfig {
        depth: 18,
        width: 8,
        image_size: 32,
        expr_dims: 20,
        shape_dims: 20,
        lambda_expression: 1e-3,
        lambda_shape: 1e-3,
        lambda_jaw: 1e-3,
    };
    let data = tiny_data(24, 32);
    let opts = TrainOptions {
        epochs: 6,
        batch: 8,
        learning_rate: 3e-3,
        seed: 1,
        val_fraction: 0.0,
        supervised: 0.0,
    };
    let (model, history) = edm_train::train(&cfg, &head, &data, &opts, |_| {}, |_| {}).unwrap();
    let first = history.first().unwrap().train_ldk;
    let last = history.last().unwrap().train_ldk;
    assert!(last < first * 0.8, "L_ldk {first} -> {last}");
    let dir = std::env::temp_dir().join(format!("facetwin-edm-{}", std::process::id()));
    let saved = SavedConfig {
        edm: cfg.clone(),
        train: opts,
        data_sha256: "test".into(),
        data_sets: Vec::new(),
        head_model: head.name.clone(),
        history,
    };
    edm_train::save(&model, &saved, &dir).unwrap();
    let (loaded, back) = edm_train::load(&dir).unwrap();
    assert_eq!(back.edm, cfg);
    let a = edm_train::infer(&model, &cfg, &head, &data.images[..2 * 3 * 32 * 32], 2).unwrap();
    let b = edm_train::infer(&loaded, &cfg, &head, &data.images[..2 * 3 * 32 * 32], 2).unwrap();
    assert_eq!(
        a[0].expression, b[0].expression,
        "saved weights give the same predictions"
    );
    assert_eq!(a[1].landmarks, b[1].landmarks);
    let _ = std::fs::remove_dir_all(&dir);
    // Bad data is a clear error.
    let mut bad = tiny_data(2, 32);
    bad.landmarks.pop();
    assert!(
        edm_train::train(
            &cfg,
            &head,
            &bad,
            &TrainOptions {
                epochs: 1,
                batch: 2,
                learning_rate: 1e-3,
                seed: 0,
                val_fraction: 0.0,
                supervised: 0.0
            },
            |_| {},
            |_| {}
        )
        .is_err()
    );
}

/// Guards the twin's supervision: with the true parameters of synthetic faces, the EDM's
/// expression error against them falls well below landmark-only training's; asking for it on
/// images without them is a clear error.
#[test]
fn supervision_from_true_parameters_lowers_the_expression_error() {
    let head = embedded();
    let cfg = EdmConfig {
        depth: 18,
        width: 8,
        image_size: 32,
        expr_dims: 20,
        shape_dims: 20,
        lambda_expression: 1e-3,
        lambda_shape: 1e-3,
        lambda_jaw: 1e-3,
    };
    let n = 24;
    let mut data = tiny_data(n, 32);
    let mut expression = vec![0.0f32; n * 20];
    for i in 0..n {
        expression[i * 20 + 8] = (i % 4) as f32 * 0.3;
    }
    let opts = |w: f64| TrainOptions {
        epochs: 20,
        batch: 8,
        learning_rate: 3e-3,
        seed: 1,
        val_fraction: 0.0,
        supervised: w,
    };
    assert!(
        edm_train::train(&cfg, &head, &data, &opts(1.0), |_| {}, |_| {}).is_err(),
        "no truth, no supervision"
    );
    data.truth = Some(edm_train::Truth {
        expression: expression.clone(),
        shape: vec![0.0; n * 20],
        jaw_rad: vec![0.0; n],
    });
    let err = |w: f64| {
        let (model, _) = edm_train::train(&cfg, &head, &data, &opts(w), |_| {}, |_| {}).unwrap();
        let p = edm_train::infer(&model, &cfg, &head, &data.images, n).unwrap();
        p.iter()
            .enumerate()
            .map(|(i, q)| (q.expression[8] - f64::from(expression[i * 20 + 8])).powi(2))
            .sum::<f64>()
            / n as f64
    };
    let (landmarks_only, supervised) = (err(0.0), err(10.0));
    assert!(
        supervised < 0.5 * landmarks_only,
        "AU12 MSE: supervised {supervised}, landmarks only {landmarks_only}"
    );
    let mut short = data;
    if let Some(t) = short.truth.as_mut() {
        t.jaw_rad.pop();
    }
    assert!(
        edm_train::train(&cfg, &head, &short, &opts(1.0), |_| {}, |_| {}).is_err(),
        "truth of the wrong length"
    );
}

/// Options of the split tests: only the seed and the validation fraction matter there.
fn split_options(val_fraction: f64) -> TrainOptions {
    TrainOptions {
        epochs: 1,
        batch: 8,
        learning_rate: 1e-3,
        seed: 1,
        val_fraction,
        supervised: 0.0,
    }
}

/// An EDM trained on a dataset's frames (`faces from-dataset`) reads only the train split for
/// training and the validation split for validation, never a test-split frame: the frames that
/// ETM-INV and Table III test on stay unseen (the `--fit-truth` leak of the paper-tables issue).
#[test]
fn edm_on_dataset_frames_never_reads_a_test_frame() {
    use facetwin_models::split::{Split, split_of};
    let mut data = tiny_data(400, 8);
    data.sample_index = (5000..5400).map(Some).collect();
    let opts = split_options(0.5);
    let (train, val) = edm_train::train_val_positions(&data, &opts);
    assert!(
        train.len() > 240 && val.len() > 20,
        "{} / {}",
        train.len(),
        val.len()
    );
    assert!(
        train
            .iter()
            .all(|p| split_of(data.sample_index[*p].unwrap()) == Split::Train)
    );
    assert!(
        val.iter()
            .all(|p| split_of(data.sample_index[*p].unwrap()) == Split::Validation)
    );
    let tested = (0..400)
        .filter(|p| split_of(data.sample_index[*p].unwrap()) == Split::Test)
        .count();
    assert_eq!(train.len() + val.len() + tested, 400);
    // A face set of its own (no indices) keeps the seeded validation fraction.
    data.sample_index.clear();
    let (train, val) = edm_train::train_val_positions(&data, &opts);
    assert_eq!((train.len(), val.len()), (200, 200));
}

/// Humans and robot frames trained together (`experiment paper`'s EDM): the robot's frames still
/// follow the project's split (no test frame is read), the humans keep their seeded validation
/// fraction, and a set without truth cannot join one with truth (the supervised loss would read
/// past the labels).
#[test]
fn joined_training_sets_keep_each_sets_split_and_refuse_half_truth() {
    use facetwin_models::split::{Split, split_of};
    let humans = tiny_data(100, 8);
    let mut robot = tiny_data(300, 8);
    robot.sample_index = (7000..7300).map(Some).collect();
    let opts = split_options(0.2);
    let (h_train, h_val) = edm_train::train_val_positions(&humans, &opts);
    let joined = TrainData::concat(vec![humans, robot]).unwrap();
    assert_eq!(joined.n, 400);
    let (train, val) = edm_train::train_val_positions(&joined, &opts);
    // The humans come first and split exactly as on their own.
    assert_eq!(&train[..h_train.len()], &h_train[..]);
    assert_eq!(&val[..h_val.len()], &h_val[..]);
    let robot_pos = |v: &[usize]| v.iter().filter(|p| **p >= 100).copied().collect::<Vec<_>>();
    for p in robot_pos(&train) {
        assert_eq!(split_of(joined.sample_index[p].unwrap()), Split::Train);
    }
    for p in robot_pos(&val) {
        assert_eq!(split_of(joined.sample_index[p].unwrap()), Split::Validation);
    }
    let tests = (100..400)
        .filter(|p| split_of(joined.sample_index[*p].unwrap()) == Split::Test)
        .count();
    assert!(tests > 30, "{tests} test frames");
    assert_eq!(train.len() + val.len() + tests, 400);

    let mut labelled = tiny_data(10, 8);
    labelled.truth = Some(edm_train::Truth {
        expression: vec![0.0; 10 * 20],
        shape: vec![0.0; 10 * 20],
        jaw_rad: vec![0.0; 10],
    });
    match TrainData::concat(vec![labelled, tiny_data(10, 8)]) {
        Ok(_) => panic!("a set without truth joined one with truth"),
        Err(err) => assert!(err.to_string().contains("set 1"), "{err}"),
    }
}

#[test]
fn an_ensemble_reads_the_mean_of_its_members_and_refuses_a_mismatched_member() {
    use facetwin_models::edm::Edm;
    use facetwin_models::edm_ensemble::{LoadedEdm, write_ensemble};
    let head = embedded();
    let cfg = |image_size| EdmConfig {
        depth: 18,
        width: 8,
        image_size,
        expr_dims: 20,
        shape_dims: 20,
        lambda_expression: 1e-3,
        lambda_shape: 1e-3,
        lambda_jaw: 1e-3,
    };
    let root = std::env::temp_dir().join(format!("facetwin-edm-ens-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let device = Device::flex();
    let save = |name: &str, seed: u64, image_size: usize| {
        let c = cfg(image_size);
        let model = Edm::seeded(&c, seed, &device);
        let saved = SavedConfig {
            edm: c,
            train: TrainOptions {
                epochs: 0,
                batch: 1,
                learning_rate: 0.0,
                seed,
                val_fraction: 0.0,
                supervised: 0.0,
            },
            data_sha256: "test".into(),
            data_sets: Vec::new(),
            head_model: head.name.clone(),
            history: Vec::new(),
        };
        let dir = root.join(name);
        edm_train::save(&model, &saved, &dir).unwrap();
        dir
    };
    let (a, b) = (save("a", 1, 32), save("b", 2, 32));
    let ens = root.join("ens");
    write_ensemble(&ens, &[a.clone(), b.clone()]).unwrap();
    let images = &tiny_data(2, 32).images;
    let read = |d: &std::path::Path| LoadedEdm::load(d).unwrap().infer(&head, images, 2).unwrap();
    let (pa, pb, pe) = (read(&a), read(&b), read(&ens));
    assert_ne!(
        pa[0].expression, pb[0].expression,
        "two seeds, two networks"
    );
    for i in 0..2 {
        for k in 0..20 {
            let mean = 0.5 * (pa[i].expression[k] + pb[i].expression[k]);
            assert!(
                (pe[i].expression[k] - mean).abs() < 1e-9,
                "e[{k}] of image {i}"
            );
        }
        let mean_x = 0.5 * (pa[i].landmarks[30][0] + pb[i].landmarks[30][0]);
        assert!((pe[i].landmarks[30][0] - mean_x).abs() < 1e-9);
        assert!((pe[i].pose[3] - 0.5 * (pa[i].pose[3] + pb[i].pose[3])).abs() < 1e-9);
    }
    // Moved together, the ensemble still finds its members (they are named relative to it).
    let moved = std::env::temp_dir().join(format!("facetwin-edm-ens-moved-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&moved);
    std::fs::rename(&root, &moved).unwrap();
    assert_eq!(read(&moved.join("ens"))[1].expression, pe[1].expression);
    // A member of another image size reads another representation: refused, named.
    let c = save("c", 3, 48);
    write_ensemble(&ens, &[moved.join("a"), c.clone()]).unwrap();
    let e = LoadedEdm::load(&ens).err().unwrap().to_string();
    assert!(
        e.contains("48 px") && e.contains(&c.display().to_string()),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&root);
    let _ = std::fs::remove_dir_all(&moved);
}
