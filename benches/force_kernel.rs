//! Criterion benchmark of the force kernel alone (one force evaluation with Eqs. 1-4),
//! on relaxed packings of 2·10⁴ particles in 2D and 3D. Run: `cargo bench --bench force_kernel`.
//! Throughput is reported in particles per second (elements).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dem_fit::bench::{BenchSpec, setup};
use dem_fit::packing::default_theta;

fn kernel<const D: usize>(c: &mut Criterion) {
    let spec = BenchSpec {
        cache: Some("target/packing-cache".into()),
        n: 20_000,
        steps: 0,
        theta: default_theta::<D>(),
        protocol: dem_fit::packing::Protocol::Relaxed,
        seed: 1,
        model: dem_fit::model::ModelOptions::PAPER,
    };
    let mut sys = setup::<D>(&spec).expect("benchmark packing");
    let mut group = c.benchmark_group(format!("force_kernel_{D}d"));
    group.throughput(Throughput::Elements(sys.len() as u64));
    group.bench_function(
        format!("n{}_z{:.1}", sys.len(), sys.network.mean_coordination()),
        |b| b.iter(|| sys.compute_forces(false)),
    );
    group.bench_function("with_energy", |b| b.iter(|| sys.compute_forces(true)));
    group.finish();
}

fn benches(c: &mut Criterion) {
    kernel::<2>(c);
    kernel::<3>(c);
}

criterion_group! {
    name = force;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = benches
}
criterion_main!(force);
