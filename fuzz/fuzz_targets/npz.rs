//! Any bytes as an `.npz` archive or `.npy` stream: `lavl_fuzz::check_npz`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| lavl_fuzz::check_npz(data));
