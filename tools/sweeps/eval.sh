cd "$(dirname "$0")/../.."
P=tools/plant.sh; E="-p parallax-eval --lib"
$P crates/eval/src/report.rs '} else if interval.1 >= target {' '} else if interval.1 > target {' $E
$P crates/eval/src/report.rs '(z2 * (1.0 - target) / target).floor() as u64 + 1' '(z2 * (1.0 - target) / target).floor() as u64' $E
$P crates/eval/src/report.rs '|| matches!(r.summary.outcome, Outcome::TimedOut { .. }) && r.summary.obstacle_ahead_at_end;' '|| matches!(r.summary.outcome, Outcome::TimedOut { .. });' $E
$P crates/eval/src/report.rs 'let conclusive = runs.len() as u64 - inconclusive;' 'let conclusive = runs.len() as u64;' $E
$P crates/eval/src/report.rs '} else if nuisance > 0 {' '} else if nuisance > 1 {' $E
$P crates/eval/src/report.rs 'Finding::TooFewRuns { more: runs_needed(target).saturating_sub(conclusive) }' 'Finding::TooFewRuns { more: runs_needed(target).saturating_sub(collisions) }' $E
$P crates/sim/src/cause.rs 'if f.brake && s.braked_for && (braking || s.true_depth as f64 >= s.need) {' 'if f.brake && (braking || s.true_depth as f64 >= s.need) {' -p parallax-sim --lib
$P crates/sim/src/cause.rs '&& s.depth.is_some_and(|d| d as f64 <= s.reach && (d - s.true_depth).abs() <= (0.1 * s.true_depth).max(0.3))' '&& s.depth.is_some_and(|d| d as f64 <= s.reach && (d - s.true_depth).abs() <= (0.1 * s.true_depth))' -p parallax-sim --lib
$P crates/sim/src/cause.rs '.filter(|(_, s)| s.visible && s.in_path)' '.filter(|(_, s)| s.in_path)' -p parallax-sim --lib
