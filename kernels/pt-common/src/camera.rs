//! The pinhole camera: looks at `target` with `up`, world right-handed, row 0 at the top,
//! image not mirrored (looking down +z with +y up, world +x appears on the left) unless the
//! camera says `mirror`.

use crate::lanes::{F, V};
use crate::scene;
use glam::Vec3;

/// A camera ready to generate rays.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    eye: Vec3,
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    tan_half: f32,
    aspect: f32,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
}

impl Camera {
    /// Builds the camera; an error for a degenerate view.
    pub fn new(c: &scene::Camera) -> Result<Camera, String> {
        for (name, v) in [("eye", c.eye), ("target", c.target), ("up", c.up)] {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(format!(
                    "camera: {name} {v:?} is not finite (f32 holds magnitudes up to about 3.4e38)"
                ));
            }
        }
        let eye = Vec3::from(c.eye);
        let forward = (Vec3::from(c.target) - eye).normalize_or_zero();
        let right = forward.cross(Vec3::from(c.up)).normalize_or_zero();
        if forward == Vec3::ZERO || right == Vec3::ZERO {
            return Err(
                "camera: eye equals target, or up is parallel to the view direction".into(),
            );
        }
        if !(c.fov_y_deg > 0.0 && c.fov_y_deg < 180.0) || c.width == 0 || c.height == 0 {
            return Err("camera: fov_y_deg must be in (0, 180) and the image non-empty".into());
        }
        Ok(Camera {
            eye,
            forward,
            right: if c.mirror { -right } else { right },
            up: right.cross(forward),
            tan_half: (c.fov_y_deg.to_radians() * 0.5).tan(),
            aspect: c.width as f32 / c.height as f32,
            width: c.width,
            height: c.height,
        })
    }

    /// The ray through image position `(x, y)` in pixels (continuous; `(0, 0)` is the top
    /// left corner of the image): origin and unit direction.
    pub fn ray(&self, x: f32, y: f32) -> (Vec3, Vec3) {
        (self.eye, self.ray_lanes(F([x]), F([y])).at(0))
    }
}

impl Camera {
    /// The origin of every ray.
    pub fn eye(&self) -> Vec3 {
        self.eye
    }

    /// [`Camera::ray`]'s directions for any number of image positions at once (the origin
    /// is the eye for every lane).
    #[inline]
    pub fn ray_lanes<const N: usize>(&self, x: F<N>, y: F<N>) -> V<N> {
        let sx = (2.0 * x / self.width as f32 - 1.0) * self.tan_half * self.aspect;
        let sy = (1.0 - 2.0 * y / self.height as f32) * self.tan_half;
        (V::splat(self.forward) + V::splat(self.right) * sx + V::splat(self.up) * sy).normalize()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cornell_view_is_not_mirrored() {
        let c = Camera::new(&scene::Camera {
            eye: [278.0, 273.0, -800.0],
            target: [278.0, 273.0, 0.0],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 39.3,
            width: 512,
            height: 512,
            mirror: false,
        })
        .unwrap();
        let (_, left) = c.ray(0.0, 256.0);
        let (_, top) = c.ray(256.0, 0.0);
        assert!(
            left.x > 0.0,
            "the left of the image looks towards +x (the red wall)"
        );
        assert!(top.y > 0.0, "row 0 is the top");
    }

    #[test]
    fn a_mirrored_camera_swaps_left_and_right_only() {
        let camera = |mirror| {
            Camera::new(&scene::Camera {
                eye: [0.0, 0.0, -5.0],
                target: [0.0, 0.0, 0.0],
                up: [0.0, 1.0, 0.0],
                fov_y_deg: 40.0,
                width: 64,
                height: 32,
                mirror,
            })
            .unwrap()
        };
        let (plain, mirrored) = (camera(false), camera(true));
        for (x, y) in [(3.0, 5.0), (60.5, 1.0), (32.0, 16.0)] {
            let (o, a) = plain.ray(x, y);
            let (o2, b) = mirrored.ray(x, y);
            assert_eq!(o, o2);
            assert!(
                (a.x + b.x).abs() < 1e-6 && (a.y - b.y).abs() < 1e-6 && (a.z - b.z).abs() < 1e-6,
                "{a} against {b}"
            );
        }
        assert!(
            mirrored.ray(0.0, 16.0).1.x < 0.0,
            "its left looks towards -x"
        );
    }
}
