//! Why a run failed, from ground truth: the cause of a collision or of a nuisance stop, from
//! a fixed vocabulary ([`Cause`]), with the decisive frame.
//!
//! The loop records, per processed frame, what ground truth says about every obstacle and
//! what the detector and controller made of it ([`FrameFacts`]), and the capture times of the
//! frames the sensor dropped; [`collision`] reads that history backwards from an impact.
//! Pure logic: no rendering, no physics.

use serde::{Deserialize, Serialize};

/// Why a run collided or stopped for nothing. Documented in docs/causes.md.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Cause {
    /// The obstacle entered view or the path when the robot was already inside the
    /// analytic stopping distance: no detector could have stopped it.
    Unavoidable,
    /// The obstacle was in view beyond the stopping distance on its way into the path, but
    /// in the path only inside it: a policy that brakes for what is in the path now cannot
    /// stop; one that extrapolated the obstacle's motion could have.
    PathEntry,
    /// On the last frame the robot could still have stopped, no segment covered the obstacle.
    NotSegmented,
    /// Segmented, but none of its keypoints matched: no depth.
    NoDepth,
    /// A valid depth, off by more than the policy's margin: it read the obstacle beyond the
    /// policy's reach while it truly was within.
    DepthError,
    /// Depth right, but the keypoints put the obstacle beside the corridor.
    LateralError,
    /// Depth right and the obstacle coming toward the robot, but the controller took it as
    /// slower than it was: its reach for it fell short of the depth it read.
    ClosingSpeed,
    /// The first correct detection came when the robot was already inside the stopping
    /// distance.
    Late,
    /// The brakes had been decided for the obstacle, then released while it still lay in
    /// the path.
    BrakeReleased,
    /// The sensor dropped the frame that would have had the obstacle within the policy's
    /// reach and still beyond the stopping distance; the frames around it saw it too far
    /// out and then too near.
    DroppedFrame,
    /// Detected correctly and in time, but the policy's rule does not brake that far out
    /// (the paper's 2.5 m at 10 m/s).
    Policy,
    /// Nuisance stop: a keypoint with a wrong disparity put a beside-path object in the
    /// corridor.
    FalseMatch,
    /// Nuisance stop: a segment that is no obstacle in the path, with depths that agree
    /// with ground truth.
    Segmentation,
}

impl Cause {
    /// Every cause, in documentation order.
    pub const ALL: [Cause; 13] = [
        Cause::Unavoidable,
        Cause::PathEntry,
        Cause::NotSegmented,
        Cause::NoDepth,
        Cause::DepthError,
        Cause::LateralError,
        Cause::ClosingSpeed,
        Cause::Late,
        Cause::BrakeReleased,
        Cause::DroppedFrame,
        Cause::Policy,
        Cause::FalseMatch,
        Cause::Segmentation,
    ];

    /// The kebab-case name used in results.jsonl and the report.
    pub fn name(self) -> &'static str {
        match self {
            Cause::Unavoidable => "unavoidable",
            Cause::PathEntry => "path-entry",
            Cause::NotSegmented => "not-segmented",
            Cause::NoDepth => "no-depth",
            Cause::DepthError => "depth-error",
            Cause::LateralError => "lateral-error",
            Cause::ClosingSpeed => "closing-speed",
            Cause::Late => "late",
            Cause::BrakeReleased => "brake-released",
            Cause::DroppedFrame => "dropped-frame",
            Cause::Policy => "policy",
            Cause::FalseMatch => "false-match",
            Cause::Segmentation => "segmentation",
        }
    }
}

/// A failed run's cause, with the decisive frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Diagnosis {
    pub cause: Cause,
    /// Could a detector and policy working as intended have avoided the failure?
    pub avoidable: bool,
    /// Capture time of the decisive frame (s).
    pub time: f64,
    /// The obstacle it concerns (scene index), if one.
    pub obstacle: Option<usize>,
    /// One line for a person: the numbers behind the cause.
    pub detail: String,
}

