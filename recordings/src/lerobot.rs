//! Export of a dataset as a **LeRobot v3.0** dataset, the layout `lerobot.datasets.LeRobotDataset`
//! reads (`LeRobotDataset("facetwin/NAME", root=OUT)`), so policies trained with LeRobot use a twin
//! dataset as they are.
//!
//! ```text
//! OUT/meta/info.json                               codebase_version "v3.0", robot_type, fps, features, splits
//! OUT/meta/stats.json                              min, max, mean, std, count per feature (images per channel, in [0, 1])
//! OUT/meta/tasks.parquet                           one task (the sampling strategy in words), pandas index "task"
//! OUT/meta/episodes/chunk-000/file-000.parquet     one row per episode: length, where its frames are
//! OUT/data/chunk-000/file-000.parquet              one row per frame (a new file past 100 MB, at an episode's end)
//! ```
//!
//! **Frames** (`index` is the frame's position in the export, `sample_index` the twin sample it is):
//!
//! | feature | dtype | shape | content |
//! |---|---|---|---|
//! | `action` | float32 | \[32\] | the normalised command, actuator table order (names: actuator names) |
//! | `observation.state` | float32 | \[32\] | actuator positions reached, m or rad |
//! | `observation.images.face` | image | \[H, W, 3\] | the camera image as stored (PNG, or JPEG under randomisation); a black PNG where a diverged sample has none |
//! | `observation.landmarks_px` | float32 | \[70, 2\] | 68 iBUG landmarks + 2 pupils, image pixels (x right, y down) |
//! | `observation.landmarks_world_m` | float32 | \[70, 3\] | the same in the world frame, metres |
//! | `observation.landmarks_visible` | bool | \[70\] | visibility |
//! | `observation.status` | int64 | \[1\] | 0 ok, 1 diverged, 2 not settled, 3 safety |
//! | `sample_index` | int64 | \[1\] | the twin sample's global index (MCAP shards) |
//! | `timestamp`, `frame_index`, `episode_index`, `index`, `task_index` | | \[1\] | LeRobot's own columns |
//!
//! **Episodes** are the dataset's shards: each shard starts from the reset neutral face (`generate`). With
//! `--strategy trajectory` a shard is one continuous trajectory observed every `trajectory_dt_secs`, so
//! `fps` is `1 / trajectory_dt_secs` and `timestamp` the time since the shard's start. The other strategies
//! settle every sample independently; their `fps` is a nominal 10 (frames are poses, not a motion).
//!
//! Images are stored in the parquet (dtype `image`, HF `datasets` `Image` struct `{bytes, path}`), not as
//! video: frames of independent poses do not compress as a video does, and the PNG bytes stay exactly the
//! twin's. Parquet files are written with the `parquet`/`arrow` crates (zstd), deterministic: the same
//! dataset gives the same bytes. The export is written to `OUT.tmp` and renamed into place.

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{BinaryBuilder, BooleanBuilder, Float32Builder, StringBuilder};
use arrow_array::{
    ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Int64Array, ListArray, RecordBatch,
    StringArray, StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use serde_json::{Value, json};

use crate::error::{RecordingsError, Result};
use crate::fsutil;
use crate::reader::{Dataset, StatusFilter};
use crate::sample::Sample;

/// LeRobot's dataset format version this module writes.
pub const CODEBASE_VERSION: &str = "v3.0";
/// A data file is closed after the episode that takes it past this size (LeRobot's default).
const DATA_FILE_BYTES: u64 = 100 << 20;
/// Frames of independent settled poses have no real rate; LeRobot needs one.
const NOMINAL_FPS: f64 = 10.0;
const ACTUATORS: usize = facetwin_mjcf::actuators::ACTUATOR_COUNT;
const LANDMARKS: usize = facetwin_mjcf::landmarks::LANDMARK_COUNT;

/// What [`export_lerobot`] exports.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LeRobotOptions {
    pub filter: StatusFilter,
    /// `robot_type` in `info.json`.
    pub robot_type: String,
}

impl Default for LeRobotOptions {
    fn default() -> Self {
        Self {
            filter: StatusFilter::All,
            robot_type: "pengrui_face".into(),
        }
    }
}

