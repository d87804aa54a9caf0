//! Every lane operation against the scalar operation of its lane, bit for bit.
use super::*;

/// Each lane of every vector operation is the scalar glam operation, bit for bit, on
/// values that include zeros, infinities and NaN.
#[test]
fn every_lane_computes_what_glam_computes() {
    let specials = [0.0, -0.0, 1.0, -2.5, 1e-30, 3e38, f32::INFINITY, f32::NAN];
    let mut state = 7u32;
    let mut next = || {
        state = crate::rng::pcg(state);
        if state.is_multiple_of(5) {
            specials[(state >> 8) as usize % specials.len()]
        } else {
            (state >> 8) as f32 / 1e6 - 8.0
        }
    };
    let same = |a: f32, b: f32| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
    for _ in 0..200 {
        let a: [Vec3; LANES] = std::array::from_fn(|_| Vec3::new(next(), next(), next()));
        let b: [Vec3; LANES] = std::array::from_fn(|_| Vec3::new(next(), next(), next()));
        let (va, vb) = (V8::from_fn(|l| a[l]), V8::from_fn(|l| b[l]));
        let (dot, cross, norm, nz) = (
            va.dot(vb),
            va.cross(vb),
            va.normalize(),
            va.normalize_or_zero(),
        );
        let (max, zero, len) = (va.abs().max_element(), va.is_zero(), va.length());
        for l in 0..LANES {
            assert!(same(dot.0[l], a[l].dot(b[l])), "dot {:?} {:?}", a[l], b[l]);
            for k in 0..3 {
                assert!(same(cross.at(l)[k], a[l].cross(b[l])[k]));
                assert!(same(norm.at(l)[k], a[l].normalize()[k]));
                assert!(same(nz.at(l)[k], a[l].normalize_or_zero()[k]));
                assert!(same((va / dot).at(l)[k], (a[l] / dot.0[l])[k]));
            }
            let unit = a[l].normalize_or_zero();
            if unit != Vec3::ZERO {
                let lanes = V8::from_fn(|_| unit).any_orthonormal_vector().at(l);
                let one = V::<1>::splat(unit).any_orthonormal_vector().at(0);
                for k in 0..3 {
                    assert!(same(lanes[k], unit.any_orthonormal_vector()[k]));
                    assert!(same(one[k], unit.any_orthonormal_vector()[k]));
                }
            }
            assert!(same(max.0[l], a[l].abs().max_element()));
            assert!(same(va.x.max(vb.x).0[l], a[l].x.max(b[l].x)));
            assert!(same(len.0[l], a[l].length()));
            assert_eq!(zero.at(l), a[l] == Vec3::ZERO);
            assert_eq!(va.x.le(vb.y).at(l), a[l].x <= b[l].y);
        }
    }
}

/// Compares, masks, selects, min/max and the integer operations, eight lanes wide (with
/// AVX2 where the build has it) against the scalar operation of each lane.
#[test]
fn eight_lane_masks_and_integers_are_the_scalar_operations() {
    let specials = [0.0, -0.0, 1.0, -2.5, f32::INFINITY, f32::NAN, 7.0, -7.0];
    let mut state = 3u32;
    let mut next = || {
        state = crate::rng::pcg(state);
        state
    };
    let same = |a: f32, b: f32| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
    for round in 0..500 {
        let pick = |r: u32| specials[r as usize % specials.len()];
        let a: [f32; LANES] = std::array::from_fn(|_| pick(next()));
        let b: [f32; LANES] = std::array::from_fn(|_| pick(next()));
        let (ua, ub): ([u32; LANES], [u32; LANES]) = (
            std::array::from_fn(|_| next()),
            std::array::from_fn(|_| next() % 40),
        );
        let (fa, fb) = (F(a), F(b));
        let (lt, le, gt, ge, eq) = (fa.lt(fb), fa.le(fb), fa.gt(fb), fa.ge(fb), fa.eq(fb));
        let (both, either, not) = (lt & ge, lt | eq, !le);
        let picked = gt.select(fa, fb);
        let (max, min) = (fa.greater_of(fb), fa.lesser_of(fb));
        let (mul, add) = (U(ua).wrapping_mul(U(ub)), U(ua).wrapping_add(U(ub)));
        let (xor, shift) = (U(ua).xor(U(ub)), U(ua).shift_right(U(ub)));
        for l in 0..LANES {
            let (x, y) = (a[l], b[l]);
            assert_eq!(
                [lt.at(l), le.at(l), gt.at(l), ge.at(l), eq.at(l)],
                [x < y, x <= y, x > y, x >= y, x == y],
                "round {round} {x} {y}"
            );
            assert_eq!(
                [both.at(l), either.at(l), not.at(l)],
                [false, x <= y, x > y || x.is_nan() || y.is_nan()]
            );
            assert!(same(picked.0[l], if x > y { x } else { y }));
            assert!(same(max.0[l], if x > y { x } else { y }));
            assert!(same(min.0[l], if x < y { x } else { y }));
            assert_eq!(mul.0[l], ua[l].wrapping_mul(ub[l]));
            assert_eq!(add.0[l], ua[l].wrapping_add(ub[l]));
            assert_eq!(xor.0[l], ua[l] ^ ub[l]);
            assert_eq!(shift.0[l], ua[l] >> (ub[l] & 31));
        }
        let bits = lt.bits();
        assert_eq!(
            bits,
            (0..LANES).fold(0, |m, l| m | u32::from(a[l] < b[l]) << l)
        );
        assert_eq!(lt.any(), bits != 0);
        assert_eq!(lt.all(), bits == 0xff);
    }
}
