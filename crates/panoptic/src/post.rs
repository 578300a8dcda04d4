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
    /// `height × width` centre heatmap: probabilities, or their logits when `center_logits`.
    pub center: &'a [f32],
    /// `center` holds logits (the heatmap before its sigmoid): thresholds apply as logits.
    pub center_logits: bool,
    /// `2 × height × width`: dy then dx, pixels from a pixel to its centre.
    pub offset: &'a [f32],
}

/// Bilinear resize of `channels` planes from `from = (w, h)` to `to = (w, h)` with half-pixel
/// centres (ONNX Resize `half_pixel`, PyTorch `align_corners=False`): output pixel `x` reads
/// the source at `(x + 0.5)·w_from/w_to − 0.5`, clamped to the image; rows likewise.
/// Panoptic-DeepLab predicts its heads at 1/4 of the input and upsamples them so; a model
/// that leaves that step to us ([`crate::LearnedSegmenter`]) gets it here, into `dst`.
pub fn resize_bilinear(src: &[f32], channels: usize, from: (usize, usize), to: (usize, usize), dst: &mut Vec<f32>) {
    let ((sw, sh), (w, h)) = (from, to);
    assert_eq!(src.len(), channels * sw * sh, "planes of {sw} x {sh}");
    // Per output index: the two source indices and the weight of the second.
    let taps = |n_out: usize, n_in: usize| -> Vec<(usize, usize, f32)> {
        (0..n_out)
            .map(|i| {
                let s = ((i as f32 + 0.5) * n_in as f32 / n_out as f32 - 0.5).max(0.0);
                let i0 = (s as usize).min(n_in - 1);
                (i0, (i0 + 1).min(n_in - 1), s - i0 as f32)
            })
            .collect()
    };
    let (xs, ys) = (taps(w, sw), taps(h, sh));
    // Every value is written below: a reused `dst` of the right length is not cleared first.
    dst.truncate(channels * w * h);
    dst.resize(channels * w * h, 0.0);
    // Per plane, rows first (on the few source rows), then columns: two contiguous rows blended.
    let mut wide = vec![0f32; sh * w];
    for (plane, out) in src.chunks_exact(sw * sh).zip(dst.chunks_exact_mut(w * h)) {
        for (src, wide) in plane.chunks_exact(sw).zip(wide.chunks_exact_mut(w)) {
            for (o, &(x0, x1, fx)) in wide.iter_mut().zip(&xs) {
                *o = src[x0] + fx * (src[x1] - src[x0]);
            }
        }
        for (&(y0, y1, fy), out) in ys.iter().zip(out.chunks_exact_mut(w)) {
            let (a, b) = (&wide[y0 * w..][..w], &wide[y1 * w..][..w]);
            for ((o, &a), &b) in out.iter_mut().zip(a).zip(b) {
                *o = a + fy * (b - a);
            }
        }
    }
}

