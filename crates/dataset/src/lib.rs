//! # parallax-dataset — rendered training and evaluation data in the COCO panoptic format
//!
//! Owns a family of randomised scenes (objects of several shapes, sizes, textures, distances
//! and bearings — some cut by the image border, some hiding others — on a textured ground,
//! under a random sun) and their export as COCO panoptic data: left images, PNG segment maps
//! (`id = R + 256·G + 256²·B`) and one JSON file with categories, images and segments (`id`,
//! `category_id`, `iscrowd`, `area`, `bbox`), so any standard panoptic tool reads it.
//!
//! Categories are the renderer's semantic classes (`docs/classes.md`): stuff `ground`,
//! `wall`; things `box`, `cylinder`, `sphere` — and with the richer world ([`Family::world`]:
//! the asset library, kerbs and thin poles, shadows, sky gradients, real lenses, images
//! rectified as the detector sees them, ramps, crests and bumps, baked ground materials)
//! every other class too. Sky is void (segment id 0).
//!
//! Must not: train or run a model. Deterministic: sample `i` of seed `s` is always the same.

use parallax_render::{Backend, RenderError, Renderer};

use parallax_scene::{Light, Material, Obstacle, Scene, ShapeKind, Texture, class};
use parallax_types::{Rig, StereoFrame};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Knobs of the scene family.
#[derive(Debug, Clone, PartialEq)]
pub struct Family {
    pub min_objects: u32,
    pub max_objects: u32,
    /// Obstacles are placed from 1.2 m to this far ahead (m).
    pub max_distance: f64,
    /// Largest number of walls per scene.
    pub max_walls: u32,
    /// The richer world on top of the primitives ([`richer_world`]): assets of the shipped
    /// library with their named classes, low and thin obstacles, shadows, sky gradients and
    /// real lenses. Off: the family the shipped model was trained on, sample for sample.
    pub world: bool,
}

impl Default for Family {
    fn default() -> Self {
        Family { min_objects: 1, max_objects: 8, max_distance: 12.0, max_walls: 2, world: false }
    }
}

fn material(rng: &mut ChaCha8Rng) -> Material {
    let texture = match rng.random_range(0..10) {
        0 => Texture::None,
        1 => Texture::Checker,
        _ => Texture::Noise,
    };
    Material {
        color: [rng.random_range(0.15..0.95), rng.random_range(0.15..0.95), rng.random_range(0.15..0.95)],
        texture,
        scale: rng.random_range(0.03..0.12),
        contrast: if texture == Texture::None { 0.0 } else { rng.random_range(0.5..0.9) },
    }
}

/// Scene `index` of the family for `seed`.
pub fn random_scene(family: &Family, seed: u64, index: u64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ index);
    let mut scene = Scene::from_str_named("", Path::new("<family>")).expect("the empty scene is valid");
    scene.name = format!("family-{seed}-{index}");
    scene.seed = rng.random();
    scene.robot.speed = 0.0;
    scene.light = Light {
        sun_azimuth_deg: rng.random_range(0.0..360.0),
        sun_elevation_deg: rng.random_range(20.0..80.0),
        ambient: rng.random_range(0.25..0.5),
        sun: rng.random_range(0.4..0.8),
        ..Light::default()
    };
    let g = rng.random_range(0.3..0.6);
    scene.ground.material = Material {
        color: [g + rng.random_range(0.0..0.1), g, g - rng.random_range(0.0..0.1)],
        texture: Texture::Noise,
        scale: rng.random_range(0.05..0.15),
        contrast: rng.random_range(0.4..0.9),
    };
    let objects = rng.random_range(family.min_objects..=family.max_objects);
    for _ in 0..objects {
        let x = rng.random_range(1.2..family.max_distance);
        // Up to 0.7·x sideways: the half field of view is ~0.58·x, so some are cut.
        let y = rng.random_range(-0.7..0.7) * x;
        let (shape, size, radius, height) = match rng.random_range(0..3) {
            0 => (
                ShapeKind::Box,
                Some([rng.random_range(0.2..1.2), rng.random_range(0.2..1.2), rng.random_range(0.2..1.4)]),
                None,
                None,
            ),
            1 => (ShapeKind::Cylinder, None, Some(rng.random_range(0.08..0.4)), Some(rng.random_range(0.3..1.8))),
            _ => (ShapeKind::Sphere, None, Some(rng.random_range(0.12..0.6)), None),
        };
        let yaw_deg = rng.random_range(0.0..90.0);
        scene.obstacles.push(Obstacle { size, radius, height, ..standing(shape, [x, y], yaw_deg, material(&mut rng)) });
    }
    let walls = rng.random_range(0..=family.max_walls);
    for _ in 0..walls {
        let size = Some([0.2, rng.random_range(2.0..8.0), rng.random_range(1.0..3.0)]);
        let at = [rng.random_range(4.0..16.0), rng.random_range(-5.0..5.0)];
        let yaw_deg = rng.random_range(-60.0..60.0);
        scene.obstacles.push(Obstacle { size, ..standing(ShapeKind::Wall, at, yaw_deg, material(&mut rng)) });
    }
    if family.world {
        richer_world(&mut scene, family, &mut rng);
    }
    scene
}

