//! The pbrt-v4 importer on scenes written here: pbrt's camera, transform, material, light
//! and instancing conventions, warnings and `--strict`, errors with their place, and many
//! mutations of a valid file.

use super::*;
use crate::testing::{dir, Dir, Lcg};
use glam::Vec3;
use pt_common::scene::Surface;

/// Imports `text` (written as `scene.pbrt` in `d`), returning the result and its triangles.
fn import_in(d: &Dir, text: &str, strict: bool) -> Result<(Imported, Vec<InputTri>), String> {
    let path = d.0.join("scene.pbrt");
    std::fs::write(&path, text).unwrap();
    let mut tris = Vec::new();
    let r = import(&path, strict, |t| {
        tris.push(t);
        Ok(())
    });
    r.map(|i| (i, tris)).map_err(|e| e.to_string())
}

fn run(text: &str) -> (Imported, Vec<InputTri>) {
    let d = dir("run");
    import_in(&d, text, false).unwrap()
}

fn err(text: &str) -> String {
    let d = dir("err");
    import_in(&d, text, false).map(|_| ()).unwrap_err()
}

const TRIANGLE: &str =
    "Shape \"trianglemesh\" \"point3 P\" [0 0 0 1 0 0 0 1 0] \"integer indices\" [0 1 2]\n";

#[test]
fn the_camera_follows_pbrt_conventions() {
    // Scale -1 1 1 before LookAt: outcore's own view, taken exactly as written.
    let (i, _) = run(&format!(
        "Scale -1 1 1\nLookAt 278 273 -800  278 273 0  0 1 0\nCamera \"perspective\" \"float fov\" 39.3\n\
         Film \"rgb\" \"integer xresolution\" 64 \"integer yresolution\" 32\n\
         Sampler \"halton\" \"integer pixelsamples\" 7\nIntegrator \"path\" \"integer maxdepth\" 5\n\
         WorldBegin\n{TRIANGLE}"
    ));
    let c = &i.camera;
    assert_eq!(
        (c.eye, c.target, c.up),
        ([278.0, 273.0, -800.0], [278.0, 273.0, 0.0], [0.0, 1.0, 0.0])
    );
    assert_eq!(
        (c.fov_y_deg, c.width, c.height, c.mirror),
        (39.3, 64, 32, false)
    );
    // pbrt counts bounces: maxdepth 5 is six path segments.
    assert_eq!((i.spp, i.max_depth), (7, 6));
    // Without the Scale, pbrt's left-handed camera space mirrors the image.
    let (i, _) = run(&format!(
        "LookAt 0 0 0  0 0 1  0 1 0\nCamera \"perspective\"\nWorldBegin\n{TRIANGLE}"
    ));
    assert!(i.camera.mirror);
    // The same view as a matrix is recovered from it, mirrored alike.
    let (i, _) = run(&format!(
        "Transform [1 0 0 0  0 1 0 0  0 0 1 0  -1 -2 -3 1]\nCamera \"perspective\"\nWorldBegin\n{TRIANGLE}"
    ));
    let c = &i.camera;
    assert_eq!(
        (c.eye, c.target, c.mirror),
        ([1.0, 2.0, 3.0], [1.0, 2.0, 4.0], true)
    );
    // fov spans the shorter axis: a portrait film's vertical angle is wider.
    let (i, _) = run(&format!(
        "Camera \"perspective\" \"float fov\" 60\nFilm \"rgb\" \"integer xresolution\" 50 \
         \"integer yresolution\" 100\nWorldBegin\n{TRIANGLE}"
    ));
    let want = 2.0 * ((30f32.to_radians().tan() * 2.0).atan()).to_degrees();
    assert!(
        (i.camera.fov_y_deg - want).abs() < 1e-4,
        "{}",
        i.camera.fov_y_deg
    );
    // No camera: pbrt's default, at the origin looking down +z, 90 degrees, 1280x720.
    let (i, _) = run(&format!("WorldBegin\n{TRIANGLE}"));
    assert_eq!(
        (i.camera.width, i.camera.height, i.camera.fov_y_deg),
        (1280, 720, 90.0)
    );
}