/// What [`export_lerobot`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct LeRobotReport {
    pub dir: PathBuf,
    pub episodes: u64,
    pub frames: u64,
    pub data_files: u64,
    pub bytes: u64,
    pub fps: f64,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> RecordingsError + '_ {
    move |e| RecordingsError::io(path, e)
}

fn pq_err(path: &Path) -> impl FnOnce(parquet::errors::ParquetError) -> RecordingsError + '_ {
    move |e| RecordingsError::Corrupt {
        path: path.to_path_buf(),
        what: format!("parquet: {e}"),
    }
}

fn arrow_err(e: arrow_schema::ArrowError) -> RecordingsError {
    RecordingsError::Invalid {
        what: format!("arrow: {e}"),
    }
}

/// `chunk-CCC/file-FFF` for the `k`-th file of a kind (1000 files per chunk, as LeRobot).
fn chunk_file(k: u64) -> (u64, u64) {
    (k / 1000, k % 1000)
}

fn chunk_path(root: &Path, kind: &str, k: u64) -> PathBuf {
    let (c, f) = chunk_file(k);
    root.join(kind)
        .join(format!("chunk-{c:03}"))
        .join(format!("file-{f:03}.parquet"))
}

/// Running min, max, sum and sum of squares per element of a feature.
#[derive(Clone, Debug)]
struct Stats {
    min: Vec<f64>,
    max: Vec<f64>,
    sum: Vec<f64>,
    sum2: Vec<f64>,
    count: u64,
}

impl Stats {
    fn new(n: usize) -> Self {
        Self {
            min: vec![f64::INFINITY; n],
            max: vec![f64::NEG_INFINITY; n],
            sum: vec![0.0; n],
            sum2: vec![0.0; n],
            count: 0,
        }
    }

    fn push(&mut self, values: impl Iterator<Item = f64>) {
        for (k, v) in values.enumerate().take(self.sum.len()) {
            self.min[k] = self.min[k].min(v);
            self.max[k] = self.max[k].max(v);
            self.sum[k] += v;
            self.sum2[k] += v * v;
        }
        self.count += 1;
    }

    /// Per-channel statistics of an RGB image in [0, 1]: one observation per pixel and channel.
    fn push_image(&mut self, rgb: &[u8]) {
        let mut sum = [0.0f64; 3];
        let mut sum2 = [0.0f64; 3];
        for px in rgb.chunks_exact(3) {
            for c in 0..3 {
                let v = f64::from(px[c]) / 255.0;
                self.min[c] = self.min[c].min(v);
                self.max[c] = self.max[c].max(v);
                sum[c] += v;
                sum2[c] += v * v;
            }
        }
        let n = (rgb.len() / 3).max(1) as f64;
        for c in 0..3 {
            // Per-image means, so that every image weighs the same (as LeRobot's own statistics).
            self.sum[c] += sum[c] / n;
            self.sum2[c] += sum2[c] / n;
        }
        self.count += 1;
    }

    /// `{min, max, mean, std, count}` with each value in `shape` (nested lists), as LeRobot's stats.json.
    fn to_json(&self, shape: &[usize]) -> Value {
        let n = self.count.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = self
            .sum2
            .iter()
            .zip(&mean)
            .map(|(s2, m)| (s2 / n - m * m).max(0.0).sqrt())
            .collect();
        let finite = |v: &[f64]| -> Vec<f64> {
            v.iter()
                .map(|x| if x.is_finite() { *x } else { 0.0 })
                .collect()
        };
        json!({
            "min": nest(&finite(&self.min), shape),
            "max": nest(&finite(&self.max), shape),
            "mean": nest(&mean, shape),
            "std": nest(&std, shape),
            "count": [self.count],
        })
    }
}

/// `values` (row-major) as nested JSON lists of `shape`.
fn nest(values: &[f64], shape: &[usize]) -> Value {
    match shape {
        [] | [_] => json!(values),
        [_, rest @ ..] => {
            let step: usize = rest.iter().product::<usize>().max(1);
            Value::Array(values.chunks(step).map(|c| nest(c, rest)).collect())
        }
    }
}

/// The frame columns of one episode, built up sample by sample.
struct EpisodeRows {
    image: Vec<Vec<u8>>,
    action: Vec<f32>,
    state: Vec<f32>,
    landmarks_px: Vec<f32>,
    landmarks_world_m: Vec<f32>,
    landmarks_visible: Vec<bool>,
    status: Vec<i64>,
    sample_index: Vec<i64>,
}