/// What ground truth says about one obstacle on one frame, and what the detector made of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// Scene index of the obstacle.
    pub obstacle: usize,
    /// Ground truth: in the robot's path ahead.
    pub in_path: bool,
    /// Ground truth: in the path now, or entering it while a robot that brakes on this frame
    /// drives through the latency and stops (moving obstacles on their own paths): braking
    /// for it is no nuisance stop.
    pub in_path_soon: bool,
    /// Ground truth: how far the obstacle itself closes on the robot until a robot braking on
    /// this frame would have stopped (m; 0 for a standing one).
    pub approach_m: f64,
    /// Ground truth: its speed toward the robot (m/s; negative going away).
    pub closing_speed: f32,
    /// What stopping short of it needs (m): the frame's need for a standing obstacle plus
    /// `approach_m`.
    pub need: f64,
    /// How far out the policy, fed its true closing speed, brakes for it (m).
    pub reach: f64,
    /// The reach the controller judged its segment against, its own closing-speed estimate
    /// included (m; the threshold under the threshold policy); None when not segmented.
    pub policy_reach: Option<f64>,
    /// The closing speed the controller took for its segment (m/s).
    pub closing_read: Option<f32>,
    /// Ground truth: at least `detector.min_area_px` of its pixels in the left image.
    pub visible: bool,
    /// Ground truth: mean depth of its pixels (m).
    pub true_depth: f32,
    /// A segment covers at least a third of its pixels.
    pub segmented: bool,
    /// That segment's object depth, if it has one (m).
    pub depth: Option<f32>,
    /// The controller braked for that segment on this frame.
    pub braked_for: bool,
    /// That segment is an external detector's region whose keypoints Parallax placed (it
    /// gave none): there is no keypoint match of the detector's own to judge.
    pub keypoints_placed: bool,
}

/// One processed frame, as far as the diagnosis needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameFacts {
    pub time: f64,
    /// Robot speed (m/s).
    pub speed: f32,
    /// The controller's decision on this frame.
    pub brake: bool,
    pub sightings: Vec<Sighting>,
}

/// Whether a brake decided on a frame with these sightings was needed: an obstacle lay in the
/// path then, or was on its way into it (`in_path_soon`). Judged at the decision, never at
/// brake onset; a brake that starts with this false is a nuisance stop.
pub fn brake_needed(sightings: &[Sighting]) -> bool {
    sightings.iter().any(|s| s.in_path_soon)
}

