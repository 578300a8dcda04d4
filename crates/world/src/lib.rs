//! # parallax-world — the plant: rapier3d physics of the robot and its obstacles
//!
//! Owns the rigid-body world built from a [`Scene`]: the ground (a plane, or with terrain a
//! heightfield of the triangles the renderer draws), static and moving obstacles (upright,
//! standing on the ground's surface), and the robot, a dynamic box driven by forces and
//! stopped by tyre friction; over terrain it pitches and rolls with the ground. It steps at
//! the scene's fixed physics rate, reports collisions from rapier contact events, and
//! measures ground-truth clearance robot ↔ nearest obstacle with parry3d distance queries
//! and what a ray meets ([`World::cast_ray`]). Every obstacle's collider is the surface the
//! renderer draws ([`parallax_scene::surface`]): a cuboid for a box or wall, the drawn facets
//! of a cylinder, sphere or capsule, a mesh's own triangles (an animated one's in its pose,
//! rebuilt every step) — standing or moving, physics and pixels see one geometry.
//!
//! Input port: [`BrakeCommand`] (once per physics step). Output ports: [`RobotState`],
//! [`ObstaclePose`]s, [`Collision`]s, [`Clearance`].
//!
//! Must not: render, detect or decide anything, read wall-clock time, or use randomness.
//! The robot is never teleported after construction: only forces and friction move it.
//!
//! Drive model: while cruising the wheels roll, so the body slides on a frictionless contact
//! and a speed controller pushes it along its heading (bounded by the same tyre friction); a
//! lateral force, bounded by that grip too, holds it to its heading, and steering sets its
//! yaw rate to `v·κ`, κ the pure-pursuit curvature toward its route (`robot.route`; the
//! straight +X line without one). Braking locks the wheels: no steering, the contact gets
//! the robot's `brake_friction`, and rapier's Coulomb friction decelerates it by at most
//! `μ·g`, so the stopping distance is the physical `v²/(2μg)`.
//!
//! Moving obstacles are kinematic bodies on their scene motion; their `start`/`stop`
//! triggers are checked on the world as it stands at every step, and the schedule that
//! results travels with each [`ObstaclePose`].

use glam::{Quat, Vec3};
use parallax_scene::surface::{Form, Unit};
use parallax_scene::{MeshCollider, Scene};
use parallax_types::{BrakeCommand, Clearance, Collision, ObstaclePose, RobotState};
use rapier3d::parry;
use rapier3d::prelude::*;
use std::sync::mpsc::{Receiver, channel};

struct ObstacleBody {
    body: RigidBodyHandle,
    collider: ColliderHandle,
    moving: bool,
    /// When its motion started and stopped (its triggers), so far.
    schedule: parallax_scene::Schedule,
}

/// What a ray met: obstacle `obstacle` (scene order), or the ground when `None`, `distance`
/// metres along it, where the surface has the unit `normal` (world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    pub obstacle: Option<usize>,
    pub distance: f32,
    pub normal: Vec3,
}

/// The physics world of one run.
pub struct World {
    physics: PhysicsWorld,
    robot: RigidBodyHandle,
    robot_collider: ColliderHandle,
    obstacles: Vec<ObstacleBody>,
    events: Receiver<CollisionEvent>,
    collector: ChannelEventCollector,
    scene: Scene,
    /// The path the robot steers along.
    route: parallax_scene::route::Route,
    step: u64,
    dt: f64,
    braking: bool,
}

/// Speed-controller gain while cruising (1/s).
const CRUISE_GAIN: f32 = 5.0;

fn vec(v: [f64; 3]) -> Vec3 {
    Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32)
}

impl World {
    /// The deceleration braking really gives in `scene` (m/s²): the robot's contact combines
    /// friction by the minimum (`CoefficientCombineRule::Min`), so a ground more slippery
    /// than `robot.brake_friction` caps it: `min(brake_friction, ground.friction) · g`.
    pub fn braking_deceleration(scene: &Scene) -> f64 {
        scene.robot.brake_friction.min(scene.ground.friction) * scene.physics.gravity
    }