impl EpisodeRows {
    fn new() -> Self {
        Self {
            image: Vec::new(),
            action: Vec::new(),
            state: Vec::new(),
            landmarks_px: Vec::new(),
            landmarks_world_m: Vec::new(),
            landmarks_visible: Vec::new(),
            status: Vec::new(),
            sample_index: Vec::new(),
        }
    }

    fn len(&self) -> usize {
        self.status.len()
    }
}

fn f32_list(values: Vec<f32>, inner: &[i32]) -> Result<ArrayRef> {
    let mut arr: ArrayRef = Arc::new(Float32Array::from(values));
    for &n in inner.iter().rev() {
        let field = Arc::new(Field::new("item", arr.data_type().clone(), false));
        arr = Arc::new(FixedSizeListArray::try_new(field, n, arr, None).map_err(arrow_err)?);
    }
    Ok(arr)
}

fn list_type(item: DataType, inner: &[i32]) -> DataType {
    let mut t = item;
    for &n in inner.iter().rev() {
        t = DataType::FixedSizeList(Arc::new(Field::new("item", t, false)), n);
    }
    t
}

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

fn frame_schema() -> Arc<Schema> {
    let a = ACTUATORS as i32;
    let l = LANDMARKS as i32;
    Arc::new(Schema::new(vec![
        Field::new(
            "observation.images.face",
            DataType::Struct(image_fields()),
            true,
        ),
        Field::new("action", list_type(DataType::Float32, &[a]), false),
        Field::new(
            "observation.state",
            list_type(DataType::Float32, &[a]),
            false,
        ),
        Field::new(
            "observation.landmarks_px",
            list_type(DataType::Float32, &[l, 2]),
            false,
        ),
        Field::new(
            "observation.landmarks_world_m",
            list_type(DataType::Float32, &[l, 3]),
            false,
        ),
        Field::new(
            "observation.landmarks_visible",
            list_type(DataType::Boolean, &[l]),
            false,
        ),
        Field::new("observation.status", DataType::Int64, false),
        Field::new("sample_index", DataType::Int64, false),
        Field::new("timestamp", DataType::Float32, false),
        Field::new("frame_index", DataType::Int64, false),
        Field::new("episode_index", DataType::Int64, false),
        Field::new("index", DataType::Int64, false),
        Field::new("task_index", DataType::Int64, false),
    ]))
}

fn frame_batch(rows: EpisodeRows, episode: i64, first_frame: i64, fps: f64) -> Result<RecordBatch> {
    let n = rows.len();
    let mut bytes = BinaryBuilder::new();
    let mut paths = StringBuilder::new();
    for img in &rows.image {
        bytes.append_value(img);
        paths.append_null();
    }
    let image = StructArray::try_new(
        image_fields(),
        vec![
            Arc::new(bytes.finish()) as ArrayRef,
            Arc::new(paths.finish()),
        ],
        None,
    )
    .map_err(arrow_err)?;
    let mut vis = BooleanBuilder::new();
    vis.append_slice(&rows.landmarks_visible);
    let vis: BooleanArray = vis.finish();
    let vis = FixedSizeListArray::try_new(
        Arc::new(Field::new("item", DataType::Boolean, false)),
        LANDMARKS as i32,
        Arc::new(vis),
        None,
    )
    .map_err(arrow_err)?;
    let frame: Vec<i64> = (0..n as i64).collect();
    let mut ts = Float32Builder::new();
    for f in &frame {
        ts.append_value((*f as f64 / fps) as f32);
    }
    let columns: Vec<ArrayRef> = vec![
        Arc::new(image),
        f32_list(rows.action, &[ACTUATORS as i32])?,
        f32_list(rows.state, &[ACTUATORS as i32])?,
        f32_list(rows.landmarks_px, &[LANDMARKS as i32, 2])?,
        f32_list(rows.landmarks_world_m, &[LANDMARKS as i32, 3])?,
        Arc::new(vis),
        Arc::new(Int64Array::from(rows.status)),
        Arc::new(Int64Array::from(rows.sample_index)),
        Arc::new(ts.finish()),
        Arc::new(Int64Array::from(frame.clone())),
        Arc::new(Int64Array::from(vec![episode; n])),
        Arc::new(Int64Array::from(
            frame.iter().map(|f| first_frame + f).collect::<Vec<_>>(),
        )),
        Arc::new(Int64Array::from(vec![0i64; n])),
    ];
    RecordBatch::try_new(frame_schema(), columns).map_err(arrow_err)
}

