//! `pt_control`: the path tracer's control kernel (CPU only), source and sink of all
//! transient data (paper section 4).
//!
//! As a source it emits image-sample requests in compact sub-image form (a tile and a sample
//! number) on port `tiles`, sample-major so the image converges evenly, while no more than
//! `max_paths_in_flight` paths are under way (it waits for results otherwise). It receives
//! every stage's [`ControlMsg`]: it adds contributions to a fixed-point framebuffer (exact
//! and order-independent), applies Russian roulette and the depth cap to shaded paths and
//! sends survivors' continuation rays on port `rays`. At the end it writes the framebuffer
//! file named by `output`.
//!
//! | key | type | meaning | default |
//! |---|---|---|---|
//! | `output` | string | framebuffer file to write (`pt_common::film::Image` format) | required |
//! | `spp` | integer > 0 | samples per pixel | the scene's `render.spp` |
//! | `first_sample` | integer | number of the first sample (disjoint ranges for distributed renders) | 0 |
//! | `max_depth` | integer > 0 | path segments including the camera ray | the scene's `render.max_depth` |
//! | `seed` | integer | random seed | 0 |
//! | `tile` | integer > 0 | tile edge in pixels | 16 |
//! | `max_paths_in_flight` | integer > 0 | cap on paths under way | 262144 |
//!
//! ```json
//! {"name": "control", "plugin": "pt_control", "config": {"output": "frame.ocfb", "spp": 64}}
//! ```

use outcore_kernel_api::{export_kernel, InitContext, Kernel, KernelSpec, Outputs, Task};
use pt_common::film::{Film, Image};
use pt_common::integrator::continue_path;
use pt_common::items::{ControlMsg, RayItem, TileRequest, MSG_ESCAPED, MSG_SHADED};
use pt_common::scene::{parse_config, Scene};
use serde::Deserialize;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {
    output: String,
    spp: Option<u32>,
    #[serde(default)]
    first_sample: u32,
    max_depth: Option<u32>,
    #[serde(default)]
    seed: u32,
    #[serde(default = "default_tile")]
    tile: u32,
    #[serde(default = "default_cap")]
    max_paths_in_flight: u64,
}

fn default_tile() -> u32 {
    16
}
fn default_cap() -> u64 {
    1 << 18
}

struct Control {
    output: String,
    width: u32,
    height: u32,
    spp: u32,
    first_sample: u32,
    max_depth: u32,
    seed: u32,
    tile: u32,
    tiles_x: u32,
    tiles_per_sample: u64,
    cap: u64,
    next_request: AtomicU64,
    in_flight: AtomicU64,
    finished: AtomicU64,
    film: Film,
}

impl Control {
    fn total_paths(&self) -> u64 {
        self.width as u64 * self.height as u64 * self.spp as u64
    }

    fn request(&self, r: u64) -> TileRequest {
        let sample = (r / self.tiles_per_sample) as u32 + self.first_sample;
        let t = (r % self.tiles_per_sample) as u32;
        let (x0, y0) = (
            (t % self.tiles_x) * self.tile,
            (t / self.tiles_x) * self.tile,
        );
        TileRequest {
            x0,
            y0,
            w: self.tile.min(self.width - x0),
            h: self.tile.min(self.height - y0),
            sample,
            reserved: [0; 3],
        }
    }

    fn pump(&self, out: &mut Outputs<'_>) -> Result<(), String> {
        let total = self.tiles_per_sample * self.spp as u64;
        let tile_paths = (self.tile * self.tile) as u64;
        let mut tiles = Vec::new();
        while tiles.len() < 256 {
            // Reserve a full tile's paths under the cap atomically (pumps may run at once);
            // an empty pipeline always takes one tile, however small the cap.
            let cap = self.cap;
            let reserved = self.in_flight.fetch_update(Relaxed, Relaxed, |f| {
                (f == 0 || f + tile_paths <= cap).then_some(f + tile_paths)
            });
            if reserved.is_err() {
                break;
            }
            let r = self.next_request.fetch_add(1, Relaxed);
            if r >= total {
                self.in_flight.fetch_sub(tile_paths, Relaxed);
                break;
            }
            let req = self.request(r);
            // Edge tiles are smaller: give back what they do not use.
            self.in_flight
                .fetch_sub(tile_paths - (req.w * req.h) as u64, Relaxed);
            tiles.push(req);
        }
        out.extend(0, &tiles)?;
        if self.next_request.load(Relaxed) >= total {
            out.source_done();
        } else if tiles.is_empty() {
            out.source_wait();
        }
        Ok(())
    }
}

impl Kernel for Control {
    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String> {
        let c: Config = parse_config(ctx.config_json)?;
        let scene = Scene::from_application_json(ctx.application_json)?;
        let (width, height) = (scene.camera.width, scene.camera.height);
        let spp = c.spp.unwrap_or(scene.render.spp);
        let max_depth = c.max_depth.unwrap_or(scene.render.max_depth);
        if spp == 0 || max_depth == 0 || c.tile == 0 || c.max_paths_in_flight == 0 {
            return Err(
                "config: spp, max_depth, tile and max_paths_in_flight must be positive".into(),
            );
        }
        let tiles_x = width.div_ceil(c.tile);
        let tiles_per_sample = tiles_x as u64 * height.div_ceil(c.tile) as u64;
        let spec = KernelSpec::new(std::mem::size_of::<ControlMsg>() as u32)
            .port("tiles", std::mem::size_of::<TileRequest>() as u32)
            .port("rays", std::mem::size_of::<RayItem>() as u32)
            .source();
        let zero = || AtomicU64::new(0);
        Ok((
            Control {
                output: c.output,
                width,
                height,
                spp,
                first_sample: c.first_sample,
                max_depth,
                seed: c.seed,
                tile: c.tile,
                tiles_x,
                tiles_per_sample,
                cap: c.max_paths_in_flight,
                next_request: zero(),
                in_flight: zero(),
                finished: zero(),
                film: Film::new(width, height),
            },
            spec,
        ))
    }

    fn execute(&self, task: &Task<'_>, out: &mut Outputs<'_>) -> Result<(), String> {
        if task.pump {
            return self.pump(out);
        }
        let pixels = self.width * self.height;
        let mut rays = Vec::new();
        let mut finished = 0u64;
        for msg in task.items.cast::<ControlMsg>()? {
            let pixel = msg.next.path.pixel;
            if pixel >= pixels {
                return Err(format!("message for pixel {pixel}, the image has {pixels}"));
            }
            self.film.add(pixel, msg.contribution);
            match msg.kind {
                MSG_ESCAPED => finished += 1,
                MSG_SHADED => match continue_path(msg, self.max_depth, self.seed) {
                    Some(ray) => rays.push(ray),
                    None => finished += 1,
                },
                _ => {}
            }
        }
        out.extend(1, &rays)?;
        self.in_flight.fetch_sub(finished, Relaxed);
        let done = self.finished.fetch_add(finished, Relaxed) + finished;
        out.progress(done, self.total_paths());
        Ok(())
    }

    fn finish(&self) -> Result<Option<String>, String> {
        let image = Image {
            width: self.width,
            height: self.height,
            spp: self.spp,
            rgb: self.film.resolve(self.spp),
        };
        image
            .write(std::path::Path::new(&self.output))
            .map_err(|e| format!("cannot write {}: {e}", self.output))?;
        Ok(Some(format!(
            r#"{{"paths": {}, "clamped_channels": {}, "output": {}}}"#,
            self.finished.load(Relaxed),
            self.film.clamped(),
            serde_json::Value::String(self.output.clone())
        )))
    }
}

export_kernel!(Control);
