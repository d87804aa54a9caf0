//! The binding prelude the host puts before every GPU kernel's WGSL: the convention of
//! `kernel-api/README.md` ("GPU kernels"), generated per kernel because it bakes in item sizes and
//! output capacities.

use outcore_kernel_api::{GpuKernel, KernelSpec};
use std::fmt::Write;

/// Per port `(max outputs per item, words per item, slot prefix, word prefix)`.
pub type PortWords = (u64, u64, u64, u64);

/// The full WGSL module of a GPU kernel: prelude, then its body.
pub fn wgsl(spec: &KernelSpec, g: &GpuKernel, ports: &[PortWords]) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "// outcore host prelude\n\
         struct OutcoreDispatch {{ count: u32, chunk: u32, chunk_words: u32, reserved: u32 }}\n\
         @group(0) @binding(0) var<storage, read> dispatch: OutcoreDispatch;\n\
         @group(0) @binding(1) var<storage, read> params: array<u32>;\n\
         @group(0) @binding(2) var<storage, read> chunk: array<u32>;\n\
         @group(0) @binding(3) var<storage, read> input: array<u32>;\n\
         @group(0) @binding(4) var<storage, read_write> out: array<u32>;\n\
         @group(0) @binding(5) var<storage, read_write> emitted: array<u32>;\n\
         const NO_CHUNK: u32 = 0xffffffffu;\n\
         const IN_WORDS: u32 = {}u;\n\
         fn in_base(i: u32) -> u32 {{ return i * IN_WORDS; }}\n",
        spec.input_item_size / 4
    );
    let mut slot = String::from("fn out_slot(port: u32, i: u32, k: u32) -> u32 {\n    var r = 0xffffffffu;\n    switch port {\n");
    let mut base = String::from(
        "fn out_base(port: u32, i: u32, k: u32) -> u32 {\n    var r = 0u;\n    switch port {\n",
    );
    for (p, &(max, words, slot_prefix, word_prefix)) in ports.iter().enumerate() {
        let _ = writeln!(
            slot,
            "        case {p}u: {{ r = dispatch.count * {slot_prefix}u + i * {max}u + k; }}"
        );
        let _ = writeln!(
            base,
            "        case {p}u: {{ r = dispatch.count * {word_prefix}u + (i * {max}u + k) * {words}u; }}"
        );
    }
    for f in [&mut slot, &mut base] {
        f.push_str("        default: {}\n    }\n    return r;\n}\n");
    }
    s.push_str(&slot);
    s.push_str(&base);
    s.push_str("fn emit(port: u32, i: u32, k: u32) { emitted[out_slot(port, i, k)] = 1u; }\n");
    let _ = write!(
        s,
        "@compute @workgroup_size({})\n\
         fn outcore_main(@builtin(global_invocation_id) gid: vec3<u32>) {{\n    \
             if gid.x < dispatch.count {{ execute(gid.x); }}\n}}\n\
         // kernel body\n{}",
        g.workgroup_size, g.wgsl
    );
    s
}