fn writer_props() -> Result<WriterProperties> {
    let level = ZstdLevel::try_new(3).map_err(|e| RecordingsError::Invalid {
        what: format!("zstd level: {e}"),
    })?;
    Ok(WriterProperties::builder()
        .set_compression(Compression::ZSTD(level))
        .set_created_by("facetwin".into())
        .build())
}

/// Writes one record batch as a whole parquet file (with optional schema metadata).
fn write_parquet(path: &Path, batch: &RecordBatch) -> Result<()> {
    if let Some(dir) = path.parent() {
        fs::create_dir_all(dir).map_err(io_err(dir))?;
    }
    let f = File::create(path).map_err(io_err(path))?;
    let mut w =
        ArrowWriter::try_new(f, batch.schema(), Some(writer_props()?)).map_err(pq_err(path))?;
    w.write(batch).map_err(pq_err(path))?;
    w.close().map_err(pq_err(path))?;
    Ok(())
}

/// A black PNG of `width × height`, for frames without an image (LeRobot's image column has no nulls).
fn black_png(width: u32, height: u32) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, width.max(1), height.max(1));
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| RecordingsError::Invalid {
        what: format!("png: {e}"),
    })?;
    w.write_image_data(&vec![
        0u8;
        width.max(1) as usize * height.max(1) as usize * 3
    ])
    .map_err(|e| RecordingsError::Invalid {
        what: format!("png: {e}"),
    })?;
    drop(w);
    Ok(out)
}

/// Decodes a stored PNG or JPEG image to RGB bytes (for the image statistics).
fn decode_rgb(bytes: &[u8], index: u64) -> Result<Vec<u8>> {
    crate::image_decode::decode_rgb(bytes)
        .map(|px| px.data)
        .map_err(|e| RecordingsError::BadSample {
            index,
            what: "image",
            expected: "a PNG or JPEG file".into(),
            got: e.to_string(),
        })
}

/// The strategy and rate of the dataset from its generator config.
fn rate_and_task(config: &Value) -> (f64, String) {
    let sampler = &config["sampler"];
    let strategy = sampler["strategy"]
        .as_str()
        .unwrap_or("uniform")
        .to_string();
    let dt = sampler["trajectory_dt_secs"]
        .as_f64()
        .filter(|d| d.is_finite() && *d > 0.0);
    match (strategy.as_str(), dt) {
        ("trajectory", Some(dt)) => (
            1.0 / dt,
            "follow a trajectory of random facial commands through the stepper profile".into(),
        ),
        _ => (
            NOMINAL_FPS,
            format!("settle the face at a random facial command ({strategy})"),
        ),
    }
}

fn features_json(width: u32, height: u32) -> Value {
    let names: Vec<&str> = facetwin_mjcf::actuators::ACTUATORS
        .iter()
        .map(|a| a.name)
        .collect();
    let scalar = |dtype: &str| json!({"dtype": dtype, "shape": [1], "names": null});
    json!({
        "action": {"dtype": "float32", "shape": [ACTUATORS], "names": names},
        "observation.state": {"dtype": "float32", "shape": [ACTUATORS], "names": names},
        "observation.images.face": {
            "dtype": "image",
            "shape": [height, width, 3],
            "names": ["height", "width", "channels"],
        },
        "observation.landmarks_px": {"dtype": "float32", "shape": [LANDMARKS, 2], "names": ["landmark", "xy_px"]},
        "observation.landmarks_world_m": {"dtype": "float32", "shape": [LANDMARKS, 3], "names": ["landmark", "xyz_m"]},
        "observation.landmarks_visible": {"dtype": "bool", "shape": [LANDMARKS], "names": null},
        "observation.status": scalar("int64"),
        "sample_index": scalar("int64"),
        "timestamp": {"dtype": "float32", "shape": [1], "names": null},
        "frame_index": scalar("int64"),
        "episode_index": scalar("int64"),
        "index": scalar("int64"),
        "task_index": scalar("int64"),
    })
}

