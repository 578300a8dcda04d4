//! ARCHITECTURE.md's dependency table against the crates' `Cargo.toml`s: the map is true.

use std::collections::{BTreeMap, BTreeSet};

/// `parallax-*` names in the `[dependencies]` table of a `Cargo.toml`.
fn declared(toml_text: &str) -> BTreeSet<String> {
    let mut deps = BTreeSet::new();
    let mut inside = false;
    for line in toml_text.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            inside = line == "[dependencies]";
        } else if inside && let Some(rest) = line.strip_prefix("parallax-") {
            deps.insert(rest.split(['.', ' ', '=']).next().unwrap().to_owned());
        }
    }
    deps
}

#[test]
fn the_dependency_table_is_what_the_cargo_files_declare() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let arch = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    let table = arch.split("## Dependency edges").nth(1).expect("the table").split("\n## ").next().unwrap();
    let mut documented = BTreeMap::new();
    for row in table.lines().filter(|l| l.starts_with("| `parallax")) {
        let cells: Vec<&str> = row.trim_matches('|').split('|').map(str::trim).collect();
        let name = cells[0].split('`').nth(1).unwrap().to_owned();
        let uses: BTreeSet<String> =
            cells[1].split(',').map(str::trim).filter(|u| *u != "—").map(str::to_owned).collect();
        documented.insert(name, uses);
    }
    let mut actual = BTreeMap::new();
    actual.insert("parallax".to_owned(), declared(&std::fs::read_to_string(root.join("Cargo.toml")).unwrap()));
    for entry in std::fs::read_dir(root.join("crates")).unwrap().flatten() {
        let toml = entry.path().join("Cargo.toml");
        let text = std::fs::read_to_string(&toml).unwrap();
        let name = text.lines().find_map(|l| l.strip_prefix("name = ")).unwrap().trim_matches('"').to_owned();
        actual.insert(name, declared(&text));
    }
    assert_eq!(documented, actual, "ARCHITECTURE.md's dependency table against the Cargo.toml files");
}
