"""Open a run's snapshots.xmf with ParaView's XDMF readers and check what they load against it.

    pvpython --force-offscreen-rendering scripts/paraview_check.py OUTDIR [--reader NAME ...]

OUTDIR is a run's output folder (snapshots.xmf and snap_*.h5). Every XDMF reader this ParaView
has is checked (or those named): "XDMF Reader" (XDMFReader, Xdmf2) and the two Xdmf3 readers
(Xdmf3ReaderS, Xdmf3ReaderT); the one OpenDataFile picks is named in the output. For each:

  * its time steps are the xmf's Time values, as many as there are snap_*.h5 files;
  * at every time, after UpdatePipeline: the output is one dataset of NumberOfElements points,
    with one vertex cell per point (without cells ParaView draws nothing), z = 0 for XY geometry;
  * every Attribute the xmf names is a point array with a value per point and the stated
    number of components (the Xdmf2 reader pads 2-component vectors to 3: the third must be 0),
    of the stated kind of number (float, signed, unsigned), floats finite and of the stated
    precision; gid is 0..n-1 (the snapshots are in global-id order), so integers read right;
  * all readers load the same values (points and arrays, exactly).

Prints "paraview_check: OK ..." and exits 0, or prints every mismatch (as found) and exits 1; a
file the xmf names that is missing, or a count of time steps that is not the count of files,
stops it before ParaView opens anything (the Xdmf3 readers abort the process on a missing file).
Needs only ParaView (Debian: paraview, python3-paraview); tests/xdmf.rs runs it.
"""
import argparse
import glob
import math
import os
import sys
import xml.etree.ElementTree as ET

import numpy as np
from paraview import servermanager, simple
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkDataSet

# The XDMF readers: (name in paraview.simple, how it takes the file name).
READERS = [
    ("XDMFReader", lambda f, xmf: f(FileNames=[xmf])),
    ("Xdmf3ReaderS", lambda f, xmf: f(FileName=xmf)),
    ("Xdmf3ReaderT", lambda f, xmf: f(FileName=xmf)),
]
# XDMF NumberType -> numpy dtype kind.
KIND = {"Float": "f", "Int": "i", "Char": "i", "UInt": "u", "UChar": "u"}


class Errors(list):
    """The mismatches, each printed (flushed) as found: ParaView's Xdmf3 readers abort the whole
    process on some bad input (an uncaught XdmfError), and what was found before must show."""

    def append(self, e):
        print(f"paraview_check: {e}", file=sys.stderr, flush=True)
        super().append(e)


def parse_xmf(path):
    """The time steps of the xmf (tests/xdmf.rs checks it against the files): for each its name,
    time, particle count, geometry type, the files it names and its arrays."""
    collection = ET.parse(path).getroot().find("Domain/Grid")
    if collection is None or collection.get("CollectionType") != "Temporal":
        raise ValueError(f"{path}: no temporal collection under Xdmf/Domain")
    steps = []
    for grid in collection.findall("Grid"):
        arrays = {}
        for a in grid.findall("Attribute"):
            item = a.find("DataItem")
            dims = item.get("Dimensions").split()
            arrays[a.get("Name")] = {"components": 1 if len(dims) == 1 else int(dims[1]), "type": item.get("NumberType"), "precision": int(item.get("Precision"))}
        steps.append({
            "name": grid.get("Name"),
            "files": sorted({item.text.strip().split(":/")[0] for item in grid.iter("DataItem")}),
            "time": float(grid.find("Time").get("Value")),
            "n": int(grid.find("Topology").get("NumberOfElements")),
            "geometry": grid.find("Geometry").get("GeometryType"),
            "arrays": arrays,
        })
    return steps


def timesteps(reader):
    """The reader's time steps (ParaView gives a lone one as a number)."""
    t = reader.TimestepValues
    return [] if t is None else [float(t)] if isinstance(t, (int, float)) else [float(x) for x in t]


def load(reader, t):
    """The reader's output at time t, as a VTK dataset (builtin session: the client's object)."""
    reader.UpdatePipeline(time=t)
    return reader.GetClientSideObject().GetOutputDataObject(0)


