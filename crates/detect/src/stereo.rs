//! Sparse block matching on a rectified pair: the disparity of one left-image point.

use parallax_types::MatchFailure;

/// How far (integer disparity, px) the left–right check lets the match back differ.
pub const LR_TOLERANCE_PX: i32 = 1;

/// Block-matching parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockMatch {
    /// Window side (odd).
    pub window: u32,
    pub max_disparity: u32,
    /// Accept iff best cost ≤ `uniqueness` × best cost more than 1 px away.
    pub uniqueness: f32,
    /// Minimum mean absolute deviation of the left window (grey levels).
    pub min_texture: f32,
    /// Match each point back from the right image (left–right consistency).
    pub lr_check: bool,
}

/// A grey-level image, row-major, one byte per pixel.
#[derive(Clone, Copy)]
pub struct Grey<'a> {
    pub data: &'a [u8],
    pub width: usize,
    pub height: usize,
}

/// Reusable buffers of the matcher.
#[derive(Default)]
pub struct Scratch {
    /// The right image's search strip, one zero-padded row per window row.
    strip: Vec<u8>,
    /// The left window, row-major.
    window: Vec<u8>,
    cost: Vec<u16>,
}

/// The cost vector is padded to a multiple of this many disparities (one 128-bit vector).
const LANES: usize = 16;

/// SAD of every disparity: for each window pixel `l` of row `r`, `cost[k] += |l − strip_r[c + k]|`.
/// Written so LLVM vectorises the inner loop over k.
#[inline(always)]
fn sad_all(cost: &mut [u16], strip: &[u8], stride: usize, window: &[u8], win: usize) {
    for r in 0..win {
        let row = &strip[r * stride..(r + 1) * stride];
        for (c, &l) in window[r * win..(r + 1) * win].iter().enumerate() {
            for (acc, &p) in cost.iter_mut().zip(&row[c..]) {
                *acc += (l.max(p) - l.min(p)) as u16;
            }
        }
    }
}

/// [`sad_all`] compiled for AVX2 (twice the vector width of the x86_64 baseline).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn sad_all_avx2(cost: &mut [u16], strip: &[u8], stride: usize, window: &[u8], win: usize) {
    sad_all(cost, strip, stride, window, win)
}

fn sad_dispatch(cost: &mut [u16], strip: &[u8], stride: usize, window: &[u8], win: usize) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU was just found to support AVX2.
        return unsafe { sad_all_avx2(cost, strip, stride, window, win) };
    }
    sad_all(cost, strip, stride, window, win)
}

