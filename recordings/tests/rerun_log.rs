//! Rerun logging: synthetic samples to an `.rrd` file, read back with the SDK's own decoder.
#![cfg(feature = "rerun")]

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufReader;
use std::path::{Path, PathBuf};

use facetwin_mjcf::{ACTUATOR_COUNT, ACTUATORS};
use facetwin_recordings::rerun_log::{
    ImitationFrame, RerunLogger, RerunSink, TIMELINE_FRAME, TIMELINE_SAMPLE, TIMELINE_SIM_TIME,
};
use facetwin_recordings::{CameraIntrinsics, RecordingsError, Sample, SampleStatus};
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};

const W: u32 = 8;
const H: u32 = 6;

/// A scratch folder per test, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let dir =
            std::env::temp_dir().join(format!("facetwin-rerun-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn tiny_png() -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, W, H);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().unwrap();
        let data: Vec<u8> = (0..W * H * 3).map(|i| (i * 7 % 256) as u8).collect();
        w.write_image_data(&data).unwrap();
    }
    out
}

/// A unit quad in the y-z plane: 4 vertices, 2 triangles.
const FACES: [[u32; 3]; 2] = [[0, 1, 2], [0, 2, 3]];

fn quad(z_offset_m: f32) -> Vec<[f32; 3]> {
    vec![
        [0.1, 0.0, z_offset_m],
        [0.1, 0.05, z_offset_m],
        [0.1, 0.05, 0.05 + z_offset_m],
        [0.1, 0.0, 0.05 + z_offset_m],
    ]
}

fn sample(index: u64, status: SampleStatus) -> Sample {
    let n = 70;
    let diverged = status == SampleStatus::Diverged;
    Sample {
        seed: 7,
        index,
        time_ns: 1_000_000 + index * 250_000_000,
        status,
        settle_steps: 100 + index as u32,
        max_speed: 1e-4,
        command: (0..ACTUATOR_COUNT)
            .map(|i| (i as f64 + index as f64) / 64.0)
            .collect(),
        positions_si: if diverged {
            vec![f64::NAN; ACTUATOR_COUNT]
        } else {
            vec![0.001 * index as f64; ACTUATOR_COUNT]
        },
        positions_steps: vec![index as i32; ACTUATOR_COUNT],
        image: if diverged { Vec::new() } else { tiny_png() },
        image_format: "png".into(),
        camera: CameraIntrinsics {
            width_px: W,
            height_px: H,
            fx_px: 10.0,
            fy_px: 10.0,
            cx_px: 4.0,
            cy_px: 3.0,
        },
        world_from_camera_translation_m: [0.5, 0.0, 0.05],
        // Camera looking along -x (z_cam = -x_world), x_cam = y_world, y_cam = -z_world.
        world_from_camera_rotation_xyzw: [0.5, -0.5, 0.5, -0.5],
        landmarks_px: if diverged {
            Vec::new()
        } else {
            (0..n).map(|i| [i as f64 % 8.0, i as f64 % 6.0]).collect()
        },
        landmarks_world_m: if diverged {
            Vec::new()
        } else {
            (0..n).map(|i| [0.1, 0.001 * i as f64, 0.0]).collect()
        },
        landmarks_visible: if diverged {
            Vec::new()
        } else {
            (0..n).map(|i| i % 3 != 0).collect()
        },
        skin_vertices_m: if diverged {
            None
        } else {
            Some(quad(0.001 * index as f32))
        },
        depth_m: if index == 2 {
            Some((0..W * H).map(|i| 0.4 + 0.001 * i as f32).collect())
        } else {
            None
        },
        randomisation: BTreeMap::from([(
            "skin.stiffness_scale".to_string(),
            1.0 + 0.1 * index as f64,
        )]),
        model_hash: "ab".repeat(32),
        safety_events: vec![],
    }
}

/// What the file holds for one entity.
#[derive(Default, Debug)]
struct EntityInfo {
    static_components: BTreeSet<String>,
    temporal_components: BTreeSet<String>,
    temporal_rows: usize,
    timelines: BTreeSet<String>,
    sample_times: BTreeSet<i64>,
    sim_times: BTreeSet<i64>,
    frame_times: BTreeSet<i64>,
}

