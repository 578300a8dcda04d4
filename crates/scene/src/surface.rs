//! # The surfaces obstacles are made of
//!
//! One tessellation for the pictures and the physics: the renderer draws exactly these
//! facets, and the world builds each obstacle's collider from the same vertices (a cuboid for
//! boxes and walls, these facets for cylinders, spheres and capsules, the scene's own
//! triangles for a mesh, standing or moving), so a ray through any pixel meets the same
//! surface in the image as in the physics (pinned, shape by shape, by
//! `crates/sim/tests/physics_and_pixels.rs`). A round shape is its inscribed polyhedron: its
//! vertices lie on the true surface and its facets inside it by at most [`max_sag`] (≈ 1 %
//! of the radius).
//!
//! Unit meshes are centred on the origin, Z up: the ground's square of side 1 at z = 0, the
//! cube and cylinder of side / height 1, the sphere of diameter 1, and the capsule of
//! diameter 1 whose caps are centred at z = ±0.5 ([`Unit::place`] stretches its band).

use crate::{Obstacle, Shape, TriMesh};
use std::sync::Arc;

/// Facets around a cylinder, sphere or capsule.
pub const SEGMENTS: u32 = 32;
/// Rings of facets from pole to pole of a sphere (a capsule's two caps together).
pub const RINGS: u32 = 16;

/// How far inside the true round shape of `radius` (m) its drawn facets may lie (m): a
/// cylinder's facet by `r·(1 − cos(π/SEGMENTS))` at its middle, a sphere's (a ring and a
/// segment wide) by up to about twice that.
pub fn max_sag(radius: f64) -> f64 {
    2.0 * radius * (1.0 - (std::f64::consts::PI / SEGMENTS as f64).cos())
}

/// A mesh vertex: position and (unit-mesh) normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vertex {
    pub position: [f32; 3],
    pub normal: [f32; 3],
}

/// Vertices and triangles (counter-clockwise seen from outside).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeshData {
    pub vertices: Vec<Vertex>,
    pub indices: Vec<u32>,
}

impl MeshData {
    fn quad(&mut self, corners: [[f32; 3]; 4], normal: [f32; 3]) {
        let base = self.vertices.len() as u32;
        self.vertices.extend(corners.iter().map(|&position| Vertex { position, normal }));
        self.indices.extend([base, base + 1, base + 2, base, base + 2, base + 3]);
    }

    /// A scene mesh with one normal per triangle (each triangle gets its own three vertices).
    pub fn flat_shaded(t: &TriMesh) -> MeshData {
        let mut m = MeshData { vertices: Vec::with_capacity(t.triangles.len() * 3), indices: vec![] };
        for tri in &t.triangles {
            let [a, b, c] = tri.map(|k| t.vertices[k as usize]);
            let normal = normalized(cross(sub(b, a), sub(c, a)));
            let base = m.vertices.len() as u32;
            m.vertices.extend([a, b, c].map(|position| Vertex { position, normal }));
            m.indices.extend([base, base + 1, base + 2]);
        }
        m
    }
}

/// The unit meshes objects are drawn with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    Plane,
    Cube,
    Cylinder,
    Sphere,
    Capsule,
}

/// How an obstacle's surface is made: a unit mesh stretched to a size, or its own triangles.
#[derive(Debug, Clone, PartialEq)]
pub enum Form {
    /// `size`: the object's extent (m) along its own axes; for a capsule `size.z` is the total
    /// height and `size.x` the diameter.
    Unit { unit: Unit, size: [f64; 3] },
    /// A mesh obstacle's triangles, already in metres in its own frame.
    Triangles(Arc<TriMesh>),
}

impl Unit {
    pub const ALL: [Unit; 5] = [Unit::Plane, Unit::Cube, Unit::Cylinder, Unit::Sphere, Unit::Capsule];

    /// Whether the mesh encloses a solid (everything but the ground's square).
    pub fn closed(self) -> bool {
        self != Unit::Plane
    }

    /// The unit mesh.
    pub fn mesh(self) -> MeshData {
        match self {
            Unit::Plane => plane(),
            Unit::Cube => cube(),
            Unit::Cylinder => cylinder(),
            Unit::Sphere => sphere(),
            Unit::Capsule => capsule(),
        }
    }

