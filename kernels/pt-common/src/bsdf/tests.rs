//! Sampling, consistency and energy tests of every BSDF.

use super::*;

/// Chi-square test of `sample` against `pdf` over a (theta, phi) grid of the sphere (theta
/// rather than its cosine, so that the bins near the poles are narrow enough for peaked
/// lobes).
fn chi_square(bsdf: &Bsdf, wo: Vec3) {
    let (nt, np, n) = (20usize, 20usize, 400_000usize);
    let mut observed = vec![0f64; nt * np];
    let mut x = 0x1234_5678u32;
    let mut next = || {
        x = crate::rng::pcg(x);
        (x >> 8) as f32 / 16_777_216.0
    };
    for _ in 0..n {
        if let Some(s) = bsdf.sample(wo, next(), next(), next()) {
            let theta = s.wi.z.clamp(-1.0, 1.0).acos() / PI;
            let phi = s.wi.y.atan2(s.wi.x).rem_euclid(2.0 * PI);
            let (i, j) = (
                ((theta * nt as f32) as usize).min(nt - 1),
                ((phi / (2.0 * PI)) * np as f32) as usize % np,
            );
            observed[i * np + j] += 1.0;
        }
    }
    // Expected counts: integrate the pdf over each bin (d omega = sin theta d theta d phi).
    let sub = 32;
    let mut expected = vec![0f64; nt * np];
    for i in 0..nt {
        for j in 0..np {
            let mut acc = 0.0;
            for a in 0..sub {
                for b in 0..sub {
                    let theta = std::f64::consts::PI * (i as f64 + (a as f64 + 0.5) / sub as f64)
                        / nt as f64;
                    let phi =
                        2.0 * std::f64::consts::PI * (j as f64 + (b as f64 + 0.5) / sub as f64)
                            / np as f64;
                    let (st, ct) = theta.sin_cos();
                    let wi = Vec3::new((st * phi.cos()) as f32, (st * phi.sin()) as f32, ct as f32);
                    acc += bsdf.pdf(wo, wi) as f64 * st;
                }
            }
            let area =
                (std::f64::consts::PI / nt as f64) * (2.0 * std::f64::consts::PI / np as f64);
            expected[i * np + j] = acc / (sub * sub) as f64 * area * n as f64;
        }
    }
    // Pool bins with small expectation, as the chi-square test requires.
    let (mut chi2, mut dof, mut pool_o, mut pool_e) = (0.0, 0usize, 0.0, 0.0);
    for (o, e) in observed.iter().zip(&expected) {
        if *e < 5.0 {
            pool_o += o;
            pool_e += e;
        } else {
            chi2 += (o - e) * (o - e) / e;
            dof += 1;
        }
    }
    if pool_e > 5.0 {
        chi2 += (pool_o - pool_e) * (pool_o - pool_e) / pool_e;
        dof += 1;
    }
    let critical = crate::testing::chi2_critical((dof - 1) as f64);
    assert!(
        chi2 < critical,
        "{bsdf:?} wo {wo}: chi2 {chi2:.1} >= {critical:.1} with {dof} bins"
    );
}

/// The sampling weights' mean (an albedo estimate) agrees with brute-force integration
/// of `eval`, so `eval`, `pdf` and `sample` are consistent with each other.
fn albedo_agrees(bsdf: &Bsdf, wo: Vec3) {
    let mut x = 99u32;
    let mut next = || {
        x = crate::rng::pcg(x);
        (x >> 8) as f32 / 16_777_216.0
    };
    let n = 200_000;
    let mut sampled = Vec3::ZERO;
    for _ in 0..n {
        if let Some(s) = bsdf.sample(wo, next(), next(), next()) {
            sampled += s.weight;
        }
    }
    sampled /= n as f32;
    let integral = integrate_eval(bsdf, wo);
    let err = (sampled - integral).abs().max_element();
    assert!(
        err < 0.01 + 0.02 * integral.max_element(),
        "{bsdf:?}: sampled {sampled} vs integral {integral}"
    );
}

