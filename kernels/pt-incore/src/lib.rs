//! `pt-incore`: the paper's "standard path tracer", the baseline outcore is measured against.
//!
//! One monolithic loop per thread, path by path, over the same preprocessed scene files as
//! the kernel pipeline: every chunk file is memory-mapped and the operating system pages it
//! in on demand. It calls the same `pt_common` stage functions in the same order per path
//! (walk from chunk to chunk, closest hit, texture, shade, light sample, shadow walk, Russian
//! roulette), and accumulates in the same fixed-point film, so with the same seed its image is
//! bit-identical to the pipeline's.
//!
//! It refuses bad data as the pipeline does: at open, each chunk file's name must stay in
//! the directory, its size, header and checksum must match the manifest (one read of every
//! byte, before the render's clock starts; demand paging then reads them again as rays need
//! them), and geometry chunks are parsed whole, BVH links checked. A chunk file truncated by
//! another process during the render cannot be caught this way: the mapping then faults
//! (SIGBUS), as any memory-mapped reader does; the pipeline, which reads, is not exposed.

use memmap2::Mmap;
use pt_common::camera::Camera;
use pt_common::film::{Film, Image};
use pt_common::geometry::{GeometryChunk, SmallChunkTable};
use pt_common::integrator::{self, Shading};
use pt_common::items::{HitItem, Ray, RayItem, ShadowItem, TileRequest, HIT_ALBEDO_SET};
use pt_common::lights::LightTable;
use pt_common::scene::Scene;
use pt_common::texture;
use pt_common::toplevel::Partition;
use pt_common::wide::WideBvh;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

const HEADER: usize = 64;

/// Render settings.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Samples per pixel.
    pub spp: u32,
    /// First sample number.
    pub first_sample: u32,
    /// Maximum path segments.
    pub max_depth: u32,
    /// Seed.
    pub seed: u32,
    /// How the samples draw their numbers.
    pub sampler: pt_common::rng::SamplerKind,
    /// Threads (0 = all cores).
    pub threads: usize,
}

/// Counters of a render.
#[derive(Clone, Debug, Default)]
pub struct Counts {
    /// Paths traced.
    pub paths: u64,
    /// Path and shadow rays traced.
    pub rays: u64,
    /// Wall time.
    pub seconds: f64,
}

struct Mapped {
    scene: Scene,
    maps: Vec<Mmap>,
}

impl Mapped {
    /// Maps every chunk of the static-data directory `dir`, refusing any that does not
    /// match its manifest.
    fn open(dir: &Path) -> Result<Mapped, String> {
        use outcore_kernel_api::chunk;
        let manifest_path = dir.join("manifest.json");
        let at = |m: String| format!("{}: {m}", manifest_path.display());
        let text = std::fs::read_to_string(&manifest_path)
            .map_err(|e| at(format!("cannot read manifest: {e}")))?;
        let manifest = outcore_static_data::Manifest::parse(&text).map_err(at)?;
        let scene = Scene::from_application_json(&manifest.application.to_string()).map_err(at)?;
        let mut maps = Vec::new();
        for (i, c) in manifest.chunks.iter().enumerate() {
            let file = dir.join(
                c.relative_file()
                    .map_err(|e| at(format!("chunks[{i}]: {e}")))?,
            );
            let bad = |m: String| format!("{}: chunk {i}: {m}", file.display());
            let f = std::fs::File::open(&file).map_err(|e| bad(e.to_string()))?;
            // SAFETY: the scene files are not modified while rendering (read-only inputs;
            // the module's documentation says what a truncation during the render does).
            let map = unsafe { Mmap::map(&f) }.map_err(|e| bad(format!("cannot map: {e}")))?;
            let header = chunk::decode_header(&map).map_err(|e| bad(e.to_string()))?;
            let payload = &map[HEADER.min(map.len())..];
            chunk::verify_payload(&header, payload).map_err(|e| bad(e.to_string()))?;
            let expected = c
                .checksum_value()
                .map_err(|e| at(format!("chunks[{i}]: {e}")))?;
            if header.chunk_id as usize != i
                || header.kind != c.kind
                || header.checksum != expected
                || header.payload_len != c.bytes
            {
                return Err(bad(format!(
                    "the header (id {}, kind {}, {} bytes, checksum {:016x}) does not match \
                     the manifest (id {i}, kind {}, {} bytes, checksum {expected:016x})",
                    header.chunk_id,
                    header.kind,
                    header.payload_len,
                    header.checksum,
                    c.kind,
                    c.bytes
                )));
            }
            maps.push(map);
        }
        Ok(Mapped { scene, maps })
    }