def check_step(label, data, t, step, errors, notes):
    """Check one output against the xmf's step; returns {name: values} to compare across readers."""
    n = step["n"]
    if not isinstance(data, vtkDataSet):
        errors.append(f"{label}: the output is a {data.GetClassName()}, not one dataset")
        return {}
    got_t = data.GetInformation().Get(vtkDataObject.DATA_TIME_STEP())
    if got_t is None or not math.isclose(got_t, t, rel_tol=1e-12):
        errors.append(f"{label}: the output is for time {got_t}, not {t!r}")
    if data.GetNumberOfPoints() != n:
        errors.append(f"{label}: {data.GetNumberOfPoints()} points, the xmf states {n}")
        return {}
    if data.GetNumberOfCells() != n:
        errors.append(f"{label}: {data.GetNumberOfCells()} cells for {n} points (ParaView draws a point only as a cell: one vertex each is needed)")
    loaded = {}
    points = vtk_to_numpy(data.GetPoints().GetData())
    if not np.all(np.isfinite(points)):
        errors.append(f"{label}: points not finite")
    if step["geometry"] == "XY" and np.any(points[:, 2] != 0):
        errors.append(f"{label}: XY geometry with z != 0")
    loaded["(points)"] = points
    pd = data.GetPointData()
    for name, spec in step["arrays"].items():
        array = pd.GetArray(name)
        if array is None:
            errors.append(f"{label}: no point array {name!r} (the xmf names it)")
            continue
        values = vtk_to_numpy(array)
        tuples, components = array.GetNumberOfTuples(), array.GetNumberOfComponents()
        if tuples != n:
            errors.append(f"{label}: {name}: {tuples} values for {n} points")
            continue
        want = spec["components"]
        if want == 2 and components == 3:
            if np.any(values[:, 2] != 0):
                errors.append(f"{label}: {name}: a 2-component vector padded to 3 with a nonzero third component")
            values = values[:, :2]
        elif components != want:
            errors.append(f"{label}: {name}: {components} components, the xmf states {want}")
            continue
        kind, size = values.dtype.kind, values.dtype.itemsize
        if kind != KIND.get(spec["type"]):
            errors.append(f"{label}: {name}: read as {values.dtype}, the xmf states NumberType={spec['type']}")
        elif kind == "f" and size != spec["precision"]:
            errors.append(f"{label}: {name}: read as {values.dtype}, the xmf states Precision={spec['precision']}")
        elif size != spec["precision"]:
            notes.add(f"{label.split(',')[0]}: {name} ({spec['type']} {spec['precision']}) is read as {values.dtype}")
        if kind == "f" and not np.all(np.isfinite(values)):
            errors.append(f"{label}: {name}: values not finite")
        if name == "gid" and not np.array_equal(values, np.arange(n)):
            errors.append(f"{label}: gid is not 0..{n - 1} (first values {values[:5].tolist()})")
        loaded[name] = values
    extra = sorted(set(pd.GetArrayName(i) for i in range(pd.GetNumberOfArrays())) - set(step["arrays"]))
    if extra:
        notes.add(f"{label.split(',')[0]}: arrays the xmf does not name: {extra}")
    return loaded


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outdir", help="a run's output folder (snapshots.xmf, snap_*.h5)")
    ap.add_argument("--reader", action="append", choices=[r[0] for r in READERS], help="check only this reader (repeatable)")
    a = ap.parse_args()
    xmf = os.path.abspath(os.path.join(a.outdir, "snapshots.xmf"))
    errors, notes = Errors(), set()
    if not os.path.isfile(xmf):
        sys.exit(f"paraview_check: FAILED: no {xmf}")
    steps = parse_xmf(xmf)
    snaps = sorted(glob.glob(os.path.join(os.path.dirname(xmf), "snap_*.h5")))
    if len(steps) != len(snaps):
        errors.append(f"the xmf has {len(steps)} time steps, {a.outdir} holds {len(snaps)} snap_*.h5 files")
    if not steps:
        errors.append("the xmf has no time steps")
    for k, step in enumerate(steps):
        for f in step["files"]:
            if not os.path.isfile(os.path.join(os.path.dirname(xmf), f)):
                errors.append(f"time step {k} ({step['name']}) refers to {f}, which does not exist")
    if errors:
        # A missing file makes the Xdmf3 readers abort: say so here rather than crash there.
        sys.exit(f"paraview_check: FAILED: {len(errors)} mismatches between {xmf} and its folder; not opened with ParaView")

    default = simple.OpenDataFile(xmf)
    picked = default and default.GetXMLName()
    if default:
        simple.Delete(default)
    wanted = a.reader or [r[0] for r in READERS]
    readers = [(name, make(getattr(simple, name), xmf)) for name, make in READERS if name in wanted and hasattr(simple, name)]
    if not readers:
        sys.exit(f"paraview_check: FAILED: this ParaView has none of the XDMF readers {wanted}")

    xmf_times = [s["time"] for s in steps]
    for name, r in readers:
        t = timesteps(r)
        if len(t) != len(steps) or not all(math.isclose(x, y, rel_tol=1e-12) for x, y in zip(t, xmf_times)):
            errors.append(f"{name}: time steps {t}, the xmf states {xmf_times}")

    for k, step in enumerate(steps):
        print(f"paraview_check: time step {k} of {len(steps)} ({step['name']}, t = {step['time']!r})", flush=True)
        first = {}  # what the first reader to load each array loaded: (reader, values)
        for name, r in readers:
            label = f"{name}, time step {k} ({step['name']}, t = {step['time']!r})"
            for key, values in check_step(label, load(r, step["time"]), step["time"], step, errors, notes).items():
                other, reference = first.setdefault(key, (name, values))
                if not np.array_equal(values, reference):
                    errors.append(f"{label}: {key} differs from what {other} loads")

    v = servermanager.vtkSMProxyManager.GetParaViewSourceVersion().replace("paraview version ", "")
    for note in sorted(notes):
        print(f"paraview_check: note: {note}")
    names = ", ".join(n for n, _ in readers)
    if errors:
        sys.exit(f"paraview_check: FAILED: {len(errors)} mismatches ({xmf}, ParaView {v}, readers {names}; OpenDataFile picks {picked})")
    arrays = ", ".join(steps[0]["arrays"])
    print(f"paraview_check: OK: {xmf}: {len(steps)} time steps of {steps[0]['n']} points with {arrays}, "
          f"read {'alike ' if len(readers) > 1 else ''}by {names} (ParaView {v}; OpenDataFile picks {picked})")


if __name__ == "__main__":
    main()
