//! The scene reference page and the JSON Schema against the Rust types.

use serde_json::Value;
use std::collections::BTreeSet;

/// Every key path of the schema (`robot.speed`, `obstacle.motion.waypoints`); material keys
/// are documented once, as `material.*`.
fn schema_keys(schema: &Value) -> BTreeSet<String> {
    fn resolve<'a>(defs: &'a Value, v: &'a Value) -> Vec<&'a Value> {
        if let Some(r) = v.get("$ref").and_then(Value::as_str) {
            let name = r.rsplit('/').next().unwrap();
            return if name == "Distribution" { vec![] } else { resolve(defs, &defs[name]) };
        }
        let mut out = vec![v];
        for k in ["anyOf", "oneOf", "allOf"] {
            for alt in v.get(k).and_then(Value::as_array).into_iter().flatten() {
                out.extend(resolve(defs, alt));
            }
        }
        if let Some(items) = v.get("items").filter(|i| i.is_object()) {
            out.extend(resolve(defs, items));
        }
        out
    }
    fn walk(defs: &Value, v: &Value, prefix: &str, out: &mut BTreeSet<String>) {
        for node in resolve(defs, v) {
            for (k, p) in node.get("properties").and_then(Value::as_object).into_iter().flatten() {
                let path = format!("{prefix}{k}");
                let key = match path.split_once(".material.") {
                    Some((_, rest)) => format!("material.{rest}"),
                    None => path.clone(),
                };
                out.insert(key);
                walk(defs, p, &format!("{path}."), out);
            }
        }
    }
    let mut out = BTreeSet::new();
    walk(&schema["$defs"], schema, "", &mut out);
    out
}

#[test]
fn committed_schema_is_current() {
    let generated = serde_json::to_string_pretty(&parallax_scene::schema()).unwrap();
    let committed = std::fs::read_to_string("docs/scene.schema.json").unwrap();
    assert_eq!(committed.trim(), generated.trim(), "regenerate: parallax schema > docs/scene.schema.json");
}

#[test]
fn reference_page_documents_exactly_the_schema() {
    let keys = schema_keys(&parallax_scene::schema());
    assert!(keys.contains("sensor.noise_sd") && keys.contains("obstacle.motion.waypoints"), "{keys:?}");
    let page = std::fs::read_to_string("docs/scene-reference.md").unwrap();
    // Keys are the first column of the tables; tables are section headings (## `[robot]`).
    let rows = page.lines().filter_map(|l| l.strip_prefix("| `")).filter_map(|l| l.split('`').next());
    let tables = page.lines().filter_map(|l| l.strip_prefix("## `")).filter_map(|l| l.split('`').next());
    let documented: BTreeSet<String> = rows
        .filter(|k| !k.starts_with('{'))
        .map(str::to_owned)
        .chain(tables.map(|t| t.trim_matches(|c| c == '[' || c == ']').to_owned()))
        .collect();
    let missing: Vec<_> = keys.iter().filter(|k| !documented.contains(*k) && !k.ends_with(".material")).collect();
    assert!(missing.is_empty(), "keys not in docs/scene-reference.md: {missing:?}");
    let unknown: Vec<_> = documented.iter().filter(|k| !keys.contains(*k) && !k.ends_with("material")).collect();
    assert!(unknown.is_empty(), "documented keys the schema does not have: {unknown:?}");
}

/// Every test `docs/rules.md` names exists: `crate::module::name`, `file::name` or
/// `…name` (the module of the name before it), each a `fn name` somewhere in the sources (a
/// `def name` in the Python package's tests).
#[test]
fn every_test_the_rules_name_exists() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let rules = std::fs::read_to_string(root.join("docs/rules.md")).unwrap();
    let mut sources = String::new();
    let mut stack = vec![root.join("crates"), root.join("tests"), root.join("src"), root.join("python/tests")];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap().flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                sources += &std::fs::read_to_string(&path).unwrap();
            } else if path.extension().is_some_and(|e| e == "py") {
                sources += &std::fs::read_to_string(&path).unwrap().replace("def test_", "fn test_");
            }
        }
    }
    let mut named = 0;
    for quoted in rules.split('`').skip(1).step_by(2) {
        let name = quoted.rsplit("::").next().unwrap().trim_start_matches('…');
        // Module paths (`parallax_sim::cause`) are not tests.
        let is_test = (quoted.contains("::") || quoted.starts_with('…')) && !quoted.starts_with("parallax");
        if !is_test || !name.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_') {
            continue;
        }
        // `…walls_…`: an elided family, named in full beside it; `crate::module::test`: the
        // page's own example.
        if name.ends_with('_') || !name.contains('_') {
            continue;
        }
        named += 1;
        assert!(sources.contains(&format!("fn {name}(")), "docs/rules.md names `{quoted}`, and no `fn {name}` exists");
    }
    assert!(named > 80, "only {named} test names found in docs/rules.md");
}

/// docs/classes.md's two tables are the class table and the COCO mapping as the code has
/// them, row for row.
#[test]
fn the_classes_page_is_the_class_table_and_the_coco_mapping() {
    use parallax_scene::class;
    let page = std::fs::read_to_string("docs/classes.md").unwrap();
    let rows: Vec<Vec<String>> = page
        .lines()
        .filter(|l| l.starts_with("| ") && l.as_bytes().get(2).is_some_and(u8::is_ascii_digit))
        .map(|l| l.trim_matches('|').split('|').map(|c| c.trim().trim_matches('`').to_string()).collect())
        .collect();
    let (ours, coco) = rows.split_at(class::COUNT);
    for (id, (row, c)) in ours.iter().zip(&class::TABLE).enumerate() {
        let kind = match (c.drivable, c.thing) {
            (true, _) => "stuff, drivable",
            (false, true) => "thing",
            (false, false) => "stuff",
        };
        assert_eq!(row, &[id.to_string(), c.name.into(), kind.into(), c.coco.unwrap_or("—").into()], "class {id}");
    }
    assert_eq!(coco.len(), class::coco::CATEGORIES.len());
    for (id, (row, (name, thing))) in coco.iter().zip(&class::coco::CATEGORIES).enumerate() {
        let kind = if *thing { "thing" } else { "stuff" };
        let to = class::name(class::coco::to_class(id));
        assert_eq!(row, &[id.to_string(), name.to_string(), kind.into(), to.into()], "COCO {id}");
    }
}
