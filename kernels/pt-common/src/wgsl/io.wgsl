// Word access to the host prelude's `input` and `out` arrays, and the vector helpers of glam
// that both the tracing and the shading kernels use, with glam's exact operations.

fn inf_(w: u32) -> f32 { return bitcast<f32>(input[w]); }
fn inv3(w: u32) -> vec3<f32> { return vec3<f32>(inf_(w), inf_(w + 1u), inf_(w + 2u)); }
fn put_u(w: u32, v: u32) { out[w] = v; }
fn put_f(w: u32, v: f32) { out[w] = bitcast<u32>(v); }
fn put_v3(w: u32, v: vec3<f32>) { put_f(w, v.x); put_f(w + 1u, v.y); put_f(w + 2u, v.z); }
fn copy_in(dst: u32, src: u32, words: u32) {
    for (var k = 0u; k < words; k++) { out[dst + k] = input[src + k]; }
}
fn zero_out(dst: u32, words: u32) {
    for (var k = 0u; k < words; k++) { out[dst + k] = 0u; }
}

// glam's `normalize_or_zero`.
fn normalize_or_zero(v: vec3<f32>) -> vec3<f32> {
    let rcp = 1.0 / sqrt(dot(v, v));
    if rcp > 0.0 && rcp < 3.4e38 { return v * rcp; }
    return vec3<f32>(0.0);
}

// glam's `any_orthonormal_vector` (Duff et al.), with Rust's `signum` (-0.0 counts as negative).
fn any_orthonormal(n: vec3<f32>) -> vec3<f32> {
    let sign = select(1.0, -1.0, (bitcast<u32>(n.z) >> 31u) == 1u);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    return vec3<f32>(b, sign + n.y * n.y * a, -n.y);
}
