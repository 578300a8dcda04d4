//! Where to look next: the search over a space of [`Dimension`]s, pure and deterministic for
//! a seed. `cem` starts space-filling (a Latin hypercube: every dimension's range cut into as
//! many strata as the first batch has points, each stratum sampled once) and then turns
//! adaptive — the cross-entropy method: a Gaussian per dimension, refitted after every run to
//! the few runs of lowest robustness so far (the elite), sampled for the next batch; when
//! [`STALL`] runs bring no new lowest, it restarts with a fresh hypercube. `random`
//! draws every point as a sweep draws its seeds (each distribution by its own law, a `--vary`
//! range uniformly): the baseline falsify is measured against.

use super::{Dimension, Domain};
use parallax_scene::load::Drawn;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How the search proposes points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// A Latin hypercube, then the cross-entropy method.
    Cem,
    /// Independent draws, as a sweep makes them.
    Random,
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Method, String> {
        match s {
            "cem" => Ok(Method::Cem),
            "random" => Ok(Method::Random),
            _ => Err(format!(
                "unknown search method `{s}`: cem (a Latin hypercube, then the cross-entropy method) or random (as a sweep draws)"
            )),
        }
    }
}

/// How many of the runs so far (those of lowest robustness) the cross-entropy method refits to.
const ELITE: usize = 4;
/// How much of the old Gaussian each refit keeps.
const SMOOTHING: f64 = 0.3;
/// Points told without a new best (by a twentieth) before the search restarts.
const STALL: usize = 12;
/// The narrowest a dimension's Gaussian gets (in units of its range): the search keeps
/// looking around its best points.
const MIN_SD: f64 = 0.03;

/// The state of one search.
pub struct Search {
    domains: Vec<Domain>,
    method: Method,
    rng: ChaCha8Rng,
    /// Points of the space-filling start still to propose (cem).
    start: Vec<Vec<f64>>,
    /// Every point told since the last (re)start, in the unit cube, and its robustness.
    seen: Vec<(Vec<f64>, f64)>,
    /// Size of a space-filling start, and the points told since the best of this start
    /// last improved.
    initial: usize,
    stalled: usize,
    mean: Vec<f64>,
    sd: Vec<f64>,
}

impl Search {
    /// A search of `dims` from `seed`; `cem` fills the space with `initial` points first.
    pub fn new(dims: &[Dimension], method: Method, seed: u64, initial: usize) -> Search {
        let domains: Vec<Domain> = dims.iter().map(|d| d.domain.clone()).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = domains.len();
        let start = match method {
            Method::Cem => latin_hypercube(n, initial.max(1), &mut rng),
            Method::Random => vec![],
        };
        Search {
            domains,
            method,
            rng,
            start,
            seen: vec![],
            initial: initial.max(1),
            stalled: 0,
            mean: vec![0.5; n],
            sd: vec![0.3; n],
        }
    }

    /// The next `count` points to run.
    pub fn propose(&mut self, count: usize) -> Vec<Vec<Drawn>> {
        (0..count)
            .map(|_| match self.method {
                Method::Random => {
                    let rng = &mut self.rng;
                    self.domains.iter().map(|d| d.draw(rng)).collect()
                }
                Method::Cem => {
                    let u = if self.start.is_empty() {
                        let rng = &mut self.rng;
                        self.mean.iter().zip(&self.sd).map(|(&m, &s)| gaussian(rng, m, s).clamp(0.0, 1.0)).collect()
                    } else {
                        self.start.remove(0)
                    };
                    self.domains.iter().zip(&u).map(|(d, &u)| d.at(u)).collect()
                }
            })
            .collect()
    }

    /// The robustness of a point run; once the space-filling start is used up, the
    /// cross-entropy method refits to the elite.
    pub fn tell(&mut self, point: &[Drawn], robustness: f64) {
        let u = self.domains.iter().zip(point).map(|(d, v)| d.unit(*v)).collect();
        let best = self.seen.iter().map(|s| s.1).fold(f64::INFINITY, f64::min);
        // A new best by at least a twentieth counts as progress.
        self.stalled = if robustness < best - 0.05 * best.abs() { 0 } else { self.stalled + 1 };
        self.seen.push((u, robustness));
        if self.method != Method::Cem || !self.start.is_empty() {
            return;
        }
        if self.stalled >= STALL {
            // Stuck on a minimum that does not fail: start afresh elsewhere, forgetting it
            // (a robustness can lead away from the failures — a stopping-distance policy
            // stops as close at 4 m/s as at 12).
            self.start = latin_hypercube(self.domains.len(), self.initial, &mut self.rng);
            self.seen.clear();
            self.stalled = 0;
            self.mean.iter_mut().for_each(|m| *m = 0.5);
            self.sd.iter_mut().for_each(|s| *s = 0.3);
        } else {
            self.refit();
        }
    }