/// The integral of `eval` over the sphere of incident directions (midpoint rule).
fn integrate_eval(bsdf: &Bsdf, wo: Vec3) -> Vec3 {
    let (nt, np) = (2000, 400);
    let mut integral = Vec3::ZERO;
    for i in 0..nt {
        let theta = (i as f32 + 0.5) / nt as f32 * PI;
        for j in 0..np {
            let phi = 2.0 * PI * (j as f32 + 0.5) / np as f32;
            let wi = Vec3::new(
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            );
            integral += bsdf.eval(wo, wi) * theta.sin();
        }
    }
    integral * (PI / nt as f32 * 2.0 * PI / np as f32)
}

fn dirs() -> [Vec3; 3] {
    [
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(0.5, 0.2, 0.8).normalize(),
        Vec3::new(-0.8, 0.3, 0.2).normalize(),
    ]
}

#[test]
fn lambert_sampling_matches_its_pdf() {
    let b = Bsdf::Lambert {
        albedo: Vec3::new(0.7, 0.5, 0.2),
    };
    for wo in dirs() {
        chi_square(&b, wo);
        albedo_agrees(&b, wo);
    }
}

#[test]
fn ashikhmin_shirley_sampling_matches_its_pdf() {
    for b in [
        Bsdf::AshikhminShirley {
            rd: Vec3::splat(0.3),
            rs: Vec3::splat(0.4),
            nu: 10.0,
            nv: 10.0,
        },
        Bsdf::AshikhminShirley {
            rd: Vec3::new(0.5, 0.2, 0.1),
            rs: Vec3::splat(0.2),
            nu: 50.0,
            nv: 4.0,
        },
        Bsdf::AshikhminShirley {
            rd: Vec3::ZERO,
            rs: Vec3::splat(0.9),
            nu: 100.0,
            nv: 100.0,
        },
    ] {
        for wo in dirs() {
            chi_square(&b, wo);
            albedo_agrees(&b, wo);
        }
    }
}

#[test]
fn half_vector_distribution_is_normalised() {
    for (nu, nv) in [(1.0, 1.0), (10.0, 100.0), (500.0, 20.0)] {
        let (nt, np) = (4000, 200);
        let mut sum = 0.0f64;
        for i in 0..nt {
            let theta = (i as f32 + 0.5) / nt as f32 * 0.5 * PI;
            for j in 0..np {
                let phi = 2.0 * PI * (j as f32 + 0.5) / np as f32;
                let h = Vec3::new(
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                );
                sum += (as_specular_d(h, nu, nv) * theta.sin()) as f64;
            }
        }
        sum *= 0.5 * std::f64::consts::PI / nt as f64 * 2.0 * std::f64::consts::PI / np as f64;
        assert!((sum - 1.0).abs() < 0.01, "nu {nu} nv {nv}: {sum}");
    }
}

#[test]
fn cos_sin_turn_is_within_3e7_of_the_exact_values_in_every_quadrant() {
    let (mut worst, mut worst_norm) = (0.0f64, 0.0f64);
    for i in 0..=200_000u32 {
        let u = i as f32 / 200_000.0;
        let (c, s) = cos_sin_turn(u);
        let phi = 2.0 * std::f64::consts::PI * u as f64;
        worst = worst
            .max((c as f64 - phi.cos()).abs())
            .max((s as f64 - phi.sin()).abs());
        worst_norm = worst_norm.max(((c * c + s * s) as f64 - 1.0).abs());
    }
    assert!(worst < 3e-7, "largest error {worst}");
    assert!(
        worst_norm < 6e-7,
        "largest |cos^2 + sin^2 - 1| {worst_norm}"
    );
    // The quadrants' corners.
    assert_eq!(cos_sin_turn(0.0), (1.0, 0.0));
    assert_eq!(cos_sin_turn(0.25), (-0.0, 1.0));
    assert_eq!(cos_sin_turn(0.5), (-1.0, -0.0));
    assert_eq!(cos_sin_turn(0.75), (0.0, -1.0));
}

fn rough_dielectrics() -> Vec<Bsdf> {
    let mut out = Vec::new();
    for eta in [1.5, 1.0 / 1.5, 1.33] {
        for (alpha_x, alpha_y) in [(0.2, 0.2), (0.5, 0.5), (0.3, 0.8)] {
            out.push(Bsdf::Dielectric(Dielectric {
                eta,
                ggx: Ggx { alpha_x, alpha_y },
            }));
        }
    }
    out
}

