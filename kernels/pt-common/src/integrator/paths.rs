//! A path's next step after shading (Russian roulette and the depth cap), and the control
//! messages of escaped rays and shadow-ray results.

#[allow(unused_imports)]
use super::*;

/// Control's decision on a shaded path: the next ray after Russian roulette, or `None` when
/// the path ends.
pub fn continue_path(msg: &ControlMsg, max_depth: u32, sampler: Sampler) -> Option<RayItem> {
    if msg.kind != MSG_SHADED || msg.flags & MSG_CONTINUE == 0 || msg.next.path.depth > max_depth {
        return None;
    }
    let mut next = msg.next;
    let depth = next.path.depth;
    if depth > RR_DEPTH {
        let t = Vec3::from(next.path.throughput);
        let q = (t * next.path.eta_scale).max_element().min(0.95);
        if q <= 0.0
            || uniform(
                sampler,
                next.path.pixel,
                next.path.sample,
                depth,
                Purpose::Roulette,
            ) >= q
        {
            return None;
        }
        next.path.throughput = (t / q).into();
    }
    Some(next)
}

/// The message for a ray that left the scene.
pub fn escaped(item: &RayItem) -> ControlMsg {
    ControlMsg {
        kind: MSG_ESCAPED,
        next: *item,
        ..Default::default()
    }
}

/// The message for a shadow ray: its contribution if unoccluded, else nothing.
pub fn shadow_result(s: &ShadowItem, occluded: bool) -> ControlMsg {
    let mut msg = ControlMsg {
        kind: if occluded { MSG_OCCLUDED } else { MSG_LIGHT },
        ..Default::default()
    };
    if !occluded {
        msg.contribution = s.contribution;
    }
    msg.next.path.pixel = s.pixel;
    msg.next.path.sample = s.sample;
    msg.next.path.depth = s.depth;
    msg
}