#[test]
fn transforms_compose_as_in_pbrt_and_attributes_restore_them() {
    let (_, tris) = run(&format!(
        "WorldBegin\nAttributeBegin\nTranslate 10 0 0\nScale 2 2 2\n{TRIANGLE}AttributeEnd\n\
         AttributeBegin\nRotate 90 0 0 1\n{TRIANGLE}AttributeEnd\n{TRIANGLE}"
    ));
    // Scale applies first, then the translation.
    assert_eq!(tris[0].p[1], Vec3::new(12.0, 0.0, 0.0));
    let r = tris[1].p[1];
    assert!((r - Vec3::Y).length() < 1e-6, "{r}");
    assert_eq!(tris[2].p[1], Vec3::X, "AttributeEnd restored the identity");
    // Named coordinate systems, and the camera's.
    let (_, tris) = run(&format!(
        "LookAt 0 0 5  0 0 0  0 1 0\nCamera \"perspective\"\nWorldBegin\nTranslate 3 0 0\n\
         CoordinateSystem \"moved\"\nIdentity\nCoordSysTransform \"moved\"\n{TRIANGLE}\
         CoordSysTransform \"camera\"\n{TRIANGLE}"
    ));
    assert_eq!(tris[0].p[0], Vec3::new(3.0, 0.0, 0.0));
    assert!(
        (tris[1].p[0] - Vec3::new(0.0, 0.0, 5.0)).length() < 1e-6,
        "{}",
        tris[1].p[0]
    );
}

