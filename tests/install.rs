//! An installed binary works without its checkout: the target files and the charts are
//! embedded. This builds the crate from scratch in a temporary folder (a few minutes on
//! 2 cores), so it is behind `--ignored`:
//!
//! ```sh
//! cargo test --release --test install -- --ignored
//! ```

use std::path::Path;
use std::process::Command;

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), &dst).unwrap();
        }
    }
}

#[test]
#[ignore = "builds the crate in a temporary folder (minutes); run with --ignored"]
fn an_installed_binary_runs_after_its_checkout_is_deleted() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let tmp = std::env::temp_dir().join(format!("dem-fit-install-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let copy = tmp.join("checkout");
    for d in ["src", "materials", "fits", "benches"] {
        copy_dir(&root.join(d), &copy.join(d));
    }
    for f in ["Cargo.toml", "Cargo.lock"] {
        std::fs::copy(root.join(f), copy.join(f)).unwrap();
    }
    let status = Command::new(env!("CARGO"))
        .args(["install", "--offline", "--quiet", "--path"])
        .arg(&copy)
        .arg("--root")
        .arg(tmp.join("root"))
        .env("CARGO_TARGET_DIR", tmp.join("target"))
        .status()
        .unwrap();
    assert!(status.success(), "cargo install failed");
    std::fs::remove_dir_all(&copy).unwrap();
    std::fs::remove_dir_all(tmp.join("target")).unwrap();
    let empty = tmp.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let bin = tmp.join("root/bin/dem-fit");

    // An unknown material lists the embedded ones.
    let out = Command::new(&bin)
        .args(["--material", "b4c"])
        .current_dir(&empty)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("al2o3, al6061, alon, sic"), "{stderr}");

    // A fit reads its targets and its chart from the binary: the smallest one, the
    // charted start alone on one packing.
    let out = Command::new(&bin)
        .args([
            "--material",
            "sic",
            "--accuracy",
            "quick",
            "--realizations",
            "1",
            "--n",
            "400",
            "--out",
            "fits",
        ])
        .current_dir(&empty)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let card = std::fs::read_to_string(empty.join("fits/sic.json")).unwrap();
    assert!(card.contains("\"material\": \"sic\""), "{card}");
    assert!(card.contains("materials/sic.json"), "{card}");
    let _ = std::fs::remove_dir_all(&tmp);
}
