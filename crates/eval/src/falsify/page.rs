//! What a falsification found, as `falsify.json` ([`Falsification`]) and `report.html`: the
//! failures with their decisive frame and cause, the boundary plots, and the explored space
//! (a 2-D projection coloured by robustness).

use super::{Boundary, Candidate, Dimension, Domain, Method};
use crate::report::esc;
use crate::results::Shot;
use parallax_scene::Expect;
use parallax_scene::load::Drawn;
use serde::{Deserialize, Serialize};

/// `falsify.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Falsification {
    /// The scene file searched.
    pub target: String,
    pub method: Method,
    pub seed: u64,
    pub budget: u64,
    /// What every run must show (the scene's `[expect]`, or `collided = false`).
    pub requirement: Expect,
    pub space: Vec<Dimension>,
    pub runs: Runs,
    /// The search's run (1-based) that failed first; none: no run of the budget failed. A
    /// merge counts the islands' runs one island after the other.
    pub first_failure: Option<u64>,
    /// A split search's islands (`--shard`, `--merge`), each with its own first failure.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub islands: Vec<IslandRuns>,
    pub failures: Vec<Failure>,
    pub boundaries: Vec<Boundary>,
    /// Every run of the search, in order.
    pub explored: Vec<Explored>,
}

/// Runs made, by purpose.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Runs {
    pub search: u64,
    pub shrink: u64,
    pub boundaries: u64,
    /// The shrunk failures run once more, for their pictures (and to show they reproduce).
    pub replays: u64,
    /// `parallax explain`'s re-runs of the shrunk failures.
    pub explain: u64,
    pub total: u64,
}

/// One island of a split search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IslandRuns {
    pub shard: u64,
    pub of: u64,
    pub seed: u64,
    pub runs: u64,
    pub first_failure: Option<u64>,
}

/// One run of the search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Explored {
    pub values: Vec<Drawn>,
    pub robustness: f64,
    pub failed: bool,
}

/// A failure found, shrunk and written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    /// Its concrete scene, in the output folder (`failure-1.toml`).
    pub scene: String,
    /// The search's run that found it (1-based), and its values there.
    pub found_at: u64,
    pub found: Vec<Drawn>,
    /// Of the shrunk scene: its robustness, the check that fails, how it ends, its cause.
    pub robustness: f64,
    pub check: String,
    pub ending: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cause: Option<parallax_sim::cause::Diagnosis>,
    /// The shrunk point and the simplifications that led to it.
    pub shrunk: Candidate,
    pub steps: Vec<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decisive_frame: Option<Shot>,
    /// Which stage to fix (`parallax explain` of the shrunk scene), unless `--no-explain`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub explained: Option<crate::explain::Explanation>,
}

impl Falsification {
    /// One line per finding, for the terminal.
    pub fn lines(&self) -> Vec<String> {
        let mut out = vec![match self.first_failure {
            Some(n) => format!("first failure at search run {n} of {}", self.runs.search),
            None => format!("no failure in {} runs", self.runs.search),
        }];
        for i in &self.islands {
            let first = i.first_failure.map_or("no failure".into(), |n| format!("first failure at its run {n}"));
            out.push(format!("island {}/{} (seed {}): {} runs, {first}", i.shard, i.of, i.seed, i.runs));
        }
        for f in &self.failures {
            let cause = f.cause.as_ref().map_or(String::new(), |c| format!("; cause: {}", c.cause.name()));
            let fix = f.explained.as_ref().map_or(String::new(), |e| format!("; {}", e.verdict()));
            out.push(format!(
                "{}: fails `{}` (robustness {:.3}): {}{cause}{fix}",
                f.scene, f.check, f.robustness, f.ending
            ));
        }
        for b in &self.boundaries {
            out.push(format!("failure-{}: {}", b.failure, b.words()));
        }
        out
    }
}

