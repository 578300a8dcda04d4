//! `.cargo/mutants.toml` excludes some equivalent mutants by their `file:line:col`. When the
//! code around one moves, the exclusion silently points at another line and the sweep reports
//! the equivalent mutant as missed again (this happened to dense.rs and render when lines were
//! added above them). Every such exclusion must still name the operator at its line and
//! column, inside the function it says, and every file in scope must exist.

use std::path::Path;

fn config() -> toml::Table {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(".cargo/mutants.toml")).unwrap();
    toml::from_str(&text).unwrap()
}

/// The regex-escaped operator of an exclusion (`\*`, `\|\|`, `\+`) as it stands in the code.
fn unescape(op: &str) -> String {
    op.replace('\\', "")
}

#[test]
fn line_bound_exclusions_still_point_at_their_operator() {
    let config = config();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut checked = 0;
    for e in config["exclude_re"].as_array().unwrap() {
        let e = e.as_str().unwrap();
        // `crates/x/src/y.rs:LINE:COL: replace OP with … in FUNCTION`, COL maybe `(a|b)`.
        let Some((place, rest)) = e.split_once(": replace ") else { continue };
        let mut parts = place.splitn(3, ':');
        let (Some(file), Some(line), Some(cols)) = (parts.next(), parts.next(), parts.next()) else { continue };
        let Ok(line) = line.parse::<usize>() else { continue };
        let (op, function) = rest.split_once(" with ").map(|(op, w)| (op, w.rsplit(" in ").next().unwrap())).unwrap();
        let op = unescape(op);
        let text = std::fs::read_to_string(root.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        let lines: Vec<&str> = text.lines().collect();
        let code = lines.get(line - 1).unwrap_or_else(|| panic!("`{e}`: {file} has no line {line}"));
        for col in cols.trim_matches(|c| c == '(' || c == ')').split('|') {
            let col: usize = col.parse().unwrap();
            let at: String = code.chars().skip(col - 1).collect();
            assert!(at.starts_with(&op), "`{e}`: {file}:{line}:{col} is `{}`, not `{op}`", code.trim());
        }
        // The nearest `fn` above the line is the function the exclusion names.
        let name = function.rsplit("::").next().unwrap();
        let owner = lines[..line].iter().rev().find_map(|l| {
            let l = l.trim_start();
            let l = l.strip_prefix("pub ").or_else(|| l.strip_prefix("pub(crate) ")).unwrap_or(l);
            l.strip_prefix("fn ").map(|f| f.split(['(', '<']).next().unwrap())
        });
        assert_eq!(owner, Some(name), "`{e}`: line {line} of {file} is not in fn {name}");
        checked += 1;
    }
    assert!(checked >= 15, "only {checked} line-bound exclusions found: has the format changed?");
}

#[test]
fn every_file_in_scope_exists() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for f in config()["examine_globs"].as_array().unwrap() {
        let f = f.as_str().unwrap();
        assert!(root.join(f).is_file(), "{f} is in the mutation scope but does not exist");
    }
}
