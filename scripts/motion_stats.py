#!/usr/bin/env python3
"""Motion statistics of a filogen run directory: how far filopodial tips and the cell body move
per frame (issue #4, item 9: "tips bending by a fraction of a micron to a few microns per frame,
the body deforming gently"). Reads OUT/steps/NNNN/deformation.h5 with h5py.

Per pair of consecutive frames, the body's rigid motion is removed by a best-fit (Kabsch)
alignment of the body vertices; what remains is
  body deformation  RMS and max of the vertex displacements left after the alignment [µm]
  tip motion        per branch tip present in both frames, its displacement after the alignment,
                    split into along the tip's direction (growth/retraction) and lateral (bending).
Usage: scripts/motion_stats.py OUT [OUT ...]
"""
import glob
import os
import sys

import h5py
import numpy as np


def kabsch(P, Q):
    """R, t minimising |R P + t − Q| over rows."""
    cp, cq = P.mean(0), Q.mean(0)
    H = (P - cp).T @ (Q - cq)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1, 1, d]) @ U.T
    return R, cq - R @ cp


def tips(f):
    """{(filopodium, branch): (tip position, unit direction of its last segment)}."""
    fil = f["/filopodia/nodes/filopodium"][:]
    br = f["/filopodia/nodes/branch"][:]
    par = f["/filopodia/nodes/parent"][:]
    pos = f["/filopodia/nodes/position"][:]
    has_same_branch_child = np.zeros(len(par), bool)
    for i, p in enumerate(par):
        if p >= 0 and br[p] == br[i] and fil[p] == fil[i]:
            has_same_branch_child[p] = True
    out = {}
    for i in range(len(par)):
        if par[i] >= 0 and not has_same_branch_child[i]:
            d = pos[i] - pos[par[i]]
            out[(int(fil[i]), int(br[i]))] = (pos[i], d / max(np.linalg.norm(d), 1e-12))
    return out


def run_stats(out):
    files = sorted(glob.glob(os.path.join(out, "steps", "*", "deformation.h5")))
    body_rms, body_max, lateral, axial, centroid = [], [], [], [], []
    for a, b in zip(files, files[1:]):
        with h5py.File(a) as fa, h5py.File(b) as fb:
            xa, xb = fa["/cell/vertices"][:], fb["/cell/vertices"][:]
            R, t = kabsch(xa, xb)
            left = np.linalg.norm(xb - (xa @ R.T + t), axis=1)
            body_rms.append(np.sqrt((left ** 2).mean()))
            body_max.append(left.max())
            centroid.append(np.linalg.norm(fb["/cell/centroid"][:] - fa["/cell/centroid"][:]))
            ta, tb = tips(fa), tips(fb)
            for k in ta.keys() & tb.keys():
                moved = tb[k][0] - (R @ ta[k][0] + t)
                along = abs(moved @ tb[k][1])
                axial.append(along)
                lateral.append(np.sqrt(max(moved @ moved - along ** 2, 0.0)))
    q = lambda v, p: float(np.percentile(v, p)) if len(v) else float("nan")
    print(f"{out}: {len(files)} frames")
    print(f"  centroid travel per frame        median {q(centroid, 50):.3f} µm")
    print(f"  body deformation per frame (RMS) median {q(body_rms, 50):.3f} µm, max over vertices median {q(body_max, 50):.3f} µm")
    print(f"  tip lateral motion per frame     median {q(lateral, 50):.3f} µm, 10–90% {q(lateral, 10):.3f}–{q(lateral, 90):.3f} µm ({len(lateral)} tip-frames)")
    print(f"  tip axial motion per frame       median {q(axial, 50):.3f} µm, 90% {q(axial, 90):.3f} µm")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for out in sys.argv[1:]:
        run_stats(out)