    /// Vertex `v` of this unit mesh on an object of `size` (m): its position in the object's
    /// frame and its (unnormalised) normal. A capsule's caps scale uniformly by the diameter
    /// and its band takes up the rest of the height; everything else scales per axis.
    pub fn place(self, size: [f32; 3], v: &Vertex) -> ([f32; 3], [f32; 3]) {
        let (p, n) = (v.position, v.normal);
        match self {
            Unit::Capsule => {
                let d = size[0];
                let half_band = (size[2] - d).max(0.0) / 2.0;
                let side = p[2].signum();
                ([p[0] * d, p[1] * d, side * half_band + (p[2] - side * 0.5) * d], n)
            }
            _ => ([p[0] * size[0], p[1] * size[1], p[2] * size[2]], [n[0] / size[0], n[1] / size[1], n[2] / size[2]]),
        }
    }

    /// This unit mesh on an object of `size`: its vertices in the object's frame (m) and its
    /// triangles.
    pub fn triangles(self, size: [f32; 3]) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let m = self.mesh();
        let points = m.vertices.iter().map(|v| self.place(size, v).0).collect();
        (points, m.indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect())
    }
}

impl Obstacle {
    /// How this obstacle's surface is made (a mesh obstacle whose file gave no triangles is
    /// its bounding box).
    pub fn form(&self) -> Form {
        let geom = self.geometry();
        let (unit, size) = match geom {
            Shape::Box { size } | Shape::Wall { size } => (Unit::Cube, size),
            Shape::Cylinder { radius, height } => (Unit::Cylinder, [2.0 * radius, 2.0 * radius, height]),
            Shape::Sphere { radius } => (Unit::Sphere, [2.0 * radius; 3]),
            Shape::Capsule { radius, height } => (Unit::Capsule, [2.0 * radius, 2.0 * radius, height]),
            Shape::Mesh { .. } => match &self.trimesh {
                Some(m) => return Form::Triangles(m.clone()),
                None => (Unit::Cube, geom.half_extents().map(|h| 2.0 * h)),
            },
        };
        Form::Unit { unit, size }
    }
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn normalized(a: [f32; 3]) -> [f32; 3] {
    let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    if l > 0.0 { a.map(|c| c / l) } else { [0.0; 3] }
}

/// Square of side 1 in the plane z = 0, facing up.
fn plane() -> MeshData {
    let mut m = MeshData::default();
    m.quad([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.5, 0.5, 0.0], [-0.5, 0.5, 0.0]], [0.0, 0.0, 1.0]);
    m
}

/// Cube of side 1 (24 vertices, flat normals).
fn cube() -> MeshData {
    let mut m = MeshData::default();
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let mut n = [0.0; 3];
            n[axis] = sign;
            let corner = |a: f32, b: f32| {
                let mut p = [0.0; 3];
                p[axis] = 0.5 * sign;
                p[u] = a * 0.5;
                p[v] = b * 0.5;
                p
            };
            // Counter-clockwise seen from outside.
            let c = [corner(-1.0, -1.0), corner(1.0, -1.0), corner(1.0, 1.0), corner(-1.0, 1.0)];
            let c = if sign > 0.0 { c } else { [c[0], c[3], c[2], c[1]] };
            m.quad(c, n);
        }
    }
    m
}

/// Upright cylinder of diameter 1 and height 1, [`SEGMENTS`] facets around.
fn cylinder() -> MeshData {
    let mut m = MeshData::default();
    let at = |i: u32| {
        let a = i as f32 / SEGMENTS as f32 * std::f32::consts::TAU;
        (a.cos() * 0.5, a.sin() * 0.5, a)
    };
    for i in 0..SEGMENTS {
        let (x0, y0, a0) = at(i);
        let (x1, y1, a1) = at(i + 1);
        let base = m.vertices.len() as u32;
        for (x, y, a) in [(x0, y0, a0), (x1, y1, a1)] {
            let normal = [a.cos(), a.sin(), 0.0];
            m.vertices.push(Vertex { position: [x, y, -0.5], normal });
            m.vertices.push(Vertex { position: [x, y, 0.5], normal });
        }
        m.indices.extend([base, base + 2, base + 3, base, base + 3, base + 1]);
        for z in [-0.5f32, 0.5] {
            let normal = [0.0, 0.0, 2.0 * z];
            let b = m.vertices.len() as u32;
            m.vertices.push(Vertex { position: [0.0, 0.0, z], normal });
            m.vertices.push(Vertex { position: [x0, y0, z], normal });
            m.vertices.push(Vertex { position: [x1, y1, z], normal });
            if z > 0.0 {
                m.indices.extend([b, b + 1, b + 2]);
            } else {
                m.indices.extend([b, b + 2, b + 1]);
            }
        }
    }
    m
}

/// Unit direction of ring `r` (0 at the north pole), segment `s`.
fn sphere_direction(r: u32, s: u32) -> [f32; 3] {
    let theta = r as f32 / RINGS as f32 * std::f32::consts::PI;
    let phi = s as f32 / SEGMENTS as f32 * std::f32::consts::TAU;
    [theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()]
}

