cd "$(dirname "$0")/../.."
P=tools/plant.sh
C="-p parallax-control"
D="-p parallax-detect --lib"
S="-p parallax-sim --lib"
E="-p parallax-eval --lib"
CT=crates/control/src/lib.rs
echo "== control"
$P $CT 'let (v, u) = (speed.max(0.0), closing.max(0.0));' 'let (v, u) = (speed.max(0.0), closing);' $C
$P $CT 'let response = latency_s + frame_period_s;' 'let response = latency_s;' $C
$P $CT 'braking_m: v * v / (2.0 * decel),' 'braking_m: v * v / decel,' $C
$P $CT 'closing_m: u * (response + v / decel),' 'closing_m: u * response,' $C
$P $CT 'Some(d.total() as f32 + margin)' 'Some(d.total() as f32)' $C
$P $CT '(Some(r), _) => r,' '(Some(_), _) => self.config.corridor_half_width,' $C
$P $CT 'Some(r) => j.object.unmeasured || j.object.depth.is_some_and(|d| d <= r),' 'Some(r) => j.object.depth.is_some_and(|d| d <= r),' $C
$P $CT 'Some(r) => j.object.unmeasured || j.object.depth.is_some_and(|d| d <= r),' 'Some(r) => j.object.unmeasured || j.object.depth.is_some_and(|d| d < r),' $C
$P $CT '.filter(|j| j.lateral.is_some_and(|(lo, hi)| lo <= hw && hi >= -hw))' '.filter(|j| j.lateral.is_some_and(|(lo, hi)| lo <= hw && hi <= hw))' $C
$P $CT '.filter(|j| j.lateral.is_some_and(|(lo, hi)| lo <= hw && hi >= -hw))' '.filter(|j| j.lateral.is_some_and(|(lo, hi)| lo >= -hw && hi <= hw))' $C
$P $CT '.min_by(|a, b| a.object.depth.unwrap_or(f32::INFINITY).total_cmp(&b.object.depth.unwrap_or(f32::INFINITY)));' '.max_by(|a, b| a.object.depth.unwrap_or(f32::INFINITY).total_cmp(&b.object.depth.unwrap_or(f32::INFINITY)));' $C
$P $CT '&& speed >= STOPPED_SPEED' '&& speed > STOPPED_SPEED' $C
$P $CT '&& self.last_seen.is_some_and(|t| time - t < self.config.hold_s - 1e-9);' '&& self.last_seen.is_some_and(|t| time - t <= self.config.hold_s);' $C
$P $CT 'if nearest.is_none() && !held {' 'if nearest.is_none() {' $C
$P $CT '(Some(j), _) => j.reach,' '(Some(j), _) => j.reach.filter(|_| j.object.depth.is_some()),' $C
$P $CT '(None, true) => self.latched,' '(None, true) => None,' $C
$P $CT 'effective: time + self.config.latency_s,' 'effective: time,' $C
$P $CT 'if d.effective > time + 1e-9 {' 'if d.effective > time + 0.05 {' $C
$P $CT 'closing_speed: nearest.map(|j| j.closing.max(0.0)),' 'closing_speed: nearest.map(|j| j.closing),' $C
$P $CT '(Some(u), _) => u,' '(Some(u), _) => -u,' $C
$P $CT '.map(|r| r.max(self.latched.unwrap_or(0.0)))' '' $C
echo "== cause"
CA=crates/sim/src/cause.rs
$P $CA 'if let Some(t) = standing_since.filter(|&t| t <= impact_time) {' 'if let Some(t) = standing_since {' $S
$P $CA '.rfind(|(_, s)| s.visible && s.in_path_soon && s.true_depth as f64 >= s.need);' '.find(|(_, s)| s.visible && s.in_path_soon && s.true_depth as f64 >= s.need);' $S
$P $CA '.rfind(|(_, s)| s.visible && s.in_path_soon && s.true_depth as f64 >= s.need);' '.rfind(|(_, s)| s.visible && s.in_path_soon);' $S
$P $CA 'if (s0.true_depth as f64) < s0.need {' 'if (s0.true_depth as f64) < s0.reach {' $S
$P $CA 'sighted.iter().filter(|(_, s)| s.true_depth as f64 >= s.need && s.true_depth as f64 <= s.reach).collect();' 'sighted.iter().filter(|(_, s)| s.true_depth as f64 >= s.need).collect();' $S
$P $CA 'sighted.iter().filter(|(_, s)| s.true_depth as f64 >= s.need && s.true_depth as f64 <= s.reach).collect();' 'sighted.iter().filter(|(_, s)| s.true_depth as f64 > s.need && s.true_depth as f64 <= s.reach).collect();' $S
$P $CA 's.segmented
            && s.depth.is_some_and' 's.depth.is_some_and' $S
