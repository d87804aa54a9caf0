//! Eye rays: a tile and a sample number expanded into camera rays, for any number of
//! pixels of a row at once (`eye_ray_lanes`; the kernels take eight, `eye_rays` one).

#[allow(unused_imports)]
use super::*;

/// The camera rays of a tile request, one per pixel in scanline order, for its sample number.
pub fn eye_rays<'a>(
    req: &'a TileRequest,
    camera: &'a Camera,
    sampler: Sampler,
) -> impl Iterator<Item = RayItem> + 'a {
    (req.y0..req.y0 + req.h)
        .flat_map(move |y| (req.x0..req.x0 + req.w).map(move |x| (x, y)))
        .map(move |(x, y)| eye_ray_lanes::<1>(req, camera, sampler, x, y).0[0])
}

/// The camera rays of row `y` of a tile request from column `x` on, at most `N` of them (to
/// the tile's right edge). Returns the rays and how many there are.
#[inline]
pub fn eye_ray_lanes<const N: usize>(
    req: &TileRequest,
    camera: &Camera,
    sampler: Sampler,
    x: u32,
    y: u32,
) -> ([RayItem; N], usize) {
    let n = (req.x0 + req.w).saturating_sub(x).min(N as u32) as usize;
    let column = U::<N>::from_fn(|l| x + l as u32);
    let pixel = U::<N>::from_fn(|l| y * camera.width + x + l as u32);
    let (sample, bounce) = (U::splat(req.sample), U::splat(0));
    let (jx, jy) = uniform_pair_lanes(
        sampler,
        pixel,
        sample,
        bounce,
        Purpose::PixelX,
        Purpose::PixelY,
    );
    // A pinhole draws no lens sample, so its images do not depend on the lens's numbers.
    let (lu, lv) = if camera.has_lens() {
        uniform_pair_lanes(
            sampler,
            pixel,
            sample,
            bounce,
            Purpose::LensU,
            Purpose::LensV,
        )
    } else {
        (F::splat(0.0), F::splat(0.0))
    };
    let (org, dir) = camera.rays_lanes(column.to_f32() + jx, F::splat(y as f32) + jy, lu, lv);
    let mut rays = [RayItem::default(); N];
    for (l, r) in rays.iter_mut().enumerate().take(n) {
        *r = RayItem {
            ray: Ray {
                org: org.at(l).into(),
                t_enter: 0.0,
                dir: dir.at(l).into(),
                t_max: f32::INFINITY,
            },
            path: PathState {
                pixel: pixel.0[l],
                sample: req.sample,
                depth: 1,
                eta_scale: 1.0,
                throughput: [1.0; 3],
                bsdf_pdf: 0.0,
            },
        };
    }
    (rays, n)
}
