//! Shard writing and reading: round trips, determinism, the MCAP structure and its schemas.

mod common;

use std::collections::BTreeMap;
use std::fs;

use facetwin_recordings::codec::{Topic, sequence_of};
use facetwin_recordings::manifest::Manifest;
use facetwin_recordings::reader::{Dataset, StatusFilter};
use facetwin_recordings::shard::{METADATA_NAME, ShardWriter, write_shard};
use facetwin_recordings::{RecordingsError, SampleStatus};
use prost::Message as _;
use prost_types::field_descriptor_proto::Type;
use prost_types::{DescriptorProto, FileDescriptorSet};

#[test]
fn round_trip_with_and_without_depth_and_skin() {
    for (depth, skin) in [(false, false), (true, false), (false, true), (true, true)] {
        let dir = common::scratch(&format!("round_trip_{depth}_{skin}"));
        common::make_dataset(&dir, 23, 10, &[0, 1, 2], depth, skin);
        let ds = Dataset::open(&dir).unwrap();
        assert_eq!(ds.len(), 23);
        let got: Vec<_> = ds
            .samples(StatusFilter::All)
            .collect::<Result<_, _>>()
            .unwrap();
        let want = common::samples(0..23, depth, skin);
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(g, w, "sample {} (depth {depth}, skin {skin})", w.index);
        }
        // Safety samples keep what the safety layer did.
        assert!(
            got.iter()
                .any(|s| s.status == SampleStatus::Safety && s.safety_events.len() == 1)
        );
        // Diverged samples have no image, and still round-trip.
        assert!(
            got.iter()
                .any(|s| s.status == SampleStatus::Diverged && s.image.is_empty())
        );
    }
}

#[test]
fn status_filter_and_metadata_only_reader() {
    let dir = common::scratch("filter_meta");
    common::make_dataset(&dir, 30, 8, &[0, 1, 2, 3], true, true);
    let ds = Dataset::open(&dir).unwrap();
    let ok: Vec<_> = ds
        .samples(SampleStatus::Ok.into())
        .collect::<Result<_, _>>()
        .unwrap();
    let want: Vec<_> = common::samples(0..30, true, true)
        .into_iter()
        .filter(|s| s.status == SampleStatus::Ok)
        .collect();
    assert_eq!(ok, want);

    let metas: Vec<_> = ds
        .metadata(StatusFilter::All)
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(metas.len(), 30);
    for (m, mut w) in metas.into_iter().zip(common::samples(0..30, true, true)) {
        assert_eq!(m.has_image, !w.image.is_empty());
        assert!(m.has_depth && m.has_skin);
        w.image.clear();
        w.depth_m = None;
        w.skin_vertices_m = None;
        assert_eq!(m.sample, w);
    }
    let not_ok = ds
        .metadata(StatusFilter::parse("diverged,not_settled,safety").unwrap())
        .count();
    assert_eq!(not_ok, 30 - want.len());
}

#[test]
fn same_samples_give_identical_bytes() {
    let samples = common::samples(0..12, true, true);
    let m = Manifest::new(common::spec(12, 12)).unwrap();
    let a = common::scratch("identical_a");
    let b = common::scratch("identical_b");
    let ia = write_shard(&a, "shard-000000.mcap", 0, &m.shard_meta(), &samples).unwrap();
    let ib = write_shard(&b, "shard-000000.mcap", 0, &m.shard_meta(), &samples).unwrap();
    assert_eq!(ia, ib);
    let (ba, bb) = (
        fs::read(a.join(&ia.file)).unwrap(),
        fs::read(b.join(&ib.file)).unwrap(),
    );
    assert_eq!(ba, bb);
    assert_eq!(ia.bytes, ba.len() as u64);
    assert_eq!(ia.count, 12);
    assert_eq!(ia.counts.total(), 12);
    assert!(!a.join("shard-000000.mcap.tmp").exists());
}

