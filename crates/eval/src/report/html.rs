//! The report as one self-contained HTML page (`report.html`: tables, SVG plots, the kept
//! pictures inline — no network needed to view it), drawn from the [`Report`] model.

use super::{Block, Figure, Finding, GALLERY, Report, Span, SpeedVerdict, Table, Text, first_seen, plots};
use std::fmt::Write as _;

/// `report.html`.
pub fn html(report: &Report) -> String {
    let mut body = format!("<h1>{}</h1>\n<p>{}</p>\n", text(&report.title()), esc(&report.header.notes));
    for s in report.sections() {
        // The verdict's section is its matrix, which carries its own heading and legend.
        if !s.blocks.contains(&Block::Verdict) {
            let _ = writeln!(body, "<h2>{}</h2>", text(&s.title));
        }
        for b in &s.blocks {
            body += &block(b, report);
        }
    }
    body += &plots::all(report);
    body += &figures("Sample frames (left image, obstacle mask in red)", &report.samples);
    body += &figures(
        &format!(
            "Failure gallery: the decisive frame of failed runs, kept by the run (every cause once before any twice, at most {GALLERY}; mask red, keypoints green with a depth, yellow without)"
        ),
        &report.gallery,
    );
    let name = esc(&report.header.plan);
    format!(
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>Parallax evaluation {name}</title>\n<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse;font-size:13px}}td,th{{border:1px solid #ccc;padding:3px 6px}}.safe{{background:#c8e6c9}}.few{{background:#fff3c4}}.nuisance{{background:#ffe0b2}}.collides{{background:#ffcdd2}}.inconclusive{{background:#e0e0e0}}.legend span{{padding:2px 6px;margin-right:4px}}figure{{display:inline-block;margin:6px}}img{{width:320px}}</style></head>\n<body>\n{body}\n</body></html>\n"
    )
}

fn block(b: &Block, report: &Report) -> String {
    match b {
        Block::Paragraph(t) => format!("<p>{}</p>\n", text(t)),
        Block::Subheading(t) => format!("<h3>{}</h3>\n", text(t)),
        Block::List(items) => list(items),
        Block::Table(t) => table(t),
        Block::Verdict => verdict(&report.verdicts, report.header.target_rate),
    }
}

/// Nested `<ul>`s from items with their depth.
fn list(items: &[(usize, Text)]) -> String {
    let mut out = String::new();
    let mut open = 0;
    for (depth, t) in items {
        let depth = depth + 1;
        while open < depth {
            out += "<ul>";
            open += 1;
        }
        while open > depth {
            out += "</ul>";
            open -= 1;
        }
        let _ = writeln!(out, "<li>{}</li>", text(t));
    }
    out += &"</ul>".repeat(open);
    out + "\n"
}

fn table(t: &Table) -> String {
    let row = |tag: &str, cells: &mut dyn Iterator<Item = &str>| {
        format!("<tr>{}</tr>\n", cells.map(|c| format!("<{tag}>{}</{tag}>", esc(c))).collect::<String>())
    };
    let mut out = String::from("<table>\n");
    out += &row("th", &mut t.head.iter().copied());
    for r in &t.rows {
        out += &row("td", &mut r.iter().map(String::as_str));
    }
    out + "</table>\n"
}

/// The verdict: per family a matrix of policy stacks (rows) × speeds (columns), each cell
/// coloured by its finding, with collisions over conclusive runs, the 95 % interval and
/// nuisance stops.
fn verdict(all: &[SpeedVerdict], target: f64) -> String {
    let mut out = format!(
        "<h2>Safety verdict</h2>\n<p class=\"legend\"><span class=\"safe\">safe: 95 % upper bound below {:.0} %</span> <span class=\"few\">no collision, too few runs</span> <span class=\"nuisance\">nuisance stops</span> <span class=\"collides\">collides</span> <span class=\"inconclusive\">inconclusive</span></p>\n",
        100.0 * target
    );
    for fam in first_seen(all.iter().map(|v| v.family.as_str())) {
        let here: Vec<&SpeedVerdict> = all.iter().filter(|v| v.family == fam).collect();
        let mut rows: Vec<(String, String)> = vec![];
        for v in &here {
            for p in &v.policies {
                let key = (p.policy.clone(), p.segmenter.clone());
                if !rows.contains(&key) {
                    rows.push(key);
                }
            }
        }
        let _ = write!(
            out,
            "<h3>Family <code>{}</code></h3>\n<table class=\"verdict\">\n<tr><th>policy</th><th>segmenter</th>",
            esc(fam)
        );
        for v in &here {
            let _ = write!(out, "<th>{} m/s<br><small>stopping needs {:.2} m</small></th>", v.speed, v.need.total());
        }
        out += "</tr>\n";
        for (policy, seg) in rows {
            let _ = write!(out, "<tr><td>{}</td><td>{}</td>", esc(&policy), esc(&seg));
            for v in &here {
                match v.policies.iter().find(|p| p.policy == policy && p.segmenter == seg) {
                    None => out += "<td>–</td>",
                    Some(p) => {
                        let class = match p.finding {
                            Finding::Safe => "safe",
                            Finding::TooFewRuns { .. } => "few",
                            Finding::NuisanceStops => "nuisance",
                            Finding::Collides => "collides",
                            Finding::Inconclusive => "inconclusive",
                        };
                        let _ = write!(
                            out,
                            "<td class=\"{class}\"><b>{}/{}</b> collided ({:.0}–{:.0} %)<br>{} nuisance{}<br><small>{}</small></td>",
                            p.collisions,
                            p.conclusive(),
                            100.0 * p.interval.0,
                            100.0 * p.interval.1,
                            p.nuisance,
                            if p.inconclusive > 0 {
                                format!(", {} inconclusive", p.inconclusive)
                            } else {
                                String::new()
                            },
                            esc(&p.finding.words(target))
                        );
                    }
                }
            }
            out += "</tr>\n";
        }
        out += "</table>\n";
    }
    for v in all {
        if let Some(t) = v.threshold_line() {
            let _ = writeln!(out, "<p>{} at {} m/s: {}</p>", esc(&v.family), v.speed, text(&t));
        }
    }
    out
}

/// The pictures under a heading (nothing without any).
fn figures(title: &str, shots: &[Figure]) -> String {
    use base64::Engine;
    if shots.is_empty() {
        return String::new();
    }
    let mut out = format!("<h2>{}</h2>\n", esc(title));
    for f in shots {
        let b64 = base64::engine::general_purpose::STANDARD.encode(&f.png);
        let _ = writeln!(
            out,
            "<figure><img src=\"data:image/png;base64,{b64}\"><figcaption>{}</figcaption></figure>",
            esc(&f.caption)
        );
    }
    out
}

fn text(t: &Text) -> String {
    t.0.iter()
        .map(|s| match s {
            Span::Plain(s) => esc(s),
            Span::Strong(s) => format!("<b>{}</b>", esc(s)),
            Span::Em(s) => format!("<i>{}</i>", esc(s)),
            Span::Code(s) => format!("<code>{}</code>", esc(s)),
        })
        .collect()
}

/// `s` as HTML text (or an attribute's value): the one escape of the HTML pages (the report,
/// falsify's).
pub(crate) fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}
