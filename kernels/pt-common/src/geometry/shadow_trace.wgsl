// GPU twin of `pt_shadow_trace`'s execute: an occluded segment or one that reaches its light
// goes to control (port 0, ControlMsg); one that leaves the cell first goes on (port 1,
// ShadowItem).

const SHADOW_WORDS: u32 = 16u;
const MSG_LIGHT: u32 = 3u;
const MSG_OCCLUDED: u32 = 4u;

// `integrator::shadow_result`.
fn result(i: u32, src: u32, occluded: bool) {
    let o = out_base(0u, i, 0u);
    zero_out(o, 24u);
    if occluded {
        put_u(o, MSG_OCCLUDED);
    } else {
        put_u(o, MSG_LIGHT);
        out[o + 4u] = input[src + 8u];
        out[o + 5u] = input[src + 9u];
        out[o + 6u] = input[src + 10u];
    }
    out[o + 16u] = input[src + 11u];
    out[o + 17u] = input[src + 12u];
    out[o + 18u] = input[src + 13u];
    emit(0u, i, 0u);
}

fn execute(i: u32) {
    let src = in_base(i);
    if dispatch.chunk == NO_CHUNK {
        result(i, src, false);
        return;
    }
    let org = inv3(src);
    let dir = inv3(src + 4u);
    let t_max = inf_(src + 7u);
    let t1 = slab(cell_min(), cell_max(), org, 1.0 / dir).y;
    if any_hit(org, dir, min(t1, t_max)) {
        result(i, src, true);
    } else if t1 < t_max {
        let o = out_base(1u, i, 0u);
        copy_in(o, src, SHADOW_WORDS);
        put_f(o + 3u, t1);
        emit(1u, i, 0u);
    } else {
        result(i, src, false);
    }
}
