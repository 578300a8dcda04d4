//! What a sweep's runs say, as statistics: collision rates with Wilson intervals per sweep
//! cell, the paper's Table 1 (object-level vs pixel-level, per segmenter), the safety
//! verdict per speed, written as Markdown and as a self-contained HTML page with SVG plots.

use crate::sweep::{RunRecord, policy_name};
use parallax_detect::{ObjectRecall, PrecisionRecall};
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// 95 % Wilson score interval of `k` successes in `n` trials.
pub fn wilson(k: u64, n: u64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (n, p, z) = (n as f64, k as f64 / n as f64, 1.959964);
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// The fields of a stored run summary the report reads.
struct Run<'a> {
    r: &'a RunRecord,
    collided: bool,
    impact_speed: Option<f64>,
    min_clearance: f64,
    stopping: Option<f64>,
    ttc: Option<f64>,
    nuisance: bool,
    segmenter: String,
    mask: PrecisionRecall,
    objects: ObjectRecall,
    detector_s: f64,
    baseline: Option<serde_json::Value>,
}

/// A stored `PrecisionRecall`.
fn pr(v: &serde_json::Value) -> PrecisionRecall {
    PrecisionRecall {
        tp: v["tp"].as_u64().unwrap_or(0),
        fp: v["fp"].as_u64().unwrap_or(0),
        fn_: v["fn_"].as_u64().unwrap_or(0),
    }
}

/// A stored `ObjectRecall`.
fn or(v: &serde_json::Value) -> ObjectRecall {
    ObjectRecall { found: v["found"].as_u64().unwrap_or(0), total: v["total"].as_u64().unwrap_or(0) }
}

fn parse(r: &RunRecord) -> Run<'_> {
    let s = &r.summary;
    let f = |v: &serde_json::Value| v.as_f64();
    let collided = s["outcome"]["kind"] == "collided";
    Run {
        r,
        collided,
        impact_speed: if collided { f(&s["outcome"]["impact_speed"]) } else { None },
        min_clearance: f(&s["min_clearance_m"]).unwrap_or(0.0),
        stopping: f(&s["stopping_distance_m"]),
        ttc: f(&s["ttc_at_brake_s"]),
        nuisance: s["nuisance_brake"].as_bool().unwrap_or(false),
        segmenter: s["segmenter"].as_str().unwrap_or("?").to_owned(),
        mask: pr(&s["mask"]),
        objects: or(&s["objects"]),
        detector_s: f(&s["median"]["detector_s"]).unwrap_or(0.0),
        baseline: s.get("baseline").filter(|b| !b.is_null()).cloned(),
    }
}

