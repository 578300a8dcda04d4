//! Tracking across frames (`[detector] tracking = true`; off in the paper's per-frame mode):
//! objects associated from frame to frame by image overlap, each with a filtered depth and
//! closing rate (an alpha–beta filter), so that one bad frame — one corrupted keypoint in
//! the mean of five, a frame without a match — cannot flip a decision.
//!
//! A new track starts at the median of its keypoint depths, closing at the robot's own
//! speed (a static world is the prior). The measurement is the mean of the object's keypoint depths that
//! fall inside the gate around the prediction, so two good keypoints outvote three that
//! matched the background — unless three or more keypoints agree with each other and not
//! with the track, which outvote the few that do (the track may have locked onto a false
//! match). A rejected frame leaves the track coasting on its prediction; two rejected frames
//! in a row on which such a majority agrees, or three whose readings agree, restart the track
//! there (the object really is elsewhere). An object with no valid depth on this
//! frame keeps its track's predicted depth: a segment the tracker knows is never free space.
//!
//! Input: the frame's [`Detections`], its capture time and the robot's odometry speed.
//! Output: the same detections with tracked depths, closing speeds (the object's own speed
//! toward the robot: the negated range rate less the robot's speed), obstacle verdicts, keypoint camera
//! points only where they agree with the track (at the tracked depth when coasting), and the
//! obstacle mask redrawn.

use crate::obstacle_mask;
use parallax_types::{Detections, Intrinsics, ObjectDetection, Segmentation};

/// Filter gains and gates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackConfig {
    /// Weight of a measurement in the depth estimate.
    pub alpha: f32,
    /// Weight of a measurement's residual in the closing rate (per frame).
    pub beta: f32,
    /// A measurement is accepted within `max(gate_m, gate_fraction · predicted depth)`.
    pub gate_m: f32,
    pub gate_fraction: f32,
    /// Rejections in a row after which a track restarts at the measurement.
    pub restart_after: u32,
    /// A track not seen for this long is dropped (s).
    pub forget_s: f64,
}

impl Default for TrackConfig {
    fn default() -> Self {
        TrackConfig { alpha: 0.5, beta: 0.2, gate_m: 0.5, gate_fraction: 0.2, restart_after: 3, forget_s: 0.5 }
    }
}

#[derive(Debug, Clone, PartialEq)]
struct Track {
    /// Image box of the object's keypoints when last seen: x0, y0, x1, y1.
    bbox: [f32; 4],
    depth: f32,
    /// d(depth)/dt (m/s; negative when closing).
    rate: f32,
    time: f64,
    /// Readings rejected in a row.
    rejected: Vec<Rejected>,
}

/// A reading the track did not take.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rejected {
    time: f64,
    depth: f32,
    /// Three or more of the object's keypoints agreed on it.
    majority: bool,
}

/// The tracks of one run.
#[derive(Debug, Clone, Default)]
pub struct Tracker {
    config: TrackConfig,
    tracks: Vec<Track>,
}

/// Bounding box of an object's keypoints (they include its extreme points).
fn bbox(o: &ObjectDetection) -> [f32; 4] {
    let xs = o.keypoints.iter().map(|k| k.x);
    let ys = o.keypoints.iter().map(|k| k.y);
    [
        xs.clone().fold(f32::INFINITY, f32::min),
        ys.clone().fold(f32::INFINITY, f32::min),
        xs.fold(f32::NEG_INFINITY, f32::max),
        ys.fold(f32::NEG_INFINITY, f32::max),
    ]
}

/// Intersection over union of two boxes (pixel-inclusive).
fn iou(a: [f32; 4], b: [f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0]) + 1.0).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1]) + 1.0).max(0.0);
    let area = |r: [f32; 4]| (r[2] - r[0] + 1.0) * (r[3] - r[1] + 1.0);
    let inter = w * h;
    inter / (area(a) + area(b) - inter)
}

