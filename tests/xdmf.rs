//! `snapshots.xmf`, the XDMF index of a run's snapshots that ParaView opens (issue 28): every
//! time step, array, dimension and number type it states is checked against the `snap_*.h5`
//! files it names, for scenes with different field lists; and, where ParaView is installed, the
//! series is opened with ParaView's own XDMF readers (`scripts/paraview_check.py`).

use std::{
    path::{Path, PathBuf},
    process::Command,
    sync::OnceLock,
};

use anyhow::{bail, ensure, Context, Result};
use roxmltree::Node;

mod common;
use common::*;

/// What `check_xdmf` found consistent: the point arrays and particle count, the same at every step.
struct Checked {
    steps: usize,
    arrays: Vec<String>,
    particles: usize,
}

/// The value of attribute `key`, which must be there.
fn attr<'a>(e: Node<'a, '_>, key: &str) -> Result<&'a str> {
    e.attribute(key).with_context(|| format!("<{}> has no {key}=", e.tag_name().name()))
}

/// `e` has attribute `key` = `value` for each pair.
fn expect(e: Node, pairs: &[(&str, &str)]) -> Result<()> {
    for &(key, value) in pairs {
        ensure!(
            e.attribute(key) == Some(value),
            "<{}> has {key}={:?}, not {value:?}",
            e.tag_name().name(),
            e.attribute(key)
        );
    }
    Ok(())
}

/// The one child element called `name`.
fn only<'a, 'i>(e: Node<'a, 'i>, name: &str) -> Result<Node<'a, 'i>> {
    match e.children().filter(|c| c.has_tag_name(name)).collect::<Vec<_>>()[..] {
        [one] => Ok(one),
        ref v => bail!("<{}> has {} <{name}> children, not one", e.tag_name().name(), v.len()),
    }
}

/// One `<DataItem>`: `snap:/dataset` exists in `h5` (the file `snap`) with exactly the stated
/// Dimensions, NumberType and Precision. Returns the dataset and its dimensions.
fn check_item(h5: &hdf5::File, snap: &str, item: Node) -> Result<(String, Vec<usize>)> {
    use hdf5::types::{IntSize::U1, TypeDescriptor as T};
    expect(item, &[("Format", "HDF")])?;
    let reference = item.text().unwrap_or("").trim();
    let Some((_, dataset)) = reference.split_once(":/").filter(|(file, _)| *file == snap) else {
        bail!("{reference:?} is not {snap}:/dataset")
    };
    let dims = attr(item, "Dimensions")?
        .split_whitespace()
        .map(str::parse)
        .collect::<Result<Vec<usize>, _>>()
        .context("Dimensions")?;
    let ds = h5.dataset(dataset).with_context(|| format!("{reference}: no dataset /{dataset}"))?;
    ensure!(
        ds.shape() == dims,
        "{reference}: the xmf states Dimensions {dims:?}, the dataset is {:?}",
        ds.shape()
    );
    let (number_type, size) = match ds.dtype()?.to_descriptor()? {
        T::Float(s) => ("Float", s as usize),
        T::Integer(s) => (if s == U1 { "Char" } else { "Int" }, s as usize),
        T::Unsigned(s) => (if s == U1 { "UChar" } else { "UInt" }, s as usize),
        t => bail!("{reference}: {t:?} has no XDMF number type"),
    };
    expect(item, &[("NumberType", number_type), ("Precision", &size.to_string())])
        .with_context(|| format!("{reference} is {number_type} {size}"))?;
    Ok((dataset.to_string(), dims))
}

/// `dir/snapshots.xmf` against the `snap_*.h5` files of `dir`: one time step per file, in file
/// order (see `check_step`), with the same particles and arrays at every step.
fn check_xdmf(dir: &Path) -> Result<Checked> {
    let text = std::fs::read_to_string(dir.join("snapshots.xmf"))?;
    let doc = roxmltree::Document::parse(&text).context("snapshots.xmf is not XML")?;
    let root = doc.root_element();
    ensure!(
        root.has_tag_name("Xdmf") && root.attribute("Version").is_some(),
        "the root element is not <Xdmf Version=...>"
    );
    let collection = only(only(root, "Domain")?, "Grid")?;
    expect(collection, &[("GridType", "Collection"), ("CollectionType", "Temporal")])
        .context("the outer grid")?;
    let steps: Vec<Node> = collection.children().filter(Node::is_element).collect();
    let snaps = h5_files(dir, "snap_");
    ensure!(
        steps.len() == snaps.len(),
        "snapshots.xmf has {} time steps for {} snap_*.h5 files in {}",
        steps.len(),
        snaps.len(),
        dir.display()
    );
    let mut checked = Checked { steps: 0, arrays: Vec::new(), particles: 0 };
    let mut previous_time = f64::NEG_INFINITY;
    for (k, (grid, path)) in steps.into_iter().zip(&snaps).enumerate() {
        let at = || format!("time step {k} ({})", path.file_name().unwrap().to_string_lossy());
        let (time, arrays, n) = check_step(grid, path).with_context(at)?;
        ensure!(time > previous_time, "{}: time {time:e} does not follow {previous_time:e}", at());
        ensure!(
            k == 0 || (arrays == checked.arrays && n == checked.particles),
            "{}: {n} particles with {arrays:?}, the first step {} with {:?}",
            at(),
            checked.particles,
            checked.arrays
        );
        (previous_time, checked) = (time, Checked { steps: k + 1, arrays, particles: n });
    }
    Ok(checked)
}