/// Aggregates of one sweep cell (family × parameters, over seeds).
#[derive(Debug, Clone, Default)]
pub struct CellStats {
    pub family: String,
    pub speed: f64,
    pub policy: String,
    pub threshold_m: f64,
    pub segmenter: String,
    pub runs: u64,
    pub collisions: u64,
    pub interval: (f64, f64),
    pub mean_impact_speed: Option<f64>,
    pub min_clearance: f64,
    pub mean_stopping: Option<f64>,
    pub mean_ttc: Option<f64>,
    pub nuisance: u64,
    pub mask: PrecisionRecall,
    pub objects: ObjectRecall,
    pub detector_ms: Vec<f64>,
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// One row per sweep cell, in plan order.
pub fn cells(records: &[RunRecord]) -> Vec<CellStats> {
    let mut groups: BTreeMap<String, Vec<Run>> = BTreeMap::new();
    let mut order = vec![];
    for r in records {
        let key = r.id.rsplit_once("/seed=").map_or(r.id.clone(), |(k, _)| k.to_owned());
        if !groups.contains_key(&key) {
            order.push(key.clone());
        }
        groups.entry(key).or_default().push(parse(r));
    }
    order
        .iter()
        .map(|k| {
            let runs = &groups[k];
            let first = runs[0].r;
            let collisions = runs.iter().filter(|r| r.collided).count() as u64;
            let mut c = CellStats {
                family: first.family.clone(),
                speed: first.speed,
                policy: policy_name(first.policy).to_owned(),
                threshold_m: first.threshold_m,
                segmenter: runs[0].segmenter.clone(),
                runs: runs.len() as u64,
                collisions,
                interval: wilson(collisions, runs.len() as u64),
                mean_impact_speed: mean(&runs.iter().filter_map(|r| r.impact_speed).collect::<Vec<_>>()),
                min_clearance: runs.iter().map(|r| r.min_clearance).fold(f64::INFINITY, f64::min),
                mean_stopping: mean(
                    &runs.iter().filter(|r| !r.collided).filter_map(|r| r.stopping).collect::<Vec<_>>(),
                ),
                mean_ttc: mean(&runs.iter().filter_map(|r| r.ttc).collect::<Vec<_>>()),
                nuisance: runs.iter().filter(|r| r.nuisance).count() as u64,
                detector_ms: runs.iter().map(|r| r.detector_s * 1e3).collect(),
                ..Default::default()
            };
            for r in runs {
                c.mask.merge(&r.mask);
                c.objects.merge(&r.objects);
            }
            c
        })
        .collect()
}

/// The paper's Table 1 per segmenter: object-level (this detector) vs pixel-level baseline,
/// on the same frames (those the baseline ran on).
#[derive(Debug, Clone, Default)]
pub struct Table1Row {
    pub segmenter: String,
    pub frames: u64,
    pub object: (PrecisionRecall, ObjectRecall, Vec<f64>),
    pub pixel: (PrecisionRecall, ObjectRecall, Vec<f64>),
}

pub fn table1(records: &[RunRecord]) -> Vec<Table1Row> {
    let mut rows: BTreeMap<String, Table1Row> = BTreeMap::new();
    for r in records.iter().map(parse) {
        let Some(b) = &r.baseline else { continue };
        let row = rows
            .entry(r.segmenter.clone())
            .or_insert_with(|| Table1Row { segmenter: r.segmenter.clone(), ..Default::default() });
        let frames = b["frames"].as_u64().unwrap_or(0);
        if frames == 0 {
            continue;
        }
        row.frames += frames;
        row.object.0.merge(&pr(&b["detector_mask"]));
        row.object.1.merge(&or(&b["detector_objects"]));
        row.object.2.push(b["detector_time_s"].as_f64().unwrap_or(0.0) * 1e3);
        row.pixel.0.merge(&pr(&b["mask"]));
        row.pixel.1.merge(&or(&b["objects"]));
        row.pixel.2.push(b["time_s"].as_f64().unwrap_or(0.0) * 1e3);
    }
    rows.into_values().collect()
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// The safety verdict per family and speed: for each policy (and threshold), the collision
/// rate with its interval and whether it is zero; the distance the physics needs; the
/// smallest swept threshold that avoided collisions.
pub fn verdict(records: &[RunRecord]) -> String {
    let cs = cells(records);
    let mut out = String::new();
    let mut families: Vec<&str> = cs.iter().map(|c| c.family.as_str()).collect();
    families.dedup();
    for fam in families {
        let _ = writeln!(
            out,
            "### Family `{fam}`
"
        );
        let mine: Vec<&CellStats> = cs.iter().filter(|c| c.family == fam).collect();
        let mut speeds: Vec<f64> = mine.iter().map(|c| c.speed).collect();
        speeds.sort_by(f64::total_cmp);
        speeds.dedup();
        for v in speeds {
            let here: Vec<&&CellStats> = mine.iter().filter(|c| c.speed == v).collect();
            let r = records.iter().find(|r| r.family == fam && r.speed == v).expect("a run at this speed");
            let need = v * (r.latency_s + r.frame_period_s) + v * v / (2.0 * r.brake_friction * 9.81);
            let _ = writeln!(
                out,
                "- **{v} m/s** — stopping needs {need:.2} m (v·(latency {:.2} s + frame {:.2} s) + v²/2μg at μ = {}):",
                r.latency_s, r.frame_period_s, r.brake_friction
            );
            let mut by_policy: BTreeMap<(String, String), (u64, u64, u64)> = BTreeMap::new();
            for c in &here {
                let label =
                    if c.policy == "threshold" { format!("threshold {} m", c.threshold_m) } else { c.policy.clone() };
                let e = by_policy.entry((label, c.segmenter.clone())).or_default();
                e.0 += c.collisions;
                e.1 += c.runs;
                e.2 += c.nuisance;
            }
            for ((policy, seg), (k, n, nuisance)) in by_policy {
                let (lo, hi) = wilson(k, n);
                let verdict = if k == 0 { "**keeps the collision rate at 0**" } else { "collides" };
                let _ = writeln!(
                    out,
                    "  - {policy} ({seg}): {k}/{n} collided ({:.0} %, 95 % CI {:.0}–{:.0} %), {nuisance} nuisance stops — {verdict}",
                    100.0 * k as f64 / n as f64,
                    100.0 * lo,
                    100.0 * hi
                );
            }
            let swept: Vec<&&&CellStats> = here.iter().filter(|c| c.policy == "threshold").collect();
            if !swept.is_empty() {
                let mut thresholds: Vec<f64> = swept.iter().map(|c| c.threshold_m).collect();
                thresholds.sort_by(f64::total_cmp);
                thresholds.dedup();
                let safe = thresholds
                    .iter()
                    .find(|t| swept.iter().filter(|c| c.threshold_m == **t).all(|c| c.collisions == 0));
                let _ = writeln!(
                    out,
                    "  - threshold policy: {} (analytic need ≥ {need:.2} m)",
                    match safe {
                        Some(t) => format!("{t} m is the smallest swept threshold without collisions"),
                        None => "no swept threshold avoided collisions".into(),
                    }
                );
            }
        }
        out.push('\n');
    }
    out
}

/// The Markdown summary.
pub fn markdown(name: &str, records: &[RunRecord], notes: &str) -> String {
    let mut md = format!(
        "# Evaluation `{name}`: {} runs\n\n{notes}\n\n## Safety verdict\n\n{}\n",
        records.len(),
        verdict(records)
    );
    md += "## Table 1: object-level (the paper's method) vs pixel-level baseline, same frames\n\n";
    md += "| segmenter | method | frames | pixel recall | pixel precision | object recall | time per frame (median) |\n| --- | --- | --- | --- | --- | --- | --- |\n";
    for t in table1(records) {
        for (name, (m, o, times)) in [("object-level", &t.object), ("pixel-level (dense BM)", &t.pixel)] {
            let _ = writeln!(
                md,
                "| {} | {name} | {} | {:.1} % | {:.1} % | {:.1} % | {:.2} ms |",
                t.segmenter,
                t.frames,
                100.0 * m.recall(),
                100.0 * m.precision(),
                100.0 * o.recall(),
                median(times)
            );
        }
    }
    md += "\nPaper's Table 1 (Middlebury): object-level 91 % recall, 85 % precision, 180 ms; pixel-level 81 %, 56 %, 300 ms. Here the object-level time is segmentation + stereo on this machine; the pixel-level mask thresholds depth on every pixel, ground included — the baseline as the paper describes it.\n\n";
    md += "## Sweep cells\n\n| family | speed | policy | threshold | segmenter | runs | collisions | rate (95 % CI) | impact speed | min clearance | stopping distance | TTC at brake | nuisance stops | pixel P / R | object recall |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
    let opt = |v: Option<f64>, unit: &str| v.map_or("–".into(), |v| format!("{v:.2} {unit}"));
    for c in cells(records) {
        let _ = writeln!(
            md,
            "| {} | {} m/s | {} | {} m | {} | {} | {} | {:.0} % ({:.0}–{:.0} %) | {} | {:.2} m | {} | {} | {} | {:.1} / {:.1} % | {:.1} % |",
            c.family,
            c.speed,
            c.policy,
            c.threshold_m,
            c.segmenter,
            c.runs,
            c.collisions,
            100.0 * c.collisions as f64 / c.runs as f64,
            100.0 * c.interval.0,
            100.0 * c.interval.1,
            opt(c.mean_impact_speed, "m/s"),
            c.min_clearance,
            opt(c.mean_stopping, "m"),
            opt(c.mean_ttc, "s"),
            c.nuisance,
            100.0 * c.mask.precision(),
            100.0 * c.mask.recall(),
            100.0 * c.objects.recall()
        );
    }
    md
}

/// SVG: collision rate vs speed, one series per policy (and threshold), 95 % Wilson bars.
fn plot_collisions(records: &[RunRecord]) -> String {
    use plotters::prelude::*;
    let cs = cells(records);
    let mut series: BTreeMap<String, BTreeMap<u64, (u64, u64)>> = BTreeMap::new();
    for c in &cs {
        let policy = if c.policy == "threshold" { format!("threshold {} m", c.threshold_m) } else { c.policy.clone() };
        let label = format!("{}: {policy}", c.family);
        let e = series.entry(label).or_default().entry((c.speed * 1000.0) as u64).or_default();
        e.0 += c.collisions;
        e.1 += c.runs;
    }
    let vmax = cs.iter().map(|c| c.speed).fold(1.0, f64::max) * 1.1;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 400)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let mut chart = ChartBuilder::on(&root)
            .caption("Collision rate vs speed (95 % Wilson interval)", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..vmax, 0.0..1.05)
            .expect("chart");
        let _ = chart.configure_mesh().x_desc("speed (m/s)").y_desc("collision rate").draw();
        for (i, (label, pts)) in series.iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            let data: Vec<(f64, f64, f64, f64)> = pts
                .iter()
                .map(|(v, (k, n))| {
                    let (lo, hi) = wilson(*k, *n);
                    (*v as f64 / 1000.0, *k as f64 / *n as f64, lo, hi)
                })
                .collect();
            let _ = chart
                .draw_series(LineSeries::new(data.iter().map(|d| (d.0, d.1)), colour.stroke_width(2)))
                .map(|s| s.label(label.clone()).legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour)));
            let _ =
                chart.draw_series(data.iter().map(|d| ErrorBar::new_vertical(d.0, d.2, d.1, d.3, colour.filled(), 6)));
        }
        let _ = chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw();
        let _ = root.present();
    }
    svg
}

