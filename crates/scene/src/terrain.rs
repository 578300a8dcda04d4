//! Terrain: ramps and bumps (hills are wide bumps) raised from the flat ground, as one height
//! function sampled on a grid — the grid physics collides with (a rapier `HeightField`) and the
//! renderer draws, triangle for triangle.
//!
//! Every feature is zero outside its own footprint, so the grid only has to cover the
//! features ([`Terrain::grid`]: their bounding rectangle plus one cell) and meets the flat
//! ground `z = 0` exactly at its border; outside it the ground stays the plane. Heights are
//! smooth (C¹: smoothstep and cosine profiles), so a robot drives over them without a kink;
//! between grid points the surface is the grid's triangles, the same for pixels and physics.

use crate::TriMesh;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, OnceLock};

/// `[ground.terrain]`: the ground's relief. Without it the ground is the plane `z = 0`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Terrain {
    /// Grid spacing of the surface (m) [default: 0.25]: physics and pixels see the same grid.
    #[serde(default = "default_cell")]
    pub cell_m: f64,
    /// `[[ground.terrain.ramp]]`: a ramp up, an optional level top, and down again.
    #[serde(default, rename = "ramp", skip_serializing_if = "Vec::is_empty")]
    pub ramps: Vec<Ramp>,
    /// `[[ground.terrain.bump]]`: a round bump (or, with a negative height, a dip); a wide,
    /// low one is a gentle hill.
    #[serde(default, rename = "bump", skip_serializing_if = "Vec::is_empty")]
    pub bumps: Vec<Bump>,
    /// The sampled grid and its triangles (built on first use; not part of the file format).
    #[serde(skip)]
    #[schemars(skip)]
    cache: Cache,
}

fn default_cell() -> f64 {
    0.25
}

/// A ramp: up from `from` to `to` (its foot and its crest; the slope rises along the line
/// between them), level for `top_m` beyond the crest, then down over the same length. Across,
/// it is `width_m` wide at full height and falls to the ground over `edge_m` on either side.
/// Its profile is a smoothstep, so the steepest grade is 1.5 · rise / length, halfway up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Ramp {
    /// The foot of the slope `[x, y]` (m).
    pub from: [f64; 2],
    /// The crest `[x, y]` (m): the slope's length and direction.
    pub to: [f64; 2],
    /// Height of the top above the ground (m).
    pub rise: f64,
    /// Length of the level top beyond the crest (m) [default: 0].
    #[serde(default)]
    pub top_m: f64,
    /// Width at full height (m) [default: 6].
    #[serde(default = "default_width")]
    pub width_m: f64,
    /// How far beside its full width it falls back to the ground (m) [default: 2].
    #[serde(default = "default_edge")]
    pub edge_m: f64,
}

fn default_width() -> f64 {
    6.0
}
fn default_edge() -> f64 {
    2.0
}

/// A round bump: `height` at `at`, falling to the ground at `radius_m` (a raised cosine).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Bump {
    /// Its centre `[x, y]` (m).
    pub at: [f64; 2],
    /// Where it meets the ground (m).
    pub radius_m: f64,
    /// Height at the centre (m); negative for a dip.
    pub height: f64,
}

/// The terrain sampled on a regular grid of whole cells: `heights[k * nx + j]` at
/// `((i0 + j)·cell, (k0 + k)·cell)`. Every grid of one terrain samples the same lattice, so
/// where two grids overlap they have the same triangles. Its border is at height 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    pub i0: i64,
    pub k0: i64,
    pub cell: f64,
    pub nx: usize,
    pub ny: usize,
    pub heights: Vec<f32>,
}

impl Grid {
    /// The lattice's `x` of column `j` (m).
    pub fn x(&self, j: usize) -> f64 {
        (self.i0 + j as i64) as f64 * self.cell
    }

    /// The lattice's `y` of row `k` (m).
    pub fn y(&self, k: usize) -> f64 {
        (self.k0 + k as i64) as f64 * self.cell
    }

    /// The grid point `(j, k)` (m, world frame).
    pub fn point(&self, j: usize, k: usize) -> [f32; 3] {
        [self.x(j) as f32, self.y(k) as f32, self.heights[k * self.nx + j]]
    }

    /// The cell `(j, k)`'s two triangles (counter-clockwise seen from above), as grid point
    /// indices `k * nx + j`: split along the diagonal from its (−x, −y) corner to its (+x, +y)
    /// corner — the split parry's `HeightField` makes once its rows run along −y (`world`).
    pub fn cell_triangles(&self, j: usize, k: usize) -> [[u32; 3]; 2] {
        let at = |j: usize, k: usize| (k * self.nx + j) as u32;
        let (bl, br, tl, tr) = (at(j, k), at(j + 1, k), at(j, k + 1), at(j + 1, k + 1));
        [[bl, br, tr], [bl, tr, tl]]
    }