fn rough_conductors() -> Vec<Bsdf> {
    [(0.1, 0.1), (0.4, 0.4), (0.2, 0.7)]
        .into_iter()
        .map(|(alpha_x, alpha_y)| {
            Bsdf::Conductor(Conductor {
                // Gold's pbrt-v4 spectrum at 650, 550 and 450 nm.
                eta: Vec3::new(0.166, 0.421, 1.373),
                k: Vec3::new(3.15, 2.34, 1.80),
                ggx: Ggx { alpha_x, alpha_y },
            })
        })
        .collect()
}

#[test]
fn rough_dielectric_sampling_matches_its_pdf_and_eval_on_the_whole_sphere() {
    for b in rough_dielectrics() {
        for wo in dirs() {
            chi_square(&b, wo);
            albedo_agrees(&b, wo);
        }
    }
}

#[test]
fn rough_conductor_sampling_matches_its_pdf_and_eval() {
    for b in rough_conductors() {
        for wo in dirs() {
            chi_square(&b, wo);
            albedo_agrees(&b, wo);
        }
    }
}

/// The frame seen from the other side (a half turn about the tangent, keeping handedness).
fn other_side(w: Vec3) -> Vec3 {
    Vec3::new(w.x, -w.y, -w.z)
}

#[test]
fn every_bsdf_is_reciprocal() {
    let mut x = 7u32;
    let mut next = || {
        x = crate::rng::pcg(x);
        (x >> 8) as f32 / 16_777_216.0
    };
    let mut dir = |upper: bool| {
        let (z, phi) = (next(), 2.0 * PI * next());
        let r = (1.0 - z * z).sqrt();
        Vec3::new(r * phi.cos(), r * phi.sin(), if upper { z } else { -z })
    };
    let value = |b: &Bsdf, wo: Vec3, wi: Vec3| b.eval(wo, wi) / wi.z.abs();
    let close =
        |a: Vec3, b: Vec3| (a - b).abs().max_element() <= 2e-3 * a.abs().max_element().max(1e-3);
    let mut all = rough_dielectrics();
    all.extend(rough_conductors());
    all.push(Bsdf::Lambert {
        albedo: Vec3::new(0.7, 0.5, 0.2),
    });
    let mut transmissions = 0;
    for b in &all {
        for _ in 0..2000 {
            let (wo, wi) = (dir(true), dir(true));
            let (f, back) = (value(b, wo, wi), value(b, wi, wo));
            assert!(close(f, back), "{b:?} reflection {wo} {wi}: {f} vs {back}");
            if let Bsdf::Dielectric(d) = b {
                // Radiance through an interface is scaled by 1 / eta^2 each way:
                // f(wo, wi; eta) eta^2 = f(wi, wo; 1 / eta).
                let wi = dir(false);
                // Near-grazing microfacets are left out: there the Fresnel term's
                // sensitivity turns float rounding of the dot products into visible error.
                match d.half_vector(wo, wi) {
                    Some((wm, _)) if wo.dot(wm).abs() > 0.05 && wi.dot(wm).abs() > 0.05 => {}
                    _ => continue,
                }
                let reverse = Bsdf::Dielectric(Dielectric {
                    eta: 1.0 / d.eta,
                    ..*d
                });
                let f = value(b, wo, wi) * (d.eta * d.eta);
                let back = value(&reverse, other_side(wi), other_side(wo));
                assert!(
                    close(f, back),
                    "{b:?} transmission {wo} {wi}: {f} vs {back}"
                );
                transmissions += usize::from(f.max_element() > 0.0);
            }
        }
    }
    assert!(
        transmissions > 2000,
        "only {transmissions} transmissions compared"
    );
}

/// The flux a BSDF scatters for light arriving from `wo`: the mean sample weight, with
/// radiance's `1 / eta^2` on refraction undone.
fn scattered_flux(b: &Bsdf, wo: Vec3) -> f32 {
    let mut x = 3u32;
    let mut next = || {
        x = crate::rng::pcg(x);
        (x >> 8) as f32 / 16_777_216.0
    };
    let n = 200_000;
    let mut sum = 0.0;
    for _ in 0..n {
        if let Some(s) = b.sample(wo, next(), next(), next()) {
            let eta = match b {
                Bsdf::Dielectric(d) if s.wi.z < 0.0 => d.eta,
                _ => 1.0,
            };
            sum += s.weight.max_element() * eta * eta;
        }
    }
    sum / n as f32
}

