//! The camera outcore renders from pbrt's settings: `LookAt` taken as written, any other
//! camera transform recovered from its matrix (mirrored where it keeps handedness), the
//! field of view on the shorter image axis, the screen window, and the thin lens
//! (`lensradius`, `focaldistance`, in camera-space units, taken as world units).

use super::*;

pub(super) struct CameraSettings {
    pub(super) camera_from_world: DMat4,
    pub(super) hint: Hint,
    pub(super) fov: f32,
    /// `screenwindow` (x0, x1, y0, y1), and where the camera was declared, for the warning
    /// when it cannot be honoured.
    pub(super) window: Option<([f64; 4], PathBuf, At)>,
    /// `lensradius` and `focaldistance`.
    pub(super) lens: (f32, f32),
}

/// pbrt's `LookAt` (camera from world): the camera at `eye` looking at `target`, `up` up,
/// its +x to the right of the view in pbrt's left-handed camera space.
pub(super) fn look_at(eye: DVec3, target: DVec3, up: DVec3) -> Result<DMat4, String> {
    let dir = (target - eye).normalize_or_zero();
    let right = up.normalize_or_zero().cross(dir).normalize_or_zero();
    if dir == DVec3::ZERO || right == DVec3::ZERO {
        return Err("LookAt: the eye is the point looked at, or up is along the view".into());
    }
    let new_up = dir.cross(right);
    let world_from_camera = DMat4::from_cols(
        right.extend(0.0),
        new_up.extend(0.0),
        dir.extend(0.0),
        eye.extend(1.0),
    );
    Ok(world_from_camera.inverse())
}

impl<E: FnMut(InputTri) -> Result<(), PreprocessError>> Run<'_, E> {
    /// The screen window's half height, in units of `tan(fov / 2)`: pbrt's default spans
    /// [-1, 1] on the image's shorter axis. A `screenwindow` centred and of the image's
    /// shape narrows or widens the view; [`Self::check_screen_window`] has warned of any
    /// other, which is rendered as the default.
    pub(super) fn window_half_height(&self) -> f64 {
        let (w, h) = (f64::from(self.resolution.0), f64::from(self.resolution.1));
        let default = if h <= w { 1.0 } else { h / w };
        match self.camera.as_ref().and_then(|c| c.window.as_ref()) {
            Some(([x0, x1, y0, y1], _, _)) if window_is_centred_image(*x0, *x1, *y0, *y1, w, h) => {
                *y1
            }
            _ => default,
        }
    }

    /// Warns of a `screenwindow` that is off-centre or not of the image's shape (a shifted
    /// or stretched view, which outcore's camera cannot take).
    pub(super) fn check_screen_window(&mut self) -> Result<(), PreprocessError> {
        let (w, h) = (f64::from(self.resolution.0), f64::from(self.resolution.1));
        let Some(([x0, x1, y0, y1], file, at)) =
            self.camera.as_ref().and_then(|c| c.window.clone())
        else {
            return Ok(());
        };
        if window_is_centred_image(x0, x1, y0, y1, w, h) {
            return Ok(());
        }
        match self.warn(
            "Camera: an off-centre or stretched screenwindow is rendered as the default one".into(),
            &file,
            at,
        ) {
            Ok(()) => Ok(()),
            Err(Failure::Here(m) | Failure::Warning(m)) => Err(PreprocessError::new(&file, m)),
            Err(Failure::Nested(e)) => Err(e),
        }
    }

    pub(super) fn final_camera(&self) -> Result<Camera, String> {
        let (w, h) = self.resolution;
        let settings = self.camera.as_ref();
        let fov = settings.map_or(90.0, |c| c.fov);
        // pbrt's fov spans the window's [-1, 1], by default the shorter image axis.
        let half = self.window_half_height();
        let fov_y = if half == 1.0 {
            fov
        } else {
            (2.0 * ((f64::from(fov).to_radians() * 0.5).tan() * half).atan()).to_degrees() as f32
        };
        let hint = settings.map_or(Hint::Identity, |c| c.hint);
        let (eye, target, up, mirror) = match hint {
            Hint::LookAt {
                eye,
                target,
                up,
                mirror,
            } => (eye, target, up, mirror),
            _ => {
                let world_from_camera = settings
                    .map_or(DMat4::IDENTITY, |c| c.camera_from_world)
                    .inverse();
                let eye = world_from_camera.transform_point3(DVec3::ZERO);
                let dir = world_from_camera
                    .transform_vector3(DVec3::Z)
                    .normalize_or_zero();
                let up = world_from_camera.transform_vector3(DVec3::Y);
                if !eye.is_finite() || dir == DVec3::ZERO {
                    return Err("the camera's transform is singular".into());
                }
                // A transform that keeps handedness maps pbrt's left-handed camera space to
                // a mirror image of outcore's view.
                let mirror = glam::DMat3::from_mat4(world_from_camera).determinant() > 0.0;
                let f = |v: DVec3| v.as_vec3().to_array();
                (f(eye), f(eye + dir), f(up), mirror)
            }
        };
        let (aperture_radius, focus_distance) = settings.map_or((0.0, 0.0), |c| c.lens);
        Ok(Camera {
            eye,
            target,
            up,
            fov_y_deg: fov_y,
            width: w,
            height: h,
            mirror,
            aperture_radius,
            focus_distance: if aperture_radius > 0.0 {
                focus_distance
            } else {
                0.0
            },
        })
    }
}

/// Whether the screen window (x0, x1, y0, y1) is centred and of the `w` x `h` image's shape.
fn window_is_centred_image(x0: f64, x1: f64, y0: f64, y1: f64, w: f64, h: f64) -> bool {
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * a.abs().max(b.abs());
    close(x0, -x1) && close(y0, -y1) && close(x1 / y1, w / h)
}
