//! A crew of threads for a long sequence of short chunked phases (a FIRE relaxation: four
//! phases per iteration, each a few microseconds of work at N = 10⁴).
//!
//! A rayon parallel loop costs about 14 µs on this 2-core machine when it has to wake a
//! sleeping worker (measured: `rayon::join` or a 10-item `par_iter`), more than a phase's
//! work. A crew is started once per relaxation: its helpers stay on their threads,
//! spinning between phases, and the leader (the calling thread) publishes each phase.
//! Every thread claims chunks from a shared counter, so a phase costs one atomic claim per
//! chunk and one wait for the last chunk (about 0.2 µs between two spinning threads).
//!
//! Deadlock-free by construction: the leader never waits for a helper to *arrive*. It
//! claims chunks itself and only waits for chunks a helper has claimed and is running. A
//! helper whose job is not picked up (its thread busy elsewhere, e.g. with another
//! realisation) simply joins late, or runs after the crew finished and returns at once.
//! Results do not depend on which thread ran a chunk, so they are bitwise identical for
//! any number of threads, provided each chunk's work writes only its own outputs.

use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

/// Idle spins of a helper before it starts yielding its core between polls.
const SPINS_BEFORE_YIELD: u32 = 1 << 14;

/// A value on its own cache line (two 64-byte lines: adjacent-line prefetch), so that
/// threads polling one counter do not slow down writes to another.
#[repr(align(128))]
struct Padded<T>(T);

/// The shared state of a crew. Every thread has a home range of chunks with its own
/// counter (epoch in the high 32 bits, next unclaimed chunk in the low 32): a thread
/// claims its home chunks first, so that from phase to phase the same thread works on
/// the same particles and their data stay in its cache, then helps with the others'.
struct Shared<P> {
    homes: Vec<Padded<AtomicU64>>,
    /// End (exclusive) of each home range.
    ends: Vec<usize>,
    done: Padded<AtomicUsize>,
    finished: Padded<AtomicBool>,
    /// A chunk's work panicked on a helper (the chunk still counts as done, so that the
    /// leader does not wait for it forever; the leader then panics).
    poisoned: AtomicBool,
    params: UnsafeCell<P>,
    n_chunks: usize,
}

// SAFETY: `params` is written only by the leader while no chunk of the current phase is
// claimed or running (all `n_chunks` done), and read only by a thread that has claimed a
// chunk of the phase whose parameters were published (Release/Acquire on the counters).
unsafe impl<P: Send> Sync for Shared<P> {}

impl<P: Copy> Shared<P> {
    fn new(n_chunks: usize, threads: usize, init: P) -> Self {
        assert!(n_chunks < 1 << 32 && threads >= 1);
        let start = |h: usize| h * n_chunks / threads;
        Shared {
            // Epoch 0 with every chunk claimed: nothing to do until the first phase.
            homes: (0..threads)
                .map(|h| Padded(AtomicU64::new(start(h + 1) as u64)))
                .collect(),
            ends: (0..threads).map(|h| start(h + 1)).collect(),
            done: Padded(AtomicUsize::new(n_chunks)),
            finished: Padded(AtomicBool::new(false)),
            poisoned: AtomicBool::new(false),
            params: UnsafeCell::new(init),
            n_chunks,
        }
    }

    /// Claims the next chunk of home range `h` in the current phase and returns it with
    /// the phase's parameters, or None when the range is all claimed.
    fn claim_in(&self, h: usize) -> Option<(P, usize)> {
        let home = &self.homes[h].0;
        let mut s = home.load(Ordering::Acquire);
        loop {
            let c = (s & 0xffff_ffff) as usize;
            if c >= self.ends[h] {
                return None;
            }
            match home.compare_exchange_weak(s, s + 1, Ordering::AcqRel, Ordering::Acquire) {
                // SAFETY: chunk c of this phase is claimed and not done, so the leader
                // cannot be writing the next phase's parameters.
                Ok(_) => return Some((unsafe { *self.params.get() }, c)),
                Err(now) => s = now,
            }
        }
    }