#[test]
fn materials_and_area_lights_map_onto_outcores() {
    let (i, tris) = run(&format!(
        "WorldBegin\nMakeNamedMaterial \"red\" \"string type\" \"diffuse\" \"rgb reflectance\" [0.8 0.1 0.1]\n\
         Material \"conductor\" \"spectrum eta\" \"metal-Au-eta\" \"spectrum k\" \"metal-Au-k\" \"float roughness\" 0.01\n\
         {TRIANGLE}NamedMaterial \"red\"\n{TRIANGLE}\
         AttributeBegin\nAreaLightSource \"diffuse\" \"rgb L\" [2 3 4] \"float scale\" 0.5\n{TRIANGLE}AttributeEnd\n\
         Material \"dielectric\"\n{TRIANGLE}\
         Material \"dielectric\" \"spectrum eta\" \"glass-BK7\" \"float roughness\" 0.04\n{TRIANGLE}\
         Material \"thindielectric\" \"float eta\" 1.33\n{TRIANGLE}\
         Material \"conductor\" \"rgb reflectance\" [0.9 0.5 0.2] \"float uroughness\" 0.09 \"float vroughness\" 0.01 \"bool remaproughness\" false\n{TRIANGLE}\
         Material \"coatedconductor\"\n{TRIANGLE}"
    ));
    let m = |k: usize| &i.materials[tris[k].material as usize];
    let Surface::Conductor {
        eta,
        k,
        alpha_x,
        alpha_y,
    } = m(0).surface
    else {
        panic!("gold: {:?}", m(0))
    };
    assert_eq!((eta, k), ([0.16, 0.42, 1.37], [3.48, 2.35, 1.77]));
    assert!(
        (alpha_x - 0.1).abs() < 1e-6 && alpha_x == alpha_y,
        "remapped: {alpha_x}"
    );
    assert_eq!((m(1).kd, m(1).ke), ([0.8, 0.1, 0.1], [0.0; 3]));
    assert_eq!(
        (m(2).kd, m(2).ke),
        ([0.8, 0.1, 0.1], [1.0, 1.5, 2.0]),
        "the light keeps the material"
    );
    let glass = |ior: f32, alpha: f32, thin: bool| Surface::Dielectric {
        ior,
        alpha_x: alpha,
        alpha_y: alpha,
        thin,
    };
    assert_eq!(m(3).surface, glass(1.5, 0.0, false));
    assert_eq!(m(4).surface, glass(1.5168, 0.2, false));
    assert_eq!(m(5).surface, glass(1.33, 0.0, true));
    let Surface::Conductor {
        eta,
        k,
        alpha_x,
        alpha_y,
    } = m(6).surface
    else {
        panic!("reflectance: {:?}", m(6))
    };
    assert_eq!(
        (eta, alpha_x, alpha_y),
        ([1.0; 3], 0.09, 0.01),
        "not remapped"
    );
    // eta 1 and k = 2 sqrt(r / (1 - r)) reflect r at normal incidence.
    let f0 = pt_common::bsdf::microfacet::fresnel_conductor(1.0, eta.into(), k.into());
    assert!(
        (f0 - glam::Vec3::new(0.9, 0.5, 0.2)).abs().max_element() < 1e-4,
        "{f0}"
    );
    assert!(m(7).is_glossy(), "coated conductors stay approximated");
    let text = i.warnings.join("\n");
    assert!(
        text.contains("Material \"coatedconductor\": approximated by Ashikhmin-Shirley")
            && text.contains("scene.pbrt line 19"),
        "{text}"
    );
    assert!(
        !text.contains("\"dielectric\"") && !text.contains("\"conductor\""),
        "{text}"
    );
    // A material no shape uses affects nothing, and is not reported.
    let (i, _) = run(&format!(
        "WorldBegin\nMakeNamedMaterial \"mix\" \"string type\" \"mix\"\n{TRIANGLE}"
    ));
    assert!(i.warnings.is_empty(), "{:?}", i.warnings);
    // --strict refuses the first of them, with its place.
    let d = dir("strict");
    let e = import_in(
        &d,
        &format!("WorldBegin\nMaterial \"mix\"\n{TRIANGLE}"),
        true,
    )
    .map(|_| ())
    .unwrap_err();
    assert!(
        e.contains("scene.pbrt") && e.contains("line 2, column 1") && e.contains("--strict"),
        "{e}"
    );
}

#[test]
fn constant_infinite_lights_are_the_environment_and_add_up() {
    let (i, _) = run(&format!(
        "WorldBegin\nLightSource \"infinite\" \"rgb L\" [0.5 1 2] \"float scale\" 2\n\
         AttributeBegin\nLightSource \"infinite\" \"rgb L\" [1 1 1]\nAttributeEnd\n{TRIANGLE}"
    ));
    assert_eq!(
        i.environment.map(|e| match e {
            crate::sky::SkySource::Constant(l) => l,
            other => panic!("{other:?}"),
        }),
        Some([2.0, 3.0, 5.0]),
        "{:?}",
        i.warnings
    );
    assert!(i.warnings.is_empty(), "{:?}", i.warnings);
    // An image: the equal-area file beside the scene, seen through the inverse of the
    // light's transform (a quarter turn about z).
    let (i, _) = run(&format!(
        "WorldBegin\nAttributeBegin\nRotate 90 0 0 1\n\
         LightSource \"infinite\" \"string filename\" \"sky.exr\" \"float scale\" 3\n\
         AttributeEnd\nLightSource \"infinite\" \"rgb L\" [1 1 1]\n\
         LightSource \"goniometric\" \"rgb I\" [1 1 1]\n{TRIANGLE}"
    ));
    let Some(crate::sky::SkySource::EqualArea {
        file,
        scale,
        light_from_world,
    }) = i.environment
    else {
        panic!("{:?}", i.environment);
    };
    assert!(
        file.ends_with("sky.exr") && scale == [3.0; 3],
        "{file:?} {scale:?}"
    );
    let x = glam::Mat3::from_cols_array_2d(&light_from_world) * glam::Vec3::Y;
    assert!(
        (x - glam::Vec3::X).length() < 1e-6,
        "world +y is the light's +x: {x}"
    );
    let text = i.warnings.join("\n");
    assert!(
        text.contains("a second environment beside an environment image")
            && text.contains("\"goniometric\" lights"),
        "{text}"
    );
    let (i, _) = run(&format!("WorldBegin\n{TRIANGLE}"));
    assert_eq!(i.environment, None);
}