/// A still obstacle of `shape` on the ground at `at`, turned `yaw_deg`; its sizes to be set.
fn standing(shape: ShapeKind, at: [f64; 2], yaw_deg: f64, material: Material) -> Obstacle {
    Obstacle {
        name: None,
        shape,
        size: None,
        radius: None,
        height: None,
        at,
        elevation: 0.0,
        yaw_deg,
        material,
        motion: None,
        start: None,
        stop: None,
        mesh: None,
        scale: None,
        collider: None,
        class: None,
        trimesh: None,
    }
}

/// What [`Family::world`] adds to a scene, drawn after everything else (so the primitives
/// are those of the plain family): 0–4 assets of the library at 1.5 m to `max_distance` (a
/// person at a random point of its walk),
/// one kerb stone or thin pole in two scenes (low ≥ 8 cm and thin ≥ 5 cm obstacles, the
/// shipped model's blind spots), in half the scenes shadows, in half a sky gradient, in a
/// quarter a barrel lens (k1 from −0.35 to −0.05, which the export rectifies as the detector
/// does: the images are what the detector segments), in two of five terrain ([`terrain`]),
/// in half a baked ground material.
fn richer_world(scene: &mut Scene, family: &Family, rng: &mut ChaCha8Rng) {
    use parallax_scene::assets::LIBRARY;
    let place = |rng: &mut ChaCha8Rng| {
        let x = rng.random_range(1.5..family.max_distance);
        [x, rng.random_range(-0.6..0.6) * x]
    };
    let mesh = |asset: &parallax_scene::assets::Asset, at: [f64; 2], yaw_deg: f64, rng: &mut ChaCha8Rng| {
        // The asset's own colours, with a noise texture of random contrast over them.
        let material = Material { texture: Texture::Noise, contrast: rng.random_range(0.0..0.8), ..material(rng) };
        // An animated asset (the walking person) at a random point of its cycle.
        let rest = asset.mesh();
        let trimesh = match &rest.animation {
            Some(a) => std::sync::Arc::new(rest.posed(rng.random_range(0.0..a.duration_s))),
            None => rest,
        };
        Obstacle {
            mesh: Some(format!("assets/{}.glb", asset.name)),
            class: Some(asset.class),
            trimesh: Some(trimesh),
            ..standing(ShapeKind::Mesh, at, yaw_deg, material)
        }
    };
    for _ in 0..rng.random_range(0..=4) {
        let asset = &LIBRARY[rng.random_range(0..LIBRARY.len())];
        let (at, yaw) = (place(rng), rng.random_range(0.0..360.0));
        scene.obstacles.push(mesh(asset, at, yaw, rng));
    }
    if rng.random_bool(0.5) {
        let at = place(rng);
        if rng.random_bool(0.5) {
            let kerb = LIBRARY.iter().find(|a| a.name == "kerb").expect("the library has a kerb");
            let yaw = rng.random_range(60.0..120.0);
            scene.obstacles.push(mesh(kerb, at, yaw, rng));
        } else {
            let (radius, height) = (rng.random_range(0.025..0.06), rng.random_range(0.8..2.5));
            let pole = standing(ShapeKind::Cylinder, at, 0.0, material(rng));
            scene.obstacles.push(Obstacle { radius: Some(radius), height: Some(height), ..pole });
        }
    }
    scene.light.shadows = rng.random_bool(0.5);
    if rng.random_bool(0.5) {
        let horizon = rng.random_range(0.7..0.95);
        scene.light.sky_horizon = [horizon, horizon, rng.random_range(0.8..0.95)];
        scene.light.sky_zenith = [rng.random_range(0.2..0.4), rng.random_range(0.4..0.6), rng.random_range(0.7..0.9)];
    }
    if rng.random_bool(0.25) {
        scene.sensor.distortion = vec![rng.random_range(-0.35..-0.05), 0.0, 0.0, 0.0, 0.0];
    }
    if rng.random_bool(0.4) {
        scene.ground.terrain = Some(terrain(rng));
    }
    // In half the scenes the ground is a baked material instead of the noise: asphalt, grass,
    // gravel or lane markings, a little lighter or darker, hardly tinted.
    if rng.random_bool(0.5) {
        let baked = parallax_render::materials::BAKED;
        let g = rng.random_range(0.42..0.58);
        let tint = |rng: &mut ChaCha8Rng| g + rng.random_range(-0.03..0.03);
        scene.ground.material = Material {
            texture: baked[rng.random_range(0..baked.len())],
            color: [tint(rng), tint(rng), tint(rng)],
            scale: rng.random_range(1.5..4.0),
            contrast: 1.0,
        };
    }
}

