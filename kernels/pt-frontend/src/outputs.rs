//! The render's output files: checked before the render (they may not exist unless the user
//! allows it, their directories must take a file), written whole under a partial name and
//! then published without replacing a file that appeared meanwhile, and, where that fails
//! after the render, the image saved under a rescue name rather than lost.

use pt_common::film::Image;
use std::path::{Path, PathBuf};

/// Refuses an output that exists (where the user named it, without `force`) or whose
/// directory cannot be written, before anything is rendered.
pub fn check_output(path: &Path, explicit: bool, force: bool) -> Result<(), String> {
    if explicit && path.exists() && !force {
        return Err(format!(
            "{}: already exists; pass --force to overwrite it",
            path.display()
        ));
    }
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !parent.is_dir() {
        return Err(format!(
            "{}: cannot write there: {} is not a directory",
            path.display(),
            parent.display()
        ));
    }
    let probe = parent.join(format!(".outcore-write-test-{}", std::process::id()));
    std::fs::write(&probe, b"")
        .map_err(|e| format!("{}: cannot write there: {e}", path.display()))?;
    let _ = std::fs::remove_file(probe);
    Ok(())
}

/// Refuses two outputs that name the same file: the second write would replace the first.
pub fn distinct_outputs(named: &[(&str, Option<&PathBuf>)]) -> Result<(), String> {
    // The same file however it is spelled: the parent directory resolved (it exists, the
    // checks before made sure), the name as given.
    let resolve = |p: &Path| {
        let parent = p.parent().filter(|d| !d.as_os_str().is_empty());
        let dir = parent
            .unwrap_or(Path::new("."))
            .canonicalize()
            .unwrap_or_else(|_| parent.unwrap_or(Path::new(".")).to_owned());
        dir.join(p.file_name().unwrap_or_default())
    };
    let files: Vec<(&str, &PathBuf, PathBuf)> = named
        .iter()
        .filter_map(|(flag, p)| p.map(|p| (*flag, p, resolve(p))))
        .collect();
    for (i, (flag, path, file)) in files.iter().enumerate() {
        if let Some((other, _, _)) = files[..i].iter().find(|(_, _, f)| f == file) {
            return Err(format!(
                "{}: named by both {other} and {flag}; each output needs a file of its own",
                path.display()
            ));
        }
    }
    Ok(())
}

/// Where an output is written before it is published under its name: beside it, hidden,
/// this process's.
fn partial_name(path: &Path) -> PathBuf {
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    path.with_file_name(format!(".{name}.partial-{}", std::process::id()))
}

/// Gives the finished file `partial` the name `dest`. Where `replace` is false (an output the
/// user named, without --force) a file that appeared there since the render started (another
/// render's) is kept, and this one's is refused: a hard link never replaces. The partial file
/// is gone either way.
fn publish(partial: &Path, dest: &Path, replace: bool) -> Result<(), String> {
    let result = if replace {
        std::fs::rename(partial, dest).map_err(|e| format!("{}: cannot write: {e}", dest.display()))
    } else {
        match std::fs::hard_link(partial, dest) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Err(format!(
                "{}: appeared while rendering (another render's?) and is kept; pass --force to \
                 overwrite it",
                dest.display()
            )),
            // A file system without hard links: the check and the rename are not atomic.
            Err(_) if !dest.exists() => std::fs::rename(partial, dest)
                .map_err(|e| format!("{}: cannot write: {e}", dest.display())),
            Err(e) => Err(format!("{}: cannot write: {e}", dest.display())),
        }
    };
    let _ = std::fs::remove_file(partial);
    result
}

/// Writes the EXR and the PNG, each whole under a partial name first and then published
/// (`replace`: whether an existing file of that name may be replaced), so that no output is
/// ever left half-written and two renders to one new name cannot both take it. Where that
/// fails, after all the rendering (the disk filled, the directory went away, another render
/// took the name), the image is written under a rescue name instead ([`rescue`]) and the
/// error says where.
pub fn write_outputs(
    image: &Image,
    (exr, replace_exr): (&Path, bool),
    (png, replace_png): (&Path, bool),
) -> Result<(), String> {
    let (exr_partial, png_partial) = (partial_name(exr), partial_name(png));
    let exr_published = encode_outputs(image, &exr_partial, &png_partial)
        .and_then(|()| publish(&exr_partial, exr, replace_exr));
    let png_published = exr_published
        .clone()
        .and_then(|()| publish(&png_partial, png, replace_png));
    for p in [&exr_partial, &png_partial] {
        let _ = std::fs::remove_file(p);
    }
    match (exr_published, png_published) {
        (_, Ok(())) => Ok(()),
        (Ok(()), Err(e)) => Err(format!("{e}; the EXR {} is written", exr.display())),
        (Err(e), _) => Err(match rescue(image, exr) {
            Some(saved) => format!("{e}; the image is saved as {} instead", saved.display()),
            None => format!("{e}; nor could the image be saved under another name"),
        }),
    }
}

