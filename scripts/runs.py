"""Running thermosph from the scripts: one case under mpirun into its own folder, reused when
its summary.json (or a recorded failure) is already there, and continued from its newest
checkpoint when an earlier run of it was stopped or killed."""
import csv, json, os, pathlib, subprocess, sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
BIN = str(ROOT / "target" / "release" / "thermosph")
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_btl="self,vader", OMPI_MCA_pml="ob1", OMPI_MCA_btl_vader_single_copy_mechanism="none")


def set_args(sets):
    """`--set KEY=VALUE` arguments of thermosph for each override in `sets`."""
    return [x for s in sets for x in ("--set", s)]


def run_case(case, out, sets=(), ranks=2, binary=BIN, force=False, flags=()):
    """Run `case` with `--set` overrides `sets` and the options `flags` into `out` on `ranks`
    ranks. Returns the summary, or None when the run failed; a failure leaves failed.txt with the solver's message and is
    reused like a finished run unless `force`. An unfinished run with checkpoints continues from
    the newest usable snapshot or checkpoint (`--restart latest`) unless `force`. A run stopped
    before its end (a signal or a STOP file) is unfinished: this exits, naming it, and the same
    call continues it later."""
    out = pathlib.Path(out)
    summary, failed = out / "summary.json", out / "failed.txt"
    if not force:
        if summary.exists():
            if not stopped_by(summary):
                return json.loads(summary.read_text())
        elif failed.exists():
            return None
    cmd = ["mpirun", "--oversubscribe", "-n", str(ranks), binary, "run", str(case), "--out", str(out)]
    flags = list(flags)
    if not force and any(out.glob("checkpoint_*.h5")):
        # The run continues as it began: an `--init-from` start is in its checkpoints already.
        flags = without_init_from(flags) + ["--restart", "latest"]
    cmd += set_args(sets) + flags
    print(" ".join(cmd), flush=True)
    failed.unlink(missing_ok=True)
    summary.unlink(missing_ok=True)
    r = subprocess.run(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if stopped_by(summary):
        s = json.loads(summary.read_text())
        raise SystemExit(f"{out}: stopped by {s['stopped_by']} at step {s['steps']}; the same command continues it from its checkpoint")
    if r.returncode != 0:
        # thermosph's own message ("thermosph: rank R: stopped: ..." or "error: ...") rather than
        # mpirun's notice of the abort that follows it.
        lines = r.stderr.splitlines()
        why = [l for l in lines if l.startswith(("thermosph:", "error:"))] or [l for l in lines if "error" in l] or lines[-1:]
        out.mkdir(parents=True, exist_ok=True)
        failed.write_text(why[0] if why else f"exit {r.returncode}")
        print("  failed:", failed.read_text(), flush=True)
        return None
    return json.loads(summary.read_text())


def without_init_from(flags):
    """`flags` without `--init-from SNAPSHOT`, which a restart excludes."""
    out, skip = [], False
    for f in flags:
        if skip:
            skip = False
        elif f == "--init-from":
            skip = True
        else:
            out.append(f)
    return out


def last_snapshot_path(out):
    """The newest snapshot of the run in `out` (not a guard's final one), or None."""
    snaps = sorted(p for p in pathlib.Path(out).glob("snap_*.h5") if "_guard" not in p.name)
    return snaps[-1] if snaps else None


def mpi_percent(s):
    """The share of a multi-rank run's time loop its ranks spent in the decomposition's MPI calls,
    transfers and waiting (the mean over ranks of summary `s`'s `communication_seconds` over
    `loop_seconds`, in %), or "" for one rank or an older summary."""
    if s["ranks"] < 2 or "communication_seconds" not in s:
        return ""
    return round(100 * sum(s["communication_seconds"]) / len(s["communication_seconds"]) / s["loop_seconds"], 1)


def stopped_by(summary):
    """What stopped the run of `summary` (summary.json) before its end, or None."""
    return summary.exists() and json.loads(summary.read_text()).get("stopped_by")


def final_snapshot(out):
    """Particle fields of the last snapshot in `out` (fluid only), as numpy arrays."""
    import h5py
    snaps = sorted(pathlib.Path(out).glob("snap_*.h5"))
    with h5py.File(snaps[-1], "r") as f:
        fluid = f["kind"][:] == 0
        return {k: f[k][:][fluid] for k in ("position", "velocity", "temperature") if k in f}


def provenance(binary=BIN):
    """What made a table: the command line, the thermosph binary and its `--version`, and the
    source tree's commit (`git describe --always --dirty`; the tree's, which the binary need
    not have been built from)."""
    def out(cmd):
        try:
            r = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=60)
            return r.stdout.strip() if r.returncode == 0 else None
        except (OSError, subprocess.TimeoutExpired):
            return None
    return {"command": [sys.executable] + sys.argv, "cwd": os.getcwd(), "binary": str(binary),
            "version": out([str(binary), "--version"]),
            "git": out(["git", "-C", str(ROOT), "describe", "--always", "--dirty"])}


def write_table(rows, outdir, stem, binary=BIN):
    """Write `rows` (dicts; every key of any row is a column, in order of first appearance) as
    OUTDIR/STEM.csv, a markdown table OUTDIR/STEM.md and a record OUTDIR/STEM.json (the rows,
    every field of each, with the `provenance` of the table: command line, `binary`'s
    `--version`, commit), print the markdown and return it."""
    fields = list(dict.fromkeys(k for r in rows for k in r))
    outdir = pathlib.Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    with open(outdir / f"{stem}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    md = "| " + " | ".join(fields) + " |\n|" + "---|" * len(fields) + "\n"
    md += "".join("| " + " | ".join(str(r.get(k, "")) for k in fields) + " |\n" for r in rows)
    (outdir / f"{stem}.md").write_text(md)
    record = dict(provenance(binary), rows=rows)
    (outdir / f"{stem}.json").write_text(json.dumps(record, indent=1, default=str) + "\n")
    print(md)
    return md
