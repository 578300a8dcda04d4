//! A failure made simple, and where it begins. [`shrink`] takes a failing point and keeps
//! every simplification under which the run still fails, in this order: obstacles removed
//! (last first), moving obstacles stopped, each value set to its nominal — or, when that
//! passes, moved toward it by bisection — and rounded (the coarsest rounding that still
//! fails), pass after pass until one keeps nothing, and the duration cut to the failure's time plus half a second. [`boundaries`]
//! then bisects, along every dimension of the shrunk failure, between its value and each end
//! of the range that passes: "fails above 4.61". Both only call `run`; which runs are made
//! is fixed by the failure, so a repeated call makes the same runs.

use super::{Candidate, Domain, Target, Trial};
use crate::EvalError;
use parallax_scene::load::Drawn;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The simplest failure found, and how it was reached.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Shrunk {
    pub trial: Trial,
    /// Every simplification kept, in words (`removed obstacle 1`, `robot.speed 7.31 → 7.3`).
    pub steps: Vec<String>,
    /// Runs it took.
    pub runs: u64,
}

/// Most passes over the values.
const VALUE_PASSES: usize = 3;
/// Steps of the bisection toward a nominal value that passes.
const TOWARD_NOMINAL_STEPS: u32 = 3;
/// Finest rounding tried, in powers of ten below the range's order of magnitude.
const ROUNDING_DIGITS: i32 = 3;

/// Shrinks the failure `start` of `target`.
pub fn shrink(
    target: &Target,
    start: &Trial,
    run: &(dyn Fn(&Candidate) -> Result<Trial, EvalError> + Sync),
) -> Result<Shrunk, EvalError> {
    let mut best = start.clone();
    let mut steps = vec![];
    let mut runs = 0;
    // A simplification that makes the scene invalid (a duration cut before a waypoint's time)
    // is not kept; it is no run.
    let attempt = |c: Candidate, best: &mut Trial, runs: &mut u64| -> Result<bool, EvalError> {
        let t = match run(&c) {
            Err(EvalError::Input(_)) => return Ok(false),
            t => t?,
        };
        *runs += 1;
        let kept = t.failed;
        if kept {
            *best = t;
        }
        Ok(kept)
    };
    for i in (0..target.obstacles).rev() {
        if target.obstacles - best.candidate.removed.len() <= 1 {
            break;
        }
        let mut c = best.candidate.clone();
        c.removed.push(i);
        c.removed.sort_unstable();
        if attempt(c, &mut best, &mut runs)? {
            steps.push(format!("removed obstacle {i}"));
        }
    }
    for &i in &target.moving {
        if best.candidate.removed.contains(&i) {
            continue;
        }
        let mut c = best.candidate.clone();
        c.still.push(i);
        if attempt(c, &mut best, &mut runs)? {
            steps.push(format!("obstacle {i} stands still"));
        }
    }
    // Values, until a pass keeps nothing: one set to its nominal may let another go to its
    // own (a speed moved to its nominal can make a texture irrelevant).
    for _ in 0..VALUE_PASSES {
        let before = best.candidate.clone();
        for (d, dim) in target.dims.iter().enumerate() {
            if dim.obstacle.is_some_and(|o| best.candidate.removed.contains(&o)) {
                continue;
            }
            let was = best.candidate.values[d];
            if was == dim.nominal {
                continue;
            }
            let with = |v: Drawn| {
                let mut c = best.candidate.clone();
                c.values[d] = v;
                c
            };
            if attempt(with(dim.nominal), &mut best, &mut runs)? {
                steps.push(format!("{} {} → {} (nominal)", dim.key, show(was), show(dim.nominal)));
                continue;
            }
            let (Domain::Range { lo, hi, integer, .. }, Drawn::Number(nominal)) = (&dim.domain, dim.nominal) else {
                continue;
            };
            // Toward the nominal value (which passes) while it still fails.
            let (mut pass, mut fail) = (nominal, number(was));
            for _ in 0..TOWARD_NOMINAL_STEPS {
                let mid = if *integer { ((pass + fail) / 2.0).round() } else { (pass + fail) / 2.0 };
                if mid == pass || mid == fail {
                    break;
                }
                let mut c = best.candidate.clone();
                c.values[d] = Drawn::Number(mid);
                if attempt(c, &mut best, &mut runs)? {
                    fail = mid;
                } else {
                    pass = mid;
                }
            }
            // The coarsest rounding that still fails.
            let mut g = 10f64.powf((hi - lo).max(f64::MIN_POSITIVE).log10().floor());
            'round: for _ in 0..ROUNDING_DIGITS {
                if *integer && g < 1.0 {
                    break;
                }
                let near = (fail / g).round() * g;
                let other = if near > fail { near - g } else { near + g };
                for v in [near, other] {
                    let v = tidy(v, g);
                    if v == fail || v < *lo || v > *hi {
                        continue;
                    }
                    let mut c = best.candidate.clone();
                    c.values[d] = Drawn::Number(v);
                    if attempt(c, &mut best, &mut runs)? {
                        fail = v;
                        break 'round;
                    }
                }
                g /= 10.0;
            }
            if Drawn::Number(fail) != was {
                steps.push(format!("{} {} → {}", dim.key, show(was), show(Drawn::Number(fail))));
            }
        }
        if best.candidate == before {
            break;
        }
    }
    let cut = ((best.end_s + 0.5) * 2.0).ceil() / 2.0;
    if cut < best_duration(target, &best)? {
        let mut c = best.candidate.clone();
        c.duration_s = Some(cut);
        if attempt(c, &mut best, &mut runs)? {
            steps.push(format!("duration cut to {cut} s"));
        }
    }
    Ok(Shrunk { trial: best, steps, runs })
}

