//! # parallax-detect — the paper's object-level stereo obstacle detector
//!
//! Owns the method of S. Badrloo, *Fast and accurate obstacle detection based on stereo vision
//! and deep learning*: a panoptic [`Segmentation`] of the
//! left image → per object its convex hull, centroid and four extreme points → block
//! matching at those five points against the rectified right image → `Z = f·B/d` → object
//! depth (mean of the valid points; median as an option) → obstacle iff depth ≤ threshold
//! → binary [`ObstacleMask`].
//!
//! Input: a rectified [`StereoFrame`] (only its images and calibration; a segmenter may read
//! its ground truth) and a [`Segmentation`]. Output: [`Detections`]. Raw frames of a real
//! lens (distorted, eyes not parallel) are first rectified from their calibration by
//! [`rectify`], the detector's first step, as a real stereo pipeline's is.
//!
//! Must not: read the clock (callers time it), decide braking, or look at ground truth
//! except through its oracles, which diagnosis asks for: [`GtSegmenter`] and `oracle_depth`
//! (each keypoint's true depth in place of its match). Drivable classes (ground) are never
//! obstacles.
//!
//! Beyond the paper, each off by default: [`track`] (objects tracked across frames, filtered
//! depth with outlier gating) for `[detector] tracking = true`; a left–right consistency
//! check of every match (`lr_check`, [`MatchFailure::Inconsistent`]); and
//! `unmeasured = "obstacle"`, under which unknown is not free — a point whose best match is
//! the search range's end counts at its bound `f·B/(max_disparity + doffs)`, and a segment
//! of at least `unmeasured_area` of the image without any depth is an obstacle of unknown
//! depth ([`ObjectDetection::unmeasured`]). The bound is reported either way
//! ([`Keypoint::nearer_than`]).
//!
//! Also here, for comparison: the paper's "existing method", the pixel-level baseline
//! ([`dense`]: dense block matching → depth → threshold), which knows no objects or classes.

pub mod dense;
pub mod keypoints;
pub mod rectify;
pub mod segment;
pub mod stereo;
pub mod track;

pub use segment::GtSegmenter;
pub use stereo::BlockMatch;

use keypoints::RowSpans;
use parallax_scene::{DepthAggregate, DetectorSettings, ObstacleClass, Unmeasured, class};
use parallax_types::{
    Detections, KINDS, Keypoint, MatchFailure, ObjectDetection, ObstacleMask, Segment, Segmentation, StereoFrame,
};

/// The object-level detector. Keeps scratch buffers between frames.
pub struct Detector {
    config: DetectorSettings,
    matcher: BlockMatch,
    scratch: stereo::Scratch,
}

/// Per-segment geometry gathered in one pass over the label image: the candidate objects.
#[derive(Debug, Clone, PartialEq)]
pub struct Gathered {
    pub segment: Segment,
    pub spans: RowSpans,
}

impl Detector {
    pub fn new(config: DetectorSettings) -> Detector {
        let matcher = BlockMatch {
            window: config.window,
            max_disparity: config.max_disparity,
            uniqueness: config.uniqueness as f32,
            min_texture: config.min_texture as f32,
            lr_check: config.lr_check,
        };
        Detector { config, matcher, scratch: stereo::Scratch::default() }
    }

    /// Runs the whole method on `frame` given the left image's `segmentation`:
    /// [`Detector::gather`], [`Detector::measure`], [`obstacle_mask`].
    pub fn detect(&mut self, frame: &StereoFrame, segmentation: &Segmentation) -> Detections {
        let gathered = self.gather(segmentation);
        let objects = self.measure(frame, segmentation, &gathered);
        let mask = obstacle_mask(segmentation, &objects);
        Detections { objects, mask }
    }

    /// Candidate objects: every segment of an obstacle class (`obstacle_classes`, else every
    /// class but none and the drivable ones) of at least `min_area_px` pixels, with its
    /// per-row extent (one pass over the label image).
    pub fn gather(&self, segmentation: &Segmentation) -> Vec<Gathered> {
        gather(segmentation, self.config.min_area_px, self.config.obstacle_classes.as_deref())
    }

