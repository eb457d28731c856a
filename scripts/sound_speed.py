#!/usr/bin/env python3
"""The compressibility error of the Boussinesq cavity: the same case at the sound speed c0 of
`thermosph check` (the default) times 0.5, 1 and 2, run to steady state on one rank, with Nu,
the velocity maxima, the steps and the wall time of each, and the change of each result per
doubling of c0.

    python3 scripts/sound_speed.py [--ra 1e5 1e6] [--nx 50] [--factors 0.5 1 2]
                                   [--out docs/sound_speed] [--runs out/sound_speed] [--bin PATH]

Writes OUT/sound_speed_raA_raB.{csv,md,json} (the Rayleigh numbers run); runs are reused where
their summary.json exists.
"""
import argparse, pathlib, re, subprocess

from runs import BIN, ENV, ROOT, run_case, set_args, write_table

CASE = {1e5: "cavity_ra1e5_boussinesq.toml", 1e6: "cavity_ra1e6_boussinesq.toml"}


def default_c0(binary, case, sets):
    """The sound speed `thermosph check` derives for `case` with overrides `sets` (m/s)."""
    out = subprocess.run([binary, "check", str(case)] + set_args(sets), env=ENV, check=True,
                         capture_output=True, text=True).stdout
    return float(re.search(r"sound speed c0 = (\S+) m/s", out).group(1))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ra", type=float, nargs="+", default=[1e5, 1e6])
    ap.add_argument("--nx", type=int, default=50)
    ap.add_argument("--factors", type=float, nargs="+", default=[0.5, 1.0, 2.0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "sound_speed"))
    ap.add_argument("--runs", default=str(ROOT / "out" / "sound_speed"), help="run folders (scratch)")
    ap.add_argument("--bin", default=BIN, help="the thermosph binary")
    a = ap.parse_args()
    rows = []
    for ra in a.ra:
        case = ROOT / "cases" / CASE[ra]
        base = [f"resolution.nx={a.nx}"]
        c0 = default_c0(a.bin, case, base)
        series = []
        for k in sorted(a.factors):
            sets = base + [f"flow.sound_speed={k * c0!r}"]
            out = pathlib.Path(a.runs) / f"ra{ra:.0e}_nx{a.nx}_c0x{k:g}"
            s = run_case(case, out, sets, ranks=1, binary=a.bin)
            if s is None:
                rows.append(dict(Ra=f"{ra:.0e}", nx=a.nx, c0_factor=k, status=(out / "failed.txt").read_text()))
                continue
            nu = 0.5 * (s["nu_hot"] + s["nu_cold"])
            row = dict(Ra=f"{ra:.0e}", nx=a.nx, c0_factor=k, c0=f"{k * c0:.4e}",
                       status="steady" if s["steady"] else "end time", steps=s["steps"],
                       wall_s=round(s["wall_seconds"], 1), Nu=round(nu, 5),
                       u_max=round(s["u_max"], 3), v_max=round(s["v_max"], 3))
            if series:
                prev = series[-1]
                for q in ("Nu", "u_max", "v_max"):
                    row[f"{q}_change_%"] = round(100 * (row[q] / prev[q] - 1), 3)
            series.append(row)
            rows.append(row)
    stem = "sound_speed_" + "_".join(f"ra{ra:.0e}".replace("+0", "") for ra in a.ra)
    write_table(rows, a.out, stem, binary=a.bin)


if __name__ == "__main__":
    main()