impl BlockMatch {
    /// Disparity (px, sub-pixel) of left pixel `(x, y)`, by SAD over the window against the
    /// right image along the same row, with equiangular sub-pixel refinement.
    ///
    /// # Panics
    /// If the window exceeds [`parallax_scene::MAX_WINDOW`] (its 16-bit costs would wrap).
    pub fn disparity(&self, left: Grey, right: Grey, x: i32, y: i32, s: &mut Scratch) -> Result<f32, MatchFailure> {
        assert!(self.window <= parallax_scene::MAX_WINDOW, "window {} > {}", self.window, parallax_scene::MAX_WINDOW);
        let h = (self.window / 2) as i32;
        let (w, hgt) = (left.width as i32, left.height as i32);
        if x + h >= w || y - h < 0 || y + h >= hgt {
            return Err(MatchFailure::OutOfImage);
        }
        // Search d in 0..=dmax, limited by the right image's left border (which also refuses
        // a window that leaves the image on the left: x − h < 2).
        let dmax = (self.max_disparity as i32).min(x - h);
        if dmax < 2 {
            return Err(MatchFailure::OutOfImage);
        }
        let win = self.window as usize;
        let nd = dmax as usize + 1;
        let (x0, y0) = ((x - h) as usize, (y - h) as usize);
        // cost[k] is the SAD at disparity d = dmax − k: the right strip starts dmax columns
        // left of the window.
        sad_costs(left, x0, right, x0 - dmax as usize, y0, win, nd, s);
        let n = (win * win) as u32;
        let sum: u32 = s.window.iter().map(|&v| v as u32).sum();
        // Mean absolute deviation, scaled by n² to stay in integers.
        let mad = s.window.iter().map(|&v| (v as u32 * n).abs_diff(sum)).sum::<u32>() as f32 / (n * n) as f32;
        if mad < self.min_texture {
            return Err(MatchFailure::LowTexture);
        }
        let (kbest, &cbest) = s.cost.iter().enumerate().min_by_key(|&(k, &c)| (c, k)).expect("non-empty range");
        let second =
            s.cost.iter().enumerate().filter(|(k, _)| k.abs_diff(kbest) > 1).map(|(_, &c)| c).min().unwrap_or(u16::MAX);
        if second <= cbest || cbest as f32 > self.uniqueness * second as f32 {
            return Err(MatchFailure::Ambiguous);
        }
        let d = dmax - kbest as i32;
        if d == dmax && dmax == self.max_disparity as i32 {
            return Err(MatchFailure::OutOfRange);
        }
        if d == 0 || kbest == 0 {
            // d = 0, or the range was cut by the image border (no neighbour to refine).
            return Err(if d == 0 { MatchFailure::NoDisparity } else { MatchFailure::OutOfImage });
        }
        // Neighbours: d−1 is k+1, d+1 is k−1.
        let (cm, cp) = (s.cost[kbest + 1] as f32, s.cost[kbest - 1] as f32);
        let c0 = cbest as f32;
        let denom = 2.0 * (cm.max(cp) - c0);
        let delta = if denom > 0.0 { (cm - cp) / denom } else { 0.0 };
        // |delta| <= 1/2 (c0 is the least cost), so with d >= 1 the result is at least 0.5.
        let sub = d as f32 + delta;
        if self.lr_check {
            // The right window at x − d, searched along the left row: d' = 0 at its own column.
            let xr = (x - d) as usize - h as usize;
            let nd = (self.max_disparity as usize).min(w as usize - win - xr) + 1;
            sad_costs(right, xr, left, xr, y0, win, nd, s);
            let (back, _) = s.cost.iter().enumerate().min_by_key(|&(k, &c)| (c, k)).expect("d' = d is in range");
            if (back as i32 - d).abs() > LR_TOLERANCE_PX {
                return Err(MatchFailure::Inconsistent);
            }
        }
        Ok(sub)
    }
}