#[test]
fn point_spot_and_distant_lights_take_the_transform_they_are_declared_under() {
    use pt_common::lights::LightSource;
    let (i, _) = run(&format!(
        "WorldBegin\nAttributeBegin\nTranslate 1 2 3\n\
         LightSource \"point\" \"point3 from\" [1 0 0] \"rgb I\" [2 3 4] \"float scale\" 0.5\n\
         LightSource \"spot\" \"point3 from\" [0 0 0] \"point3 to\" [0 -2 0] \"float coneangle\" 40 \"float conedelta\" 10 \"rgb I\" [1 1 1]\n\
         AttributeEnd\nRotate 90 0 0 1\n\
         LightSource \"distant\" \"point3 from\" [1 0 0] \"point3 to\" [0 0 0] \"rgb L\" [5 5 5] \"float power\" 3\n{TRIANGLE}"
    ));
    assert_eq!(
        i.lights[0],
        LightSource::Point {
            position: [2.0, 2.0, 3.0],
            intensity: [1.0, 1.5, 2.0]
        }
    );
    match i.lights[1] {
        LightSource::Spot {
            position,
            axis,
            cos_start,
            cos_end,
            ..
        } => {
            assert_eq!((position, axis), ([1.0, 2.0, 3.0], [0.0, -1.0, 0.0]));
            assert!((cos_start - 30f32.to_radians().cos()).abs() < 1e-6);
            assert!((cos_end - 40f32.to_radians().cos()).abs() < 1e-6);
        }
        other => panic!("{other:?}"),
    }
    // From +x, turned a quarter about z: the light comes from +y.
    match i.lights[2] {
        LightSource::Distant {
            towards,
            irradiance,
        } => {
            assert!(
                (glam::Vec3::from(towards) - glam::Vec3::Y).length() < 1e-6,
                "{towards:?}"
            );
            assert_eq!(irradiance, [5.0; 3]);
        }
        other => panic!("{other:?}"),
    }
    let text = i.warnings.join("\n");
    assert!(
        text.contains("LightSource \"distant\": \"power\" is not applied"),
        "{text}"
    );
}

#[test]
fn emitters_face_where_pbrt_emits() {
    let light = |extra: &str, shape: &str| {
        let (i, tris) = run(&format!(
            "WorldBegin\nAreaLightSource \"diffuse\"\n{extra}\n{shape}"
        ));
        assert!(i.materials[tris[0].material as usize].is_emissive());
        let p = tris[0].p;
        (p[1] - p[0]).cross(p[2] - p[0]).normalize()
    };
    assert_eq!(light("", TRIANGLE), Vec3::Z, "the counter-clockwise side");
    assert_eq!(light("ReverseOrientation", TRIANGLE), -Vec3::Z);
    assert_eq!(
        light("Scale 1 1 -1", TRIANGLE),
        -Vec3::Z,
        "the mirror carries the surface normal with it"
    );
    assert_eq!(
        light("Scale -1 1 1", TRIANGLE),
        Vec3::Z,
        "a mirror within the plane turns the winding over, and pbrt turns it back"
    );
    let with_normals =
        "Shape \"trianglemesh\" \"point3 P\" [0 0 0 1 0 0 0 1 0] \"integer indices\" [0 1 2] \
                        \"normal N\" [0 0 -1 0 0 -1 0 0 -1]";
    assert_eq!(
        light("", with_normals),
        -Vec3::Z,
        "shading normals choose the side"
    );
    assert_eq!(light("ReverseOrientation", with_normals), -Vec3::Z);
    // A disk faces +z, its ReverseOrientation -z.
    let disk = "Shape \"disk\"";
    assert!(light("", disk).z > 0.99 && light("ReverseOrientation", disk).z < -0.99);
}