/// SVG: recall and precision per segmenter, object-level vs pixel-level.
fn plot_table1(records: &[RunRecord]) -> String {
    use plotters::prelude::*;
    let rows = table1(records);
    let mut bars = vec![];
    for t in &rows {
        for (m, (pr, _, _)) in [("object", &t.object), ("pixel", &t.pixel)] {
            bars.push((format!("{} {m} recall", t.segmenter), pr.recall()));
            bars.push((format!("{} {m} precision", t.segmenter), pr.precision()));
        }
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 60 + 28 * bars.len().max(1) as u32)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let mut chart = ChartBuilder::on(&root)
            .caption("Obstacle-mask recall and precision (pixels)", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(30)
            .y_label_area_size(220)
            .build_cartesian_2d(0.0..1.0, (0..bars.len().max(1)).into_segmented())
            .expect("chart");
        let names: Vec<String> = bars.iter().map(|b| b.0.clone()).collect();
        let _ = chart
            .configure_mesh()
            .y_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => names.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .draw();
        let _ = chart.draw_series(bars.iter().enumerate().map(|(i, (_, v))| {
            let colour = if i % 4 < 2 { BLUE.mix(0.7) } else { RED.mix(0.6) };
            Rectangle::new([(0.0, SegmentValue::Exact(i)), (*v, SegmentValue::Exact(i + 1))], colour.filled())
        }));
        let _ = root.present();
    }
    svg
}

