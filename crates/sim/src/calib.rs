//! Calibration shots: the rig of a scene looking at OpenCV's sample checkerboard
//! ([`Texture::Target`]) held at varied poses — near and far, tilted, in the corners of the
//! image where distortion shows — imaged through the scene's true lens as the loop's camera
//! images (raw, distorted), so that `cv2.calibrateCamera` / `cv2.stereoCalibrate` on the
//! shots recover the rig's intrinsics, distortion and baseline. `parallax calib-shots`.

use crate::SimError;
use glam::{Affine3A, Mat3, Quat, Vec3};
use parallax_render::{Backend, DrawItem, Mesh, Renderer};
use parallax_scene::surface::Unit;
use parallax_scene::{Material, Scene, TARGET_SQUARES, Texture, class};
use parallax_types::{Rig, RigModel, StereoFrame};
use rand::{Rng, SeedableRng};

/// The board: squares of this size (m), the pattern in a one-square quiet zone.
pub const SQUARE_M: f32 = 0.06;

/// The board's width and height (m): the pattern and its quiet zone.
fn board_size() -> [f32; 2] {
    TARGET_SQUARES.map(|n| (n + 2) as f32 * SQUARE_M)
}

/// The board's outline corners in its own frame (m).
fn outline() -> [Vec3; 4] {
    let [w, h] = board_size().map(|s| s / 2.0);
    [Vec3::new(0.0, -w, -h), Vec3::new(0.0, w, -h), Vec3::new(0.0, w, h), Vec3::new(0.0, -w, h)]
}

/// Whether every outline corner of a board at `board` (left optical frame) lands in both
/// images of `rig` with `margin` pixels to spare, through the lens (and on the part of it
/// that maps outward).
fn in_view(rig: &Rig, board: &Affine3A, margin: f32) -> bool {
    let k = rig.intrinsics;
    let [left, right] = rig.eye_mounts();
    let right_from_left = right.inverse() * left;
    outline().iter().all(|&c| {
        [Affine3A::IDENTITY, right_from_left].iter().all(|eye| {
            let p = eye.transform_point3(board.transform_point3(c));
            if p.z < 0.3 {
                return false;
            }
            let (x, y) = ((p.x / p.z) as f64, (p.y / p.z) as f64);
            let (xd, yd) = rig.lens.distortion.distort(x, y);
            let back = rig.lens.distortion.undistort(xd, yd).is_some_and(|(ux, uy)| (ux - x).hypot(uy - y) < 1e-6);
            let (u, v) = (k.fx * xd as f32 + k.cx, k.fy * yd as f32 + k.cy);
            back && u > margin && v > margin && u < k.width as f32 - margin && v < k.height as f32 - margin
        })
    })
}

/// `n` raw pairs of the board through `scene`'s rig (its true lens, the scene's light, the robot
/// at its start, nothing but the sky behind), at poses drawn from the scene's seed: the board
/// 0.6 to 1.3 m away, its centre spread over a 3 × 3 grid of the image in turn, tilted up to
/// 30° about either image axis and rolled up to 15°, every pose wholly in both images.
pub fn shots(scene: &Scene, n: usize, backend: Backend) -> Result<Vec<StereoFrame>, SimError> {
    let rigs = RigModel::of(scene);
    let rig = rigs.physical;
    let k = rig.intrinsics;
    let mut renderer = Renderer::new(k.width, k.height, backend)?;
    let world = parallax_world::World::new(scene);
    let robot = world.robot();
    let left_pose = rig.eye_poses(robot.position, robot.rotation)[0];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(scene.seed);
    // Board axes in the optical frame: x toward the camera (−z), y right (x), z up (−y).
    let facing = Mat3::from_cols(Vec3::NEG_Z, Vec3::X, Vec3::NEG_Y);
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let cell = [(i % 3) as f32, ((i / 3) % 3) as f32];
        let board = (0..10_000)
            .map(|_| {
                let z = rng.random_range(0.6f32..1.3);
                let u = k.width as f32 * (cell[0] + rng.random_range(0.1f32..0.9)) / 3.0;
                let v = k.height as f32 * (cell[1] + rng.random_range(0.1f32..0.9)) / 3.0;
                let centre = Vec3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
                let tilt = Quat::from_rotation_x(rng.random_range(-30f32..30.0).to_radians())
                    * Quat::from_rotation_y(rng.random_range(-30f32..30.0).to_radians())
                    * Quat::from_rotation_z(rng.random_range(-15f32..15.0).to_radians());
                Affine3A::from_mat3_translation(Mat3::from_quat(tilt) * facing, centre)
            })
            .find(|b| in_view(&rig, b, 8.0))
            .ok_or_else(|| SimError::Stopped("no pose of the calibration board fits in both images".into()))?;
        let (_, rotation, position) = (left_pose * board).to_scale_rotation_translation();
        let target = DrawItem {
            mesh: Mesh::Unit(Unit::Cube),
            position,
            rotation,
            scale: Vec3::new(0.01, board_size()[0], board_size()[1]),
            material: Material {
                color: [1.0, 1.0, 1.0],
                texture: Texture::Target,
                scale: SQUARE_M as f64,
                contrast: 1.0,
            },
            seed: 0,
            instance: 1,
            class: class::BOX,
        };
        let mut frame = StereoFrame::new(&rigs.calibrated);
        renderer.render(&rigs, &scene.light, robot.position, robot.rotation, &[target], &mut frame);
        out.push(frame);
    }
    Ok(out)
}