    /// The surface's height at `(x, y)` (m): the grid's triangles there; 0 outside the grid.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let (u, v) = (x / self.cell - self.i0 as f64, y / self.cell - self.k0 as f64);
        if !(u >= 0.0 && v >= 0.0 && u < (self.nx - 1) as f64 && v < (self.ny - 1) as f64) {
            return 0.0;
        }
        let (j, k) = (u.floor() as usize, v.floor() as usize);
        let (fu, fv) = (u - j as f64, v - k as f64);
        let h = |j: usize, k: usize| self.heights[k * self.nx + j] as f64;
        // Barycentric on the cell's triangle holding the point (split along fu = fv).
        if fu >= fv {
            h(j, k) + fu * (h(j + 1, k) - h(j, k)) + fv * (h(j + 1, k + 1) - h(j + 1, k))
        } else {
            h(j, k) + fv * (h(j, k + 1) - h(j, k)) + fu * (h(j + 1, k + 1) - h(j, k + 1))
        }
    }
}

/// Half the side of the flat ground's square around the origin (m): the plane the renderer
/// draws without terrain, and the terrain's surround with it.
pub const GROUND_HALF_SIZE: f32 = 1000.0;

#[derive(Debug, Clone, Default)]
struct Cache {
    grid: OnceLock<Grid>,
    mesh: OnceLock<Arc<TriMesh>>,
}
/// A cache of what the fields say: it never makes two terrains differ.
impl PartialEq for Cache {
    fn eq(&self, _: &Cache) -> bool {
        true
    }
}

fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

impl Ramp {
    fn length(&self) -> f64 {
        ((self.to[0] - self.from[0]).powi(2) + (self.to[1] - self.from[1]).powi(2)).sqrt()
    }

    /// Unit direction up the slope, and the unit direction to its left.
    fn axes(&self) -> ([f64; 2], [f64; 2]) {
        let l = self.length();
        let u = [(self.to[0] - self.from[0]) / l, (self.to[1] - self.from[1]) / l];
        (u, [-u[1], u[0]])
    }

    fn height(&self, x: f64, y: f64) -> f64 {
        let (u, n) = self.axes();
        let (dx, dy) = (x - self.from[0], y - self.from[1]);
        let (s, t) = (dx * u[0] + dy * u[1], dx * n[0] + dy * n[1]);
        let l = self.length();
        let along = if s <= l { smoothstep(s / l) } else { smoothstep((2.0 * l + self.top_m - s) / l) };
        let beside = (t.abs() - self.width_m / 2.0).max(0.0);
        let across =
            if self.edge_m > 0.0 { smoothstep(1.0 - beside / self.edge_m) } else { (beside == 0.0) as u8 as f64 };
        self.rise * along * across
    }

    /// Corners of the rectangle outside which it is zero.
    fn corners(&self) -> [[f64; 2]; 4] {
        let (u, n) = self.axes();
        let (s1, t1) = (2.0 * self.length() + self.top_m, self.width_m / 2.0 + self.edge_m);
        [(0.0, -t1), (s1, -t1), (s1, t1), (0.0, t1)]
            .map(|(s, t)| [self.from[0] + s * u[0] + t * n[0], self.from[1] + s * u[1] + t * n[1]])
    }
}

impl Bump {
    fn height(&self, x: f64, y: f64) -> f64 {
        let r = ((x - self.at[0]).powi(2) + (y - self.at[1]).powi(2)).sqrt();
        if r >= self.radius_m {
            0.0
        } else {
            self.height * 0.5 * (1.0 + (std::f64::consts::PI * r / self.radius_m).cos())
        }
    }
}

impl Terrain {
    /// A terrain of these features on the default grid (0.25 m).
    pub fn new(ramps: Vec<Ramp>, bumps: Vec<Bump>) -> Terrain {
        Terrain { cell_m: default_cell(), ramps, bumps, cache: Cache::default() }
    }

    /// The height function the grid samples (m): the sum of every feature's.
    pub fn exact_height(&self, x: f64, y: f64) -> f64 {
        self.ramps.iter().map(|r| r.height(x, y)).sum::<f64>() + self.bumps.iter().map(|b| b.height(x, y)).sum::<f64>()
    }

