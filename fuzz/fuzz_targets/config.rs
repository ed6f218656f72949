//! Any bytes as a `lavl-train --config` file's text: `lavl_fuzz::check_config`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| lavl_fuzz::check_config(data));