/// One time step, `grid`, against its file: at the file's `time`, named by its `step`; DataItems
/// that name that file only, datasets that exist with the stated dimensions and number types,
/// every dataset of the file once (the Topology's connectivity, gid, is an array too); one vertex,
/// position and value of every array per particle. Returns (time, array names, particles).
fn check_step(grid: Node, path: &Path) -> Result<(f64, Vec<String>, usize)> {
    let snap = path.file_name().unwrap().to_str().unwrap();
    let h5 = hdf5::File::open(path)?;
    let (time, step): (f64, u64) =
        (h5.attr("time")?.read_scalar()?, h5.attr("step")?.read_scalar()?);
    expect(grid, &[("Name", &format!("step {step}")), ("GridType", "Uniform")])?;
    // Time: the file's, exactly (the writer prints the shortest text that reads back as it).
    let value = attr(only(grid, "Time")?, "Value")?;
    ensure!(
        value.parse::<f64>().map(f64::to_bits) == Ok(time.to_bits()),
        "the xmf states Time {value}, the file has time {time:e}"
    );
    // Topology: one vertex per particle, its connectivity a permutation of 0..n.
    let topology = only(grid, "Topology")?;
    expect(topology, &[("TopologyType", "Polyvertex"), ("NodesPerElement", "1")])?;
    let n: usize = attr(topology, "NumberOfElements")?.parse().context("NumberOfElements")?;
    let (connectivity, dims) =
        check_item(&h5, snap, only(topology, "DataItem")?).context("Topology")?;
    let mut ids = h5.dataset(&connectivity)?.read_raw::<u64>()?;
    ids.sort_unstable();
    ensure!(
        dims == [n] && ids.into_iter().eq(0..n as u64),
        "Topology: /{connectivity} is not one vertex per particle of {n}"
    );
    // Geometry and point arrays: a value (row) per particle.
    only(grid, "Geometry")?;
    let (mut arrays, mut named) = (Vec::new(), Vec::new());
    for e in grid
        .children()
        .filter(|e| e.is_element() && !e.has_tag_name("Time") && !e.has_tag_name("Topology"))
    {
        let tag = e.tag_name().name();
        let at =
            format!("{tag}{}", e.attribute("Name").map(|a| format!(" {a}")).unwrap_or_default());
        let (dataset, dims) =
            only(e, "DataItem").and_then(|item| check_item(&h5, snap, item)).context(at.clone())?;
        let fits = match tag {
            "Geometry" => {
                dims.len() == 2
                    && dims[0] == n
                    && [("XY", 2), ("XYZ", 3)].contains(&(attr(e, "GeometryType")?, dims[1]))
            }
            "Attribute" => {
                expect(e, &[("Center", "Node")])?;
                arrays.push(attr(e, "Name")?.to_string());
                matches!((attr(e, "AttributeType")?, &dims[..]), ("Scalar", &[m]) | ("Vector", &[m, 2 | 3]) if m == n)
            }
            _ => bail!("unexpected <{tag}>"),
        };
        ensure!(fits, "{at}: /{dataset} {dims:?} is not one value per particle of {n}");
        named.push(dataset);
    }
    // Every dataset of the file, each once.
    let unique = |v: &[String]| v.iter().enumerate().all(|(i, a)| !v[..i].contains(a));
    ensure!(
        unique(&arrays) && unique(&named),
        "an array or a dataset named twice: {arrays:?}, {named:?}"
    );
    let left_out: Vec<String> = h5
        .member_names()?
        .into_iter()
        .filter(|m| !named.contains(m) && *m != connectivity)
        .collect();
    ensure!(left_out.is_empty(), "the xmf leaves out datasets {left_out:?}");
    Ok((time, arrays, n))
}