/// The duration the failing scene runs for now.
fn best_duration(target: &Target, best: &Trial) -> Result<f64, EvalError> {
    Ok(match best.candidate.duration_s {
        Some(d) => d,
        None => {
            target.scene(&best.candidate, "duration", &std::env::temp_dir().join("falsify-duration.toml"))?.0.duration_s
        }
    })
}

/// `v` rounded to the grid `g` without binary noise (`7.300000000000001` → `7.3`).
pub(super) fn tidy(v: f64, g: f64) -> f64 {
    let digits = (-g.log10().floor()).max(0.0) as usize;
    format!("{v:.digits$}").parse().unwrap_or(v)
}

fn number(v: Drawn) -> f64 {
    match v {
        Drawn::Number(x) => x,
        Drawn::Item(i) => i as f64,
    }
}

fn show(v: Drawn) -> String {
    match v {
        Drawn::Number(x) => format!("{}", tidy(x, 1e-4)),
        Drawn::Item(i) => format!("item {i}"),
    }
}

/// Where a failure turns into a pass along one dimension, the others held.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Edge {
    /// The boundary: the middle of the last failing and passing values.
    pub value: f64,
    /// It fails on this side of `value`: `above` or `below`.
    pub fails: String,
    pub fails_at: f64,
    pub passes_at: f64,
}

/// A failure's boundary along one dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Boundary {
    /// Which failure (1-based, as `failure-K.toml`).
    pub failure: usize,
    pub parameter: String,
    /// The failure's own value.
    pub at: Drawn,
    /// Where it turns into a pass (none: it fails over the whole range, or passes nowhere else).
    pub edges: Vec<Edge>,
    /// A choice's items it fails with, and passes with.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fails_with: Vec<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub passes_with: Vec<String>,
    /// Every value tried and its robustness.
    pub probes: Vec<[f64; 2]>,
}

impl Boundary {
    /// In words: `fails above robot.speed = 4.61 (passes at 4.57)`.
    pub fn words(&self) -> String {
        if !self.fails_with.is_empty() || !self.passes_with.is_empty() {
            return format!(
                "{}: fails with {}; passes with {}",
                self.parameter,
                list(&self.fails_with),
                list(&self.passes_with)
            );
        }
        if self.edges.is_empty() {
            return format!("{}: fails over its whole range", self.parameter);
        }
        let edges: Vec<String> = self
            .edges
            .iter()
            .map(|e| {
                format!(
                    "{} {} = {} (passes at {})",
                    e.fails,
                    self.parameter,
                    tidy(e.value, 1e-3),
                    tidy(e.passes_at, 1e-4)
                )
            })
            .collect();
        format!("fails {}", edges.join(" and "))
    }
}

