//! The detector on rendered frames, against the renderer's ground-truth depth: how often the
//! paper's extreme points (on the object's border, where the matching window straddles the
//! background) corrupt depth, and how the inset variant compares.

use parallax_detect::{Detector, GtSegmenter};

use parallax_render::{Backend, Renderer};
use parallax_scene::{KeypointMode, Scene};
use parallax_types::{KeypointKind, Segmenter};
use parallax_types::{Rig, StereoFrame};
use std::path::Path;

#[derive(Default, Debug)]
struct Tally {
    good: u32,
    corrupted: u32,
    rejected: u32,
}

impl Tally {
    fn total(&self) -> u32 {
        self.good + self.corrupted + self.rejected
    }
    fn pct(&self, n: u32) -> f64 {
        100.0 * n as f64 / self.total() as f64
    }
}

/// One object per frame over a grid of shapes, distances and bearings, on a textured ground
/// in front of a textured far wall.
fn scenes() -> Vec<Scene> {
    let mut out = vec![];
    for shape in [
        "shape = \"box\"\nsize = [0.5, 0.5, 0.6]",
        "shape = \"cylinder\"\nradius = 0.2\nheight = 0.8",
        "shape = \"sphere\"\nradius = 0.3",
    ] {
        for z in [1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.5, 8.0] {
            for bearing in [-0.25, 0.0, 0.25] {
                let text = format!(
                    "[robot]\nspeed = 0.0\n[[obstacle]]\n{shape}\nat = [{x}, {y}]\n[[obstacle]]\nshape = \"wall\"\nsize = [0.2, 30, 4]\nat = [20, 0]\n",
                    x = z + 0.3,
                    y = bearing * z
                );
                out.push(Scene::from_str_named(&text, Path::new("grid.toml")).unwrap());
            }
        }
    }
    out
}

#[test]
fn inset_keypoints_corrupt_depth_less_than_the_papers() {
    let scenes = scenes();
    let rig = Rig::from_scene(&scenes[0]);
    let mut renderer = Renderer::new(rig.intrinsics.width, rig.intrinsics.height, Backend::Auto).unwrap();
    let mut frame = StereoFrame::new(&rig);
    let (mut paper_ext, mut inset_ext, mut centroid) = (Tally::default(), Tally::default(), Tally::default());
    let (mut paper_obj_bad, mut inset_obj_bad, mut objects) = (0, 0, 0);
    for scene in &scenes {
        parallax_sim::render_initial(scene, &mut renderer, &mut frame);
        let seg = GtSegmenter.segment(&frame).unwrap();
        let w = rig.intrinsics.width as usize;
        for (mode, ext, obj_bad) in [
            (KeypointMode::Paper, &mut paper_ext, &mut paper_obj_bad),
            (KeypointMode::Inset, &mut inset_ext, &mut inset_obj_bad),
        ] {
            let config = parallax_scene::DetectorSettings { keypoints: mode, ..scene.detector.clone() };
            let dets = Detector::new(config).detect(&frame, &seg);
            let o = dets.objects.iter().find(|o| o.label == 1).expect("the object is in view");
            // The object's true depth: median GT depth over its pixels.
            let mut gt: Vec<f32> = (0..frame.left.depth.len())
                .filter(|&i| frame.left.instance[i] == 1)
                .map(|i| frame.left.depth[i])
                .collect();
            gt.sort_by(f32::total_cmp);
            let gt_median = gt[gt.len() / 2];
            if mode == KeypointMode::Paper {
                objects += 1;
            }
            if o.depth.is_none_or(|d| (d - gt_median).abs() > 0.05 * gt_median) {
                *obj_bad += 1;
            }
            for k in &o.keypoints {
                let i = k.y.round() as usize * w + k.x.round() as usize;
                let truth = frame.left.depth[i];
                let tally = if k.kind == KeypointKind::Centroid {
                    if mode == KeypointMode::Inset {
                        continue;
                    }
                    &mut centroid
                } else {
                    &mut *ext
                };
                match k.depth {
                    None => tally.rejected += 1,
                    Some(z) if (z - truth).abs() <= 0.05 * truth => tally.good += 1,
                    Some(_) => tally.corrupted += 1,
                }
            }
        }
    }
    let line = |name: &str, t: &Tally| {
        println!(
            "{name:28} {:4} points: {:5.1} % within 5 % of GT, {:5.1} % corrupted, {:5.1} % rejected",
            t.total(),
            t.pct(t.good),
            t.pct(t.corrupted),
            t.pct(t.rejected)
        )
    };
    line("centroid", &centroid);
    line("extreme points, paper", &paper_ext);
    line("extreme points, inset", &inset_ext);
    println!("object depth off by > 5 % (or none): paper {paper_obj_bad}/{objects}, inset {inset_obj_bad}/{objects}");
    // Measured (see the note of issue 2): on textured objects the border windows are mostly
    // *rejected* (ambiguous) rather than matched to the background, and the paper's extreme
    // points sit on the silhouette, whose depth differs from the body's for round objects,
    // so the mean of the five is off more often than with inset points.
    assert!(centroid.pct(centroid.good) > 95.0);
    assert!(paper_ext.pct(paper_ext.corrupted) < 5.0 && inset_ext.pct(inset_ext.corrupted) < 5.0);
    assert!(2 * inset_obj_bad <= paper_obj_bad, "inset: {inset_obj_bad}, paper: {paper_obj_bad}");
}

#[test]
fn textureless_object_is_seen_only_by_its_border_points() {
    // A flat-coloured box 2 m ahead: nothing inside it to match; only its silhouette edges
    // against the background carry texture — which the paper's border points sit on.
    let scene = Scene::from_str_named(
        "[robot]\nspeed = 0.0\n[[obstacle]]\nshape = \"box\"\nsize = [0.6, 0.6, 0.8]\nat = [2.6, 0]\nmaterial = { color = [0.6, 0.6, 0.6], texture = \"none\", scale = 0.1, contrast = 0.0 }\n",
        Path::new("flat.toml"),
    )
    .unwrap();
    let rig = Rig::from_scene(&scene);
    let mut renderer = Renderer::new(rig.intrinsics.width, rig.intrinsics.height, Backend::Auto).unwrap();
    let mut frame = StereoFrame::new(&rig);
    parallax_sim::render_initial(&scene, &mut renderer, &mut frame);
    let seg = GtSegmenter.segment(&frame).unwrap();
    for mode in [KeypointMode::Paper, KeypointMode::Inset] {
        let dets = Detector::new(parallax_scene::DetectorSettings { keypoints: mode, ..scene.detector.clone() })
            .detect(&frame, &seg);
        let o = &dets.objects[0];
        let kinds: Vec<_> =
            o.keypoints.iter().map(|k| (k.kind, k.disparity.map(|d| (d * 10.0).round() / 10.0))).collect();
        println!("{mode:?}: depth {:?}, obstacle {}, keypoints {kinds:?}", o.depth, o.obstacle);
        assert_eq!(o.keypoints[0].disparity, Err(parallax_types::MatchFailure::LowTexture));
        if mode == KeypointMode::Paper {
            let d = o.depth.expect("the edges match");
            assert!((d - 2.0).abs() < 0.1, "{d}");
            assert!(o.obstacle);
        } else {
            assert!(o.keypoints.iter().all(|k| k.depth.is_none()), "inside a flat object nothing matches");
            assert!(!o.obstacle, "…so the detector cannot call it an obstacle: a known blind spot");
        }
    }
}
