// Geometry-chunk traversal shared by the GPU ray and shadow kernels: the WGSL twin of
// `pt_common::geometry` (same layout, same traversal order, same acceptance tests), so a GPU
// hit differs from the CPU's only by floating-point rounding.
//
// Expects the host prelude (`chunk`, `input`, `out` bindings) and `io.wgsl` before it.

// Words of the payload header; BVH nodes start right after it.
const GEOM_HEADER_WORDS: u32 = 24u;
const NODE_WORDS: u32 = 4u;
const VERTEX_WORDS: u32 = 3u;
const TRI_WORDS: u32 = 2u;
const RUN_WORDS: u32 = 2u;
const ATTR_WORDS: u32 = 17u;
const NO_ATTR: u32 = 0xffffffffu;
const ATTR_NORMALS: u32 = 1u;
const ATTR_UV: u32 = 2u;
const STACK_SIZE: u32 = 128u;

fn cf(w: u32) -> f32 { return bitcast<f32>(chunk[w]); }
fn cv3(w: u32) -> vec3<f32> { return vec3<f32>(cf(w), cf(w + 1u), cf(w + 2u)); }
fn cv2(w: u32) -> vec2<f32> { return vec2<f32>(cf(w), cf(w + 1u)); }

fn tri_count() -> u32 { return chunk[2]; }
fn attr_count() -> u32 { return chunk[3]; }
fn node_count() -> u32 { return chunk[4]; }
fn vertex_count() -> u32 { return chunk[5]; }
fn attr_index_count() -> u32 { return chunk[6]; }
fn material_run_count() -> u32 { return chunk[7]; }
fn cell_min() -> vec3<f32> { return cv3(8u); }
fn cell_max() -> vec3<f32> { return cv3(12u); }
fn bvh_origin() -> vec3<f32> { return cv3(16u); }
fn bvh_scale() -> vec3<f32> { return cv3(20u); }
fn node_base(n: u32) -> u32 { return GEOM_HEADER_WORDS + n * NODE_WORDS; }
fn vertex_base(v: u32) -> u32 { return GEOM_HEADER_WORDS + node_count() * NODE_WORDS + v * VERTEX_WORDS; }
fn tri_base(t: u32) -> u32 { return vertex_base(vertex_count()) + t * TRI_WORDS; }
fn run_base(r: u32) -> u32 { return tri_base(tri_count()) + r * RUN_WORDS; }
fn attr_index_base() -> u32 { return run_base(material_run_count()); }
fn attr_base(a: u32) -> u32 { return attr_index_base() + attr_index_count() + a * ATTR_WORDS; }

// `GeometryChunk::attr`: triangle t's attribute record, or NO_ATTR.
fn attr_of(t: u32) -> u32 {
    if attr_index_count() != 0u { return chunk[attr_index_base() + t]; }
    if attr_count() != 0u { return t; }
    return NO_ATTR;
}

// A triangle's corner 0 and edges, as `GeometryChunk::corners`.
struct Corners { p0: vec3<f32>, e1: vec3<f32>, e2: vec3<f32> }

// `TriGeom::v`: the three 21-bit vertex indices of triangle t.
fn tri_vertices(t: u32) -> vec3<u32> {
    let b = tri_base(t);
    let w0 = chunk[b];
    let w1 = chunk[b + 1u];
    return vec3<u32>(w0 & 0x1fffffu, (w0 >> 21u) | ((w1 & 0x3ffu) << 11u), w1 >> 10u);
}

fn corners(t: u32) -> Corners {
    let v = tri_vertices(t);
    let p0 = cv3(vertex_base(v.x));
    return Corners(p0, cv3(vertex_base(v.y)) - p0, cv3(vertex_base(v.z)) - p0);
}

// `GeometryChunk::material`: the material of the last run starting at or before triangle t.
fn tri_material(t: u32) -> u32 {
    var lo = 0u;
    var hi = material_run_count();
    while lo < hi {
        let mid = (lo + hi) / 2u;
        if chunk[run_base(mid)] <= t { lo = mid + 1u; } else { hi = mid; }
    }
    return chunk[run_base(max(lo, 1u) - 1u) + 1u];
}

// Entry and exit distances through a box, as `geometry::slab`.
fn slab(mn: vec3<f32>, mx: vec3<f32>, org: vec3<f32>, inv: vec3<f32>) -> vec2<f32> {
    let a = (mn - org) * inv;
    let b = (mx - org) * inv;
    let lo = min(a, b);
    let hi = max(a, b);
    return vec2<f32>(max(max(lo.x, lo.y), lo.z), min(min(hi.x, hi.y), hi.z));
}