/// Why the run collided with `obstacle` at `impact_time`, from the frames before it, the
/// capture times of the frames the sensor dropped (`dropped`, in order) and when the robot
/// had come to a standstill, if it had (`standing_since`): an obstacle that runs into a
/// standing robot is no failure of its detector or policy.
pub fn collision(
    frames: &[FrameFacts],
    dropped: &[f64],
    standing_since: Option<f64>,
    obstacle: usize,
    impact_time: f64,
) -> Diagnosis {
    let sighted: Vec<(&FrameFacts, Sighting)> = frames
        .iter()
        .filter(|f| f.time < impact_time)
        .filter_map(|f| f.sightings.iter().find(|s| s.obstacle == obstacle).map(|s| (f, *s)))
        .filter(|(_, s)| s.visible && s.in_path)
        .collect();
    let diag = |cause: Cause, time: f64, detail: String| Diagnosis {
        avoidable: cause != Cause::Unavoidable,
        cause,
        time,
        obstacle: Some(obstacle),
        detail,
    };
    if let Some(t) = standing_since.filter(|&t| t <= impact_time) {
        return diag(
            Cause::Unavoidable,
            t,
            format!("hit while standing: the robot had stopped at t = {t:.3} s, and the obstacle kept coming"),
        );
    }
    // The last frame before it was in view in the path (or before the impact, if it never
    // was) on which it was in view on its way into the path, while stopping was still possible.
    let in_path_from = sighted.first().map_or(impact_time, |(f, _)| f.time);
    let entering = frames
        .iter()
        .filter(|f| f.time < in_path_from)
        .filter_map(|f| f.sightings.iter().find(|s| s.obstacle == obstacle).map(|s| (f, s)))
        .rfind(|(_, s)| s.visible && s.in_path_soon && s.true_depth as f64 >= s.need);
    let path_entry = |(f, s): (&FrameFacts, &Sighting), then: String| {
        diag(
            Cause::PathEntry,
            f.time,
            format!(
                "in view at {:.2} m on its way into the path, beyond the {:.2} m stopping needs; {then}: the policy \
                 brakes for what is in the path, not for what is entering it",
                s.true_depth, s.need
            ),
        )
    };
    let Some((first, s0)) = sighted.first() else {
        if let Some(e) = entering {
            return path_entry(e, "never in view in the path itself".into());
        }
        return diag(Cause::Unavoidable, impact_time, "never in view and in the path before the impact".into());
    };
    if (s0.true_depth as f64) < s0.need {
        if let Some(e) = entering {
            return path_entry(e, format!("in the path only at {:.2} m", s0.true_depth));
        }
        return diag(
            Cause::Unavoidable,
            first.time,
            format!(
                "first in view and in the path at {:.2} m, inside the {:.2} m stopping from {:.1} m/s needs",
                s0.true_depth, s0.need, first.speed
            ),
        );
    }
    // Brakes decided for the obstacle in time, then released while it still lay in the path.
    let mut braking = false;
    for (f, s) in &sighted {
        if f.brake && s.braked_for && (braking || s.true_depth as f64 >= s.need) {
            braking = true;
        } else if braking && !f.brake {
            let seen = s.depth.map_or("no depth".into(), |d| format!("read {d:.2} m"));
            return diag(
                Cause::BrakeReleased,
                f.time,
                format!("brakes released at {:.2} m true depth ({seen}) after braking for it", s.true_depth),
            );
        }
    }
    // Frames on which braking could still stop the robot, and the policy fed the true depth
    // would have braked.
    let window: Vec<&(&FrameFacts, Sighting)> =
        sighted.iter().filter(|(_, s)| s.true_depth as f64 >= s.need && s.true_depth as f64 <= s.reach).collect();
    // Read right: within the policy's reach, and within 10 % (at least 0.3 m) of the truth.
    let correct =
        |s: &Sighting| s.segmented && s.depth.is_some_and(|d| d as f64 <= s.reach && reads_right(d, s.true_depth));
    let Some((last, sl)) = window.last().copied() else {
        if let Some(d) = dropped_in_window(frames, dropped, &sighted) {
            return diag(
                Cause::DroppedFrame,
                d.time,
                format!(
                    "the sensor dropped the frame at t = {:.3} s, when it was about {:.2} m away (within the {:.2} m \
                     reach, beyond the {:.2} m stopping needs); the frames around the gap had it at {:.2} m (t = \
                     {:.3} s) and {:.2} m (t = {:.3} s)",
                    d.time, d.depth, d.reach, d.need, d.before.1, d.before.0, d.after.1, d.after.0
                ),
            );
        }
        let (f, s) =
            sighted.iter().find(|(_, s)| s.true_depth as f64 <= s.reach).map_or((*first, *s0), |(f, s)| (*f, *s));
        return diag(
            Cause::Policy,
            f.time,
            format!(
                "in the policy's {:.2} m reach only at {:.2} m true depth; stopping from {:.1} m/s needs {:.2} m",
                s.reach, s.true_depth, f.speed, s.need
            ),
        );
    };
    if window.iter().any(|(_, s)| correct(s)) {
        // Read right, in reach, and yet no brake: the controller's reach for it, with its own
        // closing-speed estimate, fell short of the reading — or else the keypoints put it
        // beside the corridor.
        let (f, s) = window.iter().find(|(_, s)| correct(s)).expect("one is correct");
        let read = s.depth.unwrap_or(0.0) as f64;
        if let Some(r) = s.policy_reach.filter(|&r| r < read) {
            return diag(
                Cause::ClosingSpeed,
                f.time,
                format!(
                    "read {read:.2} m (true {:.2} m) closing at {:.1} m/s; the controller took {:.1} m/s: a {r:.2} m \
                     reach where the true closing speed gives {:.2} m (stopping needs {:.2} m)",
                    s.true_depth,
                    s.closing_speed,
                    s.closing_read.unwrap_or(0.0),
                    s.reach,
                    s.need
                ),
            );
        }
        return diag(
            Cause::LateralError,
            f.time,
            format!(
                "read {:.2} m (true {:.2} m), within reach, but not in the corridor",
                s.depth.unwrap_or(0.0),
                s.true_depth
            ),
        );
    }
    // A depth read on the last chance, beyond reach while the truth was within: however
    // small the error, it was more than the policy's margin.
    if let (true, Some(d)) = (sl.segmented, sl.depth)
        && d as f64 > sl.reach
    {
        return diag(
            Cause::DepthError,
            last.time,
            format!("read {d:.2} m, truly {:.2} m: beyond the policy's {:.2} m reach", sl.true_depth, sl.reach),
        );
    }
    if let Some((f, s)) = sighted.iter().find(|(f, s)| f.time > last.time && correct(s)) {
        return diag(
            Cause::Late,
            f.time,
            format!(
                "first read within reach at {:.2} m true depth, inside the {:.2} m stopping needs",
                s.true_depth, s.need
            ),
        );
    }
    let (cause, detail) = match (sl.segmented, sl.depth) {
        (false, _) => (Cause::NotSegmented, format!("no segment on it at {:.2} m", sl.true_depth)),
        (true, None) if sl.keypoints_placed => {
            (Cause::NoDepth, format!("an external detector's region on it at {:.2} m, given no depth", sl.true_depth))
        }
        (true, None) => (Cause::NoDepth, format!("segmented at {:.2} m, no keypoint matched", sl.true_depth)),
        (true, Some(d)) => (
            Cause::LateralError,
            format!("read {d:.2} m (true {:.2} m), within reach, but not in the corridor", sl.true_depth),
        ),
    };
    diag(cause, last.time, detail)
}