#[test]
fn writer_refuses_bad_samples_and_abandons_tmp() {
    let dir = common::scratch("bad_samples");
    let m = Manifest::create(&dir, common::spec(10, 10)).unwrap();
    let mut w = m.shard_writer(&dir, 0).unwrap();
    assert!(dir.join("shard-000000.mcap.tmp").exists());
    let mut s = common::sample(0, false, false);
    s.command.pop();
    match w.write(&s) {
        Err(RecordingsError::BadSample {
            index: 0,
            expected,
            got,
            ..
        }) => assert_eq!((expected.as_str(), got.as_str()), ("32", "31")),
        other => panic!("expected BadSample, got {other:?}"),
    }
    let err = w
        .write(&common::sample(1, false, false))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("index") && err.contains("expected 0, got 1"),
        "{err}"
    );
    let mut s = common::sample(0, false, false);
    s.seed = 8;
    assert!(w.write(&s).unwrap_err().to_string().contains("seed"));
    drop(w);
    assert!(
        !dir.join("shard-000000.mcap.tmp").exists(),
        "an abandoned shard removes its .tmp"
    );
    assert!(!dir.join("shard-000000.mcap").exists());
}

fn messages_by_name(fds: &FileDescriptorSet) -> BTreeMap<String, DescriptorProto> {
    fn add(prefix: &str, d: &DescriptorProto, out: &mut BTreeMap<String, DescriptorProto>) {
        let name = format!("{prefix}.{}", d.name());
        for n in &d.nested_type {
            add(&name, n, out);
        }
        out.insert(name, d.clone());
    }
    let mut out = BTreeMap::new();
    for f in &fds.file {
        for d in &f.message_type {
            add(&format!(".{}", f.package()), d, &mut out);
        }
    }
    out
}

fn varint(data: &[u8], pos: &mut usize) -> u64 {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let b = data[*pos];
        *pos += 1;
        v |= u64::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return v;
        }
    }
    panic!("varint too long")
}

/// Walks protobuf bytes against a descriptor: every field number must be declared, with a
/// compatible wire type; sub-messages are walked recursively. Returns the field numbers seen.
fn walk(types: &BTreeMap<String, DescriptorProto>, type_name: &str, data: &[u8]) -> Vec<i32> {
    let d = types
        .get(type_name)
        .unwrap_or_else(|| panic!("{type_name} not in descriptor set"));
    let mut seen = Vec::new();
    let mut pos = 0;
    while pos < data.len() {
        let key = varint(data, &mut pos);
        let (number, wire) = ((key >> 3) as i32, key & 7);
        let f = d
            .field
            .iter()
            .find(|f| f.number() == number)
            .unwrap_or_else(|| panic!("{type_name}: field {number} not declared"));
        let scalar_wire = match f.r#type() {
            Type::Double | Type::Fixed64 | Type::Sfixed64 => 1,
            Type::Float | Type::Fixed32 | Type::Sfixed32 => 5,
            Type::String | Type::Bytes | Type::Message | Type::Group => 2,
            _ => 0,
        };
        let packed_ok =
            f.label() == prost_types::field_descriptor_proto::Label::Repeated && wire == 2;
        assert!(
            wire == scalar_wire || packed_ok,
            "{type_name}.{}: wire type {wire}, declared {:?}",
            f.name(),
            f.r#type()
        );
        match wire {
            0 => {
                varint(data, &mut pos);
            }
            1 => pos += 8,
            5 => pos += 4,
            2 => {
                let len = varint(data, &mut pos) as usize;
                let payload = &data[pos..pos + len];
                if f.r#type() == Type::Message {
                    walk(types, f.type_name(), payload);
                }
                pos += len;
            }
            _ => panic!("wire type {wire}"),
        }
        seen.push(number);
    }
    assert_eq!(pos, data.len());
    seen
}

