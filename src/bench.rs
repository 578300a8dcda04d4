//! `parallax bench`: medians of the renderer, the detector's stages and the closed loop.

use anyhow::Context;
use parallax_detect::{Detector, GtSegmenter};
use parallax_render::{Backend, Renderer};
use parallax_scene::Scene;
use parallax_sim::{RunOptions, SegmenterChoice};
use parallax_types::Segmenter;
use parallax_types::{Rig, StereoFrame};
use std::path::Path;
use std::time::Instant;

/// Twenty obstacles, all in view and none hidden: four rows from 3 to 7.5 m, each row raised
/// above the sight lines over the one in front, five across.
fn twenty_objects() -> String {
    let mut s = String::from("name = \"bench-20\"\nduration_s = 4.0\n[robot]\nspeed = 0.0\n");
    let rows = [(3.0, 0.0), (4.5, 0.45), (6.0, 1.05), (7.5, 1.75)];
    for (r, (x, elevation)) in rows.iter().enumerate() {
        for c in 0..5 {
            let y = (c as f64 - 2.0) * 0.22 * x;
            let shape = match (r + c) % 3 {
                0 => "shape = \"box\"\nsize = [0.35, 0.35, 0.4]",
                1 => "shape = \"cylinder\"\nradius = 0.17\nheight = 0.4",
                _ => "shape = \"sphere\"\nradius = 0.2",
            };
            s += &format!("[[obstacle]]\n{shape}\nat = [{x}, {y}]\nelevation = {elevation}\n");
        }
    }
    s
}

pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time(n: usize, mut f: impl FnMut()) -> f64 {
    f(); // warm-up: shader compilation, first allocations
    median(
        (0..n)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

pub fn run(frames: usize, backend: Backend) -> anyhow::Result<()> {
    let scene = Scene::from_str_named(&twenty_objects(), Path::new("<bench>")).map_err(anyhow::Error::msg)?;
    let rig = Rig::from_scene(&scene);
    let mut renderer = Renderer::new(rig.intrinsics.width, rig.intrinsics.height, backend)?;
    let world = parallax_world::World::new(&scene);
    let items = parallax_sim::draw_items(&scene, &world);
    let robot = world.robot();
    let mut frame = StereoFrame::new(&rig);
    println!(
        "renderer: {}; {} x {} stereo pair, {} frames per figure (medians)",
        renderer.adapter(),
        rig.intrinsics.width,
        rig.intrinsics.height,
        frames
    );
    let render =
        time(frames, || renderer.render(&rig, &scene.light, robot.position, robot.rotation, &items, &mut frame));
    println!("render + readback per stereo pair   {:8.3} ms   (target <= 8 ms)", render * 1e3);

    let seg = GtSegmenter.segment(&frame)?;
    let mut detector = Detector::new(scene.detector.clone());
    let gathered = detector.gather(&seg);
    let segment = time(frames, || {
        std::hint::black_box(GtSegmenter.segment(&frame).expect("the oracle does not fail"));
    });
    let gather = time(frames, || {
        std::hint::black_box(detector.gather(&seg));
    });
    let stereo = time(frames * 5, || {
        std::hint::black_box(detector.measure(&frame, &seg, &gathered));
    });
    let whole = time(frames, || {
        std::hint::black_box(detector.detect(&frame, &seg));
    });
    let objects = detector.measure(&frame, &seg, &gathered);
    let valid = objects.iter().flat_map(|o| o.keypoints).filter(|k| k.disparity.is_ok()).count();
    println!(
        "stereo stage ({} objects, {} of {} keypoints valid) {:8.1} us   (target <= 100 us)",
        objects.len(),
        valid,
        objects.len() * 5,
        stereo * 1e6
    );
    println!("  object gathering (label pass)     {:8.1} us", gather * 1e6);
    println!("  GT segmentation                   {:8.1} us", segment * 1e6);
    println!("  whole detector after segmentation {:8.1} us", whole * 1e6);

    // The paper's "existing method" on the same frame: dense matching over the whole image.
    use parallax_detect::dense::{DenseConfig, disparity_map, obstacle_mask};
    use parallax_detect::stereo::Grey;
    let (w, h) = (rig.intrinsics.width as usize, rig.intrinsics.height as usize);
    let cfg = DenseConfig::default();
    let dense = time(frames.div_ceil(10).max(3), || {
        let disp = disparity_map(
            Grey { data: &frame.left.grey, width: w, height: h },
            Grey { data: &frame.right.grey, width: w, height: h },
            &cfg,
        );
        std::hint::black_box(obstacle_mask(
            &disp,
            rig.intrinsics.fx,
            rig.baseline,
            0.0,
            scene.detector.threshold_m as f32,
        ));
    });
    println!(
        "dense baseline ({}x{}, window {}, {} disparities, {} threads) {:8.2} ms = {:.0}x the object-level stereo stage",
        w,
        h,
        cfg.window,
        cfg.max_disparity,
        rayon::current_num_threads(),
        dense * 1e3,
        dense / stereo
    );

    let loop_scene =
        Scene::from_file("scenes/box_ahead_10ms.toml").context("bench needs scenes/box_ahead_10ms.toml")?;
    // The headline scene held still (the box stays in view at 11.7 m, nothing ends the run).
    let mut long = loop_scene.clone();
    long.robot.speed = 0.0;
    long.duration_s = frames as f64 / long.rig.rate_hz as f64;
    let learned: SegmenterChoice = "learned".parse().expect("a known segmenter");
    let tmp = std::env::temp_dir().join(format!("parallax-bench-{}.mcap", std::process::id()));
    for (label, record, segmenter) in [
        ("GT segmenter, no recording", None, SegmenterChoice::Gt),
        ("GT segmenter, MCAP recording", Some(tmp.clone()), SegmenterChoice::Gt),
        ("learned segmenter, no recording", None, learned.clone()),
    ] {
        let s = parallax_sim::run(
            &long,
            &RunOptions { record: record.clone(), backend, segmenter: Some(segmenter), ..Default::default() },
            |_| {},
        )?;
        println!(
            "closed loop, {label:32} {:6.1} frames/s = {:5.2}x real time (target >= 5x); detector {:.2} ms/frame",
            s.frames as f64 / s.wall_time_s,
            s.realtime_factor,
            s.median.detector_s * 1e3
        );
        if let Some(p) = record {
            let _ = std::fs::remove_file(p);
        }
    }

    // The learned segmenter alone, and the whole detector with it, on the 20-object frame.
    let mut net = learned.build()?;
    let inference = time(frames, || {
        std::hint::black_box(net.segment(&frame).expect("inference runs"));
    });
    let seg = net.segment(&frame)?;
    let whole = time(frames, || {
        let seg = net.segment(&frame).expect("inference runs");
        std::hint::black_box(detector.detect(&frame, &seg));
    });
    println!("learned segmentation (incl. pre/post-processing) {:8.2} ms   (target <= 20 ms)", inference * 1e3);
    println!(
        "whole detector, learned segmenter   {:8.2} ms   (target <= 25 ms); {} objects found",
        whole * 1e3,
        detector.gather(&seg).len()
    );
    Ok(())
}