/// Writes the image as an EXR named after `exr` with `.rescued-PID` added, in the first of
/// `exr`'s directory, the working directory and the temporary directory that takes it
/// whole; the file it wrote, if any.
pub fn rescue(image: &Image, exr: &Path) -> Option<PathBuf> {
    let stem = exr.file_stem().unwrap_or_default().to_string_lossy();
    let name = format!("{stem}.rescued-{}.exr", std::process::id());
    let beside = exr
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_owned();
    let here = std::env::current_dir().ok();
    [Some(beside), here, Some(std::env::temp_dir())]
        .into_iter()
        .flatten()
        .map(|d| d.join(&name))
        .find(|p| {
            let partial = partial_name(p);
            let ok = encode_exr(image, &partial).is_ok() && publish(&partial, p, false).is_ok();
            let _ = std::fs::remove_file(&partial);
            ok
        })
}

fn encode_outputs(image: &Image, exr: &Path, png: &Path) -> Result<(), String> {
    encode_exr(image, exr)?;
    let encode = |v: f32| {
        let v = v.clamp(0.0, 1.0);
        let s = if v <= 0.003_130_8 {
            12.92 * v
        } else {
            1.055 * v.powf(1.0 / 2.4) - 0.055
        };
        (s * 255.0 + 0.5) as u8
    };
    let rgb: Vec<u8> = image.rgb.iter().map(|&v| encode(v)).collect();
    image::RgbImage::from_raw(image.width, image.height, rgb)
        .expect("buffer matches dimensions")
        .save_with_format(png, image::ImageFormat::Png)
        .map_err(|e| format!("{}: cannot write PNG: {e}", png.display()))
}

fn encode_exr(image: &Image, exr: &Path) -> Result<(), String> {
    let (w, h) = (image.width as usize, image.height as usize);
    let px = |x: usize, y: usize| {
        let i = (y * w + x) * 3;
        (image.rgb[i], image.rgb[i + 1], image.rgb[i + 2])
    };
    // Written on one thread, so that the same image always gives the same file bytes.
    use exr::prelude::{Image as ExrImage, SpecificChannels, Vec2, WritableImage};
    let channels = SpecificChannels::rgb(|Vec2(x, y)| px(x, y));
    ExrImage::from_channels((w, h), channels)
        .write()
        .non_parallel()
        .to_file(exr)
        .map_err(|e| format!("{}: cannot write EXR: {e}", exr.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn publishing_never_replaces_a_file_that_appeared_unless_allowed() {
        let dir = std::env::temp_dir().join(format!("outcore-publish-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let dest = dir.join("out.exr");
        let partial = partial_name(&dest);
        assert!(partial
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with(".out.exr.partial-"));

        std::fs::write(&partial, b"mine").unwrap();
        publish(&partial, &dest, false).unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"mine");
        assert!(!partial.exists());

        // Another render's file took the name meanwhile: it is kept, this one refused.
        std::fs::write(&dest, b"theirs").unwrap();
        std::fs::write(&partial, b"mine").unwrap();
        let e = publish(&partial, &dest, false).unwrap_err();
        assert!(
            e.contains("appeared while rendering") && e.contains("--force"),
            "{e}"
        );
        assert_eq!(std::fs::read(&dest).unwrap(), b"theirs");
        assert!(!partial.exists(), "no partial file is left behind");

        std::fs::write(&partial, b"mine").unwrap();
        publish(&partial, &dest, true).unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"mine");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_image_that_cannot_be_published_is_saved_under_a_rescue_name() {
        let dir = std::env::temp_dir().join(format!("outcore-rescue-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (exr, png) = (dir.join("out.exr"), dir.join("out.png"));
        // Another render took the EXR's name while this one ran.
        std::fs::write(&exr, b"theirs").unwrap();
        let image = Image {
            width: 3,
            height: 2,
            spp: 1,
            rgb: (0..18).map(|i| i as f32 * 0.25).collect(),
        };
        let e = write_outputs(&image, (&exr, false), (&png, false)).unwrap_err();
        let rescued = dir.join(format!("out.rescued-{}.exr", std::process::id()));
        assert!(
            e.contains("appeared while rendering") && e.contains(&rescued.display().to_string()),
            "{e}"
        );
        assert_eq!(std::fs::read(&exr).unwrap(), b"theirs");
        let back = exr::prelude::read_first_rgba_layer_from_file(
            &rescued,
            |r, _| vec![0f32; r.width() * r.height() * 3],
            |px: &mut Vec<f32>, p, (r, g, b, _): (f32, f32, f32, f32)| {
                let i = (p.y() * 3 + p.x()) * 3;
                px[i..i + 3].copy_from_slice(&[r, g, b]);
            },
        )
        .unwrap();
        assert_eq!(back.layer_data.channel_data.pixels, image.rgb);
        let left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains("partial"))
            .collect();
        assert!(left.is_empty(), "partial files left: {left:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
