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
//!
//! The per-pixel work runs on vectors of 16 disparities: AVX2 intrinsics where the CPU has
//! them (chosen at run time), plain Rust elsewhere; a test holds the two bit-identical.

use crate::stereo::Grey;
use rayon::prelude::*;

/// Parameters of the dense matcher.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DenseConfig {
    /// Match the images' horizontal Sobel response clipped to ±cap (StereoBM's `XSOBEL`
    /// prefilter, cap 31 there) instead of their grey levels: insensitive to a brightness
    /// offset between the eyes. `None` matches the grey levels.
    pub prefilter_cap: Option<u8>,
    /// Window side (odd, at most [`MAX_WINDOW`]).
    pub window: usize,
    /// Disparities searched: `0..max_disparity`.
    pub max_disparity: usize,
    /// Accept iff best cost ≤ `uniqueness` × best cost more than 1 px away.
    pub uniqueness: f32,
    /// Minimum standard deviation of the left window's grey levels.
    pub min_texture: f32,
}

/// The largest window whose SAD (≤ window² × 255) fits the 16-bit costs, as in StereoBM.
pub const MAX_WINDOW: usize = parallax_scene::MAX_WINDOW as usize;

impl Default for DenseConfig {
    /// The benchmark setting: 15 × 15 windows, 64 disparities.
    fn default() -> Self {
        DenseConfig { prefilter_cap: Some(31), window: 15, max_disparity: 64, uniqueness: 0.9, min_texture: 2.0 }
    }
}

/// Disparity per pixel of the left image (pixels, sub-pixel); `NaN` where no valid match.
///
/// # Panics
/// If the images' sizes differ or the window is even or larger than [`MAX_WINDOW`].
pub fn disparity_map(left: Grey, right: Grey, cfg: &DenseConfig) -> Vec<f32> {
    assert_eq!((left.width, left.height), (right.width, right.height), "stereo pair sizes differ");
    assert!(
        parallax_scene::valid_window(cfg.window as u32),
        "window {}: must be {}",
        cfg.window,
        parallax_scene::window_rule()
    );
    let (w, h) = (left.width, left.height);
    if let Some(cap) = cfg.prefilter_cap {
        let (l, r) = (xsobel(left, cap), xsobel(right, cap));
        let grey = |data| Grey { data, width: w, height: h };
        return disparity_map(grey(&l), grey(&r), &DenseConfig { prefilter_cap: None, ..*cfg });
    }
    let mut out = vec![f32::NAN; w * h];
    let r = cfg.window / 2;
    if w < cfg.window || h < cfg.window || cfg.max_disparity < 2 {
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

/// StereoBM's `XSOBEL` prefilter: the horizontal Sobel response (rows reflected at the top
/// and bottom) clipped to `-cap..=cap` and offset by `cap`, so `cap` means no gradient, as in
/// the first and last columns.
pub fn xsobel<'a>(img: Grey<'a>, cap: u8) -> Vec<u8> {
    let (w, h) = (img.width, img.height);
    let row = |y: usize| &img.data[y * w..(y + 1) * w];
    let mut out = vec![cap; w * h];
    if w < 3 {
        return out;
    }
    let (lo, hi) = (-(cap as i32), cap as i32);
    out.par_chunks_mut(w).enumerate().for_each(|(y, o)| {
        let above = row(if y == 0 { 1.min(h - 1) } else { y - 1 });
        let below = row(if y + 1 == h { h.saturating_sub(2) } else { y + 1 });
        let at = row(y);
        // Written as zipped slices (x − 1 and x + 1 of each row) so that the loop vectorises.
        let ends = |r: &'a [u8]| (&r[..w - 2], &r[2..]);
        let ((a0, a2), (m0, m2), (b0, b2)) = (ends(above), ends(at), ends(below));
        let vals = a0.iter().zip(a2).zip(m0.iter().zip(m2)).zip(b0.iter().zip(b2));
        for (o, ((a, m), b)) in o[1..w - 1].iter_mut().zip(vals) {
            let dx = |(l, r): (&u8, &u8)| *r as i32 - *l as i32;
            *o = ((dx(a) + 2 * dx(m) + dx(b)).clamp(lo, hi) + hi) as u8;
        }
    });
    out
}

/// Disparities are processed in vectors of this many 16-bit lanes (one AVX2 register); the
/// range is padded to a multiple of it and the padding lanes never win.
const LANES: usize = 16;

fn match_band(left: Grey, right: Grey, cfg: &DenseConfig, y0: usize, rows: usize, r: usize, out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU was just found to support AVX2.
        return unsafe { avx2::match_band(left, right, cfg, y0, rows, r, out) };
    }
    band::<Portable>(left, right, cfg, y0, rows, r, out)
}

