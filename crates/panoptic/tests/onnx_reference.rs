//! The shipped ONNX model through `ort` gives what Python's onnxruntime gave on the same
//! input (fixture written by tools/make_panoptic_fixture.py).

use parallax_panoptic::{HeadOutputs, LearnedSegmenter, PanopticError};
use parallax_types::{CameraImage, Intrinsics, Segmenter, StereoFrame};
use std::path::Path;

fn model() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(parallax_panoptic::DEFAULT_MODEL)
}

fn fixture_frame() -> StereoFrame {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let img = image::open(dir.join("panoptic_input.png")).unwrap().to_rgb8();
    let (w, h) = img.dimensions();
    let intrinsics = Intrinsics { width: w, height: h, fx: 277.0, fy: 277.0, cx: 159.5, cy: 119.5, doffs: 0.0 };
    let left = CameraImage { rgb: img.into_raw(), ..Default::default() };
    StereoFrame {
        time: 0.0,
        intrinsics,
        baseline: 0.12,
        left_pose: Default::default(),
        lens: Default::default(),
        left,
        right: CameraImage::default(),
    }
}

#[test]
fn ort_matches_the_python_reference() {
    let reference: serde_json::Value = serde_json::from_slice(
        &std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/panoptic_reference.json")).unwrap(),
    )
    .unwrap();
    let mut seg = LearnedSegmenter::from_file(&model(), 1, Default::default()).unwrap();
    let frame = fixture_frame();
    assert_eq!(seg.input_size(), (frame.intrinsics.width as usize, frame.intrinsics.height as usize));
    let HeadOutputs { semantic: sem, center: ctr, offset: off } = seg.infer(&frame).unwrap();
    let (w, _) = seg.input_size();
    let n = w * frame.intrinsics.height as usize;
    let close =
        |a: f32, b: f64, what: &str| assert!((a as f64 - b).abs() < 1e-3 * (1.0 + b.abs()), "{what}: {a} vs {b}");
    for (k, p) in reference["pixels"].as_array().unwrap().iter().enumerate() {
        let (y, x) = (p[0].as_u64().unwrap() as usize, p[1].as_u64().unwrap() as usize);
        for (c, v) in reference["semantic"][k].as_array().unwrap().iter().enumerate() {
            close(sem[c * n + y * w + x], v.as_f64().unwrap(), "semantic");
        }
        close(ctr[y * w + x], reference["center"][k].as_f64().unwrap(), "center");
        close(off[y * w + x], reference["offset"][k][0].as_f64().unwrap(), "offset dy");
        close(off[n + y * w + x], reference["offset"][k][1].as_f64().unwrap(), "offset dx");
    }
    let sums = &reference["sums"];
    let rel =
        |a: f32, b: &serde_json::Value| ((a as f64 - b.as_f64().unwrap()) / (1.0 + b.as_f64().unwrap().abs())).abs();
    assert!(rel(sem.iter().sum(), &sums["semantic"]) < 1e-3);
    assert!(rel(ctr.iter().sum(), &sums["center"]) < 1e-3);
    assert!(rel(off.iter().sum(), &sums["offset"]) < 1e-3);
}

#[test]
fn missing_model_is_a_clear_error() {
    let e = LearnedSegmenter::from_file(Path::new("no/such/model.onnx"), 1, Default::default()).err().expect("fails");
    assert!(matches!(e, PanopticError::MissingModel { .. }));
    assert_eq!(e.to_string(), "model no/such/model.onnx not found: pass an existing ONNX file, or use --segmenter gt");
}

#[test]
fn a_file_that_is_not_a_model_is_a_clear_error() {
    let bad = std::env::temp_dir().join(format!("parallax-not-a-model-{}.onnx", std::process::id()));
    std::fs::write(&bad, b"not an onnx file").unwrap();
    let e = LearnedSegmenter::from_file(&bad, 1, Default::default()).err().expect("fails").to_string();
    assert!(e.starts_with(&format!("model {}: ", bad.display())), "{e}");
    let _ = std::fs::remove_file(bad);
}

#[test]
fn a_model_whose_head_breaks_the_contract_is_refused_when_loaded() {
    // tools/make_bad_model_fixture.py: `offset` declared [2, 240, 320], rank 3.
    let bad = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/offset_of_rank_3.onnx");
    let e = LearnedSegmenter::from_file(&bad, 1, Default::default())
        .err()
        .expect("refused at load, not at the first frame");
    assert!(matches!(e, PanopticError::Model { .. }), "{e:?}");
    assert_eq!(
        e.to_string(),
        format!(
            "model {}: output `offset` has shape [2, 240, 320], expected [1, 2, h, w] with h <= 240 and w <= 320 \
             (the contract: models/README.md)",
            bad.display()
        )
    );
}

/// A model with COCO panoptic's 133 channels (tools/make_coco_fixture.py: sky on its top
/// third, `fence-merged` on the next sixth, `road` below, no instance centre): with the COCO
/// class table it segments as no class, a fence (stuff, an obstacle) and ground; with the
/// parallax table it is refused when it loads.
#[test]
fn a_coco_model_runs_through_the_coco_class_table() {
    use parallax_scene::class::{self, Classes};
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/coco_rows.onnx");
    let e = LearnedSegmenter::from_file(&model, 1, Classes::Parallax).err().expect("133 channels are not parallax's");
    assert!(e.to_string().contains("output `semantic` has shape [1, 133, 60, 80], expected [1, 2 to 16, h, w]"), "{e}");

    let mut seg = LearnedSegmenter::from_file(&model, 1, Classes::Coco).unwrap();
    let rig = parallax_types::Rig {
        intrinsics: parallax_types::Intrinsics {
            width: 640,
            height: 480,
            fx: 554.0,
            fy: 554.0,
            cx: 319.5,
            cy: 239.5,
            doffs: 0.0,
        },
        baseline: 0.12,
        mount: Default::default(),
        right_pitch: 0.0,
        lens: Default::default(),
    };
    let frame = parallax_types::StereoFrame::new(&rig);
    let s = seg.segment(&frame).unwrap();
    let class_at = |y: usize| {
        let label = s.labels[y * 640 + 320];
        s.segments.iter().find(|g| g.label == label).map_or(class::NONE, |g| g.class)
    };
    // Heads at 1/4 of the 240-row input: head row r covers camera rows 8r..8r + 8.
    assert_eq!(
        [class_at(10), class_at(150), class_at(170), class_at(230), class_at(250), class_at(470)],
        [class::NONE, class::NONE, class::FENCE, class::FENCE, class::GROUND, class::GROUND]
    );
    let classes: Vec<u8> = s.segments.iter().map(|g| g.class).collect();
    assert_eq!(classes, [class::GROUND, class::FENCE], "one segment each, none for the sky");
}
