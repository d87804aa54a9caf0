//! Tests of the stages: each run eight lanes wide against the same stage one lane wide (no
//! lane sees another's data, filler lanes change nothing), and the samplers' statistics.
//! That the one-lane stages compute what the path tracer computed before they were written
//! on lanes is the golden images' test (`tests/tests/golden.rs`).

use super::*;
use crate::lanes::LANES;
use crate::lights::{encode, LightSource};
use crate::rng::{pcg, SamplerKind};

fn sobol(seed: u32) -> Sampler {
    Sampler {
        seed,
        kind: SamplerKind::Sobol,
    }
}

fn material(kd: [f32; 3], ks: [f32; 3], ke: [f32; 3]) -> Material {
    Material {
        name: String::new(),
        kd,
        ks,
        nu: 20.0,
        nv: 40.0,
        ke,
        texture: None,
        light_pdf_area: if ke[0] > 0.0 { 0.25 } else { 0.0 },
        surface: Default::default(),
    }
}

/// Lambertian, glossy, black and emitting surfaces (materials 0 to 4), then smooth glass,
/// rough glass, a rough conductor and a thin dielectric (5 to 8).
fn shading() -> Shading {
    let with = |surface: Surface| Material {
        surface,
        ..material([0.0; 3], [0.0; 3], [0.0; 3])
    };
    Shading::new(
        vec![
            material([0.7, 0.6, 0.5], [0.0; 3], [0.0; 3]),
            material([0.2, 0.8, 0.1], [0.0; 3], [0.0; 3]),
            material([0.3, 0.3, 0.3], [0.4, 0.4, 0.4], [0.0; 3]),
            material([0.0; 3], [0.0; 3], [0.0; 3]),
            material([0.5; 3], [0.0; 3], [4.0, 4.0, 3.0]),
            with(Surface::Dielectric {
                ior: 1.5,
                alpha_x: 0.0,
                alpha_y: 0.0,
                thin: false,
            }),
            with(Surface::Dielectric {
                ior: 1.33,
                alpha_x: 0.3,
                alpha_y: 0.1,
                thin: false,
            }),
            with(Surface::Conductor {
                eta: [0.2, 0.9, 1.1],
                k: [3.9, 2.4, 2.2],
                alpha_x: 0.2,
                alpha_y: 0.2,
            }),
            with(Surface::Dielectric {
                ior: 1.5,
                alpha_x: 0.0,
                alpha_y: 0.0,
                thin: true,
            }),
        ],
        8,
        Sampler {
            seed: 3,
            kind: SamplerKind::Sobol,
        },
    )
}

/// `n` hits of batch `round`: random geometry and materials, albedo from a texture on
/// some, shading normals and tangents along the geometric normal on others, depths up to
/// the cap.
fn hits(u: &mut impl FnMut() -> f32, round: usize, n: usize, materials: u32) -> Vec<HitItem> {
    (0..n)
        .map(|i| {
            let mut v = || Vec3::new(4.0 * u() - 2.0, 4.0 * u() - 2.0, 4.0 * u() - 2.0);
            let ng = v().normalize();
            let ns = if i % 3 == 0 {
                ng
            } else {
                (ng + 0.3 * v()).normalize()
            };
            let tangent = if round.is_multiple_of(17) {
                ns
            } else {
                v().normalize()
            };
            let mut h = HitItem {
                ray: Ray {
                    org: v().into(),
                    t_enter: 0.0,
                    dir: v().normalize().into(),
                    t_max: 2.0 * u(),
                },
                ng: ng.into(),
                ns: ns.into(),
                tangent: tangent.into(),
                material: (u() * materials as f32) as u32 % materials,
                ..Default::default()
            };
            h.path.pixel = (u() * 1e6) as u32;
            h.path.sample = round as u32;
            h.path.depth = 1 + (i + round) as u32 % 8;
            h.path.throughput = [u(), u(), u()];
            h.path.bsdf_pdf = if i % 2 == 0 { u() } else { 0.0 };
            if i % 4 == 1 {
                h.flags = HIT_ALBEDO_SET;
                h.albedo = [u(), u(), u()];
            }
            h
        })
        .collect()
}

fn uniforms(seed: u32) -> impl FnMut() -> f32 {
    let mut state = seed;
    move || {
        state = pcg(state);
        (state >> 8) as f32 / 16_777_216.0
    }
}

