cd "$(dirname "$0")/../.."
P=tools/plant.sh
D="-p parallax-detect"
# unmeasured rule
$P crates/detect/src/lib.rs 'let unmeasured = counts_unmeasured && depth.is_none() && g.segment.area >= large;' 'let unmeasured = counts_unmeasured && g.segment.area >= large;' $D
$P crates/detect/src/lib.rs 'let unmeasured = counts_unmeasured && depth.is_none() && g.segment.area >= large;' 'let unmeasured = counts_unmeasured && depth.is_none() && g.segment.area > large;' $D
$P crates/detect/src/lib.rs 'let unmeasured = counts_unmeasured && depth.is_none() && g.segment.area >= large;' 'let unmeasured = depth.is_none() && g.segment.area >= large;' $D
$P crates/detect/src/lib.rs 'let depth = measured.or(nearer_than.filter(|_| counts_unmeasured));' 'let depth = measured.or(nearer_than);' $D
$P crates/detect/src/lib.rs 'let bound = fb / (self.config.max_disparity as f32 + k.doffs);' 'let bound = fb / (self.config.max_disparity as f32);' $D
$P crates/detect/src/lib.rs 'let obstacle = unmeasured || depth.is_some_and(|d| d as f64 <= self.config.threshold_m);' 'let obstacle = depth.is_some_and(|d| d as f64 <= self.config.threshold_m);' $D
$P crates/detect/src/lib.rs 'let obstacle = unmeasured || depth.is_some_and(|d| d as f64 <= self.config.threshold_m);' 'let obstacle = unmeasured || depth.is_some_and(|d| d as f64 < self.config.threshold_m);' $D
$P crates/detect/src/lib.rs 'let ray = [(x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0];' 'let ray = [(x - k.cx) / k.fx, (y - k.cy) / k.fx, 1.0];' $D
$P crates/detect/src/lib.rs 'let ray = [(x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0];' 'let ray = [(x - k.cy) / k.fx, (y - k.cx) / k.fy, 1.0];' $D
# tracker
$P crates/detect/src/track.rs '(rejected.len() >= 2 && last(2).iter().all(|r| r.majority) && agree(last(2)))' '(rejected.len() >= 2 && last(2).iter().any(|r| r.majority) && agree(last(2)))' $D
$P crates/detect/src/track.rs '(rejected.len() >= 2 && last(2).iter().all(|r| r.majority) && agree(last(2)))' '(rejected.len() >= 2 && last(2).iter().all(|r| r.majority))' $D
$P crates/detect/src/track.rs '|| (rejected.len() >= n && agree(last(n)))' '|| (rejected.len() >= n - 1 && agree(last(n)))' $D
$P crates/detect/src/track.rs 'let expected = w[0].depth - ego_speed * (w[1].time - w[0].time) as f32;' 'let expected = w[0].depth;' $D
$P crates/detect/src/track.rs 'self.tracks.retain(|t| time - t.time <= c.forget_s + 1e-9);' 'self.tracks.retain(|t| time - t.time < c.forget_s);' $D
$P crates/detect/src/track.rs '.filter(|&(_, v)| v >= 0.2)' '.filter(|&(_, v)| v > 0.0)' $D
$P crates/detect/src/track.rs '(near.len() >= 3).then(|| (near.iter().sum::<f32>() / near.len() as f32, near.len()))' '(near.len() >= 2).then(|| (near.iter().sum::<f32>() / near.len() as f32, near.len()))' $D
$P crates/detect/src/track.rs 'let gate = c.gate_m.max(c.gate_fraction * m);' 'let gate = c.gate_m.max(c.gate_fraction * c.gate_m);' $D
$P crates/detect/src/track.rs 't.rate += c.beta * r / dt;' 't.rate += c.alpha * r / dt;' $D
$P crates/detect/src/track.rs 't.depth = predicted + c.alpha * r;' 't.depth = predicted + c.beta * r;' $D
