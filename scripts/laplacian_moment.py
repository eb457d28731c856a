#!/usr/bin/env python3
"""How far a run's particle arrangement is from the lattice the Laplacian scale was computed on.

    python3 scripts/laplacian_moment.py RUN_DIR KERNEL H_FACTOR

For every fluid particle farther than the kernel support from the walls, in the last snapshot
of RUN_DIR, computes the second moment of the conduction/viscosity pair sum,
M_x = (1/n_i) sum_j x_ij^2 F_ij r_ij^2/(r_ij^2 + eta^2) (and M_y), with F = (dW/dr)/r, and
prints its mean over the same sum on the square lattice of the same spacing
(`params::lattice_moments`). The Laplacian scale makes the lattice's value exact; a ratio above
1 means the arrangement conducts (and diffuses momentum) that much more strongly. Also prints
the mean number density over the lattice's. KERNEL: wendland_c2 or quintic_spline.
"""
import argparse, math, pathlib

import h5py
import numpy as np


def wendland_c2(h):
    norm = 7.0 / (4.0 * np.pi * h * h)
    t = lambda r: np.clip(1.0 - 0.5 * r / h, 0.0, None)
    return (lambda r: norm * t(r) ** 4 * (2.0 * r / h + 1.0)), (lambda r: -5.0 * norm / (h * h) * t(r) ** 3), 2.0 * h


def quintic_spline(h):
    norm = 7.0 / (478.0 * np.pi * h * h)
    terms = [(3.0, 1.0), (2.0, -6.0), (1.0, 15.0)]
    w = lambda r: norm * sum(c * np.clip(a - r / h, 0.0, None) ** 5 for a, c in terms)
    dw = lambda r: -5.0 * norm / h * sum(c * np.clip(a - r / h, 0.0, None) ** 4 for a, c in terms)
    return w, (lambda r: dw(r) / r), 3.0 * h


def moments(offsets, w, f, e2):
    """(n, M_x, M_y) of one particle from its neighbours' offsets (self excluded)."""
    r = np.hypot(offsets[:, 0], offsets[:, 1])
    n = w(0.0) + w(r).sum()
    base = f(r) * r * r / (r * r + e2)
    return n, (offsets[:, 0] ** 2 * base).sum() / n, (offsets[:, 1] ** 2 * base).sum() / n


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run")
    ap.add_argument("kernel", choices=["wendland_c2", "quintic_spline"])
    ap.add_argument("h_factor", type=float)
    a = ap.parse_args()
    with h5py.File(sorted(pathlib.Path(a.run).glob("snap_*.h5"))[-1], "r") as snap:
        pos, kind = snap["position"][:], snap["kind"][:]
    nx = int(round(math.sqrt((kind == 0).sum())))
    dx = 1.0 / nx
    h = a.h_factor * dx
    w, f, support = {"wendland_c2": wendland_c2, "quintic_spline": quintic_spline}[a.kernel](h)
    e2 = 0.01 * h * h
    m = int(math.ceil(support / dx))
    grid = np.array([(i * dx, j * dx) for i in range(-m, m + 1) for j in range(-m, m + 1) if 0 < math.hypot(i, j) * dx < support])
    n0, mx0, _ = moments(grid, w, f, e2)
    inner = np.where((kind == 0) & np.all((pos > support) & (pos < 1.0 - support), axis=1))[0]
    got = []
    for i in inner:
        d = pos[i] - pos
        r = np.hypot(d[:, 0], d[:, 1])
        got.append(moments(d[(r < support) & (r > 0)], w, f, e2))
    n, mx, my = np.array(got).mean(axis=0)
    print(f"{a.run}: {len(inner)} interior particles; n/n0 {n / n0:.4f}; M_x/M_lattice {mx / mx0:.4f}; M_y/M_lattice {my / mx0:.4f}")


if __name__ == "__main__":
    main()
