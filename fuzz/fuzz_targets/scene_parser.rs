//! Fuzzes the whole scene loader: TOML syntax, includes, distributions, meshes, validation.
//! Any input must give a scene or a one-line `file:line:col`-style error — never a panic.
//!
//!     cargo +nightly fuzz run scene_parser fuzz/corpus -- -max_total_time=300
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    match parallax_scene::Scene::from_str_named(text, Path::new("/nonexistent/fuzz.toml")) {
        Ok(scene) => {
            // A loaded scene is fully usable: every obstacle has a geometry and a position.
            for o in &scene.obstacles {
                let started = parallax_scene::Schedule { started: Some(0.0), ..Default::default() };
                let _ = (o.geometry().half_extents(), o.position_on(started, scene.duration_s));
            }
        }
        Err(e) => {
            let line = e.to_string();
            assert!(!line.contains('\n'), "error is not one line: {line:?}");
            let _ = e.snippet();
        }
    }
});
