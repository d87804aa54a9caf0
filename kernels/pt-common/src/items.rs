//! Transient item layouts: the flat structs that travel between the kernels of Figure 3.
//!
//! Each is `#[repr(C)]`, plain old data, a multiple of 16 bytes, and carries a pixel index
//! and sample number instead of pointers (pbrt-v4's wavefront work items are the model).

use bytemuck::{Pod, Zeroable};

/// The state a path carries from vertex to vertex.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PathState {
    /// Pixel index `y * width + x`.
    pub pixel: u32,
    /// Sample number within the pixel.
    pub sample: u32,
    /// Path segments so far, counting the ray being traced (the camera ray is depth 1).
    pub depth: u32,
    /// Product of the squared relative indices of the refractions so far (1 for the camera
    /// ray): radiance through an interface is scaled by `1 / eta^2` and back on the way out,
    /// so Russian roulette weighs the throughput times this rather than the throughput.
    pub eta_scale: f32,
    /// Product of BSDF weights so far.
    pub throughput: [f32; 3],
    /// Solid-angle pdf of the BSDF sample that made the current ray; 0 for the camera ray.
    pub bsdf_pdf: f32,
}

/// A ray segment.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Ray {
    /// Origin.
    pub org: [f32; 3],
    /// Distance along the ray at which the current chunk's search starts (chunk walk state).
    pub t_enter: f32,
    /// Unit direction.
    pub dir: [f32; 3],
    /// End of the segment (infinite for path rays).
    pub t_max: f32,
}

/// A path ray to trace (input of ray tracing).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RayItem {
    /// The ray.
    pub ray: Ray,
    /// Its path.
    pub path: PathState,
}

/// A request for the eye rays of a sub-image and one sample number (input of eye-ray
/// generation; the paper's "compact sub-image" form).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct TileRequest {
    /// Left column.
    pub x0: u32,
    /// Top row.
    pub y0: u32,
    /// Width in pixels.
    pub w: u32,
    /// Height in pixels.
    pub h: u32,
    /// Sample number.
    pub sample: u32,
    /// Reserved, zero.
    pub reserved: [u32; 3],
}

/// [`HitItem::flags`]: `albedo` holds a texture lookup.
pub const HIT_ALBEDO_SET: u32 = 1;

/// A ray's closest hit (input of the material stages and of light sampling).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct HitItem {
    /// The ray; `t_max` is the hit distance.
    pub ray: Ray,
    /// Its path.
    pub path: PathState,
    /// Geometric normal (unit, the triangle's counter-clockwise side).
    pub ng: [f32; 3],
    /// Material index.
    pub material: u32,
    /// Shading normal (unit).
    pub ns: [f32; 3],
    /// Reserved, zero.
    pub reserved4: u32,
    /// Texture coordinates.
    pub uv: [f32; 2],
    /// [`HIT_ALBEDO_SET`].
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Diffuse albedo from a texture stage (valid with [`HIT_ALBEDO_SET`]).
    pub albedo: [f32; 3],
    /// Reserved, zero.
    pub reserved2: u32,
    /// Surface tangent (unit, orthogonal to `ns`), orienting anisotropic BSDFs.
    pub tangent: [f32; 3],
    /// Reserved, zero.
    pub reserved3: u32,
}

/// A shadow ray carrying the contribution it delivers if unoccluded (input of shadow tracing).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ShadowItem {
    /// The segment; `t_max` stops short of the light.
    pub ray: Ray,
    /// Radiance delivered to the pixel if unoccluded.
    pub contribution: [f32; 3],
    /// Pixel index.
    pub pixel: u32,
    /// Sample number.
    pub sample: u32,
    /// Depth of the path vertex that sampled the light.
    pub depth: u32,
    /// [`SHADOW_SKY`] or 0.
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// [`ShadowItem::flags`]: the ray samples the environment image, whose radiance along it the
/// contribution is still to be multiplied by (the sky stage does that before it is traced).
pub const SHADOW_SKY: u32 = 1;

/// [`ControlMsg::kind`]: the path's ray left the scene.
pub const MSG_ESCAPED: u32 = 1;
/// [`ControlMsg::kind`]: a surface was shaded; `contribution` is emission, `next` a proposed
/// continuation when `flags` has [`MSG_CONTINUE`].
pub const MSG_SHADED: u32 = 2;
/// [`ControlMsg::kind`]: an unoccluded light sample; add `contribution`.
pub const MSG_LIGHT: u32 = 3;
/// [`ControlMsg::kind`]: a light sample that was occluded or faced away.
pub const MSG_OCCLUDED: u32 = 4;
/// [`ControlMsg::kind`]: an escaped ray that the sky stage has given the environment image's
/// light; add `contribution`, and the path ends.
pub const MSG_SKY: u32 = 5;
/// [`ControlMsg::flags`]: `next` is a valid continuation ray.
pub const MSG_CONTINUE: u32 = 1;
/// [`ControlMsg::flags`] of a shaded result: the hit was also sent for a light sample, whose
/// result (a [`MSG_LIGHT`] or [`MSG_OCCLUDED`] message) is still to come.
pub const MSG_LIGHT_REQUESTED: u32 = 2;

/// What the control kernel receives from every other stage.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ControlMsg {
    /// One of the `MSG_*` kinds.
    pub kind: u32,
    /// [`MSG_CONTINUE`].
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: [u32; 2],
    /// Radiance to add to the pixel.
    pub contribution: [f32; 3],
    /// Reserved, zero.
    pub reserved2: u32,
    /// The continuation ray (for [`MSG_SHADED`]), else the path's last ray; its `path` names
    /// the pixel and sample in every case.
    pub next: RayItem,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_are_16_byte_multiples() {
        assert_eq!(std::mem::size_of::<PathState>(), 32);
        assert_eq!(std::mem::size_of::<RayItem>(), 64);
        assert_eq!(std::mem::size_of::<TileRequest>(), 32);
        assert_eq!(std::mem::size_of::<HitItem>(), 144);
        assert_eq!(std::mem::size_of::<ShadowItem>(), 64);
        assert_eq!(std::mem::size_of::<ControlMsg>(), 96);
    }
}
