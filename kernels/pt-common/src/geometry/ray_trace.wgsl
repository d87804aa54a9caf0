// GPU twin of `pt_ray_trace`'s execute: closest hit inside the chunk's cell, else onward to
// the next chunk, else escaped. Ports: 0 hits (HitItem), 1 continue (RayItem), 2 escaped
// (ControlMsg). Item layouts are `pt_common::items` in 32-bit words. `params`: the
// partition's bounds (`Partition::bounds_params`).

const RAY_ITEM_WORDS: u32 = 16u;
const HIT_WORDS: u32 = 36u;
const MSG_WORDS: u32 = 24u;
const MSG_ESCAPED: u32 = 1u;

fn escaped(i: u32, src: u32) {
    let o = out_base(2u, i, 0u);
    zero_out(o, 8u);
    put_u(o, MSG_ESCAPED);
    copy_in(o + 8u, src, RAY_ITEM_WORDS);
    emit(2u, i, 0u);
}

// `integrator::make_hit`.
fn write_hit(i: u32, src: u32, org: vec3<f32>, dir: vec3<f32>, h: Closest) {
    let c = corners(h.tri);
    let e1 = c.e1;
    let e2 = c.e2;
    let ng = normalize_or_zero(cross(e1, e2));
    let b0 = 1.0 - h.b1 - h.b2;
    var ns = ng;
    var uv = vec2<f32>(h.b1, h.b2);
    var dpdu = e1;
    let attr = attr_of(h.tri);
    if attr != NO_ATTR {
        let a = attr_base(attr);
        let flags = chunk[a + 15u];
        if (flags & ATTR_NORMALS) != 0u {
            let n = cv3(a) * b0 + cv3(a + 3u) * h.b1 + cv3(a + 6u) * h.b2;
            if dot(n, n) > 0.0 { ns = n * (1.0 / sqrt(dot(n, n))); }
        }
        if (flags & ATTR_UV) != 0u {
            let t0 = cv2(a + 9u);
            let t1 = cv2(a + 11u);
            let t2 = cv2(a + 13u);
            uv = t0 * b0 + t1 * h.b1 + t2 * h.b2;
            let d1 = t1 - t0;
            let d2 = t2 - t0;
            let det = d1.x * d2.y - d1.y * d2.x;
            if abs(det) > 1e-12 { dpdu = (e1 * d2.y - e2 * d1.y) / det; }
        }
    }
    let tg = dpdu - ns * dot(ns, dpdu);
    var tangent: vec3<f32>;
    if dot(tg, tg) > 1e-20 { tangent = tg * (1.0 / sqrt(dot(tg, tg))); } else { tangent = any_orthonormal(ns); }
    let o = out_base(0u, i, 0u);
    copy_in(o, src, RAY_ITEM_WORDS);
    put_f(o + 7u, h.t);
    put_v3(o + 16u, ng);
    put_u(o + 19u, tri_material(h.tri));
    put_v3(o + 20u, ns);
    put_u(o + 23u, 0u);
    put_f(o + 24u, uv.x);
    put_f(o + 25u, uv.y);
    zero_out(o + 26u, 6u);
    put_v3(o + 32u, tangent);
    put_u(o + 35u, 0u);
    emit(0u, i, 0u);
}

fn bound_word(w: u32) -> f32 { return bitcast<f32>(params[w]); }

// `Partition::leaves_scene_at`.
fn leaves_scene_at(org: vec3<f32>, dir: vec3<f32>, t1: f32) -> bool {
    if any(dir == vec3<f32>(0.0)) { return false; }
    let mn = vec3<f32>(bound_word(0u), bound_word(1u), bound_word(2u));
    let mx = vec3<f32>(bound_word(3u), bound_word(4u), bound_word(5u));
    return t1 >= slab(mn, mx, org, 1.0 / dir).y;
}

fn execute(i: u32) {
    let src = in_base(i);
    if dispatch.chunk == NO_CHUNK {
        escaped(i, src);
        return;
    }
    let org = inv3(src);
    let dir = inv3(src + 4u);
    let t_max = inf_(src + 7u);
    let t1 = slab(cell_min(), cell_max(), org, 1.0 / dir).y;
    let h = closest_hit(org, dir, min(t1, t_max));
    if h.hit {
        write_hit(i, src, org, dir, h);
    } else if t1 < t_max && !leaves_scene_at(org, dir, t1) {
        let o = out_base(1u, i, 0u);
        copy_in(o, src, RAY_ITEM_WORDS);
        put_f(o + 3u, t1);
        emit(1u, i, 0u);
    } else {
        escaped(i, src);
    }
}
