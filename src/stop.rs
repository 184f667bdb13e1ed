//! Stop requests: a token that a long run polls at its step boundaries (an impact's time
//! step, a quasi-static test's strain increment, a fit's evaluations). The binary sets
//! it on SIGINT or SIGTERM; the library never installs a handler, so that an embedding
//! program keeps control of its signals. A run that sees the request stops with
//! [`crate::DemError::Interrupted`] after leaving its outputs complete and flagged.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A shared stop request (cheap to clone: every clone sees the same request).
#[derive(Clone, Debug, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// A flag that nobody has set yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Requests a stop (safe from a signal handler's thread).
    pub fn request(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether a stop was requested.
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// `Err(DemError::Interrupted)` naming `at` when a stop was requested.
    pub fn check(&self, at: impl FnOnce() -> String) -> crate::Result<()> {
        if self.requested() {
            Err(crate::DemError::Interrupted(at()))
        } else {
            Ok(())
        }
    }
}