/// The three per-pixel operations of the matcher, on vectors over the (padded) disparities.
/// [`Portable`] is plain Rust; `avx2::Avx2` the same with AVX2 intrinsics (tested equal).
trait Kernel {
    /// `col[d] += |l − rev[d]|` (`rev[d]` = R(x − d)), and `col[d] −= |l' − rev'[d]|` for `sub`.
    fn update(col: &mut [u16], l: u8, rev: &[u8], sub: Option<(u8, &[u8])>);
    /// `sum[d] += add[d] − sub[d]`: the window slides one column right.
    fn slide(sum: &mut [u16], add: &[u16], sub: &[u16]);
    /// The sub-pixel disparity from one pixel's costs `sum[..nd]`, or NaN if the best is at the
    /// range's ends (infinity, or nearer than the range covers) or ambiguous.
    fn pick(sum: &[u16], nd: usize, uniqueness: f32) -> f32;
}

/// Dense matching of rows `y0..y0 + rows` into `out` (those rows), in StereoBM's layout:
/// every per-pixel quantity is a vector over the disparities (`[x][d]`, d contiguous), so
/// the vertical window sums (updated as the window moves down a row: the new row added and
/// the old one removed in one pass), the sliding horizontal sum and the best-cost search all
/// run on whole vectors of disparities. Only pixels whose whole search range lies in the
/// image (`x ≥ max_disparity − 1 + window/2`) are matched, as StereoBM does.
#[inline(always)]
fn band<K: Kernel>(left: Grey, right: Grey, cfg: &DenseConfig, y0: usize, rows: usize, r: usize, out: &mut [f32]) {
    let (w, h, nd) = (left.width, left.height, cfg.max_disparity);
    let ndp = nd.next_multiple_of(LANES);
    let x_first = r + nd - 1;
    if x_first + r >= w {
        return;
    }
    // Column sums of |L(x) − R(x − d)| over the window's rows; 16 bits suffice (≤ 15 × 255).
    let mut col = vec![0u16; w * ndp];
    let (mut rev_add, mut rev_sub) = (vec![0u8; w + ndp], vec![0u8; w + ndp]);
    let mut texture = Texture::new(w, cfg.window, cfg.min_texture);
    let image_row = |y: usize| &left.data[y * w..(y + 1) * w];
    for y in y0.saturating_sub(r)..(y0 + r).min(h) {
        update_columns::<K>(&mut col, left, right, nd, (y, &mut rev_add), None);
        texture.update(image_row(y), None);
    }
    let (mut sum, zero) = (vec![0u16; ndp], vec![0u16; ndp]);
    for y in y0..y0 + rows {
        // The window's rows become y − r ..= y + r: one row in, the one above out, in one pass.
        if y + r < h {
            let out = (y > y0 && y > r).then(|| y - r - 1);
            update_columns::<K>(&mut col, left, right, nd, (y + r, &mut rev_add), out.map(|y| (y, &mut rev_sub[..])));
            texture.update(image_row(y + r), out.map(image_row));
        }
        if y < r || y + r >= h {
            continue;
        }
        let row = &mut out[(y - y0) * w..(y - y0 + 1) * w];
        texture.slide();
        // Window sum at the first matched pixel, then slide right one column at a time.
        sum.fill(0);
        for x in x_first - r..=x_first + r {
            K::slide(&mut sum, &col[x * ndp..(x + 1) * ndp], &zero);
        }
        for x in x_first..w - r {
            if x > x_first {
                K::slide(&mut sum, &col[(x + r) * ndp..(x + r + 1) * ndp], &col[(x - r - 1) * ndp..(x - r) * ndp]);
            }
            if texture.textured[x] {
                row[x] = K::pick(&sum, nd, cfg.uniqueness);
            }
        }
    }
}

