//! The renderer's ground truth against geometry worked out by hand.

use glam::{Quat, Vec3};
use parallax_render::{Backend, DrawItem, Renderer};
use parallax_scene::{Scene, class};
use parallax_types::{Rig, RigModel, StereoFrame};
use std::path::Path;

fn render(scene_text: &str) -> (Scene, Rig, StereoFrame) {
    render_with(scene_text, true)
}

fn render_with(scene_text: &str, right_truth: bool) -> (Scene, Rig, StereoFrame) {
    let scene = Scene::from_str_named(scene_text, Path::new("t.toml")).unwrap();
    let rig = Rig::from_scene(&scene);
    let mut r = Renderer::new(rig.intrinsics.width, rig.intrinsics.height, Backend::Auto).unwrap();
    let mut items = vec![DrawItem::ground(&scene)];
    for (i, o) in scene.obstacles.iter().enumerate() {
        let p = o.start_position();
        let centre = Vec3::new(p[0] as f32, p[1] as f32, (o.elevation + o.geometry().height() / 2.0) as f32);
        items.push(DrawItem::obstacle(&scene, i, centre, Quat::from_rotation_z((o.yaw_deg as f32).to_radians())));
    }
    let robot = Vec3::new(0.0, 0.0, scene.robot.size[2] as f32 / 2.0);
    let mut frame = StereoFrame::new(&rig);
    r.read_right_truth(right_truth);
    r.render(&RigModel::exact(rig), &scene.light, robot, Quat::IDENTITY, &items, &mut frame);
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
fn leaving_out_the_right_truth_changes_nothing_else() {
    // The closed loop reads back both images but only the left eye's truth.
    let scene =
        "[[obstacle]]\nshape = \"box\"\nsize = [0.5, 0.5, 0.5]\nat = [3, 0.2]\nmaterial = { texture = \"noise\" }\n";
    let (_, _, all) = render_with(scene, true);
    let (_, _, part) = render_with(scene, false);
    assert!(all.left == part.left, "the left eye, truth and all, is the same");
    assert!(all.right.rgb == part.right.rgb && all.right.grey == part.right.grey);
    assert!(all.right.instance.contains(&1), "with it on, the right eye sees the box's ids");
    assert!(part.right.depth.iter().all(|&d| d == 0.0) && part.right.instance.iter().all(|&i| i == 0));
    assert!(part.right.class.iter().all(|&c| c == 0));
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

/// First row from the top where column `x` of `class` equals `c`.
fn top_row(class: &[u8], w: usize, x: usize, c: u8) -> Option<usize> {
    (0..class.len() / w).find(|&y| class[y * w + x] == c)
}

#[test]
fn capsule_keeps_round_caps_and_its_height() {
    let (scene, rig, f) = render("[[obstacle]]\nshape = \"capsule\"\nradius = 0.3\nheight = 1.8\nat = [5, 0]\n");
    let k = rig.intrinsics;
    let (w, cx, cy) = (k.width as usize, k.cx as usize, k.cy as usize);
    // The left optical axis (0.35 m up, B/2 = 0.06 m beside the capsule's axis) hits the
    // straight band: depth to its front surface along that line.
    let centre = cy * w + cx;
    let off = rig.baseline / 2.0;
    let expect = 5.0 - (0.3f32 * 0.3 - off * off).sqrt() - scene.rig.mount_forward as f32;
    assert_eq!(f.left.class[centre], class::CYLINDER, "capsules are of class cylinder");
    assert!((f.left.depth[centre] - expect).abs() < 2e-3, "{} vs {expect}", f.left.depth[centre]);
    // Its apex, 1.8 m up at the capsule's axis, sets the top row.
    let apex = k.cy - k.fy * (1.8 - scene.rig.mount_height as f32) / (5.0 - scene.rig.mount_forward as f32);
    let top = top_row(&f.left.class, w, cx, class::CYLINDER).unwrap() as f32;
    assert!((top - apex).abs() <= 1.5, "top row {top} vs {apex}");
}

#[test]
fn mesh_obstacle_renders_with_its_class_and_depth() {
    let dir = std::env::temp_dir().join(format!("parallax-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A unit cube in the file, scaled to 0.5 m.
    let cube = "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nv -1 -1 2\nv 1 -1 2\nv 1 1 2\nv -1 1 2\n\
                f 1 2 3 4\nf 5 8 7 6\nf 1 5 6 2\nf 2 6 7 3\nf 3 7 8 4\nf 4 8 5 1\n";
    std::fs::write(dir.join("cube.obj"), cube).unwrap();
    let text = "[[obstacle]]\nshape = \"mesh\"\nmesh = \"cube.obj\"\nscale = 0.25\nclass = \"wall\"\nat = [4, 0]\n";
    let scene = Scene::from_str_named(text, &dir.join("s.toml")).unwrap();
    assert_eq!(scene.obstacles[0].geometry().half_extents(), [0.25; 3]);
    let rig = Rig::from_scene(&scene);
    let mut r = Renderer::new(rig.intrinsics.width, rig.intrinsics.height, Backend::Auto).unwrap();
    let items =
        vec![DrawItem::ground(&scene), DrawItem::obstacle(&scene, 0, Vec3::new(4.0, 0.0, 0.25), Quat::IDENTITY)];
    let mut f = StereoFrame::new(&rig);
    r.render(&RigModel::exact(rig), &scene.light, Vec3::new(0.0, 0.0, 0.15), Quat::IDENTITY, &items, &mut f);
    let k = rig.intrinsics;
    let centre = k.cy as usize * k.width as usize + k.cx as usize;
    let expect = 4.0 - 0.25 - scene.rig.mount_forward as f32;
    assert_eq!(f.left.class[centre], class::WALL);
    assert!((f.left.depth[centre] - expect).abs() < 1e-3, "{} vs {expect}", f.left.depth[centre]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn vertical_misalignment_moves_the_right_image_down() {
    let scene =
        Scene::from_str_named(&format!("{WALL}[sensor]\nvertical_misalignment_px = 3\n"), Path::new("t.toml")).unwrap();
    let nominal = Rig::from_scene(&scene);
    let physical = Rig::physical(&scene);
    let mut r = Renderer::new(nominal.intrinsics.width, nominal.intrinsics.height, Backend::Auto).unwrap();
    let items = vec![DrawItem::ground(&scene), DrawItem::obstacle(&scene, 0, Vec3::new(5.0, 0.0, 1.5), Quat::IDENTITY)];
    let robot = Vec3::new(0.0, 0.0, 0.15);
    let w = nominal.intrinsics.width as usize;
    let mut foot = vec![];
    for rig in [&nominal, &physical] {
        let mut f = StereoFrame::new(rig);
        r.render(&RigModel::exact(*rig), &scene.light, robot, Quat::IDENTITY, &items, &mut f);
        // The wall's foot (its lowest row) in the middle column, left and right.
        foot.push([&f.left.class, &f.right.class].map(|c| top_row(c, w, w / 2, class::GROUND).unwrap()));
    }
    assert_eq!(foot[0][0], foot[0][1], "a calibrated rig is rectified: same rows");
    assert_eq!(foot[1][0], foot[0][0], "the left camera is unchanged");
    let moved = foot[1][1] as i64 - foot[0][1] as i64;
    assert!((moved - 3).abs() <= 1, "right image moved {moved} rows");
}

#[test]
fn a_box_nearer_than_the_near_plane_fills_the_view_at_the_near_plane() {
    // The box's front face 2 cm ahead of the optical centre (mount 0.3 m forward), inside the
    // 5 cm near plane: the face is cut away, and without care the view would show the box's
    // far side, 1 m deeper. What the camera sees is the box, touching close.
    let (_, rig, frame) =
        render("[[obstacle]]\nshape = \"box\"\nsize = [1, 3, 3]\nat = [0.82, 0]\nmaterial = { texture = \"noise\" }\n");
    let (w, h) = (rig.intrinsics.width as usize, rig.intrinsics.height as usize);
    let centre = (h / 2) * w + w / 2;
    assert_eq!(frame.left.instance[centre], 1, "the box");
    assert!(frame.left.depth[centre] <= 0.05 + 1e-6, "depth {} m: the far side shows", frame.left.depth[centre]);
    let of_box: Vec<f32> =
        frame.left.depth.iter().zip(&frame.left.instance).filter(|(_, i)| **i == 1).map(|(d, _)| *d).collect();
    assert!(of_box.iter().all(|d| *d <= 0.05 + 1e-6), "no pixel of the box shows its far side");
    // The rest is the ground, coplanar with the box's bottom face inside it.
    assert!(of_box.len() > w * h * 4 / 5, "the box fills the view: {} of {} pixels", of_box.len(), w * h);
    // From outside, nothing changes: the same box 3 m ahead is at its face's depth.
    let (_, _, far) = render("[[obstacle]]\nshape = \"box\"\nsize = [1, 3, 3]\nat = [3.8, 0]\n");
    assert!((far.left.depth[centre] - 3.0).abs() < 0.01, "{}", far.left.depth[centre]);
}

#[test]
fn the_frame_carries_the_calibrated_rig_and_the_images_the_physical_one() {
    let text = format!("{WALL}[sensor]\nbaseline_error_m = 0.01\nfocal_error = 0.02\n");
    let scene = Scene::from_str_named(&text, Path::new("t.toml")).unwrap();
    let rigs = RigModel::of(&scene);
    assert_eq!((rigs.physical, rigs.calibrated), (Rig::physical(&scene), Rig::from_scene(&scene)));
    assert_ne!(rigs.physical.intrinsics, rigs.calibrated.intrinsics);
    let (w, h) = (rigs.calibrated.intrinsics.width, rigs.calibrated.intrinsics.height);
    let mut r = Renderer::new(w, h, Backend::Auto).unwrap();
    let items = vec![DrawItem::ground(&scene), DrawItem::obstacle(&scene, 0, Vec3::new(5.0, 0.0, 1.5), Quat::IDENTITY)];
    let robot = Vec3::new(0.0, 0.0, 0.15);
    let mut stamped = StereoFrame::new(&rigs.calibrated);
    r.render(&rigs, &scene.light, robot, Quat::IDENTITY, &items, &mut stamped);
    assert_eq!((stamped.intrinsics, stamped.baseline), (rigs.calibrated.intrinsics, rigs.calibrated.baseline));
    // The pixels are the physical rig's.
    let mut physical = StereoFrame::new(&rigs.physical);
    r.render(&RigModel::exact(rigs.physical), &scene.light, robot, Quat::IDENTITY, &items, &mut physical);
    assert_eq!((stamped.left.rgb == physical.left.rgb, stamped.right.rgb == physical.right.rgb), (true, true));
    assert_eq!((physical.intrinsics, physical.baseline), (rigs.physical.intrinsics, rigs.physical.baseline));
}

/// The world point a left pixel shows, from its true depth (robot at the origin, as [`render`]).
fn world_point(rig: &Rig, scene: &Scene, f: &StereoFrame, i: usize) -> Vec3 {
    let k = rig.intrinsics;
    let (u, v, z) = ((i % k.width as usize) as f32, (i / k.width as usize) as f32, f.left.depth[i]);
    let camera = Vec3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
    let robot = Vec3::new(0.0, 0.0, scene.robot.size[2] as f32 / 2.0);
    rig.eye_poses(robot, Quat::IDENTITY)[0].transform_point3(camera)
}

/// Whether the ray from `p` toward the sun `s` meets one of the axis-aligned boxes
/// `(min, max)` (slab test, from 2 mm on).
fn sun_blocked(p: Vec3, s: Vec3, boxes: &[(Vec3, Vec3)]) -> bool {
    boxes.iter().any(|&(lo, hi)| {
        let (a, b) = ((lo - p) / s, (hi - p) / s);
        let (near, far) = (a.min(b).max_element(), a.max(b).min_element());
        far >= near.max(2e-3)
    })
}

/// Shadows where geometry puts them: every ground and box pixel whose sunward ray meets a
/// box (worked out here by a ray–box test) keeps only the ambient light, every other pixel
/// facing the sun gets ambient + sun·cos; on the ground and on an object (a box in a wall's
/// shadow). Pixels within 8 cm of a shadow's edge (a few shadow-map texels) are not judged.
#[test]
fn the_sun_casts_the_shadows_geometry_says() {
    // The sun ahead and to the left: shadows fall toward the cameras and to the right, the
    // wall's across the second box's face that looks left.
    let scene_text = "[light]\nshadows = true\nsun_azimuth_deg = 30\nsun_elevation_deg = 35\nambient = 0.3\nsun = 0.7\n\
        [ground]\nmaterial = { color = [0.5, 0.5, 0.5], texture = \"none\", contrast = 0 }\n\
        [[obstacle]]\nshape = \"box\"\nsize = [0.6, 0.6, 1.5]\nat = [5, 1]\nmaterial = { color = [0.8, 0.6, 0.4], texture = \"none\", contrast = 0 }\n\
        [[obstacle]]\nshape = \"wall\"\nsize = [0.2, 2, 2.5]\nat = [11.4, -0.8]\nmaterial = { color = [0.6, 0.6, 0.6], texture = \"none\", contrast = 0 }\n\
        [[obstacle]]\nshape = \"box\"\nsize = [0.8, 0.8, 0.8]\nat = [10, -2]\nmaterial = { color = [0.3, 0.7, 0.5], texture = \"none\", contrast = 0 }\n";
    let (scene, rig, f) = render(scene_text);
    let [sx, sy, sz] = scene.light.sun_direction();
    let s = Vec3::new(sx as f32, sy as f32, sz as f32);
    let boxes: Vec<(Vec3, Vec3)> = scene
        .obstacles
        .iter()
        .map(|o| {
            let (p, h) = (o.start_position(), o.geometry().half_extents());
            let c = Vec3::new(p[0] as f32, p[1] as f32, h[2] as f32);
            let h = Vec3::new(h[0] as f32, h[1] as f32, h[2] as f32);
            (c - h, c + h)
        })
        .collect();
    let (ambient, sun) = (scene.light.ambient as f32, scene.light.sun as f32);
    let (mut judged, mut shadowed, mut shadowed_on_boxes, mut wrong) = (0, 0, 0, Vec::new());
    for i in 0..f.left.depth.len() {
        let (c, d) = (f.left.class[i], f.left.depth[i]);
        if !d.is_finite() || d > 40.0 || (c != class::GROUND && c != class::BOX) {
            continue;
        }
        let p = world_point(&rig, &scene, &f, i);
        // The surface's normal and albedo.
        let (n, albedo) = if c == class::GROUND {
            (Vec3::Z, scene.ground.material.color)
        } else {
            let (lo, hi) = boxes[f.left.instance[i] as usize - 1];
            let centre = (lo + hi) / 2.0;
            let q = (p - centre) / ((hi - lo) / 2.0);
            let axis = q.abs().max_element();
            if q.abs().cmpgt(Vec3::splat(axis - 0.02)).bitmask().count_ones() > 1 {
                continue; // an edge between two faces
            }
            let n = Vec3::select(q.abs().cmpge(Vec3::splat(axis)), q.signum(), Vec3::ZERO);
            (n, scene.obstacles[f.left.instance[i] as usize - 1].material.color)
        };
        let cos = n.dot(s).max(0.0);
        if cos == 0.0 {
            continue;
        }
        // Decided only if every point 8 cm around agrees (in the surface's plane).
        let (t1, t2) = (n.any_orthonormal_pair().0 * 0.08, n.any_orthonormal_pair().1 * 0.08);
        let verdicts: Vec<bool> = [Vec3::ZERO, t1, -t1, t2, -t2, t1 + t2, t1 - t2, t2 - t1, -t1 - t2]
            .iter()
            .map(|&o| sun_blocked(p + o + n * 1e-3, s, &boxes))
            .collect();
        if verdicts.iter().any(|&v| v != verdicts[0]) {
            continue;
        }
        let light = if verdicts[0] { ambient } else { ambient + sun * cos };
        judged += 1;
        if verdicts[0] {
            shadowed += 1;
            shadowed_on_boxes += (c == class::BOX) as usize;
        }
        for ch in 0..3 {
            let want = (albedo[ch] as f32 * light * 255.0).round();
            let got = f.left.rgb[3 * i + ch] as f32;
            if (got - want).abs() > 1.0 {
                wrong.push((i, ch, got, want, verdicts[0]));
            }
        }
    }
    assert!(judged > 100_000, "{judged} pixels judged");
    eprintln!("{judged} judged, {shadowed} shadowed ({shadowed_on_boxes} on boxes), {} wrong", wrong.len());
    assert!(shadowed > 3_000 && shadowed_on_boxes > 300, "{shadowed} shadowed pixels, {shadowed_on_boxes} on boxes");
    assert!(
        wrong.len() * 1000 < judged,
        "{} of {judged} pixels lit wrongly, e.g. {:?}",
        wrong.len(),
        &wrong[..wrong.len().min(5)]
    );
}

/// The sky is the gradient between its horizon and zenith colours by each view ray's
/// elevation; the flat default sky is the clear colour, as before shadows and gradients.
#[test]
fn the_sky_is_a_gradient_by_elevation() {
    let (scene, rig, f) =
        render("[light]\nsky_horizon = [0.9, 0.8, 0.7]\nsky_zenith = [0.1, 0.3, 0.8]\n[rig]\npitch_deg = -30\n");
    let k = rig.intrinsics;
    let robot = Vec3::new(0.0, 0.0, scene.robot.size[2] as f32 / 2.0);
    let pose = rig.eye_poses(robot, Quat::IDENTITY)[0];
    let mut sky = 0;
    for i in (0..f.left.class.len()).step_by(97) {
        if f.left.class[i] != class::NONE {
            continue;
        }
        sky += 1;
        let (u, v) = ((i % k.width as usize) as f32, (i / k.width as usize) as f32);
        let ray = pose.transform_vector3(Vec3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0)).normalize();
        for ch in 0..3 {
            let (h, z) = (scene.light.sky_horizon[ch] as f32, scene.light.sky_zenith[ch] as f32);
            let want = ((h + (z - h) * ray.z.clamp(0.0, 1.0)) * 255.0).round();
            let got = f.left.rgb[3 * i + ch] as f32;
            assert!((got - want).abs() <= 1.0, "pixel {i} channel {ch}: {got} vs {want}");
        }
    }
    assert!(sky > 1000, "{sky} sky pixels checked");
    let (_, _, flat) = render("");
    assert_eq!(&flat.left.rgb[..3], &[140, 178, 230], "the default sky");
}

/// An obstacle's class is its `class` when it names one (any shape), else its shape's: the
/// renderer writes it on every pixel of the object.
#[test]
fn an_obstacle_is_rendered_as_the_class_it_names() {
    let (_, _, f) = render(
        "[[obstacle]]\nshape = \"capsule\"\nradius = 0.25\nheight = 1.7\nat = [4, 0.6]\nclass = \"person\"\n\
         [[obstacle]]\nshape = \"box\"\nsize = [0.3, 0.3, 0.7]\nat = [4, -0.6]\nclass = \"traffic-cone\"\n\
         [[obstacle]]\nshape = \"cylinder\"\nradius = 0.1\nheight = 1\nat = [5, 1.6]\n",
    );
    let count = |c: u8| f.left.class.iter().filter(|&&k| k == c).count();
    assert!(count(class::PERSON) > 2000 && count(class::TRAFFIC_CONE) > 2000 && count(class::CYLINDER) > 500);
    assert_eq!(count(class::BOX), 0, "the box is a cone");
    for (instance, want) in [(1, class::PERSON), (2, class::TRAFFIC_CONE), (3, class::CYLINDER)] {
        let mut of: Vec<u8> =
            f.left.instance.iter().zip(&f.left.class).filter(|(i, _)| **i == instance).map(|(_, c)| *c).collect();
        of.dedup();
        assert_eq!(of, [want], "object {instance}");
    }
}

/// A baked material (`asphalt`, 2 m tiles) on the ground: textured where it is near (block
/// matching's texture), filtered to the same mean where it is far (the mip chain keeps the
/// mean instead of aliasing), and the depth is the ground's wherever it is drawn — a
/// material changes the colour only.
#[test]
fn baked_ground_is_textured_near_and_filtered_far() {
    let text = "[ground.material]\ntexture = \"asphalt\"\ncolor = [0.5, 0.5, 0.5]\nscale = 2.0\n";
    let (_, _, baked) = render(text);
    let (_, _, noise) = render("");
    assert_eq!(baked.left.depth, noise.left.depth);
    assert_eq!(baked.left.class, noise.left.class);
    let w = baked.intrinsics.width as usize;
    let rows = |r: std::ops::Range<usize>| {
        let v: Vec<f64> = r.flat_map(|y| baked.left.grey[y * w..(y + 1) * w].iter().map(|&g| g as f64)).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        (mean, (v.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt())
    };
    let horizon = (0..baked.intrinsics.height as usize).find(|&y| baked.left.class[y * w] == class::GROUND).unwrap();
    let (near, far) =
        (rows(baked.intrinsics.height as usize - 40..baked.intrinsics.height as usize), rows(horizon + 1..horizon + 6));
    assert!(near.1 > 8.0, "textured near: sd {:.1}", near.1);
    assert!(far.1 < near.1 / 3.0, "filtered far: sd {:.1} against {:.1} near", far.1, near.1);
    assert!((far.0 / near.0 - 1.0).abs() < 0.05, "the same mean: {:.1} far, {:.1} near", far.0, near.0);
}