    fn payload(&self, chunk: u32) -> &[u8] {
        &self.maps[chunk as usize][HEADER..]
    }
}

struct Tracer<'a> {
    mapped: &'a Mapped,
    partition: Partition,
    geometry: Vec<Option<GeometryChunk<'a>>>,
    lights: Option<LightTable<'a>>,
    shading: Shading,
}

impl<'a> Tracer<'a> {
    /// The chunk of the walk's next step, or `None` when the ray has left the scene.
    fn chunk_at(&self, ray: &Ray) -> Result<Option<(u32, &GeometryChunk<'a>)>, String> {
        let Some(step) = self.partition.next(ray) else {
            return Ok(None);
        };
        let chunk = self.geometry[step.chunk as usize]
            .as_ref()
            .ok_or("walk reached a non-geometry chunk")?;
        Ok(Some((step.chunk, chunk)))
    }

    fn closest(&self, item: &RayItem, rays: &mut u64) -> Result<Option<HitItem>, String> {
        *rays += 1;
        let mut item = *item;
        while let Some((id, chunk)) = self.chunk_at(&item.ray)? {
            let t1 = self.partition.exit(id, &item.ray)?;
            if let Some(hit) = chunk.closest_hit(&item.ray, t1.min(item.ray.t_max)) {
                return Ok(Some(integrator::make_hit(&item, chunk, &hit)));
            }
            match self.partition.onward(&item.ray, t1) {
                Some(ray) => item.ray = ray,
                None => return Ok(None),
            }
        }
        Ok(None)
    }

    fn occluded(&self, s: &ShadowItem, rays: &mut u64) -> Result<bool, String> {
        *rays += 1;
        let mut ray = s.ray;
        while let Some((id, chunk)) = self.chunk_at(&ray)? {
            let t1 = self.partition.exit(id, &ray)?;
            if chunk.any_hit(&ray, t1.min(ray.t_max)) {
                return Ok(true);
            }
            match self.partition.onward(&ray, t1) {
                Some(next) => ray = next,
                None => return Ok(false),
            }
        }
        Ok(false)
    }

    /// The environment image's tile that a lookup along `dir` reads, if it is an image.
    fn sky_tile(
        &self,
        sky: &pt_common::scene::Environment,
        dir: [f32; 3],
    ) -> Result<Option<pt_common::sky::SkyTile<'_>>, String> {
        integrator::sky_chunk(sky, dir)
            .map(|c| pt_common::sky::SkyTile::parse(self.mapped.payload(c)))
            .transpose()
    }

    fn path(&self, first: RayItem, film: &Film, rays: &mut u64) -> Result<(), String> {
        let mut item = first;
        loop {
            let Some(mut hit) = self.closest(&item, rays)? else {
                if let Some(sky) = &self.mapped.scene.environment {
                    let tile = self.sky_tile(sky, item.ray.dir)?;
                    let light = integrator::environment_light(&item, sky, tile.as_ref())?;
                    film.add(item.path.pixel, light);
                }
                return Ok(());
            };
            let m = &self.shading.materials()[hit.material as usize];
            if let Some(t) = m.texture {
                let tex = &self.mapped.scene.textures[t as usize];
                let at = texture::locate(tex, hit.uv);
                hit.albedo = texture::fetch(self.mapped.payload(tex.first_chunk + at.tile), &at)?;
                hit.flags |= HIT_ALBEDO_SET;
            }
            let msg = integrator::shade(&hit, &self.shading)?;
            film.add(hit.path.pixel, msg.contribution);
            if integrator::wants_light_sample(&hit, &self.shading)? {
                if let Some(table) = &self.lights {
                    if let Ok(mut shadow) = integrator::sample_light(&hit, table, &self.shading)? {
                        if let Some(sky) = &self.mapped.scene.environment {
                            let tile = self.sky_tile(sky, shadow.ray.dir)?;
                            integrator::apply_sky(&mut shadow, sky, tile.as_ref())?;
                        }
                        if !self.occluded(&shadow, rays)? {
                            film.add(shadow.pixel, shadow.contribution);
                        }
                    }
                }
            }
            match integrator::continue_path(&msg, self.shading.max_depth, self.shading.sampler) {
                Some(next) => item = next,
                None => return Ok(()),
            }
        }
    }
}

