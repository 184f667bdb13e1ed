//! The commands of the `dem-fit` binary, as library functions (the binary only parses
//! arguments and reports errors). Each command validates its inputs before any work.

pub mod curve;
pub mod levels;
pub mod pack;
pub mod study;
