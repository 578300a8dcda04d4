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
            assert_eq!(m.animation.is_some(), a.name == "person", "{}: only the person walks", a.name);
        }
    }

    /// The person's walk (tools/make_assets.py): a cycle a second over 1.4 m; a quarter in,
    /// one leg is forward and the other back by the swing the generator writes (24° about
    /// the hip, 0.95 m up), the body has dropped so the lower foot is still on the ground, and
    /// the arms swing against the legs; at the cycle's end it is back at rest.
    #[test]
    fn the_person_walks_a_stride_a_cycle_with_its_feet_on_the_ground() {
        let m = LIBRARY.iter().find(|a| a.name == "person").unwrap().mesh();
        let a = m.animation.as_ref().unwrap();
        assert_eq!((a.duration_s, a.stride_m), (1.0, Some(1.4)));
        assert_eq!(a.cycle_time(2.1, 9.0), 0.5, "half a cycle past the first: 1.5 strides");
        let bottom = |v: &[[f32; 3]]| v.iter().map(|p| p[2]).fold(f32::MAX, f32::min);
        let rest = &m.vertices;
        let quarter = m.posed(0.25).vertices;
        // How far the vertices that are a foot at rest (the lowest 10 cm, +y left) moved along x.
        let z0 = bottom(rest);
        let feet = |left: bool| {
            let moved: Vec<f32> = (0..rest.len())
                .filter(|&i| rest[i][2] < z0 + 0.1 && (rest[i][1] > 0.0) == left)
                .map(|i| quarter[i][0] - rest[i][0])
                .collect();
            moved.iter().sum::<f32>() / moved.len() as f32
        };
        // The shoes' centre is 0.91 m below the hips.
        let reach = 0.91 * 24f32.to_radians().sin();
        let (left, right) = (feet(true), feet(false));
        assert!(
            (left - reach).abs() < 0.02 && (right + reach).abs() < 0.02,
            "feet {left:.3} and {right:.3} m, swing {reach:.3}"
        );
        assert!(
            (bottom(&quarter) - bottom(rest)).abs() < 0.01,
            "a foot stays on the ground: {} against {}",
            bottom(&quarter),
            bottom(rest)
        );
        // Hands (the lowest points above the hips, beside the body) swing the other way.
        let hand = |v: &[[f32; 3]], left: bool| {
            let hs: Vec<&[f32; 3]> =
                v.iter().filter(|p| (p[1] > 0.2) == left && p[1].abs() > 0.2 && p[2] < 0.0).collect();
            hs.iter().map(|p| p[0]).sum::<f32>() / hs.len() as f32
        };
        assert!(hand(&quarter, true) < hand(rest, true) - 0.1, "the left arm swings back as the left leg goes forward");
        let end = m.posed(1.0).vertices;
        assert!(end.iter().zip(rest).all(|(p, q)| (0..3).all(|k| (p[k] - q[k]).abs() < 1e-5)), "back at rest");
    }
}
