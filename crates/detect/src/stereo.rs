//! Sparse block matching on a rectified pair: the disparity of one left-image point.

use serde::Serialize;

/// Why a point has no disparity. An invalid point is never given a depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum MatchFailure {
    /// The window (or the disparity search) leaves the image.
    OutOfImage,
    /// The left window is too flat to match (texture test).
    LowTexture,
    /// Another disparity, away from the best, matches almost as well (uniqueness test).
    Ambiguous,
    /// The best match is at the end of the search range: the point is nearer than the
    /// range covers.
    OutOfRange,
    /// Best disparity ≈ 0: the point is at infinity for this rig.
    NoDisparity,
}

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
}

/// Grey image view over RGB8 rows, converted on demand.
#[derive(Clone, Copy)]
pub struct Rgb<'a> {
    pub data: &'a [u8],
    pub width: usize,
    pub height: usize,
}

#[inline]
fn grey(p: &[u8]) -> u8 {
    ((77 * p[0] as u32 + 150 * p[1] as u32 + 29 * p[2] as u32) >> 8) as u8
}

/// Reusable buffers of the matcher.
#[derive(Default)]
pub struct Scratch {
    left: Vec<u8>,
    right: Vec<u8>,
    cost: Vec<u32>,
}

impl BlockMatch {
    /// Disparity (px, sub-pixel) of left pixel `(x, y)`, by SAD over the window against the
    /// right image along the same row, with equiangular sub-pixel refinement.
    pub fn disparity(&self, left: Rgb, right: Rgb, x: i32, y: i32, s: &mut Scratch) -> Result<f32, MatchFailure> {
        let h = (self.window / 2) as i32;
        let (w, hgt) = (left.width as i32, left.height as i32);
        if x - h < 0 || x + h >= w || y - h < 0 || y + h >= hgt {
            return Err(MatchFailure::OutOfImage);
        }
        // Search d in 0..=dmax, limited by the right image's left border.
        let dmax = (self.max_disparity as i32).min(x - h);
        if dmax < 2 {
            return Err(MatchFailure::OutOfImage);
        }
        let win = self.window as usize;
        let nd = dmax as usize + 1;
        // Left window and right strip (columns x-h-dmax ..= x+h) in grey.
        let strip = win + dmax as usize;
        s.left.clear();
        s.right.clear();
        for r in 0..win {
            let row = (y - h) as usize + r;
            let lrow = &left.data[(row * left.width + (x - h) as usize) * 3..][..win * 3];
            s.left.extend(lrow.chunks_exact(3).map(grey));
            let rrow = &right.data[(row * right.width + (x - h - dmax) as usize) * 3..][..strip * 3];
            s.right.extend(rrow.chunks_exact(3).map(grey));
        }
        let mean = s.left.iter().map(|&v| v as u32).sum::<u32>() as f32 / (win * win) as f32;
        let mad = s.left.iter().map(|&v| (v as f32 - mean).abs()).sum::<f32>() / (win * win) as f32;
        if mad < self.min_texture {
            return Err(MatchFailure::LowTexture);
        }
        // cost[k] is for disparity d = dmax − k (the strip starts dmax columns left).
        s.cost.clear();
        s.cost.resize(nd, 0);
        for r in 0..win {
            let l = &s.left[r * win..(r + 1) * win];
            let rr = &s.right[r * strip..(r + 1) * strip];
            for (c, &lv) in l.iter().enumerate() {
                let seg = &rr[c..c + nd];
                for (acc, &rv) in s.cost.iter_mut().zip(seg) {
                    *acc += (lv as i32 - rv as i32).unsigned_abs();
                }
            }
        }
        let (kbest, &cbest) = s.cost.iter().enumerate().min_by_key(|&(k, &c)| (c, k)).expect("non-empty range");
        let second =
            s.cost.iter().enumerate().filter(|(k, _)| k.abs_diff(kbest) > 1).map(|(_, &c)| c).min().unwrap_or(u32::MAX);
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
        let sub = d as f32 + delta;
        if sub < 0.5 {
            return Err(MatchFailure::NoDisparity);
        }
        Ok(sub)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A band-limited texture: sum of sinusoids, sampled at `x + shift`.
    fn texture(width: usize, height: usize, shift: impl Fn(usize, usize) -> f32) -> Vec<u8> {
        let waves = [(0.21f32, 0.13f32, 0.0f32), (0.07, 0.19, 1.3), (0.17, 0.05, 2.1), (0.11, 0.23, 0.4)];
        let mut out = Vec::with_capacity(width * height * 3);
        for y in 0..height {
            for x in 0..width {
                let xs = x as f32 + shift(x, y);
                let v: f32 = waves.iter().map(|(fx, fy, p)| (fx * xs + fy * y as f32 + p).sin()).sum();
                let g = (128.0 + 28.0 * v).clamp(0.0, 255.0).round() as u8;
                out.extend([g, g, g]);
            }
        }
        out
    }

    fn bm() -> BlockMatch {
        BlockMatch { window: 11, max_disparity: 64, uniqueness: 0.9, min_texture: 2.0 }
    }

    #[test]
    fn recovers_known_subpixel_disparities() {
        let (w, h) = (200, 60);
        for d in [3.0f32, 12.25, 20.5, 37.75, 50.0] {
            let left = texture(w, h, |_, _| 0.0);
            // Right pixel u sees what the left sees at u + d.
            let right = texture(w, h, |_, _| d);
            let (l, r) = (Rgb { data: &left, width: w, height: h }, Rgb { data: &right, width: w, height: h });
            let got = bm().disparity(l, r, 120, 30, &mut Scratch::default()).unwrap();
            assert!((got - d).abs() < 0.25, "d = {d}: got {got}");
        }
    }

    #[test]
    fn flat_window_is_low_texture() {
        let img = vec![90u8; 100 * 40 * 3];
        let v = Rgb { data: &img, width: 100, height: 40 };
        assert_eq!(bm().disparity(v, v, 80, 20, &mut Scratch::default()), Err(MatchFailure::LowTexture));
    }

    #[test]
    fn repeated_pattern_is_ambiguous() {
        // Vertical stripes of period 8 px: every 8 px of disparity matches equally well.
        let img: Vec<u8> = (0..40)
            .flat_map(|_| (0..100).flat_map(|x| if (x / 4) % 2 == 0 { [40u8; 3] } else { [200u8; 3] }))
            .collect();
        let v = Rgb { data: &img, width: 100, height: 40 };
        assert_eq!(bm().disparity(v, v, 80, 20, &mut Scratch::default()), Err(MatchFailure::Ambiguous));
    }

    #[test]
    fn border_and_range_failures() {
        let (w, h) = (200, 60);
        let left = texture(w, h, |_, _| 0.0);
        let l = Rgb { data: &left, width: w, height: h };
        assert_eq!(bm().disparity(l, l, 3, 30, &mut Scratch::default()), Err(MatchFailure::OutOfImage));
        assert_eq!(bm().disparity(l, l, 100, 58, &mut Scratch::default()), Err(MatchFailure::OutOfImage));
        assert_eq!(bm().disparity(l, l, 100, 30, &mut Scratch::default()), Err(MatchFailure::NoDisparity));
        let right = texture(w, h, |_, _| 90.0);
        let r = Rgb { data: &right, width: w, height: h };
        let e = bm().disparity(l, r, 150, 30, &mut Scratch::default());
        assert!(matches!(e, Err(MatchFailure::OutOfRange | MatchFailure::Ambiguous)), "{e:?}");
    }
}
