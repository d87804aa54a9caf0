//! Image error against a reference, as `../shared/peers/mitsuba/compare.py` defines it:
//! relMSE = mean((x - r)^2 / (r^2 + 0.01)) over all pixels and channels, "corrected" by
//! subtracting the reference's own noise (mean(var_r / (r^2 + 0.01))).

use std::path::Path;

/// An RGB float image.
pub struct Rgb {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// Row-major RGB.
    pub data: Vec<f32>,
}

/// Reads the first RGB(A) layer of an EXR.
pub fn read_exr(path: &Path) -> Result<Rgb, String> {
    use exr::prelude::*;
    let image = read_first_rgba_layer_from_file(
        path,
        |res, _| {
            (
                res.width(),
                res.height(),
                vec![0f32; res.width() * res.height() * 3],
            )
        },
        |(w, _, data), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            let i = (pos.y() * *w + pos.x()) * 3;
            data[i] = r;
            data[i + 1] = g;
            data[i + 2] = b;
        },
    )
    .map_err(|e| format!("{}: {e}", path.display()))?;
    let (width, height, data) = image.layer_data.channel_data.pixels;
    Ok(Rgb {
        width,
        height,
        data,
    })
}

/// Error metrics of an image against a reference.
#[derive(Clone, Copy, Debug)]
pub struct Metrics {
    /// relMSE.
    pub rel_mse: f64,
    /// relMSE minus the reference's own noise (needs the variance image).
    pub rel_mse_corrected: f64,
    /// Per-channel mean of the image divided by the reference's, minus one.
    pub mean_ratio_error: [f64; 3],
}

/// Compares `x` with reference `r` (and its per-pixel variance `var`, if known).
pub fn compare(x: &Rgb, r: &Rgb, var: Option<&Rgb>) -> Result<Metrics, String> {
    if (x.width, x.height) != (r.width, r.height) {
        return Err(format!(
            "image is {}x{}, reference {}x{}",
            x.width, x.height, r.width, r.height
        ));
    }
    let n = r.data.len() as f64;
    let (mut rel, mut noise) = (0.0, 0.0);
    let (mut sx, mut sr) = ([0f64; 3], [0f64; 3]);
    for i in 0..r.data.len() {
        let (xv, rv) = (x.data[i] as f64, r.data[i] as f64);
        let w = 1.0 / (rv * rv + 0.01);
        rel += (xv - rv) * (xv - rv) * w;
        if let Some(v) = var {
            noise += v.data[i] as f64 * w;
        }
        sx[i % 3] += xv;
        sr[i % 3] += rv;
    }
    Ok(Metrics {
        rel_mse: rel / n,
        rel_mse_corrected: (rel - noise) / n,
        mean_ratio_error: [0, 1, 2].map(|c| sx[c] / sr[c] - 1.0),
    })
}