/// Eye rays eight at a time are [`eye_rays`]' rays, on tiles whose width is not a
/// multiple of eight, through a pinhole and through a thin lens.
#[test]
fn eye_rays_in_lanes_are_the_one_at_a_time_rays() {
    for aperture_radius in [0.0, 0.3] {
        let camera = Camera::new(&crate::scene::Camera {
            eye: [1.0, 2.0, -5.0],
            target: [0.5, 0.0, 0.0],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 50.0,
            width: 61,
            height: 37,
            aperture_radius,
            ..Default::default()
        })
        .unwrap();
        eye_rays_in_lanes_match(&camera);
    }
}

fn eye_rays_in_lanes_match(camera: &Camera) {
    let camera = *camera;
    for (x0, y0, w, h, sample) in [(0, 0, 61, 37, 0), (3, 5, 13, 7, 9), (60, 36, 1, 1, 2)] {
        let req = TileRequest {
            x0,
            y0,
            w,
            h,
            sample,
            reserved: [0; 3],
        };
        let one: Vec<RayItem> = eye_rays(&req, &camera, sobol(7)).collect();
        let mut wide = Vec::new();
        for y in y0..y0 + h {
            for x in (x0..x0 + w).step_by(LANES) {
                let (rays, n) = eye_ray_lanes::<LANES>(&req, &camera, sobol(7), x, y);
                wide.extend_from_slice(&rays[..n]);
            }
        }
        assert_eq!(
            bytemuck::cast_slice::<_, u8>(&one),
            bytemuck::cast_slice::<_, u8>(&wide)
        );
    }
}

/// A chunk of one leaf of `count` random triangles in the unit cube, every fifth with
/// two corners the same and one with all three the same (no normal), in runs of three
/// materials; with `attrs`, the triangles have vertex normals (every third zero, which
/// leaves the geometric normal), texture coordinates, both or neither, by turns.
fn chunk_payload(u: &mut impl FnMut() -> f32, count: u32, attrs: bool) -> Vec<u8> {
    use crate::geometry::*;
    let mut vertices: Vec<[f32; 3]> = (0..3 * count).map(|_| [u(), u(), u()]).collect();
    for t in (0..count as usize).step_by(5) {
        vertices[3 * t + 2] = vertices[3 * t + 1];
    }
    vertices[4] = vertices[3];
    vertices[5] = vertices[3];
    let tris: Vec<TriGeom> = (0..count)
        .map(|t| TriGeom::new([3 * t, 3 * t + 1, 3 * t + 2]))
        .collect();
    let frame = BvhFrame::around(Vec3::ZERO, Vec3::ONE);
    let (lo, hi) = frame.quantize(Vec3::ZERO, Vec3::ONE);
    let nodes = [BvhNode::new(lo, hi, 0, count)];
    let runs = material_runs((0..count).map(|t| t / 3 % 3));
    let attrs: Vec<TriAttr> = if attrs {
        (0..count)
            .map(|t| {
                let mut v = || [u() - 0.5, u() - 0.5, u() - 0.5];
                let n = if t % 3 == 0 {
                    [[0.0; 3]; 3]
                } else {
                    [v(), v(), v()]
                };
                TriAttr {
                    n,
                    uv: [[u(), u()], [u(), u()], [u(), u()]],
                    flags: [0, ATTR_NORMALS, ATTR_UV, ATTR_NORMALS | ATTR_UV][t as usize % 4],
                    reserved: 0,
                }
            })
            .collect()
    } else {
        Vec::new()
    };
    let header = GeomHeader {
        magic: GEOM_MAGIC,
        version: GEOM_VERSION,
        tri_count: count,
        attr_count: attrs.len() as u32,
        node_count: 1,
        vertex_count: vertices.len() as u32,
        material_run_count: runs.len() as u32,
        bvh_origin: frame.origin.into(),
        bvh_scale: frame.scale.into(),
        ..Default::default()
    };
    encode(&header, &nodes, &vertices, &tris, &runs, &[], &attrs)
}

