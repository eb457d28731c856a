#!/usr/bin/env python3
"""The seed paper's comparison at Ra = 1e5 (its Figure 1): T, u and v at the end of the run for
the Boussinesq body force (top row), the paper's modified equation of state (middle row) and the
thermal-expansion equation of state (bottom row), with their Nu and velocity maxima side by side.

    python3 scripts/figure1.py [--ranks 2] [--out docs/figure1] [--runs out/figure1]
                               [--modified-end-time 133] [--force [CASE ...]] [--existing]

Runs the three shipped Ra = 1e5 cases into --runs. The modified EOS does not settle to the
solver's steady test, so its run ends at --modified-end-time (default 0.5 L^2/a). What the
figure needs of a run (summary.json and the fluid's final positions, velocities and
temperatures) is kept as OUT/runs/CASE.h5, and a model with a record is not run again unless
--force; `--force CASE ...` reruns only the cases whose file name contains one of the words
(e.g. `--force modified thermal`). --force sets the record aside as CASE.h5.old until the rerun is
recorded, so a forced rerun stopped before its end continues from its checkpoint by the same
command without --force. Writes OUT/figure1.png and OUT/models.md, OUT/models.csv.
"""
import argparse, json, pathlib

from runs import BIN, ROOT, final_snapshot, run_case, write_table

MODELS = [
    ("Boussinesq", "cavity_ra1e5_boussinesq.toml"),
    ("modified EOS", "cavity_ra1e5_modified_eos.toml"),
    ("thermal-expansion EOS", "cavity_ra1e5_thermal_expansion.toml"),
]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "docs" / "figure1"))
    ap.add_argument("--runs", default=str(ROOT / "out" / "figure1"))
    ap.add_argument("--modified-end-time", type=float, default=133.0, help="s, free-fall units of that case")
    ap.add_argument("--bin", default=BIN)
    ap.add_argument("--force", nargs="*", metavar="CASE", help="rerun (only the cases whose file name contains one of these)")
    ap.add_argument("--existing", action="store_true", help="use the records and finished runs, start none")
    a = ap.parse_args()
    rows, fields = [], []
    for name, case in MODELS:
        record = pathlib.Path(a.out) / "runs" / (pathlib.Path(case).stem + ".h5")
        force = a.force is not None and (not a.force or any(w in case for w in a.force))
        if force and record.exists():
            # Set aside, not deleted, until the rerun is recorded; without a record, a rerun
            # stopped before its end continues from its checkpoint without --force.
            record.replace(record.with_suffix(".h5.old"))
        if not record.exists():
            out = pathlib.Path(a.runs) / pathlib.Path(case).stem
            if a.existing and not (out / "summary.json").exists():
                print(f"{name}: no record {record} and no finished run in {out}, left out")
                continue
            sets = [f"run.end_time={a.modified_end_time}"] if "modified" in case else []
            s = run_case(ROOT / "cases" / case, out, sets, a.ranks, a.bin, force)
            if s is None:
                raise SystemExit(f"{case}: {(out / 'failed.txt').read_text()}")
            write_record(record, s, final_snapshot(out))
            record.with_suffix(".h5.old").unlink(missing_ok=True)
        s, snap = read_record(record)
        ref = s["reference"]
        rows.append({"model": name, "steady": s["steady"], "time_L2/a": round(s["time"] * s["velocity_unit"], 3),
                     "steps": s["steps"], "Nu_hot": round(s["nu_hot"], 3), "Nu_cold": round(s["nu_cold"], 3),
                     "u_max": round(s["u_max"], 2), "y_u_max": round(s["y_u_max"], 3),
                     "v_max": round(s["v_max"], 2), "x_v_max": round(s["x_v_max"], 4)})
        snap["velocity"] = snap["velocity"] / s["velocity_unit"]
        fields.append((name, snap))
    if not rows:
        raise SystemExit("no model has a record or a finished run yet")
    rows.append({"model": "de Vahl Davis 1983", "steady": "", "time_L2/a": "", "steps": "", "Nu_hot": ref["nu"], "Nu_cold": ref["nu"],
                 "u_max": ref["u_max"], "y_u_max": ref["y_u_max"], "v_max": ref["v_max"], "x_v_max": ref["x_v_max"]})
    write_table(rows, a.out, "models")
    plot(fields, pathlib.Path(a.out) / "figure1.png")


def write_record(path, summary, snap):
    import h5py
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        f.attrs["summary"] = json.dumps(summary)
        for k, v in snap.items():
            f.create_dataset(k, data=v, compression="gzip")


def read_record(path):
    import h5py
    with h5py.File(path, "r") as f:
        return json.loads(f.attrs["summary"]), {k: f[k][:] for k in f}


def plot(fields, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(fields), 3, figsize=(12, 3.8 * len(fields)), squeeze=False)
    for row, (name, snap) in enumerate(fields):
        x, y = snap["position"][:, 0], snap["position"][:, 1]
        for col, (values, label, cmap) in enumerate([(snap["temperature"], "T", "coolwarm"),
                                                     (snap["velocity"][:, 0], "u (a/L)", "RdBu_r"),
                                                     (snap["velocity"][:, 1], "v (a/L)", "RdBu_r")]):
            ax = axes[row][col]
            lim = max(abs(values.min()), abs(values.max()))
            norm = dict(vmin=0.0, vmax=1.0) if col == 0 else dict(vmin=-lim, vmax=lim)
            tc = ax.tripcolor(x, y, values, shading="gouraud", cmap=cmap, **norm)
            ax.set_aspect("equal")
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
            ax.set_title(f"{name}: {label}")
            fig.colorbar(tc, ax=ax, shrink=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