    fn refit(&mut self) {
        let mut order: Vec<usize> = (0..self.seen.len()).collect();
        order.sort_by(|&a, &b| self.seen[a].1.total_cmp(&self.seen[b].1).then(a.cmp(&b)));
        let k = ELITE.min(self.seen.len());
        let elite = &order[..k];
        for d in 0..self.mean.len() {
            let m = elite.iter().map(|&i| self.seen[i].0[d]).sum::<f64>() / k as f64;
            let var = elite.iter().map(|&i| (self.seen[i].0[d] - m).powi(2)).sum::<f64>() / k as f64;
            self.mean[d] = SMOOTHING * self.mean[d] + (1.0 - SMOOTHING) * m;
            self.sd[d] = (SMOOTHING * self.sd[d] + (1.0 - SMOOTHING) * var.sqrt()).max(MIN_SD);
        }
    }
}

/// `n` points in `dims` dimensions of the unit cube, one in each of the `n` strata of every
/// dimension.
fn latin_hypercube(dims: usize, n: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    let mut points = vec![vec![0.0; dims]; n];
    for d in 0..dims {
        let mut strata: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            strata.swap(i, rng.random_range(0..=i));
        }
        for (p, s) in points.iter_mut().zip(strata) {
            p[d] = (s as f64 + rng.random::<f64>()) / n as f64;
        }
    }
    points
}

fn gaussian(rng: &mut ChaCha8Rng, mean: f64, sd: f64) -> f64 {
    let z: f64 = rng.sample(rand_distr::StandardNormal);
    mean + sd * z
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dims(n: usize) -> Vec<Dimension> {
        (0..n)
            .map(|i| Dimension {
                key: format!("x{i}"),
                from: "test".into(),
                domain: Domain::Range { lo: 0.0, hi: 1.0, integer: false, normal: None },
                nominal: Drawn::Number(0.5),
                obstacle: None,
            })
            .collect()
    }

    fn number(v: &Drawn) -> f64 {
        match v {
            Drawn::Number(x) => *x,
            Drawn::Item(_) => unreachable!(),
        }
    }

    #[test]
    fn the_start_fills_every_stratum_of_every_dimension() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let pts = latin_hypercube(3, 10, &mut rng);
        for d in 0..3 {
            let mut strata: Vec<usize> = pts.iter().map(|p| (p[d] * 10.0) as usize).collect();
            strata.sort();
            assert_eq!(strata, (0..10).collect::<Vec<_>>());
        }
    }

    #[test]
    fn the_same_seed_proposes_the_same_points() {
        let run = |seed| {
            let mut s = Search::new(&dims(4), Method::Cem, seed, 6);
            let mut out = vec![];
            for _ in 0..5 {
                for p in s.propose(3) {
                    let r = p.iter().map(number).sum::<f64>();
                    s.tell(&p, r);
                    out.push(p);
                }
            }
            out
        };
        assert_eq!(run(1), run(1));
        assert_ne!(run(1), run(2));
    }

    /// Runs until a point fails (robustness < 0) or `budget` is spent: the run that failed first.
    fn first_failure(method: Method, seed: u64, budget: usize, f: impl Fn(&[f64]) -> f64) -> Option<usize> {
        let mut s = Search::new(&dims(3), method, seed, 8);
        let mut n = 0;
        while n < budget {
            for p in s.propose(4) {
                n += 1;
                let x: Vec<f64> = p.iter().map(number).collect();
                let r = f(&x);
                if r < 0.0 {
                    return Some(n);
                }
                s.tell(&p, r);
            }
        }
        None
    }

    #[test]
    fn the_cross_entropy_method_finds_a_rare_corner_sooner_than_random_draws() {
        // Fails only in the corner x0, x1 > 0.95 (a quarter of a percent of the space: random
        // draws need 277 runs at the median); the robustness leads there.
        let f = |x: &[f64]| (0.95 - x[0]).max(0.95 - x[1]);
        let median = |method| {
            let mut runs: Vec<usize> = (0..11).map(|seed| first_failure(method, seed, 600, f).unwrap_or(601)).collect();
            runs.sort();
            runs[5]
        };
        let (cem, random) = (median(Method::Cem), median(Method::Random));
        assert!(cem * 2 < random, "median runs to the first failure: cem {cem}, random {random}");
    }
}