    /// The stereo stage: keypoints, block matching and depth for every candidate object.
    pub fn measure(&mut self, frame: &StereoFrame, seg: &Segmentation, gathered: &[Gathered]) -> Vec<ObjectDetection> {
        let k = frame.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let left = stereo::Grey { data: &frame.left.grey, width: w, height: h };
        let right = stereo::Grey { data: &frame.right.grey, width: w, height: h };
        let fb = k.fx * frame.baseline;
        let bound = fb / (self.config.max_disparity as f32 + k.doffs);
        let counts_unmeasured = self.config.unmeasured == Unmeasured::Obstacle;
        let large = (self.config.unmeasured_area * (w * h) as f64).ceil() as u32;
        gathered
            .iter()
            .map(|g| {
                let label = g.segment.label;
                let inside = |x: i32, y: i32| {
                    x >= 0
                        && y >= 0
                        && (x as usize) < w
                        && (y as usize) < h
                        && seg.labels[y as usize * w + x as usize] == label
                };
                let pts = keypoints::keypoints(&g.spans, self.config.keypoints, self.config.window, inside);
                let kps: [Keypoint; 5] = std::array::from_fn(|i| {
                    let (x, y) = pts[i];
                    let disparity = match self.config.oracle_depth {
                        // The oracle: the disparity of the true depth at the point's pixel (at
                        // infinity where it shows the sky).
                        true => {
                            let (px, py) = ((x.round() as usize).min(w - 1), (y.round() as usize).min(h - 1));
                            let z = frame.left.depth[py * w + px];
                            if z.is_finite() && z > 0.0 { Ok(fb / z - k.doffs) } else { Err(MatchFailure::NoDisparity) }
                        }
                        false => {
                            self.matcher.disparity(left, right, x.round() as i32, y.round() as i32, &mut self.scratch)
                        }
                    };
                    let nearer_than = (disparity == Err(MatchFailure::OutOfRange)).then_some(bound);
                    let measured = disparity.ok().map(|d| fb / (d + k.doffs));
                    let depth = measured.or(nearer_than.filter(|_| counts_unmeasured));
                    let ray = [(x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0];
                    let camera = depth.map(|z| ray.map(|r| r * z));
                    Keypoint { kind: KINDS[i], x, y, disparity, depth, nearer_than, ray, camera }
                });
                let depth = aggregate(&kps, self.config.aggregate);
                let unmeasured = counts_unmeasured && depth.is_none() && g.segment.area >= large;
                let obstacle = unmeasured || depth.is_some_and(|d| d as f64 <= self.config.threshold_m);
                let (class, area) = (g.segment.class, g.segment.area);
                ObjectDetection {
                    label,
                    class,
                    area,
                    keypoints: kps,
                    depth,
                    unmeasured,
                    obstacle,
                    closing_speed: None,
                    keypoints_placed: false,
                }
            })
            .collect()
    }
}

/// The object depth of its keypoints: mean or median of the valid ones.
pub fn aggregate(kps: &[Keypoint; 5], how: DepthAggregate) -> Option<f32> {
    let mut d: Vec<f32> = kps.iter().filter_map(|k| k.depth).collect();
    if d.is_empty() {
        return None;
    }
    Some(match how {
        DepthAggregate::Mean => d.iter().sum::<f32>() / d.len() as f32,
        DepthAggregate::Median => {
            d.sort_by(f32::total_cmp);
            let n = d.len();
            if n % 2 == 1 { d[n / 2] } else { (d[n / 2 - 1] + d[n / 2]) / 2.0 }
        }
    })
}

/// Row spans of every segment of at least `min_area` pixels of one of `classes` (none: every
/// class but none and the drivable ones).
fn gather(seg: &Segmentation, min_area: u32, classes: Option<&[ObstacleClass]>) -> Vec<Gathered> {
    let obstacle = |c: u8| match classes {
        Some(list) => list.iter().any(|k| k.id() == c),
        None => c != class::NONE && !class::is_drivable(c),
    };
    gather_where(seg, |s| obstacle(s.class) && s.area >= min_area)
}

/// Row spans of the segments `keep` picks, in the segmentation's order (one pass over the
/// label image): what the keypoints of a region are placed on.
pub fn gather_where(seg: &Segmentation, keep: impl Fn(&Segment) -> bool) -> Vec<Gathered> {
    let (w, h) = (seg.width as usize, seg.height as usize);
    let mut slot = vec![usize::MAX; u16::MAX as usize + 1];
    let mut out: Vec<Gathered> = Vec::new();
    for s in &seg.segments {
        if keep(s) {
            slot[s.label as usize] = out.len();
            out.push(Gathered { segment: *s, spans: RowSpans { y0: 0, spans: vec![(i32::MAX, i32::MIN); h] } });
        }
    }
    if out.is_empty() {
        return out;
    }
    for y in 0..h {
        let row = &seg.labels[y * w..(y + 1) * w];
        let mut x = 0;
        while x < w {
            let l = row[x];
            let start = x;
            while x < w && row[x] == l {
                x += 1;
            }
            let k = slot[l as usize];
            if k != usize::MAX {
                let s = &mut out[k].spans.spans[y];
                s.0 = s.0.min(start as i32);
                s.1 = s.1.max(x as i32 - 1);
            }
        }
    }
    for g in &mut out {
        let first = g.spans.spans.iter().position(|s| s.0 <= s.1).unwrap_or(0);
        let last = g.spans.spans.iter().rposition(|s| s.0 <= s.1).unwrap_or(0);
        g.spans.spans = g.spans.spans[first..=last].to_vec();
        g.spans.y0 = first as i32;
    }
    out
}

/// The binary obstacle image: pixels of segments whose object is an obstacle.
pub fn obstacle_mask(seg: &Segmentation, objects: &[ObjectDetection]) -> ObstacleMask {
    let mut is_obstacle = vec![false; u16::MAX as usize + 1];
    for o in objects.iter().filter(|o| o.obstacle) {
        is_obstacle[o.label as usize] = true;
    }
    let data = seg.labels.iter().map(|&l| if is_obstacle[l as usize] { 255 } else { 0 }).collect();
    ObstacleMask { width: seg.width, height: seg.height, data }
}

/// Pixel counts of an obstacle mask against a true one. For evaluation only: the detector
/// itself never sees ground truth.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PrecisionRecall {
    pub tp: u64,
    pub fp: u64,
    pub fn_: u64,
}