#[test]
fn white_furnace_smooth_interfaces_conserve_energy_and_rough_ones_lose_only_what_single_scattering_misses(
) {
    let glass = |eta: f32, alpha: f32| {
        Bsdf::Dielectric(Dielectric {
            eta,
            ggx: Ggx {
                alpha_x: alpha,
                alpha_y: alpha,
            },
        })
    };
    // A conductor that reflects everything: Fresnel 1 at every angle.
    let mirror = |alpha: f32| {
        Bsdf::Conductor(Conductor {
            eta: Vec3::ZERO,
            k: Vec3::splat(1e4),
            ggx: Ggx {
                alpha_x: alpha,
                alpha_y: alpha,
            },
        })
    };
    for wo in dirs() {
        for b in [
            glass(1.5, 0.0),
            glass(1.0 / 1.5, 0.0),
            mirror(0.0),
            Bsdf::ThinDielectric { eta: 1.5 },
        ] {
            let flux = scattered_flux(&b, wo);
            assert!((flux - 1.0).abs() < 1e-3, "{b:?} wo {wo}: {flux}");
        }
        for (b, least) in [
            (glass(1.5, 0.05), 0.95),
            (glass(1.5, 0.5), 0.6),
            (mirror(0.05), 0.95),
            (mirror(0.5), 0.6),
        ] {
            let flux = scattered_flux(&b, wo);
            assert!(flux <= 1.005 && flux >= least, "{b:?} wo {wo}: {flux}");
        }
    }
}

#[test]
fn fresnel_reflectance_has_its_closed_forms() {
    use microfacet::{fresnel_conductor, fresnel_dielectric};
    for eta in [1.33f32, 1.5, 2.4] {
        let normal = ((eta - 1.0) / (eta + 1.0)).powi(2);
        assert!((fresnel_dielectric(1.0, eta) - normal).abs() < 1e-6);
        assert!((fresnel_dielectric(1.0, 1.0 / eta) - normal).abs() < 1e-6);
        // Past the critical angle inside the denser medium, everything reflects.
        let critical = (1.0 - 1.0 / (eta * eta)).sqrt();
        assert_eq!(fresnel_dielectric(critical * 0.9, 1.0 / eta), 1.0);
        assert!((fresnel_dielectric(0.0, eta) - 1.0).abs() < 1e-6);
        // A conductor without absorption is a dielectric.
        for cos in [0.1f32, 0.5, 0.9] {
            let c = fresnel_conductor(cos, Vec3::splat(eta), Vec3::ZERO);
            assert!((c.x - fresnel_dielectric(cos, eta)).abs() < 1e-5, "{cos}");
        }
    }
    let (n, k) = (Vec3::new(0.2, 0.9, 1.1), Vec3::new(3.9, 2.4, 2.2));
    let normal = ((n - 1.0) * (n - 1.0) + k * k) / ((n + 1.0) * (n + 1.0) + k * k);
    assert!((fresnel_conductor(1.0, n, k) - normal).abs().max_element() < 1e-5);
}

#[test]
fn ggx_normals_and_visible_normals_are_normalized() {
    for (alpha_x, alpha_y) in [(0.05f32, 0.05f32), (0.3, 0.3), (0.2, 0.9)] {
        let ggx = Ggx { alpha_x, alpha_y };
        let (nt, np) = (8000, 400);
        let (mut projected, mut visible) = (0.0f64, 0.0f64);
        let w = Vec3::new(0.6, -0.3, 0.74).normalize();
        for i in 0..nt {
            let theta = (i as f32 + 0.5) / nt as f32 * 0.5 * PI;
            for j in 0..np {
                let phi = 2.0 * PI * (j as f32 + 0.5) / np as f32;
                let wm = Vec3::new(
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                );
                let d_omega = (theta.sin() * 0.5 * PI / nt as f32 * 2.0 * PI / np as f32) as f64;
                projected += (ggx.d(wm) * wm.z) as f64 * d_omega;
                visible += ggx.visible_pdf(w, wm) as f64 * d_omega;
            }
        }
        assert!((projected - 1.0).abs() < 0.01, "{ggx:?}: {projected}");
        assert!((visible - 1.0).abs() < 0.01, "{ggx:?}: {visible}");
    }
}
