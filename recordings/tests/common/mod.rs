//! Shared test helpers: deterministic random samples and scratch folders.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use facetwin_recordings::manifest::DatasetSpec;
use facetwin_recordings::{CameraIntrinsics, Sample, SampleStatus};

pub const MODEL_HASH: &str = "a3f1c0ffee0000000000000000000000000000000000000000000000000000aa";
pub const SEED: u64 = 7;

/// splitmix64: enough randomness for tests, no dependency.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }
    pub fn u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }
}

/// A random but valid sample `index` (depends only on `index` and the flags).
pub fn sample(index: u64, with_depth: bool, with_skin: bool) -> Sample {
    let mut r = Rng::new(index.wrapping_mul(0x1234_5678_9abc_def1) ^ 0x5eed);
    let status = match index % 7 {
        3 => SampleStatus::Diverged,
        5 => SampleStatus::NotSettled,
        6 => SampleStatus::Safety,
        _ => SampleStatus::Ok,
    };
    let (w, h) = (8u32, 6u32);
    let image: Vec<u8> = if status == SampleStatus::Diverged {
        Vec::new()
    } else {
        let mut v = b"\x89PNG\r\n\x1a\n".to_vec();
        v.extend((0..200 + (r.u64() % 300)).map(|_| r.u64() as u8));
        v
    };
    let mut randomisation = BTreeMap::new();
    if index.is_multiple_of(2) {
        randomisation.insert("light_intensity".to_string(), r.range(0.5, 1.5));
        randomisation.insert("camera_yaw_rad".to_string(), r.range(-0.1, 0.1));
    }
    Sample {
        seed: SEED,
        index,
        time_ns: 1_000_000_000 + index * 40_000_000,
        status,
        settle_steps: (r.u64() % 2000) as u32,
        max_speed: r.range(0.0, 0.01),
        command: (0..32).map(|_| r.f64()).collect(),
        positions_si: (0..32).map(|_| r.range(-0.5, 0.5)).collect(),
        positions_steps: (0..32).map(|_| (r.u64() % 8192) as i32 - 4096).collect(),
        image,
        image_format: "png".to_string(),
        camera: CameraIntrinsics {
            width_px: w,
            height_px: h,
            fx_px: 600.5,
            fy_px: 601.25,
            cx_px: 3.5,
            cy_px: 2.5,
        },
        world_from_camera_translation_m: [0.01, -0.02, 0.45],
        world_from_camera_rotation_xyzw: [0.0, 1.0, 0.0, 0.0],
        landmarks_px: (0..70)
            .map(|_| [r.range(0.0, w as f64), r.range(0.0, h as f64)])
            .collect(),
        landmarks_world_m: (0..70)
            .map(|_| [r.range(-0.1, 0.1), r.range(-0.1, 0.1), r.range(0.0, 0.1)])
            .collect(),
        landmarks_visible: (0..70).map(|_| !r.u64().is_multiple_of(5)).collect(),
        skin_vertices_m: with_skin.then(|| {
            (0..50)
                .map(|_| [r.f64() as f32, r.f64() as f32, r.f64() as f32])
                .collect()
        }),
        depth_m: with_depth.then(|| (0..w * h).map(|_| r.range(0.3, 0.6) as f32).collect()),
        randomisation,
        model_hash: MODEL_HASH.to_string(),
        safety_events: if status == SampleStatus::Safety {
            vec![format!("stall at {index}.000 s: neck_yaw stuck")]
        } else {
            vec![]
        },
    }
}

pub fn samples(range: std::ops::Range<u64>, with_depth: bool, with_skin: bool) -> Vec<Sample> {
    range.map(|i| sample(i, with_depth, with_skin)).collect()
}

/// A fresh, empty scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("facetwin-recordings-tests")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

pub fn spec(total: u64, shard_size: u64) -> DatasetSpec {
    DatasetSpec {
        config: serde_json::json!({
            "camera": { "width_px": 8, "height_px": 6 },
            "sampler": { "kind": "uniform", "settle_max_steps": 4000 },
            "count": total,
            "seed": SEED,
        }),
        seed: SEED,
        model_hashes: vec![MODEL_HASH.to_string()],
        total_samples: total,
        shard_size,
    }
}

/// Creates a dataset in `dir` and writes the listed shards (samples from [`sample`]).
pub fn make_dataset(
    dir: &std::path::Path,
    total: u64,
    shard_size: u64,
    shards: &[u64],
    depth: bool,
    skin: bool,
) -> facetwin_recordings::manifest::Manifest {
    use facetwin_recordings::manifest::Manifest;
    let mut m = Manifest::create(dir, spec(total, shard_size)).unwrap();
    for &k in shards {
        let mut w = m.shard_writer(dir, k).unwrap();
        for i in m.shard_range(k) {
            w.write(&sample(i, depth, skin)).unwrap();
        }
        let info = w.finish().unwrap();
        m.record_shard(dir, info).unwrap();
    }
    m
}