fn read_rrd(path: &Path) -> BTreeMap<String, EntityInfo> {
    let file = std::fs::File::open(path).unwrap();
    let mut out: BTreeMap<String, EntityInfo> = BTreeMap::new();
    for msg in DecoderApp::decode_eager(BufReader::new(file)).unwrap() {
        let LogMsg::ArrowMsg(_, arrow) = msg.unwrap() else {
            continue;
        };
        let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
        let entity = chunk
            .entity_path()
            .to_string()
            .trim_start_matches('/')
            .to_string();
        let info = out.entry(entity).or_default();
        let components = chunk
            .component_descriptors()
            .map(|d| d.component.to_string());
        if chunk.is_static() {
            info.static_components.extend(components);
            continue;
        }
        info.temporal_components.extend(components);
        info.temporal_rows += chunk.num_rows();
        for (name, column) in chunk.timelines() {
            info.timelines.insert(name.to_string());
            if name.as_str() == TIMELINE_SAMPLE {
                info.sample_times.extend(column.times_raw());
            }
            if name.as_str() == TIMELINE_SIM_TIME {
                info.sim_times.extend(column.times_raw());
            }
            if name.as_str() == TIMELINE_FRAME {
                info.frame_times.extend(column.times_raw());
            }
        }
    }
    out
}

fn has(info: &EntityInfo, component: &str) -> bool {
    info.temporal_components.contains(component)
}

#[test]
fn samples_to_rrd_read_back_with_layout_and_timelines() {
    let dir = Scratch::new("layout");
    let rrd = dir.0.join("run.rrd");
    let logger =
        RerunLogger::new("facetwin_test", "layout-7", &RerunSink::File(rrd.clone())).unwrap();
    logger.log_static(&FACES, &[]).unwrap();
    let samples = [
        sample(0, SampleStatus::Ok),
        sample(1, SampleStatus::NotSettled),
        sample(2, SampleStatus::Ok),
        sample(3, SampleStatus::Diverged),
    ];
    for s in &samples {
        logger.log_sample(s).unwrap();
    }
    logger.flush().unwrap();
    drop(logger);

    assert!(std::fs::metadata(&rrd).unwrap().len() > 0);
    let entities = read_rrd(&rrd);
    let get = |p: &str| {
        entities
            .get(p)
            .unwrap_or_else(|| panic!("entity {p} missing; have {:?}", entities.keys()))
    };

    // Static data.
    assert!(
        get("readme")
            .static_components
            .contains("TextDocument:text")
    );
    assert!(
        get("actuators")
            .static_components
            .contains("TextDocument:text")
    );
    assert!(
        get("world")
            .static_components
            .contains("ViewCoordinates:xyz")
    );
    assert!(
        get("world")
            .static_components
            .contains("AnnotationContext:context")
    );
    assert!(
        get("world/skin")
            .static_components
            .contains("Mesh3D:triangle_indices")
    );
    assert!(
        get("positions/jaw_open")
            .static_components
            .contains("SeriesLines:names")
    );

    // Per-sample data, at the expected entities.
    assert!(has(get("world/camera"), "Transform3D:translation"));
    assert!(has(get("world/camera"), "Transform3D:quaternion"));
    assert!(has(get("world/camera"), "Pinhole:image_from_camera"));
    assert!(has(get("world/camera"), "Pinhole:resolution"));
    assert!(has(get("world/camera/image"), "EncodedImage:blob"));
    assert!(has(get("world/camera/image"), "EncodedImage:media_type"));
    assert!(has(
        get("world/camera/image/landmarks"),
        "Points2D:positions"
    ));
    assert!(has(
        get("world/camera/image/landmarks"),
        "Points2D:keypoint_ids"
    ));
    assert!(has(get("world/landmarks"), "Points3D:positions"));
    assert!(has(get("world/skin"), "Mesh3D:vertex_positions"));
    assert!(has(get("world/skin"), "Mesh3D:vertex_normals"));
    assert!(has(get("world/camera/depth"), "DepthImage:buffer"));
    assert!(has(get("world/camera/depth"), "DepthImage:meter"));
    assert!(has(get("status"), "TextLog:text"));
    assert!(has(get("status"), "TextLog:level"));
    for p in [
        "status/code",
        "settle/steps",
        "settle/max_speed_si_per_s",
        "randomisation/skin.stiffness_scale",
    ] {
        assert!(has(get(p), "Scalars:scalars"), "{p}");
    }
    for a in ACTUATORS.iter() {
        for root in ["commands", "positions"] {
            let info = get(&format!("{root}/{}", a.name));
            assert!(has(info, "Scalars:scalars"));
            assert_eq!(
                info.temporal_rows,
                samples.len(),
                "{root}/{}: one row per sample",
                a.name
            );
        }
    }

    // The diverged sample (3) cleared its image, landmarks and skin; the others had none.
    for p in [
        "world/camera/image",
        "world/camera/image/landmarks",
        "world/landmarks",
        "world/skin",
    ] {
        assert!(has(get(p), "Clear:is_recursive"), "{p} not cleared");
    }

    // Timelines: every temporal chunk is on `sample` and `sim_time` and on nothing else (no
    // wall-clock `log_time`, no `log_tick`); the times are the samples'.
    let want_samples: BTreeSet<i64> = samples.iter().map(|s| s.index as i64).collect();
    let want_sim: BTreeSet<i64> = samples.iter().map(|s| s.time_ns as i64).collect();
    for (path, info) in &entities {
        // The blueprint's own entities (viewport, views, panels) live on its `blueprint` timeline.
        if info.temporal_rows == 0 || info.timelines.contains("blueprint") {
            continue;
        }
        let expected: BTreeSet<String> = [TIMELINE_SAMPLE, TIMELINE_SIM_TIME]
            .map(String::from)
            .into();
        assert_eq!(info.timelines, expected, "{path}");
        assert!(
            info.sample_times.is_subset(&want_samples),
            "{path}: {:?}",
            info.sample_times
        );
        assert!(
            info.sim_times.is_subset(&want_sim),
            "{path}: {:?}",
            info.sim_times
        );
    }
    assert_eq!(get("status").sample_times, want_samples);
    assert_eq!(get("status").sim_times, want_sim);
    assert_eq!(get("commands/jaw_open").sample_times, want_samples);
    // Before the first depth image there is nothing to clear (no empty depth entity in datasets without).
    assert_eq!(
        get("world/camera/depth").sample_times,
        want_samples
            .iter()
            .copied()
            .filter(|&i| i >= 2)
            .collect::<BTreeSet<i64>>(),
        "depth at 2, cleared at 3"
    );
}

