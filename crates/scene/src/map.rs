//! A top-down map of a scene, for authoring: the robot at its start and the corridor it
//! drives, every obstacle's footprint at t = 0 with its name and its motion over the run,
//! and the spread of the scene's distributions drawn as the faint footprints of further
//! draws of the same file.

use crate::{Scene, Shape};
use plotters::prelude::*;

/// Footprint outline (ground plane, m) of obstacle `i` of `scene` at time `t`.
fn footprint(scene: &Scene, i: usize, t: f64) -> Vec<(f64, f64)> {
    let o = &scene.obstacles[i];
    let [x, y] = o.position_at(t);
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

/// The map as an SVG document. `draws` are further draws of the same file (other seeds):
/// their footprints are drawn faintly, so a distribution shows as the area it covers.
pub fn map_svg(scene: &Scene, draws: &[Scene]) -> String {
    let r = &scene.robot;
    let drive = r.speed * scene.duration_s;
    let hw = scene.corridor_half_width();
    // The drawn area: the corridor and every footprint of every draw, with a margin.
    let mut pts: Vec<(f64, f64)> =
        vec![(r.start[0] - r.size[0], r.start[1] - hw), (r.start[0] + drive, r.start[1] + hw)];
    for s in std::iter::once(scene).chain(draws) {
        for i in 0..s.obstacles.len() {
            for t in [0.0, s.duration_s] {
                pts.extend(footprint(s, i, t));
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
        // The corridor the robot sweeps at cruise speed over the whole run.
        let corridor = [(r.start[0], r.start[1] - hw), (r.start[0] + drive, r.start[1] + hw)];
        let _ = chart.draw_series([Rectangle::new(corridor, RGBColor(230, 236, 245).filled())]);
        let body = [
            (r.start[0] - r.size[0] / 2.0, r.start[1] - r.size[1] / 2.0),
            (r.start[0] + r.size[0] / 2.0, r.start[1] + r.size[1] / 2.0),
        ];
        let _ = chart.draw_series([Rectangle::new(body, BLUE.filled())]);
        let _ = chart.draw_series([Text::new("robot", (r.start[0], r.start[1] + hw + 0.2), ("sans-serif", 12))]);
        for s in draws {
            for i in 0..s.obstacles.len() {
                let _ = chart.draw_series([Polygon::new(footprint(s, i, 0.0), RED.mix(0.08))]);
            }
        }
        for (i, o) in scene.obstacles.iter().enumerate() {
            if o.is_moving() {
                let steps = (scene.duration_s / 0.1).ceil() as usize;
                let path: Vec<(f64, f64)> =
                    (0..=steps).map(|k| o.position_at(k as f64 * 0.1)).map(|[x, y]| (x, y)).collect();
                let _ = chart.draw_series([PathElement::new(path, RED.mix(0.6).stroke_width(2))]);
                let end = footprint(scene, i, scene.duration_s);
                let _ = chart.draw_series([Polygon::new(end, RED.mix(0.25))]);
            }
            let _ = chart.draw_series([Polygon::new(footprint(scene, i, 0.0), RED.mix(0.7))]);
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
        // 1 corridor + 1 robot body (rectangles); 2 obstacles, 8 draws of both, 1 end footprint
        // (polygons); 1 path.
        assert_eq!(svg.matches("<rect").count() - 1, 2, "the background is a rect too");
        assert_eq!(svg.matches("<polygon").count(), 2 + 8 * 2 + 1);
        assert!(svg.matches("<polyline").count() >= 1);
        // The drawn x range covers the farthest draw of the box (up to 9 m + its half diagonal).
        let far = draws.iter().map(|s| s.obstacles[0].at[0]).fold(0.0, f64::max);
        assert!(far > 5.0 && far <= 9.0);
    }
}
