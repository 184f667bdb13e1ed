//! The MPI costs the communication model of docs/performance.md is built on, measured:
//! a halo exchange (MPI_Sendrecv of m f64 with the next and the previous rank of a
//! ring, both directions, as a domain exchanges its ghost layer with two neighbours
//! along one axis) and an all-gather of b bytes (what `cluster::map` does with an
//! ensemble's results), each timed over many repetitions.
//!
//! ```sh
//! cargo build --release --features mpi --example mpi_comm
//! mpirun -np 2 target/release/examples/mpi_comm      # one JSON line per size, from rank 0
//! ```

use mpi::datatype::PartitionMut;
use mpi::point_to_point as p2p;
use mpi::traits::*;
use std::time::Instant;

fn main() {
    let universe = mpi::initialize().expect("MPI could not be started");
    let world = universe.world();
    let (rank, size) = (world.rank(), world.size());
    let next = world.process_at_rank((rank + 1) % size);
    let prev = world.process_at_rank((rank + size - 1) % size);
    // Halo exchange: m f64 to each of two neighbours and m from each.
    for m in [1usize, 100, 1000, 10_000, 100_000, 1_000_000] {
        let send = vec![rank as f64; m];
        let mut recv = vec![0.0f64; m];
        let reps = (20_000_000 / (m + 1000)).clamp(20, 20_000);
        world.barrier();
        let t = Instant::now();
        for _ in 0..reps {
            p2p::send_receive_into(&send[..], &next, &mut recv[..], &prev);
            p2p::send_receive_into(&send[..], &prev, &mut recv[..], &next);
        }
        world.barrier();
        let s = t.elapsed().as_secs_f64() / reps as f64;
        if rank == 0 {
            println!(
                "{{\"op\": \"halo\", \"ranks\": {size}, \"f64_each_way\": {m}, \"bytes_per_rank\": {}, \"seconds\": {s:e}}}",
                16 * m
            );
        }
    }
    // All-gather of b bytes from every rank.
    for b in [8usize, 1 << 10, 1 << 16, 1 << 20, 8 << 20] {
        let send = vec![rank as u8; b];
        let mut all = vec![0u8; b * size as usize];
        let counts = vec![b as i32; size as usize];
        let displs: Vec<i32> = (0..size).map(|r| r * b as i32).collect();
        let reps = (200_000_000 / (b * size as usize + 10_000)).clamp(10, 10_000);
        world.barrier();
        let t = Instant::now();
        for _ in 0..reps {
            let mut part = PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
            world.all_gather_varcount_into(&send[..], &mut part);
        }
        world.barrier();
        let s = t.elapsed().as_secs_f64() / reps as f64;
        if rank == 0 {
            println!(
                "{{\"op\": \"all_gather\", \"ranks\": {size}, \"bytes_per_rank\": {b}, \"seconds\": {s:e}}}"
            );
        }
    }
}
