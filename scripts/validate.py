#!/usr/bin/env python3
"""Run cavity cases to steady state and tabulate Nu and velocity maxima against de Vahl Davis.

    python3 scripts/validate.py [--ranks 2] [--out out/validate] [CASE.toml ...]

Default cases: the four Boussinesq cavities in cases/. Writes OUT/validation.md,
OUT/validation.csv and OUT/validation.json (the rows, the command line and the binary's
--version) from the runs' summary.json files (nothing is typed in). A run whose
summary.json exists is reused unless --force.
"""
import argparse, pathlib, sys

from runs import ROOT, run_case, write_table

ap = argparse.ArgumentParser()
ap.add_argument("cases", nargs="*")
ap.add_argument("--ranks", type=int, default=2)
ap.add_argument("--out", default=str(ROOT / "out" / "validate"))
ap.add_argument("--set", action="append", default=[], help="key=value passed to every run")
ap.add_argument("--force", action="store_true", help="rerun even where a summary exists")
a = ap.parse_args()
cases = a.cases or sorted(str(p) for p in (ROOT / "cases").glob("cavity_ra1e*_boussinesq.toml"))
rows = []
for case in cases:
    out = pathlib.Path(a.out) / pathlib.Path(case).stem
    s = run_case(case, out, a.set, a.ranks, force=a.force)
    if s is None:
        sys.exit(f"{case}: {(out / 'failed.txt').read_text()}")
    r = s.get("reference") or {}
    err = lambda got, key: 100.0 * (got / r[key] - 1.0) if key in r else float("nan")
    rows.append({
        "case": pathlib.Path(case).stem, "Ra": f"{s['rayleigh']:.0e}", "fluid_particles": s["fluid_particles"],
        "ranks": s["ranks"], "steps": s["steps"], "steady": s["steady"], "wall_s": round(s["wall_seconds"], 1),
        "Nu_hot": round(s["nu_hot"], 4), "Nu_err_%": round(err(s["nu_hot"], "nu"), 2),
        "u_max": round(s["u_max"], 3), "u_err_%": round(err(s["u_max"], "u_max"), 2), "y_u_max": round(s["y_u_max"], 4),
        "v_max": round(s["v_max"], 3), "v_err_%": round(err(s["v_max"], "v_max"), 2), "x_v_max": round(s["x_v_max"], 4),
    })
write_table(rows, a.out, "validation")
