//! Helpers shared by the test files.

use std::path::{Path, PathBuf};

/// σt/E_c and σc/E_c of the 2D bidisperse chart's point Θ = 1.2, α/β = 10
/// (`fits/reach-2d-bidisperse.csv`), whose tests are several times cheaper than those of
/// the dense packing (Θ ≈ 3) SiC needs.
#[allow(dead_code)] // used by some of the test files only
pub const LIGHT_2D: (f64, f64) = (2.383e-3, 1.008e-2);

/// Writes `dir/light.json`: SiC's target file (`materials/sic.json`) renamed `light`, with
/// E = 100 GPa, σt = E·`st_over_e` and σc = E·`sc_over_e` (each range the value alone).
/// At the ratios of a charted point of low Θ a fit's tests are several times cheaper
/// than on the dense packing SiC needs, and the fit's plumbing and rules do not depend on
/// the targets. Returns the file's path.
#[allow(dead_code)] // used by some of the test files only
pub fn write_light(dir: &Path, st_over_e: f64, sc_over_e: f64) -> PathBuf {
    let exact = |v: f64| format!("\"value\": {v:e}, \"unit\": \"Pa\", \"range\": [{v:e}, {v:e}]");
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("materials/sic.json"))
            .unwrap()
            .replace("\"material\": \"sic\"", "\"material\": \"light\"")
            .replace(
                "\"value\": 410e9, \"unit\": \"Pa\", \"range\": [370e9, 490e9]",
                &exact(100e9),
            )
            .replace(
                "\"value\": 290e6, \"unit\": \"Pa\", \"range\": [210e6, 370e6]",
                &exact(st_over_e * 100e9),
            )
            .replace(
                "\"value\": 3.5e9, \"unit\": \"Pa\", \"range\": [2.78e9, 4.9e9]",
                &exact(sc_over_e * 100e9),
            );
    assert!(text.contains("\"material\": \"light\"") && !text.contains("410e9"));
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("light.json");
    std::fs::write(&path, text).unwrap();
    path
}

/// A CSV table read with the `csv` crate: its header and its records, cells by column
/// name.
pub struct Table {
    /// Column names.
    pub header: Vec<String>,
    /// Records, as text.
    pub rows: Vec<Vec<String>>,
}

// Each test file uses a part of it.
#[allow(dead_code)]
impl Table {
    /// Parses `text` (a header row, then records of its width).
    pub fn parse(text: &str) -> Self {
        let mut r = csv::Reader::from_reader(text.as_bytes());
        let header = r.headers().unwrap().iter().map(String::from).collect();
        let rows = r
            .records()
            .map(|rec| rec.unwrap().iter().map(String::from).collect())
            .collect();
        Table { header, rows }
    }

    /// Reads the file at `path`.
    pub fn read(path: &Path) -> Self {
        Self::parse(&std::fs::read_to_string(path).unwrap())
    }

    /// The index of column `name`.
    pub fn col(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|c| c == name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.header))
    }

    /// The first record whose column `name` is `value`.
    pub fn find(&self, name: &str, value: &str) -> &[String] {
        let c = self.col(name);
        self.rows
            .iter()
            .find(|r| r[c] == value)
            .unwrap_or_else(|| panic!("no record with {name} = {value}"))
    }

    /// The number in column `name` of `row`.
    pub fn num(&self, row: &[String], name: &str) -> f64 {
        row[self.col(name)].parse().unwrap()
    }
}

/// `v` without its wall-clock fields (`seconds`, `fit_seconds`) and the `invocation`
/// (command line, threads, ranks) at any depth: what two runs of the same command share.
#[allow(dead_code)] // used by some of the test files only
pub fn sans_clock(mut v: serde_json::Value) -> serde_json::Value {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(o) => {
                o.remove("seconds");
                o.remove("fit_seconds");
                // How the process was started: its command line, threads and ranks.
                o.remove("invocation");
                o.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut v);
    v
}

/// Waits until the evaluation log at `path` holds at least `k` records, for at most two
/// minutes. A record holds one evaluation's curves, and its size depends on the test
/// settings (36-73 kB in the tests): the first record's size, measured once it has been
/// written, sets the bar, so `k` records of about that size (± 50 %) end the wait.
#[allow(dead_code)] // used by some of the test files only
pub fn wait_for_records(path: &Path, k: usize) {
    let t = std::time::Instant::now();
    let size = || std::fs::metadata(path).map_or(0, |m| m.len());
    let wait = |done: &dyn Fn(u64) -> bool| {
        while !done(size()) {
            assert!(
                t.elapsed().as_secs() < 120,
                "{} did not grow",
                path.display()
            );
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    };
    // The header, written when the log is opened, then the first record.
    wait(&|n| n > 0);
    let header = size();
    wait(&|n| n > header);
    // Let the first write finish (one write and a sync per record).
    std::thread::sleep(std::time::Duration::from_millis(20));
    let first = size() - header;
    let bar = header + ((k as f64 - 0.5) * first as f64).ceil() as u64;
    wait(&|n| n >= bar);
}

/// How many evaluations a fit's stderr says it replayed from its log ("fit M:
/// replaying k evaluations from ..."); panics when it replayed none.
#[allow(dead_code)] // used by some of the test files only
pub fn replayed(stderr: &str) -> usize {
    stderr
        .split("replaying ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no replay: {stderr}"))
}

/// Every file under `dir` (relative paths, sorted).
#[allow(dead_code)]
pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    fn walk(root: &Path, d: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    let mut v = Vec::new();
    walk(dir, dir, &mut v);
    v.sort();
    v
}

/// A summary without its wall-clock fields and with the output folder's name replaced.
#[allow(dead_code)]
pub fn summary_sans_clock(dir: &Path) -> String {
    let mut s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let o = s.as_object_mut().unwrap();
    for k in [
        "seconds",
        "particle_steps_per_s",
        "stage_seconds",
        "checkpoints",
        "peak_rss_bytes",
    ] {
        o.remove(k);
    }
    // How the run was started (its command line, threads, ranks) differs between a run and
    // its resume, or across thread and rank counts.
    if let Some(p) = o.get_mut("provenance").and_then(|p| p.as_object_mut()) {
        p.remove("invocation");
    }
    s.to_string().replace(dir.to_str().unwrap(), "OUT")
}

/// Asserts that `b` holds the same files as `a`, byte for byte (summary.json apart from
/// its wall-clock fields and its `provenance.invocation`).
#[allow(dead_code)]
pub fn assert_same_outputs(a: &Path, b: &Path) {
    let (fa, fb) = (files_under(a), files_under(b));
    assert_eq!(fa, fb, "different files");
    assert!(fa.len() > 10, "{fa:?}");
    for f in &fa {
        if f == Path::new("summary.json") {
            assert_eq!(summary_sans_clock(a), summary_sans_clock(b));
        } else {
            let (x, y) = (
                std::fs::read(a.join(f)).unwrap(),
                std::fs::read(b.join(f)).unwrap(),
            );
            assert!(x == y, "{} differs", f.display());
        }
    }
}

/// Displaces every particle of `sys` randomly by up to `amp`·R0 per axis (uniform,
/// seeded): bonds stretch and compress, pairs enter the repulsion, angles bend.
#[allow(dead_code)] // used by some of the test files only
pub fn perturb<const D: usize>(sys: &mut dem_fit::engine::System<D>, amp: f64, seed: u64) {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let a = amp * sys.params.r0;
    for x in &mut sys.x {
        *x += dem_fit::dim::Vector::<D>::from_fn(|_, _| rng.random_range(-a..a));
    }
}
