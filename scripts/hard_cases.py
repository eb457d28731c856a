#!/usr/bin/env python3
"""The hard cases at full length: each runs to steady state (or its end time) and must keep every
guard of the solver (a tripped guard stops the run and is recorded), and at steady state the
heat in through the hot wall must equal the heat out through the cold one within 1%.

    python3 scripts/hard_cases.py [--ranks 2] [--out docs/hard_cases] [--runs out/hard]
                                  [--quick] [--force] [--bin PATH] [--cases TEXT...]

Every case with heat also reports its energy budget since step 0 (the fluid's thermal energy gain
against the heat through the walls, relative to that heat), which must close to round-off whether
or not the run is steady. The tank reports its largest fluid speed in sqrt(g H) and the largest
displacement of a particle from where it started, in spacings.
Writes OUT/hard_cases.md, OUT/hard_cases.csv and OUT/hard_cases.json (the rows, the command
line and the binary's --version) from the runs' summary.json files, and then exits non-zero,
naming each case that failed: a run stopped by a guard (or failed otherwise), a steady run whose
heat balance is off by 1% or more, or an energy budget with |relative residual| >= 1e-12 (or
none in a case with heat). --quick runs 200 steps of each (a smoke test of the script; nothing
reaches steady state, and only the guard and budget checks apply). --cases runs only the cases
whose file name contains one of the texts (to run cases side by side; a later run without it
reuses their results).
"""
import argparse, pathlib, sys

from runs import BIN, ROOT, run_case, write_table

BALANCE = 0.01   # steady runs: |Nu_hot - Nu_cold| / |Nu_hot| below this
BUDGET = 1e-12   # every run with heat: |energy budget relative residual| below this

CASES = [  # (name, case file under cases/, overrides)
    ("Ra 1e6, 30 x 30", "hard/ra1e6_coarse.toml", []),
    ("Ra 1e7, 40 x 40", "hard/ra1e7_coarse.toml", []),
    ("thermal expansion, beta dT 0.2, 30 x 30", "cavity_ra1e5_thermal_expansion.toml", ["resolution.nx=30"]),
    ("conductivity jump 1:1000", "hard/conductivity_jump_1000.toml", []),
    ("Pr 0.01", "hard/prandtl_0.01.toml", []),
    ("Pr 7", "hard/prandtl_7.toml", []),
    ("Ra 1e5, 16 x 16", "hard/coarse_16.toml", []),
    ("hydrostatic tank, 10 s", "hydrostatic_tank.toml", []),
]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "docs" / "hard_cases"))
    ap.add_argument("--runs", default=str(ROOT / "out" / "hard"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--bin", default=BIN)
    ap.add_argument("--cases", nargs="*", help="only the cases whose file name contains one of these")
    a = ap.parse_args()
    rows, failures = [], []
    for name, case, sets in CASES:
        if a.cases and not any(t in case for t in a.cases):
            continue
        out = pathlib.Path(a.runs) / (pathlib.Path(case).stem + ("_quick" if a.quick else ""))
        s = run_case(ROOT / "cases" / case, out, sets + (["run.max_steps=200"] if a.quick else []), a.ranks, a.bin, a.force)
        row = {"case": name, "file": case}
        if s is None:
            row["status"] = "stopped: " + (out / "failed.txt").read_text().strip().replace(",", ";")
            failures.append(f"{name} ({case}): {row['status']}")
            rows.append(row)
            continue
        thermal = s["rayleigh"] > 0 and s["nu_hot"] != 0.0
        heat = s["rayleigh"] > 0 or s["nu_hot"] != 0.0
        balance = abs(s["nu_hot"] - s["nu_cold"]) / abs(s["nu_hot"]) if thermal else None
        if not s["steady"]:
            status = "held to its end, not steady"
        else:
            status = "held, steady"
            if balance is not None and balance >= BALANCE:
                status += f", heat balance off by {100 * BALANCE:g}% or more"
                if not a.quick:
                    failures.append(f"{name} ({case}): steady, heat balance off by {100 * balance:.3g}% (limit {100 * BALANCE:g}%)")
        row.update({"status": status,
                    "steady": s["steady"], "steps": s["steps"], "wall_s": round(s["wall_seconds"], 1),
                    "Nu_hot": round(s["nu_hot"], 4), "Nu_cold": round(s["nu_cold"], 4),
                    "heat_balance_%": "" if balance is None else round(100 * balance, 3),
                    "u_max": round(s["u_max"], 4), "v_max": round(s["v_max"], 4)})
        budget = s.get("energy_budget")
        if budget:
            residual = budget["relative_residual"]
            row["energy_budget_residual"] = f"{residual:.1e}"
            if not abs(residual) < BUDGET:  # also a NaN
                failures.append(f"{name} ({case}): energy budget relative residual {residual:.3e} (limit {BUDGET:.0e})")
        elif heat:
            failures.append(f"{name} ({case}): no energy budget in summary.json of a case with heat")
        if not heat:
            row.update(at_rest(out))
        rows.append(row)
    write_table(rows, a.out, "hard_cases", a.bin)
    if failures:
        print(f"hard cases: {len(failures)} failed:", *failures, sep="\n  ", file=sys.stderr)
        sys.exit(1)
    print(f"hard cases: all {len(rows)} held" + ("" if a.quick else f" (steady heat balance within {100 * BALANCE:g}%)") + f", energy budgets within {BUDGET:.0e}")


def at_rest(out):
    """Largest fluid speed over sqrt(g H) and largest displacement from the first snapshot
    (spacings), each the largest over every snapshot of a scene meant to stay at rest (rows are
    in global-id order in every snapshot)."""
    import h5py, numpy as np, tomllib
    snaps = sorted(pathlib.Path(out).glob("snap_*.h5"))
    if not snaps:
        raise SystemExit(f"{out}: no snapshots")
    speed = moved = 0.0
    with h5py.File(snaps[0], "r") as f0:
        case = tomllib.loads(f0.attrs["case"])
        fluid0 = f0["kind"][:] == 0
        start = f0["position"][:]
        gid0 = f0["gid"][:] if "gid" in f0 else None
    for snap in snaps:
        with h5py.File(snap, "r") as f:
            fluid = f["kind"][:] == 0
            if not np.array_equal(fluid, fluid0) or (gid0 is not None and not np.array_equal(f["gid"][:], gid0)):
                raise SystemExit(f"{snap}: not the particles of {snaps[0]} in the same order")
            if "velocity" in f:
                speed = max(speed, np.linalg.norm(f["velocity"][:][fluid], axis=1).max())
            moved = max(moved, np.linalg.norm(f["position"][:][fluid] - start[fluid], axis=1).max())
    g, height = case["flow"]["gravity"], case["geometry"]["height"]
    dx = case["geometry"]["width"] / case["resolution"]["nx"]
    return {"speed_sqrt_gH": f"{speed / (g * height) ** 0.5:.2e}", "displacement_dx": round(moved / dx, 4),
            "snapshots": len(snaps)}


if __name__ == "__main__":
    main()
