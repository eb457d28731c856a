#!/usr/bin/env python3
"""The verification scenes' errors under refinement, as the tests measure them: runs
`cargo test --release --test verification` with THERMOSPH_RECORD set, so that each test writes
the RMS errors it asserts on, and tabulates them with the observed order of each doubling.

    python3 scripts/verification.py [--out docs/verification]

Writes OUT/verification.md, OUT/verification.csv and OUT/verification.json (the rows, the
command line and the binary's --version). Fails when a test fails.
"""
import argparse, json, math, os, pathlib, subprocess, sys, tempfile

from runs import ROOT, write_table


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "docs" / "verification"))
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        record = pathlib.Path(tmp) / "record.jsonl"
        env = dict(os.environ, THERMOSPH_RECORD=str(record), HDF5_USE_FILE_LOCKING="FALSE")
        r = subprocess.run(["cargo", "test", "--release", "--test", "verification"], cwd=ROOT, env=env)
        if r.returncode != 0:
            sys.exit(f"the verification tests failed (exit {r.returncode})")
        records = [json.loads(line) for line in record.read_text().splitlines()]
    rows = []
    for rec in sorted(records, key=lambda r: (r["scene"], r["time"] or 0.0)):
        row = {"scene": rec["scene"], "t": "" if rec["time"] is None else rec["time"]}
        for nx, e in zip(rec["nx"], rec["rms_error"]):
            row[f"nx={nx}"] = f"{e:.2e}"
        pairs = list(zip(rec["nx"], rec["rms_error"]))
        for (n0, e0), (n1, e1) in zip(pairs, pairs[1:]):
            row[f"order {n0}->{n1}"] = round(math.log2(e0 / e1) / math.log2(n1 / n0), 2)
        rows.append(row)
    write_table(rows, a.out, "verification")


if __name__ == "__main__":
    main()
