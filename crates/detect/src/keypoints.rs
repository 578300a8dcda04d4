//! The paper's five keypoints of an object: centroid of its convex hull and the hull's
//! four extreme points (min x, max x, min y, max y).

use parallax_scene::KeypointMode;

/// Per-row horizontal extent of one segment's pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct RowSpans {
    /// First row with pixels.
    pub y0: i32,
    /// `(min x, max x)` per row from `y0`; rows without pixels hold `(i32::MAX, i32::MIN)`.
    pub spans: Vec<(i32, i32)>,
}

impl RowSpans {
    /// Extreme pixels of each row (the convex hull's candidate vertices).
    fn points(&self) -> Vec<(i32, i32)> {
        let mut pts = Vec::with_capacity(self.spans.len() * 2);
        for (k, &(a, b)) in self.spans.iter().enumerate() {
            if a <= b {
                let y = self.y0 + k as i32;
                pts.push((a, y));
                if b != a {
                    pts.push((b, y));
                }
            }
        }
        pts
    }
}

/// Convex hull of the pixels described by `spans`: Andrew's monotone chain over the row
/// extremes. No collinear points; it starts at the smallest `(x, y)` and turns with positive
/// cross products (clockwise as seen on screen, x right and y down). Fewer than three
/// points (a pixel, a one-row or one-column segment's ends) are returned as they are.
pub fn convex_hull(spans: &RowSpans) -> Vec<(i32, i32)> {
    let mut pts = spans.points();
    pts.sort_unstable();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (i32, i32), a: (i32, i32), b: (i32, i32)| {
        (a.0 - o.0) as i64 * (b.1 - o.1) as i64 - (a.1 - o.1) as i64 * (b.0 - o.0) as i64
    };
    let mut hull: Vec<(i32, i32)> = Vec::with_capacity(pts.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(i32, i32)>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Mean (x, y) of the integer pixel positions inside the convex polygon `hull`.
///
/// Each edge is walked once, widening its rows' extent, so the cost is O(rows + vertices).
pub fn hull_centroid(hull: &[(i32, i32)]) -> (f32, f32) {
    let (ymin, ymax) = hull.iter().fold((i32::MAX, i32::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let rows = (ymax - ymin + 1) as usize;
    let mut extent = vec![(f64::INFINITY, f64::NEG_INFINITY); rows];
    for i in 0..hull.len() {
        let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
        let (lo, hi) = if a.1 <= b.1 { (a, b) } else { (b, a) };
        if lo.1 == hi.1 {
            // A horizontal edge covers its whole span on its row.
            let e = &mut extent[(lo.1 - ymin) as usize];
            *e = (e.0.min(a.0.min(b.0) as f64), e.1.max(a.0.max(b.0) as f64));
            continue;
        }
        for y in lo.1..=hi.1 {
            let x = lo.0 as f64 + (y - lo.1) as f64 / (hi.1 - lo.1) as f64 * (hi.0 - lo.0) as f64;
            let e = &mut extent[(y - ymin) as usize];
            *e = (e.0.min(x), e.1.max(x));
        }
    }
    let (mut sx, mut sy, mut n) = (0f64, 0f64, 0f64);
    for (k, &(lo, hi)) in extent.iter().enumerate() {
        let (x0, x1) = ((lo - 1e-9).ceil(), (hi + 1e-9).floor());
        if x1 >= x0 {
            let count = x1 - x0 + 1.0;
            sx += (x0 + x1) / 2.0 * count;
            sy += (ymin + k as i32) as f64 * count;
            n += count;
        }
    }
    ((sx / n) as f32, (sy / n) as f32)
}

/// The hull's extreme points in [`parallax_types::KINDS`] order after the centroid: min x, max x, min y,
/// max y. Where several hull points tie, the middle one of the tied run is taken.
pub fn extremes(hull: &[(i32, i32)]) -> [(f32, f32); 4] {
    let pick = |key: &dyn Fn(&(i32, i32)) -> i32, best: i32, other: &dyn Fn(&(i32, i32)) -> i32| {
        let tied: Vec<i32> = hull.iter().filter(|p| key(p) == best).map(other).collect();
        let (lo, hi) = tied.iter().fold((i32::MAX, i32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        (best, (lo + hi) as f32 / 2.0)
    };
    let xs = |p: &(i32, i32)| p.0;
    let ys = |p: &(i32, i32)| p.1;
    let min_x = hull.iter().map(xs).min().unwrap_or(0);
    let max_x = hull.iter().map(xs).max().unwrap_or(0);
    let min_y = hull.iter().map(ys).min().unwrap_or(0);
    let max_y = hull.iter().map(ys).max().unwrap_or(0);
    let (a, ay) = pick(&xs, min_x, &ys);
    let (b, by) = pick(&xs, max_x, &ys);
    let (c, cx) = pick(&ys, min_y, &xs);
    let (d, dx) = pick(&ys, max_y, &xs);
    [(a as f32, ay), (b as f32, by), (cx, c as f32), (dx, d as f32)]
}

/// The five keypoints of a segment: `[centroid, min x, max x, min y, max y]`, as pixel
/// positions. In [`KeypointMode::Inset`] the four extremes are moved toward the centroid
/// until a `window × window` block around them lies inside the segment (`inside(x, y)`).
pub fn keypoints(
    spans: &RowSpans,
    mode: KeypointMode,
    window: u32,
    inside: impl Fn(i32, i32) -> bool,
) -> [(f32, f32); 5] {
    let hull = convex_hull(spans);
    let c = hull_centroid(&hull);
    let e = extremes(&hull);
    let mut out = [c, e[0], e[1], e[2], e[3]];
    if mode == KeypointMode::Inset {
        let h = (window / 2) as i32;
        for p in out.iter_mut().skip(1) {
            *p = inset(*p, c, h, &inside);
        }
    }
    out
}

/// Walks from `p` toward `c` one pixel at a time and returns the first position whose
/// `(2h+1)²` window has the most inside pixels: the first entirely inside the segment when
/// there is one.
fn inset(p: (f32, f32), c: (f32, f32), h: i32, inside: &impl Fn(i32, i32) -> bool) -> (f32, f32) {
    let (dx, dy) = (c.0 - p.0, c.1 - p.1);
    let steps = dx.abs().max(dy.abs()).ceil() as i32;
    (0..=steps.max(0))
        .map(|s| {
            let t = if steps == 0 { 0.0 } else { s as f32 / steps as f32 };
            let q = (p.0 + t * dx, p.1 + t * dy);
            let (qx, qy) = (q.0.round() as i32, q.1.round() as i32);
            let count = (qy - h..=qy + h).flat_map(|y| (qx - h..=qx + h).map(move |x| (x, y)));
            (q, count.filter(|&(x, y)| inside(x, y)).count())
        })
        .min_by_key(|&(_, count)| std::cmp::Reverse(count))
        .map_or(p, |(q, _)| q)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spans_of(pixels: &[(i32, i32)]) -> RowSpans {
        let y0 = pixels.iter().map(|p| p.1).min().unwrap();
        let y1 = pixels.iter().map(|p| p.1).max().unwrap();
        let mut spans = vec![(i32::MAX, i32::MIN); (y1 - y0 + 1) as usize];
        for &(x, y) in pixels {
            let s = &mut spans[(y - y0) as usize];
            *s = (s.0.min(x), s.1.max(x));
        }
        RowSpans { y0, spans }
    }

    fn rect(x0: i32, x1: i32, y0: i32, y1: i32) -> Vec<(i32, i32)> {
        (y0..=y1).flat_map(|y| (x0..=x1).map(move |x| (x, y))).collect()
    }

    #[test]
    fn rectangle_hull_centroid_and_extremes() {
        let s = spans_of(&rect(10, 29, 5, 14));
        let hull = convex_hull(&s);
        assert_eq!(hull, [(10, 5), (29, 5), (29, 14), (10, 14)], "from the smallest (x, y), clockwise on screen");
        assert_eq!(hull_centroid(&hull), (19.5, 9.5));
        assert_eq!(extremes(&hull), [(10.0, 9.5), (29.0, 9.5), (19.5, 5.0), (19.5, 14.0)]);
    }

    #[test]
    fn triangle_centroid_counts_hull_pixels() {
        // Right triangle with legs on x = 0 and y = 0: pixels (x, y) with x + y <= 10.
        let px: Vec<_> = (0..=10).flat_map(|y| (0..=10 - y).map(move |x| (x, y))).collect();
        let s = spans_of(&px);
        let (cx, cy) = hull_centroid(&convex_hull(&s));
        let n = px.len() as f32;
        let mx = px.iter().map(|p| p.0 as f32).sum::<f32>() / n;
        let my = px.iter().map(|p| p.1 as f32).sum::<f32>() / n;
        assert!((cx - mx).abs() < 1e-5 && (cy - my).abs() < 1e-5, "({cx}, {cy}) vs ({mx}, {my})");
    }

    #[test]
    fn degenerate_segments_keep_their_points() {
        assert_eq!(convex_hull(&spans_of(&[(7, 3)])), [(7, 3)], "one pixel");
        assert_eq!(convex_hull(&spans_of(&[(7, 3), (7, 4), (7, 5)])), [(7, 3), (7, 5)], "a column: its two ends");
        assert_eq!(convex_hull(&spans_of(&rect(2, 9, 4, 4))), [(2, 4), (9, 4)], "a row: its two ends");
        assert_eq!(hull_centroid(&[(7, 3)]), (7.0, 3.0));
        assert_eq!(hull_centroid(&[(7, 3), (7, 5)]), (7.0, 4.0));
    }

    #[test]
    fn centroid_is_the_pixel_mean_anywhere_in_the_plane() {
        // A triangle with no edge on an axis, moved around (negative coordinates included:
        // the function takes any polygon, not only on-image ones).
        let tri: Vec<(i32, i32)> = (0..=12).flat_map(|y| (y / 2..=12 - y / 3).map(move |x| (x, y))).collect();
        for (dx, dy) in [(0, 0), (100, 50), (-40, -30)] {
            let px: Vec<_> = tri.iter().map(|&(x, y)| (x + dx, y + dy)).collect();
            let hull = convex_hull(&spans_of(&px));
            let inside: Vec<_> = px.iter().filter(|p| hull_contains(&hull, **p)).collect();
            assert_eq!(inside.len(), px.len(), "the segment is convex");
            let (cx, cy) = hull_centroid(&hull);
            let n = px.len() as f32;
            let (mx, my) =
                (px.iter().map(|p| p.0 as f32).sum::<f32>() / n, px.iter().map(|p| p.1 as f32).sum::<f32>() / n);
            assert!(
                (cx - mx).abs() < 1e-3 && (cy - my).abs() < 1e-3,
                "shift ({dx}, {dy}): ({cx}, {cy}) vs ({mx}, {my})"
            );
        }
    }

    /// Whether `p` lies inside or on the hull (positive cross products).
    fn hull_contains(hull: &[(i32, i32)], p: (i32, i32)) -> bool {
        (0..hull.len()).all(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
            (b.0 - a.0) as i64 * (p.1 - a.1) as i64 - (b.1 - a.1) as i64 * (p.0 - a.0) as i64 >= 0
        })
    }

    #[test]
    fn concave_shape_uses_hull_not_pixels() {
        // An L: the hull fills the notch, so the centroid moves into it.
        let mut px = rect(0, 9, 0, 2);
        px.extend(rect(0, 2, 3, 9));
        let s = spans_of(&px);
        let hull = convex_hull(&s);
        let (cx, cy) = hull_centroid(&hull);
        let pix_mean_x = px.iter().map(|p| p.0 as f32).sum::<f32>() / px.len() as f32;
        assert!(cx > pix_mean_x, "hull centroid {cx} should lie right of the pixel mean {pix_mean_x}");
        assert!((cx - cy).abs() < 1e-5, "symmetric about the diagonal");
    }

    #[test]
    fn inset_moves_extremes_until_window_fits() {
        let px = rect(10, 49, 10, 49);
        let s = spans_of(&px);
        let inside = |x: i32, y: i32| (10..=49).contains(&x) && (10..=49).contains(&y);
        let paper = keypoints(&s, KeypointMode::Paper, 7, inside);
        let inset = keypoints(&s, KeypointMode::Inset, 7, inside);
        assert_eq!(paper[1], (10.0, 29.5));
        assert_eq!(inset[1].0.round(), 13.0, "window half 3 fits from x = 13: {:?}", inset[1]);
        assert_eq!(inset[2].0.round(), 46.0);
        assert_eq!((inset[3].0, inset[3].1.round()), (29.5, 13.0), "min y moves down until the window fits");
        assert_eq!((inset[4].0, inset[4].1.round()), (29.5, 46.0));
        assert_eq!(inset[0], paper[0]);
    }

    #[test]
    fn inset_walks_diagonally_and_settles_where_most_of_the_window_fits() {
        // A right triangle: the min-y extreme is its top vertex, and the path to the centroid
        // runs diagonally; the first position whose 7 × 7 window lies inside is taken.
        let px: Vec<_> = (0..=40).flat_map(|y| (0..=y).map(move |x| (x + 10, y + 10))).collect();
        let s = spans_of(&px);
        let inside = |x: i32, y: i32| (10..=50).contains(&y) && (10..=y).contains(&x);
        let c = hull_centroid(&convex_hull(&s));
        let k = keypoints(&s, KeypointMode::Inset, 7, inside);
        let fits = |q: (f32, f32)| {
            let (qx, qy) = (q.0.round() as i32, q.1.round() as i32);
            (qy - 3..=qy + 3).all(|y| (qx - 3..=qx + 3).all(|x| inside(x, y)))
        };
        for (i, q) in k.iter().enumerate().skip(1) {
            assert!(fits(*q), "keypoint {i} at {q:?}");
            // On the segment from its paper position to the centroid, and no earlier step fits.
            let p = keypoints(&s, KeypointMode::Paper, 7, inside)[i];
            let (dx, dy) = (c.0 - p.0, c.1 - p.1);
            let steps = dx.abs().max(dy.abs()).ceil();
            let t = if dx.abs() >= dy.abs() { (q.0 - p.0) / dx } else { (q.1 - p.1) / dy };
            assert!(((q.0 - p.0) - t * dx).abs() < 1e-3 && ((q.1 - p.1) - t * dy).abs() < 1e-3, "keypoint {i}");
            let step = (t * steps).round() as i32;
            for s in 0..step {
                let u = s as f32 / steps;
                assert!(!fits((p.0 + u * dx, p.1 + u * dy)), "keypoint {i}: step {s} of {step} already fits");
            }
        }
        // A bar thinner than the window (3 rows, window 7): it fits nowhere, so the first
        // position with the most inside pixels (all three rows, 21) is taken.
        let bar = rect(10, 69, 20, 22);
        let inside = |x: i32, y: i32| (10..=69).contains(&x) && (20..=22).contains(&y);
        let k = keypoints(&spans_of(&bar), KeypointMode::Inset, 7, inside);
        assert_eq!((k[1].0.round(), k[2].0.round()), (13.0, 66.0), "{k:?}");
    }

    #[test]
    fn extremes_take_the_middle_of_tied_points() {
        // Hull of a right triangle: x = 0 is held by (0, 0) and (0, 10); y = 0 by (0, 0), (10, 0).
        let e = extremes(&[(0, 0), (10, 0), (0, 10)]);
        assert_eq!(e, [(0.0, 5.0), (10.0, 0.0), (5.0, 0.0), (0.0, 10.0)]);
    }
}
