//! Any bytes into the loader: `lavl_fuzz::check_blob`. Most random mutations of a valid blob
//! stop at its CRC; `load_resealed` reaches behind it.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| lavl_fuzz::check_blob(data));