/// Relief for [`richer_world`] (the camera always stands on level ground): a ramp ahead, the
/// camera on a ramp's top looking over its crest, or one to three bumps and dips clear of it.
fn terrain(rng: &mut ChaCha8Rng) -> parallax_scene::terrain::Terrain {
    use parallax_scene::terrain::{Bump, Ramp, Terrain};
    let mut t = Terrain::new(vec![], vec![]);
    let length = rng.random_range(3.0..8.0);
    let (width_m, edge_m) = (rng.random_range(3.0..12.0), rng.random_range(0.5..4.0));
    match rng.random_range(0..3) {
        0 => {
            let (x, y, yaw) =
                (rng.random_range(2.0..10.0), rng.random_range(-2.0..2.0), rng.random_range(-0.35f64..0.35));
            t.ramps.push(Ramp {
                from: [x, y],
                to: [x + length * yaw.cos(), y + length * yaw.sin()],
                rise: rng.random_range(0.1..0.6),
                top_m: rng.random_range(0.0..10.0),
                width_m,
                edge_m,
            });
        }
        1 => {
            // The crest ahead at 1–8 m; the top reaches back past the camera.
            let (behind, ahead) = (rng.random_range(2.0..6.0), rng.random_range(1.0..8.0));
            t.ramps.push(Ramp {
                from: [-behind - length, 0.0],
                to: [-behind, 0.0],
                rise: rng.random_range(0.2..0.6),
                top_m: behind + ahead,
                width_m: width_m.max(2.0 * behind),
                edge_m,
            });
        }
        _ => {
            for _ in 0..rng.random_range(1..=3) {
                let radius_m = rng.random_range(1.0..6.0);
                let x = rng.random_range(radius_m + 1.0..radius_m + 14.0);
                t.bumps.push(Bump {
                    at: [x, rng.random_range(-0.5..0.5) * x],
                    radius_m,
                    height: rng.random_range(-0.3..0.4),
                });
            }
        }
    }
    t
}

