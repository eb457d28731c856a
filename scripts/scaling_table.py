#!/usr/bin/env python3
"""Gather a scaling sweep (scripts/slurm/scaling.sh or scripts/pbs/scaling.sh) into a table and a
plot: every SWEEPDIR/<mode>_r<ranks>/summary.json.

    python3 scripts/scaling_table.py SWEEPDIR [--out SWEEPDIR]

Efficiency against the smallest rank count of each mode: strong, t(r0) r0 / (t(r) r) with t the
wall time per step; weak, t(r0) / t(r). `mpi_%`: the share of the time loop the ranks spent in
the decomposition's MPI calls, transfers and waiting (mean over ranks; see scripts/waits). Writes OUT/scaling.csv, OUT/scaling.md, OUT/scaling.png.
"""
import argparse, json, pathlib, re

from runs import mpi_percent, write_table


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sweep")
    ap.add_argument("--out")
    a = ap.parse_args()
    sweep = pathlib.Path(a.sweep)
    runs = {}
    for s in sorted(sweep.glob("*_r*/summary.json")):
        m = re.fullmatch(r"(strong|weak)_r(\d+)", s.parent.name)
        if m:
            runs.setdefault(m[1], []).append((int(m[2]), json.loads(s.read_text())))
    if not runs:
        raise SystemExit(f"no <strong|weak>_r<ranks>/summary.json under {sweep}")
    rows = []
    for mode, rs in sorted(runs.items()):
        rs.sort(key=lambda x: x[0])
        r0, s0 = rs[0]
        t0 = s0["wall_seconds"] / s0["steps"]
        for r, s in rs:
            t = s["wall_seconds"] / s["steps"]
            eff = t0 * r0 / (t * r) if mode == "strong" else t0 / t
            rows.append({"mode": mode, "ranks": r, "particles": s["particles"], "steps": s["steps"],
                         "seconds_per_step": f"{t:.4e}", "updates_per_s": f"{s['particle_updates_per_second']:.3e}",
                         "efficiency": round(eff, 3), "mpi_%": mpi_percent(s),
                         "halo_kB_per_step": round(s["halo_bytes_per_step"] / 1e3, 1)})
    out = pathlib.Path(a.out or sweep)
    write_table(rows, out, "scaling")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for mode in sorted(runs):
        pts = [(r["ranks"], r["efficiency"]) for r in rows if r["mode"] == mode]
        ax.plot(*zip(*pts), "o-", label=mode)
    ax.axhline(0.9, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("ranks")
    ax.set_ylabel("parallel efficiency")
    ax.set_ylim(0, 1.1)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "scaling.png", dpi=120)


if __name__ == "__main__":
    main()
