# Summary of bench_infer.sh's cold-start runs (bench/out/coldstart.tsv: impl, format,
# "wall user sys maxrss" of /usr/bin/time, then the run's --timings JSON or the PyTorch
# script's phases): time to the first depth map per implementation and format, and the
# one-image overhead over the steady-state forward.
import json, random, sys
import statistics
med = statistics.median


def interval(v):
    """The median's 95% bootstrap interval (fixed seed)."""
    rng = random.Random(1)
    b = sorted(med(rng.choices(v, k=len(v))) for _ in range(2000))
    return b[50], b[1949]

rows = [l.rstrip("\n").split("\t") for l in open(sys.argv[1]) if l.strip()]
best, walls = {}, {}
around, first_extra = {}, {}
# One-image runs against the later forwards of the --repeat run just before them.
direct, last_later = {}, {}
for r in rows:
    wall, user, sys_s, rss = (float(v) for v in r[2].split())
    extra = json.loads(r[3]) if len(r) > 3 and r[3].startswith("{") else {}
    k = (r[0], r[1])
    if "forwards" in extra and r[0] != "candle-write":
        f = extra["forwards"]
        # Everything but the forwards: exec, loading, decoding, writing, exit.
        around.setdefault((r[0], r[1]), []).append(wall - sum(x["wall_s"] for x in f))
        if r[0] == "candle" and r[1] in last_later:
            direct.setdefault(r[1], []).append(wall - last_later.pop(r[1]))
        if r[0] == "candle-repeat":
            later = med(x["wall_s"] for x in f[1:])
            last_later[r[1]] = later
            first_extra.setdefault(r[1], []).append((
                f[0]["wall_s"] - later,
                f[0]["sys_s"] - med(x["sys_s"] for x in f[1:]),
                later))
            continue
    walls.setdefault(k, []).append(wall)
    if k not in best or wall < best[k][0]:
        best[k] = (wall, user, sys_s, rss / 1024, extra)
print("time to first depth (whole process; best of rounds, median; candle-write: the one run")
print("that writes the prepared weights, candle: later runs, candle-nocache: --prepared-cache off):")
for (impl, fmt), (wall, user, sys_s, rss, extra) in sorted(best.items()):
    more = "".join(f" {k} {extra[k]} s" for k in ("import_s", "load_s", "forward_s") if k in extra)
    if "load" in extra:
        more += f" load {extra['load']['wall_s']:.3f} s"
    m = med(walls[(impl, fmt)])
    print(f"  {impl:<14} .{fmt:<12} wall {wall:5.2f} s (median {m:5.2f})  user {user:5.2f} s  "
          f"sys {sys_s:4.2f} s  peak RSS {rss:5.0f} MiB{more}")
print("one-image overhead, prepared weights mapped: the time around the forward (wall - forwards,")
print("runs with the prepared file, one image and --repeat 4), and the first forward against the")
print("later ones of the --repeat 4 processes (wall; system seconds). Goal: <= +0.3 s (.safetensors),")
print("<= +0.6 s (.ckpt):")
for fmt, xs in sorted(first_extra.items()):
    a = around.get(("candle", fmt), []) + around.get(("candle-repeat", fmt), [])
    dw = [x[0] for x in xs]
    ds = [x[1] for x in xs]
    lo, hi = interval(dw)
    print(f"  .{fmt:<10} around the forward: median {med(a):.3f} s ({min(a):.3f}-{max(a):.3f}, n {len(a)});"
          f" first - later (n {len(xs)}): wall median {med(dw):+.3f} s (95% interval of the median"
          f" {lo:+.2f} to {hi:+.2f}; range {min(dw):+.2f} to {max(dw):+.2f}),"
          f" system {med(ds):+.3f} s ({min(ds):+.3f} to {max(ds):+.3f}); later forwards {med(x[2] for x in xs):.2f} s")
    print(f"  .{fmt:<10} overhead = around + first-forward extra: {med(a) + med(dw):+.3f} s by wall"
          f" (with the interval of the median: {med(a) + lo:+.2f} to {med(a) + hi:+.2f} s),"
          f" {med(a) + med(ds):+.3f} s counting the extra system time as wall")
nc = around.get(("candle-nocache", "safetensors"))
if nc:
    print(f"  (--prepared-cache off, .safetensors: around the forward median {med(nc):.3f} s)")
for fmt, d in sorted(direct.items()):
    lo, hi = interval(d)
    print(f"  .{fmt:<10} directly: one-image process - the previous --repeat run's later forwards"
          f" (n {len(d)}): median {med(d):+.3f} s (95% interval of the median {lo:+.2f} to {hi:+.2f};"
          f" range {min(d):+.2f} to {max(d):+.2f})")