#[test]
fn diverged_sample_logs_status_and_commands() {
    let dir = Scratch::new("diverged");
    let rrd = dir.0.join("diverged.rrd");
    let logger =
        RerunLogger::new("facetwin_test", "diverged", &RerunSink::File(rrd.clone())).unwrap();
    // No log_static: a diverged sample has no skin, so it needs no topology.
    logger
        .log_sample(&sample(5, SampleStatus::Diverged))
        .unwrap();
    logger.flush().unwrap();
    drop(logger);

    let entities = read_rrd(&rrd);
    let status = &entities["status"];
    assert!(has(status, "TextLog:text"));
    assert_eq!(status.sample_times, BTreeSet::from([5]));
    assert!(has(&entities["commands/jaw_open"], "Scalars:scalars"));
    assert!(has(&entities["positions/jaw_open"], "Scalars:scalars"));
    let image = &entities["world/camera/image"];
    assert!(
        !has(image, "EncodedImage:blob"),
        "a diverged sample has no image"
    );
    assert!(has(image, "Clear:is_recursive"));
}

#[test]
fn malformed_samples_are_rejected() {
    let dir = Scratch::new("bad");
    let logger = RerunLogger::new(
        "facetwin_test",
        "bad",
        &RerunSink::File(dir.0.join("bad.rrd")),
    )
    .unwrap();

    let mut s = sample(0, SampleStatus::Ok);
    s.command.pop();
    assert!(matches!(
        logger.log_sample(&s),
        Err(RecordingsError::BadSample {
            what: "command",
            ..
        })
    ));

    // Skin vertices before the topology was logged.
    let s = sample(0, SampleStatus::Ok);
    assert!(matches!(
        logger.log_sample(&s),
        Err(RecordingsError::BadSample {
            what: "skin faces",
            ..
        })
    ));

    logger.log_static(&FACES, &[]).unwrap();
    let mut s = sample(0, SampleStatus::Ok);
    s.image_format = "bmp".into();
    assert!(matches!(
        logger.log_sample(&s),
        Err(RecordingsError::BadSample {
            what: "image_format",
            ..
        })
    ));

    let mut s = sample(2, SampleStatus::Ok);
    s.depth_m.as_mut().unwrap().pop();
    assert!(matches!(
        logger.log_sample(&s),
        Err(RecordingsError::BadSample {
            what: "depth_m",
            ..
        })
    ));

    let mut s = sample(0, SampleStatus::Ok);
    s.skin_vertices_m.as_mut().unwrap().truncate(3);
    assert!(matches!(
        logger.log_sample(&s),
        Err(RecordingsError::BadSample {
            what: "skin_vertices_m",
            ..
        })
    ));

    let mut s = sample(0, SampleStatus::Ok);
    s.landmarks_visible.pop();
    assert!(matches!(
        logger.log_sample(&s),
        Err(RecordingsError::BadSample { .. })
    ));

    // A well-formed one still goes through after the rejections.
    logger.log_sample(&sample(1, SampleStatus::Ok)).unwrap();
    logger.flush().unwrap();
}