fn tasks_batch(task: &str) -> Result<RecordBatch> {
    // pandas reads the "task" column back as the index (`tasks.iloc[i].name` is the task string).
    let pandas = json!({
        "index_columns": ["task"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null},
        ],
        "attributes": {},
        "creator": {"library": "facetwin", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.3",
    });
    let schema = Schema::new(vec![
        Field::new("task_index", DataType::Int64, false),
        Field::new("task", DataType::Utf8, false),
    ])
    .with_metadata(
        [("pandas".to_string(), pandas.to_string())]
            .into_iter()
            .collect(),
    );
    RecordBatch::try_new(
        Arc::new(schema),
        vec![
            Arc::new(Int64Array::from(vec![0i64])),
            Arc::new(StringArray::from(vec![task])),
        ],
    )
    .map_err(arrow_err)
}

/// One row of `meta/episodes`.
struct EpisodeInfo {
    length: i64,
    data_file: u64,
    from: i64,
}

fn episodes_batch(episodes: &[EpisodeInfo], task: &str) -> Result<RecordBatch> {
    let i64s = |f: &dyn Fn(usize, &EpisodeInfo) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from(
            episodes
                .iter()
                .enumerate()
                .map(|(k, e)| f(k, e))
                .collect::<Vec<_>>(),
        ))
    };
    let mut tasks = arrow_array::builder::ListBuilder::new(StringBuilder::new());
    for _ in episodes {
        tasks.values().append_value(task);
        tasks.append(true);
    }
    let tasks: ListArray = tasks.finish();
    let columns: Vec<(&str, ArrayRef)> = vec![
        ("episode_index", i64s(&|k, _| k as i64)),
        ("tasks", Arc::new(tasks)),
        ("length", i64s(&|_, e| e.length)),
        (
            "data/chunk_index",
            i64s(&|_, e| chunk_file(e.data_file).0 as i64),
        ),
        (
            "data/file_index",
            i64s(&|_, e| chunk_file(e.data_file).1 as i64),
        ),
        ("dataset_from_index", i64s(&|_, e| e.from)),
        ("dataset_to_index", i64s(&|_, e| e.from + e.length)),
        ("meta/episodes/chunk_index", i64s(&|_, _| 0)),
        ("meta/episodes/file_index", i64s(&|_, _| 0)),
    ];
    let schema = Schema::new(
        columns
            .iter()
            .map(|(name, a)| Field::new(*name, a.data_type().clone(), true))
            .collect::<Vec<_>>(),
    );
    RecordBatch::try_new(
        Arc::new(schema),
        columns.into_iter().map(|(_, a)| a).collect(),
    )
    .map_err(arrow_err)
}

fn dir_bytes(dir: &Path) -> u64 {
    let Ok(rd) = fs::read_dir(dir) else { return 0 };
    rd.flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => dir_bytes(&e.path()),
            _ => e.metadata().map(|m| m.len()).unwrap_or(0),
        })
        .sum()
}