impl PrecisionRecall {
    pub fn add(&mut self, mask: &[u8], truth: &[bool]) {
        self.add_where(mask, truth, |_| true);
    }
    /// [`PrecisionRecall::add`] over the pixels `i` with `keep(i)` only (e.g. not ground).
    pub fn add_where(&mut self, mask: &[u8], truth: &[bool], keep: impl Fn(usize) -> bool) {
        for (i, (&m, &t)) in mask.iter().zip(truth).enumerate() {
            if !keep(i) {
                continue;
            }
            match (m != 0, t) {
                (true, true) => self.tp += 1,
                (true, false) => self.fp += 1,
                (false, true) => self.fn_ += 1,
                _ => {}
            }
        }
    }
    pub fn merge(&mut self, other: &PrecisionRecall) {
        self.tp += other.tp;
        self.fp += other.fp;
        self.fn_ += other.fn_;
    }
    /// `tp / (tp + fp)`; not applicable (None) when nothing was flagged.
    pub fn precision(&self) -> Option<f64> {
        ratio(self.tp, self.tp + self.fp)
    }
    /// `tp / (tp + fn)`; not applicable (None) when there was nothing to find.
    pub fn recall(&self) -> Option<f64> {
        ratio(self.tp, self.tp + self.fn_)
    }
}

/// Share of an object's true obstacle pixels a mask must cover for the object to count as
/// found ([`ObjectRecall`]), and of a flagged segment's pixels that must be true obstacle
/// pixels for it to count as correct ([`ObjectPrecision`]).
pub const OBJECT_OVERLAP: f64 = 0.5;

/// Object-level recall of an obstacle mask: of the true obstacle objects in view (instances
/// with at least `min_px` pixels whose true depth is within the threshold), how many the mask
/// covers on at least [`OBJECT_OVERLAP`] of those pixels (`found`), and how many it merely
/// touches (`touched`, one pixel: the looser count). For evaluation only, like [`PrecisionRecall`].
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObjectRecall {
    pub found: u64,
    #[serde(default)]
    pub touched: u64,
    pub total: u64,
}

impl ObjectRecall {
    /// Scores one frame: `truth` is the true obstacle mask, `instance` the true instance ids.
    pub fn add(&mut self, mask: &[u8], truth: &[bool], instance: &[u16], min_px: u32) {
        // Per instance: true obstacle pixels, and how many of them the mask covers.
        let mut near = std::collections::BTreeMap::<u16, (u32, u32)>::new();
        for ((&m, &t), &id) in mask.iter().zip(truth).zip(instance) {
            if t && id > 0 {
                let e = near.entry(id).or_default();
                e.0 += 1;
                e.1 += (m != 0) as u32;
            }
        }
        for (px, covered) in near.into_values().filter(|(px, _)| *px >= min_px) {
            self.total += 1;
            self.touched += (covered > 0) as u64;
            self.found += (covered as f64 >= OBJECT_OVERLAP * px as f64) as u64;
        }
    }
    pub fn merge(&mut self, o: &ObjectRecall) {
        self.found += o.found;
        self.touched += o.touched;
        self.total += o.total;
    }
    /// `found / total`; not applicable (None) when there was nothing to find.
    pub fn recall(&self) -> Option<f64> {
        ratio(self.found, self.total)
    }
}

/// Object-level precision of the detector: of the segments it flagged as obstacles, how many
/// are right — at least [`OBJECT_OVERLAP`] of their pixels are true obstacle pixels. For
/// evaluation only, like [`PrecisionRecall`].
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObjectPrecision {
    pub correct: u64,
    pub flagged: u64,
}

impl ObjectPrecision {
    /// Scores one frame's detections against the true obstacle mask.
    pub fn add(&mut self, seg: &Segmentation, detections: &Detections, truth: &[bool]) {
        let mut px = vec![(0u32, 0u32); u16::MAX as usize + 1];
        for (&l, &t) in seg.labels.iter().zip(truth) {
            px[l as usize].0 += 1;
            px[l as usize].1 += t as u32;
        }
        for o in detections.objects.iter().filter(|o| o.obstacle) {
            let (all, obstacle) = px[o.label as usize];
            self.flagged += 1;
            self.correct += (all > 0 && obstacle as f64 >= OBJECT_OVERLAP * all as f64) as u64;
        }
    }
    pub fn merge(&mut self, o: &ObjectPrecision) {
        self.correct += o.correct;
        self.flagged += o.flagged;
    }
    /// `correct / flagged`; not applicable (None) when nothing was flagged.
    pub fn precision(&self) -> Option<f64> {
        ratio(self.correct, self.flagged)
    }
}

/// `k / n`, or None for `n = 0`: a rate over nothing is not applicable, never 0 or 1.
fn ratio(k: u64, n: u64) -> Option<f64> {
    (n > 0).then(|| k as f64 / n as f64)
}

