//! Baked materials: asphalt, grass, gravel and lane markings, computed once (deterministic,
//! tileable) into one texture array with every mip level, sampled with trilinear filtering
//! (and anisotropic on a GPU) so far ground keeps its texture's mean instead of aliasing.
//!
//! Each layer is one tile of `scale` metres ([`parallax_scene::Material::scale`]). The shader
//! projects a face's object-fixed coordinate onto the face's own plane (the axis along which
//! it does not change across the pixel is its normal), so a box's sides are textured too.

use parallax_scene::Texture;

/// Texels along a layer's side.
pub const SIDE: u32 = 256;

/// The baked textures in layer order (the shader's kind is `4 + layer`).
pub const BAKED: [Texture; 4] = [Texture::Asphalt, Texture::Grass, Texture::Gravel, Texture::Lane];

/// The layer of a baked texture, if it is one.
pub fn layer(t: Texture) -> Option<u32> {
    BAKED.iter().position(|&b| b == t).map(|i| i as u32)
}

/// A lattice hash in `[0, 1)`, periodic with `px` × `py` cells (so the tile repeats seamlessly).
fn hash(x: i64, y: i64, (px, py): (i64, i64), seed: u32) -> f32 {
    let (x, y) = (x.rem_euclid(px) as u32, y.rem_euclid(py) as u32);
    let mut h = x.wrapping_mul(73_856_093) ^ y.wrapping_mul(19_349_663) ^ seed.wrapping_mul(83_492_791);
    h = h.wrapping_mul(0x27d4_eb2d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x85eb_ca6b);
    h ^= h >> 13;
    (h & 0xff_ffff) as f32 / 16_777_216.0
}

/// Smooth value noise at `(u, v)` in tile units, `px` cells across the tile and `py` down
/// (unequal: streaks).
fn noise_xy(u: f32, v: f32, px: i64, py: i64, seed: u32) -> f32 {
    let (x, y) = (u * px as f32, v * py as f32);
    let (i, j) = (x.floor() as i64, y.floor() as i64);
    let (fx, fy) = (x - x.floor(), y - y.floor());
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let h = |di, dj| hash(i + di, j + dj, (px, py), seed);
    let a = h(0, 0) + sx * (h(1, 0) - h(0, 0));
    let b = h(0, 1) + sx * (h(1, 1) - h(0, 1));
    a + sy * (b - a)
}

/// [`noise_xy`] with square cells, `period` across the tile.
fn noise(u: f32, v: f32, period: i64, seed: u32) -> f32 {
    noise_xy(u, v, period, period, seed)
}

/// Octaves of [`noise`] from `period` cells up, each twice as fine and `gain` as strong.
fn fbm(u: f32, v: f32, period: i64, octaves: u32, gain: f32, seed: u32) -> f32 {
    let (mut sum, mut weight, mut amp) = (0.0, 0.0, 1.0);
    for o in 0..octaves {
        sum += amp * noise(u, v, period << o, seed.wrapping_add(o * 7919));
        weight += amp;
        amp *= gain;
    }
    sum / weight
}

fn asphalt(u: f32, v: f32) -> [f32; 3] {
    // Fine aggregate over a slowly varying binder, and a few light stones.
    let grain = fbm(u, v, 32, 4, 0.6, 11);
    let patch = noise(u, v, 4, 12);
    let stone = (noise(u, v, 96, 13) - 0.78).max(0.0) * 2.5;
    let g = 0.16 + 0.16 * grain + 0.05 * patch + stone;
    [g, g, g * 1.04]
}

fn grass(u: f32, v: f32) -> [f32; 3] {
    // Blades: noise stretched along one axis, crossed by a second layer along the other.
    let blades = 0.5 * noise_xy(u, v, 32, 128, 21) + 0.5 * noise_xy(u, v, 128, 40, 22);
    let tuft = fbm(u, v, 8, 3, 0.5, 23);
    let dry = (noise(u, v, 6, 24) - 0.6).max(0.0) * 1.5;
    let l = 0.55 + 0.6 * (blades - 0.5) + 0.35 * (tuft - 0.5);
    [(0.16 + 0.25 * dry) * l * 1.6, (0.34 + 0.1 * dry) * l * 1.6, 0.08 * l * 1.6]
}

/// Pebbles: the nearest of jittered points on a periodic 12 × 12 lattice, shaded toward its
/// rim, with dark joints where two cells meet.
fn gravel(u: f32, v: f32) -> [f32; 3] {
    const N: i64 = 12;
    let (x, y) = (u * N as f32, v * N as f32);
    let (i, j) = (x.floor() as i64, y.floor() as i64);
    let (mut d1, mut d2, mut cell) = (f32::MAX, f32::MAX, (0, 0));
    for dj in -1..=1 {
        for di in -1..=1 {
            let (ci, cj) = (i + di, j + dj);
            let px = ci as f32 + 0.15 + 0.7 * hash(ci, cj, (N, N), 31);
            let py = cj as f32 + 0.15 + 0.7 * hash(ci, cj, (N, N), 32);
            let d = ((x - px).powi(2) + (y - py).powi(2)).sqrt();
            if d < d1 {
                (d2, d1, cell) = (d1, d, (ci, cj));
            } else if d < d2 {
                d2 = d;
            }
        }
    }
    let tone = hash(cell.0, cell.1, (N, N), 33);
    let warm = hash(cell.0, cell.1, (N, N), 34);
    let rim = ((d2 - d1) * 4.0).min(1.0);
    let l = (0.3 + 0.4 * tone) * (0.35 + 0.65 * rim) * (0.85 + 0.3 * noise(u, v, 64, 35));
    [l * (1.0 + 0.15 * warm), l, l * (1.0 - 0.15 * warm)]
}