/// The output folder of scene `name`, run once (30 steps on 2 ranks, a snapshot every `interval`
/// s, so the initial one, 4 more and the final one): the Ra = 1e5 cavity; the lid-driven cavity
/// (no heat, so no temperature or energy); the two-layer slab at its own nx = 40 (its periodic
/// height is 6 dx), conduction only: no velocity, pressure or shifting, but a conductivity.
fn scene(name: &str) -> &'static Path {
    static DIRS: [OnceLock<PathBuf>; 3] = [const { OnceLock::new() }; 3];
    let scenes = [
        ("cavity", "cavity_ra1e5_boussinesq.toml", 20, "100"),
        ("lid", "lid_driven_re100.toml", 20, "0.01"),
        ("slab", "slab_conduction_jump.toml", 40, "1e-3"),
    ];
    let k = scenes.iter().position(|s| s.0 == name).expect("a scene");
    DIRS[k].get_or_init(|| {
        let (_, file, nx, interval) = scenes[k];
        let dir = tmp(&format!("xdmf-{name}"));
        let (nx, interval) =
            (format!("resolution.nx={nx}"), format!("run.output_interval={interval}"));
        mpirun_ok(
            2,
            &[
                "run",
                &case(file),
                "--out",
                dir.to_str().unwrap(),
                "--set",
                &nx,
                "--set",
                &interval,
                "--max-steps",
                "30",
            ],
        );
        dir
    })
}

/// Scene `name`'s xmf passes, with at least 4 steps, every array of `with` and none of `without`.
fn check_scene(name: &str, with: &[&str], without: &[&str]) -> Checked {
    let c = check_xdmf(scene(name)).unwrap_or_else(|e| panic!("{}: {e:#}", scene(name).display()));
    assert!(
        c.steps >= 4,
        "only {} snapshots in {}: the check proves little",
        c.steps,
        scene(name).display()
    );
    let has = |name: &&str| c.arrays.iter().any(|a| a == name);
    assert!(
        with.iter().all(has) && !without.iter().any(has),
        "{:?}: not all of {with:?}, or some of {without:?}",
        c.arrays
    );
    c
}

#[test]
fn the_heated_cavity_xmf_states_exactly_what_its_snapshots_hold() {
    let c = check_scene(
        "cavity",
        &[
            "gid",
            "kind",
            "velocity",
            "pressure",
            "temperature",
            "internal_energy",
            "shifting_direction",
        ],
        &[],
    );
    assert_eq!(c.particles, 676, "20 x 20 fluid and 276 wall particles");
}

#[test]
fn the_lid_driven_xmf_states_exactly_what_its_snapshots_hold() {
    check_scene(
        "lid",
        &["gid", "kind", "velocity", "pressure"],
        &["temperature", "internal_energy", "internal_energy_rate", "conductivity"],
    );
}

#[test]
fn the_conduction_slab_xmf_states_exactly_what_its_snapshots_hold() {
    check_scene(
        "slab",
        &["gid", "kind", "temperature", "conductivity"],
        &["velocity", "acceleration", "pressure", "shifting_direction"],
    );
}

/// `check` of a scratch copy of the cavity's files with `edit` made to it (the copy is removed).
fn tampered<T>(edit: impl FnOnce(&Path), check: impl FnOnce(&Path) -> T) -> T {
    let copy = tmp("xdmf-tampered");
    assert!(Command::new("cp")
        .arg("-r")
        .arg(scene("cavity"))
        .arg(&copy)
        .status()
        .unwrap()
        .success());
    edit(&copy);
    let result = check(&copy);
    std::fs::remove_dir_all(&copy).unwrap();
    result
}

/// `text` with `from` replaced by `to` in the one line that contains `line`.
fn edit_line(text: &str, line: &str, from: &str, to: &str) -> String {
    let [l] = text.lines().filter(|l| l.contains(line)).collect::<Vec<_>>()[..] else {
        panic!("not one line with {line:?}")
    };
    text.replacen(l, &l.replacen(from, to, 1), 1)
}

