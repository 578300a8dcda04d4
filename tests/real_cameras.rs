//! The rig as real cameras are (`[sensor]` distortion, eye rotation, readout, shutter, skew),
//! checked against the analytic image of a thin pole crossing in front of a standing robot:
//! 5 m/s across, 3 m ahead of the left camera. The effects are measured on the ground truth,
//! which goes through the same model as the pixels.

use parallax_render::{Backend, Renderer};
use parallax_scene::Scene;
use parallax_types::{Rig, StereoFrame};
use std::path::Path;

/// The robot's front camera sits 0.3 m ahead of its centre: the pole at x = 3.3 is 3 m deep.
const DEPTH: f64 = 3.0;
const SPEED: f64 = 5.0;

fn scene(sensor: &str) -> Scene {
    let text = format!(
        "[robot]\nspeed = 0.0\n[sensor]\n{sensor}\n\
         [[obstacle]]\nshape = \"cylinder\"\nradius = 0.04\nheight = 2.4\nat = [3.3, 1.0]\n\
         motion = {{ waypoints = [[0.0, 3.3, 1.0], [0.4, 3.3, -1.0]] }}\n\
         material = {{ color = [0.8, 0.2, 0.2] }}\n"
    );
    Scene::from_str_named(&text, Path::new("pole.toml")).unwrap()
}

fn shoot(renderer: &mut Renderer, scene: &Scene) -> StereoFrame {
    let mut frame = StereoFrame::new(&Rig::from_scene(scene));
    parallax_sim::render_initial(scene, renderer, &mut frame);
    frame
}

/// Per row that shows the pole (instance 1) in `ids`, the mean column of its pixels.
fn pole_rows(ids: &[u16], w: usize) -> Vec<(f64, f64)> {
    ids.chunks_exact(w)
        .enumerate()
        .filter_map(|(v, row)| {
            let us: Vec<usize> = row.iter().enumerate().filter(|(_, id)| **id == 1).map(|(u, _)| u).collect();
            (!us.is_empty()).then(|| (v as f64, us.iter().sum::<usize>() as f64 / us.len() as f64))
        })
        .collect()
}

/// Least-squares slope of column against row (pixels per row).
fn slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (mv, mu) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
    let cov: f64 = points.iter().map(|(v, u)| (v - mv) * (u - mu)).sum();
    cov / points.iter().map(|(v, _)| (v - mv).powi(2)).sum::<f64>()
}

fn renderer() -> Renderer {
    let rig = Rig::from_scene(&scene(""));
    Renderer::new(rig.intrinsics.width, rig.intrinsics.height, Backend::Auto).unwrap()
}

#[test]
fn a_rolling_shutter_leans_a_crossing_pole_by_the_analytic_amount() {
    let mut r = renderer();
    let still = shoot(&mut r, &scene(""));
    let k = still.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let upright = slope(&pole_rows(&still.left.instance, w));
    assert!(upright.abs() < 1e-3, "a global shutter shows the pole upright: slope {upright}");
    for readout in [0.03, 0.015] {
        let f = shoot(&mut r, &scene(&format!("readout_s = {readout}")));
        let rows = pole_rows(&f.left.instance, w);
        assert!(rows.len() > 200, "the pole spans {} rows", rows.len());
        let measured = slope(&rows);
        // Row r is read r·readout/h later, when the pole has moved SPEED·that to the right
        // (optical +x is the robot's −Y), i.e. f·SPEED/Z pixels per second.
        let analytic = k.fx as f64 * SPEED / DEPTH * readout / h as f64;
        println!("readout {readout} s: lean {measured:.5} px/row, analytic {analytic:.5}");
        assert!((measured - analytic).abs() < 0.1 * analytic, "lean {measured} vs analytic {analytic} px/row");
        // The pixels lean as the truth does.
        let colour: Vec<u16> = f.left.rgb.chunks_exact(3).map(|p| (p[0] as i32 - p[1] as i32 > 40) as u16).collect();
        let seen = slope(&pole_rows(&colour, w));
        assert!((seen - measured).abs() < 0.1 * analytic, "image lean {seen} vs truth {measured}");
    }
}

