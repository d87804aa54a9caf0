//! Eye rays: a tile and a sample number expanded into camera rays, one pixel at a time or
//! eight (`eye_ray_lanes`).

#[allow(unused_imports)]
use super::*;

/// The camera rays of a tile request, one per pixel in scanline order, for its sample number.
pub fn eye_rays<'a>(
    req: &'a TileRequest,
    camera: &'a Camera,
    seed: u32,
) -> impl Iterator<Item = RayItem> + 'a {
    (req.y0..req.y0 + req.h).flat_map(move |y| {
        (req.x0..req.x0 + req.w).map(move |x| {
            let pixel = y * camera.width + x;
            let jx = uniform(seed, pixel, req.sample, 0, Purpose::PixelX);
            let jy = uniform(seed, pixel, req.sample, 0, Purpose::PixelY);
            let (org, dir) = camera.ray(x as f32 + jx, y as f32 + jy);
            RayItem {
                ray: Ray {
                    org: org.into(),
                    t_enter: 0.0,
                    dir: dir.into(),
                    t_max: f32::INFINITY,
                },
                path: PathState {
                    pixel,
                    sample: req.sample,
                    depth: 1,
                    flags: 0,
                    throughput: [1.0; 3],
                    bsdf_pdf: 0.0,
                },
            }
        })
    })
}

/// The camera rays of row `y` of a tile request from column `x` on, at most [`LANES`] of
/// them (to the tile's right edge): [`eye_rays`]' rays for those pixels, computed eight
/// lanes at once with the same float operations, so the same bits. Returns the rays and how
/// many there are.
pub fn eye_ray_lanes(
    req: &TileRequest,
    camera: &Camera,
    seed: u32,
    x: u32,
    y: u32,
) -> ([RayItem; LANES], usize) {
    let n = (req.x0 + req.w).saturating_sub(x).min(LANES as u32) as usize;
    let column = U8::from_fn(|l| x + l as u32);
    let pixel = U8::from_fn(|l| y * camera.width + x + l as u32);
    let (sample, bounce) = (U8::splat(req.sample), U8::splat(0));
    let jx = uniform8(seed, pixel, sample, bounce, Purpose::PixelX);
    let jy = uniform8(seed, pixel, sample, bounce, Purpose::PixelY);
    let dir = camera.ray_lanes(column.to_f32() + jx, F8::splat(y as f32) + jy);
    let org = camera.eye();
    let mut rays = [RayItem::default(); LANES];
    for (l, r) in rays.iter_mut().enumerate().take(n) {
        *r = RayItem {
            ray: Ray {
                org: org.into(),
                t_enter: 0.0,
                dir: dir.at(l).into(),
                t_max: f32::INFINITY,
            },
            path: PathState {
                pixel: pixel.0[l],
                sample: req.sample,
                depth: 1,
                flags: 0,
                throughput: [1.0; 3],
                bsdf_pdf: 0.0,
            },
        };
    }
    (rays, n)
}
