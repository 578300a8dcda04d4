//! The robot's route: a polyline from `robot.start` through `robot.route`'s points, continued
//! straight beyond its last point (and behind its start); without points, the straight line
//! along +X. Positions along it are arc lengths `s` from the start (m), offsets beside it
//! lateral distances, positive to the left (m). The one geometry of "the path": the robot
//! steers along it, the corridor, the in-path tests and the map follow it.

/// A route (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    points: Vec<[f64; 2]>,
    /// Arc length at each point.
    cum: Vec<f64>,
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// z of the cross product: positive when `b` lies to the left of `a`.
fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

impl Route {
    /// The route from `start` through `points` (consecutive repeats dropped); +X from `start`
    /// without any.
    pub fn new(start: [f64; 2], points: &[[f64; 2]]) -> Route {
        let mut all = vec![start];
        for &p in points {
            if p != all[all.len() - 1] {
                all.push(p);
            }
        }
        if all.len() == 1 {
            all.push([start[0] + 1.0, start[1]]);
        }
        let mut cum = vec![0.0];
        for w in all.windows(2) {
            let d = sub(w[1], w[0]);
            cum.push(cum[cum.len() - 1] + d[0].hypot(d[1]));
        }
        Route { points: all, cum }
    }

    /// Unit direction of segment `i`.
    fn direction(&self, i: usize) -> [f64; 2] {
        let d = sub(self.points[i + 1], self.points[i]);
        let n = d[0].hypot(d[1]);
        [d[0] / n, d[1] / n]
    }

    /// The point at arc length `s` and the unit tangent there (beyond either end: on the
    /// straight continuation).
    pub fn at(&self, s: f64) -> ([f64; 2], [f64; 2]) {
        let last = self.points.len() - 2;
        let i = (0..=last).find(|&i| s <= self.cum[i + 1]).unwrap_or(last);
        let u = self.direction(i);
        let t = s - self.cum[i];
        ([self.points[i][0] + u[0] * t, self.points[i][1] + u[1] * t], u)
    }

    /// Where `p` lies relative to the route: the arc length of its nearest point and its
    /// signed lateral offset (left positive).
    pub fn project(&self, p: [f64; 2]) -> (f64, f64) {
        let last = self.points.len() - 2;
        // (distance, arc length, how far beside its leg, signed offset)
        let mut best = (f64::INFINITY, 0.0, 0.0, 0.0);
        for i in 0..=last {
            let (a, u) = (self.points[i], self.direction(i));
            let len = self.cum[i + 1] - self.cum[i];
            let along = dot(sub(p, a), u);
            // The first segment reaches back behind the start, the last on beyond its end.
            let t =
                along.clamp(if i == 0 { f64::NEG_INFINITY } else { 0.0 }, if i == last { f64::INFINITY } else { len });
            let foot = [a[0] + u[0] * t, a[1] + u[1] * t];
            let off = sub(p, foot);
            let dist = off[0].hypot(off[1]);
            // Nearest to a corner (two legs as near): the leg it lies beside, not the one it
            // lies straight beyond, says which side it is on.
            let side = cross(u, off);
            let nearer = dist < best.0 - 1e-12;
            let as_near_more_beside = (dist - best.0).abs() <= 1e-12 && side.abs() > best.2;
            if nearer || as_near_more_beside {
                best = (dist, self.cum[i] + t, side.abs(), side.signum() * dist);
            }
        }
        (best.1, best.3)
    }

    /// The unit heading the robot starts with: along the route's first segment.
    pub fn start_heading(&self) -> [f64; 2] {
        self.direction(0)
    }

    /// The route's points, its start first (for drawing).
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// Pure pursuit: the curvature (1/m, left positive) that takes a robot at `position`
    /// heading `heading` (unit) onto the route's point `lookahead` m along from its own
    /// nearest point.
    pub fn pursuit_curvature(&self, position: [f64; 2], heading: [f64; 2], lookahead: f64) -> f64 {
        let (s, _) = self.project(position);
        let (target, _) = self.at(s + lookahead);
        let to = sub(target, position);
        let d = to[0].hypot(to[1]);
        if d < 1e-9 {
            return 0.0;
        }
        // 2·sin(α)/L, α the angle from the heading to the target.
        2.0 * cross(heading, to) / (d * d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_straight_route_is_x_and_y_from_the_start() {
        let r = Route::new([2.0, 1.0], &[]);
        assert_eq!(r.project([7.5, 1.25]), (5.5, 0.25));
        assert_eq!(r.project([-1.0, 0.0]), (-3.0, -1.0), "behind the start: on the line's continuation");
        assert_eq!(r.at(3.0), ([5.0, 1.0], [1.0, 0.0]));
        assert_eq!(r.start_heading(), [1.0, 0.0]);
        assert_eq!(r.pursuit_curvature([4.0, 1.0], [1.0, 0.0], 3.0), 0.0, "on the line, heading along it");
    }

    #[test]
    fn a_corner_projects_onto_either_leg_and_continues_beyond_the_end() {
        // 10 m along +X, then 10 m to +Y (a left turn), then on along +Y.
        let r = Route::new([0.0, 0.0], &[[10.0, 0.0], [10.0, 10.0]]);
        assert_eq!(r.project([5.0, -1.0]), (5.0, -1.0));
        let (s, d) = r.project([11.0, 4.0]);
        assert!((s - 14.0).abs() < 1e-12 && (d + 1.0).abs() < 1e-12, "right of the second leg: {s} {d}");
        let (s, d) = r.project([9.0, 30.0]);
        assert!((s - 40.0).abs() < 1e-12 && (d - 1.0).abs() < 1e-12, "beyond the end, left of it: {s} {d}");
        // Straight on beyond the corner: right of the second leg, 6 m from the corner.
        assert_eq!(r.project([16.0, 0.0]), (10.0, -6.0));
        // Off the outside of the corner diagonally: as far from it as it is.
        let (s, d) = r.project([13.0, -4.0]);
        assert!((s - 10.0).abs() < 1e-12 && (d + 5.0).abs() < 1e-12, "{s} {d}");
        let (p, u) = r.at(25.0);
        assert_eq!((p, u), ([10.0, 15.0], [0.0, 1.0]));
        // Approaching the corner, the pursuit target lies to the left: a left turn.
        assert!(r.pursuit_curvature([8.0, 0.0], [1.0, 0.0], 4.0) > 0.0);
        // Off to the right of a straight leg, heading along it: steer left, back onto it.
        assert!(r.pursuit_curvature([5.0, -1.0], [1.0, 0.0], 3.0) > 0.0);
        assert!(r.pursuit_curvature([5.0, 1.0], [1.0, 0.0], 3.0) < 0.0);
    }

    #[test]
    fn repeated_points_are_one() {
        let r = Route::new([0.0, 0.0], &[[0.0, 0.0], [5.0, 0.0], [5.0, 0.0]]);
        assert_eq!(r.points(), &[[0.0, 0.0], [5.0, 0.0]]);
    }
}
