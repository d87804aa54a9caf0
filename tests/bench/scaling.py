#!/usr/bin/env python3
"""Out-of-core scaling (the paper's Figure 7) and throughput against spp (Figure 8, bottom).

Generates scenes of increasing size with `outcore generate`, renders each at a small fixed
resolution and spp inside a cgroup v1 memory limit (page cache included, so the OS cannot
absorb what does not fit), with (a) outcore, its RAM cache inside the limit and chunks read
past the page cache (`--page-cache bypass`, O_DIRECT; `--page-cache drop` for buffered reads
whose pages are dropped), and (b) the `--engine incore` baseline over memory-mapped files.
Records wall time, bytes read from storage (rusage block input) and peak memory (the
cgroup's max usage), prints Markdown tables and writes every number to a JSON file that
`outcore report --bench` plots.

Needs root (cgroup v1 memory controller at /sys/fs/cgroup/memory, /proc/sys/vm/drop_caches).
outcore's runs (`--runs`) go round the sizes in turn, so a drift in the machine's speed falls
on every size alike. A baseline run that exceeds BASELINE_FACTOR x outcore's time on the same
scene is stopped and reported as "more than" that time. `--throttle-mbps` / `--throttle-iops` cap the disk for
both engines alike (cgroup v1 blkio), to reproduce a slower storage system such as the
paper's 220 MB/s RAID on a fast disk. `--read-ahead-kb` sets the disk's read-ahead for the
runs (restored afterwards): demand paging reads that much around every fault, so a virtual
disk configured with a large read-ahead hides the cost of random page faults; the Linux
default is 128.

Usage: tests/bench/scaling.py [--limit-mb 1024] [--sizes 1e6,4e6,16e6,64e6,128e6]
       [--res 128] [--spp 4] [--sweep-spp 4,16,64,256,1024] [--sweep-size 16e6]
       [--baseline-factor 12] [--in-flight N] [--throttle-mbps M] [--throttle-iops N] [--read-ahead-kb K]
       [--runs 1] [--page-cache bypass|drop] [--in-memory-sizes 220e6] [--transient-mb 128]
       [--append]
       [--out target/bench/scaling.json]

`--in-memory-sizes` renders those sizes a second way in the same rounds: with no memory
limit beyond the machine's and a RAM cache that holds the whole scene, caches dropped as
before, so every chunk is still read once. The two times of one scene separate what the
memory limit costs from what the larger scene costs by itself (more bytes to read once,
deeper searches, more cells to walk), which the comparison with a smaller scene mixes.
"""

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BIN = ROOT / "target/release/outcore"
BENCH = ROOT / "target/bench"
CGROUP = Path("/sys/fs/cgroup/memory")
BLKIO = Path("/sys/fs/cgroup/blkio")
THROTTLE = {}


def sh(*args, **kw):
    return subprocess.run([str(a) for a in args], check=True, **kw)


def scene_format():
    """The preprocessed-scene format this checkout writes (`pt_common::scene::SCENE_FORMAT`)."""
    src = (ROOT / "kernels/pt-common/src/scene.rs").read_text()
    return int(re.search(r"pub const SCENE_FORMAT: u32 = (\d+);", src).group(1))


def scene(triangles, res):
    """Generate and preprocess a scene of about `triangles` at `res` x `res` (cached; a
    generated scene is kept, and preprocessed again when its chunks are of an older format)."""
    name = f"scale-{triangles}-{res}"
    static = BENCH / f"{name}-static"
    manifest = static / "manifest.json"
    if manifest.exists():
        found = json.loads(manifest.read_text())["application"]["pt"]["format"]
        if found == scene_format():
            return static
        print(f"{static}: scene format {found}, preprocessing again for format {scene_format()}",
              file=sys.stderr)
    js = BENCH / f"{name}.json"
    if not (js.exists() and (BENCH / f"{name}-models").is_dir()):
        sh(BIN, "generate", "--triangles", triangles, "--out", js, "--force",
           stdout=subprocess.DEVNULL)
    doc = json.loads(js.read_text())
    doc["camera"]["width"] = doc["camera"]["height"] = res
    js.write_text(json.dumps(doc))
    sh(BIN, "preprocess", js, "--out", static, "--force", stdout=subprocess.DEVNULL)
    return static


