#![no_main]
//! Format detection plus whichever reader it picks.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = gs_core::io::decode_scene(data, &Default::default());
});
