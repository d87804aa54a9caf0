// Stream compaction of a kernel's outputs on the GPU (the paper's scratch space for filtering
// and compaction). The kernel wrote each output into a fixed slot and set the slot's flag;
// these passes pack each port's flagged slots to the front of that port's region, in slot
// order, so only the packed items are read back.
//
// Slots of port p are `starts[p] .. starts[p + 1]`; its items are `words[p]` words each and
// its region begins at word `bases[p]` of both `raw` and `packed`.

struct Compact {
    slots: u32,
    ports: u32,
    blocks: u32,
    reserved: u32,
    starts: array<vec4<u32>, 3>,
    bases: array<vec4<u32>, 2>,
    words: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<storage, read> cp: Compact;
@group(0) @binding(1) var<storage, read> flags: array<u32>;
@group(0) @binding(2) var<storage, read_write> scan: array<u32>;
@group(0) @binding(3) var<storage, read_write> block_sums: array<u32>;
@group(0) @binding(4) var<storage, read> raw: array<u32>;
@group(0) @binding(5) var<storage, read_write> packed: array<u32>;
// Per port: packed item count.
@group(0) @binding(6) var<storage, read_write> counts: array<u32>;

const BLOCK: u32 = 256u;
var<workgroup> tmp: array<u32, 256>;

fn start(p: u32) -> u32 { return cp.starts[p / 4u][p % 4u]; }
fn base(p: u32) -> u32 { return cp.bases[p / 4u][p % 4u]; }
fn words(p: u32) -> u32 { return cp.words[p / 4u][p % 4u]; }

// Pass 1: exclusive scan of the flags within each block of 256 slots.
@compute @workgroup_size(256)
fn scan_blocks(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let i = wid.x * BLOCK + lid.x;
    var v = 0u;
    if i < cp.slots { v = flags[i]; }
    tmp[lid.x] = v;
    workgroupBarrier();
    for (var off = 1u; off < BLOCK; off = off * 2u) {
        var t = 0u;
        if lid.x >= off { t = tmp[lid.x - off]; }
        workgroupBarrier();
        tmp[lid.x] = tmp[lid.x] + t;
        workgroupBarrier();
    }
    if i < cp.slots { scan[i] = tmp[lid.x] - v; }
    if lid.x == BLOCK - 1u { block_sums[wid.x] = tmp[lid.x]; }
}

// The exclusive scan of everything before slot `i` (block sums already scanned).
fn global_rank(i: u32) -> u32 {
    if i >= cp.slots {
        return block_sums[cp.blocks];
    }
    return block_sums[i / BLOCK] + scan[i];
}

// Pass 2 (one invocation): exclusive scan of the block sums, then the per-port counts.
@compute @workgroup_size(1)
fn scan_sums() {
    var carry = 0u;
    for (var b = 0u; b < cp.blocks; b++) {
        let s = block_sums[b];
        block_sums[b] = carry;
        carry += s;
    }
    block_sums[cp.blocks] = carry;
    for (var p = 0u; p < cp.ports; p++) {
        counts[p] = global_rank(start(p + 1u)) - global_rank(start(p));
    }
}

// Pass 3: every flagged slot copies its item to its packed place.
@compute @workgroup_size(256)
fn scatter(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= cp.slots || flags[i] == 0u { return; }
    var p = 0u;
    while p + 1u < cp.ports && i >= start(p + 1u) { p++; }
    let w = words(p);
    let rank = global_rank(i) - global_rank(start(p));
    let src = base(p) + (i - start(p)) * w;
    let dst = base(p) + rank * w;
    for (var k = 0u; k < w; k++) { packed[dst + k] = raw[src + k]; }
}