#[test]
fn instances_are_flattened_and_includes_read() {
    let d = dir("instances");
    std::fs::write(
        d.0.join("geometry.pbrt"),
        format!("ObjectBegin \"tri\"\n{TRIANGLE}ObjectEnd\n"),
    )
    .unwrap();
    let (i, tris) = import_in(
        &d,
        "WorldBegin\nInclude \"geometry.pbrt\"\nAttributeBegin\nTranslate 5 0 0\nObjectInstance \"tri\"\nAttributeEnd\n\
         ObjectInstance \"tri\"\n",
        false,
    )
    .unwrap();
    assert_eq!(tris.len(), 2);
    assert_eq!(
        (tris[0].p[0], tris[1].p[0]),
        (Vec3::new(5.0, 0.0, 0.0), Vec3::ZERO)
    );
    assert!(
        i.warnings
            .iter()
            .any(|w| w.contains("instances are flattened") && w.contains("2 times")),
        "{:?}",
        i.warnings
    );
    let refs = referenced_files(&d.0.join("scene.pbrt"));
    assert_eq!(refs, [d.0.join("geometry.pbrt")]);
    let e = import_in(&d, "Include \"missing.pbrt\"\n", false)
        .map(|_| ())
        .unwrap_err();
    assert!(
        e.contains("missing.pbrt") && e.contains("cannot read scene"),
        "{e}"
    );
}

#[test]
fn quadrics_and_meshes_become_triangles() {
    let (_, tris) = run("WorldBegin\nShape \"sphere\" \"float radius\" 2\n");
    assert!(tris.len() > 1000);
    assert!(tris
        .iter()
        .all(|t| t.p.iter().all(|p| (p.length() - 2.0).abs() < 1e-4)));
    let (_, tris) = run(
        "WorldBegin\nShape \"bilinearmesh\" \"point3 P\" [0 0 0 1 0 0 0 1 0 1 1 0] \"point2 uv\" [0 0 1 0 0 1 1 1]\n",
    );
    assert_eq!(tris.len(), 2);
    assert_eq!(tris[0].uv.unwrap()[1], [1.0, 0.0]);
}

#[test]
fn malformed_scenes_say_where() {
    for (text, want) in [
        ("WorldBegin\n  Bogus 1\n", "line 2, column 3: unknown directive \"Bogus\""),
        ("WorldBegin\nShape \"teapot\"\n", "line 2, column 1: Shape: unknown shape \"teapot\""),
        ("Translate 1 x 3\n", "line 1, column 13: \"x\" is not a number"),
        ("WorldBegin\nAttributeEnd\n", "line 2, column 1: AttributeEnd: AttributeEnd without AttributeBegin"),
        ("WorldBegin\nNamedMaterial \"nope\"\n", "no material named \"nope\""),
        ("WorldBegin\nShape \"trianglemesh\" \"point3 P\" [0 0 0 1 0 0 0 1 0] \"integer indices\" [0 1 5]\n", "index 2 is 5, but there are 3 points"),
        ("WorldBegin\n\"float fov\" 3\n", "line 2, column 1: expected a directive"),
        ("WorldBegin\nShape \"sphere\" \"float radius\" [1\n", "never ends"),
        ("WorldBegin\nObjectBegin \"a\"\n", "ObjectBegin without ObjectEnd"),
        ("Film \"rgb\" \"integer xresolution\" 10.5\n", "line 1, column 34: \"10.5\" is not an integer"),
        ("WorldBegin\nShape \"plymesh\" \"string filename\" \"none.ply\"\n", "none.ply: cannot read model"),
    ] {
        let e = err(text);
        assert!(e.contains(want), "{text:?}: {e}");
        assert!(e.contains("scene.pbrt") || want.contains(".ply"), "{e}");
    }
}