/// Exports the dataset in `dataset_dir` to the LeRobot v3.0 folder `out`. An existing export at `out`
/// (a folder with `meta/info.json`) is replaced; any other existing path is an error. `progress` is called
/// with the number of samples done.
pub fn export_lerobot(
    dataset_dir: &Path,
    out: &Path,
    opts: &LeRobotOptions,
    mut progress: impl FnMut(u64),
) -> Result<LeRobotReport> {
    if out.exists() && !out.join("meta").join("info.json").is_file() {
        return Err(RecordingsError::Invalid {
            what: format!(
                "{}: exists and is not a LeRobot export; choose another --out",
                out.display()
            ),
        });
    }
    let ds = Dataset::open(dataset_dir)?;
    let manifest = ds.manifest().clone();
    let (fps, task) = rate_and_task(&manifest.config);
    let tmp = PathBuf::from(format!("{}{}", out.display(), fsutil::TMP_SUFFIX));
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
    }
    fs::create_dir_all(tmp.join("meta")).map_err(io_err(&tmp))?;

    let mut stats: BTreeMap<&str, (Stats, Vec<usize>)> = BTreeMap::new();
    for (name, n, shape) in [
        ("action", ACTUATORS, vec![ACTUATORS]),
        ("observation.state", ACTUATORS, vec![ACTUATORS]),
        (
            "observation.landmarks_px",
            LANDMARKS * 2,
            vec![LANDMARKS, 2],
        ),
        (
            "observation.landmarks_world_m",
            LANDMARKS * 3,
            vec![LANDMARKS, 3],
        ),
        ("observation.landmarks_visible", LANDMARKS, vec![LANDMARKS]),
        ("observation.status", 1, vec![1]),
        ("sample_index", 1, vec![1]),
        ("timestamp", 1, vec![1]),
        ("frame_index", 1, vec![1]),
        ("episode_index", 1, vec![1]),
        ("index", 1, vec![1]),
        ("task_index", 1, vec![1]),
        ("observation.images.face", 3, vec![3, 1, 1]),
    ] {
        stats.insert(name, (Stats::new(n), shape));
    }
    let mut push = |name: &str, values: &mut dyn Iterator<Item = f64>| {
        if let Some((s, _)) = stats.get_mut(name) {
            s.push(values);
        }
    };

    let mut episodes: Vec<EpisodeInfo> = Vec::new();
    let mut rows = EpisodeRows::new();
    let mut current_shard: Option<u64> = None;
    let mut frames: i64 = 0;
    let mut data_file: u64 = 0;
    let mut writer: Option<ArrowWriter<File>> = None;
    let mut size: Option<(u32, u32)> = None;
    let mut black: Option<Vec<u8>> = None;
    let mut image_stats = Stats::new(3);

    let flush = |rows: EpisodeRows,
                 episodes: &mut Vec<EpisodeInfo>,
                 writer: &mut Option<ArrowWriter<File>>,
                 data_file: &mut u64,
                 frames: &mut i64|
     -> Result<()> {
        let length = rows.len() as i64;
        if length == 0 {
            return Ok(());
        }
        let path = chunk_path(&tmp, "data", *data_file);
        if writer.is_none() {
            if let Some(dir) = path.parent() {
                fs::create_dir_all(dir).map_err(io_err(dir))?;
            }
            let f = File::create(&path).map_err(io_err(&path))?;
            *writer = Some(
                ArrowWriter::try_new(f, frame_schema(), Some(writer_props()?))
                    .map_err(pq_err(&path))?,
            );
        }
        let batch = frame_batch(rows, episodes.len() as i64, *frames, fps)?;
        if let Some(w) = writer.as_mut() {
            w.write(&batch).map_err(pq_err(&path))?;
            w.flush().map_err(pq_err(&path))?;
        }
        episodes.push(EpisodeInfo {
            length,
            data_file: *data_file,
            from: *frames,
        });
        *frames += length;
        if writer
            .as_ref()
            .is_some_and(|w| w.bytes_written() as u64 >= DATA_FILE_BYTES)
        {
            if let Some(w) = writer.take() {
                w.close().map_err(pq_err(&path))?;
            }
            *data_file += 1;
        }
        Ok(())
    };

    let mut done = 0u64;
    for s in ds.samples(opts.filter.clone()) {
        let s: Sample = s?;
        s.validate()?;
        let shard = s.index / manifest.shard_size.max(1);
        if current_shard != Some(shard) {
            let full = std::mem::replace(&mut rows, EpisodeRows::new());
            flush(
                full,
                &mut episodes,
                &mut writer,
                &mut data_file,
                &mut frames,
            )?;
            current_shard = Some(shard);
        }
        let (w, h) = (s.camera.width_px, s.camera.height_px);
        match size {
            None => size = Some((w, h)),
            Some(wh) if wh != (w, h) => {
                return Err(RecordingsError::BadSample {
                    index: s.index,
                    what: "image size",
                    expected: format!("{}x{} (the first sample's)", wh.0, wh.1),
                    got: format!("{w}x{h}"),
                });
            }
            _ => {}
        }
        let image = if s.image.is_empty() {
            if black.is_none() {
                black = Some(black_png(w, h)?);
            }
            black.clone().unwrap_or_default()
        } else {
            s.image.clone()
        };
        image_stats.push_image(&decode_rgb(&image, s.index)?);
        let frame = rows.len() as f64;
        let global = (frames as usize + rows.len()) as f64;
        push("action", &mut s.command.iter().copied());
        push("observation.state", &mut s.positions_si.iter().copied());
        push(
            "observation.landmarks_px",
            &mut s.landmarks_px.iter().flatten().copied(),
        );
        push(
            "observation.landmarks_world_m",
            &mut s.landmarks_world_m.iter().flatten().copied(),
        );
        push(
            "observation.landmarks_visible",
            &mut s.landmarks_visible.iter().map(|&v| f64::from(u8::from(v))),
        );
        push(
            "observation.status",
            &mut std::iter::once(f64::from(s.status.code())),
        );
        push("sample_index", &mut std::iter::once(s.index as f64));
        push(
            "timestamp",
            &mut std::iter::once(f64::from((frame / fps) as f32)),
        );
        push("frame_index", &mut std::iter::once(frame));
        push("episode_index", &mut std::iter::once(episodes.len() as f64));
        push("index", &mut std::iter::once(global));
        push("task_index", &mut std::iter::once(0.0));
        rows.image.push(image);
        rows.action.extend(s.command.iter().map(|&v| v as f32));
        rows.state.extend(s.positions_si.iter().map(|&v| v as f32));
        rows.landmarks_px
            .extend(s.landmarks_px.iter().flatten().map(|&v| v as f32));
        rows.landmarks_world_m
            .extend(s.landmarks_world_m.iter().flatten().map(|&v| v as f32));
        rows.landmarks_visible
            .extend(s.landmarks_visible.iter().copied());
        rows.status.push(i64::from(s.status.code()));
        rows.sample_index.push(s.index as i64);
        done += 1;
        progress(done);
    }
    flush(
        rows,
        &mut episodes,
        &mut writer,
        &mut data_file,
        &mut frames,
    )?;
    let data_files = if let Some(w) = writer.take() {
        let path = chunk_path(&tmp, "data", data_file);
        w.close().map_err(pq_err(&path))?;
        data_file + 1
    } else {
        data_file
    };
    if frames == 0 {
        fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
        return Err(RecordingsError::Invalid {
            what: format!(
                "{}: no sample passes the status filter; nothing to export",
                dataset_dir.display()
            ),
        });
    }
    if let Some(entry) = stats.get_mut("observation.images.face") {
        entry.0 = image_stats;
    }

    write_parquet(
        &tmp.join("meta").join("tasks.parquet"),
        &tasks_batch(&task)?,
    )?;
    write_parquet(
        &chunk_path(&tmp.join("meta"), "episodes", 0),
        &episodes_batch(&episodes, &task)?,
    )?;
    let (w, h) = size.unwrap_or((0, 0));
    let fps_json = if fps.fract() == 0.0 {
        json!(fps as u64)
    } else {
        json!(fps)
    };
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": opts.robot_type,
        "total_episodes": episodes.len(),
        "total_frames": frames,
        "total_tasks": 1,
        "chunks_size": 1000,
        "data_files_size_in_mb": DATA_FILE_BYTES >> 20,
        "video_files_size_in_mb": 200,
        "fps": fps_json,
        "splits": {"train": format!("0:{}", episodes.len())},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": null,
        "features": features_json(w, h),
        "facetwin": {
            "dataset_id": manifest.dataset_id,
            "config_hash": manifest.config_hash,
            "seed": manifest.seed,
            "status_filter": format!("{:?}", opts.filter),
            "status_codes": "0=ok,1=diverged,2=not_settled,3=safety",
        },
    });
    let stats_json: serde_json::Map<String, Value> = stats
        .iter()
        .map(|(name, (s, shape))| (name.to_string(), s.to_json(shape)))
        .collect();
    for (name, value) in [
        ("info.json", info),
        ("stats.json", Value::Object(stats_json)),
    ] {
        let p = tmp.join("meta").join(name);
        let text = serde_json::to_string_pretty(&value).map_err(|e| RecordingsError::Json {
            path: p.clone(),
            source: e,
        })?;
        fs::write(&p, text).map_err(io_err(&p))?;
    }
    if out.exists() {
        fs::remove_dir_all(out).map_err(io_err(out))?;
    }
    fs::rename(&tmp, out).map_err(io_err(out))?;
    fsutil::fsync_dir(&fsutil::parent_dir(out))?;
    Ok(LeRobotReport {
        dir: out.to_path_buf(),
        episodes: episodes.len() as u64,
        frames: frames as u64,
        data_files,
        bytes: dir_bytes(out),
        fps,
    })
}
