//! The MCAP a run writes, read back with the `mcap` crate's reader.

use foxglove::Decode;
use foxglove::messages::{CameraCalibration, FrameTransforms, RawImage, SceneUpdate};
use parallax_record::topics;
use parallax_scene::Scene;
use parallax_sim::{Outcome, RunOptions, run};
use std::collections::BTreeMap;

#[test]
fn recording_has_every_topic_per_frame() {
    let scene = Scene::from_file("scenes/box_ahead_10ms.toml").unwrap();
    let dir = std::env::temp_dir().join(format!("parallax-rec-{}", std::process::id()));
    let path = dir.join("run.mcap");
    let summary = run(&scene, &RunOptions { record: Some(path.clone()), ..Default::default() }, |_| {}).unwrap();
    assert_eq!(summary.recording.as_deref(), Some(path.as_path()));
    assert!(!dir.join("run.partial.mcap").exists(), "the partial file was renamed");
    let bytes = std::fs::read(&path).unwrap();

    let mut count: BTreeMap<String, u64> = BTreeMap::new();
    let mut last_time = BTreeMap::new();
    let (w, h) = (scene.rig.width, scene.rig.height);
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        *count.entry(topic.clone()).or_default() += 1;
        // One clock: simulation time, never wall-clock (which would be ~1.7e18 ns).
        assert!(m.log_time < 10_000_000_000, "{topic}: log time {} is not simulation time", m.log_time);
        assert!(m.log_time >= *last_time.get(&topic).unwrap_or(&0), "{topic} goes back in time");
        last_time.insert(topic.clone(), m.log_time);
        let schema = m.channel.schema.as_ref().expect("every channel has a schema");
        match topic.as_str() {
            t if t.contains("image") || t.contains("_gt") || t == topics::OBSTACLE_MASK => {
                assert_eq!(schema.name, "foxglove.RawImage");
                let img = RawImage::decode(&m.data[..]).unwrap();
                assert_eq!((img.width, img.height), (w, h), "{t}");
                let bpp = match img.encoding.as_str() {
                    "rgb8" => 3,
                    "32FC1" => 4,
                    "16UC1" => 2,
                    "mono8" => 1,
                    e => panic!("{t}: unexpected encoding {e}"),
                };
                assert_eq!(img.step, w * bpp);
                assert_eq!(img.data.len() as u32, w * h * bpp, "{t}");
            }
            t if t.ends_with("calibration") => {
                let c = CameraCalibration::decode(&m.data[..]).unwrap();
                let tx = if t == topics::RIGHT_CALIBRATION { -c.p[0] * scene.rig.baseline } else { 0.0 };
                assert!((c.p[3] - tx).abs() < 1e-3, "{t}: P[3] = {} vs {tx}", c.p[3]);
                assert_eq!(c.k[0], scene.rig.focal());
            }
            topics::TF => assert_eq!(FrameTransforms::decode(&m.data[..]).unwrap().transforms.len(), 3),
            topics::SCENE => assert_eq!(SceneUpdate::decode(&m.data[..]).unwrap().entities.len(), 1),
            _ => {
                assert_eq!(m.channel.message_encoding, "json");
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                assert!(v["time"].is_number(), "{topic}: {v}");
            }
        }
    }
    for t in topics::PER_FRAME {
        assert_eq!(count.get(t).copied(), Some(summary.frames), "{t}");
    }
    assert!(matches!(summary.outcome, Outcome::Collided { .. }));
    assert_eq!(count.get(topics::COLLISION).copied(), Some(1));

    let summary_section = mcap::Summary::read(&bytes).unwrap().expect("a finished file has a summary");
    let names: Vec<_> = summary_section.metadata_indexes.iter().map(|m| m.name.clone()).collect();
    assert_eq!(names, ["scene", "run_summary"]);
    let _ = std::fs::remove_dir_all(dir);
}
