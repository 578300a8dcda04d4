//! The learned segmenter in the loop: panoptic quality on held-out rendered scenes, and the
//! recording saying which segmenter ran.

use parallax_dataset::{Family, evaluate};
use parallax_render::Backend;
use parallax_sim::{RunOptions, SegmenterChoice, run};

fn learned() -> SegmenterChoice {
    "learned".parse().unwrap()
}

#[test]
fn panoptic_quality_on_held_out_scenes_is_above_a_floor() {
    let mut seg = learned().build().unwrap();
    // Family seed 2 is held out: the shipped model was trained on seeds 1, 3 and 5.
    let e =
        evaluate(&Family::default(), 2, 40, seg.as_mut(), &Default::default(), Backend::Auto, None, |_| {}).unwrap();
    let q = e.pq.overall();
    println!("PQ {:.3} SQ {:.3} RQ {:.3} on 40 held-out scenes", q.pq, q.sq, q.rq);
    assert!(q.pq > PQ_FLOOR, "PQ {:.3}", q.pq);
    assert!(e.mask_segmenter.recall().unwrap() > 0.5 && e.mask_segmenter.precision().unwrap() > 0.5);
}

/// The target; the shipped model measures 0.853 on these 40 scenes and 0.809 on all
/// 300 (see models/README.md).
const PQ_FLOOR: f64 = 0.80;

#[test]
fn recording_names_the_segmenter_and_its_time() {
    let scene = parallax_scene::Scene::from_file("scenes/box_ahead_10ms.toml").unwrap();
    let path = std::env::temp_dir().join(format!("parallax-learned-{}.mcap", std::process::id()));
    let s = run(
        &scene,
        &RunOptions { record: Some(path.clone()), segmenter: Some(learned()), ..Default::default() },
        |_| {},
    )
    .unwrap();
    assert_eq!(s.segmenter, "learned:panoptic.onnx");
    let bytes = std::fs::read(&path).unwrap();
    let mut n = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == parallax_record::topics::DETECTIONS {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            assert_eq!(v["segmenter"], "learned:panoptic.onnx");
            assert!(v["segment_s"].as_f64().unwrap() > 0.0);
            n += 1;
        }
    }
    assert_eq!(n, s.frames);
    let _ = std::fs::remove_file(path);
}
