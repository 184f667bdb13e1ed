//! The ranks of an MPI job (cargo feature `mpi`): ensembles spread over them, and the
//! collectives with which an impact split into domains ([`crate::engine::domain`])
//! exchanges its ghosts and reduces its per-step decisions ([`all_min`],
//! [`all_gather_v`], [`all_to_all_v`], [`broadcast`]).
//!
//! Under `mpirun -np K dem-fit ...` every rank runs the same command with the same
//! control flow (the search, the studies, the analysis are deterministic), and the
//! independent simulations of each ensemble (the realisations and tests of one fit
//! evaluation, of `curve --realizations`, of `reach` and of the studies) are spread
//! over the ranks by [`map`]: rank r runs the items [`owner`] gives it, the results are
//! gathered to every rank (postcard bytes, which carry every f64 exactly), and each
//! rank continues with the whole, ordered result. Only rank 0 writes files
//! ([`writes_files`]): outputs are byte-identical to a single-process run for any K,
//! apart from wall-clock fields, which differ between any two runs.
//!
//! Without the feature, or in a process not started by `mpirun`, there is one rank and
//! [`map`] is a rayon parallel map. MPI is called only from the thread that runs the
//! command, between parallel sections (MPI_THREAD_SERIALIZED).
//!
//! The world communicator is MPI's own (MPI_COMM_WORLD); this module keeps no state.

use crate::error::{DemError, Result};
use rayon::prelude::*;
use serde::Serialize;
use serde::de::DeserializeOwned;

/// This process's place in the job.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Ranks {
    /// This process's rank, 0 ≤ rank < size.
    pub rank: usize,
    /// Number of processes in the job (1 without MPI).
    pub size: usize,
}

/// This process's rank and the job's size: (0, 1) without MPI.
pub fn ranks() -> Ranks {
    #[cfg(feature = "mpi")]
    {
        if mpi_on::initialized() {
            use mpi::topology::Communicator;
            let w = mpi::topology::SimpleCommunicator::world();
            return Ranks {
                rank: w.rank() as usize,
                size: w.size() as usize,
            };
        }
    }
    Ranks { rank: 0, size: 1 }
}

/// Whether this process writes the outputs (rank 0; always true without MPI).
pub fn writes_files() -> bool {
    ranks().rank == 0
}

/// The rank that runs item `i` of an ensemble on `size` ranks: the items are dealt in
/// rounds of `size`, in turn forwards and backwards ("snake" order), so that the
/// (tension, compression) pairs of consecutive realisations are shared evenly.
pub fn owner(i: usize, size: usize) -> usize {
    let (round, pos) = (i / size, i % size);
    if round % 2 == 0 { pos } else { size - 1 - pos }
}

/// Runs `f(&item)` for every item and returns the results in item order, on
/// every rank. Items are spread over the ranks ([`owner`]) and over this rank's rayon
/// threads; each item must be a deterministic function of its input (it is: every
/// simulation seeds its own generator), so the result does not depend on the number of
/// ranks or threads.
///
/// Every rank must call `map` at the same point of the same control flow (it is a
/// collective operation under MPI). An error is returned when the results cannot be
/// exchanged.
pub fn map<T, R, F>(items: &[T], f: F) -> Result<Vec<R>>
where
    T: Sync,
    R: Send + Serialize + DeserializeOwned,
    F: Fn(&T) -> R + Sync + Send,
{
    let Ranks { rank, size } = ranks();
    if size == 1 {
        return Ok(items.par_iter().map(f).collect());
    }
    let mine: Vec<usize> = (0..items.len())
        .filter(|&i| owner(i, size) == rank)
        .collect();
    let local: Vec<R> = mine.par_iter().map(|&i| f(&items[i])).collect();
    let bytes = postcard::to_stdvec(&local)
        .map_err(|e| DemError::Numerical(format!("cannot encode an ensemble's results: {e}")))?;
    let chunks = all_gather_bytes(&bytes)?;
    let mut slots: Vec<Option<R>> = (0..items.len()).map(|_| None).collect();
    for (r, chunk) in chunks.iter().enumerate() {
        let got: Vec<R> = postcard::from_bytes(chunk).map_err(|e| {
            DemError::Numerical(format!("cannot decode the results of rank {r}: {e}"))
        })?;
        let ids: Vec<usize> = (0..items.len()).filter(|&i| owner(i, size) == r).collect();
        if got.len() != ids.len() {
            return Err(DemError::Numerical(format!(
                "rank {r} returned {} results for its {} items",
                got.len(),
                ids.len()
            )));
        }
        for (i, v) in ids.into_iter().zip(got) {
            slots[i] = Some(v);
        }
    }
    Ok(slots.into_iter().flatten().collect())
}

