use dem_fit::bench;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args[1].parse().unwrap();
    let d: usize = args[2].parse().unwrap();
    let th: f64 = args[3].parse().unwrap();
    let t: usize = args[4].parse().unwrap();
    let steps: usize = args.get(5).map(|s| s.parse().unwrap()).unwrap_or(200);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap();
    let spec = bench::BenchSpec { cache: Some("target/packing-cache".into()), n, steps, theta: th, seed: 1 };
    let r = pool.install(|| if d == 2 { bench::run::<2>(&spec) } else { bench::run::<3>(&spec) });
    println!("{}", serde_json::to_string(&r.unwrap()).unwrap());
}