/// A COCO panoptic category.
#[derive(Debug, Clone, Serialize)]
pub struct Category {
    pub id: u8,
    pub name: &'static str,
    pub supercategory: &'static str,
    pub isthing: u8,
    pub color: [u8; 3],
}

/// The dataset's categories (ids are the renderer's class ids): the five classes of the
/// plain family, or with [`Family::world`] every class but none.
pub fn categories(family: &Family) -> Vec<Category> {
    let c = |id: u8, color: [u8; 3]| Category {
        id,
        name: class::name(id),
        supercategory: if class::is_thing(id) { "obstacle" } else { "stuff" },
        isthing: class::is_thing(id) as u8,
        color,
    };
    let mut all = vec![
        c(class::GROUND, [128, 110, 90]),
        c(class::WALL, [200, 200, 180]),
        c(class::BOX, [220, 80, 40]),
        c(class::CYLINDER, [40, 90, 220]),
        c(class::SPHERE, [40, 200, 60]),
    ];
    if family.world {
        // A colour per class, spread around the hue circle.
        all.extend((class::SPHERE + 1..class::COUNT as u8).map(|id| {
            let k = (id - class::SPHERE) as u32 * 37;
            c(id, [(k * 7 % 256) as u8, (k * 13 % 256) as u8, (k * 29 % 256) as u8])
        }));
    }
    all
}

/// One segment of a panoptic annotation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentInfo {
    pub id: u32,
    pub category_id: u8,
    pub area: u32,
    /// `[x, y, width, height]` in pixels.
    pub bbox: [u32; 4],
    pub iscrowd: u8,
}

/// Panoptic segment id of a pixel: the obstacle instance for things, `1000·class` for
/// stuff, 0 (void) for the sky.
pub fn segment_id(instance: u16, class_id: u8) -> u32 {
    match class_id {
        class::NONE => 0,
        c if !class::is_thing(c) => 1000 * c as u32,
        _ => instance as u32,
    }
}

/// Segment map (ids per pixel) and segments of the left image's ground truth.
pub fn panoptic_truth(frame: &StereoFrame) -> (Vec<u32>, Vec<SegmentInfo>) {
    let ids: Vec<u32> = frame.left.instance.iter().zip(&frame.left.class).map(|(&i, &c)| segment_id(i, c)).collect();
    let mut category = std::collections::HashMap::new();
    for (&id, &c) in ids.iter().zip(&frame.left.class) {
        category.insert(id, c);
    }
    let segments = segments_of(&ids, frame.intrinsics.width, |id| category[&id]);
    (ids, segments)
}

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error("writing {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("writing {path}: {source}")]
    Image { path: PathBuf, source: image::ImageError },
}

#[derive(Serialize)]
struct ImageEntry {
    id: u64,
    file_name: String,
    width: u32,
    height: u32,
}

#[derive(Serialize)]
struct Annotation {
    image_id: u64,
    file_name: String,
    segments_info: Vec<SegmentInfo>,
}

/// A COCO panoptic folder being written: `images/` (optional), `panoptic/`, `panoptic.json`.
struct CocoWriter {
    dir: PathBuf,
    images: Vec<ImageEntry>,
    annotations: Vec<Annotation>,
}

impl CocoWriter {
    fn create(dir: &Path, with_images: bool) -> Result<CocoWriter, DatasetError> {
        let subs: &[&str] = if with_images { &["images", "panoptic"] } else { &["panoptic"] };
        for sub in subs {
            let d = dir.join(sub);
            std::fs::create_dir_all(&d).map_err(|source| DatasetError::Io { path: d.clone(), source })?;
        }
        Ok(CocoWriter { dir: dir.to_owned(), images: vec![], annotations: vec![] })
    }

