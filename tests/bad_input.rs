//! Malformed input: every case below exits non-zero with a message naming the key, the bad
//! value and the line where they are written (a missing key: its table's line). Nothing is
//! clamped. Run-time inputs (rank count, output folder) are checked the same way.

mod common;
use common::*;

/// (what, case file, text to replace, replacement whose last line holds the error, key, value
/// as reported).
const BAD: &[(&str, &str, &str, &str, &str, &str)] = &[
    (
        "unknown key",
        "cavity_ra1e5_boussinesq.toml",
        "h_factor = 1.3",
        "h_fctor = 1.3",
        "resolution.h_fctor",
        "1.3",
    ),
    (
        "duplicate key",
        "cavity_ra1e5_boussinesq.toml",
        "nx = 70 ",
        "nx = 70\nnx = 80 ",
        "resolution.nx",
        "80",
    ),
    (
        "wrong type",
        "cavity_ra1e5_boussinesq.toml",
        "nx = 70 ",
        "nx = \"seventy\" ",
        "resolution.nx",
        "\"seventy\"",
    ),
    (
        "missing required key",
        "cavity_ra1e5_boussinesq.toml",
        "nx = 70 ",
        "# nx = 70 ",
        "resolution.nx",
        "",
    ),
    (
        "zero viscosity",
        "cavity_ra1e5_boussinesq.toml",
        "viscosity = 0.001",
        "viscosity = 0.0",
        "fluid.viscosity",
        "0",
    ),
    (
        "negative viscosity",
        "cavity_ra1e5_boussinesq.toml",
        "viscosity = 0.001",
        "viscosity = -0.001",
        "fluid.viscosity",
        "-0.001",
    ),
    (
        "zero conductivity",
        "slab_conduction_jump.toml",
        "conductivity = 1.0 ",
        "conductivity = 0.0 ",
        "fluid.conductivity",
        "0",
    ),
    (
        "negative region conductivity",
        "slab_conduction_jump.toml",
        "conductivity = 0.01 ",
        "conductivity = -0.01 ",
        "regions[0].conductivity",
        "-0.01",
    ),
    (
        "zero density",
        "cavity_ra1e5_boussinesq.toml",
        "density = 998.0",
        "density = 0.0",
        "fluid.density",
        "0",
    ),
    (
        "negative density",
        "cavity_ra1e5_boussinesq.toml",
        "density = 998.0",
        "density = -998.0",
        "fluid.density",
        "-998",
    ),
    (
        "zero heat capacity",
        "cavity_ra1e5_boussinesq.toml",
        "heat_capacity = 4182.0",
        "heat_capacity = 0.0",
        "fluid.heat_capacity",
        "0",
    ),
    (
        "negative heat capacity",
        "cavity_ra1e5_boussinesq.toml",
        "heat_capacity = 4182.0",
        "heat_capacity = -1.0",
        "fluid.heat_capacity",
        "-1",
    ),
    (
        "zero spacing (nx = 0)",
        "cavity_ra1e5_boussinesq.toml",
        "nx = 70 ",
        "nx = 0 ",
        "resolution.nx",
        "0",
    ),
    (
        "zero smoothing length",
        "cavity_ra1e5_boussinesq.toml",
        "h_factor = 1.3",
        "h_factor = 0.0",
        "resolution.h_factor",
        "0",
    ),
    (
        "negative neighbour skin",
        "cavity_ra1e5_boussinesq.toml",
        "h_factor = 1.3",
        "h_factor = 1.3\nneighbour_skin = -0.1",
        "resolution.neighbour_skin",
        "-0.1",
    ),
    (
        "neighbour skin above a spacing",
        "cavity_ra1e5_boussinesq.toml",
        "h_factor = 1.3",
        "h_factor = 1.3\nneighbour_skin = 1.5",
        "resolution.neighbour_skin",
        "1.5",
    ),
    (
        "zero width",
        "cavity_ra1e5_boussinesq.toml",
        "width = 1.0 ",
        "width = 0.0 ",
        "geometry.width",
        "0",
    ),
    (
        "negative Ra",
        "cavity_ra1e5_boussinesq.toml",
        "rayleigh = 1e5",
        "rayleigh = -1e5",
        "fluid.rayleigh",
        "-100000",
    ),
    (
        "Ra too large",
        "cavity_ra1e5_boussinesq.toml",
        "rayleigh = 1e5",
        "rayleigh = 1e15",
        "fluid.rayleigh",
        "1000000000000000",
    ),
    (
        "zero Pr",
        "cavity_ra1e5_boussinesq.toml",
        "prandtl = 0.71",
        "prandtl = 0.0",
        "fluid.prandtl",
        "0",
    ),
    (
        "Pr too large",
        "cavity_ra1e5_boussinesq.toml",
        "prandtl = 0.71",
        "prandtl = 1e6",
        "fluid.prandtl",
        "1000000",
    ),
    (
        "domain smaller than the kernel support",
        "cavity_ra1e5_boussinesq.toml",
        "nx = 70 ",
        "nx = 2 ",
        "resolution.nx",
        "2",
    ),
    (
        "unknown kernel",
        "cavity_ra1e5_boussinesq.toml",
        "\"wendland_c2\"",
        "\"gaussian\"",
        "resolution.kernel",
        "\"gaussian\"",
    ),
    (
        "unknown buoyancy model",
        "cavity_ra1e5_boussinesq.toml",
        "\"boussinesq\"",
        "\"magic\"",
        "flow.buoyancy",
        "\"magic\"",
    ),
    (
        "unknown wall",
        "cavity_ra1e5_boussinesq.toml",
        "[walls.top]",
        "[walls.front]",
        "walls.front",
        "",
    ),
    (
        "isothermal wall without temperature",
        "cavity_ra1e5_boussinesq.toml",
        "temperature = 1.0      # K (hot)",
        "",
        "walls.left",
        "",
    ),
    (
        "adiabatic wall with a temperature",
        "cavity_ra1e5_boussinesq.toml",
        "thermal = \"adiabatic\"",
        "thermal = \"adiabatic\"\ntemperature = 3.0",
        "walls.bottom.temperature",
        "3",
    ),
    (
        "wall temperature in a scene without heat",
        "lid_driven_re100.toml",
        "[walls.left]\n",
        "[walls.left]\nthermal = \"isothermal\"\ntemperature = 1.0\n",
        "walls.left.temperature",
        "",
    ),
    (
        "negative shifting",
        "cavity_ra1e5_boussinesq.toml",
        "shifting = 1.0",
        "shifting = -1.0",
        "flow.shifting",
        "-1",
    ),
    (
        "negative end time",
        "cavity_ra1e5_boussinesq.toml",
        "stop_at_steady = true",
        "end_time = -1.0",
        "run.end_time",
        "-1",
    ),
    (
        "no checkpoints kept",
        "cavity_ra1e5_boussinesq.toml",
        "stop_at_steady = true",
        "keep_checkpoints = 0",
        "run.keep_checkpoints",
        "0",
    ),
    ("TOML syntax: unclosed table", "cavity_ra1e5_boussinesq.toml", "[flow]", "[flow", "", ""),
    (
        "TOML syntax: bad number",
        "cavity_ra1e5_boussinesq.toml",
        "gravity = 9.81",
        "gravity = 9.81.2",
        "flow.gravity",
        "9.81.2",
    ),
];