/// Adds image row `add` to the column sums of every matchable column and removes row `sub`.
/// Each row's right image is first reversed into its buffer: R(x − d) for d = 0, 1, … is
/// `rev[w − 1 − x + d]`, contiguous in d (zero past the image's left edge).
#[inline(always)]
fn update_columns<K: Kernel>(
    col: &mut [u16],
    left: Grey,
    right: Grey,
    nd: usize,
    add: (usize, &mut [u8]),
    mut sub: Option<(usize, &mut [u8])>,
) {
    let w = left.width;
    let ndp = col.len() / w;
    let fill = |y: usize, rev: &mut [u8]| {
        rev[..w].iter_mut().zip(right.data[y * w..(y + 1) * w].iter().rev()).for_each(|(d, &s)| *d = s);
    };
    fill(add.0, add.1);
    if let Some((y, rev)) = sub.as_mut() {
        fill(*y, rev);
    }
    let (ya, ra) = (add.0, &*add.1);
    for x in nd - 1..w {
        let at = w - 1 - x..w - 1 - x + ndp;
        let out = sub.as_ref().map(|(y, rev)| (left.data[y * w + x], &rev[at.clone()]));
        K::update(&mut col[x * ndp..(x + 1) * ndp], left.data[ya * w + x], &ra[at.clone()], out);
    }
}

/// The kernel in plain Rust, for CPUs without AVX2.
struct Portable;

impl Kernel for Portable {
    // Written so that the compiler vectorises each loop (SSE2 on any x86_64, NEON on aarch64).
    #[inline(always)]
    fn update(col: &mut [u16], l: u8, rev: &[u8], sub: Option<(u8, &[u8])>) {
        match sub {
            None => col.iter_mut().zip(rev).for_each(|(c, &b)| *c = c.wrapping_add(l.abs_diff(b) as u16)),
            Some((ls, srev)) => col.iter_mut().zip(rev).zip(srev).for_each(|((c, &b), &s)| {
                *c = c.wrapping_add(l.abs_diff(b) as u16).wrapping_sub(ls.abs_diff(s) as u16)
            }),
        }
    }

    #[inline(always)]
    fn slide(sum: &mut [u16], add: &[u16], sub: &[u16]) {
        for ((s, &a), &b) in sum.iter_mut().zip(add).zip(sub) {
            *s = s.wrapping_add(a).wrapping_sub(b);
        }
    }

    #[inline(always)]
    fn pick(sum: &[u16], nd: usize, uniqueness: f32) -> f32 {
        let cost = &sum[..nd];
        let best = *cost.iter().min().expect("nd >= 2");
        // The first chunk holding the best (a compare and an OR per lane), then a short scan.
        let chunk = cost.chunks(LANES).position(|c| c.iter().fold(false, |hit, &x| hit | (x == best)));
        let from = chunk.expect("the minimum is there") * LANES;
        let bd = from + cost[from..].iter().position(|&c| c == best).expect("the minimum is there");
        if bd == 0 || bd + 1 >= nd {
            return f32::NAN;
        }
        let far = |(d, &c): (usize, &u16)| if d.abs_diff(bd) > 1 { c } else { u16::MAX };
        let rival = cost.iter().enumerate().map(far).min().unwrap_or(u16::MAX);
        refine(cost, bd, rival, uniqueness)
    }
}

