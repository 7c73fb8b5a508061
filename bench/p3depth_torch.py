#!/usr/bin/env python3
"""PyTorch CPU implementation of the P3Depth forward pass, for benchmarking the candle port.

The network follows the semantics in shared/golden/README.md ("model" section): Bottleneck
ResNet encoder returning layer1..layer4, FTB blocks whose first in-place ELU overwrites
conv1(x) (so the skip and the branch both start from ELU(conv1 x)), FFM fusion with legacy
nearest resizes and align_corners=True bilinear x2, the lpg5/4/3/2 planar guidance, plane
coefficients with the official get_coords values, tanh*threshold offsets, sigmoid seeds,
iterative refinement with zeros-padded grid_sample and border-padded resampling of P,Q,R,S,
and confidence fusion. Parameter names match the official state dict (without `net.`).

Usage:
  p3depth_torch.py check WEIGHTS.safetensors GOLDEN.safetensors
  p3depth_torch.py bench WEIGHTS.safetensors --size 426x560 [--iters 3] [--warmup 1] [--threads 2]
  p3depth_torch.py first WEIGHTS.{safetensors,ckpt} --size 426x560 [--threads 2]
      time to the first depth map: import, load (a .ckpt with torch.load(mmap=True)), one forward
  p3depth_torch.py write-ckpt WEIGHTS.safetensors OUT.ckpt [--optimizer adam]
      the same weights as a Lightning-style checkpoint (state_dict with `net.` keys and the
      usual bookkeeping entries); with --optimizer adam also the Adam state of every
      parameter, as the official trainer's checkpoints hold it (~3x the file)

WEIGHTS is a full state dict in safetensors (keys with or without `net.`/`module.`),
e.g. the p3d-testweights-v1 file that `cargo run --release -p p3d-core --example
bench_infer -- --write-weights OUT` writes.
"""

import time

T_START = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402
import struct  # noqa: E402
import sys  # noqa: E402

import torch  # noqa: E402
import torch.nn as nn
import torch.nn.functional as F

T_IMPORTED = time.perf_counter()

EPS_PLANE = 1e-6

# --------------------------------------------------------------------------------------
# safetensors (read-only, no extra dependency)

_DT = {"F32": torch.float32, "F64": torch.float64, "F16": torch.float16, "BF16": torch.bfloat16,
       "I64": torch.int64, "I32": torch.int32, "U8": torch.uint8}


def load_safetensors(path):
    with open(path, "rb") as f:
        data = f.read()
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8:8 + n])
    base = 8 + n
    out = {}
    buf = bytearray(data)  # writable buffer for torch.frombuffer
    for k, v in header.items():
        if k == "__metadata__":
            continue
        a, b = v["data_offsets"]
        dt = _DT[v["dtype"]]
        t = torch.frombuffer(buf, dtype=dt, count=(b - a) // torch.tensor([], dtype=dt).element_size(),
                             offset=base + a) if b > a else torch.empty(0, dtype=dt)
        out[k] = t.reshape(v["shape"]).clone()
    return out


# --------------------------------------------------------------------------------------
# Network


class Bottleneck(nn.Module):
    def __init__(self, cin, planes, stride, down):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.downsample = (nn.Sequential(nn.Conv2d(cin, planes * 4, 1, stride=stride, bias=False),
                                         nn.BatchNorm2d(planes * 4)) if down else None)

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = F.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        s = x if self.downsample is None else self.downsample(x)
        return F.relu(y + s)


class Encoder(nn.Module):
    BLOCKS = {50: [3, 4, 6, 3], 101: [3, 4, 23, 3], 152: [3, 8, 36, 3]}

    def __init__(self, depth=101):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        cin = 64
        for li, (n, planes) in enumerate(zip(self.BLOCKS[depth], [64, 128, 256, 512])):
            blocks = []
            for i in range(n):
                stride = (1 if li == 0 else 2) if i == 0 else 1
                blocks.append(Bottleneck(cin, planes, stride, i == 0))
                cin = planes * 4
            setattr(self, f"layer{li + 1}", nn.Sequential(*blocks))

    def forward(self, x):
        x = F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 3, 2, 1)
        feats = []
        for i in range(1, 5):
            x = getattr(self, f"layer{i}")(x)
            feats.append(x)
        return feats