/// The contents of `path` as rank 0 reads them, on every rank (`None`: rank 0 could not
/// read it). A file that only rank 0 may write is read this way, so that every rank
/// takes the same decisions from it.
pub fn read_on_root(path: &std::path::Path) -> Result<Option<Vec<u8>>> {
    let Ranks { rank, size } = ranks();
    let here = if rank == 0 {
        std::fs::read(path).ok()
    } else {
        None
    };
    if size == 1 {
        return Ok(here);
    }
    let bytes = postcard::to_stdvec(&here)
        .map_err(|e| DemError::Numerical(format!("cannot encode {}: {e}", path.display())))?;
    let chunks = all_gather_bytes(if rank == 0 { &bytes } else { &[] })?;
    postcard::from_bytes(&chunks[0])
        .map_err(|e| DemError::Numerical(format!("cannot decode {}: {e}", path.display())))
}

/// Every rank's `bytes`, in rank order, on every rank.
fn all_gather_bytes(bytes: &[u8]) -> Result<Vec<Vec<u8>>> {
    #[cfg(feature = "mpi")]
    {
        mpi_on::all_gather_bytes(bytes)
    }
    #[cfg(not(feature = "mpi"))]
    {
        Ok(vec![bytes.to_vec()])
    }
}

/// A plain value the collectives of a domain decomposition send (f64, u32, u64).
#[cfg(feature = "mpi")]
pub trait Wire: Copy + Default + Send + Sync + mpi::traits::Equivalence {}
/// A plain value the collectives of a domain decomposition send (f64, u32, u64).
#[cfg(not(feature = "mpi"))]
pub trait Wire: Copy + Default + Send + Sync {}
impl Wire for f64 {}
impl Wire for u32 {}
impl Wire for u64 {}

/// Element-wise minimum of `v` over the ranks, in place (collective; one rank: as is).
pub fn all_min(v: &mut [u64]) {
    #[cfg(feature = "mpi")]
    if ranks().size > 1 {
        mpi_on::all_min(v);
    }
    let _ = v;
}

/// Every rank's `local`, concatenated in rank order into `out`, with each rank's count
/// in `counts` (collective).
pub fn all_gather_v<T: Wire>(local: &[T], out: &mut Vec<T>, counts: &mut Vec<usize>) {
    #[cfg(feature = "mpi")]
    if ranks().size > 1 {
        mpi_on::all_gather_v(local, out, counts);
        return;
    }
    out.clear();
    out.extend_from_slice(local);
    counts.clear();
    counts.push(local.len());
}

/// The counts each rank will receive in [`all_to_all_v`] from each rank, given the
/// counts this rank sends to each (collective).
pub fn all_to_all_counts(send: &[usize]) -> Vec<usize> {
    #[cfg(feature = "mpi")]
    if ranks().size > 1 {
        return mpi_on::all_to_all_counts(send);
    }
    send.to_vec()
}

/// Personalised exchange: rank r receives, in rank order, the part of every rank's
/// `send` meant for it (`send_counts[r]` values per destination, in destination order);
/// `recv` is resized to the sum of `recv_counts` (collective).
pub fn all_to_all_v<T: Wire>(
    send: &[T],
    send_counts: &[usize],
    recv: &mut Vec<T>,
    recv_counts: &[usize],
) {
    recv.resize(recv_counts.iter().sum(), T::default());
    #[cfg(feature = "mpi")]
    if ranks().size > 1 {
        mpi_on::all_to_all_v(send, send_counts, recv, recv_counts);
        return;
    }
    let _ = send_counts;
    let m = recv.len();
    recv.copy_from_slice(&send[..m]);
}

