#!/usr/bin/env python3
"""Writes a synthetic file with the layout of nyu_depth_v2_labeled.mat (MATLAB v7.3:
HDF5 behind a 512-byte user block, every MATLAB dimension reversed, gzip-chunked
datasets, sceneTypes/scenes as cells of uint16 char arrays) for benchmarking
`p3d-tools nyu extract` on more frames than the golden file has.

usage: make_labeled_mat.py OUT.mat N [--seed S]
"""
import argparse

import h5py
import numpy as np

SCENES = ["bathroom", "bedroom", "kitchen", "living_room", "office", "dining_room"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("n", type=int)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    n, h, w = a.n, 480, 640
    rows, cols = np.mgrid[0:h, 0:w]
    with h5py.File(a.out, "w", userblock_size=512) as f:
        images = f.create_dataset("images", (n, 3, w, h), np.uint8, chunks=(1, 1, 160, 120), compression="gzip")
        depths = f.create_dataset("depths", (n, w, h), np.float32, chunks=(1, 80, 120), compression="gzip")
        raw = f.create_dataset("rawDepths", (n, w, h), np.float32, chunks=(1, 80, 120), compression="gzip")
        labels = f.create_dataset("labels", (n, w, h), np.uint16, chunks=(1, 80, 120), compression="gzip")
        for k in range(n):
            # Smooth shading plus texture and sensor noise: a photo-like load for JPEG and gzip.
            base = 0.5 + 0.4 * np.sin(rows / (40 + k % 7) + cols / 90.0 + k)
            rgb = np.stack([base * 200, (1 - base) * 180 + 20, 0.3 * base * 255 + 60], axis=-1)
            rgb += rng.normal(0, 6, size=rgb.shape)
            rgb = np.clip(rgb, 0, 255).astype(np.uint8)  # H x W x 3
            images[k] = rgb.transpose(2, 1, 0)
            d = (1.0 + 3.0 * (rows / h) + 2.0 * base + rng.normal(0, 0.003, size=base.shape)).astype(np.float32)
            depths[k] = d.T
            r = d.copy()
            r[rng.random(size=d.shape) < 0.15] = 0.0
            raw[k] = r.T
            labels[k] = ((rows // 60 + cols // 80) % 40).astype(np.uint16).T
        refs = f.create_group("#refs#")
        cells = {}
        for name in ("sceneTypes", "scenes"):
            out = []
            for k in range(n):
                s = SCENES[(k // 10) % len(SCENES)]
                if name == "scenes":
                    s = "%s_%04d" % (s, k // 10 + 1)
                ds = refs.create_dataset("%s_%d" % (name, k), data=np.array([[ord(c)] for c in s], np.uint16))
                ds.attrs["MATLAB_class"] = np.bytes_(b"char")
                out.append(ds.ref)
            cells[name] = out
        for name, out in cells.items():
            ds = f.create_dataset(name, (1, n), dtype=h5py.ref_dtype)
            ds[0, :] = out
            ds.attrs["MATLAB_class"] = np.bytes_(b"cell")
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 ."
    with open(a.out, "r+b") as fh:
        fh.write(header.ljust(116, b" "))


if __name__ == "__main__":
    main()