    /// Builds the world at time 0: robot at `robot.start`, cruising at `robot.speed`.
    pub fn new(scene: &Scene) -> World {
        let mut physics = PhysicsWorld::new();
        let g = scene.physics.gravity as f32;
        physics.gravity = Vector::new(0.0, 0.0, -g);
        physics.integration_parameters.dt = scene.physics.step_s() as f32;

        for (body, collider) in ground(scene) {
            physics.insert(body, collider.friction(scene.ground.friction as f32));
        }

        let r = &scene.robot;
        let half = vec(r.size) / 2.0;
        let route = scene.route();
        let [hx, hy] = route.start_heading();
        let ground_z = scene.ground.height(r.start[0], r.start[1]) as f32;
        // On flat ground it turns about Z only: steered, never tipped; over terrain it pitches
        // and rolls with the ground too.
        let relief = scene.ground.terrain.is_some();
        let (robot, robot_collider) = physics.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(r.start[0] as f32, r.start[1] as f32, ground_z + half.z))
                .rotation(Vector::new(0.0, 0.0, hy.atan2(hx) as f32))
                .linvel(Vector::new((r.speed * hx) as f32, (r.speed * hy) as f32, 0.0))
                .enabled_rotations(relief, relief, true)
                .ccd_enabled(true)
                .can_sleep(false),
            ColliderBuilder::cuboid(half.x, half.y, half.z)
                .mass(r.mass as f32)
                .friction(0.0)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .restitution(0.0)
                .active_events(ActiveEvents::COLLISION_EVENTS),
        );

        let obstacles = scene
            .obstacles
            .iter()
            .map(|o| {
                let p = o.start_position();
                let centre = Vector::new(p[0] as f32, p[1] as f32, centre_z(scene, o, p) as f32);
                let body = if o.is_moving() {
                    RigidBodyBuilder::kinematic_position_based()
                } else {
                    RigidBodyBuilder::fixed()
                };
                let body = body.translation(centre).rotation(Vector::new(0.0, 0.0, o.yaw_deg.to_radians() as f32));
                let collider = match o.form() {
                    Form::Unit { unit: Unit::Cube, size } => {
                        let h = vec(size) / 2.0;
                        ColliderBuilder::cuboid(h.x, h.y, h.z)
                    }
                    // A round shape is the facets the renderer draws (not parry's exact shape,
                    // which they lie inside of, nor their convex hull, whose parry queries are
                    // off by up to 2 cm on hulls under half a metre).
                    Form::Unit { unit, size } => {
                        let (points, triangles) = unit.triangles(vec(size).to_array());
                        triangles_collider(points, triangles)
                    }
                    Form::Triangles(m) => mesh_collider(&m, o.collider.unwrap_or_default()),
                };
                let (body, collider) = physics.insert(body, collider.friction(scene.ground.friction as f32));
                ObstacleBody { body, collider, moving: o.is_moving(), schedule: o.initial_schedule() }
            })
            .collect();

        let (tx, events) = channel();
        let (force_tx, _) = channel();
        let (tear_tx, _) = channel();
        World {
            physics,
            robot,
            robot_collider,
            obstacles,
            events,
            collector: ChannelEventCollector::new(tx, force_tx, tear_tx),
            scene: scene.clone(),
            route,
            step: 0,
            dt: scene.physics.step_s(),
            braking: false,
        }
    }

    /// Simulation time (s): physics steps taken × step length.
    pub fn time(&self) -> f64 {
        self.step as f64 * self.dt
    }

    /// Number of physics steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Advances one fixed physics step under `cmd`. Returns the collisions that began in it.
    pub fn step(&mut self, cmd: BrakeCommand) -> Vec<Collision> {
        let t_next = (self.step + 1) as f64 * self.dt;
        // Triggers are checked on the world as it stands, then the obstacles move on.
        let (t, robot) = (self.time(), self.robot_view());
        for (o, ob) in self.scene.obstacles.iter().zip(self.obstacles.iter_mut()) {
            if ob.moving {
                ob.schedule = o.advance_schedule(ob.schedule, t, &robot);
                let p = o.position_on(ob.schedule, t_next);
                let z = centre_z(&self.scene, o, p);
                self.physics.bodies[ob.body].set_next_kinematic_translation(Vector::new(
                    p[0] as f32,
                    p[1] as f32,
                    z as f32,
                ));
                // An animated mesh collides in the pose it is drawn in.
                if let Some(m) = o.posed_mesh(ob.schedule, t_next) {
                    let shape = mesh_collider(&m, o.collider.unwrap_or_default()).shape;
                    self.physics.colliders[ob.collider].set_shape(shape);
                }
            }
        }

        self.braking = cmd.brake;
        let mu = self.scene.robot.brake_friction as f32;
        // What the tyres can take on this ground: the same μg braking gets.
        let grip_accel = Self::braking_deceleration(&self.scene) as f32;
        let target = self.scene.robot.speed as f32;
        let robot = &mut self.physics.bodies[self.robot];
        let mass = robot.mass();
        let v_before = robot.linvel();
        let heading = robot.rotation() * Vec3::X;
        robot.reset_forces(true);
        if !cmd.brake {
            // Cruise: a force along the heading toward the set speed, bounded by the tyres' grip.
            let forward = v_before.dot(heading);
            let force = (mass * CRUISE_GAIN * (target - forward)).clamp(-mass * grip_accel, mass * grip_accel);
            // The tyres hold it to its heading: a lateral force against any sideways speed,
            // bounded by their grip as well.
            let sideways = v_before - heading * forward;
            let sideways = Vec3::new(sideways.x, sideways.y, 0.0);
            let grip = (-sideways * mass / self.dt as f32).clamp_length_max(mass * grip_accel);
            robot.add_force(heading * force + grip, true);
            // Steering: pure pursuit along the route sets the yaw rate v·κ.
            let p = robot.translation();
            let curvature = self.route.pursuit_curvature(
                [p.x as f64, p.y as f64],
                [heading.x as f64, heading.y as f64],
                self.scene.robot.lookahead_m,
            );
            // (Pitch and roll, free over terrain only, are the ground's.)
            let w = robot.angvel();
            robot.set_angvel(Vector::new(w.x, w.y, forward * curvature as f32), true);
        } else {
            // Wheels locked: it slides on as it heads, without turning.
            let w = robot.angvel();
            robot.set_angvel(Vector::new(w.x, w.y, 0.0), true);
        }
        self.physics.colliders[self.robot_collider].set_friction(if cmd.brake { mu } else { 0.0 });

        self.physics.step_with_events(&(), &self.collector);
        self.step += 1;

        let time = self.time();
        let mut hits = Vec::new();
        while let Ok(ev) = self.events.try_recv() {
            if let CollisionEvent::Started(a, b, _) = ev {
                let other = if a == self.robot_collider { b } else { a };
                if let Some(index) = self.obstacles.iter().position(|o| o.collider == other) {
                    let ob = &self.physics.bodies[self.obstacles[index].body];
                    let v_obstacle = if self.obstacles[index].moving { ob.linvel() } else { Vector::ZERO };
                    hits.push(Collision { time, obstacle: index, impact_speed: (v_before - v_obstacle).length() });
                }
            }
        }
        hits
    }

    /// The robot's state now.
    pub fn robot(&self) -> RobotState {
        let b = &self.physics.bodies[self.robot];
        let rotation = b.rotation().to_owned();
        let velocity = b.linvel();
        RobotState {
            time: self.time(),
            position: b.translation(),
            rotation,
            velocity,
            speed: velocity.dot(rotation * Vec3::X),
            braking: self.braking,
        }
    }

    /// The robot as the scene's triggers see it: its front centre, heading and speed.
    pub fn robot_view(&self) -> parallax_scene::RobotView {
        let r = self.robot();
        let heading = r.rotation * Vec3::X;
        let front = r.position + heading * (self.scene.robot.size[0] / 2.0) as f32;
        parallax_scene::RobotView {
            front: [front.x as f64, front.y as f64],
            heading: [heading.x as f64, heading.y as f64],
            speed: r.speed as f64,
        }
    }

    /// Every obstacle's pose now, in scene order.
    pub fn obstacles(&self) -> Vec<ObstaclePose> {
        self.obstacles
            .iter()
            .enumerate()
            .map(|(index, o)| {
                let b = &self.physics.bodies[o.body];
                ObstaclePose { index, position: b.translation(), rotation: *b.rotation(), schedule: o.schedule }
            })
            .collect()
    }

    /// The robot `dt` seconds from now (0 ≤ dt, within a frame): moved on by its velocity and
    /// yaw rate now — a sensor's sub-frame instant (rolling shutter, exposure, eye skew). A
    /// first-order look ahead: braking's change of speed within it is left out (under 4 mm
    /// over 30 ms at the full 7.8 m/s²).
    pub fn robot_at(&self, dt: f64) -> RobotState {
        let mut r = self.robot();
        if dt == 0.0 {
            return r;
        }
        let turn = Quat::from_rotation_z(self.physics.bodies[self.robot].angvel().z * dt as f32);
        r.time += dt;
        r.position += r.velocity * dt as f32;
        r.rotation = turn * r.rotation;
        r.velocity = turn * r.velocity;
        r
    }

    /// Every obstacle's pose `dt` seconds from now: a moving one where its scripted motion has
    /// it then (its triggers as they stand now), a resting one where it is.
    pub fn obstacles_at(&self, dt: f64) -> Vec<ObstaclePose> {
        let mut poses = self.obstacles();
        if dt == 0.0 {
            return poses;
        }
        for ((pose, o), body) in poses.iter_mut().zip(&self.scene.obstacles).zip(&self.obstacles) {
            if body.moving {
                let p = o.position_on(body.schedule, self.time() + dt);
                pose.position = Vec3::new(p[0] as f32, p[1] as f32, centre_z(&self.scene, o, p) as f32);
            }
        }
        poses
    }

    /// What a ray from `origin` along the unit vector `direction` meets first within `max_m`
    /// (the robot's own body left out): the ground or an obstacle, how far along the ray, and
    /// the surface's normal there.
    /// The ground truth a range sensor would see, and what the renderer's pixels are checked
    /// against.
    pub fn cast_ray(&self, origin: Vec3, direction: Vec3, max_m: f32) -> Option<RayHit> {
        let filter = QueryFilter::default().exclude_collider(self.robot_collider);
        let (collider, hit) =
            self.physics.cast_ray_and_get_normal(&Ray::new(origin, direction), max_m, true, filter)?;
        let obstacle = self.obstacles.iter().position(|o| o.collider == collider);
        Some(RayHit { obstacle, distance: hit.time_of_impact, normal: hit.normal })
    }

    /// Ground-truth clearance between the robot's body and the nearest obstacle.
    pub fn clearance(&self) -> Clearance {
        let rc = &self.physics.colliders[self.robot_collider];
        let mut best = Clearance { distance: f32::INFINITY, obstacle: None };
        for (index, o) in self.obstacles.iter().enumerate() {
            let c = &self.physics.colliders[o.collider];
            let distance = match (rc.shape().as_support_map(), c.shape().as_support_map()) {
                // GJK for two convex shapes: parry's cuboid–cuboid closest points are wrong in
                // some poses (0.113 m too far for a yawed box 0.96 m away, measured).
                (Some(robot), Some(obstacle)) => Some(parry::query::details::distance_support_map_support_map(
                    &rc.position().inv_mul(c.position()),
                    robot,
                    obstacle,
                )),
                _ => {
                    parry::query::distance(rc.position(), rc.shape(), c.position(), c.shape()).ok().map(|d| d.distance)
                }
            };
            if let Some(distance) = distance
                && distance < best.distance
            {
                best = Clearance { distance, obstacle: Some(index) };
            }
        }
        best
    }
}