/// A frame the sensor dropped where the policy would have braked in time.
struct DroppedChance {
    time: f64,
    /// The obstacle's true depth, the need and the reach then, interpolated (m).
    depth: f64,
    need: f64,
    reach: f64,
    /// (time, true depth) on the processed frames before and after the gap.
    before: (f64, f32),
    after: (f64, f32),
}

/// A dropped frame between two consecutive processed frames that saw the obstacle in the
/// path, the first beyond the policy's reach and the second inside the stopping distance,
/// at which the obstacle — its depth, the need and the reach interpolated in time between
/// the two — lay within the reach and beyond the need: the frame that would have braked in
/// time.
/// A depth reads the truth right: within 10 % of it, and at least 0.3 m near the robot (the
/// one tolerance of the collision causes and of a nuisance stop's false match).
pub fn reads_right(depth: f32, truth: f32) -> bool {
    (depth - truth).abs() <= (0.1 * truth).max(0.3)
}

fn dropped_in_window(
    frames: &[FrameFacts],
    dropped: &[f64],
    sighted: &[(&FrameFacts, Sighting)],
) -> Option<DroppedChance> {
    sighted.windows(2).find_map(|pair| {
        let [(fa, sa), (fb, sb)] = pair else { unreachable!("windows of two") };
        // With no processed frame in the window, a crossing of it lies between a frame beyond
        // the reach and one inside the need, or (going away) the other way round, which is
        // no chance missed: the second frame must be the nearer.
        let (za, zb) = (sa.true_depth as f64, sb.true_depth as f64);
        if zb >= sb.need || frames.iter().any(|f| f.time > fa.time && f.time < fb.time) {
            return None;
        }
        dropped.iter().filter(|&&t| t > fa.time && t < fb.time).find_map(|&t| {
            let at = |a: f64, b: f64| a + (b - a) * (t - fa.time) / (fb.time - fa.time);
            let (depth, need, reach) = (at(za, zb), at(sa.need, sb.need), at(sa.reach, sb.reach));
            (depth >= need && depth <= reach).then_some(DroppedChance {
                time: t,
                depth,
                need,
                reach,
                before: (fa.time, sa.true_depth),
                after: (fb.time, sb.true_depth),
            })
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames every 0.05 s of a robot at 10 m/s closing on obstacle 0 from `start` m, with
    /// `need` 9.37 m and `reach` as given; `see` says what the detector made of frame i.
    fn approach(start: f32, reach: f64, see: impl Fn(usize, f32) -> (bool, Option<f32>, bool)) -> Vec<FrameFacts> {
        (0..40)
            .map(|i| {
                let z = start - 0.5 * i as f32;
                let (segmented, depth, brake) = see(i, z);
                FrameFacts {
                    time: 0.05 * i as f64,
                    speed: 10.0,
                    brake,
                    sightings: vec![Sighting {
                        obstacle: 0,
                        in_path: true,
                        in_path_soon: true,
                        approach_m: 0.0,
                        closing_speed: 0.0,
                        need: 9.37,
                        reach,
                        policy_reach: Some(reach),
                        closing_read: Some(0.0),
                        visible: true,
                        true_depth: z,
                        segmented,
                        depth,
                        braked_for: brake,
                        keypoints_placed: false,
                    }],
                }
            })
            .filter(|f| f.sightings[0].true_depth > 0.0)
            .collect()
    }

    #[test]
    fn the_papers_threshold_at_10_ms_is_the_policy() {
        let f = approach(15.0, 2.5, |_, z| (true, Some(z), z <= 2.5));
        let d = collision(&f, &[], None, 0, 2.0);
        assert_eq!((d.cause, d.avoidable), (Cause::Policy, true), "{d:?}");
        // Decisive: the first frame within the 2.5 m reach (15 − 0.5·25 m, at 1.25 s).
        assert!((d.time - 1.25).abs() < 1e-9, "{d:?}");
    }

    #[test]
    fn names_are_the_serialised_names() {
        for c in Cause::ALL {
            assert_eq!(serde_json::to_string(&c).unwrap(), format!("\"{}\"", c.name()));
        }
        let names: std::collections::BTreeSet<&str> = Cause::ALL.iter().map(|c| c.name()).collect();
        assert_eq!(names.len(), Cause::ALL.len());
        assert!(names.contains("brake-released") && names.contains("false-match"));
    }

    #[test]
    fn only_frames_with_the_obstacle_in_view_and_in_the_path_count() {
        // Beside the path (visible) until it steps in at 6 m, inside the 9.37 m needed.
        let mut f = approach(15.0, 9.87, |_, z| (true, Some(z), false));
        for fr in &mut f {
            let s = &mut fr.sightings[0];
            (s.in_path, s.in_path_soon) = (s.true_depth < 6.0, s.true_depth < 6.0);
        }
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::Unavoidable);
    }

    #[test]
    fn late_needs_a_reading_that_is_right() {
        // Unseen while stopping was possible; then read 0.5 m long (within 10 %): late.
        let f = approach(15.0, 9.87, |_, z| if z < 9.0 { (true, Some(z + 0.5), true) } else { (false, None, false) });
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::Late);
        // Read at half the distance (within reach, but wrong): not a correct detection.
        let f =
            approach(
                15.0,
                9.87,
                |_, z| if z < 9.0 && z > 2.0 { (true, Some(0.5 * z), true) } else { (false, None, false) },
            );
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::NotSegmented);
    }

    #[test]
    fn a_depth_that_reads_too_far_is_a_depth_error() {
        let f = approach(15.0, 9.87, |_, z| (true, Some(z + 5.0), false));
        let d = collision(&f, &[], None, 0, 1.5);
        assert_eq!(d.cause, Cause::DepthError, "{d:?}");
        // The last frame that could still stop the robot: true depth within [9.37, 9.87].
        assert!((d.time - 0.55).abs() < 1e-9, "{d:?}");
    }

    #[test]
    fn one_bad_frame_that_releases_the_brakes() {
        let f = approach(15.0, 9.87, |i, z| {
            let depth = if i == 13 { z + 30.0 } else { z };
            (true, Some(depth), depth <= 9.87)
        });
        let d = collision(&f, &[], None, 0, 1.5);
        assert_eq!(d.cause, Cause::BrakeReleased, "{d:?}");
        assert!((d.time - 0.65).abs() < 1e-9);
    }

    #[test]
    fn a_release_after_braking_too_late_is_not_the_cause() {
        // Decided at 2.5 m (inside the 9.37 m needed), then a frame without depth: the
        // policy's reach is why, not the release.
        let f = approach(15.0, 2.5, |_, z| if z < 1.0 { (true, None, false) } else { (true, Some(z), z <= 2.5) });
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::Policy);
    }

    #[test]
    fn segmentation_and_matching_failures() {
        let f = approach(15.0, 9.87, |_, _| (false, None, false));
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::NotSegmented);
        let f = approach(15.0, 9.87, |_, _| (true, None, false));
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::NoDepth);
        // Unseen while it could still stop, then read right: late.
        let f = approach(15.0, 9.87, |_, z| if z < 9.0 { (true, Some(z), true) } else { (false, None, false) });
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::Late);
        // Read right and within reach, yet the controller did not brake: beside the corridor.
        let f = approach(15.0, 9.87, |_, z| (true, Some(z), false));
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::LateralError);
    }

    #[test]
    fn an_obstacle_that_appears_inside_the_stopping_distance_is_unavoidable() {
        let f = approach(6.0, 9.87, |_, z| (true, Some(z), true));
        let d = collision(&f, &[], None, 0, 1.5);
        assert_eq!((d.cause, d.avoidable), (Cause::Unavoidable, false), "{d:?}");
        assert_eq!(collision(&[], &[], None, 0, 1.0).cause, Cause::Unavoidable);
    }

    /// `approach` with the frames at `drop` (indices) left out, and their capture times.
    fn dropping(frames: Vec<FrameFacts>, drop: &[usize]) -> (Vec<FrameFacts>, Vec<f64>) {
        let times: Vec<f64> = drop.iter().map(|&i| 0.05 * i as f64).collect();
        (frames.into_iter().filter(|f| !times.iter().any(|t| (f.time - t).abs() < 1e-9)).collect(), times)
    }

    #[test]
    fn a_frame_at_the_need_itself_was_still_a_chance_to_stop() {
        // Need 9.5 m exactly: frame 11 (9.5 m) is the last chance, read right, no brake.
        let mut f = approach(15.0, 9.87, |_, z| (true, Some(z), false));
        f.iter_mut().for_each(|f| f.sightings[0].need = 9.5);
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::LateralError);
    }

    #[test]
    fn a_controller_reach_short_of_the_reading_is_the_closing_speed() {
        // Frame 11: truly 9.5 m, read 9.8 m (right), the controller's own reach 9.6 m — short
        // of what it read, though beyond the truth.
        let mut f = approach(15.0, 9.87, |_, z| (true, Some(z + 0.3), false));
        f.iter_mut().for_each(|f| f.sightings[0].policy_reach = Some(f.sightings[0].true_depth as f64 + 0.1));
        let d = collision(&f, &[], None, 0, 1.5);
        assert_eq!(d.cause, Cause::ClosingSpeed, "{d:?}");
    }

    #[test]
    fn a_wrong_depth_within_the_reach_is_no_depth_error() {
        // A far-reaching policy (20 m): every reading 4 m long, wrong, but within the reach —
        // the policy would have braked for it; the corridor is why it did not.
        let f = approach(15.0, 20.0, |_, z| (true, Some(z + 4.0), false));
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::LateralError);
    }

    #[test]
    fn a_dropped_frame_inside_the_need_is_not_the_cause() {
        // Frame 11 (9.5 m, the only one in [need, reach]) missing without a drop; the sensor
        // dropped 12, at 9.0 m — inside the 9.37 m needed: too late either way.
        let (mut f, dropped) = dropping(approach(15.0, 9.87, |_, z| (true, Some(z), z <= 9.87)), &[12]);
        f.retain(|f| (f.time - 0.55).abs() > 1e-9);
        assert_eq!(collision(&f, &dropped, None, 0, 1.5).cause, Cause::Policy);
    }

    #[test]
    fn frames_after_the_impact_say_nothing_about_it() {
        // Out of view until the impact at 0.5 s, in view after it: never seen in time.
        let mut f = approach(15.0, 9.87, |_, z| (true, Some(z), false));
        f.iter_mut().for_each(|f| f.sightings[0].visible = f.time > 0.5);
        let d = collision(&f, &[], None, 0, 0.5);
        assert_eq!((d.cause, d.avoidable), (Cause::Unavoidable, false), "{d:?}");
    }

    #[test]
    fn a_dropped_frame_that_would_have_braked_in_time_is_the_cause() {
        // Only frame 11 (9.5 m) lies in [need 9.37, reach 9.87]; frames 10 and 12 read 10.0
        // and 9.0 m. The sensor drops 11: nothing brakes in time.
        let (f, dropped) = dropping(approach(15.0, 9.87, |_, z| (true, Some(z), z <= 9.87)), &[11]);
        let d = collision(&f, &dropped, None, 0, 1.5);
        assert_eq!((d.cause, d.avoidable), (Cause::DroppedFrame, true), "{d:?}");
        assert!((d.time - 0.55).abs() < 1e-9, "{d:?}");
        assert!(d.detail.contains("about 9.50 m") && d.detail.contains("10.00 m (t = 0.500 s)"), "{}", d.detail);
        // Three dropped in a row: the first of them inside the band is the decisive one.
        let (f, dropped) = dropping(approach(15.0, 9.87, |_, z| (true, Some(z), z <= 9.87)), &[9, 10, 11, 12]);
        let d = collision(&f, &dropped, None, 0, 1.5);
        assert_eq!(d.cause, Cause::DroppedFrame);
        assert!((d.time - 0.55).abs() < 1e-9, "{d:?}");
        assert!(d.detail.contains("11.00 m (t = 0.400 s) and 8.50 m (t = 0.650 s)"), "{}", d.detail);
    }

    #[test]
    fn dropped_frames_outside_the_window_are_not_the_cause() {
        // The paper's 2.5 m threshold never reaches past the 9.37 m needed: dropped or not,
        // the policy is why.
        let (f, dropped) = dropping(approach(15.0, 2.5, |_, z| (true, Some(z), z <= 2.5)), &[11, 25]);
        assert_eq!(collision(&f, &dropped, None, 0, 2.0).cause, Cause::Policy);
        // Frames dropped before the window, with frame 11 in it processed: its reading decides.
        let (f, dropped) = dropping(approach(15.0, 9.87, |_, _| (false, None, false)), &[9, 10]);
        assert_eq!(collision(&f, &dropped, None, 0, 1.5).cause, Cause::NotSegmented);
        // A frame missing from the facts that the sensor did not drop is no dropped frame.
        let (f, _) = dropping(approach(15.0, 9.87, |_, z| (true, Some(z), z <= 9.87)), &[11]);
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::Policy);
        // A processed frame inside the gap (the obstacle out of the path then): no gap of
        // dropped frames alone, so no interpolation across it.
        let (mut f, dropped) = dropping(approach(15.0, 9.87, |_, z| (true, Some(z), z <= 9.87)), &[11]);
        let mut beside = f.iter().find(|fr| (fr.time - 0.5).abs() < 1e-9).unwrap().clone();
        beside.time = 0.53;
        beside.sightings[0].in_path = false;
        f.insert(f.iter().position(|fr| fr.time > 0.53).unwrap(), beside);
        assert_eq!(collision(&f, &dropped, None, 0, 1.5).cause, Cause::Policy);
        // Going away across the window while a frame drops (9.0 m, dropped, 10.2 m), then
        // back across it between two processed frames: the drop missed no chance.
        let mut f = approach(15.0, 9.87, |_, _| (true, None, false));
        let depths = [12.0, 10.5, 9.0, 0.0, 10.2];
        for (i, fr) in f.iter_mut().enumerate() {
            fr.sightings[0].true_depth =
                depths.get(i).copied().unwrap_or_else(|| (9.0 - 0.3 * (i - 5) as f32).max(0.1));
        }
        f.remove(3);
        let d = collision(&f, &[0.15], None, 0, 1.5);
        assert_eq!(d.cause, Cause::Policy, "{d:?}");
    }
    #[test]
    fn an_obstacle_that_runs_into_a_standing_robot_is_unavoidable() {
        // Read right and braked for in time: the robot stood at 1.2 s; the obstacle came on.
        let f = approach(15.0, 9.87, |_, z| (true, Some(z), z <= 9.87));
        let d = collision(&f, &[], Some(1.2), 0, 2.5);
        assert_eq!((d.cause, d.avoidable), (Cause::Unavoidable, false), "{d:?}");
        assert!(d.detail.starts_with("hit while standing") && (d.time - 1.2).abs() < 1e-9, "{d:?}");
        // Standing only after the impact: the frames decide (here unseen while stopping was
        // possible, then read right: late).
        let late = approach(15.0, 9.87, |_, z| if z < 9.0 { (true, Some(z), true) } else { (false, None, false) });
        assert_eq!(collision(&late, &[], Some(2.6), 0, 2.5).cause, Cause::Late);
    }

    #[test]
    fn the_need_and_reach_are_each_obstacles_own() {
        // A cart closing 0.8 m a frame from 30 m with the robot at 10 m/s: stopping short of
        // it needs 18.82 m, the policy fed its closing speed reaches 19.32 m. First in view at
        // 14.8 m: inside the need, unavoidable — with a standing box's 9.37 m need the same
        // frames would blame the policy that never braked.
        let closing = |need: f64, reach: f64| {
            let mut f = approach(30.0, reach, |_, _| (false, None, false));
            for fr in &mut f {
                let s = &mut fr.sightings[0];
                (s.true_depth, s.need) = (30.0 - 0.8 * (fr.time / 0.05).round() as f32, need);
                s.visible = s.true_depth < 15.5;
                (s.segmented, s.depth) = (s.visible, s.visible.then_some(s.true_depth));
            }
            f
        };
        let d = collision(&closing(18.82, 19.32), &[], None, 0, 1.9);
        assert_eq!((d.cause, d.avoidable), (Cause::Unavoidable, false), "{d:?}");
        assert!(d.detail.contains("18.82 m"), "{}", d.detail);
        let d = collision(&closing(9.37, 9.87), &[], None, 0, 1.9);
        assert_eq!((d.cause, d.avoidable), (Cause::Policy, true), "{d:?}");
    }
    #[test]
    fn an_obstacle_seen_on_its_way_into_the_path_in_time_is_a_path_entry() {
        // Beside the path until 6 m (inside the 9.37 m needed), but from 12 m on its course
        // takes it in before the robot could stop: a predicting policy could have.
        let mut f = approach(15.0, 9.87, |_, z| (true, Some(z), false));
        for fr in &mut f {
            let s = &mut fr.sightings[0];
            (s.in_path, s.in_path_soon) = (s.true_depth < 6.0, s.true_depth < 12.0);
        }
        let d = collision(&f, &[], None, 0, 1.5);
        assert_eq!((d.cause, d.avoidable), (Cause::PathEntry, true), "{d:?}");
        // The last frame it could still have been stopped for: 9.5 m, at 0.55 s.
        assert!((d.time - 0.55).abs() < 1e-9 && d.detail.contains("in view at 9.50 m"), "{d:?}");
        // Never on a course into the path before it was in it: unavoidable.
        for fr in &mut f {
            fr.sightings[0].in_path_soon = fr.sightings[0].in_path;
        }
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::Unavoidable);
        // On its course in, but out of view then (hidden): unavoidable too.
        for fr in &mut f {
            let s = &mut fr.sightings[0];
            (s.in_path_soon, s.visible) = (s.true_depth < 12.0, s.true_depth < 6.0);
        }
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::Unavoidable);
    }
    #[test]
    fn braking_for_another_obstacle_then_releasing_is_no_brake_release_for_this_one() {
        // The brakes are on (for something else) while this box is read right but never
        // braked for, then off: the release is not this collision's cause.
        let f = approach(15.0, 9.87, |i, z| (true, Some(z), i < 14));
        let mut f = f;
        for fr in &mut f {
            fr.sightings[0].braked_for = false;
        }
        let d = collision(&f, &[], None, 0, 1.5);
        assert_ne!(d.cause, Cause::BrakeReleased, "{d:?}");
        // The same frames braking for it: the release is the cause.
        let f = approach(15.0, 9.87, |i, z| (true, Some(z), i < 14));
        assert_eq!(collision(&f, &[], None, 0, 1.5).cause, Cause::BrakeReleased);
    }

    #[test]
    fn near_the_robot_a_reading_within_0_3_m_is_right() {
        // 3 m/s: need 1.47 m, the paper's 2.5 m reach; the box from 4 m, 0.15 m a frame.
        // Unseen in the window, then read 0.25 m long at 1.1–1.4 m (over 10 %, within
        // 0.3 m): a right reading, late — not an unsegmented box.
        let f: Vec<FrameFacts> = approach(30.0, 2.5, |_, _| (false, None, false))
            .into_iter()
            .enumerate()
            .map(|(i, mut fr)| {
                let s = &mut fr.sightings[0];
                (s.true_depth, s.need) = (4.0 - 0.15 * i as f32, 1.47);
                if s.true_depth < 1.45 {
                    (s.segmented, s.depth) = (true, Some(s.true_depth + 0.25));
                }
                fr
            })
            .filter(|fr| fr.sightings[0].true_depth > 0.5)
            .collect();
        let d = collision(&f, &[], None, 0, 1.5);
        assert_eq!(d.cause, Cause::Late, "{d:?}");
    }

    #[test]
    fn a_brake_is_needed_for_what_is_in_the_path_or_entering_it() {
        let base = approach(15.0, 9.87, |_, z| (true, Some(z), true))[0].sightings[0];
        let with = |in_path: bool, in_path_soon: bool| Sighting { in_path, in_path_soon, ..base };
        assert!(brake_needed(&[with(true, true)]));
        assert!(brake_needed(&[with(false, true)]), "entering the path: needed, though not in it yet");
        assert!(!brake_needed(&[with(false, false)]), "beside the path and staying there");
        assert!(brake_needed(&[with(false, false), with(false, true)]), "any one obstacle");
        assert!(!brake_needed(&[]), "nothing at all");
    }
    proptest::proptest! {
        #[test]
        fn a_collision_is_avoidable_exactly_when_first_seen_beyond_the_need(
            start in 3.0f32..30.0,
            need in 2.0f64..15.0,
            frames in proptest::collection::vec(
                (proptest::bool::ANY, 0u8..3, proptest::bool::ANY, proptest::option::of(0.5f32..40.0), proptest::bool::ANY),
                1..60,
            ),
            standing in proptest::option::of(0.0f64..3.0),
        ) {
            // Frames every 50 ms of an obstacle nearing 0.4 m a frame, seen or not (`visible`),
            // beside / entering / in the path (`where_`: 0, 1, 2), read anyhow, braked or not.
            let facts: Vec<FrameFacts> = frames
                .iter()
                .enumerate()
                .map(|(i, &(visible, where_, segmented, depth, brake))| {
                    let base = approach(start, need + 0.5, |_, _| (segmented, depth, brake))[0].sightings[0];
                    FrameFacts {
                        time: 0.05 * i as f64,
                        speed: 10.0,
                        brake,
                        sightings: vec![Sighting {
                            true_depth: start - 0.4 * i as f32,
                            visible,
                            in_path: where_ == 2,
                            in_path_soon: where_ >= 1,
                            need,
                            braked_for: brake,
                            keypoints_placed: false,
                            ..base
                        }],
                    }
                })
                .collect();
            let impact = 0.05 * frames.len() as f64;
            let d = collision(&facts, &[], standing, 0, impact);
            let first_sight = facts.iter().map(|f| f.sightings[0]).find(|s| s.visible && s.in_path_soon);
            // Standing only counts when the robot stood before the impact.
            let stood = standing.is_some_and(|t| t <= impact);
            let avoidable = !stood && first_sight.is_some_and(|s| s.true_depth as f64 >= need);
            proptest::prop_assert_eq!(d.avoidable, avoidable, "{:?}", d);
            proptest::prop_assert_eq!(d.avoidable, d.cause != Cause::Unavoidable);
        }
    }
}
