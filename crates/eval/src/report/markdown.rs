//! The report as Markdown (`report.md`), drawn from the [`Report`] model.

use super::{Block, Report, Span, SpeedVerdict, Table, Text, first_seen};

/// `report.md`: the title, the notes, then every section.
pub fn markdown(report: &Report) -> String {
    let mut md = format!("# {}\n\n{}\n\n", text(&report.title()), report.header.notes);
    for s in report.sections() {
        md += &format!("## {}\n\n", text(&s.title));
        for b in &s.blocks {
            md += &block(b, report);
        }
    }
    md.truncate(md.trim_end().len());
    md + "\n"
}

/// One block and the blank line after it.
fn block(b: &Block, report: &Report) -> String {
    match b {
        Block::Paragraph(t) => format!("{}\n\n", text(t)),
        Block::Subheading(t) => format!("### {}\n\n", text(t)),
        Block::List(items) => {
            let mut out: String =
                items.iter().map(|(depth, t)| format!("{}- {}\n", "  ".repeat(*depth), text(t))).collect();
            out.push('\n');
            out
        }
        Block::Table(t) => table(t) + "\n",
        Block::Verdict => {
            verdict(&report.verdicts, report.header.target_rate).iter().map(|b| block(b, report)).collect()
        }
    }
}

/// The verdict as blocks: per family a heading, then per speed an item with one sub-item per
/// policy (and the threshold sweep's finding).
fn verdict(verdicts: &[SpeedVerdict], target: f64) -> Vec<Block> {
    let mut blocks = vec![];
    for family in first_seen(verdicts.iter().map(|v| v.family.as_str())) {
        blocks.push(Block::Subheading(Text::default().plain("Family ").code(family)));
        let mut items = vec![];
        for v in verdicts.iter().filter(|v| v.family == family) {
            items.push((0, v.heading()));
            items.extend(v.policies.iter().map(|p| (1, p.line(target))));
            items.extend(v.threshold_line().map(|t| (1, t)));
        }
        blocks.push(Block::List(items));
    }
    blocks
}

fn table(t: &Table) -> String {
    let row = |cells: Vec<String>| format!("| {} |\n", cells.join(" | "));
    let mut out = row(t.head.iter().map(|h| h.to_string()).collect());
    out += &row(t.head.iter().map(|_| "---".to_string()).collect());
    for r in &t.rows {
        // A cell's text is data (a detail, a name): its `|` would end the cell.
        out += &row(r.iter().map(|c| c.replace('|', "/")).collect());
    }
    out
}

fn text(t: &Text) -> String {
    t.0.iter()
        .map(|s| match s {
            Span::Plain(s) => s.clone(),
            Span::Strong(s) => format!("**{s}**"),
            Span::Em(s) => format!("*{s}*"),
            Span::Code(s) => format!("`{s}`"),
        })
        .collect()
}