/// Where an obstacle's centre is with its ground point at `p`: upright, its bottom
/// `elevation` above the ground's height there.
fn centre_z(scene: &Scene, o: &parallax_scene::Obstacle, p: [f64; 2]) -> f64 {
    scene.ground.height(p[0], p[1]) + o.elevation + o.geometry().height() / 2.0
}

/// Farthest the terrain's collider reaches beyond the robot's start and route (m).
const TERRAIN_REACH_M: f64 = 250.0;

/// The ground's colliders: a thick slab whose top face is z = 0; with terrain, a heightfield
/// of its lattice — the renderer's triangles over the features, flat ground around them out
/// to where the robot can drive in the run (at most [`TERRAIN_REACH_M`]) — and four slabs
/// beyond. The robot never drives onto a heightfield's border, where a box meets the edge of
/// the last triangles as a step (measured: it stopped dead crossing from a slab to the grid).
fn ground(scene: &Scene) -> Vec<(RigidBodyBuilder, ColliderBuilder)> {
    let slab = |x0: f32, x1: f32, y0: f32, y1: f32| {
        (
            RigidBodyBuilder::fixed().translation(Vector::new((x0 + x1) / 2.0, (y0 + y1) / 2.0, -1.0)),
            ColliderBuilder::cuboid((x1 - x0) / 2.0, (y1 - y0) / 2.0, 1.0),
        )
    };
    const FAR: f32 = 5000.0;
    let Some(terrain) = &scene.ground.terrain else { return vec![slab(-FAR, FAR, -FAR, FAR)] };
    let r = &scene.robot;
    let reach = (r.speed * scene.duration_s + 20.0).min(TERRAIN_REACH_M);
    let (lo, hi) = r.route.iter().chain([&r.start]).fold(
        ([r.start[0] - reach, r.start[1] - reach], [r.start[0] + reach, r.start[1] + reach]),
        |(lo, hi), p| {
            ([lo[0].min(p[0] - 20.0), lo[1].min(p[1] - 20.0)], [hi[0].max(p[0] + 20.0), hi[1].max(p[1] + 20.0)])
        },
    );
    let c = terrain.cell_m;
    let g = terrain.grid_covering(
        [(lo[0] / c).floor() as i64, (lo[1] / c).floor() as i64],
        [(hi[0] / c).ceil() as i64, (hi[1] / c).ceil() as i64],
    );
    let (x0, y0, x1, y1) = (g.x(0) as f32, g.y(0) as f32, g.x(g.nx - 1) as f32, g.y(g.ny - 1) as f32);
    // parry's heightfield lies in its XZ plane, Y up, rows along +z: turned +90° about X its
    // Y is the world's Z and its z the world's −Y, so its row i is the grid's row ny − 1 − i.
    let heights = parry::utils::Array2::from_fn(g.ny, g.nx, |i, j| g.heights[(g.ny - 1 - i) * g.nx + j]);
    let field = (
        RigidBodyBuilder::fixed()
            .translation(Vector::new((x0 + x1) / 2.0, (y0 + y1) / 2.0, 0.0))
            .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0)),
        ColliderBuilder::heightfield_with_flags(
            heights,
            Vector::new(x1 - x0, 1.0, y1 - y0),
            parry::shape::HeightFieldFlags::FIX_INTERNAL_EDGES,
        ),
    );
    vec![field, slab(-FAR, x0, -FAR, FAR), slab(x1, FAR, -FAR, FAR), slab(x0, x1, -FAR, y0), slab(x0, x1, y1, FAR)]
}

