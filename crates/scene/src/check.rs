//! Semantic checks of a parsed scene: each failure names the path of the offending value
//! (`obstacle[2].size[1]`), which [`crate::load`] turns into `file:line:col`.

use crate::{Expect, Material, Motion, Obstacle, Scene, ShapeKind, Trigger};

/// Fastest a scripted actor may move between waypoints (m/s); faster legs are typos.
const MAX_ACTOR_SPEED: f64 = 30.0;

/// Most grid points a terrain may have (a 500 m × 500 m patch at 0.25 m).
const MAX_TERRAIN_POINTS: usize = 4_000_000;

/// One step of a path to a value in the scene file (`obstacle[2].size`).
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Seg {
    Key(&'static str),
    Index(usize),
}

pub(crate) struct Invalid {
    pub path: Vec<Seg>,
    pub message: String,
}

impl Scene {
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        use Seg::{Index, Key};
        let bad = |path: Vec<Seg>, message: &str| Err(Invalid { path, message: message.to_owned() });
        let positive = |path: Vec<Seg>, v: f64| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { bad(path, "must be a finite number > 0") }
        };
        let finite = |path: Vec<Seg>, v: f64| {
            if v.is_finite() { Ok(()) } else { bad(path, "must be a finite number") }
        };

        positive(vec![Key("duration_s")], self.duration_s)?;
        positive(vec![Key("physics"), Key("gravity")], self.physics.gravity)?;
        if self.physics.rate_hz == 0 {
            return bad(vec![Key("physics"), Key("rate_hz")], "must be > 0");
        }
        let r = &self.robot;
        finite(vec![Key("robot"), Key("speed")], r.speed)?;
        if r.speed < 0.0 {
            return bad(vec![Key("robot"), Key("speed")], "must be >= 0 (the robot drives forward, along its route)");
        }
        for (i, v) in r.size.iter().enumerate() {
            positive(vec![Key("robot"), Key("size"), Index(i)], *v)?;
        }
        for (i, v) in r.start.iter().enumerate() {
            finite(vec![Key("robot"), Key("start"), Index(i)], *v)?;
        }
        positive(vec![Key("robot"), Key("mass")], r.mass)?;
        positive(vec![Key("robot"), Key("brake_friction")], r.brake_friction)?;
        positive(vec![Key("robot"), Key("lookahead_m")], r.lookahead_m)?;
        for (i, p) in r.route.iter().enumerate() {
            for (j, v) in p.iter().enumerate() {
                finite(vec![Key("robot"), Key("route"), Index(i), Index(j)], *v)?;
            }
        }

        let g = &self.rig;
        positive(vec![Key("rig"), Key("baseline")], g.baseline)?;
        match (g.focal_px, g.fov_deg) {
            (Some(_), Some(_)) => return bad(vec![Key("rig"), Key("fov_deg")], "give focal_px or fov_deg, not both"),
            (Some(f), None) => positive(vec![Key("rig"), Key("focal_px")], f)?,
            (None, Some(fov)) if !(fov > 1.0 && fov < 179.0) => {
                return bad(vec![Key("rig"), Key("fov_deg")], "must be between 1 and 179 degrees");
            }
            _ => {}
        }
        finite(vec![Key("rig"), Key("pitch_deg")], g.pitch_deg)?;
        finite(vec![Key("rig"), Key("mount_forward")], g.mount_forward)?;
        positive(vec![Key("rig"), Key("mount_height")], g.mount_height)?;
        if !(16..=4096).contains(&g.width) {
            return bad(vec![Key("rig"), Key("width")], "must be between 16 and 4096 pixels");
        }
        if !(16..=4096).contains(&g.height) {
            return bad(vec![Key("rig"), Key("height")], "must be between 16 and 4096 pixels");
        }
        if g.rate_hz == 0 || !self.physics.rate_hz.is_multiple_of(g.rate_hz) {
            return bad(
                vec![Key("rig"), Key("rate_hz")],
                &format!("must divide physics.rate_hz ({}) so frames fall on physics steps", self.physics.rate_hz),
            );
        }

        let d = &self.detector;
        positive(vec![Key("detector"), Key("threshold_m")], d.threshold_m)?;
        if !crate::valid_window(d.window) {
            let msg = format!("must be {}", crate::window_rule());
            return bad(vec![Key("detector"), Key("window")], &msg);
        }
        if d.max_disparity < 2 || d.max_disparity > 1024 {
            return bad(vec![Key("detector"), Key("max_disparity")], "must be between 2 and 1024");
        }
        if !(d.uniqueness > 0.0 && d.uniqueness <= 1.0) {
            return bad(vec![Key("detector"), Key("uniqueness")], "must be in (0, 1]");
        }
        if !(d.min_texture.is_finite() && d.min_texture >= 0.0) {
            return bad(vec![Key("detector"), Key("min_texture")], "must be a finite number >= 0");
        }
        if !(0.0..=1.0).contains(&d.unmeasured_area) {
            return bad(vec![Key("detector"), Key("unmeasured_area")], "must be a share of the image, 0 to 1");
        }
        let s = &self.sensor;
        if !(s.noise_sd.is_finite() && s.noise_sd >= 0.0) {
            return bad(vec![Key("sensor"), Key("noise_sd")], "must be a finite number >= 0");
        }
        positive(vec![Key("sensor"), Key("exposure")], s.exposure)?;
        finite(vec![Key("sensor"), Key("baseline_error_m")], s.baseline_error_m)?;
        if g.baseline + s.baseline_error_m <= 0.0 {
            return bad(vec![Key("sensor"), Key("baseline_error_m")], "leaves a true baseline <= 0");
        }
        if !(s.focal_error > -0.5 && s.focal_error < 0.5) {
            return bad(vec![Key("sensor"), Key("focal_error")], "must be between -0.5 and 0.5 (relative error)");
        }
        finite(vec![Key("sensor"), Key("vertical_misalignment_px")], s.vertical_misalignment_px)?;
        if !(0.0..1.0).contains(&s.frame_drop_rate) {
            return bad(vec![Key("sensor"), Key("frame_drop_rate")], "must be in [0, 1)");
        }
        let counts = s.distortion_model.counts();
        let what = counts.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(" or ");
        for (key, coefficients) in
            [("distortion", Some(&s.distortion)), ("calibrated_distortion", s.calibrated_distortion.as_ref())]
        {
            let Some(c) = coefficients else { continue };
            if !c.is_empty() && !counts.contains(&c.len()) {
                let model = serde_json::to_value(s.distortion_model).expect("a model name");
                let msg = format!("takes {what} coefficients for distortion_model = {model} (OpenCV's order), or none");
                return bad(vec![Key("sensor"), Key(key)], &msg);
            }
            for (i, v) in c.iter().enumerate() {
                if !(v.is_finite() && v.abs() <= 10.0) {
                    return bad(vec![Key("sensor"), Key(key), Index(i)], "must be a finite number within ±10");
                }
            }
        }
        for (i, v) in s.eye_rotation_deg.iter().enumerate() {
            if !(v.is_finite() && v.abs() <= 10.0) {
                return bad(
                    vec![Key("sensor"), Key("eye_rotation_deg"), Index(i)],
                    "must be within ±10 degrees (a stereo rig's eyes are nearly parallel)",
                );
            }
        }
        let period = g.frame_period_s();
        for (key, v) in [("readout_s", s.readout_s), ("shutter_s", s.shutter_s), ("eye_skew_s", s.eye_skew_s)] {
            if !(v.is_finite() && v >= 0.0 && v < period) {
                let msg = format!("must be >= 0 and shorter than the frame period ({period} s at rig.rate_hz)");
                return bad(vec![Key("sensor"), Key(key)], &msg);
            }
        }
        let seg = d.segmenter.as_str();
        if !(seg == "gt" || seg == "learned" || seg.ends_with(".onnx")) {
            return bad(
                vec![Key("detector"), Key("segmenter")],
                "must be \"learned\", \"gt\" or a path to a .onnx model",
            );
        }
        let c = &self.controller;
        if !(c.hold_s.is_finite() && c.hold_s >= 0.0) {
            return bad(vec![Key("controller"), Key("hold_s")], "must be a finite number >= 0");
        }
        if !(c.latency_s.is_finite() && c.latency_s >= 0.0) {
            return bad(vec![Key("controller"), Key("latency_s")], "must be a finite number >= 0");
        }
        if let Some(a) = c.decel {
            positive(vec![Key("controller"), Key("decel")], a)?;
        }
        for (table, timeout) in [("detector", d.timeout_s), ("controller", c.timeout_s)] {
            positive(vec![Key(table), Key("timeout_s")], timeout)?;
        }
        if !(c.margin_m.is_finite() && c.margin_m >= 0.0) {
            return bad(vec![Key("controller"), Key("margin_m")], "must be a finite number >= 0");
        }
        if !(c.corridor_margin.is_finite() && c.corridor_margin >= 0.0) {
            return bad(vec![Key("controller"), Key("corridor_margin")], "must be a finite number >= 0");
        }
        check_material(&self.ground.material, vec![Key("ground"), Key("material")])?;
        if let Some(t) = &self.ground.terrain {
            let at = |k: &'static str| vec![Key("ground"), Key("terrain"), Key(k)];
            if !(t.cell_m.is_finite() && (0.02..=2.0).contains(&t.cell_m)) {
                return bad(at("cell_m"), "must be between 0.02 and 2 m");
            }
            for (i, r) in t.ramps.iter().enumerate() {
                let at = |k: &'static str| vec![Key("ground"), Key("terrain"), Key("ramp"), Index(i), Key(k)];
                for (k, v) in [("from", r.from), ("to", r.to)] {
                    for (j, c) in v.iter().enumerate() {
                        let mut path = at(k);
                        path.push(Index(j));
                        finite(path, *c)?;
                    }
                }
                if r.from == r.to {
                    return bad(at("to"), "must differ from `from`: the slope runs from its foot to its crest");
                }
                if !(r.rise.is_finite() && r.rise.abs() <= 20.0) {
                    return bad(at("rise"), "must be a finite height within ±20 m");
                }
                for (k, v) in [("top_m", r.top_m), ("width_m", r.width_m), ("edge_m", r.edge_m)] {
                    if !(v.is_finite() && v >= 0.0) {
                        return bad(at(k), "must be a finite number >= 0");
                    }
                }
            }
            for (i, b) in t.bumps.iter().enumerate() {
                let at = |k: &'static str| vec![Key("ground"), Key("terrain"), Key("bump"), Index(i), Key(k)];
                for (j, c) in b.at.iter().enumerate() {
                    let mut path = at("at");
                    path.push(Index(j));
                    finite(path, *c)?;
                }
                positive(at("radius_m"), b.radius_m)?;
                if !(b.height.is_finite() && b.height.abs() <= 20.0) {
                    return bad(at("height"), "must be a finite height within ±20 m");
                }
            }
            let (lo, hi) = t.extent();
            let (nx, ny) = ((hi[0] - lo[0] + 1) as usize, (hi[1] - lo[1] + 1) as usize);
            if nx.saturating_mul(ny) > MAX_TERRAIN_POINTS {
                return bad(
                    at("cell_m"),
                    &format!(
                        "the features span {nx} × {ny} grid points (at most {MAX_TERRAIN_POINTS}): use a coarser cell_m or smaller features"
                    ),
                );
            }
        }
        let l = &self.light;
        finite(vec![Key("light"), Key("sun_azimuth_deg")], l.sun_azimuth_deg)?;
        if !(-90.0..=90.0).contains(&l.sun_elevation_deg) {
            return bad(vec![Key("light"), Key("sun_elevation_deg")], "must be between -90 and 90 degrees");
        }
        if !(0.0..=1.0).contains(&l.ambient) {
            return bad(vec![Key("light"), Key("ambient")], "must be in [0, 1]");
        }
        if !(0.0..=2.0).contains(&l.sun) {
            return bad(vec![Key("light"), Key("sun")], "must be in [0, 2]");
        }
        for (key, rgb) in [("sun_color", l.sun_color), ("sky_horizon", l.sky_horizon), ("sky_zenith", l.sky_zenith)] {
            if rgb.iter().any(|c| !(0.0..=1.0).contains(c)) {
                return bad(vec![Key("light"), Key(key)], "components must be in [0, 1]");
            }
        }
        if !(l.shadow_distance_m.is_finite() && (1.0..=1000.0).contains(&l.shadow_distance_m)) {
            return bad(vec![Key("light"), Key("shadow_distance_m")], "must be between 1 and 1000 m");
        }

        for (i, o) in self.obstacles.iter().enumerate() {
            let at = |k: &'static str| vec![Key("obstacle"), Index(i), Key(k)];
            let needs = |field: &'static str, present: bool, wanted: bool| -> Result<(), Invalid> {
                let kind = format!("{:?}", o.shape).to_lowercase();
                match (present, wanted) {
                    (false, true) => Err(Invalid {
                        path: vec![Key("obstacle"), Index(i)],
                        message: format!("shape \"{kind}\" needs `{field}`"),
                    }),
                    (true, false) => {
                        Err(Invalid { path: at(field), message: format!("shape \"{kind}\" has no `{field}`") })
                    }
                    _ => Ok(()),
                }
            };
            let boxy = matches!(o.shape, ShapeKind::Box | ShapeKind::Wall);
            let mesh = o.shape == ShapeKind::Mesh;
            needs("size", o.size.is_some(), boxy)?;
            needs("radius", o.radius.is_some(), !boxy && !mesh)?;
            needs("height", o.height.is_some(), matches!(o.shape, ShapeKind::Cylinder | ShapeKind::Capsule))?;
            needs("mesh", o.mesh.is_some(), mesh)?;
            if !mesh {
                needs("scale", o.scale.is_some(), false)?;
                needs("collider", o.collider.is_some(), false)?;
            }
            if let Some(s) = o.scale {
                positive(at("scale"), s)?;
            }
            if let Some(size) = o.size {
                for (j, v) in size.iter().enumerate() {
                    let mut p = at("size");
                    p.push(Index(j));
                    positive(p, *v)?;
                }
            }
            if let Some(r) = o.radius {
                positive(at("radius"), r)?;
            }
            if let Some(h) = o.height {
                positive(at("height"), h)?;
                if o.shape == ShapeKind::Capsule && h < 2.0 * o.radius.unwrap_or(0.0) {
                    return bad(at("height"), "a capsule's height includes both caps: must be >= 2 × radius");
                }
            }
            for (j, v) in o.at.iter().enumerate() {
                let mut p = at("at");
                p.push(Index(j));
                finite(p, *v)?;
            }
            finite(at("yaw_deg"), o.yaw_deg)?;
            if !(o.elevation.is_finite() && o.elevation >= 0.0) {
                return bad(at("elevation"), "must be a finite number >= 0 (obstacles sit on or above the ground)");
            }
            check_material(&o.material, at("material"))?;
            if self.robot_overlaps(o) {
                return bad(at("at"), "the robot starts inside this obstacle; move the obstacle or robot.start");
            }
            match &o.motion {
                Some(Motion::Waypoints { waypoints }) => {
                    let mut p = at("motion");
                    p.push(Key("waypoints"));
                    if waypoints.is_empty() {
                        return bad(p, "needs at least one [t, x, y] point");
                    }
                    if waypoints.iter().flatten().any(|v| !v.is_finite()) {
                        return bad(p, "must hold finite numbers");
                    }
                    if waypoints.windows(2).any(|w| w[1][0] < w[0][0]) {
                        return bad(p, "times must not decrease");
                    }
                    // Waypoint times run from the start trigger; known in advance only for a time.
                    let offset = match o.start {
                        None => Some(0.0),
                        Some(Trigger::TimeS(t)) => Some(t),
                        Some(_) => None,
                    };
                    if let Some(k) = offset.and_then(|t0| waypoints.iter().position(|w| t0 + w[0] > self.duration_s)) {
                        let msg = format!(
                            "point {k} (t = {} s) is never reached: the run ends at duration_s = {} s",
                            waypoints[k][0], self.duration_s
                        );
                        return bad(p, &msg);
                    }
                    for (k, w) in waypoints.windows(2).enumerate() {
                        let dist = (w[1][1] - w[0][1]).hypot(w[1][2] - w[0][2]);
                        let dt = w[1][0] - w[0][0];
                        if dist > 0.0 && dist > MAX_ACTOR_SPEED * dt {
                            let msg = format!(
                                "point {} cannot be reached from point {k}: {dist:.2} m in {dt} s is faster than {MAX_ACTOR_SPEED} m/s",
                                k + 1
                            );
                            return bad(p, &msg);
                        }
                    }
                }
                Some(Motion::Velocity { velocity }) if velocity.iter().any(|v| !v.is_finite()) => {
                    let mut p = at("motion");
                    p.push(Key("velocity"));
                    return bad(p, "must hold finite numbers");
                }
                Some(Motion::Velocity { .. }) | None => {}
            }
            for (key, trigger) in [("start", o.start), ("stop", o.stop)] {
                let Some(trigger) = trigger else { continue };
                if o.motion.is_none() {
                    return bad(at(key), &format!("`{key}` triggers a motion: give the obstacle a `motion` too"));
                }
                let v = trigger.value();
                let ok = match trigger {
                    Trigger::TimeS(_) => v.is_finite() && v >= 0.0,
                    Trigger::RobotWithinM(_) | Trigger::TtcBelowS(_) => v.is_finite() && v > 0.0,
                };
                if !ok {
                    return bad(at(key), "the trigger's value must be a finite number > 0 (a time may be 0)");
                }
            }
        }
        if let Some(e) = &self.expect {
            check_expect(e)?;
        }
        Ok(())
    }

    /// Conservative overlap test (bounding circles in the ground plane, heights) between the
    /// robot's start pose and an obstacle's start pose.
    fn robot_overlaps(&self, o: &Obstacle) -> bool {
        let r = &self.robot;
        if o.elevation >= r.size[2] {
            return false;
        }
        // Obstacle footprint as its yawed box; robot as its axis-aligned box.
        let p = o.start_position();
        let [ex, ey] = o.footprint_half_extents();
        (p[0] - r.start[0]).abs() < ex + r.size[0] / 2.0 && (p[1] - r.start[1]).abs() < ey + r.size[1] / 2.0
    }
}