struct NodeHit { hit: bool, t0: f32 }

// A node's box: six 16-bit steps of the chunk's BVH frame in its first three words, as
// `BvhFrame::dequantize`.
fn node_hit(n: u32, org: vec3<f32>, inv: vec3<f32>, t_max: f32) -> NodeHit {
    let b = node_base(n);
    let w0 = chunk[b];
    let w1 = chunk[b + 1u];
    let w2 = chunk[b + 2u];
    let qmin = vec3<f32>(f32(w0 & 0xffffu), f32(w0 >> 16u), f32(w1 & 0xffffu));
    let qmax = vec3<f32>(f32(w1 >> 16u), f32(w2 & 0xffffu), f32(w2 >> 16u));
    let o = bvh_origin();
    let sc = bvh_scale();
    let s = slab(o + qmin * sc, o + qmax * sc, org, inv);
    return NodeHit(s.x <= s.y && s.y >= 0.0 && s.x <= t_max, s.x);
}

struct TriHit { hit: bool, t: f32, b1: f32, b2: f32 }

// Möller-Trumbore, as `geometry::intersect`.
fn intersect(t: u32, org: vec3<f32>, dir: vec3<f32>) -> TriHit {
    let c = corners(t);
    let e1 = c.e1;
    let e2 = c.e2;
    let p = cross(dir, e2);
    let det = dot(e1, p);
    let miss = TriHit(false, 0.0, 0.0, 0.0);
    if abs(det) < 1e-20 { return miss; }
    let inv = 1.0 / det;
    let s = org - c.p0;
    let b1 = dot(s, p) * inv;
    if !(b1 >= 0.0 && b1 <= 1.0) { return miss; }
    let q = cross(s, e1);
    let b2 = dot(dir, q) * inv;
    if b2 < 0.0 || b1 + b2 > 1.0 { return miss; }
    return TriHit(true, dot(e2, q) * inv, b1, b2);
}

struct Closest { hit: bool, t: f32, tri: u32, b1: f32, b2: f32 }

fn closest_hit(org: vec3<f32>, dir: vec3<f32>, t_max: f32) -> Closest {
    let inv = 1.0 / dir;
    var best = Closest(false, 0.0, 0u, 0.0, 0.0);
    var limit = t_max;
    if node_count() == 0u || !node_hit(0u, org, inv, limit).hit { return best; }
    var stack: array<u32, STACK_SIZE>;
    stack[0] = 0u;
    var top = 1u;
    while top > 0u {
        top -= 1u;
        let n = stack[top];
        if !node_hit(n, org, inv, limit).hit { continue; }
        let b = node_base(n);
        let prims = chunk[b + 3u] & 15u;
        let first = chunk[b + 3u] >> 4u;
        if prims > 0u {
            for (var i = first; i < first + prims; i++) {
                let h = intersect(i, org, dir);
                if h.hit && h.t > 0.0 && h.t <= limit && (!best.hit || h.t < best.t) {
                    best = Closest(true, h.t, i, h.b1, h.b2);
                    limit = h.t;
                }
            }
            continue;
        }
        let ha = node_hit(first, org, inv, limit);
        let hb = node_hit(first + 1u, org, inv, limit);
        if ha.hit && hb.hit {
            if ha.t0 <= hb.t0 {
                stack[top] = first + 1u;
                stack[top + 1u] = first;
            } else {
                stack[top] = first;
                stack[top + 1u] = first + 1u;
            }
            top += 2u;
        } else if ha.hit {
            stack[top] = first;
            top += 1u;
        } else if hb.hit {
            stack[top] = first + 1u;
            top += 1u;
        }
    }
    return best;
}

fn any_hit(org: vec3<f32>, dir: vec3<f32>, t_max: f32) -> bool {
    let inv = 1.0 / dir;
    if node_count() == 0u { return false; }
    var stack: array<u32, STACK_SIZE>;
    stack[0] = 0u;
    var top = 1u;
    while top > 0u {
        top -= 1u;
        let n = stack[top];
        if !node_hit(n, org, inv, t_max).hit { continue; }
        let b = node_base(n);
        let prims = chunk[b + 3u] & 15u;
        let first = chunk[b + 3u] >> 4u;
        if prims > 0u {
            for (var i = first; i < first + prims; i++) {
                let h = intersect(i, org, dir);
                if h.hit && h.t > 0.0 && h.t < t_max { return true; }
            }
            continue;
        }
        stack[top] = first;
        stack[top + 1u] = first + 1u;
        top += 2u;
    }
    return false;
}