/// The SAD of the `win × win` window of `a` at column `ax`, rows from `y0`, against `b`'s
/// windows at columns `bx + k` for k in 0..nd: into `s.cost[k]` (the window itself into
/// `s.window`). For each window pixel all k are updated at once (vectorised); u16 holds
/// MAX_WINDOW² · 255 (the scene check and the CLI enforce it).
#[allow(clippy::too_many_arguments)]
fn sad_costs(a: Grey, ax: usize, b: Grey, bx: usize, y0: usize, win: usize, nd: usize, s: &mut Scratch) {
    s.window.clear();
    for r in 0..win {
        s.window.extend_from_slice(&a.data[(y0 + r) * a.width + ax..][..win]);
    }
    let padded = nd.div_ceil(LANES) * LANES;
    let stride = padded + win;
    s.strip.clear();
    s.strip.resize(win * stride, 0);
    for r in 0..win {
        let src = &b.data[(y0 + r) * b.width + bx..][..nd - 1 + win];
        s.strip[r * stride..][..src.len()].copy_from_slice(src);
    }
    s.cost.clear();
    s.cost.resize(padded, 0);
    sad_dispatch(&mut s.cost, &s.strip, stride, &s.window, win);
    s.cost.truncate(nd);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A band-limited texture: sum of sinusoids, sampled at `x + shift`.
    fn texture(width: usize, height: usize, shift: impl Fn(usize, usize) -> f32) -> Vec<u8> {
        let waves = [(0.21f32, 0.13f32, 0.0f32), (0.07, 0.19, 1.3), (0.17, 0.05, 2.1), (0.11, 0.23, 0.4)];
        let mut out = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                let xs = x as f32 + shift(x, y);
                let v: f32 = waves.iter().map(|(fx, fy, p)| (fx * xs + fy * y as f32 + p).sin()).sum();
                out.push((128.0 + 28.0 * v).clamp(0.0, 255.0).round() as u8);
            }
        }
        out
    }

    fn bm() -> BlockMatch {
        BlockMatch { window: 11, max_disparity: 64, uniqueness: 0.9, min_texture: 2.0, lr_check: false }
    }

    #[test]
    fn recovers_known_subpixel_disparities() {
        let (w, h) = (200, 60);
        for d in [3.0f32, 12.25, 20.5, 37.75, 50.0] {
            let left = texture(w, h, |_, _| 0.0);
            // Right pixel u sees what the left sees at u + d.
            let right = texture(w, h, |_, _| d);
            let (l, r) = (Grey { data: &left, width: w, height: h }, Grey { data: &right, width: w, height: h });
            let got = bm().disparity(l, r, 120, 30, &mut Scratch::default()).unwrap();
            assert!((got - d).abs() < 0.25, "d = {d}: got {got}");
            // A true match comes back within the tolerance, half-pixel disparities included.
            let checked = BlockMatch { lr_check: true, ..bm() };
            assert_eq!(checked.disparity(l, r, 120, 30, &mut Scratch::default()), Ok(got), "d = {d}");
        }
    }

    #[test]
    fn the_lr_check_keeps_true_matches_and_rejects_an_occluded_one() {
        let (w, h) = (200, 60);
        let left = texture(w, h, |_, _| 0.0);
        // Right pixel u sees the left at u + 20 (u + 8 from column 120 on, a nearer and a
        // farther surface), except columns 30..60, where an occluder (white noise) hides what
        // the left sees at 50..80.
        let other: Vec<u8> = (0..w * h).map(|i| ((i as u32).wrapping_mul(2_654_435_761) >> 24) as u8).collect();
        let mut right = texture(w, h, |x, _| if x < 120 { 20.0 } else { 8.0 });
        for y in 0..h {
            for x in 30..60 {
                right[y * w + x] = other[y * w + x];
            }
        }
        let (l, r) = (Grey { data: &left, width: w, height: h }, Grey { data: &right, width: w, height: h });
        let one_way = BlockMatch { uniqueness: 1.0, ..bm() };
        let checked = BlockMatch { lr_check: true, ..one_way };
        let s = &mut Scratch::default();
        for (x, want) in [(40, 20.0), (100, 20.0), (150, 8.0), (170, 8.0)] {
            let d = checked.disparity(l, r, x, 30, s).unwrap();
            assert!((d - want).abs() < 0.25, "x = {x}: {d}");
            assert_eq!(one_way.disparity(l, r, x, 30, s), Ok(d), "the check changes nothing where it passes");
        }
        // x in 55..75: the true match (right columns 35..55) is occluded. Where one-way
        // matching still returns a disparity, it is wrong, and matched back it does not return.
        let mut wrong = 0;
        for x in 55..75 {
            if let Ok(d) = one_way.disparity(l, r, x, 30, s) {
                assert!((d - 20.0).abs() > 1.0, "x = {x}: {d}");
                assert_eq!(checked.disparity(l, r, x, 30, s), Err(MatchFailure::Inconsistent), "x = {x}: {d}");
                wrong += 1;
            }
        }
        assert!(wrong >= 5, "one-way matching returns a wrong disparity at {wrong} of 20 occluded points");
    }

    #[test]
    fn windows_and_searches_stop_at_the_image_borders() {
        let (w, h) = (200, 60);
        let left = texture(w, h, |_, _| 0.0);
        let right = texture(w, h, |_, _| 8.0);
        let (l, r) = (Grey { data: &left, width: w, height: h }, Grey { data: &right, width: w, height: h });
        let s = &mut Scratch::default();
        let m = bm(); // window 11: half 5
        // The window leaves the image on any side.
        for (x, y) in [(4, 30), (195, 30), (100, 4), (100, 55), (-1, 30), (100, 60)] {
            assert_eq!(m.disparity(l, r, x, y, s), Err(MatchFailure::OutOfImage), "({x}, {y})");
        }
        // The last positions whose window fits, the bottom-right corner included, are matched.
        for (x, y) in [(194, 30), (194, 54), (100, 5), (194, 5)] {
            let d = m.disparity(l, r, x, y, s).unwrap_or_else(|e| panic!("({x}, {y}): {e:?}"));
            assert!((d - 8.0).abs() < 0.25, "({x}, {y}): {d}");
            // Matched back, the search along the left row ends at its right border too.
            let checked = BlockMatch { lr_check: true, ..m };
            assert_eq!(checked.disparity(l, r, x, y, s), Ok(d), "({x}, {y})");
        }
        // Near the left border only the disparities the right image has are searched: at
        // x = 20 up to 15, which holds d = 8.
        let d = m.disparity(l, r, 20, 30, s).unwrap();
        assert!((d - 8.0).abs() < 0.25, "{d}");
        // Fewer than two disparities left: nothing to refine.
        for x in [5, 6] {
            assert_eq!(m.disparity(l, r, x, 30, s), Err(MatchFailure::OutOfImage), "x = {x}");
        }
        // Exactly two (x = 7): d = 1 can still be found between them.
        let right1 = texture(w, h, |_, _| 1.0);
        let r1 = Grey { data: &right1, width: w, height: h };
        let d = m.disparity(l, r1, 7, 30, s).unwrap();
        assert!((d - 1.0).abs() < 0.25, "{d}");
        // The true match lies beyond the left border (d = 8 > the 4 searchable at x = 9): the
        // best is at the border's end, which is not "nearer than the range" but out of image.
        assert_eq!(m.disparity(l, r, 9, 30, s), Err(MatchFailure::OutOfImage));
    }

    #[test]
    fn the_texture_test_is_the_mean_absolute_deviation() {
        // Window 11 (121 px) of grey 100 with one pixel of 221 at its centre: mean 101, mean
        // absolute deviation (120 · 1 + 120) / 121 = 1.983.
        let (w, h) = (60, 30);
        let mut left = vec![100u8; w * h];
        left[15 * w + 40] = 221;
        let right = left.clone();
        let (l, r) = (Grey { data: &left, width: w, height: h }, Grey { data: &right, width: w, height: h });
        let mad = 29_040.0f32 / 14_641.0;
        assert!((mad - 240.0 / 121.0).abs() < 1e-6);
        let s = &mut Scratch::default();
        let at = |min_texture: f32, s: &mut Scratch| BlockMatch { min_texture, ..bm() }.disparity(l, r, 40, 15, s);
        assert_eq!(at(mad + 1e-4, s), Err(MatchFailure::LowTexture));
        assert_ne!(at(mad, s), Err(MatchFailure::LowTexture), "exactly at the bound passes");
        assert_ne!(at(mad - 1e-4, s), Err(MatchFailure::LowTexture));
    }

    #[test]
    fn flat_window_is_low_texture() {
        let img = vec![90u8; 100 * 40];
        let v = Grey { data: &img, width: 100, height: 40 };
        assert_eq!(bm().disparity(v, v, 80, 20, &mut Scratch::default()), Err(MatchFailure::LowTexture));
    }

    #[test]
    fn repeated_pattern_is_ambiguous() {
        // Vertical stripes of period 8 px: every 8 px of disparity matches equally well.
        let img: Vec<u8> =
            (0..40).flat_map(|_| (0..100).map(|x| if (x / 4) % 2 == 0 { 40u8 } else { 200u8 })).collect();
        let v = Grey { data: &img, width: 100, height: 40 };
        assert_eq!(bm().disparity(v, v, 80, 20, &mut Scratch::default()), Err(MatchFailure::Ambiguous));
    }

    #[test]
    fn border_and_range_failures() {
        let (w, h) = (200, 60);
        let left = texture(w, h, |_, _| 0.0);
        let l = Grey { data: &left, width: w, height: h };
        assert_eq!(bm().disparity(l, l, 3, 30, &mut Scratch::default()), Err(MatchFailure::OutOfImage));
        assert_eq!(bm().disparity(l, l, 100, 58, &mut Scratch::default()), Err(MatchFailure::OutOfImage));
        assert_eq!(bm().disparity(l, l, 100, 30, &mut Scratch::default()), Err(MatchFailure::NoDisparity));
        let right = texture(w, h, |_, _| 90.0);
        let r = Grey { data: &right, width: w, height: h };
        let e = bm().disparity(l, r, 150, 30, &mut Scratch::default());
        assert!(matches!(e, Err(MatchFailure::OutOfRange | MatchFailure::Ambiguous)), "{e:?}");
    }
}
