//! The learned segmenter in the loop: panoptic quality on held-out rendered scenes, and the
//! recording saying which segmenter ran.

use parallax_dataset::{Family, evaluate};
use parallax_render::Backend;
use parallax_sim::{RunOptions, SegmenterChoice, run};

fn learned() -> SegmenterChoice {
    "learned".parse().unwrap()
}

#[test]
fn panoptic_quality_on_the_full_held_out_set_is_above_a_floor() {
    let mut seg = learned().build().unwrap();
    // Family seed 2 is held out: the shipped model was trained on seeds 1, 3 and 5. All 300
    // scenes of the model card's figure, not a friendlier subset.
    let e = evaluate(&Family::default(), 2, HELD_OUT, seg.as_mut(), &Default::default(), Backend::Auto, None, |_| {})
        .unwrap();
    let q = e.pq.overall();
    let (r, p) = (e.mask_segmenter.recall().unwrap(), e.mask_segmenter.precision().unwrap());
    println!(
        "PQ {:.3} SQ {:.3} RQ {:.3} on {HELD_OUT} held-out scenes; obstacle mask recall {r:.3} precision {p:.3}",
        q.pq, q.sq, q.rq
    );
    assert!(q.pq >= PQ_FLOOR, "PQ {:.3}", q.pq);
    assert!(r >= MASK_RECALL_FLOOR && p >= MASK_PRECISION_FLOOR, "obstacle mask recall {r:.3} precision {p:.3}");
}

/// The model card's held-out set (models/README.md).
const HELD_OUT: u64 = 300;
/// The target; the shipped model measures 0.809 on the 300 held-out scenes.
const PQ_FLOOR: f64 = 0.80;
/// Measured 0.739 and 0.971 on the same 300 scenes.
const MASK_RECALL_FLOOR: f64 = 0.72;
const MASK_PRECISION_FLOOR: f64 = 0.96;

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