/// `report.html`.
pub fn html(f: &Falsification) -> String {
    let mut h = String::new();
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>");
    h.push_str(&esc(&format!("Falsification of {}", f.target)));
    h.push_str("</title>\n<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:4px 8px;vertical-align:top}img{max-width:320px}</style></head><body>\n");
    h.push_str(&format!("<h1>Falsification of <code>{}</code></h1>\n", esc(&f.target)));
    let requirement = toml::to_string(&f.requirement).unwrap_or_default();
    h.push_str(&format!(
        "<p>Requirement (every run): <code>{}</code>. Search: {} from seed {}, budget {} runs. Runs made: {} search, {} shrinking, {} boundaries, {} replays, {} explaining ({} in all).</p>\n",
        esc(requirement.trim().replace('\n', "; ").as_str()),
        match f.method {
            Method::Cem => "a Latin hypercube, then the cross-entropy method",
            Method::Random => "random draws, as a sweep makes them",
        },
        f.seed,
        f.budget,
        f.runs.search,
        f.runs.shrink,
        f.runs.boundaries,
        f.runs.replays,
        f.runs.explain,
        f.runs.total
    ));
    h.push_str(&format!(
        "<p><strong>{}</strong></p>\n",
        esc(&match f.first_failure {
            Some(n) => format!("First failure at search run {n}; {} failure(s) shrunk and written.", f.failures.len()),
            None => format!("No run of the {} failed.", f.runs.search),
        })
    ));
    h.push_str("<h2>Failures</h2>\n");
    if f.failures.is_empty() {
        h.push_str("<p>None found.</p>\n");
    } else {
        h.push_str("<table><tr><th>scene</th><th>found at run</th><th>fails</th><th>robustness</th><th>how it ends</th><th>cause</th><th>which stage fixes it (explain)</th><th>shrunk by</th><th>decisive frame</th></tr>\n");
        for x in &f.failures {
            let cause = x.cause.as_ref().map_or("—".into(), |c| format!("{}: {}", c.cause.name(), c.detail));
            let frame = x.decisive_frame.as_ref().map_or("—".into(), |s| {
                format!(
                    "<img src=\"{}\" alt=\"decisive frame at {:.3} s\"><br>t = {:.3} s",
                    esc(&s.file),
                    s.time,
                    s.time
                )
            });
            h.push_str(&format!(
                "<tr><td><a href=\"{0}\">{0}</a></td><td>{1}</td><td><code>{2}</code></td><td>{3:.3}</td><td>{4}</td><td>{5}</td><td>{8}</td><td>{6}</td><td>{7}</td></tr>\n",
                esc(&x.scene),
                x.found_at,
                esc(&x.check),
                x.robustness,
                esc(&x.ending),
                esc(&cause),
                esc(&x.steps.join("; ")),
                frame,
                esc(&x.explained.as_ref().map_or("not asked (--no-explain)".into(), |e| e.verdict()))
            ));
        }
        h.push_str("</table>\n");
    }
    h.push_str("<h2>Boundaries</h2>\n");
    if f.boundaries.is_empty() {
        h.push_str("<p>None: no failure to bisect from.</p>\n");
    }
    for x in 1..=f.failures.len() {
        let mine: Vec<&Boundary> = f.boundaries.iter().filter(|b| b.failure == x).collect();
        if mine.is_empty() {
            continue;
        }
        h.push_str(&format!("<h3>failure-{x}</h3>\n<ul>\n"));
        for b in &mine {
            h.push_str(&format!("<li>{}</li>\n", esc(&b.words())));
        }
        h.push_str("</ul>\n");
        for b in mine.iter().filter(|b| !b.edges.is_empty()) {
            h.push_str(&format!("<p>{}</p>\n{}\n", esc(&b.words()), boundary_plot(b)));
        }
    }
    h.push_str("<h2>Explored space</h2>\n");
    h.push_str(&space_plot(f));
    h.push_str("</body></html>\n");
    h
}

/// SVG: robustness against the parameter's value over the bisection's probes, the boundary
/// marked.
fn boundary_plot(b: &Boundary) -> String {
    use plotters::prelude::*;
    let (xs, rs): (Vec<f64>, Vec<f64>) = b.probes.iter().map(|p| (p[0], p[1])).unzip();
    let (x0, x1) = span(&xs);
    let (r0, r1) = span(&rs);
    let (r0, r1) = (r0.min(0.0), r1.max(0.0));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (560, 300)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, r0..r1)
            .expect("chart");
        let _ = chart.configure_mesh().x_desc(b.parameter.as_str()).y_desc("robustness").draw();
        let _ = chart.draw_series(LineSeries::new([(x0, 0.0), (x1, 0.0)], BLACK.stroke_width(1)));
        for e in &b.edges {
            let _ = chart.draw_series(LineSeries::new([(e.value, r0), (e.value, r1)], RED.stroke_width(2)));
        }
        let _ = chart.draw_series(
            b.probes
                .iter()
                .map(|p| Circle::new((p[0], p[1]), 4, if p[1] < 0.0 { RED.filled() } else { BLUE.filled() })),
        );
        let _ = root.present();
    }
    svg
}

