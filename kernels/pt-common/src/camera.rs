//! The perspective camera: looks at `target` with `up`, world right-handed, row 0 at the top,
//! image not mirrored (looking down +z with +y up, world +x appears on the left) unless the
//! camera says `mirror`. A pinhole, or a thin lens of `aperture_radius` focused on the plane
//! `focus_distance` along the view (as Mitsuba 3's `thinlens` and pbrt-v4's perspective
//! camera with `lensradius` and `focaldistance`).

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
    /// The lens's radius (0: a pinhole).
    lens_radius: f32,
    /// Distance along `forward` of the plane in focus.
    focus: f32,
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
        for (name, v) in [
            ("aperture_radius", c.aperture_radius),
            ("focus_distance", c.focus_distance),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(format!("camera: {name} {v} must be finite and at least 0"));
            }
        }
        let focus = match c.focus_distance {
            0.0 => (Vec3::from(c.target) - eye).length(),
            given => given,
        };
        Ok(Camera {
            eye,
            forward,
            right: if c.mirror { -right } else { right },
            up: right.cross(forward),
            tan_half: (c.fov_y_deg.to_radians() * 0.5).tan(),
            aspect: c.width as f32 / c.height as f32,
            lens_radius: c.aperture_radius,
            focus,
            width: c.width,
            height: c.height,
        })
    }

    /// The pinhole ray through image position `(x, y)` in pixels (continuous; `(0, 0)` is
    /// the top left corner of the image): origin and unit direction.
    pub fn ray(&self, x: f32, y: f32) -> (Vec3, Vec3) {
        (self.eye, self.ray_lanes(F([x]), F([y])).at(0))
    }
}

impl Camera {
    /// The centre of the lens, and the origin of every ray of a pinhole.
    pub fn eye(&self) -> Vec3 {
        self.eye
    }

    /// Whether the camera has a lens to sample (rays start off the eye).
    pub fn has_lens(&self) -> bool {
        self.lens_radius > 0.0
    }

    /// Origins and unit directions of the rays through image positions `(x, y)` (as
    /// [`Camera::ray_lanes`]) from the points of the lens that `(u, v)` in `[0, 1)^2` pick
    /// uniformly over its disk: each ray passes through the point of the plane in focus
    /// that the pinhole ray through `(x, y)` meets. A pinhole ignores `(u, v)`.
    #[inline]
    pub fn rays_lanes<const N: usize>(&self, x: F<N>, y: F<N>, u: F<N>, v: F<N>) -> (V<N>, V<N>) {
        let dir = self.ray_lanes(x, y);
        let eye = V::splat(self.eye);
        if !self.has_lens() {
            return (eye, dir);
        }
        let focused = eye + dir * (F::splat(self.focus) / dir.dot(V::splat(self.forward)));
        let disk: [(f32, f32); N] = std::array::from_fn(|l| concentric_disk(u.0[l], v.0[l]));
        let (lx, ly) = (F::from_fn(|l| disk[l].0), F::from_fn(|l| disk[l].1));
        let radius = F::splat(self.lens_radius);
        let org = eye + V::splat(self.right) * (lx * radius) + V::splat(self.up) * (ly * radius);
        (org, (focused - org).normalize())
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

/// Shirley and Chiu's concentric map of the unit square onto the unit disk: uniform, and
/// neighbouring points stay neighbours.
fn concentric_disk(u: f32, v: f32) -> (f32, f32) {
    let (a, b) = (2.0 * u - 1.0, 2.0 * v - 1.0);
    if a == 0.0 && b == 0.0 {
        return (0.0, 0.0);
    }
    let (r, phi) = if a.abs() > b.abs() {
        (a, std::f32::consts::FRAC_PI_4 * (b / a))
    } else {
        (
            b,
            std::f32::consts::FRAC_PI_2 - std::f32::consts::FRAC_PI_4 * (a / b),
        )
    };
    (r * phi.cos(), r * phi.sin())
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
            ..Default::default()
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
                ..Default::default()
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

    #[test]
    fn a_thin_lens_focuses_its_rays_on_the_plane_in_focus() {
        let make = |aperture_radius, focus_distance| {
            Camera::new(&scene::Camera {
                eye: [0.0, 1.0, -4.0],
                target: [0.0, 1.0, 0.0],
                up: [0.0, 1.0, 0.0],
                fov_y_deg: 45.0,
                width: 40,
                height: 30,
                aperture_radius,
                focus_distance,
                ..Default::default()
            })
            .unwrap()
        };
        let (pinhole, lens) = (make(0.0, 0.0), make(0.25, 6.0));
        let (x, y) = (F([3.5, 20.0, 39.0, 0.25]), F([1.0, 15.0, 29.5, 7.0]));
        let (u, v) = (F([0.1, 0.5, 0.9, 0.99]), F([0.7, 0.5, 0.05, 0.3]));
        let (org, dir) = pinhole.rays_lanes(x, y, u, v);
        for l in 0..4 {
            assert_eq!(
                (org.at(l), dir.at(l)),
                pinhole.ray(x.0[l], y.0[l]),
                "a pinhole ignores the lens"
            );
        }
        let (org, dir) = lens.rays_lanes(x, y, u, v);
        let (_, swapped) = lens.rays_lanes(x, y, v, u);
        for l in 0..4 {
            let (o, d) = (org.at(l), dir.at(l));
            assert!((d.length() - 1.0).abs() < 1e-5);
            let off = o - Vec3::new(0.0, 1.0, -4.0);
            assert!(
                off.z.abs() < 1e-6 && off.length() <= 0.25 + 1e-6,
                "on the lens: {off}"
            );
            // Through the plane z = 2 (6 along the view), where the pinhole ray meets it.
            let (_, p) = lens.ray(x.0[l], y.0[l]);
            let want = Vec3::new(0.0, 1.0, -4.0) + p * (6.0 / p.z);
            let got = o + d * ((2.0 - o.z) / d.z);
            assert!((got - want).length() < 1e-4, "{got} against {want}");
            assert!(swapped.at(l) != d || u.0[l] == v.0[l]);
        }
    }

    #[test]
    fn the_concentric_map_stays_in_the_disk_and_covers_it_evenly() {
        let n = 64;
        let mut inner = 0;
        for i in 0..n {
            for j in 0..n {
                let (x, y) =
                    concentric_disk((i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32);
                let r2 = x * x + y * y;
                assert!(r2 <= 1.0 + 1e-6);
                inner += usize::from(r2 < 0.25);
            }
        }
        // A quarter of the disk's area lies within half its radius.
        let share = inner as f32 / (n * n) as f32;
        assert!((share - 0.25).abs() < 0.01, "{share}");
    }

    #[test]
    fn bad_lens_settings_are_refused() {
        for (a, f) in [(-1.0, 0.0), (f32::NAN, 0.0), (1.0, f32::INFINITY)] {
            let e = Camera::new(&scene::Camera {
                eye: [0.0, 0.0, -1.0],
                up: [0.0, 1.0, 0.0],
                fov_y_deg: 30.0,
                width: 4,
                height: 4,
                aperture_radius: a,
                focus_distance: f,
                ..Default::default()
            })
            .unwrap_err();
            assert!(e.contains("must be finite and at least 0"), "{e}");
        }
    }
}