    /// The surface's height at `(x, y)` (m) as physics and pixels have it (the grid's
    /// triangles): where an obstacle stands and the robot drives.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        self.grid().height(x, y)
    }

    /// The features sampled on the grid covering them (their bounding rectangle, snapped to
    /// whole cells, with one cell of flat ground around it). A terrain without features is a
    /// 2 × 2 grid at height 0 at the origin.
    pub fn grid(&self) -> &Grid {
        self.cache.grid.get_or_init(|| {
            let (lo, hi) = self.extent();
            self.sample(lo, hi)
        })
    }

    /// A grid of the same lattice covering [`Terrain::grid`] and the lattice points from `lo`
    /// to `hi` as well (flat ground beyond the features: what a robot may drive over).
    pub fn grid_covering(&self, lo: [i64; 2], hi: [i64; 2]) -> Grid {
        let (a, b) = self.extent();
        self.sample([a[0].min(lo[0]), a[1].min(lo[1])], [b[0].max(hi[0]), b[1].max(hi[1])])
    }

    /// The lattice points `lo..=hi` (whole cells from the origin), sampled.
    fn sample(&self, lo: [i64; 2], hi: [i64; 2]) -> Grid {
        let c = self.cell_m;
        let (nx, ny) = ((hi[0] - lo[0] + 1) as usize, (hi[1] - lo[1] + 1) as usize);
        let mut heights = Vec::with_capacity(nx * ny);
        for k in lo[1]..=hi[1] {
            for i in lo[0]..=hi[0] {
                heights.push(self.exact_height(i as f64 * c, k as f64 * c) as f32);
            }
        }
        Grid { i0: lo[0], k0: lo[1], cell: c, nx, ny, heights }
    }

    /// The first and last lattice points of the grid that covers the features: their
    /// bounding rectangle with one cell of flat ground around it.
    pub fn extent(&self) -> ([i64; 2], [i64; 2]) {
        let corners: Vec<[f64; 2]> = self
            .ramps
            .iter()
            .flat_map(|r| r.corners())
            .chain(self.bumps.iter().flat_map(|b| {
                let r = b.radius_m;
                [[b.at[0] - r, b.at[1] - r], [b.at[0] + r, b.at[1] + r]]
            }))
            .collect();
        let c = self.cell_m;
        let Some(first) = corners.first() else { return ([0, 0], [1, 1]) };
        let (lo, hi) = corners.iter().fold((*first, *first), |(lo, hi), p| {
            ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
        });
        let cell = |v: f64, up: bool| (if up { (v / c).ceil() + 1.0 } else { (v / c).floor() - 1.0 }) as i64;
        ([cell(lo[0], false), cell(lo[1], false)], [cell(hi[0], true), cell(hi[1], true)])
    }

    /// The whole ground as triangles in the world frame (m): the grid, and around it the flat
    /// ground out to ±[`GROUND_HALF_SIZE`] — each side of the grid fanned out to the square's
    /// corners, so every grid border point is a vertex of the surround too (no crack).
    pub fn mesh(&self) -> Arc<TriMesh> {
        self.cache
            .mesh
            .get_or_init(|| {
                let g = self.grid();
                let mut vertices: Vec<[f32; 3]> =
                    (0..g.ny).flat_map(|k| (0..g.nx).map(move |j| (j, k))).map(|(j, k)| g.point(j, k)).collect();
                let mut triangles: Vec<[u32; 3]> = (0..g.ny - 1)
                    .flat_map(|k| (0..g.nx - 1).map(move |j| (j, k)))
                    .flat_map(|(j, k)| g.cell_triangles(j, k))
                    .collect();
                // The grid's border, counter-clockwise from its (−x, −y) corner.
                let at = |j: usize, k: usize| (k * g.nx + j) as u32;
                let sides: [Vec<u32>; 4] = [
                    (0..g.nx).map(|j| at(j, 0)).collect(),
                    (0..g.ny).map(|k| at(g.nx - 1, k)).collect(),
                    (0..g.nx).rev().map(|j| at(j, g.ny - 1)).collect(),
                    (0..g.ny).rev().map(|k| at(0, k)).collect(),
                ];
                let s = GROUND_HALF_SIZE;
                let base = vertices.len() as u32;
                vertices.extend([[-s, -s, 0.0], [s, -s, 0.0], [s, s, 0.0], [-s, s, 0.0]]);
                for (side, points) in sides.iter().enumerate() {
                    // The square's corners behind this side's start and end.
                    let (a, b) = (base + side as u32, base + (side as u32 + 1) % 4);
                    let mid = points.len() / 2;
                    // Seen from above, the surround lies to the right of the border's direction
                    // of travel: (next, this, corner) is counter-clockwise.
                    for w in points[..=mid].windows(2) {
                        triangles.push([w[1], w[0], a]);
                    }
                    triangles.push([points[mid], a, b]);
                    for w in points[mid..].windows(2) {
                        triangles.push([w[1], w[0], b]);
                    }
                }
                let (lo, hi) = g.heights.iter().fold((0.0f32, 0.0f32), |(lo, hi), &h| (lo.min(h), hi.max(h)));
                let half = [s as f64, s as f64, (hi - lo) as f64 / 2.0];
                Arc::new(TriMesh { vertices, triangles, colors: vec![], half_extents: half, animation: None })
            })
            .clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp() -> Terrain {
        Terrain {
            cell_m: 0.25,
            ramps: vec![Ramp { from: [10.0, 0.0], to: [15.0, 0.0], rise: 0.4, top_m: 4.0, width_m: 6.0, edge_m: 2.0 }],
            bumps: vec![Bump { at: [30.0, 3.0], radius_m: 2.0, height: -0.1 }],
            cache: Cache::default(),
        }
    }

    #[test]
    fn features_rise_as_written_and_vanish_outside() {
        let t = ramp();
        assert_eq!(t.exact_height(9.99, 0.0), 0.0);
        assert!((t.exact_height(12.5, 0.0) - 0.2).abs() < 1e-12, "halfway up, half the rise");
        assert!((t.exact_height(17.0, 0.0) - 0.4).abs() < 1e-12, "on top");
        assert!((t.exact_height(17.0, 4.0) - 0.2).abs() < 1e-12, "halfway down its edge");
        assert_eq!(t.exact_height(17.0, 5.0), 0.0);
        assert!((t.exact_height(21.5, 0.0) - 0.2).abs() < 1e-12, "halfway down the far side");
        assert_eq!(t.exact_height(24.0, 0.0), 0.0);
        assert!((t.exact_height(30.0, 3.0) + 0.1).abs() < 1e-12, "a dip");
        // The steepest grade: 1.5 · rise / length, halfway up.
        let grade = (t.exact_height(12.501, 0.0) - t.exact_height(12.499, 0.0)) / 0.002;
        assert!((grade - 1.5 * 0.4 / 5.0).abs() < 1e-6, "{grade}");
    }

    #[test]
    fn the_grid_covers_the_features_and_meets_the_ground_at_its_border() {
        let t = ramp();
        let g = t.grid();
        assert!(g.x(0) < 10.0 && g.x(g.nx - 1) > 32.0);
        assert!(g.y(0) < -5.0 && g.y(g.ny - 1) > 5.0);
        // A larger grid of the same lattice agrees with it point for point.
        let big = t.grid_covering([-100, -100], [200, 100]);
        let (dj, dk) = ((g.i0 - big.i0) as usize, (g.k0 - big.k0) as usize);
        for k in 0..g.ny {
            for j in 0..g.nx {
                assert_eq!(g.point(j, k), big.point(j + dj, k + dk));
            }
        }
        for k in 0..g.ny {
            for j in 0..g.nx {
                if j == 0 || k == 0 || j == g.nx - 1 || k == g.ny - 1 {
                    assert_eq!(g.point(j, k)[2], 0.0);
                }
            }
        }
        // At grid points the surface is the function; between them its triangles.
        assert!((t.height(12.5, 0.0) - 0.2).abs() < 1e-6);
        assert!((t.height(12.6, 0.1) - t.exact_height(12.6, 0.1)).abs() < 2e-3);
        assert_eq!(t.height(-50.0, 0.0), 0.0);
    }

    #[test]
    fn the_mesh_is_the_grid_and_a_crackless_surround_facing_up() {
        let t = ramp();
        let (g, m) = (t.grid(), t.mesh());
        let cells = (g.nx - 1) * (g.ny - 1);
        // The grid's triangles, then per side one fan triangle per border segment plus one.
        let border_segments = 2 * (g.nx - 1) + 2 * (g.ny - 1);
        assert_eq!(m.triangles.len(), 2 * cells + border_segments + 4);
        let mut area = 0.0f64;
        for tri in &m.triangles {
            let [a, b, c] = tri.map(|i| m.vertices[i as usize]);
            let up = (b[0] - a[0]) as f64 * (c[1] - a[1]) as f64 - (b[1] - a[1]) as f64 * (c[0] - a[0]) as f64;
            assert!(up > 0.0, "counter-clockwise from above: {tri:?}");
            area += up / 2.0;
        }
        // Seen from above the triangles tile the whole square exactly once.
        let side = 2.0 * GROUND_HALF_SIZE as f64;
        assert!((area - side * side).abs() < 1.0, "{area}");
    }
}
