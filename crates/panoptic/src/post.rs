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

/// Label of the stuff segment of class `c` (things use 1, 2, … in centre order).
pub fn stuff_label(c: u8) -> u16 {
    1000 + c as u16
}

/// Network outputs for one image, planar, at `width × height`.
pub struct Heads<'a> {
    pub width: usize,
    pub height: usize,
    /// `channels × height × width` logits.
    pub semantic: &'a [f32],
    /// What the semantic channels mean.
    pub classes: class::Classes,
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
                // s < n_in − 0.5 at the last output index: floor(s) is a source index.
                let i0 = s as usize;
                (i0, (i0 + 1).min(n_in - 1), s - i0 as f32)
            })
            .collect()
    };
    let (xs, ys) = (taps(w, sw), taps(h, sh));
    // Every value is written below: a reused `dst` is resized, not cleared first.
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
    // Argmax over the channel planes, a plane at a time (the first of equal logits wins),
    // then each pixel's channel as the class it means.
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
    if h.classes != class::Classes::Parallax {
        let of: Vec<u8> = (0..h.semantic.len() / n).map(|c| h.classes.class_of(c)).collect();
        semantic.iter_mut().for_each(|s| *s = of[*s as usize]);
    }
    let centres = centers(h, cfg);
    let mut labels = vec![0u16; n];
    // Thing pixels vote, through their offsets, for the nearest centre (the first of equals).
    let mut votes = vec![[0u32; class::COUNT]; centres.len()];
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
            if class::is_thing(c) {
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
            ((0..class::COUNT).max_by_key(|&c| (v[c], c)).expect("classes") as u8, cfg.min_thing_area)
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

    /// The heads of a `w × h` input from their planes (the parallax class table, a centre heatmap).
    fn planes<'a>(w: usize, h: usize, semantic: &'a [f32], center: &'a [f32], offset: &'a [f32]) -> Heads<'a> {
        Heads { width: w, height: h, semantic, classes: Default::default(), center, center_logits: false, offset }
    }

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
                let in_box = |cx: usize| (5..=15).contains(&y) && x + 5 >= cx && x <= cx + 5;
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
        let probabilities = planes(40, 30, &sem, &ctr, &off);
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

    /// A `w × h` heatmap of zeros with `spikes` `(x, y, value)` (probabilities).
    fn heatmap(w: usize, h: usize, spikes: &[(usize, usize, f32)]) -> Vec<f32> {
        let mut c = vec![0f32; w * h];
        for &(x, y, v) in spikes {
            c[y * w + x] = v;
        }
        c
    }

    /// The centres `centers` finds in `center` (40 × 30, probabilities), as `(x, y)`.
    fn peaks(center: &[f32]) -> Vec<(usize, usize)> {
        let h = planes(40, 30, &[], center, &[]);
        centers(&h, &PostConfig::default()).into_iter().map(|(x, y, _)| (x, y)).collect()
    }

    #[test]
    fn the_nms_window_is_the_kernel_wide_and_clipped_at_the_image_sides() {
        // 11 × 11: a larger value 4 px away suppresses a peak, 6 px away does not.
        assert_eq!(peaks(&heatmap(40, 30, &[(10, 10, 0.8), (14, 10, 0.9)])), [(14, 10)]);
        assert_eq!(peaks(&heatmap(40, 30, &[(10, 10, 0.8), (16, 10, 0.9)])), [(16, 10), (10, 10)]);
        // The same down the columns, and from the image's top-left corner.
        assert_eq!(peaks(&heatmap(40, 30, &[(10, 0, 0.8), (10, 3, 0.9)])), [(10, 3)]);
        assert_eq!(peaks(&heatmap(40, 30, &[(0, 10, 0.8), (3, 10, 0.9)])), [(3, 10)]);
        // The window stops at the row's end and the image's bottom: a larger value at the start
        // of the next row, or on a row's far side, is not a neighbour.
        assert_eq!(peaks(&heatmap(40, 30, &[(39, 10, 0.9), (0, 11, 0.95)])), [(0, 11), (39, 10)]);
        assert_eq!(peaks(&heatmap(40, 30, &[(10, 10, 0.8), (38, 9, 0.9)])), [(38, 9), (10, 10)]);
        assert_eq!(peaks(&heatmap(40, 30, &[(20, 29, 0.8), (39, 28, 0.9)])), [(39, 28), (20, 29)]);
        // The threshold is inclusive.
        assert_eq!(peaks(&heatmap(40, 30, &[(5, 5, 0.3)])), [(5, 5)]);
    }

    /// Heads of a 40 × 30 image whose pixels are all `class` (logit 5), with centres at
    /// `centres` and every pixel's offset from `offset(x, y)`.
    fn grouped(class: u8, centres: &[(usize, usize)], offset: impl Fn(usize, usize) -> (f32, f32)) -> Segmentation {
        let (w, h) = (40usize, 30usize);
        let n = w * h;
        let mut sem = vec![0f32; 6 * n];
        sem[class as usize * n..][..n].fill(5.0);
        let spikes: Vec<_> = centres.iter().enumerate().map(|(k, &(x, y))| (x, y, 0.9 - 0.1 * k as f32)).collect();
        let ctr = heatmap(w, h, &spikes);
        let mut off = vec![0f32; 2 * n];
        for (p, o) in off[..n].iter_mut().enumerate() {
            *o = offset(p % w, p / w).0;
        }
        for (p, o) in off[n..].iter_mut().enumerate() {
            *o = offset(p % w, p / w).1;
        }
        let heads = planes(w, h, &sem, &ctr, &off);
        panoptic(&heads, &PostConfig { min_thing_area: 1, ..Default::default() })
    }

    #[test]
    fn each_pixel_joins_the_centre_nearest_to_where_its_offset_points() {
        // Centres (10, 5) and (30, 5). Pixel (5, 5) points 5 px right, to the first; every
        // pixel at x ≥ 20 points to the second, across the first's side of the image too.
        let s = grouped(class::BOX, &[(10, 5), (30, 5)], |x, y| {
            let to = if x >= 20 || (x < 5 && y == 20) { 30.0 } else { 10.0 };
            (5.0 - y as f32, to - x as f32)
        });
        let at = |x: usize, y: usize| s.labels[y * 40 + x];
        assert_eq!((at(5, 5), at(25, 5), at(21, 25)), (1, 2, 2));
        assert_eq!(at(2, 20), 2, "the offset, not the pixel's own place, decides");
        // Centres one above the other: the vertical distance decides.
        let s = grouped(class::BOX, &[(10, 5), (10, 25)], |x, y| {
            let to = if y >= 15 { 25.0 } else { 5.0 };
            (to - y as f32, 10.0 - x as f32)
        });
        assert_eq!((s.labels[3 * 40 + 10], s.labels[27 * 40 + 10], s.labels[16 * 40 + 30]), (1, 2, 2));
        // Halfway between two centres: the first.
        let s = grouped(class::BOX, &[(10, 5), (30, 5)], |x, y| (5.0 - y as f32, 20.0 - x as f32));
        assert!(s.labels.iter().all(|&l| l == 1), "ties go to the stronger centre");
    }

    #[test]
    fn an_instance_takes_the_majority_class_and_stuff_its_own_class() {
        // One instance: 30 sphere pixels in a box of 1,120; the last two rows a wall (stuff).
        let (w, h) = (40usize, 30usize);
        let n = w * h;
        let mut sem = vec![0f32; 6 * n];
        for p in 0..n {
            let c = if p < 30 {
                class::SPHERE
            } else if p >= n - 80 {
                class::WALL
            } else {
                class::BOX
            };
            sem[c as usize * n + p] = 5.0;
        }
        let ctr = heatmap(w, h, &[(20, 15, 0.9)]);
        let off = vec![0f32; 2 * n];
        let heads = planes(w, h, &sem, &ctr, &off);
        let s = panoptic(&heads, &PostConfig::default());
        let classes: Vec<_> = s.segments.iter().map(|g| (g.label, g.class, g.area)).collect();
        assert_eq!(classes, [(1, class::BOX, 1120), (stuff_label(class::WALL), class::WALL, 80)]);
    }

    #[test]
    fn equal_logits_give_the_first_class() {
        let n = 40 * 30;
        let mut sem = vec![0f32; 6 * n];
        sem[class::GROUND as usize * n..][..n].fill(2.0);
        sem[class::WALL as usize * n..][..n].fill(2.0);
        let (ctr, off) = (vec![0f32; n], vec![0f32; 2 * n]);
        let heads = planes(40, 30, &sem, &ctr, &off);
        let s = panoptic(&heads, &PostConfig::default());
        assert_eq!(s.segments.iter().map(|g| g.class).collect::<Vec<_>>(), [class::GROUND]);
    }

    #[test]
    fn centres_are_the_heatmap_peaks() {
        let (sem, ctr, off) = heads();
        let h = planes(40, 30, &sem, &ctr, &off);
        let c = centers(&h, &PostConfig::default());
        assert_eq!(c.iter().map(|c| (c.0, c.1)).collect::<Vec<_>>(), [(10, 10), (30, 10)]);
        let one = centers(&h, &PostConfig { top_k: 1, ..Default::default() });
        assert_eq!(one.len(), 1);
    }

    #[test]
    fn offsets_group_pixels_into_instances_and_stuff_merges() {
        let (sem, ctr, off) = heads();
        let h = planes(40, 30, &sem, &ctr, &off);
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
        let h = planes(40, 30, &sem, &ctr, &off);
        let s = panoptic(&h, &PostConfig::default());
        assert_eq!(s.segments.len(), 1);
        assert_eq!(s.labels[10 * 40 + 10], 0);
    }
}