#[test]
fn shard_is_standard_mcap_with_foxglove_schemas() {
    let dir = common::scratch("mcap_schemas");
    let m = common::make_dataset(&dir, 9, 9, &[0], true, true);
    let bytes = fs::read(dir.join(&m.shards[0].file)).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("shard has a summary section");

    let want: BTreeMap<&str, &str> = [
        ("/facetwin/sample", "facetwin.Sample"),
        ("/tf", "foxglove.FrameTransform"),
        ("/camera/calibration", "foxglove.CameraCalibration"),
        ("/camera/image", "foxglove.CompressedImage"),
        ("/camera/landmarks2d", "foxglove.ImageAnnotations"),
        ("/face/landmarks3d", "foxglove.PointCloud"),
        ("/camera/depth", "foxglove.RawImage"),
        ("/face/skin", "foxglove.PointCloud"),
    ]
    .into_iter()
    .collect();
    let got: BTreeMap<&str, &str> = summary
        .channels
        .values()
        .map(|c| {
            (
                c.topic.as_str(),
                c.schema.as_ref().map(|s| s.name.as_str()).unwrap_or(""),
            )
        })
        .collect();
    assert_eq!(got, want);
    for c in summary.channels.values() {
        assert_eq!(c.message_encoding, "protobuf");
        let s = c.schema.as_ref().unwrap();
        assert_eq!(s.encoding, "protobuf");
        // Every schema is a self-contained FileDescriptorSet: each dependency is in it.
        let fds = FileDescriptorSet::decode(&s.data[..]).unwrap();
        let names: Vec<&str> = fds.file.iter().map(|f| f.name()).collect();
        for f in &fds.file {
            for dep in &f.dependency {
                assert!(
                    names.contains(&dep.as_str()),
                    "{}: dependency {dep} missing",
                    s.name
                );
            }
        }
        assert!(
            messages_by_name(&fds).contains_key(&format!(".{}", s.name)),
            "{} not in its schema",
            s.name
        );
    }
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.channel_count, 8);
    assert_eq!(
        stats.schema_count, 7,
        "one schema per message type (PointCloud shared)"
    );
    assert!(stats.chunk_count >= 1);
    assert!(
        summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == "zstd")
    );

    // CompressedImage as in foxglove/CompressedImage.proto.
    let ci = summary
        .channels
        .values()
        .find(|c| c.topic == "/camera/image")
        .unwrap()
        .schema
        .clone()
        .unwrap();
    let fds = FileDescriptorSet::decode(&ci.data[..]).unwrap();
    let types = messages_by_name(&fds);
    let d = &types[".foxglove.CompressedImage"];
    let fields: BTreeMap<&str, (i32, Type)> = d
        .field
        .iter()
        .map(|f| (f.name(), (f.number(), f.r#type())))
        .collect();
    let expect: BTreeMap<&str, (i32, Type)> = [
        ("timestamp", (1, Type::Message)),
        ("data", (2, Type::Bytes)),
        ("format", (3, Type::String)),
        ("frame_id", (4, Type::String)),
    ]
    .into_iter()
    .collect();
    assert_eq!(fields, expect);
    assert_eq!(d.field[0].type_name(), ".google.protobuf.Timestamp");

    // The metadata record.
    assert_eq!(summary.metadata_indexes.len(), 1);
    let meta = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
    assert_eq!(meta.name, METADATA_NAME);
    assert_eq!(meta.metadata["dataset_id"], m.dataset_id);
    assert_eq!(meta.metadata["config_hash"], m.config_hash);
    assert_eq!(meta.metadata["model_hashes"], common::MODEL_HASH);

    // Every message decodes with its channel's schema; times and sequence numbers.
    let samples = common::samples(0..9, true, true);
    let mut per_topic: BTreeMap<String, u64> = BTreeMap::new();
    let mut current = 0u64;
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        let schema = msg.channel.schema.as_ref().unwrap();
        let fds = FileDescriptorSet::decode(&schema.data[..]).unwrap();
        let seen = walk(
            &messages_by_name(&fds),
            &format!(".{}", schema.name),
            &msg.data,
        );
        assert!(!seen.is_empty());
        if msg.channel.topic == Topic::Sample.name() {
            current = per_topic.get(Topic::Sample.name()).copied().unwrap_or(0);
        }
        let s = &samples[current as usize];
        assert_eq!(msg.log_time, s.time_ns);
        assert_eq!(msg.publish_time, s.time_ns);
        assert_eq!(msg.sequence, sequence_of(s.index));
        *per_topic.entry(msg.channel.topic.clone()).or_default() += 1;
    }
    let diverged = samples.iter().filter(|s| s.image.is_empty()).count() as u64;
    assert_eq!(per_topic["/facetwin/sample"], 9);
    assert_eq!(per_topic["/camera/image"], 9 - diverged);
    assert_eq!(per_topic["/face/skin"], 9);
}

#[test]
fn a_tmp_file_is_never_a_shard() {
    let dir = common::scratch("tmp_not_read");
    let m = common::make_dataset(&dir, 20, 10, &[0], false, false);
    // A killed writer leaves shard-000001.mcap.tmp behind.
    let w = ShardWriter::create(&dir, "shard-000001.mcap", 10, &m.shard_meta()).unwrap();
    std::mem::forget(w);
    assert!(dir.join("shard-000001.mcap.tmp").exists());
    let ds = Dataset::open(&dir).unwrap();
    assert_eq!(ds.samples(StatusFilter::All).count(), 10);
    assert_eq!(Manifest::open(&dir).unwrap().missing_shards(), vec![1]);
}
