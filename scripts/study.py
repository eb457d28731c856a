#!/usr/bin/env python3
"""What accuracy costs in time: the differentially heated cavity at several Ra, resolutions,
kernels and options, each run to steady state, with errors against de Vahl Davis (1983).

    python3 scripts/study.py [--quick] [--ranks 2] [--out docs/study] [--runs out/study]
                             [--only RA ...] [--force] [--existing] [--bin PATH] [--chain]

Every run is `thermosph run cases/cavity_raRA_boussinesq.toml --set ...` under mpirun into
--runs. What the study needs of a run (its summary.json and centre-line profiles from its final
snapshot, or its failure) is kept as OUT/runs/TAG.json; a run with a record is not repeated, so
a long study continues across sessions from the records in the repository, unless --force.
Writes into --out, from the records (nothing typed in):
  study.csv, study.md          every run: errors in Nu, u_max, v_max, positions, wall time, ...
  study.json                   the same rows, with the command line and the binary's --version
  error_vs_time.png            |error| against wall time, log-log, one line per kernel/option
  error_vs_resolution.png      |error| against particle spacing with the observed order
  profiles_raRA.png            centre-line u, v, T and the hot-wall local Nu at the finest run
--existing tabulates and plots only the runs already done (a study in progress).
--quick runs the smallest sizes (Ra = 1e3, a few minutes on 2 cores) so the study is tested.
--chain runs each (Ra, kernel, option) series from its coarsest size to its finest, each run
started `--init-from` the previous one's final snapshot (records TAG_fromNX.json; the coarsest
is the unchained run), and tabulates them as study_chain.*, with `from_nx` and `chain_wall_s`:
the wall time of the chain up to that run, the coarser runs' included, which is what the
answer at that size cost. Its plots are the same, named *_chain.png, against chain_wall_s.
"""
import argparse, csv, json, math, pathlib, re

import numpy as np

from runs import BIN, ROOT, final_snapshot, last_snapshot_path, run_case, write_table

BENCH = {}
with open(ROOT / "cases" / "reference" / "de_vahl_davis_1983.csv") as f:
    for row in csv.DictReader(line for line in f if not line.startswith("#")):
        BENCH[float(row["Ra"])] = {k: float(v) for k, v in row.items()}

# Kernel name -> h/dx used with it.
KERNELS = {"wendland_c2": 1.3, "wendland_c4": 1.5, "quintic_spline": 1.0, "cubic_spline": 1.3}
# Options relative to the shipped cases (shifting on, mirrored adiabatic walls, no background
# pressure).
OPTIONS = {
    "baseline": [],
    "no_shifting": ["flow.shifting=0"],
    "background_pressure": ["flow.background_pressure=0.02"],
    "average_adiabatic": ["thermal.adiabatic_walls=\"average\""],
}

FULL = {  # Ra -> resolutions; kernels and options as below
    1e3: [20, 30, 40, 60],
    1e4: [20, 30, 40, 60],
    1e5: [40, 50, 70, 100],
    1e6: [30, 40, 50, 70, 100],  # the quintic's 100 takes about 3 h on one core, 150 longer
}
QUICK = {1e3: [12, 16, 24]}


def plan(quick, only):
    """(Ra, nx, kernel, option) of every run: both kernels and the averaged adiabatic walls at
    every size, and the other options at the second size with the first kernel."""
    sizes = QUICK if quick else FULL
    kernels = ["wendland_c2", "quintic_spline"]
    runs = []
    for ra, nxs in sizes.items():
        if only and ra not in only:
            continue
        for k in kernels:
            runs += [(ra, nx, k, "baseline") for nx in nxs]
        runs += [(ra, nx, kernels[0], "average_adiabatic") for nx in nxs]
        runs += [(ra, nxs[1], kernels[0], o) for o in OPTIONS if o not in ("baseline", "average_adiabatic")]
    return runs


def tag(ra, nx, kernel, option):
    return f"ra{ra:.0e}_nx{nx}_{kernel}_{option}".replace("+0", "")