/// A rate as a percentage with one decimal (`97.1 %`), or `n/a` when not applicable.
pub fn percent(rate: Option<f64>) -> String {
    rate.map_or_else(|| "n/a".to_owned(), |r| format!("{:.1} %", 100.0 * r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use parallax_scene::KeypointMode;
    use parallax_types::{CameraImage, Intrinsics, KeypointKind};

    /// A synthetic rectified pair: textured background at disparity 4 px and a textured
    /// rectangle (segment 7) at disparity `d` px.
    fn synthetic(d: f32, rect: (usize, usize, usize, usize)) -> (StereoFrame, Segmentation) {
        let (w, h) = (320usize, 240usize);
        let k =
            Intrinsics { width: w as u32, height: h as u32, fx: 500.0, fy: 500.0, cx: 159.5, cy: 119.5, doffs: 0.0 };
        let tex = |x: f32, y: f32, seed: f32| {
            let v = (0.31 * x + 0.17 * y + seed).sin()
                + (0.13 * x - 0.29 * y + 2.0 * seed).sin()
                + (0.07 * x + 0.05 * y).sin();
            (128.0 + 35.0 * v).clamp(0.0, 255.0) as u8
        };
        let in_rect = |x: usize, y: usize| x >= rect.0 && x <= rect.1 && y >= rect.2 && y <= rect.3;
        let mut left = CameraImage::default();
        let mut right = CameraImage::default();
        let mut labels = vec![0u16; w * h];
        for y in 0..h {
            for x in 0..w {
                let g = if in_rect(x, y) { tex(x as f32, y as f32, 1.0) } else { tex(x as f32, y as f32, 0.0) };
                left.grey.push(g);
                labels[y * w + x] = if in_rect(x, y) { 7 } else { GtSegmenter::GROUND_LABEL };
                // Right pixel u shows the left's content at u + disparity.
                let (xr, yr) = (x as f32, y as f32);
                let fg_x = xr + d;
                let g = if in_rect(fg_x.round() as usize, y) { tex(fg_x, yr, 1.0) } else { tex(xr + 4.0, yr, 0.0) };
                right.grey.push(g);
            }
        }
        let area = ((rect.1 - rect.0 + 1) * (rect.3 - rect.2 + 1)) as u32;
        let seg = Segmentation {
            width: w as u32,
            height: h as u32,
            labels,
            segments: vec![
                Segment { label: 7, class: class::BOX, area },
                Segment { label: GtSegmenter::GROUND_LABEL, class: class::GROUND, area: (w * h) as u32 - area },
            ],
        };
        let frame = StereoFrame {
            time: 0.0,
            intrinsics: k,
            baseline: 0.1,
            left_pose: Default::default(),
            lens: Default::default(),
            left,
            right,
        };
        (frame, seg)
    }

    #[test]
    fn object_depth_from_known_disparity() {
        // d = 25 px with f·B = 50 → Z = 2.0 m: within 2.5 m, an obstacle.
        let (frame, seg) = synthetic(25.0, (140, 220, 80, 160));
        let mut det = Detector::new(DetectorSettings { keypoints: KeypointMode::Inset, ..Default::default() });
        let out = det.detect(&frame, &seg);
        assert_eq!(out.objects.len(), 1, "ground is never an object");
        let o = &out.objects[0];
        assert_eq!((o.keypoints[0].x, o.keypoints[0].y), (180.0, 120.0));
        assert_eq!((o.keypoints[1].x, o.keypoints[2].x), (145.0, 215.0), "inset by half a window");
        for kp in &o.keypoints {
            let d = kp.disparity.unwrap_or_else(|e| panic!("{:?}: {e:?}", kp.kind));
            assert!((d - 25.0).abs() < 0.3, "{:?}: {d}", kp.kind);
        }
        assert!((o.depth.unwrap() - 2.0).abs() < 0.03, "{:?}", o.depth);
        assert!(o.obstacle);
        let on = out.mask.data.iter().filter(|&&v| v == 255).count() as u32;
        assert_eq!(on, o.area);
        assert_eq!(out.mask.data[120 * 320 + 180], 255);
        assert_eq!(out.mask.data[10 * 320 + 10], 0);
    }

    #[test]
    fn camera_points_are_the_back_projected_keypoints() {
        // Centroid (180, 120), principal point (159.5, 119.5), f = 500 px, Z = 2 m.
        let (mut frame, seg) = synthetic(25.0, (140, 220, 80, 160));
        frame.intrinsics.fy = 400.0;
        let out = Detector::new(DetectorSettings { keypoints: KeypointMode::Inset, ..Default::default() })
            .detect(&frame, &seg);
        let c = &out.objects[0].keypoints[0];
        assert_eq!(c.ray, [20.5 / 500.0, 0.5 / 400.0, 1.0]);
        let [x, y, z] = c.camera.unwrap();
        assert!((z - 2.0).abs() < 0.01 && (x - 20.5 * z / 500.0).abs() < 1e-6 && (y - 0.5 * z / 400.0).abs() < 1e-6);
        // A point up and left of the principal point has negative x and y (y down).
        let top = &out.objects[0].keypoints[3];
        assert!(top.ray[1] < 0.0 && top.camera.unwrap()[1] < 0.0, "{top:?}");
    }

    #[test]
    fn inset_keypoints_of_a_segment_in_the_image_corner_keep_their_windows_inside() {
        // The rectangle reaches the right and bottom borders: pixels beyond them are not the
        // segment's, so the inset windows stop inside the image.
        let (frame, seg) = synthetic(25.0, (200, 319, 150, 239));
        let out = Detector::new(DetectorSettings { keypoints: KeypointMode::Inset, ..Default::default() })
            .detect(&frame, &seg);
        let o = &out.objects[0];
        let h = 5.0; // window 11
        for k in &o.keypoints {
            assert!(k.x.round() + h <= 319.0 && k.y.round() + h <= 239.0, "{:?} at ({}, {})", k.kind, k.x, k.y);
        }
        assert_eq!((o.keypoints[2].x.round(), o.keypoints[4].y.round()), (314.0, 234.0));
        // A band across the whole width: the pixel past the right border is not the next
        // row's first (which is the band's too).
        let (frame, seg) = synthetic(25.0, (0, 319, 100, 140));
        let config = DetectorSettings { keypoints: KeypointMode::Inset, ..Default::default() };
        let o = &Detector::new(config).detect(&frame, &seg).objects[0];
        assert!(o.keypoints[2].x.round() + 5.0 <= 319.0 && o.keypoints[1].x.round() - 5.0 >= 0.0, "{:?}", o.keypoints);
    }

    #[test]
    fn depth_adds_doffs_to_the_disparity() {
        // Middlebury convention Z = f·B/(d + doffs): d = 25 px, doffs = 25 px, f·B = 50 → 1.0 m.
        let (mut frame, seg) = synthetic(25.0, (140, 220, 80, 160));
        frame.intrinsics.doffs = 25.0;
        let out = Detector::new(DetectorSettings { keypoints: KeypointMode::Inset, ..Default::default() })
            .detect(&frame, &seg);
        let o = &out.objects[0];
        assert!((o.depth.unwrap() - 1.0).abs() < 0.02, "{:?}", o.depth);
        // The camera point uses the same depth.
        assert!((o.keypoints[0].camera.unwrap()[2] - 1.0).abs() < 0.02, "{:?}", o.keypoints[0].camera);
        // With doffs = −15 px the same disparity reads 50/10 = 5 m: beyond the threshold.
        frame.intrinsics.doffs = -15.0;
        let out = Detector::new(DetectorSettings { keypoints: KeypointMode::Inset, ..Default::default() })
            .detect(&frame, &seg);
        assert!((out.objects[0].depth.unwrap() - 5.0).abs() < 0.2, "{:?}", out.objects[0].depth);
        assert!(!out.objects[0].obstacle);
    }

    #[test]
    fn far_object_is_not_an_obstacle() {
        // d = 10 px → Z = 5 m.
        let (frame, seg) = synthetic(10.0, (140, 220, 80, 160));
        let out = Detector::new(DetectorSettings { keypoints: KeypointMode::Inset, ..Default::default() })
            .detect(&frame, &seg);
        let o = &out.objects[0];
        assert!((o.depth.unwrap() - 5.0).abs() < 0.2, "{:?}", o.depth);
        assert!(!o.obstacle);
        assert!(out.mask.data.iter().all(|&v| v == 0));
    }

    #[test]
    fn paper_extremes_straddle_the_background() {
        // On the border, half the window sees the background (d = 4): the paper's extreme
        // points can be corrupted; the centroid is not.
        let (frame, seg) = synthetic(25.0, (140, 220, 80, 160));
        let out = Detector::new(DetectorSettings::default()).detect(&frame, &seg);
        let o = &out.objects[0];
        assert_eq!((o.keypoints[1].x, o.keypoints[2].x), (140.0, 220.0));
        assert!((o.keypoints[0].disparity.unwrap() - 25.0).abs() < 0.3);
        let bad = o.keypoints[1..].iter().filter(|k| !matches!(k.disparity, Ok(d) if (d - 25.0).abs() < 0.5)).count();
        assert!(bad >= 1, "at least one border point is corrupted or rejected: {:?}", o.keypoints);
    }

    #[test]
    fn the_lr_check_rejects_border_points_whose_match_does_not_come_back() {
        // Paper keypoints on the rectangle's border: their windows straddle the background
        // (d = 4), which the rectangle (d = 25) occludes in part in the right image. A window
        // that mixes two depths does not match back to itself: the check rejects it even
        // where the one-way match happened to be right (the price of the check).
        let (frame, seg) = synthetic(25.0, (140, 220, 80, 160));
        let points = |lr_check: bool| {
            let out = Detector::new(DetectorSettings { lr_check, ..Default::default() }).detect(&frame, &seg);
            out.objects[0].keypoints
        };
        let (paper, checked) = (points(false), points(true));
        let wrong = |kps: &[Keypoint; 5]| {
            kps.iter().filter_map(|k| k.disparity.ok()).filter(|d| (d - 25.0).abs() >= 0.5).collect::<Vec<_>>()
        };
        assert!(paper.iter().all(|k| k.disparity != Err(MatchFailure::Inconsistent)));
        let rejected = checked.iter().filter(|k| k.disparity == Err(MatchFailure::Inconsistent)).count();
        assert!(rejected >= 1 && wrong(&checked).len() <= wrong(&paper).len(), "{paper:?}\n{checked:?}");
        // What it keeps wrong is a consistent match of the background itself (a window mostly
        // over the background: a segmentation-border problem no stereo check can see).
        assert!(wrong(&checked).iter().all(|d| (d - 4.0).abs() < 0.5), "{checked:?}");
        for (p, c) in paper.iter().zip(&checked) {
            if c.disparity != Err(MatchFailure::Inconsistent) {
                assert_eq!(p.disparity, c.disparity, "a point that passes is matched as before");
            }
        }
    }

    #[test]
    fn nearer_than_the_search_range_is_reported_and_counts_under_unmeasured_obstacle() {
        // The rectangle at 32 px, the search only to 30: its best match is the range's end.
        let (frame, seg) = synthetic(32.0, (140, 220, 80, 160));
        let config = DetectorSettings { keypoints: KeypointMode::Inset, max_disparity: 30, ..Default::default() };
        let bound = 50.0 / 30.0;
        let paper = Detector::new(config.clone()).detect(&frame, &seg);
        let o = &paper.objects[0];
        let near = o.keypoints.iter().filter(|k| k.nearer_than == Some(bound)).count();
        assert!(near >= 3, "{:?}", o.keypoints);
        assert!(o.keypoints.iter().all(|k| k.nearer_than.is_none() || k.depth.is_none()), "paper: no depth");
        let robust =
            Detector::new(DetectorSettings { unmeasured: Unmeasured::Obstacle, threshold_m: 1.8, ..config.clone() })
                .detect(&frame, &seg);
        let o = &robust.objects[0];
        assert_eq!(o.keypoints.iter().filter(|k| k.depth == Some(bound)).count(), near, "the bound is the depth");
        assert!(o.depth.unwrap() <= bound + 1e-6 && o.obstacle, "{:?}", o.depth);
        assert!(!paper.objects[0].obstacle || paper.objects[0].depth.is_some());
        // With Middlebury's doffs the bound is f·B/(max_disparity + doffs).
        let mut shifted = frame.clone();
        shifted.intrinsics.doffs = 10.0;
        let o = &Detector::new(config).detect(&shifted, &seg).objects[0];
        assert!(o.keypoints.iter().any(|k| k.nearer_than == Some(50.0 / 40.0)), "{:?}", o.keypoints);
    }

    #[test]
    fn a_large_segment_without_depth_is_not_free_under_unmeasured_obstacle() {
        // A flat (textureless) rectangle: every keypoint fails the texture test.
        let flat = |rect: (usize, usize, usize, usize)| {
            let (mut frame, seg) = synthetic(25.0, rect);
            for (i, l) in seg.labels.iter().enumerate() {
                if *l == 7 {
                    frame.left.grey[i] = 90;
                }
            }
            frame.right.grey.iter_mut().zip(&seg.labels).for_each(|(g, &l)| *g = if l == 7 { 90 } else { *g });
            (frame, seg)
        };
        let (frame, seg) = flat((100, 220, 60, 180));
        let inset = DetectorSettings { keypoints: KeypointMode::Inset, ..Default::default() };
        let paper = Detector::new(inset.clone()).detect(&frame, &seg);
        assert!(paper.objects[0].depth.is_none() && !paper.objects[0].obstacle, "paper: free space");
        let config = DetectorSettings { unmeasured: Unmeasured::Obstacle, ..inset };
        let robust = Detector::new(config.clone()).detect(&frame, &seg);
        let o = &robust.objects[0];
        assert!(o.keypoints.iter().all(|k| k.disparity == Err(MatchFailure::LowTexture)), "{:?}", o.keypoints);
        assert!(o.unmeasured && o.obstacle && o.depth.is_none());
        assert_eq!(robust.mask.data.iter().filter(|&&v| v == 255).count() as u32, o.area);
        // Under the share of the image (2 % of 320 × 240 = 1536 px) it stays unmeasured, not an obstacle.
        let (frame, seg) = flat((150, 180, 100, 130));
        let o = &Detector::new(config).detect(&frame, &seg).objects[0];
        assert!(o.area < 1536 && !o.unmeasured && !o.obstacle, "{} px", o.area);
    }

    #[test]
    fn the_depth_oracle_reads_each_keypoint_s_true_depth_where_matching_could_not() {
        // A flat rectangle: no keypoint matches. Its true depth 1.7 m, the sky beyond it.
        let (mut frame, seg) = synthetic(25.0, (100, 220, 60, 180));
        for (i, &l) in seg.labels.iter().enumerate() {
            if l == 7 {
                (frame.left.grey[i], frame.right.grey[i]) = (90, 90);
            }
        }
        frame.left.depth = seg.labels.iter().map(|&l| if l == 7 { 1.7 } else { f32::INFINITY }).collect();
        let inset = DetectorSettings { keypoints: KeypointMode::Inset, ..Default::default() };
        let o = &Detector::new(inset.clone()).detect(&frame, &seg).objects[0];
        assert!(o.depth.is_none() && !o.obstacle);
        let oracle = DetectorSettings { oracle_depth: true, ..inset };
        let o = &Detector::new(oracle.clone()).detect(&frame, &seg).objects[0];
        assert!(o.keypoints.iter().all(|k| k.depth.is_some_and(|z| (z - 1.7).abs() < 1e-5)), "{:?}", o.keypoints);
        assert!(o.obstacle, "within the 2.5 m threshold");
        // Where the truth is the sky, the point is at infinity: no depth.
        frame.left.depth.fill(f32::INFINITY);
        let o = &Detector::new(oracle).detect(&frame, &seg).objects[0];
        assert!(o.keypoints.iter().all(|k| k.disparity == Err(MatchFailure::NoDisparity)) && o.depth.is_none());
    }

    #[test]
    fn unmeasured_means_no_depth_at_all_and_at_least_the_documented_share() {
        // A large, textured rectangle 5 m away (10 px) under `unmeasured = "obstacle"`: it
        // has a depth, beyond the 2.5 m threshold: neither unmeasured nor an obstacle.
        let config = DetectorSettings { unmeasured: Unmeasured::Obstacle, ..Default::default() };
        let (frame, seg) = synthetic(10.0, (100, 220, 60, 180));
        let o = &Detector::new(config.clone()).detect(&frame, &seg).objects[0];
        assert!(o.depth.is_some_and(|d| d > 2.5) && !o.unmeasured && !o.obstacle, "{:?}", o.depth);
        // A flat 40 × 30 rectangle (1200 px, no depth) against a share of exactly 1200 px
        // (1/64 of 320 × 240): unmeasured; against a share one pixel more: not.
        let (mut frame, seg) = synthetic(25.0, (140, 179, 100, 129));
        for (i, &l) in seg.labels.iter().enumerate() {
            if l == 7 {
                (frame.left.grey[i], frame.right.grey[i]) = (90, 90);
            }
        }
        let at = |share: f64| {
            let c = DetectorSettings { keypoints: KeypointMode::Inset, unmeasured_area: share, ..config.clone() };
            let o = Detector::new(c).detect(&frame, &seg).objects[0].clone();
            assert!(o.area == 1200 && o.depth.is_none(), "{} px, {:?}", o.area, o.depth);
            o.unmeasured
        };
        assert!(at(1.0 / 64.0), "exactly the share");
        assert!(!at(1201.0 / 76800.0), "one pixel short of it");
    }

    #[test]
    fn an_object_at_the_threshold_itself_is_an_obstacle() {
        // "Within the threshold" includes it: the same object with the threshold set to its
        // own depth is an obstacle, with the threshold a micrometre nearer it is not.
        let (frame, seg) = synthetic(20.0, (100, 220, 60, 180));
        let depth = Detector::new(DetectorSettings::default()).detect(&frame, &seg).objects[0].depth.unwrap() as f64;
        let at = |threshold_m: f64| {
            Detector::new(DetectorSettings { threshold_m, ..Default::default() }).detect(&frame, &seg).objects[0]
                .obstacle
        };
        assert!(at(depth) && !at(depth - 1e-6), "{depth}");
    }

    #[test]
    fn pixel_scores_count_merge_and_divide() {
        let mut a = PrecisionRecall::default();
        // mask: flagged, flagged, clear, clear, flagged; truth: yes, no, yes, no, yes.
        a.add(&[255, 255, 0, 0, 7], &[true, false, true, false, true]);
        assert_eq!(a, PrecisionRecall { tp: 2, fp: 1, fn_: 1 });
        let mut b = PrecisionRecall { tp: 3, fp: 4, fn_: 5 };
        b.merge(&a);
        assert_eq!(b, PrecisionRecall { tp: 5, fp: 5, fn_: 6 });
        assert_eq!((b.precision(), b.recall()), (Some(0.5), Some(5.0 / 11.0)));
        let mut c = PrecisionRecall::default();
        c.add_where(&[255, 255, 0], &[true, false, true], |i| i != 1);
        assert_eq!(c, PrecisionRecall { tp: 1, fp: 0, fn_: 1 }, "the left-out pixel is not counted");
        let none = PrecisionRecall { tp: 0, fp: 0, fn_: 3 };
        assert_eq!((none.precision(), none.recall()), (None, Some(0.0)), "nothing flagged: precision n/a");
        let mut o = ObjectRecall { found: 1, touched: 2, total: 3 };
        o.merge(&ObjectRecall { found: 4, touched: 5, total: 6 });
        assert_eq!(o, ObjectRecall { found: 5, touched: 7, total: 9 });
        assert_eq!(o.recall(), Some(5.0 / 9.0));
        let mut p = ObjectPrecision { correct: 1, flagged: 2 };
        p.merge(&ObjectPrecision { correct: 3, flagged: 5 });
        assert_eq!(p, ObjectPrecision { correct: 4, flagged: 7 });
        assert_eq!(p.precision(), Some(4.0 / 7.0));
        // How the report and the CLI print a rate.
        assert_eq!(
            (percent(Some(0.9714)), percent(Some(1.0)), percent(None)),
            ("97.1 %".into(), "100.0 %".into(), "n/a".into())
        );
    }

    #[test]
    fn gathered_spans_start_at_the_segment_s_first_row() {
        // Segment 7 on rows 5..=8 of a 10 × 12 image, columns 2..=4 (row 6: 3..=6).
        let (w, h) = (10usize, 12usize);
        let labels: Vec<u16> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let inside = (5..=8).contains(&y) && if y == 6 { (3..=6).contains(&x) } else { (2..=4).contains(&x) };
                if inside { 7 } else { 0 }
            })
            .collect();
        let area = labels.iter().filter(|&&l| l == 7).count() as u32;
        let seg = Segmentation {
            width: w as u32,
            height: h as u32,
            labels,
            segments: vec![Segment { label: 7, class: class::BOX, area }],
        };
        let g = gather(&seg, 1, None);
        assert_eq!(g.len(), 1);
        assert_eq!((g[0].spans.y0, g[0].spans.spans.clone()), (5, vec![(2, 4), (3, 6), (2, 4), (2, 4)]));
        assert!(gather(&seg, area + 1, None).is_empty(), "smaller than min_area_px");
        assert_eq!(gather(&seg, 1, Some(&[ObstacleClass::Box])).len(), 1, "a box among the obstacle classes");
        assert!(gather(&seg, 1, Some(&[ObstacleClass::Person, ObstacleClass::Car])).is_empty(), "a box is not counted");
    }

    #[test]
    fn objects_count_as_found_and_right_by_half_their_pixels() {
        // Four true obstacles of 10 px each (ids 1, 2, 3, 4); the mask covers 3 of the first, 7
        // of the second, exactly half of the third and none of the fourth. Six more pixels of
        // id 1 lie beyond the threshold (not true obstacle pixels), and six true pixels belong
        // to no instance; the mask covers all twelve.
        let id = |i: usize| match i {
            0..10 | 30..36 => 1,
            10..20 => 2,
            20..30 => 3,
            36..42 => 0,
            _ => 4,
        };
        let instance: Vec<u16> = (0..52).map(id).collect();
        let truth: Vec<bool> = (0..52).map(|i| !(30..36).contains(&i)).collect();
        let covered = |i: usize| i < 3 || (10..17).contains(&i) || (20..25).contains(&i) || (30..42).contains(&i);
        let mask: Vec<u8> = (0..52).map(|i| if covered(i) { 255 } else { 0 }).collect();
        let mut r = ObjectRecall::default();
        r.add(&mask, &truth, &instance, 5);
        assert_eq!(r, ObjectRecall { found: 2, touched: 3, total: 4 }, "half covered counts as found");
        r.add(&mask, &truth, &instance, 11); // all too small to count
        assert_eq!(r.total, 4);
        // Two flagged segments (labels 1, 2) of 10 px: 5 and 4 of them true obstacle pixels.
        let seg = Segmentation {
            width: 20,
            height: 1,
            labels: (0..20).map(|i| if i < 10 { 1 } else { 2 }).collect(),
            segments: vec![
                Segment { label: 1, class: class::BOX, area: 10 },
                Segment { label: 2, class: class::BOX, area: 10 },
            ],
        };
        let truth: Vec<bool> = (0..20).map(|i| i < 5 || (10..14).contains(&i)).collect();
        let flagged = |label: u16, obstacle: bool| ObjectDetection {
            label,
            class: class::BOX,
            area: 10,
            keypoints: [Keypoint {
                kind: KeypointKind::Centroid,
                x: 0.0,
                y: 0.0,
                disparity: Err(MatchFailure::LowTexture),
                depth: None,
                nearer_than: None,
                ray: [0.0, 0.0, 1.0],
                camera: None,
            }; 5],
            depth: Some(1.0),
            unmeasured: false,
            obstacle,
            closing_speed: None,
            keypoints_placed: false,
        };
        // Label 3 has no pixels in this segmentation (a detector out of step with it): flagged,
        // never correct.
        let dets = Detections {
            objects: vec![flagged(1, true), flagged(2, true), flagged(3, true)],
            mask: Default::default(),
        };
        let mut p = ObjectPrecision::default();
        p.add(&seg, &dets, &truth);
        assert_eq!(p, ObjectPrecision { correct: 1, flagged: 3 });
        let none = Detections { objects: vec![flagged(1, false)], mask: Default::default() };
        let mut q = ObjectPrecision::default();
        q.add(&seg, &none, &truth);
        assert_eq!(q.precision(), None, "nothing flagged: not applicable");
    }

    #[test]
    fn median_resists_one_bad_point() {
        let kp = |depth: Option<f32>| Keypoint {
            kind: KeypointKind::Centroid,
            x: 0.0,
            y: 0.0,
            disparity: Err(MatchFailure::LowTexture),
            depth,
            nearer_than: None,
            ray: [0.0, 0.0, 1.0],
            camera: None,
        };
        let kps = [kp(Some(2.0)), kp(Some(2.1)), kp(Some(1.9)), kp(Some(9.0)), kp(None)];
        assert_eq!(aggregate(&kps, DepthAggregate::Median), Some(2.05));
        assert_eq!(aggregate(&kps, DepthAggregate::Mean), Some(3.75));
        assert_eq!(aggregate(&[kp(None); 5], DepthAggregate::Mean), None);
        // Odd counts take the middle value: five, three and one valid depths.
        let five = [kp(Some(2.0)), kp(Some(9.0)), kp(Some(1.9)), kp(Some(2.2)), kp(Some(2.1))];
        assert_eq!(aggregate(&five, DepthAggregate::Median), Some(2.1));
        let three = [kp(Some(4.0)), kp(None), kp(Some(1.0)), kp(None), kp(Some(2.0))];
        assert_eq!(aggregate(&three, DepthAggregate::Median), Some(2.0));
        let one = [kp(None), kp(None), kp(Some(3.5)), kp(None), kp(None)];
        assert_eq!(aggregate(&one, DepthAggregate::Median), Some(3.5));
    }
}
