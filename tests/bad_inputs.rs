//! The bad-input corpus (`tests/bad-inputs/`): every file is rejected with an error that
//! names the file and says what is wrong, as `expected.csv` lists. No file panics, and
//! none is accepted.

mod common;

use dem_fit::card::MaterialCard;
use dem_fit::impact::scene::Scene;
use dem_fit::material::MaterialTargets;
use std::path::Path;

/// The error of reading `path` as a `kind` file (None: it was accepted).
fn error_of(kind: &str, path: &Path) -> Option<String> {
    let r = match kind {
        "materials" => MaterialTargets::read(path).map(|_| ()),
        "cards" => MaterialCard::read(path).map(|_| ()),
        "scenes" => Scene::read(path).map(|_| ()),
        _ => panic!("unknown corpus folder {kind}"),
    };
    r.err().map(|e| e.to_string())
}

#[test]
fn every_bad_input_is_rejected_with_its_error() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad-inputs");
    let expected = common::Table::read(&root.join("expected.csv"));
    let record = std::env::var("DEM_FIT_RECORD_BAD_INPUTS").is_ok();
    let mut seen = 0;
    let mut failures = Vec::new();
    for kind in ["materials", "cards", "scenes"] {
        let mut files: Vec<_> = std::fs::read_dir(root.join(kind))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        for path in files {
            let name = format!("{kind}/{}", path.file_name().unwrap().to_string_lossy());
            let err = std::panic::catch_unwind(|| error_of(kind, &path))
                .unwrap_or_else(|_| Some(format!("PANIC reading {name}")));
            if record {
                println!("{name}\t{err:?}");
                continue;
            }
            seen += 1;
            let Some(err) = err else {
                failures.push(format!("{name}: accepted"));
                continue;
            };
            let want = expected
                .rows
                .iter()
                .find(|r| r[0] == name)
                .map(|r| r[1].clone())
                .unwrap_or_else(|| panic!("{name} has no row in expected.csv"));
            // Every error names the file it is about.
            let file = path.file_name().unwrap().to_string_lossy().into_owned();
            if !err.contains(&want) || !err.contains(&file) {
                failures.push(format!("{name}: {err:?} lacks {want:?} or the file name"));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(record || seen >= 40, "only {seen} files");
    assert_eq!(
        seen,
        expected.rows.len(),
        "expected.csv lists files that are gone"
    );
}