def series(runs):
    """The runs of the plan grouped by (Ra, kernel, option), in plan order: (Ra, kernel,
    option, sizes coarse to fine)."""
    groups = {}
    for ra, nx, kernel, option in runs:
        groups.setdefault((ra, kernel, option), []).append(nx)
    return [(ra, k, o, sorted(nxs)) for (ra, k, o), nxs in groups.items()]


def run(ra, nx, kernel, option, a, init=None, keep_snapshot=False):
    """The record of one run: {"summary": ..., "profiles": ...} or {"failed": message}; None
    when there is none yet and --existing asks not to run. With `init` (nx, run folder), the
    run starts `--init-from` that run's final snapshot. With `keep_snapshot` a run whose
    record exists is made again if its folder lost its final snapshot (a chain starts the next
    run from it)."""
    name = tag(ra, nx, kernel, option) + (f"_from{init[0]}" if init else "")
    record = pathlib.Path(a.out) / "runs" / f"{name}.json"
    out = pathlib.Path(a.runs) / name
    if record.exists() and not a.force:
        rec = json.loads(record.read_text())
        if a.existing or not keep_snapshot or "failed" in rec or last_snapshot_path(out):
            return rec
    if a.existing:
        return None
    case = ROOT / "cases" / f"cavity_ra{ra:.0e}_boussinesq.toml".replace("+0", "")
    sets = [f"resolution.nx={nx}", f"resolution.kernel=\"{kernel}\"", f"resolution.h_factor={KERNELS[kernel]}"] + OPTIONS[option]
    flags = ["--init-from", str(last_snapshot_path(init[1]))] if init else []
    s = run_case(case, out, sets, a.ranks, a.bin, a.force, flags)
    if s is None:
        rec = {"failed": (out / "failed.txt").read_text().strip()}
    else:
        rec = {"summary": s, "profiles": {k: v.tolist() for k, v in profiles(out, s).items()}}
    record.parent.mkdir(parents=True, exist_ok=True)
    record.write_text(json.dumps(rec))
    return rec


def errors(s):
    b = BENCH[round(s["rayleigh"], -int(math.floor(math.log10(s["rayleigh"]))))] if s["rayleigh"] > 0 else None
    pct = lambda got, want: 100.0 * (got / want - 1.0)
    return {
        "Nu_err_%": pct(s["nu_hot"], b["Nu_mean"]),
        "u_err_%": pct(s["u_max"], b["u_max_midx"]),
        "v_err_%": pct(s["v_max"], b["v_max_midy"]),
        "y_u_err": s["y_u_max"] - b["y_u_max"],
        "x_v_err": s["x_v_max"] - b["x_v_max"],
    }


def wendland_c2(r, h):
    q = r / h
    t = 1.0 - 0.5 * q
    return np.where(q < 2.0, 7.0 / (4.0 * np.pi * h * h) * t**4 * (2.0 * q + 1.0), 0.0)