    /// Adds image `id`: its segment map (`ids`, `w × h`), segments and, optionally, the RGB image.
    fn add(
        &mut self,
        id: u64,
        w: u32,
        h: u32,
        ids: &[u32],
        segments_info: Vec<SegmentInfo>,
        rgb: Option<&[u8]>,
    ) -> Result<(), DatasetError> {
        let name = format!("{id:06}.png");
        let save = |path: PathBuf, data: &[u8]| {
            image::save_buffer(&path, data, w, h, image::ColorType::Rgb8)
                .map_err(|source| DatasetError::Image { path, source })
        };
        if let Some(rgb) = rgb {
            save(self.dir.join("images").join(&name), rgb)?;
        }
        let png: Vec<u8> = ids.iter().flat_map(|&id| [id as u8, (id >> 8) as u8, (id >> 16) as u8]).collect();
        save(self.dir.join("panoptic").join(&name), &png)?;
        self.images.push(ImageEntry { id, file_name: name.clone(), width: w, height: h });
        self.annotations.push(Annotation { image_id: id, file_name: name, segments_info });
        Ok(())
    }

    fn finish(self, description: String, family: &Family) -> Result<PathBuf, DatasetError> {
        let json = serde_json::json!({
            "info": { "description": description, "version": "1" },
            "licenses": [],
            "categories": categories(family),
            "images": self.images,
            "annotations": self.annotations,
        });
        let path = self.dir.join("panoptic.json");
        std::fs::write(&path, serde_json::to_vec(&json).expect("JSON serialises"))
            .map_err(|source| DatasetError::Io { path: path.clone(), source })?;
        Ok(path)
    }
}

/// Segments (COCO form) of a segment-id map whose ids map to categories through `category`.
fn segments_of(ids: &[u32], w: u32, category: impl Fn(u32) -> u8) -> Vec<SegmentInfo> {
    let mut by_id: std::collections::BTreeMap<u32, (u32, [u32; 4])> = std::collections::BTreeMap::new();
    for (p, &id) in ids.iter().enumerate() {
        if id == 0 {
            continue;
        }
        let (x, y) = (p as u32 % w, p as u32 / w);
        let e = by_id.entry(id).or_insert((0, [x, y, x, y]));
        e.0 += 1;
        e.1 = [e.1[0].min(x), e.1[1].min(y), e.1[2].max(x), e.1[3].max(y)];
    }
    by_id
        .into_iter()
        .map(|(id, (area, b))| SegmentInfo {
            id,
            category_id: category(id),
            area,
            bbox: [b[0], b[1], b[2] - b[0] + 1, b[3] - b[1] + 1],
            iscrowd: 0,
        })
        .collect()
}

/// Renders `count` scenes of `family` for `seed` into `dir` (`images/`, `panoptic/`,
/// `panoptic.json`). `progress` gets the number done.
pub fn export(
    dir: &Path,
    family: &Family,
    count: u64,
    seed: u64,
    backend: Backend,
    mut progress: impl FnMut(u64),
) -> Result<PathBuf, DatasetError> {
    let mut out = CocoWriter::create(dir, true)?;
    let rig = Rig::from_scene(&random_scene(family, seed, 0));
    let (w, h) = (rig.intrinsics.width, rig.intrinsics.height);
    let mut renderer = Renderer::new(w, h, backend)?;
    let mut frame = StereoFrame::new(&rig);
    let mut rectify = parallax_detect::rectify::Rectify::new(true);
    for i in 0..count {
        parallax_sim::render_initial(&random_scene(family, seed, i), &mut renderer, &mut frame);
        // Through a real lens, the images the detector segments: rectified.
        rectify.apply(&mut frame);
        let (ids, segments) = panoptic_truth(&frame);
        out.add(i, w, h, &ids, segments, Some(&frame.left.rgb))?;
        progress(i + 1);
    }
    out.finish(format!("Parallax rendered panoptic data, seed {seed}"), family)
}

