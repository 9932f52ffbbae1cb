//! Dataset-level behaviour: manifest and resume, verify, merge, export.

mod common;

use std::fs;
use std::path::PathBuf;

use facetwin_recordings::RecordingsError;
use facetwin_recordings::export::{
    ExportOptions, ImageExport, export_safetensors, read_safetensors_header,
};
use facetwin_recordings::manifest::{MANIFEST_FILE, Manifest, manifest_sha256};
use facetwin_recordings::merge::merge;
use facetwin_recordings::reader::{Dataset, StatusFilter};
use facetwin_recordings::verify::{ProblemKind, verify};

#[test]
fn manifest_is_deterministic_and_lists_missing_shards() {
    let a = common::scratch("manifest_a");
    let b = common::scratch("manifest_b");
    let ma = common::make_dataset(&a, 25, 10, &[0, 2], false, false);
    common::make_dataset(&b, 25, 10, &[2, 0], false, false);
    assert_eq!(
        fs::read(a.join(MANIFEST_FILE)).unwrap(),
        fs::read(b.join(MANIFEST_FILE)).unwrap()
    );
    let text = fs::read_to_string(a.join(MANIFEST_FILE)).unwrap();
    // `Manifest` declares `dataset_id` before `counts`: only sorted output puts `counts` first.
    assert!(
        text.find("\"counts\"").unwrap() < text.find("\"dataset_id\"").unwrap(),
        "keys sorted"
    );
    assert_eq!(ma.shard_count(), 3);
    assert_eq!(ma.shard_range(2), 20..25);
    assert_eq!(ma.missing_shards(), vec![1]);
    assert_eq!(ma.missing_indices(), vec![10..20]);
    assert_eq!(
        ma.shards.iter().map(|s| s.first_index).collect::<Vec<_>>(),
        vec![0, 20]
    );
    assert_eq!(ma.counts.total(), 15);
    let reopened = Manifest::open(&a).unwrap();
    assert_eq!(reopened, ma);
    assert!(reopened.consistency_problems().is_empty());
    // Creating over an existing dataset is refused.
    assert!(matches!(
        Manifest::create(&a, common::spec(25, 10)),
        Err(RecordingsError::ManifestExists { .. })
    ));
}

#[test]
fn resume_continues_matching_datasets_and_refuses_others() {
    let dir = common::scratch("resume");
    common::make_dataset(&dir, 30, 10, &[1], false, false);
    let mut m = Manifest::resume(&dir, &common::spec(30, 10)).unwrap();
    assert_eq!(m.missing_shards(), vec![0, 2]);
    for k in m.missing_shards() {
        let mut w = m.shard_writer(&dir, k).unwrap();
        for i in m.shard_range(k) {
            w.write(&common::sample(i, false, false)).unwrap();
        }
        let info = w.finish().unwrap();
        m.record_shard(&dir, info).unwrap();
    }
    assert!(m.missing_shards().is_empty());
    assert!(verify(&dir).unwrap().is_complete());

    // A different config value: the error names the config path and both values.
    let mut other = common::spec(30, 10);
    other.config["sampler"]["settle_max_steps"] = serde_json::json!(5000);
    let err = Manifest::resume(&dir, &other).unwrap_err();
    let text = err.to_string();
    eprintln!("{text}");
    assert!(matches!(err, RecordingsError::Mismatch { .. }));
    assert!(
        text.contains("config.sampler.settle_max_steps")
            && text.contains("4000")
            && text.contains("5000"),
        "{text}"
    );

    let mut other = common::spec(30, 10);
    other.model_hashes = vec!["b".repeat(64)];
    let text = Manifest::resume(&dir, &other).unwrap_err().to_string();
    assert!(
        text.contains("model_hashes")
            && text.contains(common::MODEL_HASH)
            && text.contains(&"b".repeat(64)),
        "{text}"
    );

    let mut other = common::spec(30, 10);
    other.seed = 99;
    other.config["seed"] = serde_json::json!(7);
    let text = Manifest::resume(&dir, &other).unwrap_err().to_string();
    assert!(text.contains("seed") && text.contains("99"), "{text}");

    let text = Manifest::resume(&dir, &common::spec(30, 5))
        .unwrap_err()
        .to_string();
    assert!(text.contains("shard_size"), "{text}");
}

#[test]
fn verify_accepts_a_good_dataset_and_reports_strays() {
    let dir = common::scratch("verify_good");
    common::make_dataset(&dir, 20, 10, &[0, 1], true, false);
    fs::write(dir.join("shard-000005.mcap.tmp"), b"half a shard").unwrap();
    let r = verify(&dir).unwrap();
    assert!(r.is_ok() && r.is_complete(), "{r}");
    assert_eq!(r.samples_read, 20);
    assert_eq!(r.unfinished, vec!["shard-000005.mcap.tmp".to_string()]);
    assert!(
        r.to_string()
            .contains("shard-000005.mcap.tmp: unfinished, ignored")
    );
}

