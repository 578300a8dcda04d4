//! The renderer's ground truth against geometry worked out by hand.

use glam::{Quat, Vec3};
use parallax_render::{Backend, DrawItem, Renderer, Rig, StereoFrame};
use parallax_scene::{Scene, class};
use std::path::Path;

fn render(scene_text: &str) -> (Scene, Rig, StereoFrame) {
    let scene = Scene::from_str_named(scene_text, Path::new("t.toml")).unwrap();
    let rig = Rig::from_scene(&scene);
    let mut r = Renderer::new(rig.intrinsics.width, rig.intrinsics.height, Backend::Auto).unwrap();
    let mut items = vec![DrawItem::ground(&scene)];
    for (i, o) in scene.obstacles.iter().enumerate() {
        let p = o.position_at(0.0);
        let centre = Vec3::new(p[0] as f32, p[1] as f32, (o.elevation + o.geometry().height() / 2.0) as f32);
        items.push(DrawItem::obstacle(&scene, i, centre, Quat::from_rotation_z((o.yaw_deg as f32).to_radians())));
    }
    let robot = Vec3::new(0.0, 0.0, scene.robot.size[2] as f32 / 2.0);
    let mut frame = StereoFrame::new(&rig);
    r.render(&rig, &scene.light, robot, Quat::IDENTITY, &items, &mut frame);
    (scene, rig, frame)
}

const WALL: &str = "[[obstacle]]\nshape = \"wall\"\nsize = [0.1, 6, 3]\nat = [5, 0]\n";

#[test]
fn depth_of_a_wall_and_the_ground_is_analytic() {
    let (scene, rig, f) = render(WALL);
    let k = rig.intrinsics;
    let w = k.width as usize;
    // Wall face at x = 4.95; optical centres at x = mount_forward = 0.3.
    let wall_depth = 4.95 - scene.rig.mount_forward as f32;
    let mut wall_px = 0;
    for (i, (&d, &c)) in f.left.depth.iter().zip(&f.left.class).enumerate() {
        if c == class::WALL {
            wall_px += 1;
            assert!((d - wall_depth).abs() <= 1e-3, "pixel {i}: depth {d} vs {wall_depth}");
            assert_eq!(f.left.instance[i], 1);
        }
    }
    assert!(wall_px > 100_000, "wall covers the view: {wall_px} px");
    // Ground below the wall's foot: a ray through row v hits z = 0 at Z = h·fy/(v − cy).
    let h = scene.rig.mount_height as f32;
    for v in [470usize, 440, 420] {
        let i = v * w + w / 2;
        assert_eq!(f.left.class[i], class::GROUND, "row {v}");
        let expect = h * k.fy / (v as f32 - k.cy);
        assert!((f.left.depth[i] - expect).abs() <= 1e-3, "row {v}: {} vs {expect}", f.left.depth[i]);
    }
}

#[test]
fn sky_has_no_depth_and_no_class() {
    let (_, _, f) = render("");
    assert_eq!(f.left.class[0], class::NONE);
    assert!(f.left.depth[0].is_infinite());
    assert_eq!(f.left.class[f.left.class.len() - 1], class::GROUND);
}

#[test]
fn right_image_is_left_shifted_by_f_b_over_z() {
    // Choose the wall distance so that f·B/Z is exactly 20 px: Z = 554 · 0.12 / 20 = 3.324 m.
    let z = 554.0 * 0.12 / 20.0;
    let at = 0.3 + z + 0.05;
    let (_, rig, f) = render(&format!("[[obstacle]]\nshape = \"wall\"\nsize = [0.1, 6, 3]\nat = [{at}, 0]\n"));
    let w = rig.intrinsics.width as usize;
    let mismatch = |shift: usize| {
        let (mut bad, mut n) = (0, 0);
        for y in 100..300 {
            for x in 200..440 {
                let (l, r) = (y * w + x, y * w + x - shift);
                if f.left.class[l] != class::WALL || f.right.class[r] != class::WALL {
                    continue;
                }
                n += 1;
                let diff = (0..3).map(|c| (f.left.rgb[l * 3 + c] as i32 - f.right.rgb[r * 3 + c] as i32).abs()).max();
                bad += (diff.unwrap() > 1) as usize;
            }
        }
        bad as f64 / n as f64
    };
    let (m19, m20, m21) = (mismatch(19), mismatch(20), mismatch(21));
    assert!(m20 < 0.01, "shift 20 px should reproduce the left image: {m20}");
    assert!(m19 > 0.3 && m21 > 0.3, "neighbouring shifts must not: {m19} {m21}");
    // And the depth agrees with the disparity.
    let c = 240 * w + 320;
    assert!((f.left.depth[c] - z as f32).abs() < 1e-3);
}

#[test]
fn frames_are_deterministic() {
    let (_, _, a) = render(WALL);
    let (_, _, b) = render(WALL);
    assert!(a == b);
}

#[test]
fn pitched_rig_sees_the_ground_where_geometry_says() {
    // Pitched down by p, the ray through row v meets the ground at depth
    // Z = h / ((v − cy)/fy · cos p + sin p).
    let (scene, rig, f) = render("[rig]\npitch_deg = 10.0\n");
    let k = rig.intrinsics;
    let (h, p) = (scene.rig.mount_height as f32, 10f32.to_radians());
    let w = k.width as usize;
    for v in [160usize, 240, 400, 479] {
        let b = (v as f32 - k.cy) / k.fy;
        let expect = h / (b * p.cos() + p.sin());
        let i = v * w + w / 2;
        assert_eq!(f.left.class[i], class::GROUND, "row {v}");
        assert!((f.left.depth[i] - expect).abs() <= 1e-3 * expect.max(1.0), "row {v}: {} vs {expect}", f.left.depth[i]);
    }
    // Horizon: rows where b·cos p + sin p < 0 see the sky.
    let horizon = k.cy - k.fy * p.tan();
    assert_eq!(f.left.class[(horizon as usize - 2) * w + w / 2], class::NONE);
}
