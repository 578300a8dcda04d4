//! Unit meshes the renderer instances: cube and cylinder of side/height 1 and sphere of
//! diameter 1, all centred on the origin (Z up), a unit ground square at z = 0, and a
//! capsule of diameter 1 whose caps are centred at z = ±0.5 (see [`capsule`]).

use bytemuck::{Pod, Zeroable};

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub struct Vertex {
    pub position: [f32; 3],
    pub normal: [f32; 3],
}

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
}

/// Square of side 1 in the plane z = 0, facing up.
pub fn plane() -> MeshData {
    let mut m = MeshData { vertices: vec![], indices: vec![] };
    m.quad([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.5, 0.5, 0.0], [-0.5, 0.5, 0.0]], [0.0, 0.0, 1.0]);
    m
}

/// Cube of side 1 (24 vertices, flat normals).
pub fn cube() -> MeshData {
    let mut m = MeshData { vertices: vec![], indices: vec![] };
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

/// Upright cylinder of diameter 1 and height 1.
pub fn cylinder(segments: u32) -> MeshData {
    let mut m = MeshData { vertices: vec![], indices: vec![] };
    let at = |i: u32| {
        let a = i as f32 / segments as f32 * std::f32::consts::TAU;
        (a.cos() * 0.5, a.sin() * 0.5, a)
    };
    for i in 0..segments {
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

/// UV sphere of diameter 1.
pub fn sphere(rings: u32, segments: u32) -> MeshData {
    let mut m = MeshData { vertices: vec![], indices: vec![] };
    for r in 0..=rings {
        let theta = r as f32 / rings as f32 * std::f32::consts::PI;
        for s in 0..=segments {
            let phi = s as f32 / segments as f32 * std::f32::consts::TAU;
            let n = [theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()];
            m.vertices.push(Vertex { position: [n[0] * 0.5, n[1] * 0.5, n[2] * 0.5], normal: n });
        }
    }
    let row = segments + 1;
    for r in 0..rings {
        for s in 0..segments {
            let a = r * row + s;
            let b = a + row;
            m.indices.extend([a, b, a + 1, a + 1, b, b + 1]);
        }
    }
    m
}

/// Capsule of diameter 1: two hemispheres centred at z = ±0.5 joined by a straight band.
/// Every vertex has |z| ≥ 0.5, so the renderer can stretch the band to any length while
/// the caps keep their shape.
pub fn capsule(rings: u32, segments: u32) -> MeshData {
    assert!(rings.is_multiple_of(2), "the equator must be a ring");
    let mut m = MeshData { vertices: vec![], indices: vec![] };
    // Rings 0..=rings/2 are the top cap, then the same equator again and the bottom cap.
    let rows: Vec<(u32, f32)> =
        (0..=rings / 2).map(|r| (r, 0.5)).chain((rings / 2..=rings).map(|r| (r, -0.5))).collect();
    for &(r, lift) in &rows {
        let theta = r as f32 / rings as f32 * std::f32::consts::PI;
        for s in 0..=segments {
            let phi = s as f32 / segments as f32 * std::f32::consts::TAU;
            let n = [theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()];
            m.vertices.push(Vertex { position: [n[0] * 0.5, n[1] * 0.5, n[2] * 0.5 + lift], normal: n });
        }
    }
    let row = segments + 1;
    for r in 0..rows.len() as u32 - 1 {
        for s in 0..segments {
            let a = r * row + s;
            let b = a + row;
            m.indices.extend([a, b, a + 1, a + 1, b, b + 1]);
        }
    }
    m
}

/// A scene mesh with one normal per triangle (each triangle gets its own three vertices).
pub fn flat_shaded(t: &parallax_scene::TriMesh) -> MeshData {
    let mut m = MeshData { vertices: Vec::with_capacity(t.triangles.len() * 3), indices: vec![] };
    for tri in &t.triangles {
        let [a, b, c] = tri.map(|k| glam::Vec3::from(t.vertices[k as usize]));
        let normal = (b - a).cross(c - a).normalize_or_zero().to_array();
        let base = m.vertices.len() as u32;
        m.vertices.extend([a, b, c].map(|p| Vertex { position: p.to_array(), normal }));
        m.indices.extend([base, base + 1, base + 2]);
    }
    m
}
