//! The shipped asset library (`assets/*.glb`, made by `tools/make_assets.py`), built into the
//! binary so that what needs it — the dataset's richer world — works from any directory.

use crate::{ObstacleClass, TriMesh};
use std::sync::{Arc, OnceLock};

/// One asset: its file's name (without `.glb`), the class it is meant as, and its bytes.
pub struct Asset {
    pub name: &'static str,
    pub class: ObstacleClass,
    bytes: &'static [u8],
}

macro_rules! asset {
    ($name:literal, $class:ident) => {
        Asset {
            name: $name,
            class: ObstacleClass::$class,
            bytes: include_bytes!(concat!("../../../assets/", $name, ".glb")),
        }
    };
}

/// Every asset of `assets/`, in `assets/README.md`'s order.
pub const LIBRARY: [Asset; 9] = [
    asset!("person", Person),
    asset!("car", Car),
    asset!("bicycle", Bicycle),
    asset!("traffic_cone", TrafficCone),
    asset!("pallet", Pallet),
    asset!("kerb", Kerb),
    asset!("bollard", Bollard),
    asset!("fence", Fence),
    asset!("step", Step),
];

impl Asset {
    /// Its triangles, centred on their bounding box (parsed once).
    pub fn mesh(&self) -> Arc<TriMesh> {
        static MESHES: OnceLock<Vec<Arc<TriMesh>>> = OnceLock::new();
        let meshes = MESHES.get_or_init(|| {
            LIBRARY
                .iter()
                .map(|a| Arc::new(crate::load::asset_mesh(a.name, a.bytes).expect("the shipped assets load")))
                .collect()
        });
        meshes[LIBRARY.iter().position(|a| a.name == self.name).expect("an asset of the library")].clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every shipped asset loads, and stands as tall as assets/README.md says.
    #[test]
    fn the_library_loads_at_its_documented_sizes() {
        let heights = [1.74, 1.41, 1.01, 0.70, 0.14, 0.12, 0.90, 1.10, 0.10];
        for (a, h) in LIBRARY.iter().zip(heights) {
            let m = a.mesh();
            assert!(!m.triangles.is_empty() && m.colors.len() == m.triangles.len(), "{}", a.name);
            assert!((2.0 * m.half_extents[2] - h).abs() < 0.006, "{}: {:?}", a.name, m.half_extents);
        }
    }
}