fn check_expect(e: &Expect) -> Result<(), Invalid> {
    if !e.has_checks() && e.segmenter.is_empty() {
        return Err(Invalid {
            path: vec![Seg::Key("expect")],
            message: "is empty: state at least one expectation (e.g. `collided = false`) or remove the table".into(),
        });
    }
    check_expectations(e, vec![Seg::Key("expect")])?;
    for (kind, nested) in &e.segmenter {
        let name = match kind {
            crate::SegmenterKind::Gt => "gt",
            crate::SegmenterKind::Learned => "learned",
        };
        let path = vec![Seg::Key("expect"), Seg::Key("segmenter"), Seg::Key(name)];
        if !nested.segmenter.is_empty() {
            return Err(Invalid { path, message: "cannot hold another `segmenter` table".into() });
        }
        if !nested.has_checks() && nested.known_failure.is_none() {
            return Err(Invalid { path, message: "is empty: state an expectation or a `known_failure`".into() });
        }
        check_expectations(nested, path)?;
    }
    Ok(())
}

fn check_expectations(e: &Expect, table: Vec<Seg>) -> Result<(), Invalid> {
    let at = |k: &'static str| {
        let mut p = table.clone();
        p.push(Seg::Key(k));
        p
    };
    let fraction = [("min_recall", e.min_recall), ("min_precision", e.min_precision)];
    for (k, v) in fraction {
        if v.is_some_and(|v| !(0.0..=1.0).contains(&v)) {
            return Err(Invalid { path: at(k), message: "must be in [0, 1]".into() });
        }
    }
    let nonneg = [
        ("stopped_within_s", e.stopped_within_s),
        ("min_clearance_m", e.min_clearance_m),
        ("max_deceleration", e.max_deceleration),
        ("max_impact_speed", e.max_impact_speed),
    ];
    for (k, v) in nonneg {
        if v.is_some_and(|v| !(v.is_finite() && v >= 0.0)) {
            return Err(Invalid { path: at(k), message: "must be a finite number >= 0".into() });
        }
    }
    if let Some([lo, hi]) = e.stop_clearance_m
        && !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi)
    {
        return Err(Invalid { path: at("stop_clearance_m"), message: "must be [lo, hi] with 0 <= lo <= hi".into() });
    }
    for (i, text) in e.require.iter().enumerate() {
        if let Err(err) = text.parse::<crate::stl::Formula>() {
            let mut path = at("require");
            path.push(Seg::Index(i));
            return Err(Invalid {
                path,
                message: format!("{} (at character {} of `{text}`)", err.message, err.at + 1),
            });
        }
    }
    if e.known_failure.as_deref().is_some_and(|w| w.trim().is_empty()) {
        return Err(Invalid { path: at("known_failure"), message: "must say why the scene fails".into() });
    }
    if e.collided == Some(true) && e.min_clearance_m.is_some_and(|c| c > 0.0) {
        return Err(Invalid {
            path: at("min_clearance_m"),
            message: "contradicts `collided = true` (a collision has clearance 0)".into(),
        });
    }
    Ok(())
}

fn check_material(m: &Material, path: Vec<Seg>) -> Result<(), Invalid> {
    let with = |k: &'static str| {
        let mut p = path.clone();
        p.push(Seg::Key(k));
        p
    };
    if m.color.iter().any(|c| !(0.0..=1.0).contains(c)) {
        return Err(Invalid { path: with("color"), message: "components must be in [0, 1]".into() });
    }
    if !(m.scale.is_finite() && m.scale > 0.0) {
        return Err(Invalid { path: with("scale"), message: "must be a finite number > 0".into() });
    }
    if !(0.0..=1.0).contains(&m.contrast) {
        return Err(Invalid { path: with("contrast"), message: "must be in [0, 1]".into() });
    }
    Ok(())
}

pub(crate) fn path_name(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}