/// The median of an object's valid keypoint depths (the detector's own `median` aggregate):
/// a track starts (and restarts) there, where one corrupted keypoint cannot drag it as it
/// drags the mean.
fn median_depth(o: &ObjectDetection) -> Option<f32> {
    crate::aggregate(&o.keypoints, parallax_scene::DepthAggregate::Median)
}

/// The mean of the largest group of an object's keypoint depths that agree with their median
/// (within the gate), and its size, when at least three do.
fn majority(o: &ObjectDetection, c: TrackConfig) -> Option<(f32, usize)> {
    let m = median_depth(o)?;
    let gate = c.gate_m.max(c.gate_fraction * m);
    let near: Vec<f32> = o.keypoints.iter().filter_map(|k| k.depth).filter(|d| (d - m).abs() <= gate).collect();
    (near.len() >= 3).then(|| (near.iter().sum::<f32>() / near.len() as f32, near.len()))
}

/// Whether the last rejected readings agree with each other (each within the gate of the
/// one before, moved on at the robot's speed), so that the object is there: two in a row
/// that a majority of keypoints read, or `restart_after` of any kind.
fn restart_agrees(rejected: &[Rejected], c: TrackConfig, ego_speed: f32) -> bool {
    let agree = |run: &[Rejected]| {
        run.windows(2).all(|w| {
            let expected = w[0].depth - ego_speed * (w[1].time - w[0].time) as f32;
            (w[1].depth - expected).abs() <= c.gate_m.max(c.gate_fraction * expected)
        })
    };
    let last = |n: usize| &rejected[rejected.len().saturating_sub(n)..];
    let n = c.restart_after as usize;
    (rejected.len() >= 2 && last(2).iter().all(|r| r.majority) && agree(last(2)))
        || (rejected.len() >= n && agree(last(n)))
}

impl Tracker {
    pub fn new(config: TrackConfig) -> Tracker {
        Tracker { config, tracks: vec![] }
    }