/// The range of `v`, widened so that a single value still spans something.
fn span(v: &[f64]) -> (f64, f64) {
    let lo = v.iter().copied().filter(|x| x.is_finite()).fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().filter(|x| x.is_finite()).fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}

/// The two dimensions along which the search's robustness changes most (by rank
/// correlation), for the 2-D projection.
fn projection(f: &Falsification) -> (usize, Option<usize>) {
    let rank = |v: &[f64]| -> Vec<f64> {
        let mut order: Vec<usize> = (0..v.len()).collect();
        order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
        let mut r = vec![0.0; v.len()];
        for (k, &i) in order.iter().enumerate() {
            r[i] = k as f64;
        }
        r
    };
    let rob = rank(&f.explored.iter().map(|e| e.robustness).collect::<Vec<_>>());
    let mut scored: Vec<(f64, usize)> = (0..f.space.len())
        .map(|d| {
            let x = rank(&f.explored.iter().map(|e| f.space[d].domain.unit(e.values[d])).collect::<Vec<_>>());
            (correlation(&x, &rob).abs(), d)
        })
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    (scored[0].1, scored.get(1).map(|s| s.1))
}

fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    if n < 2.0 {
        return 0.0;
    }
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    if va == 0.0 || vb == 0.0 { 0.0 } else { cov / (va * vb).sqrt() }
}

/// SVG: every search run on the two dimensions that matter most (each scaled to its range),
/// coloured by robustness (red fails, blue passes; paler nearer 0), failures as crosses.
fn space_plot(f: &Falsification) -> String {
    use plotters::prelude::*;
    if f.explored.is_empty() {
        return "<p>No runs.</p>\n".into();
    }
    let (a, b) = projection(f);
    let name = |d: usize| {
        format!("{} (0 = {}, 1 = {})", f.space[d].key, end(&f.space[d].domain, 0.0), end(&f.space[d].domain, 1.0))
    };
    let scale = f.explored.iter().map(|e| e.robustness.abs()).filter(|r| r.is_finite()).fold(1e-9, f64::max);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 520)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{} search runs, coloured by robustness", f.explored.len()), ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(-0.02..1.02, -0.02..1.02)
            .expect("chart");
        let _ = chart.configure_mesh().x_desc(name(a)).y_desc(b.map_or("(one dimension)".into(), name)).draw();
        for (i, e) in f.explored.iter().enumerate() {
            let x = f.space[a].domain.unit(e.values[a]);
            let y = b.map_or(i as f64 / f.explored.len() as f64, |b| f.space[b].domain.unit(e.values[b]));
            let t = (e.robustness.abs() / scale).clamp(0.0, 1.0).sqrt();
            let pale = (220.0 * (1.0 - t)) as u8;
            let colour = if e.failed { RGBColor(255, pale, pale) } else { RGBColor(pale, pale, 255) };
            if e.failed {
                let _ = chart.draw_series([Cross::new((x, y), 5, colour.stroke_width(2))]);
            } else {
                let _ = chart.draw_series([Circle::new((x, y), 4, colour.filled())]);
            }
        }
        let _ = root.present();
    }
    format!(
        "<p>Projection on the two dimensions whose values rank-correlate most with the robustness; crosses failed.</p>\n{svg}\n"
    )
}

fn end(d: &Domain, u: f64) -> String {
    match d.at(u) {
        Drawn::Number(x) => format!("{}", super::shrink::tidy(x, 1e-3)),
        Drawn::Item(i) => match d {
            Domain::Items { items } => items[i].clone(),
            Domain::Range { .. } => i.to_string(),
        },
    }
}