/// The check is not vacuous: each kind of wrong index, made from the real one, or a snapshot
/// file missing, is refused with a message saying what is wrong.
#[test]
fn a_wrong_xmf_is_refused() {
    let xmf = std::fs::read_to_string(scene("cavity").join("snapshots.xmf")).unwrap();
    let time_2: f64 = hdf5::File::open(scene("cavity").join("snap_000002.h5"))
        .unwrap()
        .attr("time")
        .unwrap()
        .read_scalar()
        .unwrap();
    let temperature_0 = "    <Attribute Name=\"temperature\" AttributeType=\"Scalar\" Center=\"Node\">\n     <DataItem Dimensions=\"676\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">snap_000000.h5:/temperature</DataItem>\n    </Attribute>\n";
    // (what, the xmf, or None to remove a snapshot file instead, what the error must say)
    let cases = [
        ("dimension", Some(edit_line(&xmf, "snap_000002.h5:/velocity<", "676 2", "676 3")), "states Dimensions [676, 3], the dataset is [676, 2]"),
        ("type", Some(edit_line(&xmf, "snap_000001.h5:/kind<", "UChar", "Char")), "snap_000001.h5:/kind is UChar 1: <DataItem> has NumberType=Some(\"Char\"), not \"UChar\""),
        ("time", Some(xmf.replacen(&format!("<Time Value=\"{time_2:e}\"/>"), "<Time Value=\"1e0\"/>", 1)), "the xmf states Time 1e0"),
        ("dataset", Some(edit_line(&xmf, "snap_000003.h5:/pressure<", "pressure", "presure")), "no dataset /presure"),
        ("left out", Some(xmf.replacen(temperature_0, "", 1)), "time step 0 (snap_000000.h5): the xmf leaves out datasets [\"temperature\"]"),
        ("missing file", None, "snapshots.xmf has 6 time steps for 5 snap_*.h5 files"),
    ];
    for (what, text, message) in cases {
        assert!(text.as_ref() != Some(&xmf), "{what}: the edit changed nothing");
        let edit = |copy: &Path| match &text {
            Some(text) => std::fs::write(copy.join("snapshots.xmf"), text).unwrap(),
            None => std::fs::remove_file(copy.join("snap_000003.h5")).unwrap(),
        };
        let e = format!(
            "{:#}",
            tampered(edit, check_xdmf)
                .err()
                .unwrap_or_else(|| panic!("{what}: a wrong xmf passed"))
        );
        assert!(e.contains(message), "{what}: the error\n  {e}\ndoes not say {message:?}");
        eprintln!("refused as it should be ({what}): {e}");
    }
}

/// ParaView's XDMF readers open each scene's series as the xmf states it (`scripts/paraview_check.py`
/// says what it checks), and the script refuses a series with a snapshot file missing, or with
/// one overwritten by another run's. Needs `pvpython` on PATH (Debian: paraview,
/// python3-paraview, about 1.2 GB, so not in scripts/setup.sh); else the test is counted as skipped.
#[test]
fn paraview_opens_every_time_step_of_the_series() {
    let Some(pvpython) = std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default())
        .map(|d| d.join("pvpython"))
        .find(|p| p.is_file())
    else {
        return thermosph::testing::skipped(
            "paraview_opens_every_time_step_of_the_series",
            "pvpython not found (Debian packages paraview, python3-paraview)",
        );
    };
    // (success, output) of `pvpython --force-offscreen-rendering scripts/paraview_check.py dir`.
    let check = |dir: &Path| {
        let script = root().join("scripts/paraview_check.py");
        let out = Command::new("timeout")
            .arg("300")
            .arg(&pvpython)
            .arg("--force-offscreen-rendering")
            .arg(script)
            .arg(dir)
            .output()
            .expect("pvpython runs");
        (
            out.status.success(),
            format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ),
        )
    };
    for name in ["cavity", "lid", "slab"] {
        let (ok, text) = check(scene(name));
        assert!(
            ok && text.contains("paraview_check: OK"),
            "paraview_check.py {} failed:\n{text}",
            scene(name).display()
        );
    }
    let (ok, text) =
        tampered(|copy| std::fs::remove_file(copy.join("snap_000003.h5")).unwrap(), check);
    assert!(
        !ok && text.contains("the xmf has 6 time steps, ")
            && text.contains("holds 5 snap_*.h5 files"),
        "a snapshot file missing:\n{text}"
    );
    // The lid-driven cavity's snapshot has as many particles, and no temperature.
    let (ok, text) = tampered(
        |copy| {
            _ = std::fs::copy(scene("lid").join("snap_000003.h5"), copy.join("snap_000003.h5"))
                .unwrap()
        },
        check,
    );
    assert!(
        !ok && text.contains("XDMFReader, time step 3 (")
            && text.contains("no point array 'temperature'"),
        "another run's snapshot:\n{text}"
    );
}
