//! Panoptic-DeepLab post-processing: semantic argmax, centre NMS and top-k, offset
//! grouping of thing pixels to centres, and the stuff/thing merge.

use parallax_scene::class;
use parallax_types::{Segment, Segmentation};

/// Post-processing parameters. Centre threshold and NMS window were chosen on a validation
/// family (seed 4, 300 scenes; neither the training seeds 1 and 3 nor the held-out seed 2):
/// 0.3 and 11 px gave PQ 0.788 there against 0.778 for Panoptic-DeepLab's 0.1 and 7.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostConfig {
    /// Minimum centre heatmap score.
    pub center_threshold: f32,
    /// Side of the max-pooling window of the centre NMS (odd).
    pub nms_kernel: usize,
    /// At most this many instances.
    pub top_k: usize,
    /// Thing segments smaller than this (input pixels) are dropped.
    pub min_thing_area: u32,
    /// Stuff segments smaller than this are dropped.
    pub min_stuff_area: u32,
}

impl Default for PostConfig {
    fn default() -> Self {
        PostConfig { center_threshold: 0.3, nms_kernel: 11, top_k: 32, min_thing_area: 16, min_stuff_area: 64 }
    }
}

/// Thing classes: each instance is its own segment. Ground and wall are stuff.
pub fn is_thing(c: u8) -> bool {
    matches!(c, class::BOX | class::CYLINDER | class::SPHERE)
}

/// Label of the stuff segment of class `c` (things use 1, 2, … in centre order).
pub fn stuff_label(c: u8) -> u16 {
    1000 + c as u16
}

/// Network outputs for one image, planar, at `width × height`.
pub struct Heads<'a> {
    pub width: usize,
    pub height: usize,
    /// `classes × height × width` logits.
    pub semantic: &'a [f32],
    /// `height × width` centre heatmap.
    pub center: &'a [f32],
    /// `2 × height × width`: dy then dx, pixels from a pixel to its centre.
    pub offset: &'a [f32],
}

/// Instance centres: local maxima of the heatmap over `kernel × kernel`, above the threshold,
/// strongest first, at most `top_k`. Returns `(x, y, score)`.
pub fn centers(h: &Heads, cfg: &PostConfig) -> Vec<(usize, usize, f32)> {
    let (w, ht, r) = (h.width, h.height, cfg.nms_kernel / 2);
    // Separable max filter: rows, then columns.
    let mut rows = vec![0f32; w * ht];
    for y in 0..ht {
        for x in 0..w {
            let (a, b) = (x.saturating_sub(r), (x + r).min(w - 1));
            rows[y * w + x] = h.center[y * w + a..=y * w + b].iter().copied().fold(f32::MIN, f32::max);
        }
    }
    let mut found = Vec::new();
    for y in 0..ht {
        for x in 0..w {
            let v = h.center[y * w + x];
            if v < cfg.center_threshold {
                continue;
            }
            let (a, b) = (y.saturating_sub(r), (y + r).min(ht - 1));
            let max = (a..=b).map(|yy| rows[yy * w + x]).fold(f32::MIN, f32::max);
            if v >= max {
                found.push((x, y, v));
            }
        }
    }
    found.sort_by(|a, b| b.2.total_cmp(&a.2).then((a.1, a.0).cmp(&(b.1, b.0))));
    found.truncate(cfg.top_k);
    found
}

