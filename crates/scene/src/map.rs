//! A top-down map of a scene, for authoring: the robot at its start and the corridor it
//! drives, every obstacle's footprint at t = 0 with its name and its motion over the run
//! (with its triggers fired as planned, a tick every second and the robot's front then),
//! and the spread of the scene's distributions drawn as the faint footprints of further
//! draws of the same file.

use crate::route::Route;
use crate::{RobotView, Scene, Shape};
use plotters::prelude::*;

/// Sampling step of the planned motion (s).
const STEP_S: f64 = 0.05;

/// Where obstacle `i` of `scene` will be every [`STEP_S`] over the run, as planned: its
/// triggers fired for a robot that drives on along its route at its cruise speed and never
/// brakes. (A run's robot slows down, so its triggers may fire later than drawn.)
pub fn planned(scene: &Scene, i: usize) -> Vec<(f64, [f64; 2])> {
    let (o, route) = (&scene.obstacles[i], scene.route());
    let mut schedule = o.initial_schedule();
    let steps = (scene.duration_s / STEP_S).round() as usize;
    (0..=steps)
        .map(|k| {
            let t = k as f64 * STEP_S;
            schedule = o.advance_schedule(schedule, t, &planned_robot(scene, &route, t));
            (t, o.position_on(schedule, t))
        })
        .collect()
}

/// The robot at time `t` as planned: on its route, `speed · t` along, at cruise speed.
fn planned_robot(scene: &Scene, route: &Route, t: f64) -> RobotView {
    let r = &scene.robot;
    let (centre, heading) = route.at(r.speed * t);
    let half = r.size[0] / 2.0;
    let front = [centre[0] + heading[0] * half, centre[1] + heading[1] * half];
    RobotView { front, heading, speed: r.speed }
}