def profiles(out, s):
    """Centre-line u(y) on x = 1/2, v(x) and T(x) on y = 1/2, by Shepard interpolation with
    Wendland C2 at h = 1.3 dx, and the hot-wall local Nu from a quadratic fit of T against x in
    each row of fluid next to the wall; all in de Vahl Davis's units."""
    snap = final_snapshot(out)
    pos, vel, temp = snap["position"], snap["velocity"], snap["temperature"]
    n = int(round(math.sqrt(len(pos))))
    dx, h = 1.0 / n, 1.3 / n
    ys = np.linspace(0.5 * dx, 1.0 - 0.5 * dx, 200)  # between the outermost particle rows
    def shepard(points, values):
        d = np.linalg.norm(pos[None, :, :] - points[:, None, :], axis=2)
        w = wendland_c2(d, h)
        return (w * values[None, :]).sum(1) / w.sum(1)
    u = shepard(np.stack([np.full_like(ys, 0.5), ys], 1), vel[:, 0])
    v = shepard(np.stack([ys, np.full_like(ys, 0.5)], 1), vel[:, 1])
    t = shepard(np.stack([ys, np.full_like(ys, 0.5)], 1), temp)
    unit = 1.0 / s["velocity_unit"]
    rows = np.round(pos[:, 1] / dx - 0.5).astype(int)
    nu_y, nu = [], []
    for j in range(n):
        sel = (rows == j) & (pos[:, 0] < 3.5 * dx)
        if sel.sum() >= 3:
            x = pos[sel, 0]
            A = np.stack([x, x * x], 1)
            coef = np.linalg.lstsq(A, temp[sel] - 1.0, rcond=None)[0]
            nu_y.append(pos[sel, 1].mean())
            nu.append(-coef[0])
    return {"y": ys, "u": u * unit, "v": v * unit, "T": t, "nu_y": np.array(nu_y), "nu": np.array(nu)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "docs" / "study"))
    ap.add_argument("--runs", default=str(ROOT / "out" / "study"), help="run folders (scratch)")
    ap.add_argument("--only", type=float, nargs="*", help="Rayleigh numbers to run")
    ap.add_argument("--force", action="store_true", help="rerun even where a summary exists")
    ap.add_argument("--bin", default=BIN, help="the thermosph binary")
    ap.add_argument("--existing", action="store_true", help="tabulate the runs already done, start none")
    ap.add_argument("--chain", action="store_true", help="start each size from the next coarser one's final snapshot")
    a = ap.parse_args()
    rows, profs = [], {}
    runs = plan(a.quick, a.only)
    done = chained(runs, a) if a.chain else ((r, run(*r, a), {}) for r in runs)
    for (ra, nx, kernel, option), rec, extra in done:
        if rec is None:
            continue
        rows.append(row_of(ra, nx, kernel, option, rec, extra))
        if "failed" not in rec:
            profs[(ra, nx, kernel, option)] = {k: np.array(v) for k, v in rec["profiles"].items()}
    if not rows:
        raise SystemExit("no runs to tabulate yet")
    stem = "study_chain" if a.chain else "study"
    write_table(rows, a.out, stem, a.bin)
    plots([r for r in rows if "Nu" in r], profs, pathlib.Path(a.out), "_chain" if a.chain else "")


def chained(runs, a):
    """Each series of `runs` coarse to fine, each size started from the previous one's final
    snapshot (a size after a failed or missing run starts from rest, and its chain anew):
    ((Ra, nx, kernel, option), record, {"from_nx", "chain_wall_s"}) in turn."""
    for ra, kernel, option, nxs in series(runs):
        prev, wall = None, 0.0
        for k, nx in enumerate(nxs):
            rec = run(ra, nx, kernel, option, a, prev, keep_snapshot=k + 1 < len(nxs))
            extra = {"from_nx": prev[0] if prev else ""}
            ok = rec is not None and "failed" not in rec
            if ok:
                wall += rec["summary"]["wall_seconds"]
                extra["chain_wall_s"] = round(wall, 1)
            name = tag(ra, nx, kernel, option) + (f"_from{prev[0]}" if prev else "")
            out = pathlib.Path(a.runs) / name
            prev = (nx, out) if ok and last_snapshot_path(out) else None
            if prev is None:
                wall = 0.0
            yield (ra, nx, kernel, option), rec, extra


def row_of(ra, nx, kernel, option, rec, extra):
    """The table's row of one run's record; a chain's `extra` columns: `from_nx` after the
    option, `chain_wall_s` after `wall_s`."""
    row = {"Ra": f"{ra:.0e}", "nx": nx, "kernel": kernel, "option": option, **{k: v for k, v in extra.items() if k == "from_nx"}}
    if "failed" in rec:
        # The solver's reason, without the path of the final snapshot it names first.
        row["status"] = "failed: " + re.sub(r"^.*\.h5: ", "", rec["failed"]).replace(",", ";")
        return row
    s = rec["summary"]
    e = errors(s)
    row.update({"status": "steady" if s["steady"] else "end time", "ranks": s["ranks"],
                "particles": s["particles"], "steps": s["steps"],
                "wall_s": round(s["wall_seconds"], 1), **{k: v for k, v in extra.items() if k == "chain_wall_s"},
                "Nu": round(s["nu_hot"], 4),
                "Nu_err_%": round(e["Nu_err_%"], 3), "u_max": round(s["u_max"], 3), "u_err_%": round(e["u_err_%"], 3),
                "v_max": round(s["v_max"], 3), "v_err_%": round(e["v_err_%"], 3),
                "y_u_err_dx": round(e["y_u_err"] * nx, 2), "x_v_err_dx": round(e["x_v_err"] * nx, 2)})
    return row