    /// Associates `detections` (captured at `time`, the robot at `ego_speed`) with the
    /// tracks, updates them and writes the tracked depths back; `threshold_m` is the
    /// detector's obstacle threshold, `segmentation` redraws the mask.
    pub fn update(
        &mut self,
        time: f64,
        ego_speed: f32,
        k: &Intrinsics,
        threshold_m: f64,
        segmentation: &Segmentation,
        detections: &mut Detections,
    ) {
        let c = self.config;
        self.tracks.retain(|t| time - t.time <= c.forget_s + 1e-9);
        let mut taken = vec![false; self.tracks.len()];
        let mut born = vec![];
        for o in detections.objects.iter_mut() {
            let b = bbox(o);
            let best = self
                .tracks
                .iter()
                .enumerate()
                .filter(|(i, _)| !taken[*i])
                .map(|(i, t)| (i, iou(b, t.bbox)))
                .filter(|&(_, v)| v >= 0.2)
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let depth = match best {
                Some((i, _)) => {
                    taken[i] = true;
                    let t = &mut self.tracks[i];
                    let dt = (time - t.time) as f32;
                    let predicted = (t.depth + t.rate * dt).max(0.0);
                    let gate = c.gate_m.max(c.gate_fraction * predicted);
                    let inliers: Vec<f32> =
                        o.keypoints.iter().filter_map(|k| k.depth).filter(|d| (d - predicted).abs() <= gate).collect();
                    // Three or more keypoints that agree with each other and not with the track
                    // outvote the one or two that do: the track may have locked onto a false match.
                    let majority = majority(o, c).filter(|&(m, n)| (m - predicted).abs() > gate && n > inliers.len());
                    if !inliers.is_empty() && majority.is_none() {
                        let r = inliers.iter().sum::<f32>() / inliers.len() as f32 - predicted;
                        t.depth = predicted + c.alpha * r;
                        if dt > 0.0 {
                            t.rate += c.beta * r / dt;
                        }
                        t.rejected.clear();
                    } else if let Some(m) = majority.map(|(m, _)| m).or_else(|| median_depth(o)) {
                        t.rejected.push(Rejected { time, depth: m, majority: majority.is_some() });
                        if restart_agrees(&t.rejected, c, ego_speed) {
                            *t = Track { bbox: b, depth: m, rate: -ego_speed, time, rejected: vec![] };
                        } else {
                            t.depth = predicted;
                        }
                    } else {
                        // Segmented but unmatched: keep the prediction, never free space.
                        t.depth = predicted;
                    }
                    t.bbox = b;
                    t.time = time;
                    Some((t.depth, t.rate))
                }
                None => {
                    let m = median_depth(o);
                    if let Some(m) = m {
                        born.push(Track { bbox: b, depth: m, rate: -ego_speed, time, rejected: vec![] });
                    }
                    m.map(|m| (m, -ego_speed))
                }
            };
            if let Some((z, rate)) = depth {
                o.depth = Some(z);
                o.closing_speed = Some(-rate - ego_speed);
                o.unmeasured = false;
                o.obstacle = z as f64 <= threshold_m;
                // Where the object is laterally: keypoints whose own depth agrees with the track
                // keep their own 3-D point; a keypoint that disagrees is a false match and
                // says nothing. With none agreeing (coasting), the keypoints are put at the
                // tracked depth — unless the segment is cut by the image's side, where its
                // visible pixels lie on a surface farther than the tracked face.
                let gate = self.config.gate_m.max(self.config.gate_fraction * z);
                let agreeing = o.keypoints.iter().filter(|kp| kp.depth.is_some_and(|d| (d - z).abs() <= gate)).count();
                let cut = o.keypoints.iter().any(|kp| kp.x <= 0.5 || kp.x >= k.width as f32 - 1.5);
                for kp in o.keypoints.iter_mut() {
                    let at = |d: f32| kp.ray.map(|r| r * d);
                    kp.camera = match kp.depth {
                        Some(d) if (d - z).abs() <= gate => Some(at(d)),
                        _ if agreeing == 0 && !cut => Some(at(z)),
                        _ => None,
                    };
                }
            }
        }
        self.tracks.extend(born);
        detections.mask = obstacle_mask(segmentation, &detections.objects);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{KINDS, Keypoint, MatchFailure, Segment};

    fn intrinsics() -> Intrinsics {
        Intrinsics { width: 64, height: 48, fx: 50.0, fy: 50.0, cx: 31.5, cy: 23.5, doffs: 0.0 }
    }

    /// One object (label 3) covering x 20..40, y 10..30, at `depth`.
    fn frame(depth: Option<f32>) -> (Segmentation, Detections) {
        let (w, h) = (64usize, 48usize);
        let labels: Vec<u16> = (0..w * h)
            .map(|i| if (20..=40).contains(&(i % w)) && (10..=30).contains(&(i / w)) { 3 } else { 1 })
            .collect();
        let seg = Segmentation {
            width: w as u32,
            height: h as u32,
            labels,
            segments: vec![Segment { label: 3, class: 3, area: 441 }],
        };
        let kp = |i: usize, x: f32, y: f32| Keypoint {
            kind: KINDS[i],
            x,
            y,
            disparity: depth.map_or(Err(MatchFailure::LowTexture), |d| Ok(50.0 * 0.1 / d)),
            depth,
            nearer_than: None,
            ray: [(x - 31.5) / 50.0, (y - 23.5) / 50.0, 1.0],
            camera: None,
        };
        let o = ObjectDetection {
            label: 3,
            class: 3,
            area: 441,
            keypoints: [kp(0, 30.0, 20.0), kp(1, 20.0, 20.0), kp(2, 40.0, 20.0), kp(3, 30.0, 10.0), kp(4, 30.0, 30.0)],
            depth,
            unmeasured: false,
            obstacle: false,
            closing_speed: None,
            keypoints_placed: false,
        };
        (seg, Detections { objects: vec![o], mask: Default::default() })
    }

    /// Feeds the tracker a box closing at 10 m/s from 12 m, one frame every 50 ms, with
    /// `measure(i, true depth)` as the detector's reading; returns the tracked depths.
    fn run(measure: impl Fn(usize, f32) -> Option<f32>) -> Vec<(f32, Option<f32>, bool)> {
        let mut t = Tracker::new(TrackConfig::default());
        (0..16)
            .map(|i| {
                let truth = 12.0 - 0.5 * i as f32;
                let (seg, mut d) = frame(measure(i, truth));
                t.update(0.05 * i as f64, 10.0, &intrinsics(), 5.0, &seg, &mut d);
                let o = &d.objects[0];
                assert_eq!(o.obstacle, o.depth.is_some_and(|z| z <= 5.0));
                assert_eq!(d.mask.data.iter().filter(|&&v| v == 255).count(), if o.obstacle { 441 } else { 0 });
                (truth, o.depth, o.obstacle)
            })
            .collect()
    }

    #[test]
    fn a_track_gives_the_objects_own_closing_speed() {
        // The robot at 10 m/s, the object coming at 4 m/s: the range closes 0.7 m a frame.
        let mut t = Tracker::new(TrackConfig::default());
        let mut last = None;
        for i in 0..40 {
            let (seg, mut d) = frame(Some(30.0 - 0.7 * i as f32));
            t.update(0.05 * i as f64, 10.0, &intrinsics(), 5.0, &seg, &mut d);
            last = d.objects[0].closing_speed;
            if i == 0 {
                assert_eq!(last, Some(0.0), "a new track: standing, the static world's prior");
            }
        }
        let u = last.unwrap();
        assert!((u - 4.0).abs() < 0.05, "converged to {u} m/s");
        // Without a depth, no track and no closing speed.
        let (seg, mut d) = frame(None);
        Tracker::new(TrackConfig::default()).update(0.0, 10.0, &intrinsics(), 5.0, &seg, &mut d);
        assert_eq!(d.objects[0].closing_speed, None);
    }

    #[test]
    fn one_bad_frame_does_not_move_the_track() {
        // Frame 6 (true 9 m) reads 44.8 m, as one corrupted keypoint in a mean of five does.
        for (i, (truth, depth, _)) in run(|i, z| Some(if i == 6 { 44.8 } else { z })).into_iter().enumerate() {
            let d = depth.unwrap();
            assert!((d - truth).abs() < 0.05, "frame {i}: tracked {d} m, true {truth} m");
        }
    }

    #[test]
    fn a_frame_without_depth_keeps_the_prediction() {
        let out = run(|i, z| (i != 9 && i != 10).then_some(z));
        for (i, (truth, depth, obstacle)) in out.into_iter().enumerate() {
            let d = depth.expect("the tracked object always has a depth");
            assert!((d - truth).abs() < 0.05, "frame {i}: tracked {d} m, true {truth} m");
            assert_eq!(obstacle, truth <= 5.0, "frame {i}");
        }
    }

    #[test]
    fn a_real_jump_restarts_the_track_after_three_frames() {
        // From frame 4 on the object is 3 m further (another object took its place).
        let out = run(|i, z| Some(if i >= 4 { z + 3.0 } else { z }));
        assert!((out[4].1.unwrap() - out[4].0).abs() < 0.05, "frame 4 still follows the old track");
        // All five keypoints agree on the new depth: the second such frame restarts the track.
        for (i, o) in out.iter().enumerate().skip(5) {
            assert!((o.1.unwrap() - (o.0 + 3.0)).abs() < 0.05, "frame {i}: {o:?}");
        }
    }

    #[test]
    fn good_keypoints_outvote_bad_ones_and_garbage_never_restarts_a_track() {
        // Every frame, three of the five keypoints match the background far away (the
        // object's mean reads 30–60 m); the other two read the truth.
        let mut t = Tracker::new(TrackConfig::default());
        for i in 0..16 {
            let truth = 12.0 - 0.5 * i as f32;
            let (seg, mut d) = frame(Some(truth));
            let far = [61.0, 14.0 + 3.0 * i as f32, 59.0 - 2.0 * i as f32];
            for (k, z) in d.objects[0].keypoints[2..].iter_mut().zip(far) {
                k.depth = Some(z);
            }
            d.objects[0].depth = Some((2.0 * truth + far.iter().sum::<f32>()) / 5.0);
            t.update(0.05 * i as f64, 10.0, &intrinsics(), 5.0, &seg, &mut d);
            // Born at the keypoints' median (14 m), then locked on the two that agree: within
            // 0.35 m from frame 3 (nearer, the safe side, while the rate settles), 0.05 m from frame 10.
            let got = d.objects[0].depth.unwrap();
            let tolerance = if i == 0 {
                2.01
            } else if i < 10 {
                1.01
            } else {
                0.05
            };
            assert!((got - truth).abs() < tolerance, "frame {i}: tracked {got} m, true {truth} m");
            assert!(i < 3 || (got <= truth + 0.05 && got > truth - 0.35), "frame {i}: tracked {got} m, true {truth} m");
            assert_eq!(d.objects[0].obstacle, got <= 5.0);
        }
        // Readings that disagree with the track and with each other are rejected for good.
        let mut t = Tracker::new(TrackConfig::default());
        for (i, m) in [10.0, 42.0, 19.0, 33.0, 55.0, 25.0].into_iter().enumerate() {
            let (seg, mut d) = frame(Some(m));
            t.update(0.05 * i as f64, 10.0, &intrinsics(), 5.0, &seg, &mut d);
            let expect = 10.0 - 0.5 * i as f32;
            assert!((d.objects[0].depth.unwrap() - expect).abs() < 1e-4, "frame {i}: {:?}", d.objects[0].depth);
        }
    }

    #[test]
    fn a_coasting_object_cut_by_the_image_side_is_not_placed() {
        // Passing beside the robot, an object leaves the view at the image's side with no
        // match: its border pixels lie on its side face, not at the tracked front face.
        let mut t = Tracker::new(TrackConfig::default());
        let (seg, mut d) = frame(Some(1.0));
        t.update(0.0, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        let (seg, mut d) = frame(None);
        // An image 41 px wide: the object's max-x keypoint (column 40) is on its right side.
        let narrow = Intrinsics { width: 41, ..intrinsics() };
        t.update(0.05, 0.0, &narrow, 5.0, &seg, &mut d);
        assert_eq!(d.objects[0].depth, Some(1.0), "still tracked");
        assert!(d.objects[0].keypoints.iter().all(|kp| kp.camera.is_none()), "{:?}", d.objects[0].keypoints);
    }

    #[test]
    fn a_false_match_does_not_place_the_object() {
        let mut t = Tracker::new(TrackConfig::default());
        let (seg, mut d) = frame(Some(4.0));
        t.update(0.0, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        let (seg, mut d) = frame(Some(4.0));
        d.objects[0].keypoints[1].depth = Some(0.9); // min-x matched something near
        t.update(0.05, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        let kps = &d.objects[0].keypoints;
        assert_eq!(kps[1].camera, None, "the false match says nothing about where the object is");
        assert_eq!(kps[2].camera.unwrap()[2], 4.0, "the others keep their own points");
    }

    #[test]
    fn a_track_born_on_a_false_match_gives_way_to_the_majority() {
        // The object is at 7 m; on frame 0 three keypoints matched something at 3 m.
        let mut t = Tracker::new(TrackConfig::default());
        let with = |depths: [Option<f32>; 5]| {
            let (seg, mut d) = frame(Some(7.0));
            for (k, z) in d.objects[0].keypoints.iter_mut().zip(depths) {
                k.depth = z;
            }
            (seg, d)
        };
        let (seg, mut d) = with([Some(3.0), Some(3.1), Some(2.9), Some(7.0), None]);
        t.update(0.0, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        assert_eq!(d.objects[0].depth, Some(3.05), "born at the median: the false match");
        // Then one keypoint keeps matching at 3 m, four read the truth.
        let (seg, mut d) = with([Some(3.0), Some(7.1), Some(6.9), Some(7.0), Some(7.2)]);
        t.update(0.05, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        assert_eq!(d.objects[0].depth, Some(3.05), "one frame of disagreement: coasting");
        assert!(d.objects[0].keypoints.iter().all(|k| k.camera.is_none_or(|p| p[2] == 3.0)));
        let (seg, mut d) = with([Some(3.0), Some(7.0), Some(6.9), Some(7.1), Some(7.0)]);
        t.update(0.10, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        let z = d.objects[0].depth.unwrap();
        assert!((z - 7.0).abs() < 0.1, "the second frame of a majority restarts the track: {z}");
        assert_eq!(d.objects[0].keypoints[0].camera, None, "the false match no longer places it");
    }

    #[test]
    fn iou_of_pixel_boxes() {
        // Boxes are pixel-inclusive: [0, 9] is 10 px wide.
        assert_eq!(iou([0.0, 0.0, 9.0, 9.0], [0.0, 0.0, 9.0, 9.0]), 1.0);
        assert_eq!(iou([0.0, 0.0, 9.0, 9.0], [10.0, 0.0, 19.0, 9.0]), 0.0);
        // Half of each overlaps: 50 / (100 + 100 − 50).
        assert_eq!(iou([0.0, 0.0, 9.0, 9.0], [5.0, 0.0, 14.0, 9.0]), 50.0 / 150.0);
        // 2 × 5 inside a 10 × 20 box.
        assert_eq!(iou([0.0, 0.0, 9.0, 19.0], [3.0, 7.0, 4.0, 11.0]), 10.0 / 200.0);
        assert_eq!(
            iou([0.0, 0.0, 9.0, 19.0], [3.0, 7.0, 4.0, 11.0]),
            iou([3.0, 7.0, 4.0, 11.0], [0.0, 0.0, 9.0, 19.0])
        );
    }

    #[test]
    fn a_detection_elsewhere_in_the_image_starts_its_own_track() {
        let mut t = Tracker::new(TrackConfig::default());
        let (seg, mut d) = frame(Some(4.0));
        t.update(0.0, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        // The same depth reading 40 px away, and far off in depth: no association, so it
        // keeps its own reading instead of being gated against the first track.
        let (seg, mut d) = frame(Some(9.0));
        for k in d.objects[0].keypoints.iter_mut() {
            k.x += 40.0;
        }
        t.update(0.05, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        assert_eq!(d.objects[0].depth, Some(9.0));
    }

    #[test]
    fn association_needs_an_overlap_of_a_fifth() {
        // The keypoint box is 21 × 21 px. Shifted 13 px it overlaps by IoU 8/34 = 0.235: the
        // same object, so a reading 4 m off is gated and the track coasts. Shifted 15 px
        // (6/36 = 0.167) it is another object and keeps its own reading.
        let shifted = |dx: f32| {
            let mut t = Tracker::new(TrackConfig::default());
            let (seg, mut d) = frame(Some(10.0));
            t.update(0.0, 0.0, &intrinsics(), 5.0, &seg, &mut d);
            let (seg, mut d) = frame(Some(14.0));
            for k in d.objects[0].keypoints.iter_mut() {
                k.x += dx;
            }
            t.update(0.05, 0.0, &intrinsics(), 5.0, &seg, &mut d);
            d.objects[0].depth.unwrap()
        };
        assert!((shifted(13.0) - 10.0).abs() < 1e-3, "associated: {}", shifted(13.0));
        assert_eq!(shifted(15.0), 14.0, "a track of its own");
    }

    #[test]
    fn two_rejected_frames_restart_a_track_only_when_both_are_majorities() {
        // A track at 10 m (standing robot). Then it reads 20 m twice: first with all five
        // keypoints, then with only two (no majority). Not yet a restart — two in a row must
        // both be majorities; a third agreeing reading of any kind is (`restart_after`).
        let mut t = Tracker::new(TrackConfig::default());
        for i in 0..3 {
            let (seg, mut d) = frame(Some(10.0));
            t.update(0.05 * i as f64, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        }
        let two_only = || {
            let (seg, mut d) = frame(Some(20.0));
            for k in d.objects[0].keypoints[2..].iter_mut() {
                (k.depth, k.disparity) = (None, Err(MatchFailure::LowTexture));
            }
            (seg, d)
        };
        let (seg, mut d) = frame(Some(20.0));
        t.update(0.15, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        assert!((d.objects[0].depth.unwrap() - 10.0).abs() < 1e-3, "one majority: coasting");
        let (seg, mut d) = two_only();
        t.update(0.2, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        assert!((d.objects[0].depth.unwrap() - 10.0).abs() < 1e-3, "majority then two keypoints: still coasting");
        let (seg, mut d) = two_only();
        t.update(0.25, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        assert_eq!(d.objects[0].depth, Some(20.0), "three agreeing readings restart it");
    }

    #[test]
    fn camera_points_sit_at_the_tracked_depth() {
        let mut t = Tracker::new(TrackConfig::default());
        let (seg, mut d) = frame(Some(4.0));
        t.update(0.0, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        let (seg, mut d) = frame(None);
        t.update(0.05, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        let p = d.objects[0].keypoints[1].camera.unwrap();
        assert_eq!(p, [(20.0 - 31.5) * 4.0 / 50.0, (20.0 - 23.5) * 4.0 / 50.0, 4.0]);
        assert!(d.objects[0].obstacle);
    }

    /// A frame whose five keypoints read `depths`.
    fn reading(depths: [Option<f32>; 5]) -> (Segmentation, Detections) {
        let (seg, mut d) = frame(Some(10.0));
        for (k, z) in d.objects[0].keypoints.iter_mut().zip(depths) {
            k.depth = z;
        }
        (seg, d)
    }

    /// A track born at 10 m, the robot standing (so the prediction stays at 10 m, gate 2 m).
    fn at_ten() -> Tracker {
        let mut t = Tracker::new(TrackConfig::default());
        let (seg, mut d) = frame(Some(10.0));
        t.update(0.0, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        t
    }

    #[test]
    fn the_majority_gate_grows_with_depth() {
        // Median 11.5 m: the gate is 20 % of it (2.3 m), not the 0.5 m floor, so four agree.
        let (_, d) = reading([Some(10.0), Some(10.3), Some(11.5), Some(11.6), Some(30.0)]);
        let (m, n) = majority(&d.objects[0], TrackConfig::default()).unwrap();
        assert_eq!(n, 4);
        assert!((m - 10.85).abs() < 1e-5, "{m}");
        // Two near the median and three scattered: no majority.
        let (_, d) = reading([Some(3.0), Some(10.0), Some(10.1), Some(20.0), Some(40.0)]);
        assert_eq!(majority(&d.objects[0], TrackConfig::default()), None);
    }

    #[test]
    fn rejected_readings_agree_when_they_move_at_the_robots_speed() {
        let c = TrackConfig::default();
        let r = |time: f64, depth: f32, majority: bool| Rejected { time, depth, majority };
        // Closing at 10 m/s over half-second gaps: each is where the one before predicts.
        assert!(restart_agrees(&[r(0.0, 20.0, false), r(0.5, 15.0, false), r(1.0, 10.0, false)], c, 10.0));
        // 1 m off a 15 m expectation is inside its 20 % gate (3 m), though beyond the 0.5 m floor.
        assert!(restart_agrees(&[r(0.0, 20.0, false), r(0.5, 16.0, false), r(1.0, 12.0, false)], c, 10.0));
        // Standing still, the same readings do not agree.
        assert!(!restart_agrees(&[r(0.0, 20.0, false), r(0.5, 15.0, false), r(1.0, 10.0, false)], c, 0.0));
        // Two majority readings are enough; two plain ones are not (three are needed).
        assert!(restart_agrees(&[r(0.0, 20.0, true), r(0.5, 15.0, true)], c, 10.0));
        assert!(!restart_agrees(&[r(0.0, 20.0, false), r(0.5, 15.0, false)], c, 10.0));
        assert!(!restart_agrees(&[r(0.0, 20.0, true), r(0.5, 25.0, true)], c, 10.0));
    }

    #[test]
    fn a_track_is_forgotten_after_forget_s_and_not_before() {
        // Unseen for exactly `forget_s` (0.5 s): still the same track, so a 9 m reading is gated.
        let mut t = at_ten();
        let (seg, mut d) = frame(Some(13.0));
        t.update(0.5, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        assert_eq!(d.objects[0].depth, Some(10.0), "coasting on the remembered track");
        // Unseen for longer: forgotten, the reading starts a new track.
        let mut t = at_ten();
        let (seg, mut d) = frame(Some(13.0));
        t.update(0.55, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        assert_eq!(d.objects[0].depth, Some(13.0), "a new track");
    }

    #[test]
    fn a_majority_that_agrees_with_the_track_does_not_overrule_it() {
        // Four keypoints agree with each other (mean 11.55 m), within the track's 2 m gate of
        // 10 m; only two are inside that gate. The track takes those two: 10 + 0.5 · 0.75.
        let mut t = at_ten();
        let (seg, mut d) = reading([Some(10.5), Some(11.0), Some(12.3), Some(12.4), Some(30.0)]);
        t.update(0.05, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        assert_eq!(d.objects[0].depth, Some(10.375));
        // A majority 2.23 m off the track, but as many keypoints inside the track's gate as in
        // the majority: the track keeps its inliers (mean 10.733 m).
        let mut t = at_ten();
        let (seg, mut d) = reading([Some(11.8), Some(11.9), Some(13.0), Some(8.5), Some(7.0)]);
        t.update(0.05, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        let z = d.objects[0].depth.unwrap();
        assert!((z - (10.0 + 0.5 * (32.2 / 3.0 - 10.0))).abs() < 1e-5, "{z}");
    }

    #[test]
    fn a_second_reading_at_the_same_instant_moves_the_depth_not_the_rate() {
        let mut t = at_ten();
        let (seg, mut d) = frame(Some(11.0));
        t.update(0.0, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        assert_eq!(d.objects[0].depth, Some(10.5));
        // No time has passed: the closing rate stays 0, so the prediction 50 ms on is 10.5 m.
        let (seg, mut d) = frame(Some(10.5));
        t.update(0.05, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        assert_eq!(d.objects[0].depth, Some(10.5));
    }

    #[test]
    fn keypoints_within_the_depth_scaled_gate_keep_their_own_points() {
        let mut t = at_ten();
        let (seg, mut d) = reading([Some(10.0), Some(10.0), Some(10.0), None, Some(11.5)]);
        t.update(0.05, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        let z = d.objects[0].depth.unwrap();
        assert!((z - 10.1875).abs() < 1e-5, "{z}");
        let kps = &d.objects[0].keypoints;
        // 11.5 m is 1.3 m off the track: inside its 2 m gate, so it places the object there.
        assert_eq!(kps[4].camera.unwrap()[2], 11.5);
        // Matched keypoints place the object: the unmatched one is not put at the tracked depth.
        assert_eq!(kps[3].camera, None);
        assert_eq!(kps[0].camera.unwrap()[2], 10.0);
    }

    #[test]
    fn only_a_segment_touching_the_image_side_counts_as_cut() {
        // Coasting, the object's rightmost keypoint at column 50 of 64: inside the image (the
        // last column is 63), so its keypoints are placed at the tracked depth.
        let shifted = |depth| {
            let (seg, mut d) = frame(depth);
            d.objects[0].keypoints.iter_mut().for_each(|k| k.x += 10.0);
            (seg, d)
        };
        let mut t = Tracker::new(TrackConfig::default());
        let (seg, mut d) = shifted(Some(4.0));
        t.update(0.0, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        let (seg, mut d) = shifted(None);
        t.update(0.05, 0.0, &intrinsics(), 5.0, &seg, &mut d);
        assert!(
            d.objects[0].keypoints.iter().all(|kp| kp.camera.is_some_and(|p| p[2] == 4.0)),
            "{:?}",
            d.objects[0].keypoints
        );
    }
}