/// Triangles joining consecutive rows of `SEGMENTS + 1` vertices each.
fn join_rows(m: &mut MeshData, rows: u32) {
    let row = SEGMENTS + 1;
    for r in 0..rows - 1 {
        for s in 0..SEGMENTS {
            let a = r * row + s;
            let b = a + row;
            m.indices.extend([a, b, a + 1, a + 1, b, b + 1]);
        }
    }
}

/// UV sphere of diameter 1.
fn sphere() -> MeshData {
    let mut m = MeshData::default();
    for r in 0..=RINGS {
        for s in 0..=SEGMENTS {
            let n = sphere_direction(r, s);
            m.vertices.push(Vertex { position: n.map(|c| c * 0.5), normal: n });
        }
    }
    join_rows(&mut m, RINGS + 1);
    m
}

/// Capsule of diameter 1: two hemispheres centred at z = ±0.5 joined by a straight band.
/// Every vertex has |z| ≥ 0.5, so [`Unit::place`] can stretch the band to any length while
/// the caps keep their shape.
fn capsule() -> MeshData {
    const { assert!(RINGS.is_multiple_of(2), "the equator must be a ring") };
    let mut m = MeshData::default();
    // Rings 0..=RINGS/2 are the top cap, then the same equator again and the bottom cap.
    let rows: Vec<(u32, f32)> =
        (0..=RINGS / 2).map(|r| (r, 0.5)).chain((RINGS / 2..=RINGS).map(|r| (r, -0.5))).collect();
    for &(r, lift) in &rows {
        for s in 0..=SEGMENTS {
            let n = sphere_direction(r, s);
            m.vertices.push(Vertex { position: [n[0] * 0.5, n[1] * 0.5, n[2] * 0.5 + lift], normal: n });
        }
    }
    join_rows(&mut m, rows.len() as u32);
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every vertex of a round unit mesh lies on the true surface; facets lie inside it by
    /// no more than the documented sag.
    #[test]
    fn round_meshes_are_inscribed_within_the_documented_sag() {
        for unit in [Unit::Cylinder, Unit::Sphere, Unit::Capsule] {
            let m = unit.mesh();
            for v in &m.vertices {
                let [x, y, z] = v.position;
                let r = match unit {
                    // A cap's centre.
                    Unit::Cylinder if x == 0.0 && y == 0.0 => continue,
                    Unit::Cylinder => (x * x + y * y).sqrt(),
                    Unit::Sphere => (x * x + y * y + z * z).sqrt(),
                    _ => (x * x + y * y + (z.abs() - 0.5).powi(2)).sqrt(),
                };
                assert!((r - 0.5).abs() < 1e-6, "{unit:?}: vertex {:?} off the surface", v.position);
            }
            // The centre of each triangle lies inside by no more than the documented sag.
            let sag = max_sag(0.5) as f32;
            for t in m.indices.chunks_exact(3) {
                let c = t.iter().fold([0.0f32; 3], |a, &i| {
                    let p = m.vertices[i as usize].position;
                    [a[0] + p[0] / 3.0, a[1] + p[1] / 3.0, a[2] + p[2] / 3.0]
                });
                let r = match unit {
                    Unit::Cylinder if c[2].abs() > 0.49 => continue, // a cap
                    Unit::Cylinder => (c[0] * c[0] + c[1] * c[1]).sqrt(),
                    Unit::Sphere => (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt(),
                    _ => (c[0] * c[0] + c[1] * c[1] + (c[2].abs() - 0.5).max(0.0).powi(2)).sqrt(),
                };
                assert!(r <= 0.5 + 1e-6 && 0.5 - r <= sag, "{unit:?}: facet centre {c:?} at r = {r}");
            }
        }
    }

    #[test]
    fn a_capsule_keeps_its_caps_round_and_its_height() {
        let (pts, _) = Unit::Capsule.triangles([0.6, 0.6, 1.8]);
        let top = pts.iter().map(|p| p[2]).fold(f32::MIN, f32::max);
        let bottom = pts.iter().map(|p| p[2]).fold(f32::MAX, f32::min);
        assert!((top - 0.9).abs() < 1e-6 && (bottom + 0.9).abs() < 1e-6, "{bottom}..{top}");
        let widest = pts.iter().map(|p| (p[0] * p[0] + p[1] * p[1]).sqrt()).fold(0.0, f32::max);
        assert!((widest - 0.3).abs() < 1e-6, "radius {widest}");
    }
}
