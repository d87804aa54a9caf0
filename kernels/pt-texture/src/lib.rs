//! `pt_texture`: material stage 1, diffuse texture reads, one queue per texture tile.
//!
//! The queue filter maps each hit's material texture and texture coordinates to the tile
//! chunk a bilinear lookup needs; a task reads its tile, stores the linear albedo in the hit
//! and sends it on `hits` to the next material stage (shading). No configuration keys.
//!
//! ```json
//! {"name": "texture", "plugin": "pt_texture"}
//! ```

use outcore_kernel_api::{
    export_kernel, InitContext, Items, Kernel, KernelSpec, Outputs, Task, NO_STATIC_DATA,
};
use pt_common::items::{HitItem, HIT_ALBEDO_SET};
use pt_common::scene::{parse_config, Scene, Texture};
use pt_common::texture::{fetch, locate};
use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {}

struct TextureStage {
    /// Texture per material.
    textures: Vec<Option<Texture>>,
}

impl Kernel for TextureStage {
    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String> {
        let _: Config = parse_config(ctx.config_json)?;
        let scene = Scene::from_application_json(ctx.application_json)?;
        let mut textures = Vec::new();
        for m in &scene.materials {
            textures.push(match m.texture {
                Some(t) => Some(scene.textures.get(t as usize).cloned().ok_or_else(|| {
                    format!(
                        "material {:?} names texture {t}, which does not exist",
                        m.name
                    )
                })?),
                None => None,
            });
        }
        let spec = KernelSpec::new(std::mem::size_of::<HitItem>() as u32)
            .port_at_most("hits", std::mem::size_of::<HitItem>() as u32, 1)
            .cpu_batch(64, pt_common::CPU_BATCH_MAX);
        Ok((TextureStage { textures }, spec))
    }

    fn queue_filter(&self, items: Items<'_>, chunk_ids: &mut [u32]) -> Result<(), String> {
        for (h, id) in items.cast::<HitItem>()?.iter().zip(chunk_ids) {
            *id = match self
                .textures
                .get(h.material as usize)
                .and_then(Option::as_ref)
            {
                Some(t) => t.first_chunk + locate(t, h.uv).tile,
                None => NO_STATIC_DATA,
            };
        }
        Ok(())
    }

    fn execute(&self, task: &Task<'_>, out: &mut Outputs<'_>) -> Result<(), String> {
        let mut hits = task.items.cast::<HitItem>()?.to_vec();
        if task.chunk.is_some() {
            for h in &mut hits {
                let t = self.textures[h.material as usize]
                    .as_ref()
                    .ok_or("hit without texture in a tile queue")?;
                h.albedo = fetch(task.static_data, &locate(t, h.uv))?;
                h.flags |= HIT_ALBEDO_SET;
            }
        }
        out.extend(0, &hits)
    }
}

export_kernel!(TextureStage);
