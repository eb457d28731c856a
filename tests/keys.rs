//! The key reference, docs/cases.md, is the output of `thermosph keys`, made from the structs the
//! parser reads a case into: it cannot drift from the parser. Every key the shipped cases write
//! is in it.

mod common;
use common::*;

/// The command that writes docs/cases.md.
const REGENERATE: &str = "target/release/thermosph keys > docs/cases.md";

/// `thermosph keys`, which must succeed.
fn keys(args: &[&str]) -> String {
    let out = run(&[&["keys"], args].concat());
    assert!(
        out.status.success(),
        "thermosph keys failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8")
}

#[test]
fn docs_cases_md_is_the_output_of_thermosph_keys() {
    let generated = keys(&[]);
    assert_eq!(REGENERATE, thermosph::keys::REGENERATE);
    let path = root().join("docs").join("cases.md");
    let written = std::fs::read_to_string(&path).unwrap_or_default();
    if written != generated {
        let first = written
            .lines()
            .zip(generated.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(written.lines().count().min(generated.lines().count()));
        panic!(
            "docs/cases.md is not the output of `thermosph keys` (first difference at line {}: \
             written {:?}, generated {:?}): regenerate with `{REGENERATE}`",
            first + 1,
            written.lines().nth(first).unwrap_or("<end>"),
            generated.lines().nth(first).unwrap_or("<end>"),
        );
    }
}

/// Dotted keys of `value` under `prefix`: a table's keys joined by `.`, an array of tables as
/// `name[]`.
fn flatten(prefix: &str, value: &toml::Value, out: &mut Vec<String>) {
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&key, v, out);
            }
        }
        toml::Value::Array(a) if !a.is_empty() && a.iter().all(toml::Value::is_table) => {
            for v in a {
                flatten(&format!("{prefix}[]"), v, out);
            }
        }
        _ => out.push(prefix.to_string()),
    }
}

#[test]
fn every_key_of_the_shipped_cases_is_in_the_reference() {
    let reference = keys(&[]);
    let mut files = Vec::new();
    for dir in [root().join("cases"), root().join("cases").join("hard")] {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                files.push(p);
            }
        }
    }
    files.sort();
    assert!(files.len() >= 15, "{files:?}");
    let mut missing = Vec::new();
    let mut seen = 0;
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let table: toml::Value = toml::from_str(&text).unwrap();
        let mut found = Vec::new();
        flatten("", &table, &mut found);
        for key in found {
            seen += 1;
            if !reference.contains(&format!("| `{key}` |")) {
                missing.push(format!("{}: {key}", f.display()));
            }
        }
    }
    assert!(seen > 100, "only {seen} keys in the shipped cases");
    assert!(missing.is_empty(), "keys not in the reference:\n{}", missing.join("\n"));
}

/// The reference names each key with its type, unit and default: a spot check of each kind
/// of default (the parser's, a derived one stated in the doc, a required key).
#[test]
fn the_reference_gives_type_unit_and_default() {
    let reference = keys(&[]);
    let row = |key: &str| {
        reference
            .lines()
            .find(|l| l.starts_with(&format!("| `{key}` |")))
            .unwrap_or_else(|| panic!("no row for {key}"))
            .to_string()
    };
    assert!(row("resolution.h_factor").starts_with("| `resolution.h_factor` | float | – | `1.3` |"));
    assert!(row("geometry.width").starts_with("| `geometry.width` | float | m | required |"));
    assert!(row("walls.left.temperature").starts_with("| `walls.left.temperature` | float | K |"));
    assert!(row("fluid.length_scale").contains("| m | `geometry.width` |"));
    assert!(row("regions[].conductivity").contains("| W/(m K) | required |"));
    assert!(row("flow.buoyancy").contains("`\"modified_eos\"`"));
    assert!(reference.contains("- `\"thermal_expansion\"`: "), "variant docs");
}

#[test]
fn the_schema_is_json_with_every_table() {
    let schema: serde_json::Value = serde_json::from_str(&keys(&["--schema"])).unwrap();
    let props = schema["properties"].as_object().unwrap();
    for table in ["geometry", "resolution", "fluid", "walls", "thermal", "flow", "run", "regions"] {
        assert!(props.contains_key(table), "{table}");
    }
}
