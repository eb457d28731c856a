#!/usr/bin/env python3
"""Two runs of the same case are the same run: their summary.json files agree exactly in the
results (steps, time, Nu, velocity maxima, history, energy budget) and their final snapshots
hold the same datasets both ways, each with the same shape, type and bytes, at the same step
and time. Exits non-zero naming every difference.

    python3 scripts/same_run.py DIR_A DIR_B [--label-a A] [--label-b B]
"""
import argparse, json, pathlib, sys

import h5py

RESULTS = ("steps", "time", "nu_hot", "nu_cold", "u_max", "v_max", "history", "energy_budget")


def datasets(path):
    """Every dataset of the file at `path` as (shape, type, bytes), and its step and time."""
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, o: out.__setitem__(name, (o.shape, o.dtype.str, o[()].tobytes())) if isinstance(o, h5py.Dataset) else None)
        out["@step"], out["@time"] = (f.attrs["step"], f.attrs["time"])
    return out


def differences(a_dir, b_dir, la, lb):
    """The differences between the runs in `a_dir` and `b_dir` (labelled `la`, `lb`), one line each."""
    s, d = (json.loads((p / "summary.json").read_text()) for p in (a_dir, b_dir))
    bad = []
    for k in RESULTS:
        if k not in s or k not in d:
            bad.append(f"summary.json: {k} missing ({la} {k in s}, {lb} {k in d})")
        elif s[k] != d[k]:
            bad.append(f"summary.json: {k} differs: {la} {json.dumps(s[k])[:200]}, {lb} {json.dumps(d[k])[:200]}")
    snaps = [sorted(p.name for p in q.glob("snap_*.h5")) for q in (a_dir, b_dir)]
    if not snaps[0] or snaps[0] != snaps[1]:
        return bad + [f"snapshots: {la} {snaps[0]}, {lb} {snaps[1]}"]
    final = snaps[0][-1]
    a, b = datasets(a_dir / final), datasets(b_dir / final)
    if sorted(a) != sorted(b):
        bad.append(f"{final}: datasets only in {la}'s {sorted(set(a) - set(b))}, only in {lb}'s {sorted(set(b) - set(a))}")
    for name in sorted(set(a) & set(b)):
        if name.startswith("@"):
            if a[name] != b[name]:
                bad.append(f"{final}: attribute {name[1:]}: {la} {a[name]}, {lb} {b[name]}")
            continue
        (sa, ta, xa), (sb, tb, xb) = a[name], b[name]
        if (sa, ta) != (sb, tb):
            bad.append(f"{final}: {name}: {la} {sa} {ta}, {lb} {sb} {tb}")
        elif xa != xb:
            bad.append(f"{final}: {name}: same shape and type, different bytes")
    print(f"{final}: {len([n for n in a if not n.startswith('@')])} datasets compared")
    return bad


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a", type=pathlib.Path)
    ap.add_argument("b", type=pathlib.Path)
    ap.add_argument("--label-a", default="A")
    ap.add_argument("--label-b", default="B")
    args = ap.parse_args()
    bad = differences(args.a, args.b, args.label_a, args.label_b)
    if bad:
        sys.exit(f"{args.a} and {args.b} differ:\n  " + "\n  ".join(bad))
    print(f"same run: {args.a} and {args.b}")


if __name__ == "__main__":
    main()