fn list(items: &[String]) -> String {
    if items.is_empty() { "none".into() } else { items.join(", ") }
}

/// The boundaries of failure `k` (its shrunk trial `failure`) along every dimension that
/// still matters, the dimensions on the pool's workers; `steps` bisections each. They are
/// taken at the scene's own duration: a duration cut to the failure's time would end a
/// slower run before it got there, and call that a pass.
pub fn boundaries(
    target: &Target,
    k: usize,
    failure: &Trial,
    steps: u32,
    run: &(dyn Fn(&Candidate) -> Result<Trial, EvalError> + Sync),
) -> Result<Vec<Boundary>, EvalError> {
    let uncut = Candidate { duration_s: None, ..failure.candidate.clone() };
    let failure = &if uncut == failure.candidate { failure.clone() } else { run(&uncut)? };
    if !failure.failed {
        return Ok(vec![]);
    }
    let dims: Vec<usize> = (0..target.dims.len())
        .filter(|&d| !target.dims[d].obstacle.is_some_and(|o| failure.candidate.removed.contains(&o)))
        .collect();
    dims.par_iter().map(|&d| boundary(target, k, failure, d, steps, run)).collect()
}

fn boundary(
    target: &Target,
    k: usize,
    failure: &Trial,
    d: usize,
    steps: u32,
    run: &(dyn Fn(&Candidate) -> Result<Trial, EvalError> + Sync),
) -> Result<Boundary, EvalError> {
    let dim = &target.dims[d];
    let at = failure.candidate.values[d];
    let with = |v: Drawn| {
        let mut c = failure.candidate.clone();
        c.values[d] = v;
        run(&c)
    };
    let mut b = Boundary {
        failure: k,
        parameter: dim.key.clone(),
        at,
        edges: vec![],
        fails_with: vec![],
        passes_with: vec![],
        probes: vec![[number(at), failure.robustness]],
    };
    match &dim.domain {
        Domain::Items { items } => {
            for (i, item) in items.iter().enumerate() {
                let t = if Drawn::Item(i) == at { failure.clone() } else { with(Drawn::Item(i))? };
                b.probes.push([i as f64, t.robustness]);
                if t.failed { b.fails_with.push(item.clone()) } else { b.passes_with.push(item.clone()) }
            }
        }
        Domain::Range { lo, hi, integer, .. } => {
            let x = number(at);
            for end in [*lo, *hi] {
                if end == x {
                    continue;
                }
                let t = match with(Drawn::Number(end)) {
                    // The range's end makes no valid scene here: no boundary on that side.
                    Err(EvalError::Input(_)) => continue,
                    t => t?,
                };
                b.probes.push([end, t.robustness]);
                if t.failed {
                    continue;
                }
                let (mut fail, mut pass) = (x, end);
                for _ in 0..steps {
                    let mid = if *integer { ((fail + pass) / 2.0).round() } else { (fail + pass) / 2.0 };
                    if mid == fail || mid == pass {
                        break;
                    }
                    let t = with(Drawn::Number(mid))?;
                    b.probes.push([mid, t.robustness]);
                    if t.failed {
                        fail = mid;
                    } else {
                        pass = mid;
                    }
                }
                let fails = if fail > pass { "above" } else { "below" };
                b.edges.push(Edge { value: (fail + pass) / 2.0, fails: fails.into(), fails_at: fail, passes_at: pass });
            }
        }
    }
    b.probes.sort_by(|a, b| a[0].total_cmp(&b[0]));
    Ok(b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::falsify::Vary;

    /// A family of two obstacles — a box in the path, a person walking beside it — whose
    /// "runs" are a rule, not the simulator: the box is hit above 4.6 m/s, nothing else
    /// matters, and the run ends at 2 s.
    /// (`test`: the test's own folder — tests of one process run at once.)
    fn family(test: &str) -> (Target, impl Fn(&Candidate) -> Result<Trial, EvalError> + Sync) {
        let dir = std::env::temp_dir().join(format!("parallax-shrink-{test}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("family.toml");
        std::fs::write(
            &file,
            "name = \"family\"\n[[obstacle]]\nname = \"box\"\nshape = \"box\"\nsize = [0.5, 0.5, 0.5]\n\
             at = [{ uniform = [12.0, 20.0] }, 0.0]\n[[obstacle]]\nname = \"walker\"\nshape = \"cylinder\"\n\
             radius = 0.3\nheight = 1.7\nat = [8.0, 3.0]\n\
             motion = { waypoints = [[0.0, 8.0, 3.0], [{ uniform = [2.0, 4.0] }, 8.0, 6.0]] }\n",
        )
        .unwrap();
        let target = Target::new(&file, &[Vary { key: "speed".into(), lo: 1.0, hi: 6.0 }], &[]).unwrap();
        let speed = target.dims.iter().position(|d| d.key == "robot.speed").unwrap();
        let run = move |c: &Candidate| {
            let Drawn::Number(v) = c.values[speed] else { unreachable!() };
            let hit = !c.removed.contains(&0) && v > 4.6;
            let robustness = if c.removed.contains(&0) { 1.0 } else { 4.6 - v };
            Ok(Trial {
                candidate: c.clone(),
                robustness: if hit { robustness.min(-1e-3) } else { robustness.max(0.0) },
                failed: hit,
                check: "collided false".into(),
                ending: if hit { "collided" } else { "stopped" }.into(),
                cause: None,
                end_s: 2.0,
            })
        };
        (target, run)
    }

    #[test]
    fn a_failure_shrinks_to_one_obstacle_round_values_and_a_cut_duration() {
        let (target, run) = family("shrinks");
        let keys: Vec<&str> = target.dims.iter().map(|d| d.key.as_str()).collect();
        assert_eq!(keys, ["obstacle[0].at[0]", "obstacle[1].motion.waypoints[1][0]", "robot.speed"]);
        let start = run(&Candidate {
            values: vec![Drawn::Number(17.31), Drawn::Number(3.2), Drawn::Number(5.87)],
            ..target.nominal()
        })
        .unwrap();
        assert!(start.failed);
        let s = shrink(&target, &start, &run).unwrap();
        // The walker goes (its values with it); the box moves to its nominal 16 m; the speed,
        // whose nominal (10 m/s, out of the range: its middle, 3.5) passes, is moved toward
        // it and rounded to a whole number that still fails.
        assert_eq!(s.trial.candidate.removed, [1]);
        assert_eq!(s.trial.candidate.values, [Drawn::Number(16.0), Drawn::Number(3.2), Drawn::Number(5.0)]);
        assert_eq!(s.trial.candidate.duration_s, Some(2.5));
        assert!(s.trial.failed);
        assert_eq!(s.steps[0], "removed obstacle 1");
        let (scene, text) =
            target.scene(&s.trial.candidate, "shrunk", &std::env::temp_dir().join("shrunk.toml")).unwrap();
        assert_eq!(scene.obstacles.len(), 1);
        assert_eq!((scene.robot.speed, scene.obstacles[0].at, scene.duration_s), (5.0, [16.0, 0.0], 2.5));
        assert!(!text.contains("uniform"), "{text}");
    }

    #[test]
    fn the_boundary_is_found_by_bisection_on_the_side_that_passes() {
        let (target, run) = family("boundary");
        let start = run(&Candidate {
            values: vec![Drawn::Number(16.0), Drawn::Number(3.0), Drawn::Number(5.0)],
            removed: vec![1],
            duration_s: Some(2.5),
            ..target.nominal()
        })
        .unwrap();
        let b = boundaries(&target, 1, &start, 7, &run).unwrap();
        // The walker's dimension is gone with the walker.
        let names: Vec<&str> = b.iter().map(|b| b.parameter.as_str()).collect();
        assert_eq!(names, ["obstacle[0].at[0]", "robot.speed"]);
        assert!(b[0].edges.is_empty(), "the box's distance does not matter: {:?}", b[0]);
        assert_eq!(b[0].words(), "obstacle[0].at[0]: fails over its whole range");
        let e = &b[1].edges;
        assert_eq!(e.len(), 1, "{e:?}");
        assert_eq!(e[0].fails, "above");
        assert!((e[0].value - 4.6).abs() < 4.0 / 128.0, "{e:?}");
        assert!(e[0].fails_at > 4.6 && e[0].passes_at <= 4.6, "{e:?}");
        assert!(b[1].words().starts_with("fails above robot.speed = 4.6"), "{}", b[1].words());
    }
}