/// Footprint outline (ground plane, m) of obstacle `i` of `scene` with its centre at `[x, y]`.
fn footprint(scene: &Scene, i: usize, [x, y]: [f64; 2]) -> Vec<(f64, f64)> {
    let o = &scene.obstacles[i];
    let he = o.geometry().half_extents();
    match o.geometry() {
        Shape::Sphere { .. } | Shape::Cylinder { .. } | Shape::Capsule { .. } => (0..24)
            .map(|k| {
                let a = k as f64 / 24.0 * std::f64::consts::TAU;
                (x + he[0] * a.cos(), y + he[0] * a.sin())
            })
            .collect(),
        Shape::Box { .. } | Shape::Wall { .. } | Shape::Mesh { .. } => {
            let (s, c) = o.yaw_deg.to_radians().sin_cos();
            [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                .map(|(u, v): (f64, f64)| (x + c * u * he[0] - s * v * he[1], y + s * u * he[0] + c * v * he[1]))
                .to_vec()
        }
    }
}

/// Points along the route every 0.25 m over the distance the robot drives at cruise speed,
/// with the direction to their left: `(x, y, [left x, left y])`.
fn route_line(scene: &Scene) -> Vec<(f64, f64, [f64; 2])> {
    let route = scene.route();
    let drive = scene.robot.speed * scene.duration_s;
    let n = (drive / 0.25).ceil().max(1.0) as usize;
    (0..=n)
        .map(|k| {
            let ([x, y], [ux, uy]) = route.at(drive * k as f64 / n as f64);
            (x, y, [-uy, ux])
        })
        .collect()
}

/// The corridor's outline along the route: its left edge out, its right edge back.
fn corridor(scene: &Scene) -> Vec<(f64, f64)> {
    let hw = scene.corridor_half_width();
    let line = route_line(scene);
    let left = line.iter().map(|&(x, y, [lx, ly])| (x + hw * lx, y + hw * ly));
    let right = line.iter().rev().map(|&(x, y, [lx, ly])| (x - hw * lx, y - hw * ly));
    left.chain(right).collect()
}

/// The map as an SVG document. `draws` are further draws of the same file (other seeds):
/// their footprints are drawn faintly, so a distribution shows as the area it covers.
pub fn map_svg(scene: &Scene, draws: &[Scene]) -> String {
    let (r, route) = (&scene.robot, scene.route());
    let hw = scene.corridor_half_width();
    // The drawn area: the corridor and every footprint of every draw, with a margin.
    let mut pts: Vec<(f64, f64)> = corridor(scene);
    pts.push((r.start[0] - r.size[0], r.start[1]));
    for s in std::iter::once(scene).chain(draws) {
        for i in 0..s.obstacles.len() {
            let plan = planned(s, i);
            for (_, at) in [plan[0], plan[plan.len() - 1]] {
                pts.extend(footprint(s, i, at));
            }
        }
    }
    let (x0, x1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let (x0, x1, y0, y1) = (x0 - 1.0, x1 + 1.0, y0 - 1.0, y1 + 1.0);
    let width = 960u32;
    let height = ((width as f64 - 80.0) * (y1 - y0) / (x1 - x0) + 110.0).clamp(240.0, 960.0) as u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let caption = format!(
            "{}: top view at t = 0 ({} m/s for {} s; {} further draws shown faint)",
            scene.name,
            r.speed,
            scene.duration_s,
            draws.len()
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(caption, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            // World y (left) points up on the page: the robot drives to the right.
            .build_cartesian_2d(x0..x1, y0..y1)
            .expect("a non-empty area");
        let _ = chart.configure_mesh().x_desc("x (m)").y_desc("y (m), left of the robot").draw();
        // The corridor the robot sweeps along its route at cruise speed over the whole run.
        let _ = chart.draw_series([Polygon::new(corridor(scene), RGBColor(230, 236, 245).filled())]);
        if !r.route.is_empty() {
            let line: Vec<(f64, f64)> = route_line(scene).into_iter().map(|(x, y, _)| (x, y)).collect();
            let _ = chart.draw_series([PathElement::new(line, BLUE.mix(0.5).stroke_width(1))]);
        }
        let body = [
            (r.start[0] - r.size[0] / 2.0, r.start[1] - r.size[1] / 2.0),
            (r.start[0] + r.size[0] / 2.0, r.start[1] + r.size[1] / 2.0),
        ];
        let _ = chart.draw_series([Rectangle::new(body, BLUE.filled())]);
        let _ = chart.draw_series([Text::new("robot", (r.start[0], r.start[1] + hw + 0.2), ("sans-serif", 12))]);
        for s in draws {
            for i in 0..s.obstacles.len() {
                let _ =
                    chart.draw_series([Polygon::new(footprint(s, i, s.obstacles[i].start_position()), RED.mix(0.08))]);
            }
        }
        for (i, o) in scene.obstacles.iter().enumerate() {
            if o.is_moving() {
                let plan = planned(scene, i);
                let path: Vec<(f64, f64)> = plan.iter().map(|&(_, [x, y])| (x, y)).collect();
                let _ = chart.draw_series([PathElement::new(path, RED.mix(0.6).stroke_width(2))]);
                // Time ticks: where it is each whole second (and the robot's front then).
                let per_second = (1.0 / STEP_S).round() as usize;
                for &(t, [x, y]) in plan.iter().step_by(per_second).skip(1) {
                    let _ = chart.draw_series([Circle::new((x, y), 3, RED.filled())]);
                    let _ =
                        chart.draw_series([Text::new(format!("{t:.0} s"), (x + 0.15, y + 0.15), ("sans-serif", 10))]);
                    let [fx, fy] = planned_robot(scene, &route, t).front;
                    let _ = chart.draw_series([Circle::new((fx, fy), 2, BLUE.filled())]);
                }
                // A start trigger: when it fires as planned, where the robot's front is then.
                if o.start.is_some() {
                    let label = match plan.windows(2).find(|w| w[1].1 != w[0].1) {
                        Some(w) => {
                            let [fx, fy] = planned_robot(scene, &route, w[0].0).front;
                            let _ = chart.draw_series([Cross::new((fx, fy), 4, BLUE.stroke_width(2))]);
                            format!("starts at {:.2} s (planned)", w[0].0)
                        }
                        None => "its start trigger does not fire as planned".into(),
                    };
                    let [x, y] = o.start_position();
                    let he = o.geometry().half_extents();
                    let _ = chart.draw_series([Text::new(label, (x, y - he[1] - 0.3), ("sans-serif", 11))]);
                }
                let end = footprint(scene, i, plan[plan.len() - 1].1);
                let _ = chart.draw_series([Polygon::new(end, RED.mix(0.25))]);
            }
            let _ = chart.draw_series([Polygon::new(footprint(scene, i, o.start_position()), RED.mix(0.7))]);
            let [x, y] = o.at;
            let _ = chart.draw_series([Text::new(
                scene.obstacle_name(i),
                (x, y + o.geometry().half_extents()[1] + 0.2),
                ("sans-serif", 12),
            )]);
        }
        let _ = root.present();
    }
    svg
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn the_planned_motion_fires_its_triggers_for_a_robot_at_cruise() {
        // The robot's front starts at 0.3 m and drives 5 m/s: 8 m from the car's centre at
        // x = 20 once it has reached 12 m, at t = 2.34 s; the car moves from then on.
        let scene = Scene::from_str_named(
            "duration_s = 4\n[robot]\nspeed = 5\n[[obstacle]]\nshape = \"box\"\nsize = [4, 2, 1.5]\nat = [20, 0]\n\
             motion = { velocity = [2, 0] }\nstart = { robot_within_m = 8 }\n",
            Path::new("m.toml"),
        )
        .unwrap();
        assert!(map_svg(&scene, &[]).contains("starts at 2.35 s (planned)"));
        let plan = planned(&scene, 0);
        let moved = plan.iter().find(|(_, [x, _])| *x > 20.0).unwrap().0;
        assert!((moved - 2.4).abs() < 1e-9, "starts at 2.35 s, first moved at the next step: {moved}");
        let (t_end, [x_end, _]) = plan[plan.len() - 1];
        assert!((t_end - 4.0).abs() < 1e-9 && (x_end - (20.0 + 2.0 * (4.0 - 2.35))).abs() < 1e-9, "{x_end}");
    }

    #[test]
    fn the_map_draws_the_robot_corridor_obstacles_paths_and_draws() {
        let text = "name = \"m\"\nduration_s = 2\n[robot]\nspeed = 3\n\
                    [[obstacle]]\nname = \"crate\"\nshape = \"box\"\nsize = [1, 2, 1]\nat = [{ uniform = [5.0, 9.0] }, 0]\nyaw_deg = 30\n\
                    [[obstacle]]\nname = \"walker\"\nshape = \"cylinder\"\nradius = 0.3\nheight = 1.7\nat = [4, 3]\nmotion = { velocity = [0, -1] }\n";
        let scene = |seed: u64| {
            Scene::from_str_named(
                &text.replace("name = \"m\"", &format!("name = \"m\"\nseed = {seed}")),
                Path::new("m.toml"),
            )
            .unwrap()
        };
        let draws: Vec<Scene> = (1..=8).map(scene).collect();
        let svg = map_svg(&scene(0), &draws);
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        for label in ["robot", "crate", "walker", "m: top view at t = 0 (3 m/s for 2 s; 8 further draws shown faint)"] {
            assert!(svg.contains(label), "{label}");
        }
        // 1 robot body (a rectangle); the corridor, 2 obstacles, 8 draws of both, 1 end
        // footprint (polygons); 1 path.
        assert_eq!(svg.matches("<rect").count() - 1, 1, "the background is a rect too");
        assert_eq!(svg.matches("<polygon").count(), 1 + 2 + 8 * 2 + 1);
        assert!(svg.matches("<polyline").count() >= 1);
        // A tick a second along the path, the robot's front beside each (2 s: two of each).
        assert_eq!(svg.matches("<circle").count(), 4, "{svg}");
        assert!(svg.contains("\n1 s\n") && svg.contains("\n2 s\n"), "{svg}");
        // The drawn x range covers the farthest draw of the box (up to 9 m + its half diagonal).
        let far = draws.iter().map(|s| s.obstacles[0].at[0]).fold(0.0, f64::max);
        assert!(far > 5.0 && far <= 9.0);
    }
}