/// `v` as rank `from` has it, on every rank (collective).
pub fn broadcast<T: Wire>(v: &mut [T], from: usize) {
    #[cfg(feature = "mpi")]
    if ranks().size > 1 {
        mpi_on::broadcast(v, from);
    }
    let _ = (v, from);
}

#[cfg(feature = "mpi")]
pub use mpi_on::{Session, start};

#[cfg(feature = "mpi")]
mod mpi_on {
    use super::Ranks;
    use crate::error::{DemError, Result};
    use mpi::Threading;
    use mpi::datatype::PartitionMut;
    use mpi::topology::{Communicator, SimpleCommunicator};
    use mpi::traits::*;

    pub(super) fn initialized() -> bool {
        mpi::environment::is_initialized() && !mpi::environment::is_finalized()
    }

    /// The MPI session of a process: MPI is finalised when it is dropped. On ranks
    /// other than 0, stdout and stderr go to /dev/null while it lives (rank 0 speaks
    /// for the job); [`Session::fail`] still reaches the terminal.
    pub struct Session {
        _universe: mpi::environment::Universe,
        stderr: Option<i32>,
        ranks: Ranks,
    }

    /// Starts MPI (MPI_THREAD_SERIALIZED) when the process was started by `mpirun` or
    /// `srun` (`None` otherwise, or when MPI was already started).
    pub fn start() -> Option<Session> {
        let launched = [
            "OMPI_COMM_WORLD_SIZE",
            "PMI_SIZE",
            "PMIX_RANK",
            "MPI_LOCALNRANKS",
        ]
        .iter()
        .any(|v| std::env::var_os(v).is_some());
        if !launched {
            return None;
        }
        let (universe, _provided) = mpi::initialize_with_threading(Threading::Serialized)?;
        let w = universe.world();
        let ranks = Ranks {
            rank: w.rank() as usize,
            size: w.size() as usize,
        };
        let mut stderr = None;
        if ranks.rank != 0 {
            // SAFETY: plain descriptor calls on this process's own stdout and stderr.
            unsafe {
                let saved = libc::dup(2);
                let null = libc::open(c"/dev/null".as_ptr(), libc::O_WRONLY);
                if null >= 0 {
                    libc::dup2(null, 1);
                    libc::dup2(null, 2);
                    libc::close(null);
                }
                if saved >= 0 {
                    stderr = Some(saved);
                }
            }
        }
        Some(Session {
            _universe: universe,
            stderr,
            ranks,
        })
    }

    impl Session {
        /// This process's rank and the job's size.
        pub fn ranks(&self) -> Ranks {
            self.ranks
        }

        /// Reports `message` and ends the whole job with `code` (MPI_Abort), so that no
        /// rank is left waiting for one that stopped. Rank 0 prints `error: message`;
        /// another rank waits 3 s (an error every rank meets is reported once, by
        /// rank 0) and then prints `error (rank r): message`.
        pub fn fail(&self, message: &str, code: i32) -> ! {
            use std::io::Write;
            if self.ranks.rank == 0 {
                eprintln!("error: {message}");
            } else {
                std::thread::sleep(std::time::Duration::from_secs(3));
                if let Some(fd) = self.stderr {
                    let line = format!("error (rank {}): {message}\n", self.ranks.rank);
                    // SAFETY: writes a buffer to a descriptor this session duplicated.
                    unsafe {
                        libc::write(fd, line.as_ptr().cast(), line.len());
                    }
                }
            }
            let _ = std::io::stderr().flush();
            SimpleCommunicator::world().abort(code)
        }
    }

    fn displs(counts: &[usize]) -> (Vec<i32>, Vec<i32>) {
        let c: Vec<i32> = counts
            .iter()
            .map(|&n| i32::try_from(n).expect("more than 2^31 values in one message"))
            .collect();
        let mut d = Vec::with_capacity(c.len());
        let mut t = 0i32;
        for &n in &c {
            d.push(t);
            t = t
                .checked_add(n)
                .expect("more than 2^31 values in one collective");
        }
        (c, d)
    }