#[test]
fn verify_catches_a_flipped_byte() {
    let dir = common::scratch("verify_flip");
    common::make_dataset(&dir, 20, 10, &[0, 1], false, false);
    let p = dir.join("shard-000001.mcap");
    let mut bytes = fs::read(&p).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    fs::write(&p, &bytes).unwrap();
    let r = verify(&dir).unwrap();
    eprintln!("{r}");
    assert!(!r.is_ok());
    assert!(
        r.problems.iter().all(|p| p.file == "shard-000001.mcap"),
        "{r}"
    );
    assert!(
        r.problems.iter().any(|p| p.kind == ProblemKind::Sha256),
        "{r}"
    );
    assert!(
        r.to_string()
            .contains("shard-000001.mcap: sha256: expected"),
        "{r}"
    );
}

#[test]
fn verify_catches_a_truncated_shard() {
    let dir = common::scratch("verify_truncated");
    let m = common::make_dataset(&dir, 20, 10, &[0, 1], false, false);
    let p = dir.join("shard-000000.mcap");
    let bytes = fs::read(&p).unwrap();
    fs::write(&p, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let r = verify(&dir).unwrap();
    eprintln!("{r}");
    assert!(!r.is_ok());
    let kinds: Vec<ProblemKind> = r.problems.iter().map(|p| p.kind).collect();
    assert!(
        kinds.contains(&ProblemKind::Size) && kinds.contains(&ProblemKind::Unreadable),
        "{r}"
    );
    assert!(
        r.to_string().contains(&format!(
            "shard-000000.mcap: size in bytes: expected {}, got",
            m.shards[0].bytes
        )),
        "{r}"
    );
    // The reader fails on it too, naming the file.
    let err = Dataset::open(&dir)
        .unwrap()
        .samples(StatusFilter::All)
        .find_map(Result::err)
        .unwrap();
    assert!(err.to_string().contains("shard-000000.mcap"), "{err}");

    fs::remove_file(&p).unwrap();
    let r = verify(&dir).unwrap();
    assert!(
        r.problems
            .iter()
            .any(|p| p.kind == ProblemKind::MissingFile && p.file == "shard-000000.mcap"),
        "{r}"
    );
}

#[test]
fn merge_of_two_partial_datasets() {
    let a = common::scratch("merge_ok_a");
    let b = common::scratch("merge_ok_b");
    let out = common::scratch("merge_ok_out").join("merged");
    common::make_dataset(&a, 35, 10, &[0, 2], false, true);
    common::make_dataset(&b, 35, 10, &[1, 3], false, true);
    let r = merge(&[a.clone(), b.clone()], &out).unwrap();
    assert!(r.is_ok() && r.is_complete(), "{}", r.verify);
    assert_eq!((r.shards, r.samples), (4, 35));
    assert!(r.duplicates.is_empty() && r.missing.is_empty());
    let got: Vec<_> = Dataset::open(&out)
        .unwrap()
        .samples(StatusFilter::All)
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(got, common::samples(0..35, false, true));
    // The merged manifest equals one made in a single run.
    let single = common::scratch("merge_ok_single");
    common::make_dataset(&single, 35, 10, &[0, 1, 2, 3], false, true);
    assert_eq!(
        fs::read(out.join(MANIFEST_FILE)).unwrap(),
        fs::read(single.join(MANIFEST_FILE)).unwrap()
    );
    // Merging into an existing dataset is refused.
    assert!(matches!(
        merge(&[a, b], &out),
        Err(RecordingsError::ManifestExists { .. })
    ));
}

#[test]
fn merge_of_overlapping_datasets_reports_duplicates_and_gaps() {
    let a = common::scratch("merge_dup_a");
    let b = common::scratch("merge_dup_b");
    let out = common::scratch("merge_dup_out").join("merged");
    common::make_dataset(&a, 50, 10, &[0, 1], false, false);
    common::make_dataset(&b, 50, 10, &[1, 2], false, false);
    let r = merge(&[a.clone(), b.clone()], &out).unwrap();
    assert!(r.is_ok() && !r.is_complete());
    assert_eq!(r.duplicates.len(), 1);
    assert_eq!(r.duplicates[0].file, "shard-000001.mcap");
    assert_eq!(r.duplicates[0].indices, 10..20);
    assert_eq!(r.duplicates[0].inputs, vec![a.clone(), b.clone()]);
    assert_eq!(r.missing, vec![30..50]);
    assert_eq!(r.samples, 30);

    // The same shard with different contents is a conflict naming both files.
    let c = common::scratch("merge_dup_c");
    let mut m = Manifest::create(&c, common::spec(50, 10)).unwrap();
    let mut w = m.shard_writer(&c, 1).unwrap();
    for i in 10..20 {
        let mut s = common::sample(i, false, false);
        s.max_speed += 1.0;
        w.write(&s).unwrap();
    }
    let info = w.finish().unwrap();
    m.record_shard(&c, info).unwrap();
    let err = merge(&[a.clone(), c.clone()], &common::scratch("merge_dup_out2")).unwrap_err();
    assert!(matches!(err, RecordingsError::MergeConflict { .. }));
    let text = err.to_string();
    assert!(
        text.contains("shard-000001.mcap")
            && text.contains("merge_dup_a")
            && text.contains("merge_dup_c"),
        "{text}"
    );
}

#[test]
fn merge_refuses_mismatched_datasets() {
    let a = common::scratch("merge_bad_a");
    let b = common::scratch("merge_bad_b");
    common::make_dataset(&a, 20, 10, &[0], false, false);
    let mut spec = common::spec(20, 10);
    spec.config["camera"]["width_px"] = serde_json::json!(16);
    Manifest::create(&b, spec).unwrap();
    let err = merge(&[a.clone(), b.clone()], &common::scratch("merge_bad_out")).unwrap_err();
    let text = err.to_string();
    eprintln!("{text}");
    assert!(matches!(err, RecordingsError::MergeMismatch { .. }));
    let ha = Manifest::open(&a).unwrap().config_hash;
    let hb = Manifest::open(&b).unwrap().config_hash;
    assert!(
        text.contains("config_hash") && text.contains(&ha) && text.contains(&hb),
        "{text}"
    );

    let c = common::scratch("merge_bad_c");
    let mut spec = common::spec(20, 10);
    spec.seed = 8;
    Manifest::create(&c, spec).unwrap();
    let text = merge(&[a, c], &common::scratch("merge_bad_out2"))
        .unwrap_err()
        .to_string();
    assert!(
        text.contains("seed") && text.contains(" 7") && text.contains(" 8"),
        "{text}"
    );
}

fn tensor_info(header: &serde_json::Value, name: &str) -> (String, Vec<u64>, [u64; 2]) {
    let t = &header[name];
    let shape = t["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let off = t["data_offsets"].as_array().unwrap();
    (
        t["dtype"].as_str().unwrap().to_string(),
        shape,
        [off[0].as_u64().unwrap(), off[1].as_u64().unwrap()],
    )
}

#[test]
fn export_writes_a_valid_safetensors_file() {
    let dir = common::scratch("export_ds");
    common::make_dataset(&dir, 14, 7, &[0, 1], false, false);
    let out_dir = common::scratch("export_out");
    let samples = common::samples(0..14, false, false);

    for images in [ImageExport::None, ImageExport::Blob, ImageExport::PngFolder] {
        let out = out_dir.join(format!("{images:?}.safetensors"));
        let r = export_safetensors(
            &dir,
            &out,
            &ExportOptions {
                filter: StatusFilter::All,
                images,
            },
        )
        .unwrap();
        assert_eq!(r.samples, 14);
        let bytes = fs::read(&out).unwrap();
        assert_eq!(r.bytes, bytes.len() as u64);
        let (header, data_start) = read_safetensors_header(&out).unwrap();
        assert_eq!(data_start % 8, 0);
        let meta = &header["__metadata__"];
        assert_eq!(
            meta["manifest_sha256"].as_str().unwrap(),
            manifest_sha256(&dir).unwrap()
        );
        assert!(
            meta.as_object().unwrap().values().all(|v| v.is_string()),
            "metadata values are strings"
        );
        let tensors: serde_json::Value =
            serde_json::from_str(meta["tensors"].as_str().unwrap()).unwrap();
        assert!(tensors["command"].as_str().unwrap().contains("[N,32]"));

        // Offsets tile the data section exactly, sizes match dtype × shape.
        let mut spans: Vec<[u64; 2]> = Vec::new();
        for (name, _) in header
            .as_object()
            .unwrap()
            .iter()
            .filter(|(k, _)| *k != "__metadata__")
        {
            let (dtype, shape, off) = tensor_info(&header, name);
            let size = match dtype.as_str() {
                "U64" => 8,
                "F32" => 4,
                "U8" => 1,
                d => panic!("{d}"),
            };
            assert_eq!(
                off[1] - off[0],
                size * shape.iter().product::<u64>(),
                "{name}"
            );
            assert_eq!(off[0] % size, 0, "{name} aligned");
            spans.push(off);
        }
        spans.sort();
        assert_eq!(spans[0][0], 0);
        assert!(spans.windows(2).all(|w| w[0][1] == w[1][0]));
        assert_eq!(data_start + spans.last().unwrap()[1], bytes.len() as u64);

        let data = &bytes[data_start as usize..];
        let (_, shape, off) = tensor_info(&header, "command");
        assert_eq!(shape, vec![14, 32]);
        let c13_5 = f32::from_le_bytes(
            data[(off[0] + (13 * 32 + 5) * 4) as usize..][..4]
                .try_into()
                .unwrap(),
        );
        assert_eq!(c13_5, samples[13].command[5] as f32);
        let (_, shape, off) = tensor_info(&header, "index");
        assert_eq!(shape, vec![14]);
        assert_eq!(
            u64::from_le_bytes(data[(off[0] + 9 * 8) as usize..][..8].try_into().unwrap()),
            9
        );
        let (_, shape, _) = tensor_info(&header, "landmarks_px");
        assert_eq!(shape, vec![14, 70, 2]);
        let (_, _, off) = tensor_info(&header, "status");
        assert_eq!(data[(off[0] + 3) as usize], 1, "sample 3 diverged");

        match images {
            ImageExport::Blob => {
                let (_, _, offs) = tensor_info(&header, "image_offsets");
                let (_, _, blob) = tensor_info(&header, "image_bytes");
                let o = |i: u64| {
                    u64::from_le_bytes(data[(offs[0] + i * 8) as usize..][..8].try_into().unwrap())
                };
                let img2 = &data[(blob[0] + o(2)) as usize..(blob[0] + o(3)) as usize];
                assert_eq!(img2, &samples[2].image[..]);
                assert_eq!(o(3), o(4), "sample 3 has no image");
            }
            ImageExport::PngFolder => {
                let d = r.images_dir.unwrap();
                assert_eq!(
                    fs::read(d.join("0000000002.png")).unwrap(),
                    samples[2].image
                );
                assert!(!d.join("0000000003.png").exists());
            }
            ImageExport::None => assert!(header.get("image_bytes").is_none()),
        }
        assert!(!PathBuf::from(format!("{}.tmp", out.display())).exists());
    }

    // Filtered export; and with Python's safetensors where it is installed.
    let out = out_dir.join("ok.safetensors");
    let r = export_safetensors(
        &dir,
        &out,
        &ExportOptions {
            filter: StatusFilter::parse("ok").unwrap(),
            images: ImageExport::Blob,
        },
    )
    .unwrap();
    let n_ok = samples
        .iter()
        .filter(|s| s.status == facetwin_recordings::SampleStatus::Ok)
        .count() as u64;
    assert_eq!(r.samples, n_ok);
    // The `safetensors` crate (what burn and candle read with) parses our file, tensor by tensor.
    let bytes = fs::read(&out).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let command = st.tensor("command").unwrap();
    assert_eq!(command.dtype(), safetensors::Dtype::F32);
    assert_eq!(command.shape(), [n_ok as usize, 32]);
    let ok: Vec<_> = samples
        .iter()
        .filter(|s| s.status == facetwin_recordings::SampleStatus::Ok)
        .collect();
    let first: Vec<f32> = command.data()[..32 * 4]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    assert_eq!(
        first,
        ok[0].command.iter().map(|&v| v as f32).collect::<Vec<_>>()
    );
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    assert_eq!(
        meta.metadata()
            .as_ref()
            .and_then(|m| m.get("filter"))
            .map(String::as_str),
        Some("ok")
    );
    // Same dataset, same bytes (the header's keys are sorted).
    let again = out_dir.join("ok-again.safetensors");
    export_safetensors(
        &dir,
        &again,
        &ExportOptions {
            filter: StatusFilter::parse("ok").unwrap(),
            images: ImageExport::Blob,
        },
    )
    .unwrap();
    assert!(
        fs::read(&again).unwrap() == bytes,
        "the export is byte-deterministic"
    );
    let py = std::process::Command::new("python3")
        .args(["-c", "import sys, safetensors.numpy as s; t = s.load_file(sys.argv[1]); print(t['command'].shape, t['image_bytes'].shape[0] > 0)", out.to_str().unwrap()])
        .output();
    match py {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            assert!(text.contains(&format!("({n_ok}, 32) True")), "{text}");
        }
        _ => eprintln!("python3 with safetensors not available: skipped the Python load check"),
    }
}
