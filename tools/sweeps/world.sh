cd "$(dirname "$0")/../.."
P=tools/plant.sh
PP="-p parallax-sim --test physics_and_pixels"
WL="-p parallax-world --lib"
W=crates/world/src/lib.rs
echo "== world geometry"
$P $W 'let centre = Vector::new(p[0] as f32, p[1] as f32, (o.elevation + geom.height() / 2.0) as f32);' 'let centre = Vector::new(p[0] as f32, p[1] as f32, (geom.height() / 2.0) as f32);' $PP
$P $W '.rotation(Vector::new(0.0, 0.0, o.yaw_deg.to_radians() as f32));' '.rotation(Vector::new(0.0, 0.0, -o.yaw_deg.to_radians() as f32));' $PP
$P $W '.rotation(Vector::new(0.0, 0.0, o.yaw_deg.to_radians() as f32));' '.rotation(Vector::new(0.0, 0.0, o.yaw_deg as f32));' $PP
$P $W 'ColliderBuilder::cuboid(h.x, h.y, h.z)' 'ColliderBuilder::cuboid(h.y, h.x, h.z)' $PP
$P $W 'let (points, triangles) = unit.triangles(vec(size).to_array());' 'let (points, triangles) = unit.triangles([size[2] as f32, size[1] as f32, size[0] as f32]);' $PP
$P $W 'let z = o.elevation + o.geometry().height() / 2.0;' 'let z = o.geometry().height() / 2.0;' $PP
$P $W '&rc.position().inv_mul(c.position()),' '&c.position().inv_mul(rc.position()),' $PP
$P $W 'let filter = QueryFilter::default().exclude_collider(self.robot_collider);' 'let filter = QueryFilter::default();' $PP
$P $W 'Form::Triangles(m) => triangles_collider(m.vertices.clone(), m.triangles.clone()),' 'Form::Triangles(m) => { let h = m.half_extents; ColliderBuilder::cuboid(h[0] as f32, h[1] as f32, h[2] as f32) }' $PP
$P crates/scene/src/surface.rs 'let d = size[0];' 'let d = size[2];' -p parallax-render --test ground_truth
$P crates/world/src/lib.rs 'let grip = (-sideways * mass / self.dt as f32).clamp_length_max(mass * grip_accel);' 'let grip = (-sideways * mass / self.dt as f32).clamp_length_max(mass * mu * 9.81);' $WL
echo "== world dynamics"
$P $W 'self.physics.colliders[self.robot_collider].set_friction(if cmd.brake { mu } else { 0.0 });' 'self.physics.colliders[self.robot_collider].set_friction(mu);' $WL
$P $W 'scene.robot.brake_friction.min(scene.ground.friction) * scene.physics.gravity' 'scene.robot.brake_friction.max(scene.ground.friction) * scene.physics.gravity' $WL
$P $W 'let v_obstacle = if self.obstacles[index].moving { ob.linvel() } else { Vector::ZERO };' 'let v_obstacle = Vector::ZERO;' $WL
$P $W 'hits.push(Collision { time, obstacle: index, impact_speed: (v_before - v_obstacle).length() });' 'hits.push(Collision { time, obstacle: index, impact_speed: v_before.length() });' $WL
$P $W 'robot.set_angvel(Vector::new(0.0, 0.0, forward * curvature as f32), true);' 'robot.set_angvel(Vector::new(0.0, 0.0, curvature as f32), true);' $WL
$P $W 'let p = o.position_on(ob.schedule, t_next);' 'let p = o.position_on(ob.schedule, t);' $WL
$P $W 'let other = if a == self.robot_collider { b } else { a };' 'let other = a;' $WL
$P $W 'let front = r.position + heading * (self.scene.robot.size[0] / 2.0) as f32;' 'let front = r.position + heading * (self.scene.robot.size[1] / 2.0) as f32;' $WL
echo DONE