def plots(rows, profs, outdir, suffix=""):
    """The plots of `rows` into `outdir`, each name ending in `suffix`; with "_chain" wall time
    is the chain's (chain_wall_s)."""
    time_key = "chain_wall_s" if suffix == "_chain" else "wall_s"
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ras = sorted({float(r["Ra"]) for r in rows})
    metrics = [("Nu_err_%", "Nu"), ("u_err_%", "u_max"), ("v_err_%", "v_max")]
    lines = sorted({(r["kernel"], r["option"]) for r in rows})
    for name, xkey, xlabel in [("error_vs_time", time_key, "wall time (s)"), ("error_vs_resolution", "nx", "particle spacing dx/L")]:
        fig, axes = plt.subplots(len(ras), 3, figsize=(13, 3.4 * len(ras)), squeeze=False)
        for i, ra in enumerate(ras):
            for k, (m, label) in enumerate(metrics):
                ax = axes[i][k]
                for kernel, option in lines:
                    sel = sorted((r for r in rows if float(r["Ra"]) == ra and r["kernel"] == kernel and r["option"] == option), key=lambda r: r["nx"])
                    if not sel:
                        continue
                    x = np.array([r[xkey] if xkey != "nx" else 1.0 / r["nx"] for r in sel], float)
                    y = np.array([max(abs(r[m]), 1e-4) for r in sel])
                    lab = f"{kernel}, {option}"
                    if xkey == "nx" and len(sel) >= 2:
                        order = np.polyfit(np.log(x), np.log(y), 1)[0]
                        lab += f" (order {order:.2f})"
                    ax.loglog(x, y, "o-", label=lab)
                ax.set_title(f"Ra = {ra:.0e}: |{label} error|")
                ax.set_xlabel(xlabel)
                ax.set_ylabel("|error| (%)")
                ax.grid(True, which="both", alpha=0.3)
                ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(outdir / f"{name}{suffix}.png", dpi=110)
        plt.close(fig)
    for ra in ras:
        done = [k for k in profs if k[0] == ra and k[3] == "baseline" and k[2] == "wendland_c2"]
        if not done:
            continue
        finest = max(done, key=lambda k: k[1])
        pr = profs[finest]
        b = BENCH[ra]
        fig, ax = plt.subplots(1, 4, figsize=(16, 3.6))
        ax[0].plot(pr["u"], pr["y"]); ax[0].plot([b["u_max_midx"]], [b["y_u_max"]], "k*", ms=12, label="de Vahl Davis max")
        ax[0].set_xlabel("u on x = 1/2 (a/L)"); ax[0].set_ylabel("y/L")
        ax[1].plot(pr["y"], pr["v"]); ax[1].plot([b["x_v_max"]], [b["v_max_midy"]], "k*", ms=12, label="de Vahl Davis max")
        ax[1].set_xlabel("x/L"); ax[1].set_ylabel("v on y = 1/2 (a/L)")
        ax[2].plot(pr["y"], pr["T"]); ax[2].set_xlabel("x/L"); ax[2].set_ylabel("T on y = 1/2")
        ax[3].plot(pr["nu"], pr["nu_y"], label=f"mean {np.mean(pr['nu']):.3f}")
        ax[3].axvline(b["Nu_max"], color="k", ls="--", label=f"de Vahl Davis max {b['Nu_max']}")
        ax[3].set_xlabel("hot-wall local Nu"); ax[3].set_ylabel("y/L")
        for x in (ax[0], ax[1], ax[3]):
            x.legend(fontsize=7)
        fig.suptitle(f"Ra = {ra:.0e}, {finest[1]} x {finest[1]}, {finest[2]}")
        fig.tight_layout()
        fig.savefig(outdir / f"profiles_ra{ra:.0e}{suffix}.png".replace("+0", ""), dpi=110)
        plt.close(fig)


if __name__ == "__main__":
    main()