/// Thousands of damaged scene files never panic the importer, and the triangles it hands
/// out are finite.
#[test]
fn mutated_scenes_are_read_or_refused_without_panicking() {
    let valid = format!(
        "Scale -1 1 1\nLookAt 0 0 -5 0 0 0 0 1 0\nCamera \"perspective\" \"float fov\" [45]\n\
         Film \"rgb\" \"integer xresolution\" [32] \"integer yresolution\" [32]\nWorldBegin\n\
         AttributeBegin\nAreaLightSource \"diffuse\" \"rgb L\" [4 4 4]\nTranslate 0 1 0\n{TRIANGLE}AttributeEnd\n\
         Material \"diffuse\" \"rgb reflectance\" [0.5 0.5 0.5]\nShape \"sphere\" \"float radius\" 0.5\n\
         ObjectBegin \"o\"\nShape \"disk\"\nObjectEnd\nObjectInstance \"o\"\n"
    );
    let d = dir("fuzz");
    let path = d.0.join("scene.pbrt");
    let mut rng = Lcg(11);
    let mut refused = 0;
    for _ in 0..1500 {
        let mut bytes = valid.clone().into_bytes();
        for _ in 0..1 + rng.below(3) {
            let at = rng.below(bytes.len());
            match rng.below(4) {
                0 => bytes[at] = b"\"[]# 019.-eAZx\n"[rng.below(15)],
                1 => bytes.insert(at, b"\"[]# 019.-e\n"[rng.below(12)]),
                2 => {
                    bytes.remove(at);
                }
                _ => bytes.truncate(at),
            }
            if bytes.is_empty() {
                break;
            }
        }
        std::fs::write(&path, &bytes).unwrap();
        let mut finite = true;
        match import(&path, false, |t| {
            finite &= t.p.iter().all(|p| p.is_finite());
            Ok(())
        }) {
            Ok(_) => assert!(finite),
            Err(e) => {
                assert!(e.to_string().contains("scene.pbrt"), "{e}");
                refused += 1;
            }
        }
    }
    assert!(refused > 300, "most damaged files are refused ({refused})");
}

#[test]
fn a_centred_screen_window_narrows_the_view_and_another_is_reported() {
    let camera = |window: &str| {
        run(&format!(
            "Camera \"perspective\" \"float fov\" 45 {window}\n\
             Film \"rgb\" \"integer xresolution\" 400 \"integer yresolution\" 300\nWorldBegin\n{TRIANGLE}"
        ))
    };
    let (i, _) = camera("\"float screenwindow\" [-1 1 -0.75 0.75]");
    let want = 2.0 * (0.75 * 22.5f64.to_radians().tan()).atan().to_degrees();
    assert!(
        (f64::from(i.camera.fov_y_deg) - want).abs() < 1e-4 && i.warnings.is_empty(),
        "{} {:?}",
        i.camera.fov_y_deg,
        i.warnings
    );
    let (i, _) = camera("\"float screenwindow\" [-1.3333333 1.3333333 -1 1]");
    assert!(
        (i.camera.fov_y_deg - 45.0).abs() < 1e-4,
        "the default window"
    );
    let (i, _) = camera("\"float screenwindow\" [0 1 0 1]");
    assert_eq!(i.camera.fov_y_deg, 45.0);
    assert!(
        i.warnings[0].contains("off-centre or stretched screenwindow"),
        "{:?}",
        i.warnings
    );
    let e = err("Camera \"perspective\" \"float screenwindow\" [1 0 0 1]\n");
    assert!(
        e.contains("line 1, column 1") && e.contains("not four numbers"),
        "{e}"
    );
}