    pub(super) fn all_min(v: &mut [u64]) {
        let w = SimpleCommunicator::world();
        let send = v.to_vec();
        w.all_reduce_into(&send[..], v, mpi::collective::SystemOperation::min());
    }

    pub(super) fn all_gather_v<T: super::Wire>(
        local: &[T],
        out: &mut Vec<T>,
        counts: &mut Vec<usize>,
    ) {
        let w = SimpleCommunicator::world();
        let size = w.size() as usize;
        let n = local.len() as u64;
        let mut all = vec![0u64; size];
        w.all_gather_into(&n, &mut all[..]);
        counts.clear();
        counts.extend(all.iter().map(|&c| c as usize));
        out.resize(counts.iter().sum(), T::default());
        let (c, d) = displs(counts);
        let mut part = PartitionMut::new(&mut out[..], &c[..], &d[..]);
        w.all_gather_varcount_into(local, &mut part);
    }

    pub(super) fn all_to_all_counts(send: &[usize]) -> Vec<usize> {
        let w = SimpleCommunicator::world();
        let s: Vec<u64> = send.iter().map(|&c| c as u64).collect();
        let mut r = vec![0u64; s.len()];
        w.all_to_all_into(&s[..], &mut r[..]);
        r.into_iter().map(|c| c as usize).collect()
    }

    pub(super) fn all_to_all_v<T: super::Wire>(
        send: &[T],
        send_counts: &[usize],
        recv: &mut [T],
        recv_counts: &[usize],
    ) {
        let w = SimpleCommunicator::world();
        let (sc, sd) = displs(send_counts);
        let (rc, rd) = displs(recv_counts);
        let part = mpi::datatype::Partition::new(send, &sc[..], &sd[..]);
        let mut rpart = PartitionMut::new(recv, &rc[..], &rd[..]);
        w.all_to_all_varcount_into(&part, &mut rpart);
    }

    pub(super) fn broadcast<T: super::Wire>(v: &mut [T], from: usize) {
        let w = SimpleCommunicator::world();
        w.process_at_rank(from as i32).broadcast_into(v);
    }

    pub(super) fn all_gather_bytes(bytes: &[u8]) -> Result<Vec<Vec<u8>>> {
        let w = SimpleCommunicator::world();
        let size = w.size() as usize;
        let n = i32::try_from(bytes.len()).map_err(|_| {
            DemError::Numerical(format!(
                "an ensemble's results are {} bytes on one rank, more than MPI sends at once (2 GiB)",
                bytes.len()
            ))
        })?;
        let mut counts = vec![0i32; size];
        w.all_gather_into(&n, &mut counts[..]);
        let mut displs = Vec::with_capacity(size);
        let mut total = 0i64;
        for &c in &counts {
            displs.push(i32::try_from(total).map_err(|_| {
                DemError::Numerical("an ensemble's results exceed 2 GiB in all".into())
            })?);
            total += i64::from(c);
        }
        let mut all = vec![0u8; total as usize];
        {
            let mut part = PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
            w.all_gather_varcount_into(bytes, &mut part);
        }
        Ok(counts
            .iter()
            .zip(&displs)
            .map(|(&c, &d)| all[d as usize..(d + c) as usize].to_vec())
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_has_one_owner_and_the_shares_differ_by_at_most_one() {
        for size in 1..6 {
            for n in 0..40 {
                let mut count = vec![0usize; size];
                for i in 0..n {
                    let o = owner(i, size);
                    assert!(o < size);
                    count[o] += 1;
                }
                let (lo, hi) = (count.iter().min().unwrap(), count.iter().max().unwrap());
                assert!(hi - lo <= 1, "size {size}, n {n}: {count:?}");
            }
        }
        // Pairs (tension, compression) of realisations 0 and 1 on two ranks: each rank
        // gets one of each kind.
        assert_eq!(
            (0..4).map(|i| owner(i, 2)).collect::<Vec<_>>(),
            [0, 1, 1, 0]
        );
    }

    #[test]
    fn map_returns_every_result_in_item_order() {
        let items: Vec<u64> = (0..25).collect();
        let out = map(&items, |&x| (x, x * x)).unwrap();
        assert_eq!(out, (0..25).map(|x| (x, x * x)).collect::<Vec<_>>());
    }
}