/// Hit records eight at a time are [`make_hit`]'s, bit for bit, in blocks of 1 to 8 rays
/// with some lanes missing, on chunks with and without vertex attributes of each kind; the lanes
/// without a hit are left as they were.
#[test]
fn eight_hit_records_at_once_are_the_one_at_a_time_records() {
    let mut u = uniforms(43);
    let mut made = 0;
    for attrs in [false, true] {
        let payload = chunk_payload(&mut u, 13, attrs);
        let chunk = GeometryChunk::parse(&payload).unwrap();
        let untouched = HitItem {
            flags: 7,
            albedo: [f32::NAN; 3],
            ..Default::default()
        };
        let mut wide = [untouched; LANES];
        for round in 0..300 {
            let n = 1 + round % LANES;
            let items: Vec<RayItem> = hits(&mut u, round, n, 4)
                .iter()
                .map(|h| RayItem {
                    ray: h.ray,
                    path: h.path,
                })
                .collect();
            let found: [Option<Hit>; LANES] = std::array::from_fn(|l| {
                (l < n && (round + l) % 5 != 0).then(|| Hit {
                    t: u(),
                    tri: (u() * 13.0) as u32 % 13,
                    b1: 0.5 * u(),
                    b2: 0.5 * u(),
                })
            });
            wide.fill(untouched);
            make_hit_lanes(&items, &chunk, &found, &mut wide);
            for l in 0..LANES {
                let want = match (&found[l], items.get(l)) {
                    (Some(hit), Some(item)) => {
                        made += 1;
                        make_hit(item, &chunk, hit)
                    }
                    _ => untouched,
                };
                assert_eq!(
                    bytemuck::bytes_of(&want),
                    bytemuck::bytes_of(&wide[l]),
                    "attributes {attrs}, round {round}, lane {l}"
                );
            }
        }
    }
    assert!(made > 2000, "{made} records made");
}

/// Eight hits at a time give the bits one at a time gives, in batches of 1 to 8.
#[test]
fn eight_light_samples_at_once_are_the_one_at_a_time_samples() {
    let mut u = uniforms(11);
    // A sky of a bright band above a dim one, on a 4 x 2 grid.
    let grid = (4, 2);
    let sky_block =
        crate::sky::encode_distribution(grid, &[4.0, 3.0, 2.0, 1.0, 0.5, 0.0, 0.2, 0.1]);
    let (payload, _) = encode(
        &[
            LightSource::Triangle {
                p0: [0.0, 2.0, 0.0],
                e1: [1.0, 0.0, 0.0],
                e2: [0.0, 0.0, 1.0],
                le: [5.0, 5.0, 4.0],
            },
            LightSource::Triangle {
                p0: [-1.0, 1.9, -1.0],
                e1: [0.0, 0.0, 0.5],
                e2: [0.5, 0.0, 0.0],
                le: [1.0, 2.0, 3.0],
            },
            LightSource::Triangle {
                p0: [2.0, 0.0, 0.0],
                e1: [0.0, 1.0, 0.0],
                e2: [0.0, 0.0, 1.0],
                le: [0.5, 0.5, 0.5],
            },
            LightSource::Point {
                position: [0.5, 1.5, 0.5],
                intensity: [3.0, 2.0, 1.0],
            },
            LightSource::Spot {
                position: [0.0, 1.8, 0.0],
                axis: [0.0, -1.0, 0.0],
                cos_start: 0.9,
                cos_end: 0.5,
                intensity: [6.0; 3],
            },
            LightSource::Distant {
                towards: [0.6, 0.8, 0.0],
                irradiance: [1.0, 1.5, 2.0],
            },
            LightSource::Environment {
                scale: [0.5, 0.4, 0.3],
                mean_luminance: 0.2,
            },
        ],
        8.0,
        Some(&sky_block),
    );
    let table = LightTable::parse(&payload).unwrap();
    let s = shading();
    let (mut lit, mut wide_dark) = (0, 0);
    // One buffer for every round, as the kernel keeps it, starting with garbage: each
    // lane written must be written whole.
    let garbage = ShadowItem {
        contribution: [f32::NAN; 3],
        flags: 7,
        reserved: 7,
        ..Default::default()
    };
    let mut wide = [Ok(garbage); LANES];
    for round in 0..400 {
        let hits = hits(&mut u, round, 1 + round % LANES, 9);
        sample_light_lanes(&hits, &table, &s, &mut wide).unwrap();
        for (l, h) in hits.iter().enumerate() {
            match (sample_light(h, &table, &s).unwrap(), wide[l]) {
                (Ok(a), Ok(b)) => {
                    assert_eq!(
                        bytemuck::bytes_of(&a),
                        bytemuck::bytes_of(&b),
                        "{round}/{l}"
                    );
                    lit += 1;
                }
                (Err(a), Err(b)) => {
                    assert_eq!(
                        bytemuck::bytes_of(&a),
                        bytemuck::bytes_of(&b),
                        "{round}/{l}"
                    );
                    wide_dark += usize::from(h.material < 2);
                }
                (a, b) => panic!("{round}/{l}: one at a time {a:?}, eight {b:?}"),
            }
        }
    }
    assert!(lit > 300 && wide_dark > 150, "{lit} lit, {wide_dark} dark");
}