/// What [`evaluate`] measured.
#[derive(Debug, Clone)]
pub struct Evaluation {
    pub pq: parallax_panoptic::pq::PanopticQuality,
    /// Pixel precision / recall of the detector's obstacle mask against the ground-truth
    /// obstacle mask (non-drivable pixels whose true depth is within the threshold), with
    /// the evaluated segmenter and with the GT segmenter, on the same frames.
    pub mask_segmenter: parallax_detect::PrecisionRecall,
    pub mask_gt: parallax_detect::PrecisionRecall,
    /// Wall-clock seconds per frame spent in the evaluated segmenter (median).
    pub segment_s: f64,
}

/// Renders `count` held-out scenes of `family` for `seed`, segments each left image with
/// `segmenter`, and measures panoptic quality against the renderer's truth and the whole
/// detector's obstacle mask (with this segmenter and with the oracle). With `export`, the
/// predictions are also written there in the COCO panoptic format (for an independent PQ).
#[expect(
    clippy::too_many_arguments,
    reason = "the held-out set, the segmenter and detector under test, the renderer, the export folder and progress: each its own input"
)]
pub fn evaluate(
    family: &Family,
    seed: u64,
    count: u64,
    segmenter: &mut dyn parallax_types::Segmenter,
    detector: &parallax_scene::DetectorSettings,
    backend: Backend,
    export: Option<&Path>,
    mut progress: impl FnMut(u64),
) -> Result<Evaluation, Box<dyn std::error::Error>> {
    use parallax_detect::{Detector, GtSegmenter};
    use parallax_types::Segmenter;
    use std::collections::HashMap;
    let rig = Rig::from_scene(&random_scene(family, seed, 0));
    let (w, h) = (rig.intrinsics.width, rig.intrinsics.height);
    let mut renderer = Renderer::new(w, h, backend)?;
    let mut frame = StereoFrame::new(&rig);
    let mut det = Detector::new(detector.clone());
    let mut out = export.map(|d| CocoWriter::create(d, false)).transpose()?;
    let mut eval = Evaluation {
        pq: Default::default(),
        mask_segmenter: Default::default(),
        mask_gt: Default::default(),
        segment_s: 0.0,
    };
    let mut times = Vec::new();
    let mut rectify = parallax_detect::rectify::Rectify::new(true);
    for i in 0..count {
        parallax_sim::render_initial(&random_scene(family, seed, i), &mut renderer, &mut frame);
        rectify.apply(&mut frame);
        let (truth_ids, truth_segments) = panoptic_truth(&frame);
        let truth_cats: HashMap<u32, u8> = truth_segments.iter().map(|s| (s.id, s.category_id)).collect();
        let t = std::time::Instant::now();
        let seg = segmenter.segment(&frame)?;
        times.push(t.elapsed().as_secs_f64());
        // Stuff is one segment per class (COCO panoptic): merge a segmenter's stuff segments.
        let class_of: HashMap<u16, u8> = seg.segments.iter().map(|s| (s.label, s.class)).collect();
        let pred_ids: Vec<u32> = seg
            .labels
            .iter()
            .map(|&l| match class_of.get(&l) {
                Some(&c) if c != class::NONE && !class::is_thing(c) => segment_id(0, c),
                Some(_) => l as u32,
                None => 0,
            })
            .collect();
        let pred_cats: HashMap<u32, u8> = seg
            .segments
            .iter()
            .map(|s| (if class::is_thing(s.class) { s.label as u32 } else { segment_id(0, s.class) }, s.class))
            .collect();
        eval.pq.add(
            &parallax_panoptic::pq::Labelling { ids: &truth_ids, categories: &truth_cats },
            &parallax_panoptic::pq::Labelling { ids: &pred_ids, categories: &pred_cats },
        );
        let obstacle_truth = frame.left.obstacle_truth(detector.threshold_m as f32);
        eval.mask_segmenter.add(&det.detect(&frame, &seg).mask.data, &obstacle_truth);
        eval.mask_gt.add(&det.detect(&frame, &GtSegmenter.segment(&frame)?).mask.data, &obstacle_truth);
        if let Some(out) = out.as_mut() {
            out.add(i, w, h, &pred_ids, segments_of(&pred_ids, w, |id| pred_cats[&id]), None)?;
        }
        progress(i + 1);
    }
    if let Some(out) = out {
        out.finish(format!("Parallax predictions by {}, seed {seed}", segmenter.name()), family)?;
    }
    times.sort_by(f64::total_cmp);
    eval.segment_s = times.get(times.len() / 2).copied().unwrap_or(0.0);
    Ok(eval)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn family_is_deterministic_and_valid() {
        let f = Family::default();
        assert_eq!(random_scene(&f, 3, 7), random_scene(&f, 3, 7));
        assert_ne!(random_scene(&f, 3, 7), random_scene(&f, 4, 7));
        for i in 0..50 {
            let s = random_scene(&f, 1, i);
            let text = serde_json::to_string(&s).unwrap();
            assert!(!text.is_empty());
            assert!((1..=10).contains(&s.obstacles.len()));
        }
    }

    #[test]
    fn segment_ids_split_things_and_stuff() {
        assert_eq!(segment_id(0, class::NONE), 0);
        assert_eq!(segment_id(0, class::GROUND), 1000);
        assert_eq!(segment_id(4, class::WALL), 2000);
        assert_eq!(segment_id(4, class::BOX), 4);
        assert_eq!(segment_id(4, class::FENCE), 13_000, "a fence is stuff");
        assert_eq!(segment_id(4, class::PERSON), 4);
    }

    /// The richer world keeps the plain family's primitives and adds to them: assets of
    /// every class of the library, kerbs and thin poles, shadows and lenses in some scenes.
    #[test]
    fn the_richer_world_adds_assets_light_and_lenses_to_the_plain_family() {
        let (plain, world) = (Family::default(), Family { world: true, ..Default::default() });
        let (mut classes, mut shadows, mut lenses, mut thin, mut relief) =
            (std::collections::BTreeSet::new(), 0, 0, 0, 0);
        for i in 0..200 {
            let (p, w) = (random_scene(&plain, 1, i), random_scene(&world, 1, i));
            assert_eq!(
                w.obstacles[..p.obstacles.len()],
                p.obstacles[..],
                "scene {i}: the primitives are the plain family's"
            );
            assert_eq!(w, random_scene(&world, 1, i), "deterministic");
            classes.extend(w.obstacles.iter().map(|o| o.class()));
            shadows += w.light.shadows as usize;
            lenses += !w.sensor.distortion.is_empty() as usize;
            thin += w.obstacles.iter().filter(|o| o.radius.is_some_and(|r| r < 0.06)).count();
            if let Some(t) = &w.ground.terrain {
                relief += 1;
                // The camera stands on level ground (its pose is the robot's at rest, unpitched).
                let [x, y] = w.robot.start;
                let h = t.height(x, y);
                for (dx, dy) in [(0.5, 0.0), (-0.5, 0.0), (0.0, 0.5), (0.0, -0.5)] {
                    assert!((t.height(x + dx, y + dy) - h).abs() < 1e-6, "scene {i}: level under the robot");
                }
            }
        }
        for c in [
            class::PERSON,
            class::CAR,
            class::BICYCLE,
            class::TRAFFIC_CONE,
            class::PALLET,
            class::KERB,
            class::BOLLARD,
            class::FENCE,
            class::STEP,
        ] {
            assert!(classes.contains(&c), "{}", class::name(c));
        }
        assert!((70..130).contains(&shadows) && (30..75).contains(&lenses) && thin > 20, "{shadows} {lenses} {thin}");
        assert!((55..105).contains(&relief), "{relief} scenes of 200 with terrain");
        let baked = (0..200)
            .filter(|&i| {
                parallax_render::materials::layer(random_scene(&world, 1, i).ground.material.texture).is_some()
            })
            .count();
        assert!((70..130).contains(&baked), "{baked} scenes of 200 on a baked ground");
        assert_eq!(categories(&world).len(), class::COUNT - 1, "every class but none");
        assert_eq!(categories(&plain).len(), 5);
    }
}
