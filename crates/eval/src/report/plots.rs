//! The report's plots as inline SVG (plotters), drawn from the [`Report`] model.

use super::{CameraDepth, CellStats, DepthBin, Report, Table1Row, resolution, wilson};
use std::collections::BTreeMap;

/// Every plot, under one heading.
pub(super) fn all(r: &Report) -> String {
    format!(
        "<h2>Plots</h2>\n{}\n{}\n{}\n{}{}\n",
        collisions(&r.cells),
        table1(&r.table1),
        depth(&r.depth, r.fb),
        if r.cameras.is_empty() { String::new() } else { depth_by_camera(&r.cameras) + "\n" },
        latency(&r.cells)
    )
}

/// SVG: collision rate vs speed, one series per policy (and threshold), 95 % Wilson bars.
pub(super) fn collisions(cs: &[CellStats]) -> String {
    use plotters::prelude::*;
    let mut series: BTreeMap<String, BTreeMap<u64, (u64, u64)>> = BTreeMap::new();
    for c in cs {
        let label = format!("{}: {}", c.family, c.policy);
        let e = series.entry(label).or_default().entry((c.speed * 1000.0) as u64).or_default();
        e.0 += c.collisions;
        e.1 += c.runs - c.inconclusive;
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
fn table1(rows: &[Table1Row]) -> String {
    use plotters::prelude::*;
    let mut bars = vec![];
    for t in rows {
        for (m, pr) in [("object", &t.object.mask), ("pixel", &t.pixel.mask)] {
            // A rate that is not applicable draws no bar.
            bars.push((format!("{} {m} recall", t.segmenter), pr.recall().unwrap_or(0.0)));
            bars.push((format!("{} {m} precision", t.segmenter), pr.precision().unwrap_or(0.0)));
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

/// SVG: depth error against range (median and 90th percentile per bin) beside the
/// theoretical resolution.
fn depth(bins: &[DepthBin], fb: Option<f64>) -> String {
    use plotters::prelude::*;
    let bins: Vec<&DepthBin> = bins.iter().filter(|b| b.p50.is_some()).collect();
    let centre = |b: &&DepthBin| if b.hi.is_finite() { (b.lo + b.hi) / 2.0 } else { b.lo * 1.125 };
    let x_max = bins.iter().map(&centre).fold(20.0, f64::max) * 1.05;
    let y_max = bins.iter().filter_map(|b| b.p90).fold(0.5, f64::max) * 1.1;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 360)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let mut chart = ChartBuilder::on(&root)
            .caption("Object depth error vs true range", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x_max, 0.0..y_max)
            .expect("chart");
        let _ = chart.configure_mesh().x_desc("true range (m)").y_desc("|error| (m)").draw();
        for (q, colour, label) in [(0, BLUE, "median"), (1, RED, "90th percentile")] {
            let pts: Vec<(f64, f64)> = bins.iter().filter_map(|b| [b.p50, b.p90][q].map(|v| (centre(b), v))).collect();
            if let Ok(s) = chart.draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2))) {
                s.label(label).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour));
            }
            let _ = chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 3, colour.filled())));
        }
        if let Some(fb) = fb {
            let curve: Vec<(f64, f64)> =
                (0..=100).map(|i| x_max * i as f64 / 100.0).map(|z| (z, resolution(z, fb))).collect();
            if let Ok(s) = chart.draw_series(LineSeries::new(curve, BLACK.mix(0.5))) {
                s.label("theory, 0.25 px").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.mix(0.5)));
            }
        }
        let _ = chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw();
        let _ = root.present();
    }
    svg
}

/// SVG: the 90th-percentile depth error against range, one series per camera model.
fn depth_by_camera(cameras: &[CameraDepth]) -> String {
    use plotters::prelude::*;
    let centre = |b: &DepthBin| if b.hi.is_finite() { (b.lo + b.hi) / 2.0 } else { b.lo * 1.125 };
    let bins = || cameras.iter().flat_map(|c| &c.depth).filter(|b| b.p90.is_some());
    let x_max = bins().map(centre).fold(20.0, f64::max) * 1.05;
    let y_max = bins().filter_map(|b| b.p90).fold(0.5, f64::max) * 1.1;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 400)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let mut chart = ChartBuilder::on(&root)
            .caption("90th-percentile depth error vs true range, by camera", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x_max, 0.0..y_max)
            .expect("chart");
        let _ = chart.configure_mesh().x_desc("true range (m)").y_desc("|error|, 90th percentile (m)").draw();
        for (k, c) in cameras.iter().enumerate() {
            let colour = Palette99::pick(k).to_rgba();
            let pts: Vec<(f64, f64)> = c.depth.iter().filter_map(|b| b.p90.map(|v| (centre(b), v))).collect();
            if let Ok(s) = chart.draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2))) {
                s.label(c.camera.clone()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour));
            }
            let _ = chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 3, colour.filled())));
        }
        let _ = chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperMiddle)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .label_font(("sans-serif", 11))
            .draw();
        let _ = root.present();
    }
    svg
}

/// SVG: histogram of the per-run median detector time.
fn latency(cs: &[CellStats]) -> String {
    use plotters::prelude::*;
    let times: Vec<f64> = cs.iter().flat_map(|c| c.detector_ms.clone()).collect();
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
