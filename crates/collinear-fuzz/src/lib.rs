//! A fuzzing harness for every collinear file reader that runs on stable Rust.
//!
//! - [`mutate`]: a deterministic mutation engine (seeded PRNG; bit flips, splices, extreme
//!   numbers, deep nesting, BOMs, invalid UTF-8, long lines, line-ending changes, ...).
//! - [`targets`]: one target per reader, with [`seeds`] written by collinear's own writers and
//!   the hand-written files of `corpus/<target>/`.
//! - [`runner`]: in-process runs under `catch_unwind` with a silent panic hook, the counts,
//!   crash signatures, saving and minimising crashing inputs.
//! - [`known`]: the regression inputs that still crash, whose fixes other crates own.
//!
//! The `fuzz` binary runs long campaigns in child processes under an address-space limit and a
//! per-input time limit, so that aborts and hangs are found and saved too; see
//! `docs/fuzzing.md`.

// Library code returns typed errors; a panic here would be the harness's, not a reader's.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod corpus;
pub mod known;
pub mod mutate;
pub mod runner;
pub mod seeds;
pub mod targets;
