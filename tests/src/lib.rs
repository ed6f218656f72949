//! Cross-crate integration tests live in `tests/` (run with `cargo test --release -p lavl-tests`):
//! `parity.rs` checks that the trainer's forward pass on a checkpoint equals `lavl-runtime` on
//! the blob `lavl-export` makes of it.
