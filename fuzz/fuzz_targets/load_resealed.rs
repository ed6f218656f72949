//! Any bytes into the loader with the CRC recomputed first (`lavl_fuzz::check_resealed`), so the
//! header decode, the architecture checks and the tensor table see the mutations.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| lavl_fuzz::check_resealed(data));