class FTB(nn.Module):
    def __init__(self, cin, mid):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, mid, 3, padding=1)
        # Indices as in the official Sequential: 0 ELU, 1 conv, 2 BN, 3 ELU, 4 conv.
        self.conv_branch = nn.Sequential(nn.Identity(), nn.Conv2d(mid, mid, 3, padding=1),
                                         nn.BatchNorm2d(mid), nn.Identity(),
                                         nn.Conv2d(mid, mid, 3, padding=1))

    def forward(self, x):
        # The official branch starts with ELU(inplace=True), which overwrites conv1(x): the
        # skip and the branch both see y = ELU(conv1 x).
        y = F.elu(self.conv1(x))
        b = self.conv_branch[4](F.elu(self.conv_branch[2](self.conv_branch[1](y))))
        return F.elu(y + b)


def up2(x):
    return F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)


class FFM(nn.Module):
    def __init__(self, cin, mid, out):
        super().__init__()
        self.ftb1 = FTB(cin, mid)
        self.ftb2 = FTB(mid, out)

    def forward(self, low, high):
        x = self.ftb1(low)
        if x.shape != high.shape:
            high = F.interpolate(high, x.shape[2:])  # legacy nearest
        return up2(self.ftb2(x + high))


class AO(nn.Module):
    def __init__(self, cin, out):
        super().__init__()
        self.adapt_conv = nn.Sequential(nn.Conv2d(cin, cin // 2, 3, padding=1), nn.BatchNorm2d(cin // 2),
                                        nn.ELU(), nn.Conv2d(cin // 2, out, 3, padding=1))

    def forward(self, x):
        return up2(self.adapt_conv(x))


class LPG(nn.Module):
    def __init__(self, cin, ratio, max_depth):
        super().__init__()
        self.reduce_feat = nn.Conv2d(cin, 4, 1, bias=False)
        self.ratio, self.max_depth = ratio, max_depth

    def forward(self, feat):
        r = self.ratio
        pl = self.reduce_feat(feat)
        pl = pl.repeat_interleave(r, 2).repeat_interleave(r, 3)
        p, q, rr, s = pl[:, 0], pl[:, 1], pl[:, 2], pl[:, 3]
        H, W = p.shape[1:]
        u = ((torch.arange(W) % r).float() - (r - 1) * 0.5) / r
        v = ((torch.arange(H) % r).float() - (r - 1) * 0.5) / r
        n = torch.sqrt((p ** 2 + q ** 2 + rr ** 2) + EPS_PLANE)
        p, q, rr, s = p / n, q / n, rr / n, s * n
        disp = torch.clamp((p * u[None, None, :] + q * v[None, :, None] + rr) * s, min=1 / self.max_depth)
        return (1 / disp).unsqueeze(1)


class Decoder(nn.Module):
    def __init__(self, max_depth, multiscale=True):
        super().__init__()
        self.conv = FTB(2048, 512)
        self.conv1 = nn.Conv2d(512, 256, 3, padding=1)
        for br in ("depth", "offset"):
            setattr(self, f"ffm2_{br}", FFM(1024, 256, 256))
            setattr(self, f"ffm1_{br}", FFM(512, 256, 256))
            setattr(self, f"ffm0_{br}", FFM(256, 256, 256))
        self.multiscale = multiscale
        self.outconv_depth = AO(260 if multiscale else 256, 4)
        if multiscale:
            self.lpg5, self.lpg4 = LPG(256, 8, max_depth), LPG(256, 4, max_depth)
            self.lpg3, self.lpg2 = LPG(256, 2, max_depth), LPG(256, 1, max_depth)
        self.outconv_offset = AO(256, 4)

    def forward(self, f):
        b = up2(self.conv1(self.conv(f[3])))
        d4 = self.ffm2_depth(f[2], b)
        d3 = self.ffm1_depth(f[1], d4)
        d2 = self.ffm0_depth(f[0], d3)
        o4 = self.ffm2_offset(f[2], b)
        o3 = self.ffm1_offset(f[1], o4)
        o2 = self.ffm0_offset(f[0], o3)
        offset_feat = self.outconv_offset(o2)
        if self.multiscale:
            size = d2.shape[2:]
            g = [F.interpolate(m(x), size) for m, x in
                 ((self.lpg2, d2), (self.lpg3, d3), (self.lpg4, d4), (self.lpg5, b))]
            d2 = torch.cat([d2] + g, 1)
        return self.outconv_depth(d2), offset_feat


def get_coords(H, W, fix_axis):
    U = torch.arange(W).float().unsqueeze(0).repeat(H, 1)
    V = torch.arange(H).float().unsqueeze(1).repeat(1, W)
    if not fix_axis:
        U = (U - ((W - 1) / 2)) / max(W, H)
        V = (V - ((H - 1) / 2)) / max(W, H)
    c = torch.stack([U, V], -1).unsqueeze(0)
    c[..., 0] /= W - 1
    c[..., 1] /= H - 1
    return (c - 0.5) * 2


class P3Depth(nn.Module):
    def __init__(self, depth=101, max_depth=10.0, refine=3, threshold=0.1, confidence=1, multiscale=True):
        super().__init__()
        self.encoder = Encoder(depth)
        self.decoder = Decoder(max_depth, multiscale)
        self.max_depth, self.refine, self.threshold, self.confidence = max_depth, refine, threshold, confidence

    def disp(self, p, q, r, s, U, V):
        return torch.clamp((p * U + q * V + r) * s, min=1 / self.max_depth)

    def forward(self, x):
        f = self.encoder(x)
        depth_feat, offset_feat = self.decoder(f)
        p, q, r, s = [depth_feat[:, i:i + 1] for i in range(4)]
        n = torch.sqrt((p ** 2 + q ** 2 + r ** 2) + EPS_PLANE)
        p, q, r = p / n, q / n, r / n
        B, _, H, W = p.shape
        uv = get_coords(H, W, False)
        U, V = uv[..., 0].unsqueeze(1), uv[..., 1].unsqueeze(1)
        depth_init = 1 / self.disp(p, q, r, s, U, V)
        seed = torch.sigmoid(offset_feat[:, 0:1])
        off = (torch.tanh(offset_feat[:, 1:3]) * self.threshold).permute(0, 2, 3, 1)
        grid = get_coords(H, W, True).expand(B, H, W, 2)
        oc = torch.clamp(grid + off, -1, 1)
        for _ in range(self.refine):
            o = off.permute(0, 3, 1, 2)
            o = o + F.grid_sample(o, oc, padding_mode="zeros", align_corners=True)
            off = o.permute(0, 2, 3, 1)
            oc = torch.clamp(grid + off, -1, 1)
        pqrs = F.grid_sample(torch.cat([p, q, r, s], 1), oc, padding_mode="border", align_corners=True)
        po, qo, ro, so = [pqrs[:, i:i + 1] for i in range(4)]
        depth_offset = 1 / self.disp(po, qo, ro, so, U, V)
        if self.confidence == 0:
            final = depth_init + depth_offset
        else:
            c = seed if self.confidence == 1 else F.grid_sample(seed, oc, padding_mode="zeros",
                                                                 align_corners=True)
            final = (1 - c) * depth_init + c * depth_offset
        return {"encoder.layer4": f[3], "depth_feat": depth_feat, "offset_feat": offset_feat,
                "seed_map": seed, "offset_refined": off, "P": p, "Q": q, "R": r, "S": s,
                "depth_init": depth_init, "depth_offset": depth_offset, "depth_final": final}


def build(weights_path):
    if weights_path.endswith(".safetensors"):
        sd = load_safetensors(weights_path)
    else:
        ck = torch.load(weights_path, map_location="cpu", mmap=True, weights_only=True)
        sd = ck.get("state_dict", ck)
    clean = {}
    for k, v in sd.items():
        k = k[len("module."):] if k.startswith("module.") else k
        k = k[len("net."):] if k.startswith("net.") else k
        if k == "coords" or k.endswith("num_batches_tracked"):
            continue
        clean[k] = v
    model = P3Depth()
    model.load_state_dict(clean, strict=True)
    return model.eval()


def rss_kib(field):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field):
                return int(line.split()[1])
    return 0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["check", "bench", "first", "write-ckpt"])
    ap.add_argument("weights")
    ap.add_argument("golden", nargs="?")
    ap.add_argument("--size", default="426x560")
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--optimizer", choices=["none", "adam"], default="none",
                    help="write-ckpt: also store an Adam state, as a training checkpoint does")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)

    if a.mode == "write-ckpt":
        sd = load_safetensors(a.weights)
        sd = {(k if k.startswith("net.") else "net." + k): v for k, v in sd.items()}
        optimizer_states, lr_schedulers = [], []
        if a.optimizer == "adam":
            # What the official trainer's ModelCheckpoint saves (save_weights_only is off):
            # the Adam state of every parameter (buffers have none), about twice the weights.
            g = torch.Generator().manual_seed(0)
            params = [k for k in sd if not k.endswith(("running_mean", "running_var",
                                                       "num_batches_tracked", ".coords"))]
            state = {}
            for i, k in enumerate(params):
                m = torch.randn(sd[k].shape, generator=g) * 1e-4
                state[i] = {"step": torch.tensor(60000.0), "exp_avg": m, "exp_avg_sq": m * m}
            optimizer_states = [{"state": state, "param_groups": [{
                "lr": 1e-4, "betas": (0.9, 0.999), "eps": 1e-8, "weight_decay": 0.0,
                "amsgrad": False, "maximize": False, "foreach": None, "capturable": False,
                "differentiable": False, "fused": None, "initial_lr": 1e-4,
                "params": list(range(len(params)))}]}]
            lr_schedulers = [{"step_size": 15, "gamma": 0.1, "base_lrs": [1e-4], "last_epoch": 24,
                              "_step_count": 25, "_get_lr_called_within_step": False,
                              "_last_lr": [1e-5]}]
        torch.save({"epoch": 24, "global_step": 60000, "pytorch-lightning_version": "1.9.5",
                    "state_dict": sd, "loops": {}, "callbacks": {},
                    "optimizer_states": optimizer_states, "lr_schedulers": lr_schedulers,
                    "hparams_name": "kwargs",
                    "hyper_parameters": {"MODEL": {"NAME": "StructRankNetPQRS"}}}, a.golden)
        return 0

    t0 = time.perf_counter()
    model = build(a.weights)
    load_s = time.perf_counter() - t0

    if a.mode == "check":
        g = load_safetensors(a.golden)
        worst = 0.0
        for case in ("clean", "odd"):
            with torch.no_grad():
                out = model(g[f"{case}.input"])
            for k, v in out.items():
                ref = g[f"{case}.{k}"]
                d = (v - ref).abs().flatten().double()
                rel = d.max().item() / max(ref.abs().max().item(), 1e-30)
                print(f"{case}.{k:<15} max {d.max().item():.3e} (rel {rel:.3e}) mean {d.mean().item():.3e} "
                      f"p99 {torch.quantile(d, 0.99).item():.3e}")
                if k not in ("offset_refined", "depth_offset", "depth_final", "depth_init"):
                    worst = max(worst, rel)
        print(f"worst relative max difference before the resampling: {worst:.3e}")
        return 0

    h, w = (int(s) for s in a.size.split("x"))
    if a.mode == "first":
        i = torch.arange(3 * h * w)
        x = (((i % 97).float() / 97.0 - 0.45) / 0.225).reshape(1, 3, h, w)
        t = time.perf_counter()
        with torch.no_grad():
            out = model(x)
            out["depth_final"].sum().item()
        done = time.perf_counter()
        print(json.dumps({"impl": f"torch-{torch.__version__}", "mode": "first", "size": a.size,
                          "weights": a.weights, "import_s": round(T_IMPORTED - T_START, 3),
                          "load_s": round(load_s, 3), "forward_s": round(done - t, 3),
                          "in_script_s": round(done - T_START, 3)}))
        return 0
    rss_loaded = rss_kib("VmRSS:")
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        reset = True
    except OSError:
        reset = False
    i = torch.arange(3 * h * w)
    x = (((i % 97).float() / 97.0 - 0.45) / 0.225).reshape(1, 3, h, w)
    times = []
    with torch.no_grad():
        for _ in range(a.warmup):
            model(x)
        cpu0 = time.process_time()
        for _ in range(a.iters):
            t = time.perf_counter()
            out = model(x)
            out["depth_final"].sum().item()
            times.append(time.perf_counter() - t)
    cpu_per_iter = (time.process_time() - cpu0) / a.iters
    times.sort()
    print(json.dumps({"impl": f"torch-{torch.__version__}", "size": a.size, "threads": str(a.threads),
                      "iters": a.iters, "median_s": round(times[len(times) // 2], 4),
                      "min_s": round(times[0], 4), "cpu_s": round(cpu_per_iter, 3), "load_s": round(load_s, 3),
                      "rss_after_load_mib": round(rss_loaded / 1024, 1),
                      "peak_rss_mib": round(rss_kib("VmHWM:") / 1024, 1),
                      "peak_reset_after_load": reset}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