/// Renders the preprocessed scene in `dir`, reporting `(paths done, paths total)`.
pub fn render(
    dir: &Path,
    s: &Settings,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(Image, Counts), String> {
    let mapped = Mapped::open(dir)?;
    // The clock starts after the one verifying read of every chunk, which the baseline's
    // demand paging would not do: its time is the render's.
    let started = std::time::Instant::now();
    let scene = &mapped.scene;
    let camera = Camera::new(&scene.camera)?;
    let sampler = pt_common::rng::Sampler {
        seed: s.seed,
        kind: s.sampler,
    };
    let partition = Partition::new(&scene.top, mapped.maps.len())?;
    let mut geometry = vec![None; mapped.maps.len()];
    for cell in &scene.top.cells {
        if let Some(c) = cell.chunk {
            // Parsed whole, BVH links checked: the render then trusts them.
            let chunk = GeometryChunk::parse(mapped.payload(c))
                .map_err(|e| format!("geometry chunk {c}: {e}"))?;
            geometry[c as usize] = Some(chunk);
        }
    }
    // Chunks are searched as the pipeline's kernels search them (`CheckedChunks::view`), so
    // the images match: small ones by their table, the only one of a one-chunk scene by its
    // wide BVH.
    let tables: Vec<Option<SmallChunkTable>> = geometry
        .iter()
        .map(|g| g.as_ref().and_then(SmallChunkTable::of))
        .collect();
    let one_chunk = partition.geometry_chunks() == 1;
    let wides: Vec<Option<WideBvh>> = geometry
        .iter()
        .zip(&tables)
        .map(|(g, t)| match (g, t) {
            (Some(g), None) if one_chunk => WideBvh::of(g),
            _ => None,
        })
        .collect();
    let geometry: Vec<Option<GeometryChunk<'_>>> = geometry
        .into_iter()
        .zip(tables.iter().zip(&wides))
        .map(|(g, (t, w))| g.map(|g| g.with_table(t.as_ref()).with_wide(w.as_ref())))
        .collect();
    let lights = match &scene.lights {
        Some(l) => Some(LightTable::parse(mapped.payload(l.chunk))?),
        None => None,
    };
    let tracer = Tracer {
        mapped: &mapped,
        partition,
        geometry,
        lights,
        shading: Shading::new(scene.materials.clone(), s.max_depth, sampler),
    };
    let film = Film::new(camera.width, camera.height);
    let tile = 16u32;
    let tiles_x = camera.width.div_ceil(tile);
    let tiles = tiles_x as u64 * camera.height.div_ceil(tile) as u64;
    let total_requests = tiles * s.spp as u64;
    let total_paths = camera.width as u64 * camera.height as u64 * s.spp as u64;
    let next = AtomicU64::new(0);
    let done = AtomicU64::new(0);
    let rays = AtomicU64::new(0);
    let threads = if s.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        s.threads
    };
    let failure: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);
    std::thread::scope(|scope| {
        for k in 0..threads {
            // A thread the system refuses ends the render with an error, not a panic; the
            // threads already started stop at their next tile.
            let spawned = std::thread::Builder::new().spawn_scoped(scope, || {
                let mut local_rays = 0u64;
                let mut batch = Vec::new();
                loop {
                    let r = next.fetch_add(1, Relaxed);
                    if r >= total_requests || failure.lock().unwrap().is_some() {
                        break;
                    }
                    let sample = (r / tiles) as u32 + s.first_sample;
                    let t = (r % tiles) as u32;
                    let (x0, y0) = ((t % tiles_x) * tile, (t / tiles_x) * tile);
                    let req = TileRequest {
                        x0,
                        y0,
                        w: tile.min(camera.width - x0),
                        h: tile.min(camera.height - y0),
                        sample,
                        reserved: [0; 3],
                    };
                    batch.clear();
                    batch.extend(integrator::eye_rays(&req, &camera, sampler));
                    for item in &batch {
                        if let Err(e) = tracer.path(*item, &film, &mut local_rays) {
                            *failure.lock().unwrap() = Some(e);
                            return;
                        }
                    }
                    let d = done.fetch_add(batch.len() as u64, Relaxed) + batch.len() as u64;
                    progress(d, total_paths);
                }
                rays.fetch_add(local_rays, Relaxed);
            });
            if let Err(e) = spawned {
                *failure.lock().unwrap() = Some(format!(
                    "cannot start render thread {} of {threads}: {e}",
                    k + 1
                ));
                break;
            }
        }
    });
    if let Some(e) = failure.into_inner().unwrap() {
        return Err(e);
    }
    let image = Image {
        width: camera.width,
        height: camera.height,
        spp: s.spp,
        rgb: film.resolve(s.spp),
    };
    let counts = Counts {
        paths: done.load(Relaxed),
        rays: rays.load(Relaxed),
        seconds: started.elapsed().as_secs_f64(),
    };
    Ok((image, counts))
}
