//! The paper's "existing method", the pixel-level baseline: dense SAD block matching over the
//! whole frame → disparity per pixel → depth → threshold → obstacle mask.
//!
//! The matcher is the classic fast one (as in OpenCV's `StereoBM`): the absolute-difference
//! images of all disparities are box-filtered with running sums (vertical sums updated row by
//! row, a sliding horizontal sum), so the cost of a window is O(1) per pixel and disparity.
//! Bands of rows run in parallel (rayon). Validity tests as in the sparse matcher: window
//! inside the image, texture, uniqueness (against costs more than 1 px away), out of range;
//! the disparity is refined to sub-pixel by a parabola through the three costs around the
//! best. The leftmost `max_disparity + window/2` columns get no disparity (their search range
//! leaves the right image).

use crate::stereo::Grey;
use rayon::prelude::*;

/// Parameters of the dense matcher.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DenseConfig {
    /// Window side (odd).
    pub window: usize,
    /// Disparities searched: `0..max_disparity`.
    pub max_disparity: usize,
    /// Accept iff best cost ≤ `uniqueness` × best cost more than 1 px away.
    pub uniqueness: f32,
    /// Minimum standard deviation of the left window's grey levels.
    pub min_texture: f32,
}

impl Default for DenseConfig {
    /// The benchmark setting: 15 × 15 windows, 64 disparities.
    fn default() -> Self {
        DenseConfig { window: 15, max_disparity: 64, uniqueness: 0.9, min_texture: 2.0 }
    }
}

/// Disparity per pixel of the left image (pixels, sub-pixel); `NaN` where no valid match.
pub fn disparity_map(left: Grey, right: Grey, cfg: &DenseConfig) -> Vec<f32> {
    assert_eq!((left.width, left.height), (right.width, right.height), "stereo pair sizes differ");
    let (w, h) = (left.width, left.height);
    let mut out = vec![f32::NAN; w * h];
    let r = cfg.window / 2;
    if w < cfg.window || h < cfg.window || cfg.max_disparity < 2 || cfg.window > 257 {
        return out;
    }
    let threads = rayon::current_num_threads().max(1);
    let rows_per_band = h.div_ceil(threads * 2).max(1);
    out.par_chunks_mut(rows_per_band * w).enumerate().for_each(|(band, chunk)| {
        let y0 = band * rows_per_band;
        let rows = chunk.len() / w;
        match_band(left, right, cfg, y0, rows, r, chunk);
    });
    out
}

/// Dense matching of rows `y0..y0 + rows` into `out` (those rows), in StereoBM's layout:
/// every per-pixel quantity is a vector over the disparities (`[x][d]`, d contiguous), so
/// the vertical window sums, the sliding horizontal sum and the best-cost search all run
/// on whole vectors of disparities. Only pixels whose whole search range lies in the image
/// (`x ≥ max_disparity − 1 + window/2`) are matched, as StereoBM does.
fn match_band(left: Grey, right: Grey, cfg: &DenseConfig, y0: usize, rows: usize, r: usize, out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU was just found to support AVX2.
        return unsafe { match_band_avx2(left, right, cfg, y0, rows, r, out) };
    }
    match_band_any(left, right, cfg, y0, rows, r, out)
}

/// [`match_band_any`] compiled for AVX2 (twice the vector width of the x86_64 baseline).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn match_band_avx2(left: Grey, right: Grey, cfg: &DenseConfig, y0: usize, rows: usize, r: usize, out: &mut [f32]) {
    match_band_any(left, right, cfg, y0, rows, r, out)
}