#[test]
fn bad_sink_arguments_are_errors() {
    let dir = Scratch::new("sink");
    let missing = dir.0.join("no/such/folder/x.rrd");
    assert!(matches!(
        RerunLogger::new("facetwin_test", "x", &RerunSink::File(missing)),
        Err(RecordingsError::Rerun(_))
    ));
    let not_a_url = RerunSink::Connect("not a url".into());
    assert!(matches!(
        RerunLogger::new("facetwin_test", "x", &not_a_url),
        Err(RecordingsError::Rerun(_))
    ));
}

/// A gRPC sink connects lazily: `new` succeeds, the flush reports the missing viewer (after the
/// SDK's connect timeout, about 5 s) instead of blocking forever.
#[test]
fn connect_to_no_viewer_fails_on_flush() {
    let sink = RerunSink::Connect("rerun+http://127.0.0.1:1/proxy".into());
    let logger = RerunLogger::new("facetwin_test", "nobody", &sink).unwrap();
    logger
        .log_sample(&sample(3, SampleStatus::Diverged))
        .unwrap();
    assert!(matches!(logger.flush(), Err(RecordingsError::Rerun(_))));
}

/// `facetwin imitate --rerun`: every frame's input, twin face, expression, commands and
/// positions, on the `frame` and `sim_time` timelines only.
#[test]
fn imitation_frames_to_rrd_read_back_on_frame_and_sim_time() {
    let dir = Scratch::new("imitation");
    let rrd = dir.0.join("imitate.rrd");
    let logger =
        RerunLogger::new("facetwin_test", "imitate", &RerunSink::File(rrd.clone())).unwrap();
    let names: Vec<String> = vec!["AU1".into(), "AU12".into(), "jaw_rad".into()];
    logger.log_imitation_static(&names).unwrap();
    let png = tiny_png();
    let rgb = vec![128u8; (W * H * 3) as usize];
    let command: Vec<f64> = (0..ACTUATOR_COUNT).map(|i| i as f64 / 32.0).collect();
    let positions = vec![0.001; ACTUATOR_COUNT];
    for k in 0..3u64 {
        let expression = [0.1 * k as f64, 0.2, 0.05];
        let frame = ImitationFrame {
            frame: k,
            time_secs: 0.0333 * (k + 1) as f64,
            input_png: &png,
            twin_rgb: Some((&rgb, W, H)),
            expression: &expression,
            command: &command,
            positions_si: &positions,
        };
        logger.log_imitation_frame(&frame).unwrap();
    }
    // A reading of the wrong length is refused before anything is logged.
    let short = [0.0; 2];
    let frame = ImitationFrame {
        frame: 3,
        time_secs: 0.2,
        input_png: &png,
        twin_rgb: None,
        expression: &short,
        command: &command,
        positions_si: &[],
    };
    assert!(matches!(
        logger.log_imitation_frame(&frame),
        Err(RecordingsError::BadSample {
            what: "expression",
            ..
        })
    ));
    let bad_rgb = vec![0u8; 5];
    let frame = ImitationFrame {
        frame: 3,
        time_secs: 0.2,
        input_png: &png,
        twin_rgb: Some((&bad_rgb, W, H)),
        expression: &[0.0; 3],
        command: &command,
        positions_si: &[],
    };
    assert!(matches!(
        logger.log_imitation_frame(&frame),
        Err(RecordingsError::BadSample {
            what: "twin_rgb",
            ..
        })
    ));
    logger.flush().unwrap();
    drop(logger);

    let entities = read_rrd(&rrd);
    let get = |p: &str| {
        entities
            .get(p)
            .unwrap_or_else(|| panic!("entity {p} missing; have {:?}", entities.keys()))
    };
    assert!(has(get("input/image"), "EncodedImage:blob"));
    assert!(has(get("twin/image"), "Image:buffer"));
    assert!(
        get("expression/AU12")
            .static_components
            .contains("SeriesLines:names")
    );
    let frames: BTreeSet<i64> = [0, 1, 2].into();
    for p in [
        "input/image",
        "twin/image",
        "expression/AU1",
        "expression/jaw_rad",
        "commands/jaw_open",
        "positions/neck_yaw",
    ] {
        let info = get(p);
        assert_eq!(info.frame_times, frames, "{p}: one row per frame");
        let expected: BTreeSet<String> =
            [TIMELINE_FRAME, TIMELINE_SIM_TIME].map(String::from).into();
        assert_eq!(info.timelines, expected, "{p}: no wall-clock timeline");
    }
    assert_eq!(
        get("commands/jaw_open").sim_times,
        [33_300_000, 66_600_000, 99_900_000].into()
    );
}