def data_bytes(static):
    return sum(f.stat().st_size for f in static.iterdir() if f.name.startswith("chunk"))


def read_ahead_file(path):
    """The read-ahead setting of the disk holding `path`."""
    st = os.stat(path)
    dev = Path(f"/sys/dev/block/{os.major(st.st_dev)}:{os.minor(st.st_dev)}").resolve()
    for d in (dev, dev.parent):
        f = d / "queue" / "read_ahead_kb"
        if f.exists():
            return f
    sys.exit(f"no read_ahead_kb for the disk of {path} under {dev}")


def disk_read_gbps(static, most=2 << 30, threads=8, block=1 << 20):
    """The disk's read bandwidth in GB/s: up to `most` bytes of `static`'s chunk files read
    with O_DIRECT (past the page cache, as outcore reads them) in `block`-sized pieces,
    `threads` at a time. The out-of-core rows are bound by it; it varies over time on a
    shared virtual disk, so it is taken before and after the runs."""
    import mmap
    import threading
    pieces = []
    for f in sorted(static.glob("chunk*")):
        size = f.stat().st_size
        pieces += [(f, off) for off in range(0, size - block + 1, block)]
    pieces = pieces[: most // block]
    lock, it, total = threading.Lock(), iter(pieces), [0]

    def reader():
        buf, fds = mmap.mmap(-1, block), {}
        while True:
            with lock:
                piece = next(it, None)
            if piece is None:
                break
            f, off = piece
            if f not in fds:
                fds[f] = os.open(f, os.O_RDONLY | os.O_DIRECT)
            n = os.preadv(fds[f], [buf], off)
            with lock:
                total[0] += n
        for fd in fds.values():
            os.close(fd)

    start = time.monotonic()
    workers = [threading.Thread(target=reader) for _ in range(threads)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    return total[0] / (time.monotonic() - start) / 1e9


def drop_caches():
    os.sync()
    Path("/proc/sys/vm/drop_caches").write_text("1\n")


def limited_run(cmd, limit_bytes, timeout):
    """Runs `cmd` inside a fresh memory cgroup; returns wall s, storage bytes read, peak
    bytes, whether it finished, and its stats JSON path if any."""
    group = CGROUP / f"outcore-bench-{os.getpid()}"
    group.mkdir(exist_ok=True)
    (group / "memory.limit_in_bytes").write_text(str(limit_bytes))
    io_group = None
    if THROTTLE:
        io_group = BLKIO / f"outcore-bench-{os.getpid()}"
        io_group.mkdir(exist_ok=True)
        dev = THROTTLE["dev"]
        if THROTTLE.get("bps"):
            (io_group / "blkio.throttle.read_bps_device").write_text(f"{dev} {THROTTLE['bps']}")
        if THROTTLE.get("iops"):
            (io_group / "blkio.throttle.read_iops_device").write_text(f"{dev} {THROTTLE['iops']}")
    drop_caches()

    def enter():
        (group / "cgroup.procs").write_text(str(os.getpid()))
        if io_group:
            (io_group / "cgroup.procs").write_text(str(os.getpid()))

    start = time.monotonic()
    p = subprocess.Popen([str(c) for c in cmd], preexec_fn=enter,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    finished = True
    deadline = start + timeout
    while True:
        pid, status, usage = os.wait4(p.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() > deadline:
            p.send_signal(signal.SIGKILL)
            pid, status, usage = os.wait4(p.pid, 0)
            finished = False
            break
        time.sleep(0.05)
    wall = time.monotonic() - start
    err = p.stderr.read().decode(errors="replace")
    peak = int((group / "memory.max_usage_in_bytes").read_text())
    group.rmdir()
    if io_group:
        io_group.rmdir()
    if finished and os.waitstatus_to_exitcode(status) != 0:
        sys.exit(f"{cmd}: failed:\n{err}")
    return {"wall_s": wall, "read_bytes": usage.ru_inblock * 512, "peak_bytes": peak,
            "finished": finished}


PAGE_CACHE = "bypass"
# outcore's transient pool (`pools.transient_bytes`), MiB: `--transient-mb`.
TRANSIENT_MB = 128


def render_cmd(static, engine, spp, cache_mb, threads, stats, in_flight=0):
    """The render; `in_flight` > 0 lets that many paths be under way, with transient queues
    spilling to disk past 32 MiB. outcore reads chunks with the `PAGE_CACHE` policy and
    keeps transient items in a pool of `TRANSIENT_MB`."""
    cmd = [BIN, "render", static, "--spp", spp, "--threads", threads, "--gpus", "0",
           "--engine", engine, "--out", BENCH / "scaling.exr", "--force", "--stats", stats]
    if engine == "pipeline":
        cmd += ["--ram-cache-mb", cache_mb, "--page-cache", PAGE_CACHE]
        if in_flight:
            cmd += ["--set", f"parameters.max_paths_in_flight={in_flight}",
                    "--set", f"pools.transient_bytes={TRANSIENT_MB << 20}",
                    "--set", f"pools.spill_above_bytes={32 << 20}",
                    "--set", f"pools.spill_dir={BENCH}"]
        else:
            cmd += ["--set", f"pools.transient_bytes={TRANSIENT_MB << 20}"]
    return cmd


def rays(stats):
    d = json.loads(Path(stats).read_text())
    if "rays" in d:
        return d["rays"]
    k = d["kernels"]
    return sum(sum(k[n][p]["items_in"] for p in ("cpu", "gpu")) - k[n]["ports"].get("continue", 0)
               for n in ("ray_trace", "shadow_trace"))


def median_run(runs):
    """The run of median time stands for its row; every time is kept with it."""
    ours = dict(sorted(runs, key=lambda r: r["wall_s"])[len(runs) // 2])
    ours["wall_s_runs"] = [r["wall_s"] for r in runs]
    return ours


def in_memory_run(static, a, threads, stats, ram):
    """outcore on `static` with a RAM cache a quarter larger than its chunks and a memory
    limit of 80 % of the machine's RAM, so that nothing is evicted or read twice."""
    cache_mb = max(a.limit_mb // 2, int(data_bytes(static) * 1.25) >> 20)
    limit = int(ram * 0.8)
    if (cache_mb << 20) + (512 << 20) > limit:
        sys.exit(f"{static}: a cache of {cache_mb} MiB does not fit in 80 % of this machine's RAM")
    r = limited_run(render_cmd(static, "pipeline", a.spp, cache_mb, threads, stats,
                               a.in_flight), limit, 24 * 3600)
    r["rays"], r["ram_cache_mb"], r["limit_bytes"] = rays(stats), cache_mb, limit
    return r


def print_in_memory(rows, sizes):
    """The table of what the limit costs: each in-memory size against itself under the
    limit, and against the smallest size under the limit."""
    first = [r for r in rows if r["triangles"] == min(sizes)][-1]["outcore"]["wall_s"]
    print("\n| triangles | outcore under the limit s | outcore, cache holds the scene, no limit s | "
          "cost of the limit | in memory vs smallest size | storage MB read in memory | peak MB in memory |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        mem = row.get("outcore_in_memory")
        if not mem:
            continue
        lim = row["outcore"]["wall_s"]
        print(f"| {row['triangles']:,} | {lim:.2f} | {mem['wall_s']:.2f} | {lim / mem['wall_s']:.2f}x | "
              f"{mem['wall_s'] / first:.2f}x | {mem['read_bytes'] / 1e6:.0f} | {mem['peak_bytes'] / 1e6:.0f} |")
    sys.stdout.flush()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--limit-mb", type=int, default=1024)
    ap.add_argument("--sizes", default="1e6,4e6,16e6,64e6,128e6")
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--sweep-spp", default="4,16,64,256,1024")
    ap.add_argument("--sweep-size", default="16e6")
    ap.add_argument("--baseline-factor", type=float, default=12.0)
    ap.add_argument("--in-flight", type=int, default=0,
                    help="paths in flight for the scaling rows, spilling queues to disk (0: default cap)")
    ap.add_argument("--sweep-in-flight", type=int, default=0,
                    help="paths in flight for the spp sweep, spilling queues to disk (0: default cap)")
    ap.add_argument("--append", action="store_true",
                    help="add to the results already in --out instead of replacing them")
    ap.add_argument("--throttle-mbps", type=float, default=0)
    ap.add_argument("--throttle-iops", type=int, default=0)
    ap.add_argument("--read-ahead-kb", type=int, default=0,
                    help="the disk's read-ahead during the runs (0: leave it as it is)")
    ap.add_argument("--runs", type=int, default=1,
                    help="outcore runs per size (the median is reported; the baseline runs once)")
    ap.add_argument("--page-cache", choices=["bypass", "drop"], default="bypass",
                    help="how outcore's chunk reads treat the page cache")
    ap.add_argument("--in-memory-sizes", default="",
                    help="sizes also rendered without the limit, with a cache that holds the scene")
    ap.add_argument("--transient-mb", type=int, default=128,
                    help="outcore's transient pool; below a 1 GiB limit a smaller pool leaves "
                         "the process room beside its cache (half the limit)")
    ap.add_argument("--out", default=str(BENCH / "scaling.json"))
    a = ap.parse_args()
    global PAGE_CACHE, TRANSIENT_MB
    PAGE_CACHE = a.page_cache
    TRANSIENT_MB = a.transient_mb
    BENCH.mkdir(parents=True, exist_ok=True)
    ra_file = read_ahead_file(BENCH)
    ra_before = int(ra_file.read_text())
    if a.read_ahead_kb:
        ra_file.write_text(f"{a.read_ahead_kb}\n")
        import atexit
        atexit.register(lambda: ra_file.write_text(f"{ra_before}\n"))
    if a.throttle_mbps or a.throttle_iops:
        st = os.stat(BENCH)
        THROTTLE.update(dev=f"{os.major(st.st_dev)}:{os.minor(st.st_dev)}",
                        bps=int(a.throttle_mbps * 1e6), iops=a.throttle_iops)
    sh("cargo", "build", "--release", "--workspace", "--quiet", cwd=ROOT)
    limit = a.limit_mb << 20
    # The RAM cache and transient pool inside the limit, with room for the process itself.
    cache_mb = a.limit_mb // 2
    threads = os.cpu_count()
    stats = BENCH / "scaling-stats.json"
    results = {"date": time.strftime("%Y-%m-%d"), "limit_bytes": limit,
               "ram_cache_mb": cache_mb, "transient_mb": a.transient_mb, "res": a.res,
               "spp": a.spp, "threads": threads,
               "in_flight": a.in_flight or 262144,
               "throttle": {"mbps": a.throttle_mbps, "iops": a.throttle_iops},
               "read_ahead_kb": a.read_ahead_kb or ra_before,
               "machine": {"cpus": threads,
                           "ram_bytes": os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")},
               "scaling": [], "spp_sweep": []}
    if a.append and Path(a.out).exists():
        old = json.loads(Path(a.out).read_text())
        results["scaling"] = old.get("scaling", [])
        results["spp_sweep"] = old.get("spp_sweep", [])
    throttled = (f", disk capped at {a.throttle_mbps:g} MB/s and {a.throttle_iops} IOPS for both"
                 if THROTTLE else "")
    throttled += f", read-ahead {a.read_ahead_kb or ra_before} KiB"
    if a.in_flight:
        throttled += f", {a.in_flight} paths in flight with queues spilling past 32 MiB"
    if a.runs > 1:
        throttled += f", outcore median of {a.runs} runs"
    print(f"## Scaling under a {a.limit_mb} MiB memory limit ({a.res}x{a.res}, {a.spp} spp, "
          f"{threads} threads, outcore RAM cache {cache_mb} MiB, transient pool "
          f"{a.transient_mb} MiB{throttled})\n")
    sizes = [int(float(s)) for s in a.sizes.split(",") if s]
    statics = {size: scene(size, a.res) for size in sizes}
    if sizes:
        largest = statics[max(sizes)]
        results["machine"]["disk_read_gbps"] = [disk_read_gbps(largest)]
        print(f"disk read bandwidth (O_DIRECT, 8 x 1 MiB): "
              f"{results['machine']['disk_read_gbps'][0]:.2f} GB/s before the runs\n")
    print("| triangles | chunk data MB | data / limit | engine | wall s | vs outcore | "
          "storage MB read | peak MB |")
    print("|---|---|---|---|---|---|---|---|")
    # outcore's runs go round the sizes, one run of each per round, so that a drift in the
    # machine's speed (a shared virtual disk's is large) falls on every size alike and the
    # ratios between sizes hold.
    runs_of = {size: [] for size in sizes}
    in_memory = [int(float(s)) for s in a.in_memory_sizes.split(",") if s]
    for size in in_memory:
        if size not in statics:
            sys.exit(f"--in-memory-sizes: {size} is not one of --sizes")
    in_memory_runs = {size: [] for size in in_memory}
    ram = results["machine"]["ram_bytes"]
    for _ in range(a.runs):
        for size in sizes:
            r = limited_run(render_cmd(statics[size], "pipeline", a.spp, cache_mb, threads,
                                       stats, a.in_flight), limit, 24 * 3600)
            r["rays"] = rays(stats)
            runs_of[size].append(r)
            if size in in_memory:
                r = in_memory_run(statics[size], a, threads, stats, ram)
                in_memory_runs[size].append(r)
    for size in sizes:
        static = statics[size]
        db = data_bytes(static)
        row = {"triangles": size, "data_bytes": db}
        runs = runs_of[size]
        ours = median_run(runs)
        base = limited_run(render_cmd(static, "incore", a.spp, cache_mb, threads, stats),
                           limit, max(60.0, a.baseline_factor * ours["wall_s"]))
        row["outcore"], row["incore"] = ours, base
        if in_memory_runs.get(size):
            row["outcore_in_memory"] = median_run(in_memory_runs[size])
        results["scaling"].append(row)
        for name, r in (("outcore", ours), ("incore (mmap)", base)):
            more = "" if r["finished"] else "> "
            print(f"| {size:,} | {db / 1e6:.0f} | {db / limit:.2f} | {name} | {more}{r['wall_s']:.1f} | "
                  f"{more}{r['wall_s'] / ours['wall_s']:.2f}x | {r['read_bytes'] / 1e6:.0f} | "
                  f"{r['peak_bytes'] / 1e6:.0f} |")
        sys.stdout.flush()
        Path(a.out).write_text(json.dumps(results, indent=1))
    if in_memory:
        print_in_memory(results["scaling"], sizes)
    if sizes:
        results["machine"]["disk_read_gbps"].append(disk_read_gbps(largest))
        print(f"\ndisk read bandwidth: {results['machine']['disk_read_gbps'][1]:.2f} GB/s "
              f"after the runs")
        Path(a.out).write_text(json.dumps(results, indent=1))
    if not a.sweep_spp:
        return
    static = scene(int(float(a.sweep_size)), a.res)
    print(f"\n## Throughput against spp ({int(float(a.sweep_size)):,} triangles, "
          f"{data_bytes(static) / 1e6:.0f} MB, same limit)\n")
    print(f"paths in flight: {a.sweep_in_flight or 262144}"
          f"{', queues spilling to disk past 32 MiB' if a.sweep_in_flight else ''}\n")
    print("| spp | wall s | Mrays/s |")
    print("|---|---|---|")
    for spp in [int(s) for s in a.sweep_spp.split(",") if s]:
        r = limited_run(render_cmd(static, "pipeline", spp, cache_mb, threads, stats,
                                   a.sweep_in_flight), limit, 24 * 3600)
        r["spp"], r["rays"], r["in_flight"] = spp, rays(stats), a.sweep_in_flight or 262144
        results["spp_sweep"].append(r)
        print(f"| {spp} | {r['wall_s']:.1f} | {r['rays'] / r['wall_s'] / 1e6:.2f} |")
        sys.stdout.flush()
        Path(a.out).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