/// As for light samples: shading eight hits at a time gives the same messages.
#[test]
fn eight_hits_shaded_at_once_are_the_one_at_a_time_messages() {
    let mut u = uniforms(29);
    let s = shading();
    let (mut continued, mut refracted) = (0, 0);
    // As for light samples, one buffer starting with garbage.
    let mut wide = [ControlMsg {
        reserved: [7; 2],
        contribution: [f32::NAN; 3],
        reserved2: 7,
        ..Default::default()
    }; LANES];
    for round in 0..400 {
        let hits = hits(&mut u, round, 1 + round % LANES, 9);
        shade_lanes(&hits, &s, &mut wide).unwrap();
        for (l, h) in hits.iter().enumerate() {
            let one = shade(h, &s).unwrap();
            // The shading kernel reads the light request off the message.
            let requested = one.flags & MSG_LIGHT_REQUESTED != 0;
            assert_eq!(requested, wants_light_sample(h, &s).unwrap(), "{round}/{l}");
            assert_eq!(
                bytemuck::bytes_of(&one),
                bytemuck::bytes_of(&wide[l]),
                "{round}/{l}"
            );
            continued += usize::from(one.flags & MSG_CONTINUE != 0 && h.material < 2);
            let through = h.ray.dir[0] * h.ng[0] + h.ray.dir[1] * h.ng[1] + h.ray.dir[2] * h.ng[2];
            let out = one.next.ray.dir;
            let out = out[0] * h.ng[0] + out[1] * h.ng[1] + out[2] * h.ng[2];
            refracted += usize::from(one.flags & MSG_CONTINUE != 0 && through * out > 0.0);
        }
    }
    assert!(continued > 300, "{continued} continued");
    assert!(refracted > 100, "{refracted} refracted");
}

/// Russian roulette weighs the throughput with radiance's `1 / eta^2` inside glass undone:
/// a path inside a dielectric (eta scale 2.25) survives as often as the same path outside,
/// and its throughput is divided by the same survival probability.
#[test]
fn russian_roulette_weighs_the_throughput_times_the_eta_scale() {
    let shaded = |throughput: f32, eta_scale: f32, pixel: u32| ControlMsg {
        kind: MSG_SHADED,
        flags: MSG_CONTINUE,
        next: RayItem {
            ray: Ray::default(),
            path: PathState {
                pixel,
                depth: RR_DEPTH + 2,
                eta_scale,
                throughput: [throughput; 3],
                ..Default::default()
            },
        },
        ..Default::default()
    };
    let survivors = |throughput: f32, eta_scale: f32| {
        let mut weights = Vec::new();
        for pixel in 0..4000 {
            if let Some(next) = continue_path(&shaded(throughput, eta_scale, pixel), 8, sobol(5)) {
                weights.push(next.path.throughput[0]);
            }
        }
        weights
    };
    let (outside, inside) = (survivors(0.4, 1.0), survivors(0.4 / 2.25, 2.25));
    assert_eq!(outside.len(), inside.len(), "the same roulette");
    let (n, n_in) = (outside[0], inside[0]);
    assert!((n - 1.0).abs() < 1e-6, "outside: 0.4 / 0.4 = {n}");
    assert!((n_in - 1.0 / 2.25).abs() < 1e-6, "inside: {n_in}");
    assert!(
        (outside.len() as f64 / 4000.0 - 0.4).abs() < 0.03,
        "{} survived",
        outside.len()
    );
}