/// Asphalt with a dashed white line along the tile's x: 60 % paint, 40 % gap, 6 % of the
/// tile wide, worn a little.
fn lane(u: f32, v: f32) -> [f32; 3] {
    let base = asphalt(u, v);
    let painted = (u.rem_euclid(1.0) - 0.5).abs() < 0.3 && (v.rem_euclid(1.0) - 0.5).abs() < 0.03;
    if painted && noise(u, v, 64, 41) > 0.18 {
        let w = 0.78 + 0.12 * noise(u, v, 128, 42);
        [w, w, w * 0.97]
    } else {
        base
    }
}

/// Every layer's every mip level, as RGBA8 texels: `levels[layer][mip]`, mip 0 [`SIDE`]²,
/// each next one the 2 × 2 mean of the one before.
pub fn bake() -> Vec<Vec<Vec<[u8; 4]>>> {
    BAKED
        .iter()
        .map(|&t| {
            let f = match t {
                Texture::Asphalt => asphalt,
                Texture::Grass => grass,
                Texture::Gravel => gravel,
                _ => lane,
            };
            let n = SIDE as usize;
            let mut level: Vec<[f32; 3]> =
                (0..n * n).map(|i| f(((i % n) as f32 + 0.5) / n as f32, ((i / n) as f32 + 0.5) / n as f32)).collect();
            let mut side = n;
            let mut mips = vec![];
            loop {
                mips.push(
                    level
                        .iter()
                        .map(|c| c.map(|x| (x.clamp(0.0, 1.0) * 255.0).round() as u8))
                        .map(|[r, g, b]| [r, g, b, 255])
                        .collect(),
                );
                if side == 1 {
                    break mips;
                }
                let half = side / 2;
                level = (0..half * half)
                    .map(|i| {
                        let (x, y) = (2 * (i % half), 2 * (i / half));
                        let at = |dx: usize, dy: usize| level[(y + dy) * side + x + dx];
                        let (a, b, c, d) = (at(0, 0), at(1, 0), at(0, 1), at(1, 1));
                        [0, 1, 2].map(|k| (a[k] + b[k] + c[k] + d[k]) / 4.0)
                    })
                    .collect();
                side = half;
            }
        })
        .collect()
}

/// The baked layers as one texture array with every mip level on `device`, and the sampler
/// that filters them: repeating, trilinear, and `anisotropic` up to 16×.
pub fn upload(device: &wgpu::Device, queue: &wgpu::Queue, anisotropic: bool) -> (wgpu::TextureView, wgpu::Sampler) {
    let layers = bake();
    let mips = layers[0].len() as u32;
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("baked materials"),
        size: wgpu::Extent3d { width: SIDE, height: SIDE, depth_or_array_layers: BAKED.len() as u32 },
        mip_level_count: mips,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba8Unorm,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    for (layer, levels) in layers.iter().enumerate() {
        for (mip, texels) in levels.iter().enumerate() {
            let side = SIDE >> mip;
            queue.write_texture(
                wgpu::TexelCopyTextureInfo {
                    texture: &texture,
                    mip_level: mip as u32,
                    origin: wgpu::Origin3d { x: 0, y: 0, z: layer as u32 },
                    aspect: wgpu::TextureAspect::All,
                },
                bytemuck::cast_slice(texels),
                wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(4 * side), rows_per_image: Some(side) },
                wgpu::Extent3d { width: side, height: side, depth_or_array_layers: 1 },
            );
        }
    }
    let view = texture.create_view(&wgpu::TextureViewDescriptor {
        dimension: Some(wgpu::TextureViewDimension::D2Array),
        ..Default::default()
    });
    let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
        label: Some("baked materials"),
        address_mode_u: wgpu::AddressMode::Repeat,
        address_mode_v: wgpu::AddressMode::Repeat,
        mag_filter: wgpu::FilterMode::Linear,
        min_filter: wgpu::FilterMode::Linear,
        mipmap_filter: wgpu::MipmapFilterMode::Linear,
        anisotropy_clamp: if anisotropic { 16 } else { 1 },
        ..Default::default()
    });
    (view, sampler)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layers_tile_seamlessly_and_mips_keep_the_mean() {
        let layers = bake();
        assert_eq!(layers.len(), 4);
        for (t, mips) in BAKED.iter().zip(&layers) {
            assert_eq!(mips.len(), SIDE.trailing_zeros() as usize + 1);
            let n = SIDE as usize;
            let m = &mips[0];
            // Opposite edges are neighbours: their step is no larger than steps inside.
            let step = |a: [u8; 4], b: [u8; 4]| (0..3).map(|k| (a[k] as i32 - b[k] as i32).abs()).max().unwrap();
            let wrap: f64 = (0..n).map(|y| step(m[y * n], m[y * n + n - 1]) as f64).sum::<f64>() / n as f64;
            let inside: f64 =
                (0..n).map(|y| step(m[y * n + n / 2], m[y * n + n / 2 - 1]) as f64).sum::<f64>() / n as f64;
            assert!(wrap < 2.0 * inside + 4.0, "{t:?}: seam {wrap:.1} against {inside:.1} inside");
            // Texture to match on: no flat layer.
            assert!(inside > 1.0, "{t:?}: {inside}");
            let mean = |m: &[[u8; 4]]| m.iter().map(|c| c[1] as f64).sum::<f64>() / m.len() as f64;
            let (top, last) = (mean(&mips[0]), mean(mips.last().unwrap()));
            assert!((top - last).abs() < 1.0, "{t:?}: mean {top} at mip 0, {last} at the last");
        }
    }
}