    /// Runs chunks of the current phase, home range `h` first, until none is left
    /// unclaimed; returns whether it ran any. A helper (`h > 0`) catches a panic of a
    /// chunk's work, marks the crew poisoned and counts the chunk as done, so that the
    /// leader panics instead of waiting forever; the leader's own panics unwind as usual.
    fn work(&self, h: usize, work: &(impl Fn(P, usize) + Sync)) -> bool {
        let t = self.homes.len();
        let mut any = false;
        for k in 0..t {
            let r = (h + k) % t;
            while let Some((p, c)) = self.claim_in(r) {
                if h == 0 {
                    work(p, c);
                } else if std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(p, c)))
                    .is_err()
                {
                    self.poisoned.store(true, Ordering::Release);
                }
                self.done.0.fetch_add(1, Ordering::Release);
                any = true;
            }
        }
        any
    }

    fn help(&self, h: usize, work: &(impl Fn(P, usize) + Sync)) {
        let mut idle = 0u32;
        loop {
            if self.work(h, work) {
                idle = 0;
                continue;
            }
            if self.finished.0.load(Ordering::Acquire) {
                return;
            }
            idle = idle.saturating_add(1);
            if idle < SPINS_BEFORE_YIELD {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }
}

/// The leader's handle on a crew: runs one phase at a time.
pub struct Crew<'a, P, W> {
    shared: &'a Shared<P>,
    work: &'a W,
}

impl<P: Copy, W: Fn(P, usize) + Sync> Crew<'_, P, W> {
    /// Runs `work(p, c)` for every chunk c of the crew (on whichever threads claim them)
    /// and returns when all are done; their writes are then visible to the caller.
    pub fn run(&self, p: P) {
        let s = self.shared;
        // SAFETY: every chunk of the previous phase is done (the wait below), so no thread
        // reads the parameters until the new phase is published.
        unsafe { *s.params.get() = p };
        s.done.0.store(0, Ordering::Relaxed);
        let epoch = (s.homes[0].0.load(Ordering::Relaxed) >> 32) + 1;
        for h in 0..s.homes.len() {
            let start = if h == 0 { 0 } else { s.ends[h - 1] };
            s.homes[h]
                .0
                .store(epoch << 32 | start as u64, Ordering::Release);
        }
        s.work(0, self.work);
        while s.done.0.load(Ordering::Acquire) < s.n_chunks {
            std::hint::spin_loop();
        }
        assert!(
            !s.poisoned.load(Ordering::Acquire),
            "a crew phase panicked on a helper thread"
        );
    }
}

/// Sets the end flag when the leader returns (or unwinds), so that helpers never spin on.
struct Finish<'a>(&'a AtomicBool);
impl Drop for Finish<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// Runs `lead` with a crew of `helpers` extra threads (rayon jobs) over `n_chunks`
/// chunks; `init` is a placeholder for the parameters before the first phase. With no
/// helpers the leader runs every chunk itself.
pub fn with_crew<P, W, R>(
    n_chunks: usize,
    helpers: usize,
    init: P,
    work: &W,
    lead: impl FnOnce(&Crew<'_, P, W>) -> R + Send,
) -> R
where
    P: Copy + Send,
    W: Fn(P, usize) + Sync,
    R: Send,
{
    let shared = Shared::new(n_chunks, helpers + 1, init);
    let crew = Crew {
        shared: &shared,
        work,
    };
    if helpers == 0 {
        return lead(&crew);
    }
    rayon::scope(|s| {
        for h in 1..=helpers {
            let shared = &shared;
            s.spawn(move |_| shared.help(h, work));
        }
        let _finish = Finish(&shared.finished.0);
        lead(&crew)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_chunk_of_every_phase_runs_once_and_in_phase_order() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let nc = 7;
        let cells: Vec<AtomicU64> = (0..nc).map(|_| AtomicU64::new(0)).collect();
        let work = |p: u64, c: usize| {
            // Each phase p adds p to every chunk's cell once; a chunk run twice or a phase
            // seen out of order breaks the sum checked below.
            let old = cells[c].fetch_add(p, Ordering::Relaxed);
            assert_eq!(old, (p - 1) * p / 2, "chunk {c} saw phases out of order");
        };
        pool.install(|| {
            with_crew(nc, 1, 0u64, &work, |crew| {
                for p in 1..=2000u64 {
                    crew.run(p);
                }
            })
        });
        for c in &cells {
            assert_eq!(c.load(Ordering::Relaxed), 2000 * 2001 / 2);
        }
    }

    /// A panic in a chunk's work on a helper thread reaches the caller instead of leaving
    /// the leader waiting for a chunk that never ends.
    #[test]
    fn a_panicking_chunk_panics_the_caller_and_does_not_hang() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let leader = std::sync::OnceLock::new();
        let work = |_: u64, _: usize| {
            // Slow enough that the helper takes part; every chunk it runs panics.
            std::thread::sleep(std::time::Duration::from_micros(100));
            let here = std::thread::current().id();
            assert!(
                leader.get().is_none_or(|l| *l == here),
                "a helper's chunk fails"
            );
        };
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pool.install(|| {
                leader.set(std::thread::current().id()).unwrap();
                with_crew(6, 1, 0u64, &work, |crew| {
                    for p in 1..=5000u64 {
                        crew.run(p);
                    }
                })
            })
        }));
        assert!(r.is_err(), "the panic was lost");
    }
}
