//! The bitwise comparison that the reproducibility and restart tests rely on finds every kind of
//! difference a lost, duplicated or altered particle makes: a row fewer, one flipped bit, a
//! dataset missing from either file, another element type. (h5diff, used before, exits 0 on two
//! datasets of different lengths: "Some objects are not comparable".)

mod common;
use common::*;
use std::path::{Path, PathBuf};

/// A snapshot-like file of `rows` particles: positions (rows x 2), temperature, kind, id.
/// `flip` flips the lowest bit of one temperature; `skip` leaves out a dataset; `kind_type_u64`
/// stores kind as u64 in place of u8.
struct Spec {
    rows: usize,
    flip: bool,
    skip: Option<&'static str>,
    kind_type_u64: bool,
}

const BASE: Spec = Spec { rows: 10, flip: false, skip: None, kind_type_u64: false };

fn write(dir: &Path, name: &str, s: Spec) -> PathBuf {
    let path = dir.join(name);
    let f = hdf5::File::create(&path).unwrap();
    let n = s.rows;
    let pos: Vec<f64> = (0..2 * n).map(|k| 0.1 * k as f64).collect();
    let mut temp: Vec<f64> = (0..n).map(|k| 1.0 / (1 + k) as f64).collect();
    if s.flip {
        temp[3] = f64::from_bits(temp[3].to_bits() ^ 1);
    }
    let keep = |d: &str| s.skip != Some(d);
    if keep("position") {
        f.new_dataset::<f64>().shape([n, 2]).create("position").unwrap().write_raw(&pos).unwrap();
    }
    if keep("temperature") {
        f.new_dataset::<f64>().shape([n]).create("temperature").unwrap().write_raw(&temp).unwrap();
    }
    if keep("kind") {
        if s.kind_type_u64 {
            f.new_dataset::<u64>()
                .shape([n])
                .create("kind")
                .unwrap()
                .write_raw(&vec![0u64; n])
                .unwrap();
        } else {
            f.new_dataset::<u8>()
                .shape([n])
                .create("kind")
                .unwrap()
                .write_raw(&vec![0u8; n])
                .unwrap();
        }
    }
    if keep("id") {
        f.new_dataset::<u64>()
            .shape([n])
            .create("id")
            .unwrap()
            .write_raw(&(0..n as u64).collect::<Vec<_>>())
            .unwrap();
    }
    path
}

#[test]
fn the_comparison_sees_a_lost_row_a_flipped_bit_a_missing_dataset_and_another_type() {
    let dir = tmp("compare");
    std::fs::create_dir_all(&dir).unwrap();
    let a = write(&dir, "a.h5", BASE);
    let same = write(&dir, "same.h5", BASE);
    assert_eq!(differing_datasets(&a, &same), Vec::<String>::new(), "identical files");

    let shorter = write(&dir, "shorter.h5", Spec { rows: 9, ..BASE });
    let d = differing_datasets(&a, &shorter);
    assert_eq!(d.len(), 4, "every dataset is a row shorter: {d:?}");
    assert!(d.iter().all(|l| l.contains("shape")), "{d:?}");

    let flipped = write(&dir, "flipped.h5", Spec { flip: true, ..BASE });
    assert_eq!(differing_datasets(&a, &flipped), ["/temperature: element 3 differs"]);

    let missing = write(&dir, "missing.h5", Spec { skip: Some("kind"), ..BASE });
    let d = differing_datasets(&a, &missing);
    assert!(d.len() == 1 && d[0].starts_with("/kind: only in") && d[0].ends_with("a.h5"), "{d:?}");
    // Either way round.
    let d = differing_datasets(&missing, &a);
    assert!(d.len() == 1 && d[0].starts_with("/kind: only in") && d[0].ends_with("a.h5"), "{d:?}");

    let retyped = write(&dir, "retyped.h5", Spec { kind_type_u64: true, ..BASE });
    let d = differing_datasets(&a, &retyped);
    assert!(d.len() == 1 && d[0].starts_with("/kind: type"), "{d:?}");
}
