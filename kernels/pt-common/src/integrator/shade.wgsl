// GPU twin of `pt_shade`: emission with MIS and a BSDF-sampled continuation to control
// (port 0, ControlMsg); hits that want a light sample also go to port 1 (HitItem).

fn execute(i: u32) {
    let h = in_base(i);
    let m = material(input[h + 19u]);
    let wo = -hit_dir(h);
    let throughput = inv3(h + 12u);
    let bsdf_pdf_prev = inf_(h + 15u);
    let light_pdf_area = m.light_pdf_area;
    let cos_light = dot(inv3(h + 16u), wo);
    var contribution = vec3<f32>(0.0);
    if (m.flags & MAT_EMISSIVE) != 0u && cos_light > 0.0 {
        var weight = 1.0;
        if bsdf_pdf_prev > 0.0 && light_pdf_area > 0.0 {
            let t = hit_t(h);
            let light_pdf = light_pdf_area * t * t / cos_light;
            weight = power_heuristic(bsdf_pdf_prev, light_pdf);
        }
        contribution = throughput * m.ke * weight;
    }
    let o = out_base(0u, i, 0u);
    begin_msg(o, h, MSG_SHADED);
    put_v3(o + 4u, contribution);
    let depth = input[h + 10u];
    let wants_light = depth < max_depth() && (m.flags & MAT_REFLECTS) != 0u
        && (m.flags & MAT_SPECULAR) == 0u;
    var flags = 0u;
    if wants_light {
        flags = MSG_LIGHT_REQUESTED;
        copy_in(out_base(1u, i, 0u), h, HIT_WORDS);
        emit(1u, i, 0u);
    }
    put_u(o + 1u, flags);
    emit(0u, i, 0u);
    if depth >= max_depth() { return; }
    let at = bsdf_at(h, m);
    if !at.ok { return; }
    let pixel = input[h + 8u];
    let sample = input[h + 9u];
    let u_lobe = uniform(pixel, sample, depth, P_BSDF_LOBE);
    let u1 = uniform(pixel, sample, depth, P_BSDF_U);
    let u2 = uniform(pixel, sample, depth, P_BSDF_V);
    let s = bsdf_sample(at.bsdf, to_local(at.frame, wo), u_lobe, u1, u2);
    if !s.ok { return; }
    let wi = normalized(to_world(at.frame, s.wi));
    // A refracted direction leaves through the other side, a reflected one through this.
    let side = dot(wi, at.ng);
    if (s.wi.z < 0.0 && side >= 0.0) || (s.wi.z >= 0.0 && side <= 0.0) { return; }
    let p = hit_point(h);
    put_u(o + 1u, flags | MSG_CONTINUE);
    put_v3(o + 8u, offset_origin(p, at.ng, wi));
    put_f(o + 11u, 0.0);
    put_v3(o + 12u, wi);
    put_f(o + 15u, f32_inf());
    put_u(o + 18u, depth + 1u);
    put_v3(o + 20u, throughput * s.weight);
    put_f(o + 23u, s.pdf);
    // `PathState::eta_scale`: a refraction's squared relative index.
    var eta_scale = inf_(h + 11u);
    if s.wi.z < 0.0 && at.bsdf.kind == BSDF_DIELECTRIC { eta_scale = eta_scale * at.bsdf.eta.x * at.bsdf.eta.x; }
    put_f(o + 19u, eta_scale);
}