#[inline(always)]
fn match_band_any(left: Grey, right: Grey, cfg: &DenseConfig, y0: usize, rows: usize, r: usize, out: &mut [f32]) {
    let (w, h, nd) = (left.width, left.height, cfg.max_disparity);
    let x_first = r + nd - 1;
    if x_first + r >= w {
        return;
    }
    // Column sums of |L(x) − R(x − d)| over the window's rows; 16 bits suffice (≤ 257 × 255).
    let mut col = vec![0u16; w * nd];
    let mut reversed = vec![0u8; w];
    let texture = Texture::new(left, r);
    let mut update = |col: &mut [u16], y: usize, add: bool| {
        update_columns(col, &left.data[y * w..(y + 1) * w], &right.data[y * w..(y + 1) * w], &mut reversed, nd, add)
    };
    for y in y0.saturating_sub(r)..(y0 + r).min(h) {
        update(&mut col, y, true);
    }
    let mut sum = vec![0u16; nd];
    for y in y0..y0 + rows {
        if y + r < h {
            update(&mut col, y + r, true);
        }
        if y >= r && y + r < h {
            let row = &mut out[(y - y0) * w..(y - y0 + 1) * w];
            // Window sum at the first matched pixel, then slide right one column at a time.
            sum.fill(0);
            for x in x_first - r..=x_first + r {
                for (s, &c) in sum.iter_mut().zip(&col[x * nd..(x + 1) * nd]) {
                    *s = s.wrapping_add(c);
                }
            }
            for x in x_first..w - r {
                if x > x_first {
                    let (add, sub) = (&col[(x + r) * nd..(x + r + 1) * nd], &col[(x - r - 1) * nd..(x - r) * nd]);
                    for ((s, &a), &b) in sum.iter_mut().zip(add).zip(sub) {
                        *s = s.wrapping_add(a).wrapping_sub(b);
                    }
                }
                if texture.sd(x, y) < cfg.min_texture {
                    continue;
                }
                row[x] = pick(&sum, cfg.uniqueness);
            }
        }
        if y >= r {
            update(&mut col, y - r, false);
        }
    }
}

/// Adds (or removes) one image row to the column sums: `col[x][d] ± |L(x) − R(x − d)|`.
#[inline(always)]
fn update_columns(col: &mut [u16], l: &[u8], right: &[u8], reversed: &mut [u8], nd: usize, add: bool) {
    let w = l.len();
    // R(x − d) for d = 0, 1, … is reversed(w − 1 − x + d): contiguous in d.
    for (dst, &v) in reversed.iter_mut().zip(right.iter().rev()) {
        *dst = v;
    }
    for x in nd - 1..w {
        let c = &mut col[x * nd..(x + 1) * nd];
        let rr = &reversed[w - 1 - x..w - 1 - x + nd];
        if add {
            for (c, &b) in c.iter_mut().zip(rr) {
                *c = c.wrapping_add(l[x].abs_diff(b) as u16);
            }
        } else {
            for (c, &b) in c.iter_mut().zip(rr) {
                *c = c.wrapping_sub(l[x].abs_diff(b) as u16);
            }
        }
    }
}

/// The sub-pixel disparity from one pixel's costs over all disparities, or NaN if the best
/// is at the range's ends (infinity, or nearer than the range covers) or ambiguous.
#[inline(always)]
fn pick(cost: &[u16], uniqueness: f32) -> f32 {
    let nd = cost.len();
    let best = *cost.iter().min().expect("nd >= 2");
    let bd = cost.iter().position(|&c| c == best).expect("the minimum is there");
    if bd == 0 || bd + 1 >= nd {
        return f32::NAN;
    }
    // Two plain slice minima (a chained iterator would not vectorise).
    let lo = cost[..bd - 1].iter().copied().min().unwrap_or(u16::MAX);
    let hi = cost[(bd + 2).min(nd)..].iter().copied().min().unwrap_or(u16::MAX);
    let rival = lo.min(hi);
    if best as f32 > uniqueness * rival as f32 {
        return f32::NAN;
    }
    let (a, b, e) = (cost[bd - 1] as f32, best as f32, cost[bd + 1] as f32);
    let denom = a - 2.0 * b + e;
    bd as f32 + if denom > 0.0 { 0.5 * (a - e) / denom } else { 0.0 }
}

/// Standard deviation of every window of the left image, from integral images of v and v².
struct Texture {
    sum: Vec<u64>,
    sq: Vec<u64>,
    stride: usize,
    r: usize,
}

impl Texture {
    fn new(img: Grey, r: usize) -> Texture {
        let (w, h, stride) = (img.width, img.height, img.width + 1);
        let (mut sum, mut sq) = (vec![0u64; stride * (h + 1)], vec![0u64; stride * (h + 1)]);
        for y in 0..h {
            let (mut rs, mut rq) = (0u64, 0u64);
            for x in 0..w {
                let v = img.data[y * w + x] as u64;
                rs += v;
                rq += v * v;
                sum[(y + 1) * stride + x + 1] = sum[y * stride + x + 1] + rs;
                sq[(y + 1) * stride + x + 1] = sq[y * stride + x + 1] + rq;
            }
        }
        Texture { sum, sq, stride, r }
    }

