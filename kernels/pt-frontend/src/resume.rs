//! `outcore render --resume F` on its own: the settings a render was asked for (its recipe)
//! travel in its checkpoints, and resuming fills in every flag the command leaves out from
//! them. A flag that is given must agree with the recipe: a render cannot be continued with
//! other settings (the checkpoint's key would refuse it anyway, without saying which).

use crate::render::RenderArgs;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What a render was asked for, as far as it decides the image and where it goes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Recipe {
    /// The scene, absolute; `None`: the bundled Cornell box.
    pub scene: Option<PathBuf>,
    /// The pipeline file, absolute; `None`: the bundled one.
    pub pipeline: Option<PathBuf>,
    /// Samples per pixel, as resolved (from `--spp` or the scene).
    pub spp: u32,
    /// `--max-depth`, if given.
    pub max_depth: Option<u32>,
    /// The seed.
    pub seed: u32,
    /// `--sampler`, if given.
    #[serde(default)]
    pub sampler: Option<String>,
    /// The `--set` overrides, in order.
    pub set: Vec<String>,
    /// `--strict`.
    pub strict: bool,
    /// The EXR, absolute.
    pub out: PathBuf,
    /// The PNG, absolute.
    pub png: PathBuf,
}

/// `p` made absolute against the working directory (not resolved: it need not exist yet).
pub fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_owned())
}

impl Recipe {
    /// The recipe of the render `a` asks for, with `spp` resolved and its outputs `exr` and
    /// `png`.
    pub fn of(a: &RenderArgs, spp: u32, exr: &Path, png: &Path) -> Recipe {
        Recipe {
            scene: a.scene.as_deref().map(absolute),
            pipeline: a.pipeline.as_deref().map(absolute),
            spp,
            max_depth: a.max_depth,
            seed: a.seed.unwrap_or(0),
            sampler: a.sampler.clone(),
            set: a.set.clone(),
            strict: a.strict,
            out: absolute(exr),
            png: absolute(png),
        }
    }

    /// The recipe stored in the checkpoint `file`.
    pub fn read(file: &Path) -> Result<Recipe, String> {
        let ck = pt_common::checkpoint::Checkpoint::read(file)?;
        serde_json::from_str(&ck.recipe).map_err(|e| {
            format!(
                "{}: the checkpoint does not say how its render was asked for ({e}); it \
                 was not written by `outcore render`",
                file.display()
            )
        })
    }

    /// Fills every flag of `a` that decides the image and that `a` leaves out from this
    /// recipe (read from `file`), and refuses one that `a` gives otherwise.
    pub fn fill(&self, a: &mut RenderArgs, file: &Path) -> Result<(), String> {
        let differs = |flag: &str, made: String, asked: String| {
            Err(format!(
                "{}: the render was made with {flag} {made}, and this command asks for \
                 {flag} {asked}; leave the flag out to continue it as it was made",
                file.display()
            ))
        };
        let shown = |p: &Option<PathBuf>, default: &str| {
            p.as_ref()
                .map_or(default.to_owned(), |p| p.display().to_string())
        };
        let scene = a.scene.as_deref().map(absolute);
        if a.scene.is_some() && scene != self.scene {
            return differs(
                "the scene",
                shown(&self.scene, "(the bundled Cornell box)"),
                shown(&scene, ""),
            );
        }
        a.scene = self.scene.clone();
        let pipeline = a.pipeline.as_deref().map(absolute);
        if a.pipeline.is_some() && pipeline != self.pipeline {
            return differs(
                "--pipeline",
                shown(&self.pipeline, "(the bundled one)"),
                shown(&pipeline, ""),
            );
        }
        a.pipeline = self.pipeline.clone();
        match a.spp {
            Some(n) if n != self.spp => {
                return differs("--spp", self.spp.to_string(), n.to_string())
            }
            _ => a.spp = Some(self.spp),
        }
        match (a.max_depth, self.max_depth) {
            (Some(asked), Some(made)) if asked != made => {
                return differs("--max-depth", made.to_string(), asked.to_string())
            }
            (None, made) => a.max_depth = made,
            _ => {}
        }
        match a.seed {
            Some(s) if s != self.seed => {
                return differs("--seed", self.seed.to_string(), s.to_string())
            }
            _ => a.seed = Some(self.seed),
        }
        match (&a.sampler, &self.sampler) {
            (Some(asked), made) if Some(asked) != made.as_ref() => {
                return differs(
                    "--sampler",
                    made.clone().unwrap_or_else(|| "sobol".into()),
                    asked.clone(),
                )
            }
            (None, made) => a.sampler = made.clone(),
            _ => {}
        }
        if a.set.is_empty() {
            a.set = self.set.clone();
        } else if a.set != self.set {
            return differs("--set", format!("{:?}", self.set), format!("{:?}", a.set));
        }
        if a.strict && !self.strict {
            return differs("--strict", "off".into(), "on".into());
        }
        a.strict = self.strict;
        if a.out.is_none() {
            a.out = Some(self.out.clone());
            if a.png.is_none() {
                a.png = Some(self.png.clone());
            }
        }
        Ok(())
    }

    /// Whether `path` is one of this render's own images (the ones an interrupted run wrote
    /// as far as it got), which continuing it may replace.
    pub fn owns(&self, path: &Path) -> bool {
        let path = absolute(path);
        path == self.out || path == self.png
    }
}