/// The panoptic segmentation from the three heads.
pub fn panoptic(h: &Heads, cfg: &PostConfig) -> Segmentation {
    let n = h.width * h.height;
    let classes = h.semantic.len() / n;
    let semantic: Vec<u8> = (0..n)
        .map(|p| {
            let mut best = (0u8, f32::MIN);
            for c in 0..classes {
                let v = h.semantic[c * n + p];
                if v > best.1 {
                    best = (c as u8, v);
                }
            }
            best.0
        })
        .collect();
    let centres = centers(h, cfg);
    let mut labels = vec![0u16; n];
    // Thing pixels vote, through their offsets, for the nearest centre.
    let mut votes = vec![[0u32; 6]; centres.len()];
    for p in 0..n {
        let c = semantic[p];
        if is_thing(c) && !centres.is_empty() {
            let (x, y) = ((p % h.width) as f32, (p / h.width) as f32);
            let (vy, vx) = (y + h.offset[p], x + h.offset[n + p]);
            let k = centres
                .iter()
                .enumerate()
                .map(|(k, &(cx, cy, _))| (k, (cx as f32 - vx).powi(2) + (cy as f32 - vy).powi(2)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("non-empty")
                .0;
            labels[p] = k as u16 + 1;
            votes[k][c as usize] += 1;
        } else if c != class::NONE && !is_thing(c) {
            labels[p] = stuff_label(c);
        }
    }
    // Each instance takes the majority class of its pixels. Labels are thing numbers
    // 1..=top_k and stuff labels 1000 + class: a dense table covers them all.
    let mut area = vec![0u32; (stuff_label(u8::MAX) as usize).max(centres.len()) + 1];
    for &l in &labels {
        area[l as usize] += 1;
    }
    let mut segments = Vec::new();
    let mut keep = vec![false; area.len()];
    for (label, &a) in area.iter().enumerate().skip(1).filter(|(_, a)| **a > 0) {
        let label = label as u16;
        let (c, min) = if label >= 1000 {
            ((label - 1000) as u8, cfg.min_stuff_area)
        } else {
            let v = &votes[label as usize - 1];
            ((0..6).max_by_key(|&c| (v[c], c)).expect("six classes") as u8, cfg.min_thing_area)
        };
        if a >= min {
            segments.push(Segment { label, class: c, area: a });
            keep[label as usize] = true;
        }
    }
    for l in labels.iter_mut() {
        if !keep[*l as usize] {
            *l = 0;
        }
    }
    Segmentation { width: h.width as u32, height: h.height as u32, labels, segments }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 40×30 image: ground below row 20, sky above; two boxes whose pixels point (through
    /// their offsets) at centres (10, 10) and (30, 10), with heatmap peaks there.
    fn heads() -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let (w, h) = (40usize, 30usize);
        let n = w * h;
        let mut sem = vec![0f32; 6 * n];
        let mut ctr = vec![0f32; n];
        let mut off = vec![0f32; 2 * n];
        for y in 0..h {
            for x in 0..w {
                let p = y * w + x;
                let in_box = |cx: usize| y >= 5 && y <= 15 && x + 5 >= cx && x <= cx + 5;
                let (c, centre) = if in_box(10) {
                    (class::BOX, Some((10.0, 10.0)))
                } else if in_box(30) {
                    (class::SPHERE, Some((30.0, 10.0)))
                } else if y >= 20 {
                    (class::GROUND, None)
                } else {
                    (class::NONE, None)
                };
                sem[c as usize * n + p] = 5.0;
                if let Some((cx, cy)) = centre {
                    off[p] = cy - y as f32;
                    off[n + p] = cx - x as f32;
                }
                for (cx, cy) in [(10.0f32, 10.0f32), (30.0, 10.0)] {
                    let d2 = (x as f32 - cx).powi(2) + (y as f32 - cy).powi(2);
                    ctr[p] = ctr[p].max((-d2 / 8.0).exp());
                }
            }
        }
        (sem, ctr, off)
    }

    #[test]
    fn centres_are_the_heatmap_peaks() {
        let (sem, ctr, off) = heads();
        let h = Heads { width: 40, height: 30, semantic: &sem, center: &ctr, offset: &off };
        let c = centers(&h, &PostConfig::default());
        assert_eq!(c.iter().map(|c| (c.0, c.1)).collect::<Vec<_>>(), [(10, 10), (30, 10)]);
        let one = centers(&h, &PostConfig { top_k: 1, ..Default::default() });
        assert_eq!(one.len(), 1);
    }

    #[test]
    fn offsets_group_pixels_into_instances_and_stuff_merges() {
        let (sem, ctr, off) = heads();
        let h = Heads { width: 40, height: 30, semantic: &sem, center: &ctr, offset: &off };
        let s = panoptic(&h, &PostConfig::default());
        let at = |x: usize, y: usize| s.labels[y * 40 + x];
        assert_eq!(at(10, 10), 1);
        assert_eq!(at(6, 14), 1, "every pixel of the box votes for its centre");
        assert_eq!(at(30, 10), 2);
        assert_eq!(at(0, 25), stuff_label(class::GROUND));
        assert_eq!(at(0, 0), 0, "sky is unlabelled");
        let classes: Vec<_> = s.segments.iter().map(|g| (g.label, g.class, g.area)).collect();
        assert_eq!(classes, [(1, class::BOX, 121), (2, class::SPHERE, 121), (1001, class::GROUND, 400)]);
    }

    #[test]
    fn thing_pixels_without_centres_are_dropped() {
        let (sem, _, off) = heads();
        let ctr = vec![0f32; 1200];
        let h = Heads { width: 40, height: 30, semantic: &sem, center: &ctr, offset: &off };
        let s = panoptic(&h, &PostConfig::default());
        assert_eq!(s.segments.len(), 1);
        assert_eq!(s.labels[10 * 40 + 10], 0);
    }
}