/// The uniqueness test against the best cost `rival` more than 1 px from the best `bd`, then
/// the sub-pixel disparity: a parabola through the three costs around the best.
#[inline(always)]
fn refine(cost: &[u16], bd: usize, rival: u16, uniqueness: f32) -> f32 {
    let best = cost[bd];
    if best as f32 > uniqueness * rival as f32 {
        return f32::NAN;
    }
    let (a, b, e) = (cost[bd - 1] as f32, best as f32, cost[bd + 1] as f32);
    let denom = a - 2.0 * b + e;
    bd as f32 + if denom > 0.0 { 0.5 * (a - e) / denom } else { 0.0 }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    //! The kernel with AVX2 intrinsics: 16 disparities per instruction, the best cost and its
    //! index found with `minpos` and a byte mask instead of a scan.
    use super::{Grey, Kernel, LANES, band, refine};
    use crate::dense::DenseConfig;
    use std::arch::x86_64::*;

    pub struct Avx2;

    #[target_feature(enable = "avx2")]
    pub fn match_band(left: Grey, right: Grey, cfg: &DenseConfig, y0: usize, rows: usize, r: usize, out: &mut [f32]) {
        band::<Avx2>(left, right, cfg, y0, rows, r, out)
    }

    #[inline(always)]
    fn load(s: &[u16], k: usize) -> __m256i {
        let v: &[u16; LANES] = s[k * LANES..(k + 1) * LANES].try_into().expect("one whole vector");
        // SAFETY: `v` is exactly 16 u16 = 32 bytes; unaligned loads are allowed.
        unsafe { _mm256_loadu_si256(v.as_ptr().cast()) }
    }

    #[inline(always)]
    fn store(s: &mut [u16], k: usize, x: __m256i) {
        let v: &mut [u16; LANES] = (&mut s[k * LANES..(k + 1) * LANES]).try_into().expect("one whole vector");
        // SAFETY: as in `load`.
        unsafe { _mm256_storeu_si256(v.as_mut_ptr().cast(), x) }
    }

    #[inline(always)]
    fn absdiff16(l: __m128i, rev: &[u8], k: usize) -> __m256i {
        let v: &[u8; LANES] = rev[k * LANES..(k + 1) * LANES].try_into().expect("one whole vector");
        // SAFETY: `v` is exactly 16 bytes. The callers run with AVX2 enabled (see `match_band`).
        unsafe {
            let r = _mm_loadu_si128(v.as_ptr().cast());
            _mm256_cvtepu8_epi16(_mm_or_si128(_mm_subs_epu8(r, l), _mm_subs_epu8(l, r)))
        }
    }

    /// The minimum of 16 u16 lanes.
    #[inline(always)]
    fn hmin(v: __m256i) -> u16 {
        // SAFETY: AVX2 (and SSE4.1) are enabled in every caller.
        unsafe {
            let m = _mm_min_epu16(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
            _mm_cvtsi128_si32(_mm_minpos_epu16(m)) as u16
        }
    }

    impl Kernel for Avx2 {
        #[inline(always)]
        fn update(col: &mut [u16], l: u8, rev: &[u8], sub: Option<(u8, &[u8])>) {
            // SAFETY (all intrinsics below): AVX2 is enabled in `match_band`, the only caller.
            let lv = unsafe { _mm_set1_epi8(l as i8) };
            let sv = sub.map(|(l, rev)| (unsafe { _mm_set1_epi8(l as i8) }, rev));
            for k in 0..col.len() / LANES {
                let mut c = unsafe { _mm256_add_epi16(load(col, k), absdiff16(lv, rev, k)) };
                if let Some((sl, srev)) = sv {
                    c = unsafe { _mm256_sub_epi16(c, absdiff16(sl, srev, k)) };
                }
                store(col, k, c);
            }
        }

        #[inline(always)]
        fn slide(sum: &mut [u16], add: &[u16], sub: &[u16]) {
            for k in 0..sum.len() / LANES {
                // SAFETY: as in `update`.
                store(sum, k, unsafe { _mm256_sub_epi16(_mm256_add_epi16(load(sum, k), load(add, k)), load(sub, k)) });
            }
        }

        #[inline(always)]
        fn pick(sum: &[u16], nd: usize, uniqueness: f32) -> f32 {
            // SAFETY: as in `update`. (No closures here: they would not inherit AVX2.)
            unsafe {
                let chunks = sum.len() / LANES;
                let mut m = _mm256_set1_epi16(-1);
                for k in 0..chunks {
                    m = _mm256_min_epu16(m, cost(sum, k, nd));
                }
                let best = _mm256_set1_epi16(hmin(m) as i16);
                let mut bd = usize::MAX;
                for k in 0..chunks {
                    let hit = _mm256_movemask_epi8(_mm256_cmpeq_epi16(cost(sum, k, nd), best)) as u32;
                    if hit != 0 {
                        bd = k * LANES + hit.trailing_zeros() as usize / 2;
                        break;
                    }
                }
                if bd == 0 || bd + 1 >= nd {
                    return f32::NAN;
                }
                // The rival: the best cost more than 1 px away (lanes bd − 1 ..= bd + 1 masked).
                let (from, two) = (_mm256_set1_epi16((bd - 1) as i16), _mm256_set1_epi16(2));
                let mut rv = _mm256_set1_epi16(-1);
                for k in 0..chunks {
                    let t = _mm256_sub_epi16(lane(k), from);
                    let near = _mm256_cmpeq_epi16(_mm256_min_epu16(t, two), t);
                    rv = _mm256_min_epu16(rv, _mm256_or_si256(cost(sum, k, nd), near));
                }
                refine(sum, bd, hmin(rv), uniqueness)
            }
        }
    }

    /// The disparities of chunk `k`'s lanes.
    #[inline(always)]
    fn lane(k: usize) -> __m256i {
        // SAFETY: as in `update`.
        unsafe {
            let iota = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
            _mm256_add_epi16(iota, _mm256_set1_epi16((k * LANES) as i16))
        }
    }

    /// Chunk `k` of the costs, padding lanes (d ≥ nd) set to the largest cost so they never win.
    #[inline(always)]
    fn cost(sum: &[u16], k: usize, nd: usize) -> __m256i {
        // SAFETY: as in `update`.
        unsafe {
            let pad = _mm256_cmpgt_epi16(lane(k), _mm256_set1_epi16(nd as i16 - 1));
            _mm256_or_si256(load(sum, k), pad)
        }
    }
}

/// The texture test (standard deviation of the left window's grey levels ≥ `min_texture`),
/// kept like the costs: per-column sums of v and v² over the window's rows, slid along each
/// row; in integers, n²·variance = n·Σv² − (Σv)².
struct Texture {
    sum: Vec<u32>,
    sq: Vec<u32>,
    /// Window side.
    side: usize,
    /// (min_texture · n)², n the window's pixel count.
    limit: f64,
    /// The test at each x of the current row.
    textured: Vec<bool>,
}

impl Texture {
    fn new(width: usize, side: usize, min_texture: f32) -> Texture {
        let n = (side * side) as f64;
        let limit = (min_texture as f64 * n).powi(2);
        Texture { sum: vec![0; width], sq: vec![0; width], side, limit, textured: vec![false; width] }
    }

    /// Adds one image row to the window's rows, and removes another.
    #[inline(always)]
    fn update(&mut self, add: &[u8], sub: Option<&[u8]>) {
        for ((s, q), &v) in self.sum.iter_mut().zip(&mut self.sq).zip(add) {
            *s += v as u32;
            *q += v as u32 * v as u32;
        }
        for ((s, q), &v) in self.sum.iter_mut().zip(&mut self.sq).zip(sub.unwrap_or_default()) {
            *s -= v as u32;
            *q -= v as u32 * v as u32;
        }
    }

    /// Fills `textured` for every x whose window lies in the row.
    fn slide(&mut self) {
        let (side, n) = (self.side, (self.side * self.side) as u64);
        let (mut s, mut q) = (0u64, 0u64);
        for x in 0..self.sum.len() {
            s += self.sum[x] as u64;
            q += self.sq[x] as u64;
            if x >= side {
                s -= self.sum[x - side] as u64;
                q -= self.sq[x - side] as u64;
            }
            if x + 1 >= side {
                self.textured[x + 1 - side / 2 - 1] = (n * q - s * s) as f64 >= self.limit;
            }
        }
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

    /// The AVX2 kernel computes exactly what the portable one does, for disparity ranges that
    /// are and are not multiples of its 16 lanes, on a pair with noise (costs never zero).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_kernel_equals_the_portable_one() {
        if !std::is_x86_feature_detected!("avx2") {
            return;
        }
        let (w, h) = (160, 40);
        let (l, mut r) = pair(w, h, 13);
        let mut state = 7u32;
        for v in r.iter_mut() {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            *v = v.saturating_add((state >> 29) as u8);
        }
        let (lg, rg) = (Grey { data: &l, width: w, height: h }, Grey { data: &r, width: w, height: h });
        for (window, nd) in [(5, 16), (7, 23), (15, 64), (9, 37)] {
            let cfg = DenseConfig { window, max_disparity: nd, ..Default::default() };
            let (mut a, mut b) = (vec![f32::NAN; w * h], vec![f32::NAN; w * h]);
            band::<Portable>(lg, rg, &cfg, 0, h, window / 2, &mut a);
            // SAFETY: AVX2 was detected above.
            unsafe { avx2::match_band(lg, rg, &cfg, 0, h, window / 2, &mut b) };
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "window {window}, {nd} disparities");
            assert!(a.iter().filter(|d| !d.is_nan()).count() > w * h / 4, "window {window}, {nd}: too few matches");
        }
    }

    /// The dense matcher written the slow, obvious way: for every pixel the texture test on
    /// its window, the SAD of every disparity summed pixel by pixel, the best (first of
    /// equals), the range-end, uniqueness and parabola rules. What the running sums, the
    /// kernels and the bands must reproduce exactly.
    fn reference(l: &[u8], r: &[u8], w: usize, h: usize, cfg: &DenseConfig) -> Vec<f32> {
        let (rad, nd) = (cfg.window / 2, cfg.max_disparity);
        let n = (cfg.window * cfg.window) as u64;
        let mut out = vec![f32::NAN; w * h];
        for y in rad..h.saturating_sub(rad) {
            for x in (rad + nd).saturating_sub(1).max(rad)..w.saturating_sub(rad) {
                let window = || (y - rad..=y + rad).flat_map(move |yy| (x - rad..=x + rad).map(move |xx| (xx, yy)));
                let (s, q) = window().fold((0u64, 0u64), |(s, q), (xx, yy)| {
                    let v = l[yy * w + xx] as u64;
                    (s + v, q + v * v)
                });
                if ((n * q - s * s) as f64) < (cfg.min_texture as f64 * n as f64).powi(2) {
                    continue;
                }
                let cost: Vec<u16> = (0..nd)
                    .map(|d| window().map(|(xx, yy)| l[yy * w + xx].abs_diff(r[yy * w + xx - d]) as u16).sum())
                    .collect();
                let Some(&best) = cost.iter().min() else { continue };
                let bd = cost.iter().position(|&c| c == best).unwrap();
                if bd == 0 || bd + 1 >= nd {
                    continue;
                }
                let rival = (0..nd).filter(|d| d.abs_diff(bd) > 1).map(|d| cost[d]).min().unwrap_or(u16::MAX);
                if best as f32 > cfg.uniqueness * rival as f32 {
                    continue;
                }
                let (a, b, e) = (cost[bd - 1] as f32, best as f32, cost[bd + 1] as f32);
                let denom = a - 2.0 * b + e;
                out[y * w + x] = bd as f32 + if denom > 0.0 { 0.5 * (a - e) / denom } else { 0.0 };
            }
        }
        out
    }

    /// A scene with several depths, a flat patch and noise: background at disparity 3, a
    /// rectangle at 11, a ramp from 4 to 14, and a flat (texture-less) square.
    fn varied_pair(w: usize, h: usize) -> (Vec<u8>, Vec<u8>) {
        let mut state = 99u32;
        let mut rnd = || {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            (state >> 24) as u8
        };
        let tex: Vec<u8> = (0..(w + 32) * h).map(|_| rnd()).collect();
        let disparity = |x: usize, y: usize| match (x, y) {
            (30..=50, 8..=25) => 11,
            (60..=90, _) => 4 + (x - 60) / 3,
            _ => 3,
        };
        let flat = |x: usize, y: usize| (20..=28).contains(&x) && (28..=36).contains(&y);
        let left: Vec<u8> =
            (0..w * h).map(|i| if flat(i % w, i / w) { 90 } else { tex[(i / w) * (w + 32) + i % w + 16] }).collect();
        // Right pixel u shows what the left shows at u + d (d of that left pixel), plus noise.
        let mut right = vec![0u8; w * h];
        for y in 0..h {
            for u in 0..w {
                let d = (0..=16).find(|&d| u + d < w && disparity(u + d, y) == d).unwrap_or(3);
                let x = u + d;
                let v = if x < w && flat(x, y) { 90 } else { tex[y * (w + 32) + x + 16] };
                right[y * w + u] = v.saturating_add(rnd() >> 6);
            }
        }
        (left, right)
    }

    #[test]
    fn both_kernels_compute_exactly_the_naive_matcher() {
        let (w, h) = (112, 44);
        let (l, r) = varied_pair(w, h);
        let (lg, rg) = (Grey { data: &l, width: w, height: h }, Grey { data: &r, width: w, height: h });
        let same = |a: &[f32], b: &[f32]| a.iter().zip(b).position(|(x, y)| x.to_bits() != y.to_bits());
        for (window, nd, uniqueness, min_texture) in
            [(5, 16, 0.9, 2.0), (7, 23, 0.95, 4.0), (3, 18, 1.0, 0.5), (9, 17, 0.8, 2.0)]
        {
            let cfg = DenseConfig { prefilter_cap: None, window, max_disparity: nd, uniqueness, min_texture };
            let want = reference(&l, &r, w, h, &cfg);
            let valid = want.iter().filter(|d| !d.is_nan()).count();
            assert!(valid > w * h / 4, "{cfg:?}: the reference finds {valid} matches");
            let mut portable = vec![f32::NAN; w * h];
            band::<Portable>(lg, rg, &cfg, 0, h, window / 2, &mut portable);
            if let Some(i) = same(&portable, &want) {
                panic!("{cfg:?}: portable at ({}, {}): {} vs {}", i % w, i / w, portable[i], want[i]);
            }
            // The run-time choice (AVX2 here when the CPU has it), in parallel bands.
            let got = disparity_map(lg, rg, &cfg);
            if let Some(i) = same(&got, &want) {
                panic!("{cfg:?}: disparity_map at ({}, {}): {} vs {}", i % w, i / w, got[i], want[i]);
            }
        }
        // Windows or ranges that do not fit the image: nothing is matched.
        let tiny = DenseConfig { window: 5, max_disparity: 110, ..Default::default() };
        assert!(disparity_map(lg, rg, &tiny).iter().all(|d| d.is_nan()));
        // At the edges of what fits, still exactly the naive matcher (and no panic): images one
        // window tall or wide, or narrower and shorter than one; ranges of 0, 1, 2 and 3.
        let crop = |img: &[u8], cw: usize, ch: usize| -> Vec<u8> {
            (0..ch).flat_map(|y| img[y * w..y * w + cw].iter().copied()).collect()
        };
        for (cw, ch, window, nd) in [
            (w, 5, 5, 16),
            (w, 7, 7, 9),
            (w, 4, 5, 16),
            (5, h, 5, 16),
            (4, h, 5, 16),
            (w, h, 5, 0),
            (w, h, 5, 1),
            (w, h, 5, 2),
            (w, h, 5, 3),
        ] {
            let cfg =
                DenseConfig { prefilter_cap: None, window, max_disparity: nd, uniqueness: 0.95, min_texture: 2.0 };
            let (cl, cr) = (crop(&l, cw, ch), crop(&r, cw, ch));
            let want = reference(&cl, &cr, cw, ch, &cfg);
            let got = disparity_map(
                Grey { data: &cl, width: cw, height: ch },
                Grey { data: &cr, width: cw, height: ch },
                &cfg,
            );
            if let Some(i) = same(&got, &want) {
                panic!("{cw}x{ch} {cfg:?}: at ({}, {}): {} vs {}", i % cw, i / cw, got[i], want[i]);
            }
            let matched = want.iter().filter(|d| !d.is_nan()).count();
            assert_eq!(matched > 0, ch >= window && cw > window && nd >= 3, "{cw}x{ch} {cfg:?}: {matched} matches");
        }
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

    #[test]
    fn mask_adds_doffs_to_the_disparity() {
        // Z = f·B/(d + doffs) with f·B = 60: doffs = 10 makes d = 20 read 2 m (obstacle), and
        // d = 12 read 2.73 m (not); doffs = −10 makes d = 30 read 3 m (not).
        assert_eq!(obstacle_mask(&[20.0, 12.0], 500.0, 0.12, 10.0, 2.5), [255, 0]);
        assert_eq!(obstacle_mask(&[30.0, 35.0], 500.0, 0.12, -10.0, 2.5), [0, 255]);
    }

    #[test]
    fn xsobel_is_the_clipped_horizontal_sobel() {
        #[rustfmt::skip]
        let img = [0, 1, 2, 3,
                   0, 0, 5, 5,
                   0, 4, 4, 4u8];
        let g = Grey { data: &img, width: 4, height: 3 };
        // Responses (row above + 2 × the row + row below, of x + 1 minus x − 1; the rows beyond
        // the top and bottom are reflected): 14 14 / 16 12 / 18 10; the side columns none.
        #[rustfmt::skip]
        assert_eq!(xsobel(g, 127), [127, 141, 141, 127,
                                    127, 143, 139, 127,
                                    127, 145, 137, 127]);
        // Clipped to ±12, offset by 12.
        assert_eq!(xsobel(g, 12), [12, 24, 24, 12, 12, 24, 24, 12, 12, 24, 22, 12]);
        // Mirrored, the responses change sign.
        let flipped: Vec<u8> = img.chunks(4).flat_map(|r| r.iter().rev().copied()).collect();
        let f = xsobel(Grey { data: &flipped, width: 4, height: 3 }, 127);
        assert_eq!(f, [127, 113, 113, 127, 127, 115, 111, 127, 127, 117, 109, 127]);
        // Too narrow for a gradient: no response anywhere.
        assert_eq!(xsobel(Grey { data: &[9, 200], width: 2, height: 1 }, 31), [31, 31]);
        assert_eq!(xsobel(Grey { data: &[0, 9, 200], width: 3, height: 1 }, 127), [127, 127 + 127, 127]);
    }

    #[test]
    fn the_prefilter_ignores_a_brightness_offset_between_the_eyes() {
        // The right eye 40 grey levels brighter (another exposure): the prefiltered images are
        // the same as without the offset, so is the disparity.
        let (w, h) = (120, 60);
        let (l, r) = pair(w, h, 9);
        let dim =
            |v: &Vec<u8>, offset: u8| v.iter().map(|&x| (x as u32 * 200 / 255) as u8 + offset).collect::<Vec<u8>>();
        let (l, r, bright) = (dim(&l, 0), dim(&r, 0), dim(&r, 40));
        fn g(data: &[u8]) -> Grey<'_> {
            Grey { data, width: 120, height: 60 }
        }
        let cfg = DenseConfig { window: 7, max_disparity: 32, ..Default::default() };
        let disp = disparity_map(g(&l), g(&bright), &cfg);
        assert_eq!(
            disp.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
            disparity_map(g(&l), g(&r), &cfg).iter().map(|d| d.to_bits()).collect::<Vec<_>>()
        );
        let valid: Vec<f32> = disp.iter().copied().filter(|d| !d.is_nan()).collect();
        assert!(valid.len() > (w - 40) * (h - 8) * 9 / 10, "{} valid", valid.len());
        assert!(valid.iter().all(|d| (d - 9.0).abs() < 0.1));
        // It is the grey-level matcher run on the prefiltered images.
        let cap = cfg.prefilter_cap.unwrap();
        let raw = DenseConfig { prefilter_cap: None, ..cfg };
        let direct = disparity_map(g(&xsobel(g(&l), cap)), g(&xsobel(g(&bright), cap)), &raw);
        assert_eq!(
            disp.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
            direct.iter().map(|d| d.to_bits()).collect::<Vec<_>>()
        );
    }
}