    fn sd(&self, x: usize, y: usize) -> f32 {
        let (r, s) = (self.r, self.stride);
        let (x0, y0, x1, y1) = (x - r, y - r, x + r + 1, y + r + 1);
        let area = |t: &[u64]| t[y1 * s + x1] + t[y0 * s + x0] - t[y0 * s + x1] - t[y1 * s + x0];
        let n = ((2 * r + 1) * (2 * r + 1)) as f64;
        let mean = area(&self.sum) as f64 / n;
        ((area(&self.sq) as f64 / n - mean * mean).max(0.0)).sqrt() as f32
    }
}

/// The pixel-level obstacle mask: 255 where the disparity's depth `f·B/(d + doffs)` is
/// within `threshold` (m), 0 elsewhere (including pixels without a valid disparity).
/// `doffs` is the principal points' x-difference (0 for Parallax's rig; Middlebury's `doffs`).
pub fn obstacle_mask(disparity: &[f32], focal_px: f32, baseline: f32, doffs: f32, threshold: f32) -> Vec<u8> {
    // Z ≤ T ⇔ d ≥ f·B/T − doffs, without a division per pixel.
    let d_min = focal_px * baseline / threshold - doffs;
    disparity.iter().map(|&d| if d >= d_min { 255 } else { 0 }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A random texture and the same texture seen `shift` px further right (a fronto-parallel
    /// plane at disparity `shift`): right(x − shift) = left(x) everywhere.
    fn pair(w: usize, h: usize, shift: usize) -> (Vec<u8>, Vec<u8>) {
        let mut state = 12345u32;
        let tex: Vec<u8> = (0..(w + shift) * h)
            .map(|_| {
                state = state.wrapping_mul(1664525).wrapping_add(1013904223);
                (state >> 24) as u8
            })
            .collect();
        let at = |y: usize, x: usize| tex[y * (w + shift) + x];
        let left = (0..w * h).map(|i| at(i / w, i % w)).collect();
        let right = (0..w * h).map(|i| at(i / w, i % w + shift)).collect();
        (left, right)
    }

    #[test]
    fn recovers_a_constant_disparity() {
        let (w, h) = (120, 60);
        let (l, r) = pair(w, h, 9);
        let cfg = DenseConfig { window: 7, max_disparity: 32, ..Default::default() };
        let disp = disparity_map(Grey { data: &l, width: w, height: h }, Grey { data: &r, width: w, height: h }, &cfg);
        let valid: Vec<f32> = disp.iter().copied().filter(|d| !d.is_nan()).collect();
        assert!(valid.len() > (w - 40) * (h - 8) * 9 / 10, "{} valid", valid.len());
        // Sub-pixel refinement of SAD costs wobbles a little on random texture; never by a pixel.
        assert!(valid.iter().all(|d| (d - 9.0).abs() < 0.1), "{:?}", valid.iter().find(|d| (*d - 9.0).abs() >= 0.1));
        let mean_err = valid.iter().map(|d| (d - 9.0).abs()).sum::<f32>() / valid.len() as f32;
        assert!(mean_err < 0.02, "mean error {mean_err}");
        // No valid disparity where the window would leave the image.
        assert!(disp[0].is_nan() && disp[w * h - 1].is_nan());
    }

    #[test]
    fn flat_images_have_no_disparity() {
        let flat = vec![128u8; 64 * 32];
        let g = Grey { data: &flat, width: 64, height: 32 };
        assert!(
            disparity_map(g, g, &DenseConfig { window: 5, max_disparity: 16, ..Default::default() })
                .iter()
                .all(|d| d.is_nan())
        );
    }

    #[test]
    fn mask_thresholds_depth() {
        // f·B = 60 px·m: d = 30 → 2 m (obstacle at 2.5 m), d = 20 → 3 m (not), NaN → not.
        assert_eq!(obstacle_mask(&[30.0, 20.0, f32::NAN], 500.0, 0.12, 0.0, 2.5), [255, 0, 0]);
    }
}
