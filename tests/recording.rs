//! The MCAP a run writes, read back with the `mcap` crate's reader.

use foxglove::Decode;
use foxglove::messages::{CameraCalibration, FrameTransforms, PoseInFrame, RawImage, SceneUpdate};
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
            // ROS conventions: world → base_link per frame, the rig's optical frames once on
            // /tf_static; the robot's pose; the robot drawn in the scene.
            topics::TF => {
                let tf = FrameTransforms::decode(&m.data[..]).unwrap();
                let pairs: Vec<_> =
                    tf.transforms.iter().map(|t| (t.parent_frame_id.as_str(), t.child_frame_id.as_str())).collect();
                assert_eq!(pairs, [("world", "base_link")]);
            }
            topics::TF_STATIC => {
                assert_eq!(m.log_time, 0);
                let tf = FrameTransforms::decode(&m.data[..]).unwrap();
                let children: Vec<_> =
                    tf.transforms.iter().map(|t| (t.parent_frame_id.as_str(), t.child_frame_id.as_str())).collect();
                assert_eq!(
                    children,
                    [("base_link", "camera_left_optical_frame"), ("base_link", "camera_right_optical_frame")]
                );
                let dy = tf.transforms[0].translation.unwrap().y - tf.transforms[1].translation.unwrap().y;
                assert!((dy - scene.rig.baseline).abs() < 1e-6, "the left eye a baseline left of the right: {dy}");
            }
            topics::ROBOT_POSE => {
                let p = PoseInFrame::decode(&m.data[..]).unwrap();
                assert_eq!(p.frame_id, "world");
                assert!(p.pose.unwrap().position.unwrap().x >= 0.0);
            }
            topics::SCENE => {
                let ids: Vec<_> =
                    SceneUpdate::decode(&m.data[..]).unwrap().entities.into_iter().map(|e| e.id).collect();
                assert_eq!(ids, ["robot", "box"]);
            }
            _ => {
                // JSON messages carry a real JSON Schema, and each message meets it.
                assert_eq!(m.channel.message_encoding, "json");
                assert_eq!(schema.encoding, "jsonschema");
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                assert!(v["time"].is_number(), "{topic}: {v}");
                let s: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
                assert!(s["properties"]["time"].is_object(), "{topic}: {s}");
                let validator = jsonschema::validator_for(&s).unwrap();
                if let Err(e) = validator.validate(&v) {
                    panic!("{topic}: {e}\n{v}");
                }
                let text = String::from_utf8_lossy(&m.data);
                assert!(!text.contains("\"Ok\"") && !text.contains("\"Err\""), "{topic}: no Rust enums leak: {text}");
            }
        }
    }
    for t in topics::PER_FRAME {
        assert_eq!(count.get(t).copied(), Some(summary.frames), "{t}");
    }
    assert_eq!(count.get(topics::TF_STATIC).copied(), Some(1));
    assert!(matches!(summary.outcome, Outcome::Collided { .. }));
    assert_eq!(count.get(topics::COLLISION).copied(), Some(1));

    let summary_section = mcap::Summary::read(&bytes).unwrap().expect("a finished file has a summary");
    let names: Vec<_> = summary_section.metadata_indexes.iter().map(|m| m.name.clone()).collect();
    assert_eq!(names, ["scene", "run_summary"]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_foxglove_layout_names_only_what_a_recording_holds() {
    // docs/foxglove-layout.json (Foxglove / Lichtblick: Layouts → Import from file): every topic
    // it shows is one the recorder writes, every plotted field is a field of that topic's
    // message, and every panel it places is configured (and the other way round).
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string("docs/foxglove-layout.json").unwrap()).unwrap();
    let written: Vec<&str> =
        topics::PER_FRAME.iter().copied().chain([topics::TF_STATIC, topics::COLLISION, topics::CAUSE]).collect();
    let config = layout["configById"].as_object().unwrap();
    let mut shown = vec![];
    for (id, panel) in config {
        for key in ["imageTopic", "calibrationTopic"] {
            shown.extend(panel["imageMode"][key].as_str().map(|t| (id, t.to_owned(), None)));
        }
        shown.extend(panel["topicPath"].as_str().map(|t| (id, t.to_owned(), None)));
        for t in panel["topics"].as_object().into_iter().flat_map(|t| t.keys()) {
            shown.push((id, t.clone(), None));
        }
        for p in panel["paths"].as_array().into_iter().flatten() {
            let (topic, field) = p["value"].as_str().unwrap().split_once('.').unwrap();
            shown.push((id, topic.to_owned(), Some(field.to_owned())));
        }
    }
    assert!(shown.len() >= 8, "{shown:?}");
    let robot_schema = serde_json::to_value(schemars::schema_for!(parallax_record::messages::Robot)).unwrap();
    for (id, topic, field) in &shown {
        assert!(written.contains(&topic.as_str()), "{id}: {topic} is not recorded");
        if let Some(f) = field {
            assert_eq!(topic, topics::ROBOT, "{id}: plots read /robot/state");
            assert!(robot_schema["properties"].get(f).is_some(), "{id}: /robot/state has no field {f}");
        }
    }
    fn panels(node: &serde_json::Value, out: &mut Vec<String>) {
        match node {
            serde_json::Value::String(id) => out.push(id.clone()),
            n => ["first", "second"].iter().for_each(|k| panels(&n[k], out)),
        }
    }
    let mut placed = vec![];
    panels(&layout["layout"], &mut placed);
    placed.sort();
    let mut configured: Vec<String> = config.keys().cloned().collect();
    configured.sort();
    assert_eq!(placed, configured);
}