$P $CA 'if let Some(r) = s.policy_reach.filter(|&r| r < read) {' 'if let Some(r) = s.policy_reach.filter(|&r| r < s.true_depth as f64) {' $S
$P $CA '        && d as f64 > sl.reach' '        && d as f64 > sl.need' $S
$P $CA 'if let Some((f, s)) = sighted.iter().find(|(f, s)| f.time > last.time && correct(s)) {' 'if let Some((f, s)) = sighted.iter().find(|(f, s)| f.time >= last.time && correct(s)) {' $S
$P $CA '(false, _) => (Cause::NotSegmented,' '(false, _) => (Cause::NoDepth,' $S
$P $CA 'if zb >= sb.need || frames.iter().any(|f| f.time > fa.time && f.time < fb.time) {' 'if frames.iter().any(|f| f.time > fa.time && f.time < fb.time) {' $S
$P $CA '(depth >= need && depth <= reach).then_some(DroppedChance {' '(depth <= reach).then_some(DroppedChance {' $S
$P $CA '.filter(|f| f.time < impact_time)' '.filter(|f| f.time <= impact_time + 1.0)' $S
echo "== report"
R=crates/eval/src/report.rs
$P $R 'let (n, p, z) = (n as f64, k as f64 / n as f64, 1.959964);' 'let (n, p, z) = (n as f64, k as f64 / n as f64, 1.644854);' $E
$P $R 'let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;' 'let half = z * (p * (1.0 - p) / n).sqrt() / denom;' $E
$P $R '((centre - half).clamp(0.0, p), (centre + half).clamp(p, 1.0))' '((centre - half).clamp(0.0, p), (centre + half).max(p))' $E
$P $R '((centre - half).clamp(0.0, p), (centre + half).clamp(p, 1.0))' '((centre - half).min(p), (centre + half).clamp(p, 1.0))' $E
$P $R '((centre - half).clamp(0.0, p), (centre + half).clamp(p, 1.0))' '((centre - half).clamp(0.0, p), (centre + half).min(1.0))' $E
$P $R '} else if conclusive == 0 {' '} else if runs.len() == 0 {' $E
$P $R 'at.iter().all(|r| !r.collided) && at.iter().any(|r| !r.inconclusive)' 'at.iter().all(|r| !r.collided)' $E
$P $R 'let interval = wilson(collisions, conclusive);' 'let interval = wilson(collisions, runs.len() as u64);' $E
$P $R 'let nuisance = count(&|r| r.r.summary.nuisance_brake);' 'let nuisance = count(&|r| r.r.summary.nuisance_brake && !r.collided);' $E
echo "== keypoints"
K=crates/detect/src/keypoints.rs
$P $K 'while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0 {' 'while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) < 0 {' $D
$P $K '(best, (lo + hi) as f32 / 2.0)' '(best, lo as f32)' $D
$P $K 'let (x0, x1) = ((lo - 1e-9).ceil(), (hi + 1e-9).floor());' 'let (x0, x1) = (lo.floor(), hi.ceil());' $D
$P $K 'let (c, cx) = pick(&ys, min_y, &xs);' 'let (c, cx) = pick(&ys, max_y, &xs);' $D
$P $K 'for p in out.iter_mut().skip(1) {' 'for p in out.iter_mut() {' $D
$P $K 'sy += (ymin + k as i32) as f64 * count;' 'sy += k as f64 * count;' $D
echo "== stereo"
ST=crates/detect/src/stereo.rs
$P $ST 'if x + h >= w || y - h < 0 || y + h >= hgt {' 'if x + h >= w || y + h >= hgt {' $D
$P $ST 'if mad < self.min_texture {' 'if mad <= self.min_texture {' $D
$P $ST 'if second <= cbest || cbest as f32 > self.uniqueness * second as f32 {' 'if cbest as f32 > self.uniqueness * second as f32 {' $D
$P $ST 's.cost.iter().enumerate().filter(|(k, _)| k.abs_diff(kbest) > 1).map(|(_, &c)| c).min().unwrap_or(u16::MAX);' 's.cost.iter().enumerate().filter(|(k, _)| k.abs_diff(kbest) > 0).map(|(_, &c)| c).min().unwrap_or(u16::MAX);' $D
$P $ST 'if d == dmax && dmax == self.max_disparity as i32 {' 'if d == dmax {' $D
$P $ST 'let (cm, cp) = (s.cost[kbest + 1] as f32, s.cost[kbest - 1] as f32);' 'let (cm, cp) = (s.cost[kbest - 1] as f32, s.cost[kbest + 1] as f32);' $D
$P $ST 'let denom = 2.0 * (cm.max(cp) - c0);' 'let denom = 2.0 * (cm.min(cp) - c0);' $D
$P $ST 'if (back as i32 - d).abs() > LR_TOLERANCE_PX {' 'if (back as i32 - d).abs() >= LR_TOLERANCE_PX {' $D
$P $ST 'let xr = (x - d) as usize - h as usize;' 'let xr = (x + d) as usize - h as usize;' $D
echo DONE