#[test]
fn eye_skew_shifts_the_right_image_of_a_moving_pole_and_blur_spreads_its_edges() {
    let mut r = renderer();
    let still = shoot(&mut r, &scene(""));
    let w = still.intrinsics.width as usize;
    let fx = still.intrinsics.fx as f64;
    let mean_u = |ids: &[u16]| {
        let rows = pole_rows(ids, w);
        rows.iter().map(|p| p.1).sum::<f64>() / rows.len() as f64
    };
    for skew in [0.001, 0.005] {
        let f = shoot(&mut r, &scene(&format!("eye_skew_s = {skew}")));
        assert_eq!(f.left.instance, still.left.instance, "the left eye fires at the frame's instant");
        let shift = mean_u(&f.right.instance) - mean_u(&still.right.instance);
        let analytic = fx * SPEED / DEPTH * skew;
        println!("skew {skew} s: right image shift {shift:.2} px, analytic {analytic:.2}");
        assert!((shift - analytic).abs() < 0.1 * analytic + 0.3, "shift {shift} vs {analytic} px");
    }
    // A 20 ms exposure: the pole's truth is at mid-exposure, its colour smeared over the motion
    // (any trace of it: one instant of the nine is a ninth of the pole's contrast).
    let shutter = 0.02;
    let f = shoot(&mut r, &scene(&format!("shutter_s = {shutter}")));
    let travel = fx * SPEED / DEPTH * shutter;
    let mid = mean_u(&f.left.instance) - mean_u(&still.left.instance);
    assert!((mid - travel / 2.0).abs() < 0.1 * travel, "truth at mid-exposure: {mid} px vs {}", travel / 2.0);
    let row = pole_rows(&still.left.instance, w)[100].0 as usize;
    assert!(row < still.intrinsics.cy as usize - 20, "row {row} is sky behind the pole");
    // The row is above the horizon: the pole against the sky's one colour (the row's first pixel).
    let smeared = |frame: &StereoFrame| {
        let pixels: Vec<&[u8]> = frame.left.rgb[row * w * 3..(row + 1) * w * 3].chunks_exact(3).collect();
        pixels.iter().filter(|p| p.iter().zip(pixels[0]).any(|(a, b)| a.abs_diff(*b) > 3)).count()
    };
    let (sharp, blurred) = (smeared(&still), smeared(&f));
    println!("shutter {shutter} s: the pole over {sharp} px sharp, {blurred} px blurred (travel {travel:.1} px)");
    assert!((blurred as f64 - (sharp as f64 + travel)).abs() < 0.2 * travel + 2.0, "{blurred} vs {sharp} + {travel}");
}

#[test]
fn a_scene_without_the_new_keys_renders_as_the_ideal_rig_bit_for_bit() {
    let mut r = renderer();
    let ideal = shoot(&mut r, &scene(""));
    let explicit = shoot(
        &mut r,
        &scene("distortion = []\neye_rotation_deg = [0, 0, 0]\nreadout_s = 0\nshutter_s = 0\neye_skew_s = 0"),
    );
    assert_eq!(ideal, explicit);
    // A distorted render then an ideal one on the same renderer: the ideal one is unchanged.
    let _ = shoot(&mut r, &scene("distortion = [-0.3, 0.1, 0, 0, 0]"));
    assert_eq!(shoot(&mut r, &scene("")), ideal);
}

/// A rolling shutter renders each band of rows alone, eye skew each eye alone: where nothing
/// moves, the pieces put together are the whole render, pixel for pixel and truth for truth —
/// through a pinhole and through a lens (whose bands read the wide rows their pixels are
/// resampled from).
#[test]
fn a_sensor_over_time_of_a_standing_world_is_the_global_shutter_frame_bit_for_bit() {
    let standing = |sensor: &str, x: f64| {
        let text = format!(
            "[robot]\nspeed = 0.0\n[sensor]\n{sensor}\n\
             [[obstacle]]\nshape = \"box\"\nsize = [0.6, 0.8, 1.2]\nat = [{x}, 0.4]\n\
             [[obstacle]]\nshape = \"sphere\"\nradius = 0.3\nat = [5.0, -1.0]\n"
        );
        Scene::from_str_named(&text, Path::new("standing.toml")).unwrap()
    };
    let mut r = renderer();
    for lens in ["", "distortion = [-0.3, 0.1, 0.001, -0.002, 0.0]\n"] {
        let global = shoot(&mut r, &standing(lens, 3.0));
        assert!(global.left.instance.iter().filter(|&&i| i > 0).count() > 10_000, "the obstacles are in view");
        for time in ["readout_s = 0.03", "eye_skew_s = 0.005", "readout_s = 0.03\neye_skew_s = 0.004"] {
            // Another world first, so that a row or an eye a piece fails to draw would show it.
            let over_time = |x| standing(&format!("{lens}{time}"), x);
            let _ = shoot(&mut r, &over_time(2.0));
            let frame = shoot(&mut r, &over_time(3.0));
            assert!(global == frame, "lens `{lens}`, `{time}`: the frame differs from the whole render");
        }
    }
}