/// A collider of drawn triangles (obstacle frame, m). The robot's box meets them whether
/// they stand or move, and a run ends at the first contact, so a shell is solid enough.
/// A mesh obstacle's collider as its scene asks: its triangles, their convex hull, or a convex
/// decomposition of them.
fn mesh_collider(m: &parallax_scene::TriMesh, how: MeshCollider) -> ColliderBuilder {
    let points = || m.vertices.iter().copied().map(Vector::from).collect::<Vec<_>>();
    match how {
        MeshCollider::Trimesh => triangles_collider(m.vertices.clone(), m.triangles.clone()),
        MeshCollider::ConvexHull => {
            ColliderBuilder::convex_hull(&points()).expect("a mesh with triangles spans a volume or a plane")
        }
        MeshCollider::ConvexDecomposition => ColliderBuilder::convex_decomposition(&points(), &m.triangles),
    }
}

fn triangles_collider(points: Vec<[f32; 3]>, triangles: Vec<[u32; 3]>) -> ColliderBuilder {
    ColliderBuilder::trimesh(points.into_iter().map(Vector::from).collect(), triangles)
        .expect("the scene loader keeps only meshes with triangles")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn scene(text: &str) -> Scene {
        Scene::from_str_named(text, Path::new("t.toml")).unwrap()
    }

    /// Drives at cruise for `cruise_s`, then brakes until stopped. Returns (speed at brake
    /// onset, distance travelled while braking).
    fn brake_test(speed: f64, mu: f64) -> (f32, f32) {
        let s = scene(&format!("[robot]\nspeed = {speed}\nbrake_friction = {mu}\n"));
        let mut w = World::new(&s);
        for _ in 0..100 {
            w.step(BrakeCommand { brake: false });
        }
        let start = w.robot();
        let mut steps = 0;
        while w.robot().speed > 1e-3 && steps < 10_000 {
            w.step(BrakeCommand { brake: true });
            steps += 1;
        }
        (start.speed, w.robot().position.x - start.position.x)
    }

    #[test]
    fn cruise_holds_speed() {
        let s = scene("[robot]\nspeed = 10.0\n");
        let mut w = World::new(&s);
        for _ in 0..400 {
            w.step(BrakeCommand::default());
        }
        let r = w.robot();
        assert!((r.speed - 10.0).abs() < 0.01, "{}", r.speed);
        assert!((r.position.x - 20.0).abs() < 0.05, "{}", r.position.x);
        assert!((r.position.z - 0.15).abs() < 0.01, "robot rests on the ground: z = {}", r.position.z);
    }

    #[test]
    fn braking_distance_matches_v2_over_2a() {
        for (v, mu) in [(10.0, 0.8), (5.0, 0.5), (2.0, 0.8)] {
            let (v0, d) = brake_test(v, mu);
            let expect = v0 * v0 / (2.0 * mu as f32 * 9.81);
            let err = (d - expect).abs() / expect;
            println!("v={v0:.3} m/s mu={mu}: braked {d:.3} m, v²/2a = {expect:.3} m, error {:.2} %", err * 100.0);
            assert!(err < 0.05, "v={v} mu={mu}: braked {d:.3} m, v²/2a = {expect:.3} m ({:.1} %)", err * 100.0);
        }
    }

    #[test]
    fn cruise_accelerates_at_most_at_the_tyre_friction_and_settles_at_the_set_speed() {
        let s = scene("[robot]\nspeed = 4.0\nbrake_friction = 0.8\n");
        let mut w = World::new(&s);
        // 0.3 s of braking from 4 m/s leaves 1.65 m/s.
        for _ in 0..60 {
            w.step(BrakeCommand { brake: true });
        }
        // Released, the speed controller wants 5/s × 2.35 m/s = 11.8 m/s²: the force is
        // clamped at μ·m·g, 7.85 m/s². (Rapier's contact lets go of the braking friction over
        // about 6 steps, 30 ms, after the release: measured, not modelled.)
        for _ in 0..8 {
            w.step(BrakeCommand::default());
        }
        let (v0, t0) = (w.robot().speed, w.time());
        for _ in 0..10 {
            w.step(BrakeCommand::default());
        }
        let a = (w.robot().speed - v0) / (w.time() - t0) as f32;
        assert!((a - 0.8 * 9.81).abs() < 0.1, "accelerates at {a} m/s² from {v0} m/s");
        assert_eq!(w.steps(), 78);
        // Near the set speed the gain takes over: dv/dt = 5/s × (4 − v).
        for _ in 0..60 {
            w.step(BrakeCommand::default());
        }
        let (v1, t1) = (w.robot().speed, w.time());
        w.step(BrakeCommand::default());
        let a = (w.robot().speed - v1) / (w.time() - t1) as f32;
        assert!(v1 < 4.0 && (a - 5.0 * (4.0 - v1)).abs() < 0.05 * 5.0 * (4.0 - v1), "{a} m/s² at {v1} m/s");
        for _ in 0..800 {
            w.step(BrakeCommand::default());
        }
        assert!((w.robot().speed - 4.0).abs() < 0.01, "{}", w.robot().speed);
        assert!((w.time() - w.steps() as f64 / 200.0).abs() < 1e-12);
    }

    #[test]
    fn a_mesh_obstacle_collides_with_its_own_shape() {
        // The shipped cone: a 0.44 m square base at x = 7 (face at 6.78 m); robot front at
        // 0.3 m, 2 m/s: contact at t = 3.24 s.
        let mut s = Scene::from_file("../../scenes/traffic_cone.toml").unwrap();
        s.duration_s = 5.0;
        let mut w = World::new(&s);
        let hit = (0..1000).find_map(|_| w.step(BrakeCommand::default()).first().copied()).expect("hits the cone");
        assert_eq!(hit.obstacle, 0);
        assert!((hit.time - 3.24).abs() < 0.02, "{}", hit.time);
    }

    /// A mesh's collider is what its scene asks: its triangles (a pallet's gaps between its
    /// blocks stay open), their convex hull (closed), or convex parts (V-HACD).
    #[test]
    fn a_mesh_collides_as_its_triangles_or_their_convex_hull() {
        let pallet = |collider: &str| {
            let text = format!(
                "[[obstacle]]\nshape = \"mesh\"\nmesh = \"pallet.glb\"\ncollider = \"{collider}\"\nat = [5, 0]\n"
            );
            let mut w = World::new(&Scene::from_str_named(&text, Path::new("../../assets/s.toml")).unwrap());
            // One step builds the query structures.
            w.step(BrakeCommand { brake: true });
            w
        };
        // Along x at 6 cm up, between two rows of blocks (y = 0.175): under the deck.
        // (The robot, 0.6 m long and 0.3 m tall, stands at the origin: the rays start past it.)
        let (gap, deck) = ((Vec3::new(1.0, 0.175, 0.06), Vec3::X), (Vec3::new(1.0, 0.175, 0.13), Vec3::X));
        for (collider, through_gap) in [("trimesh", None), ("convex-hull", Some(3.4)), ("convex-decomposition", None)] {
            let w = pallet(collider);
            let hit = |(o, d): (Vec3, Vec3)| w.cast_ray(o, d, 20.0).map(|h| h.distance);
            // The deck's edge is at x = 5 − 0.6 for every collider.
            let d = hit(deck).unwrap_or_else(|| panic!("{collider}: the deck"));
            assert!((d - 3.4).abs() < 0.01, "{collider}: deck at {d}");
            match (through_gap, hit(gap)) {
                (Some(want), Some(got)) => assert!((got - want).abs() < 0.01, "{collider}: {got}"),
                (None, got) if collider == "trimesh" => assert_eq!(got, None, "the gap is open"),
                (None, _) => {}
                (Some(_), None) => panic!("{collider}: the hull is closed"),
            }
        }
    }

    /// Taking a bend faster than the tyres allow, the robot runs wide: they hold it to its
    /// heading with at most the μg braking gets (the slipperier of tyre and ground).
    #[test]
    fn the_tyres_hold_the_robot_to_its_heading_no_harder_than_their_grip() {
        // A right angle at 20 m, at 8 m/s: on grippy ground it follows; on ice (μ = 0.1) the
        // sideways acceleration is capped at 0.98 m/s² and it slides wide.
        let text = |mu: f64| format!("[robot]\nspeed = 8.0\nroute = [[20, 0], [20, 40]]\n[ground]\nfriction = {mu}\n");
        let run = |mu: f64| {
            let s = scene(&text(mu));
            let mut w = World::new(&s);
            let (mut v_prev, mut worst_side) = (w.robot().velocity, 0.0f32);
            for _ in 0..(4.0 * 200.0) as usize {
                w.step(BrakeCommand { brake: false });
                let r = w.robot();
                let heading = r.rotation * Vec3::X;
                let side = heading.truncate().perp();
                worst_side = worst_side.max(((r.velocity - v_prev).truncate().dot(side) * 200.0).abs());
                v_prev = r.velocity;
            }
            (worst_side, w.robot().position)
        };
        let (ice, wide) = run(0.1);
        let (_, tight) = run(1.0);
        assert!(ice <= 0.1 * 9.81 * 1.05, "sideways {ice} m/s² on ice");
        assert!(wide.x > tight.x + 2.0, "on ice it runs wide: x {} against {}", wide.x, tight.x);
    }

    /// A distance trigger counts from the robot's front: `robot.size[0] / 2` ahead of its
    /// centre.
    #[test]
    fn a_distance_trigger_counts_from_the_robots_front() {
        // A 2 m long robot at 5 m/s: its front starts 1 m ahead of its centre, 9 m from the
        // obstacle's centre at 10 m; within 4 m of it after 1 s (its width would say 1.16 s).
        let s = scene(
            "[robot]\nspeed = 5.0\nsize = [2.0, 0.4, 0.3]\n[[obstacle]]\nshape = \"box\"\nsize = [0.5, 0.5, 0.5]\nat = [10, 0]\nmotion = { velocity = [0, 1] }\nstart = { robot_within_m = 4 }\n",
        );
        let mut w = World::new(&s);
        while w.obstacles()[0].schedule.started.is_none() && w.time() < 3.0 {
            w.step(BrakeCommand { brake: false });
        }
        let started = w.obstacles()[0].schedule.started.expect("the trigger fired");
        assert!((started - 1.0).abs() <= 0.03, "started at {started} s");
    }

    #[test]
    fn the_robot_steers_along_a_curved_route() {
        // A quarter circle of 15 m radius to the left, as points every 5°, at 5 m/s.
        let points: Vec<String> = (1..=18)
            .map(|k| {
                let a = (5.0 * k as f64).to_radians();
                format!("[{:.4}, {:.4}]", 15.0 * a.sin(), 15.0 * (1.0 - a.cos()))
            })
            .collect();
        let s = scene(&format!("[robot]\nspeed = 5.0\nroute = [{}]\n", points.join(", ")));
        let route = s.route();
        let mut w = World::new(&s);
        let mut worst: f64 = 0.0;
        for _ in 0..(4.0 * 200.0) as usize {
            w.step(BrakeCommand { brake: false });
            let r = w.robot();
            let (_, off) = route.project([r.position.x as f64, r.position.y as f64]);
            worst = worst.max(off.abs());
        }
        let r = w.robot();
        // 20 m driven: past the quarter circle (23.6 m long) by 4 m less; on it, heading along it.
        let (along, _) = route.project([r.position.x as f64, r.position.y as f64]);
        let (_, tangent) = route.at(along);
        let heading = r.rotation * Vec3::X;
        let angle = (heading.x as f64 * tangent[1] - heading.y as f64 * tangent[0]).asin().to_degrees();
        assert!(worst < 0.15, "strayed {worst} m from the route");
        assert!(angle.abs() < 3.0, "heading {angle}° off the route's");
        assert!((along - 20.0).abs() < 0.5 && (r.speed - 5.0).abs() < 0.05, "{along} m at {} m/s", r.speed);
        assert!(r.velocity.truncate().perp_dot(heading.truncate()).abs() < 0.05, "no sideways slip: {:?}", r.velocity);
    }

    #[test]
    fn slippery_ground_caps_braking() {
        // Ground friction 0.3 below the tyres' 0.8: the contact takes the minimum.
        let s = scene("[ground]\nfriction = 0.3\n[robot]\nspeed = 5.0\nbrake_friction = 0.8\n");
        let decel = World::braking_deceleration(&s);
        assert!((decel - 0.3 * 9.81).abs() < 1e-9, "{decel}");
        let mut w = World::new(&s);
        for _ in 0..100 {
            w.step(BrakeCommand { brake: false });
        }
        let start = w.robot();
        while w.robot().speed > 1e-3 {
            w.step(BrakeCommand { brake: true });
        }
        let d = w.robot().position.x - start.position.x;
        let expect = start.speed * start.speed / (2.0 * decel as f32);
        assert!((d - expect).abs() < 0.05 * expect, "braked {d} m, v²/2a = {expect} m");
    }

    #[test]
    fn collision_with_wall_is_reported_with_speed() {
        let s = scene(
            "[robot]\nspeed = 4.0\n[[obstacle]]\nname = \"wall\"\nshape = \"wall\"\nsize = [0.2, 4, 1]\nat = [3, 0]\n",
        );
        let mut w = World::new(&s);
        let mut hit = None;
        for _ in 0..400 {
            let c = w.clearance();
            if let Some(h) = w.step(BrakeCommand::default()).first() {
                hit = Some((*h, c));
                break;
            }
        }
        let (h, before) = hit.expect("robot hits the wall");
        assert_eq!(h.obstacle, 0);
        assert!((h.impact_speed - 4.0).abs() < 0.05, "{}", h.impact_speed);
        // Front face of the robot reaches the wall face at x = 3 - 0.1 - 0.3 = 2.6 m: t = 0.65 s.
        assert!((h.time - 0.65).abs() < 0.011, "{}", h.time);
        assert!(before.distance < 0.03, "clearance just before contact {}", before.distance);
    }

    /// Head-on: robot at 4 m/s, a box driving toward it at 3 m/s; closing speed 7 m/s.
    /// (A sum, not a difference: v_robot − v_obstacle with v_obstacle = −3 m/s along x.)
    #[test]
    fn impact_speed_with_a_head_on_moving_obstacle_is_the_closing_speed() {
        let s = scene(
            "[robot]\nspeed = 4.0\n[[obstacle]]\nshape = \"box\"\nsize = [0.4, 1, 1]\nat = [6, 0]\nmotion = { velocity = [-3.0, 0.0] }\n",
        );
        let mut w = World::new(&s);
        let hit = (0..600).find_map(|_| w.step(BrakeCommand::default()).first().copied()).expect("they meet");
        assert!((hit.impact_speed - 7.0).abs() < 0.1, "closing speed {} m/s, expected 7", hit.impact_speed);
        // Gap 6 − 0.2 − 0.3 = 5.5 m closed at 7 m/s: 0.786 s.
        assert!((hit.time - 5.5 / 7.0).abs() < 0.02, "{}", hit.time);
    }

    #[test]
    fn clearance_is_the_analytic_gap() {
        let s = scene(
            "[robot]\nspeed = 0.0\n[[obstacle]]\nshape = \"box\"\nsize = [1, 1, 1]\nat = [5, 0]\n[[obstacle]]\nshape = \"sphere\"\nradius = 0.5\nat = [0, 3]\n",
        );
        let mut w = World::new(&s);
        w.step(BrakeCommand::default());
        let c = w.clearance();
        // Box: 5 - 0.5 - 0.3 = 4.2 m. Sphere beside (centre z = 0.5): nearest robot point is
        // its top edge (0, 0.2, 0.3), so √(2.8² + 0.2²) − 0.5 = 2.3071 m to the true sphere;
        // its drawn facets lie inside that by at most the sag.
        assert_eq!(c.obstacle, Some(1));
        let expect = (2.8f32 * 2.8 + 0.2 * 0.2).sqrt() - 0.5;
        let sag = parallax_scene::surface::max_sag(0.5) as f32;
        assert!(c.distance >= expect - 1e-4 && c.distance <= expect + sag, "{} vs {expect} + {sag}", c.distance);
    }

    #[test]
    fn moving_obstacle_follows_waypoints() {
        let s = scene(
            "[robot]\nspeed = 0.0\n[[obstacle]]\nshape = \"cylinder\"\nradius = 0.25\nheight = 1.7\nat = [6, 3]\nmotion = { waypoints = [[0, 6, 3], [2, 6, -3]] }\n",
        );
        let mut w = World::new(&s);
        for _ in 0..200 {
            w.step(BrakeCommand::default());
        }
        let p = w.obstacles()[0].position;
        assert!((p - Vec3::new(6.0, 0.0, 0.85)).length() < 1e-3, "{p}");
    }

    #[test]
    fn same_scene_same_trajectory() {
        let s = scene("[[obstacle]]\nshape = \"box\"\nsize = [1, 1, 1]\nat = [8, 0.2]\n");
        let run = || {
            let mut w = World::new(&s);
            for i in 0..300 {
                w.step(BrakeCommand { brake: i > 50 });
            }
            w.robot()
        };
        assert_eq!(run(), run());
    }

    /// Over a ramp (0.4 m up over 6 m, a 6 m top, down again) the robot rides on the surface,
    /// pitched to its slope, at its cruise speed; braking on the top stops it in `v²/(2μg)`.
    #[test]
    fn the_robot_drives_over_a_ramp_pitched_to_its_slope() {
        let ramp =
            "[ground.terrain]\n[[ground.terrain.ramp]]\nfrom = [6.0, 0.0]\nto = [12.0, 0.0]\nrise = 0.4\ntop_m = 6.0\n";
        let s = scene(&format!("duration_s = 10.0\n[robot]\nspeed = 5.0\n{ramp}"));
        let t = s.ground.terrain.as_ref().unwrap();
        let half_length = s.robot.size[0] / 2.0;
        let mut w = World::new(&s);
        let (mut steepest, mut slowest) = (0.0f64, f32::INFINITY);
        while w.robot().position.x < 30.0 {
            w.step(BrakeCommand { brake: false });
            let r = w.robot();
            let (x, y) = (r.position.x as f64, r.position.y as f64);
            // A rigid box on a curved surface: its bottom is pitched within the range of the
            // slopes under it (a chord on the concave foot, a tangent over the crest)…
            let grade = |x: f64| (t.exact_height(x + 0.01, y) - t.exact_height(x - 0.01, y)) / 0.02;
            let under: Vec<f64> = (0..=40).map(|k| grade(x - half_length + k as f64 * half_length / 20.0)).collect();
            let (lo, hi) = under.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &g| (lo.min(g), hi.max(g)));
            let forward = r.rotation * Vec3::X;
            let pitch = forward.z as f64 / (forward.x as f64).hypot(forward.y as f64);
            assert!(
                pitch >= lo - 0.003 && pitch <= hi + 0.003,
                "x = {x:.2}: pitched {pitch:.4}, slopes under it {lo:.4}..{hi:.4}"
            );
            // …and it rests on it: one bottom edge on it, none deeper into it than the contact
            // solver's compliance on a slope (measured: up to 8.0 mm on the slopes, 0 on the
            // level top and the flat).
            let gaps: Vec<f64> = [-1.0f32, 1.0]
                .iter()
                .map(|&end| {
                    let p = r.position + r.rotation * Vec3::new(end * half_length as f32, 0.0, -0.15);
                    p.z as f64 - t.height(p.x as f64, p.y as f64)
                })
                .collect();
            assert!(
                gaps.iter().all(|&g| g > -0.01) && gaps.iter().any(|&g| g < 0.01),
                "x = {x:.2}: bottom edges {gaps:?} above the ground"
            );
            assert!(r.rotation.to_euler(glam::EulerRot::ZYX).2.abs() < 0.01, "no roll on a straight ramp");
            let grade = grade(x);
            steepest = steepest.max(grade.abs());
            slowest = slowest.min(r.speed);
        }
        assert!((steepest - 1.5 * 0.4 / 6.0).abs() < 0.002, "it met the steepest grade: {steepest}");
        assert!(slowest > 4.7, "the cruise controller holds its speed up the slope: {slowest}");

        // Brake on the top: the flat-ground stopping distance.
        let s = scene(&format!("[robot]\nspeed = 5.0\nstart = [13.0, 0.0]\n{ramp}"));
        let mut w = World::new(&s);
        let x0 = w.robot().position.x;
        assert!((w.robot().position.z - 0.55).abs() < 1e-4, "it starts on the top");
        for _ in 0..400 {
            w.step(BrakeCommand { brake: true });
        }
        let expected = 25.0 / (2.0 * World::braking_deceleration(&s));
        let travelled = (w.robot().position.x - x0) as f64;
        assert!(w.robot().speed.abs() < 0.01 && (travelled / expected - 1.0).abs() < 0.03, "{travelled} vs {expected}");
    }

    /// A walking person's convex-hull collider follows its pose: after half a stride's
    /// quarter (legs apart) it is the hull of the posed triangles, not of the standing ones.
    #[test]
    fn an_animated_meshs_collider_follows_its_pose() {
        let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes/walker.toml");
        let text = "[robot]\nspeed = 0.0\n[[obstacle]]\nshape = \"mesh\"\nmesh = \"../assets/person.glb\"\ncollider = \"convex-hull\"\nat = [5.0, 0.0]\nmotion = { velocity = [1.4, 0.0] }\n";
        let s = Scene::from_str_named(text, &file).unwrap();
        let mut w = World::new(&s);
        let length = |w: &World| {
            let c = &w.physics.colliders[w.obstacles[0].collider];
            let aabb = c.shape().compute_local_aabb();
            aabb.maxs.x - aabb.mins.x
        };
        let standing = length(&w);
        // A quarter cycle: 0.35 m walked, 0.25 s.
        for _ in 0..50 {
            w.step(BrakeCommand { brake: false });
        }
        let posed = s.obstacles[0].posed_mesh(w.obstacles[0].schedule, w.time()).unwrap();
        let (lo, hi) = posed.vertices.iter().fold((f32::MAX, f32::MIN), |(lo, hi), v| (lo.min(v[0]), hi.max(v[0])));
        assert!((length(&w) - (hi - lo)).abs() < 1e-4, "the hull spans the posed mesh: {} vs {}", length(&w), hi - lo);
        assert!(length(&w) > standing + 0.5, "legs apart: {} against {standing} standing", length(&w));
    }
}
