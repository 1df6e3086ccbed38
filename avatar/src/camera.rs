//! Cameras for rendering: the dataset's [`Camera`] (DESIGN §6, from the data crate) as the
//! projection takes it, and the Plücker ray map the appearance decoder sees.

use engine::kernels::splat::ProjectCamera;
use glam::Vec3;

use crate::placement::Placement;

pub use data::camera::Camera;

/// The camera as the projection sees it, at downscale `d`.
pub fn project_camera(c: &Camera, d: u32) -> ProjectCamera {
    let s = d as f32;
    ProjectCamera::new(c.world_to_camera, c.fx / s, c.fy / s, c.cx / s, c.cy / s, c.width / d, c.height / d)
}

/// The Plücker ray map `[6][s][s]` of camera `c`, the appearance decoder's view input
/// (DESIGN §7): for the ray through the image point at the centre of cell `(i, j)` of an
/// `s × s` grid over the image (`x = (j + ½)·W/s`, `y = (i + ½)·H/s`), the unit world
/// direction `d` in channels 0..3 and the moment `o × d` (`o` the camera centre) in 3..6.
pub fn plucker_map(c: &Camera, s: usize) -> Vec<f32> {
    plucker_map_with(c, s, |origin, d| (origin, d))
}

/// [`plucker_map`] of the rays of `c` in the frame of an avatar at `placement` (the view the
/// appearance decoder learned: the camera relative to the avatar); [`plucker_map`] itself at
/// the identity placement.
pub fn plucker_map_placed(c: &Camera, placement: &Placement, s: usize) -> Vec<f32> {
    if placement.is_identity() {
        return plucker_map(c, s);
    }
    plucker_map_with(c, s, |origin, d| (placement.to_avatar(origin), placement.direction_to_avatar(d)))
}

/// The map of the rays `(origin, unit direction)` of `c`, each mapped by `frame` first.
fn plucker_map_with(c: &Camera, s: usize, frame: impl Fn(Vec3, Vec3) -> (Vec3, Vec3)) -> Vec<f32> {
    let rot_t = c.rotation().transpose();
    let origin = c.centre();
    let mut out = vec![0.0; 6 * s * s];
    for i in 0..s {
        for j in 0..s {
            let x = (j as f32 + 0.5) * c.width as f32 / s as f32;
            let y = (i as f32 + 0.5) * c.height as f32 / s as f32;
            let dir_cam = Vec3::new((x - c.cx) / c.fx, (y - c.cy) / c.fy, 1.0);
            let (o, d) = frame(origin, (rot_t * dir_cam).normalize());
            let m = o.cross(d);
            for (k, v) in [d.x, d.y, d.z, m.x, m.y, m.z].into_iter().enumerate() {
                out[(k * s + i) * s + j] = v;
            }
        }
    }
    out
}
