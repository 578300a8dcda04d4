//! The detector believes the calibration, the renderer images through the truth: a rig whose
//! true baseline differs from the calibrated one reads depth as `Z·B_cal/B_true`.

use parallax_detect::{Detector, GtSegmenter};

use parallax_render::{Backend, Renderer};
use parallax_scene::{KeypointMode, Scene};
use parallax_types::Segmenter;
use parallax_types::{Rig, StereoFrame};
use std::path::Path;

/// (measured wall depth, true wall depth, calibrated baseline, true baseline).
fn wall_depth(renderer: &mut Renderer, baseline_error_m: f64) -> (f32, f32, f32, f32) {
    let text = format!(
        "[robot]\nspeed = 0.0\n[sensor]\nbaseline_error_m = {baseline_error_m}\n[detector]\nkeypoints = \"inset\"\n\
         [[obstacle]]\nshape = \"wall\"\nsize = [0.2, 8, 3]\nat = [4.3, 0]\n\
         material = {{ color = [0.6, 0.5, 0.4], texture = \"noise\", scale = 0.03, contrast = 0.8 }}\n"
    );
    let scene = Scene::from_str_named(&text, Path::new("calibration.toml")).unwrap();
    let (calibrated, physical) = (Rig::from_scene(&scene), Rig::physical(&scene));
    let mut frame = StereoFrame::new(&calibrated);
    parallax_sim::render_initial(&scene, renderer, &mut frame);
    // What the loop hands the detector: the images of the true rig, the calibrated numbers.
    assert_eq!((frame.intrinsics, frame.baseline), (calibrated.intrinsics, calibrated.baseline));
    assert_eq!(physical.baseline != calibrated.baseline, baseline_error_m != 0.0);
    let seg = GtSegmenter.segment(&frame).unwrap();
    assert_eq!(scene.detector.keypoints, KeypointMode::Inset);
    let dets = Detector::new(scene.detector.clone()).detect(&frame, &seg);
    let wall = dets.objects.iter().find(|o| o.label == 1).expect("the wall is segmented");
    let w = frame.intrinsics.width as usize;
    let (cx, cy) = (wall.keypoints[0].x as usize, wall.keypoints[0].y as usize);
    (
        wall.depth.expect("the textured wall has a depth"),
        frame.left.depth[cy * w + cx],
        calibrated.baseline,
        physical.baseline,
    )
}

#[test]
fn baseline_error_scales_depth_by_calibrated_over_true() {
    let rig = Rig::from_scene(&Scene::from_str_named("", Path::new("t.toml")).unwrap());
    let mut renderer = Renderer::new(rig.intrinsics.width, rig.intrinsics.height, Backend::Auto).unwrap();
    let (exact, z, _, _) = wall_depth(&mut renderer, 0.0);
    assert!((exact - z).abs() < 0.01 * z, "no error: {exact} m vs true {z} m");
    for err in [0.005, -0.005] {
        let (measured, z, b_cal, b_true) = wall_depth(&mut renderer, err);
        let expect = z * b_cal / b_true;
        println!("baseline error {err:+} m: measured {measured:.3} m, Z·B_cal/B_true = {expect:.3} m, true {z:.3} m");
        assert!((measured - expect).abs() < 0.01 * expect, "error {err}: {measured} m vs {expect} m (true {z} m)");
        // A longer true baseline (err > 0) means more disparity: the wall reads nearer.
        assert_eq!(measured < z, err > 0.0, "error {err}: {measured} m vs true {z} m");
    }
}