/// SVG: histogram of the per-run median detector time.
fn plot_latency(records: &[RunRecord]) -> String {
    use plotters::prelude::*;
    let times: Vec<f64> = cells(records).iter().flat_map(|c| c.detector_ms.clone()).collect();
    let max = times.iter().copied().fold(1.0, f64::max) * 1.1;
    let bins = 30usize;
    let mut counts = vec![0u32; bins];
    for t in &times {
        counts[((t / max) * bins as f64).min(bins as f64 - 1.0) as usize] += 1;
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 320)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let mut chart = ChartBuilder::on(&root)
            .caption("Detector time per frame (median of each run)", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..max, 0u32..counts.iter().copied().max().unwrap_or(1) + 1)
            .expect("chart");
        let _ = chart.configure_mesh().x_desc("ms").y_desc("runs").draw();
        let w = max / bins as f64;
        let _ = chart.draw_series(
            counts
                .iter()
                .enumerate()
                .map(|(i, &c)| Rectangle::new([(i as f64 * w, 0), ((i + 1) as f64 * w, c)], GREEN.mix(0.6).filled())),
        );
        let _ = root.present();
    }
    svg
}

/// The HTML report: the Markdown's content as tables plus the plots and sample frames
/// (`samples`: caption and PNG bytes), all inline — no network needed to view it.
pub fn html(name: &str, records: &[RunRecord], notes: &str, samples: &[(String, Vec<u8>)]) -> String {
    use base64::Engine;
    let md = markdown(name, records, notes);
    let mut body = String::new();
    let mut in_table = false;
    for line in md.lines() {
        let esc = line.replace('&', "&amp;").replace('<', "&lt;");
        if let Some(h) = esc.strip_prefix("## ") {
            body += &format!("<h2>{h}</h2>\n");
        } else if let Some(h) = esc.strip_prefix("# ") {
            body += &format!("<h1>{h}</h1>\n");
        } else if esc.starts_with('|') {
            if esc.contains("| --- |") {
                continue;
            }
            let tag = if in_table { "td" } else { "th" };
            if !in_table {
                body += "<table>\n";
                in_table = true;
            }
            let cells: Vec<&str> = esc.trim_matches('|').split('|').map(str::trim).collect();
            body += &format!("<tr>{}</tr>\n", cells.iter().map(|c| format!("<{tag}>{c}</{tag}>")).collect::<String>());
            continue;
        } else if !esc.trim().is_empty() {
            body += &format!("<p>{}</p>\n", esc.trim_start_matches("- "));
        }
        if in_table && !esc.starts_with('|') {
            body += "</table>\n";
            in_table = false;
        }
    }
    if in_table {
        body += "</table>\n";
    }
    let bold = |s: String| {
        let mut out = String::new();
        for (i, part) in s.split("**").enumerate() {
            out += part;
            if i % 2 == 0 && s.split("**").count() > i + 1 {
                out += "<b>";
            } else if i % 2 == 1 {
                out += "</b>";
            }
        }
        out
    };
    let body = bold(body);
    let mut figures =
        format!("<h2>Plots</h2>\n{}\n{}\n{}\n", plot_collisions(records), plot_table1(records), plot_latency(records));
    if !samples.is_empty() {
        figures += "<h2>Sample frames (left image, obstacle mask in red)</h2>\n";
        for (caption, png) in samples {
            let b64 = base64::engine::general_purpose::STANDARD.encode(png);
            figures += &format!(
                "<figure><img src=\"data:image/png;base64,{b64}\"><figcaption>{caption}</figcaption></figure>\n"
            );
        }
    }
    format!(
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>Parallax evaluation {name}</title>\n<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse;font-size:13px}}td,th{{border:1px solid #ccc;padding:3px 6px}}figure{{display:inline-block;margin:6px}}img{{width:320px}}</style></head>\n<body>\n{body}\n{figures}\n</body></html>\n"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_the_formula() {
        let (lo, hi) = wilson(0, 10);
        assert!(lo == 0.0 && (hi - 0.2775).abs() < 1e-3, "{hi}");
        let (lo, hi) = wilson(5, 10);
        assert!((lo - 0.2366).abs() < 1e-3 && (hi - 0.7634).abs() < 1e-3, "{lo} {hi}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
    }
}
