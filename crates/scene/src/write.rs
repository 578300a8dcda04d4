//! Writing a loaded scene back as a file that loads to the same scene: only the keys whose
//! values differ from the defaults (an obstacle's keys against an obstacle of its shape with
//! nothing else set), distributions and includes gone (their values written in), mesh paths
//! absolute (the file may be written anywhere). `parallax falsify` writes its concrete
//! scenes so; `tests` pins the round trip over every scene of the repository.

use crate::{Obstacle, Scene};
use serde::Deserialize;
use std::path::Path;

impl Scene {
    /// Every key of the scene, defaults included, as a TOML table (mesh paths absolute).
    pub fn to_table(&self) -> toml::Table {
        let mut scene = self.clone();
        for o in &mut scene.obstacles {
            if let Some(m) = &o.mesh
                && let Ok(abs) = std::fs::canonicalize(m)
            {
                o.mesh = Some(abs.display().to_string());
            }
        }
        toml::Table::try_from(&scene).expect("a scene is a TOML table")
    }
}

/// The scene file of `full` (a [`Scene::to_table`], maybe edited): its keys that differ from
/// the defaults, in TOML.
pub fn to_toml(full: &toml::Table) -> String {
    static DEFAULTS: std::sync::OnceLock<toml::Table> = std::sync::OnceLock::new();
    let defaults = DEFAULTS.get_or_init(|| {
        Scene::from_str_named("", Path::new("defaults.toml")).expect("the empty scene is valid").to_table()
    });
    let mut out = full.clone();
    prune(&mut out, defaults, &["name", "seed"]);
    if let Some(toml::Value::Array(obstacles)) = out.get_mut("obstacle") {
        for o in obstacles.iter_mut() {
            let toml::Value::Table(o) = o else { continue };
            let mut bare = toml::Table::new();
            for k in ["shape", "at"] {
                bare.extend(o.get(k).map(|v| (k.to_owned(), v.clone())));
            }
            if let Ok(plain) = Obstacle::deserialize(toml::Value::Table(bare)) {
                let plain = toml::Table::try_from(&plain).expect("an obstacle is a TOML table");
                prune(o, &plain, &["shape", "at"]);
            }
        }
    }
    toml::to_string(&out).expect("a TOML table writes")
}

/// Removes from `table` every key (but `keep`) whose value equals `defaults`' (tables key by
/// key; a table left empty goes too).
fn prune(table: &mut toml::Table, defaults: &toml::Table, keep: &[&str]) {
    table.retain(|k, v| {
        if keep.contains(&k) {
            return true;
        }
        match (v, defaults.get(k)) {
            (toml::Value::Table(t), Some(toml::Value::Table(d))) => {
                prune(t, d, &[]);
                !t.is_empty()
            }
            (v, Some(d)) => v != d,
            (_, None) => true,
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn scene_files() -> Vec<PathBuf> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let mut files = vec![];
        for dir in ["scenes", "plans/families", "tests/plans"] {
            for e in std::fs::read_dir(root.join(dir)).unwrap() {
                let p = e.unwrap().path();
                if p.extension().is_some_and(|x| x == "toml") && Scene::from_file(&p).is_ok() {
                    files.push(p);
                }
            }
        }
        files
    }

    #[test]
    fn every_scene_written_back_loads_to_the_same_scene() {
        let files = scene_files();
        assert!(files.len() > 20, "{files:?}");
        let out = std::env::temp_dir().join(format!("parallax-write-{}", std::process::id()));
        for f in files {
            let scene = Scene::from_file(&f).unwrap();
            let text = to_toml(&scene.to_table());
            let again = Scene::from_str_named(&text, &out.join("again.toml"))
                .unwrap_or_else(|e| panic!("{}: {e}\n{text}", f.display()));
            let (mut a, mut b) = (scene.clone(), again.clone());
            for o in a.obstacles.iter_mut().chain(b.obstacles.iter_mut()) {
                o.mesh = o.mesh.as_ref().map(|m| std::fs::canonicalize(m).unwrap().display().to_string());
            }
            assert_eq!(a, b, "{}:\n{text}", f.display());
        }
    }

    #[test]
    fn only_what_differs_from_the_defaults_is_written() {
        let text = "name = \"one\"\n[robot]\nspeed = 4.0\n[[obstacle]]\nshape = \"box\"\nat = [12.0, 0.0]\nsize = [0.5, 0.5, 0.5]\nyaw_deg = 10.0\n";
        let scene = Scene::from_str_named(text, Path::new("one.toml")).unwrap();
        let written: toml::Table = toml::from_str(&to_toml(&scene.to_table())).unwrap();
        let want: toml::Table = toml::from_str(&format!("seed = 0\n{text}")).unwrap();
        assert_eq!(written, want);
    }
}
