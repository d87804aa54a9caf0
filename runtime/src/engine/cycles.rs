//! The cycles of a pipeline's graph through which items can multiply without end.
//!
//! Cycles are how pipelines iterate (the path tracer's rays go round from tracing to shading
//! and back), and a cycle that passes each item on at most once per input ends when its
//! kernels stop passing items on. One that passes some items on more than once (a port that
//! makes several items per input and leads back to itself) can grow without end. The graph
//! alone cannot tell the two apart, so the kernels say how many items an input may make on
//! each port ([`outcore_kernel_api::KernelSpec::port_at_most`]): an edge inside a cycle from
//! a port of more than one per input, or of no bound declared, is reported here. A kernel
//! that splits one input over several ports (a result and a request) is taken not to
//! multiply, since which ports an item goes round on is the kernel's to know; what the
//! analysis misses, the transient-data bound of the run catches.

use super::HostKernel;
use std::collections::VecDeque;

/// One warning per edge that lies on a cycle and may carry more items round it than came
/// in: the kernel and port, their bound, and the cycle as a path of kernel names.
/// `routes[k][port]` are the kernels kernel `k`'s port feeds.
pub(super) fn amplifying_cycles(kernels: &[HostKernel], routes: &[Vec<Vec<usize>>]) -> Vec<String> {
    // An edge of a port that makes nothing per input carries nothing round a cycle.
    let feeds = |k: usize| {
        routes[k]
            .iter()
            .enumerate()
            .filter(move |(port, _)| kernels[k].spec.ports[*port].max_per_input != Some(0))
            .flat_map(|(_, targets)| targets.iter().copied())
    };
    let mut warnings = Vec::new();
    for (k, kernel) in kernels.iter().enumerate() {
        for (port, targets) in routes[k].iter().enumerate() {
            let spec = &kernel.spec.ports[port];
            let bound = match spec.max_per_input {
                Some(n) if n <= 1 => continue,
                Some(n) => format!("up to {n} items per input item"),
                None => "no bound declared on the items an input makes".to_owned(),
            };
            let mut seen = Vec::new();
            for &t in targets {
                if seen.contains(&t) {
                    continue;
                }
                seen.push(t);
                let Some(back) = shortest_path(t, k, &feeds, kernels.len()) else {
                    continue;
                };
                let cycle: Vec<&str> = std::iter::once(k)
                    .chain(back)
                    .map(|i| kernels[i].name.as_str())
                    .collect();
                warnings.push(format!(
                    "port \"{}.{}\" ({bound}) lies on the cycle {}: items can multiply round \
                     it without end",
                    kernel.name,
                    spec.name,
                    cycle.join(" -> ")
                ));
            }
        }
    }
    warnings
}

/// The kernels from `from` to `to` (both included) along the fewest edges of `feeds`.
fn shortest_path<I: Iterator<Item = usize>>(
    from: usize,
    to: usize,
    feeds: &impl Fn(usize) -> I,
    n: usize,
) -> Option<Vec<usize>> {
    let mut came_from: Vec<Option<usize>> = vec![None; n];
    let mut reached = vec![false; n];
    reached[from] = true;
    let mut queue = VecDeque::from([from]);
    while let Some(k) = queue.pop_front() {
        if k == to {
            let mut path = vec![to];
            let mut at = to;
            while let Some(prev) = came_from[at] {
                path.push(prev);
                at = prev;
            }
            path.reverse();
            return Some(path);
        }
        for next in feeds(k) {
            if !reached[next] {
                reached[next] = true;
                came_from[next] = Some(k);
                queue.push_back(next);
            }
        }
    }
    None
}