/// Instance centres: local maxima of the heatmap over `kernel × kernel`, above the threshold,
/// strongest first, at most `top_k`. Returns `(x, y, score)`.
pub fn centers(h: &Heads, cfg: &PostConfig) -> Vec<(usize, usize, f32)> {
    let (w, ht, r) = (h.width, h.height, cfg.nms_kernel / 2);
    // The sigmoid is monotonic: a logit is a local maximum, or above logit(t), exactly when
    // its probability is.
    let t = cfg.center_threshold;
    let threshold = if h.center_logits { (t / (1.0 - t)).ln() } else { t };
    // Few pixels pass the threshold (the heatmap is a Gaussian bump per instance): each
    // candidate scans its own window, stopping at the first larger value.
    let mut found = Vec::new();
    for (y, row) in h.center.chunks_exact(w).enumerate().take(ht) {
        for (x, &v) in row.iter().enumerate() {
            if v < threshold {
                continue;
            }
            let (x0, x1) = (x.saturating_sub(r), (x + r).min(w - 1));
            let peak = (y.saturating_sub(r)..=(y + r).min(ht - 1))
                .all(|yy| h.center[yy * w + x0..=yy * w + x1].iter().all(|&u| u <= v));
            if peak {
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
    // Argmax over the class planes, a plane at a time (the first of equal logits wins).
    let mut semantic = vec![0u8; n];
    let mut best = h.semantic[..n].to_vec();
    for (c, plane) in h.semantic.chunks_exact(n).enumerate().skip(1) {
        for ((b, s), &v) in best.iter_mut().zip(semantic.iter_mut()).zip(plane) {
            if v > *b {
                *b = v;
                *s = c as u8;
            }
        }
    }
    let centres = centers(h, cfg);
    let mut labels = vec![0u16; n];
    // Thing pixels vote, through their offsets, for the nearest centre (the first of equals).
    let mut votes = vec![[0u32; 6]; centres.len()];
    let at: Vec<(f32, f32)> = centres.iter().map(|&(cx, cy, _)| (cx as f32, cy as f32)).collect();
    let (dy, dx) = h.offset.split_at(n);
    for (y, (((labels, semantic), dy), dx)) in labels
        .chunks_exact_mut(h.width)
        .zip(semantic.chunks_exact(h.width))
        .zip(dy.chunks_exact(h.width))
        .zip(dx.chunks_exact(h.width))
        .enumerate()
    {
        for (x, (((label, &c), &dy), &dx)) in labels.iter_mut().zip(semantic).zip(dy).zip(dx).enumerate() {
            if is_thing(c) {
                if at.is_empty() {
                    continue;
                }
                let (vx, vy) = (x as f32 + dx, y as f32 + dy);
                let (mut k, mut best) = (0, f32::INFINITY);
                for (i, &(cx, cy)) in at.iter().enumerate() {
                    let d = (cx - vx).powi(2) + (cy - vy).powi(2);
                    if d < best {
                        (k, best) = (i, d);
                    }
                }
                *label = k as u16 + 1;
                votes[k][c as usize] += 1;
            } else if c != class::NONE {
                *label = stuff_label(c);
            }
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
    fn bilinear_resize_uses_half_pixel_centres_and_clamps_at_the_border() {
        // One row [0, 8] to four pixels: sources at -0.25 (clamped to 0), 0.25, 0.75, 1.25 (clamped to 1).
        let mut out = Vec::new();
        resize_bilinear(&[0.0, 8.0], 1, (2, 1), (4, 1), &mut out);
        assert_eq!(out, [0.0, 2.0, 6.0, 8.0]);
        // Two planes of 2 × 2 to 4 × 4: rows like columns, each plane on its own.
        resize_bilinear(&[0.0, 0.0, 4.0, 4.0, 1.0, 1.0, 1.0, 1.0], 2, (2, 2), (4, 4), &mut out);
        let column: Vec<f32> = out[..16].chunks_exact(4).map(|r| r[3]).collect();
        assert_eq!(column, [0.0, 1.0, 3.0, 4.0]);
        assert!(out[..16].chunks_exact(4).all(|r| r.iter().all(|&v| v == r[0])), "constant along rows");
        assert!(out[16..].iter().all(|&v| v == 1.0));
        // Same size: the identity.
        resize_bilinear(&[1.0, 2.0, 3.0], 1, (3, 1), (3, 1), &mut out);
        assert_eq!(out, [1.0, 2.0, 3.0]);
    }

    #[test]
    fn centre_logits_give_the_centres_their_probabilities_give() {
        let (sem, ctr, off) = heads();
        let logits: Vec<f32> = ctr.iter().map(|&p| (p / (1.0 - p)).ln()).collect();
        let probabilities =
            Heads { width: 40, height: 30, semantic: &sem, center: &ctr, center_logits: false, offset: &off };
        let logit = Heads { center: &logits, center_logits: true, ..probabilities };
        let at = |c: Vec<(usize, usize, f32)>| c.into_iter().map(|(x, y, _)| (x, y)).collect::<Vec<_>>();
        let cfg = PostConfig::default();
        assert_eq!(at(centers(&logit, &cfg)), at(centers(&probabilities, &cfg)));
        // The threshold applies as a logit: a peak of probability 0.29 is not a centre, 0.31 is.
        for (p, found) in [(0.29f32, 0), (0.31, 1)] {
            let mut one = vec![f32::NEG_INFINITY; 1200];
            one[10 * 40 + 10] = (p / (1.0 - p)).ln();
            let h = Heads { center: &one, center_logits: true, ..probabilities };
            assert_eq!(centers(&h, &cfg).len(), found, "peak {p}");
        }
    }

    #[test]
    fn centres_are_the_heatmap_peaks() {
        let (sem, ctr, off) = heads();
        let h = Heads { width: 40, height: 30, semantic: &sem, center: &ctr, center_logits: false, offset: &off };
        let c = centers(&h, &PostConfig::default());
        assert_eq!(c.iter().map(|c| (c.0, c.1)).collect::<Vec<_>>(), [(10, 10), (30, 10)]);
        let one = centers(&h, &PostConfig { top_k: 1, ..Default::default() });
        assert_eq!(one.len(), 1);
    }

    #[test]
    fn offsets_group_pixels_into_instances_and_stuff_merges() {
        let (sem, ctr, off) = heads();
        let h = Heads { width: 40, height: 30, semantic: &sem, center: &ctr, center_logits: false, offset: &off };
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
        let h = Heads { width: 40, height: 30, semantic: &sem, center: &ctr, center_logits: false, offset: &off };
        let s = panoptic(&h, &PostConfig::default());
        assert_eq!(s.segments.len(), 1);
        assert_eq!(s.labels[10 * 40 + 10], 0);
    }
}
