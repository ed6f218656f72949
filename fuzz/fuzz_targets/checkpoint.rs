//! Any bytes as a safetensors checkpoint into the exporter: `lavl_fuzz::check_checkpoint`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| lavl_fuzz::check_checkpoint(data));