#[test]
fn every_malformed_case_is_rejected_naming_key_value_and_line() {
    let dir = tmp("bad-input");
    std::fs::create_dir_all(&dir).unwrap();
    assert!(BAD.len() >= 25);
    for (k, (what, file, from, to, key, value)) in BAD.iter().enumerate() {
        let text = std::fs::read_to_string(case(file)).unwrap();
        assert!(text.contains(from), "{what}: {from:?} not in {file}");
        let bad = text.replacen(from, to, 1);
        // The last line of the replacement: where the offending key is written.
        let at = bad[..bad.find(to).unwrap()].matches('\n').count()
            + 1
            + to.trim_end().matches('\n').count();
        let path = dir.join(format!("bad_{k}.toml"));
        std::fs::write(&path, &bad).unwrap();
        let out = run(&["check", path.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{what}: accepted");
        assert!(err.contains(&"line ".to_string()), "{what}: no line in {err}");
        if !key.is_empty() {
            assert!(err.contains(&format!("`{key}`")), "{what}: key {key} not named in {err}");
        }
        if !value.is_empty() {
            assert!(
                err.contains(&format!("= {value}")),
                "{what}: value {value} not named in {err}"
            );
        }
        if !to.is_empty() && *what != "missing required key" {
            assert!(err.contains(&format!("line {at}:")), "{what}: expected line {at} in {err}");
        }
    }
}

/// More ranks than strips of at least the kernel support fit, an output folder that cannot be
/// written, and an unknown instruction set in `THERMOSPH_SIMD`: the run exits non-zero at once
/// with the reason.
#[test]
fn impossible_runs_are_rejected_with_the_reason() {
    let out = mpirun(
        4,
        &[
            "run",
            &case("cavity_ra1e5_boussinesq.toml"),
            "--out",
            tmp("ranks").to_str().unwrap(),
            "--set",
            "resolution.nx=4",
            "--max-steps",
            "2",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && err.contains("below the kernel support")
            && err.contains("fewer ranks"),
        "{err}"
    );

    let file = tmp("not-a-dir");
    std::fs::write(&file, "").unwrap();
    let out = mpirun(
        2,
        &[
            "run",
            &case("cavity_ra1e5_boussinesq.toml"),
            "--out",
            file.join("sub").to_str().unwrap(),
            "--max-steps",
            "2",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("creating") && err.contains("sub"), "{err}");

    // Checked at start-up, before the case is read or the output folder made.
    let dir = tmp("isa");
    let out = mpirun_with(
        2,
        &[("THERMOSPH_SIMD", "sse9")],
        &[
            "run",
            &case("cavity_ra1e5_boussinesq.toml"),
            "--out",
            dir.to_str().unwrap(),
            "--max-steps",
            "2",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && err.contains("error: THERMOSPH_SIMD = \"sse9\"")
            && err.contains("\"avx2\"")
            && !err.contains("panicked"),
        "{err}"
    );
    assert!(!dir.exists(), "the run started");
}

/// An error on one rank only (rank 0 cannot write summary.json, where a folder of that name
/// stands) ends the whole job non-zero with that rank's message, without hanging.
#[test]
fn an_error_on_one_rank_ends_the_whole_job() {
    let dir = tmp("one-rank");
    std::fs::create_dir_all(dir.join("summary.json").join("blocker")).unwrap();
    let t0 = std::time::Instant::now();
    let out = mpirun(
        2,
        &[
            "run",
            &case("cavity_ra1e5_boussinesq.toml"),
            "--out",
            dir.to_str().unwrap(),
            "--set",
            "resolution.nx=20",
            "--max-steps",
            "5",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert_ne!(out.status.code(), Some(124), "timed out: the job hung");
    assert!(err.contains("rank 0") && err.contains("summary.json"), "{err}");
    assert!(t0.elapsed().as_secs() < 60);
}

/// A case whose title, a string, holds a `#` and lines that read like a table header and keys,
/// and whose regions are a multi-line array of inline tables, all before the bad key.
const TRICKY: &str = r#"title = """Two-layer slab #2, notes:
[resolution]
nx = 40 is the reference
[[regions]]
conductivity = 1.0 on the left"""
regions = [
  { x = [0.5, 2.0], conductivity = 0.01 },
  { x = [0.75, 2.0], conductivity = 0.001 }, # the outer quarter
]

[geometry]
width = 1.0
height = 0.15
periodic_y = true

[resolution]
nx = 40

[fluid]
density = 1.0
heat_capacity = 1.0
conductivity = 1.0

[walls.left]
thermal = "isothermal"
temperature = 1.0

[walls.right]
thermal = "isothermal"
temperature = 0.0

[thermal]
initial_temperature = 0.0

[run]
end_time = 1.0
"#;

/// Errors in `TRICKY` name the line the TOML parser places the key on, not one a line scanner
/// finds inside the string, and name the key inside the multi-line array: (what, text to
/// replace, replacement whose line marked `# bad` holds the key, key, value as reported).
#[test]
fn errors_name_the_right_line_past_strings_with_hash_and_multi_line_arrays() {
    let dir = tmp("bad-input-tricky");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tricky.toml");
    std::fs::write(&path, TRICKY).unwrap();
    let out = run(&["check", path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let cases: &[(&str, &str, &str, &str, &str)] = &[
        (
            "bad value in a multi-line array of inline tables",
            "conductivity = 0.001 }, # the outer quarter",
            "conductivity = -0.001 }, # bad",
            "regions[1].conductivity",
            "-0.001",
        ),
        (
            "bad value after a string holding `nx = `",
            "nx = 40\n",
            "nx = 1 # bad\n",
            "resolution.nx",
            "1",
        ),
        (
            "wrong type inside a multi-line array",
            "{ x = [0.5, 2.0],",
            "{ x = [ # bad\n    0.5,\n    \"two\",\n  ],",
            "regions[0].x",
            "[0.5, \"two\"]",
        ),
        (
            "a `#` inside the bad string",
            "nx = 40\n",
            "nx = 40\nkernel = \"wendland#c2\" # bad\n",
            "resolution.kernel",
            "\"wendland#c2\"",
        ),
        (
            "unknown key after the multi-line array",
            "conductivity = 1.0\n\n",
            "conductivty = 1.0 # bad\n\n",
            "fluid.conductivty",
            "1.0",
        ),
        (
            "duplicate key after the multi-line array",
            "density = 1.0\n",
            "density = 1.0\ndensity = 2.0 # bad\n",
            "fluid.density",
            "2.0",
        ),
    ];
    let mut failures = Vec::new();
    for (k, (what, from, to, key, value)) in cases.iter().enumerate() {
        assert!(TRICKY.matches(from).count() == 1, "{what}: {from:?} not once in the case");
        let bad = TRICKY.replacen(from, to, 1);
        let at = bad.lines().position(|l| l.trim_end().ends_with("# bad")).unwrap() + 1;
        let path = dir.join(format!("tricky_{k}.toml"));
        std::fs::write(&path, &bad).unwrap();
        let out = run(&["check", path.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        let want = format!("line {at}: key `{key}` = {value}: ");
        if out.status.success() || !err.contains(&want) {
            failures.push(format!("{what}: expected {want:?} in {err}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
