#![no_main]
//! Any bytes given to the InriaPly reader give a cloud or an error, never a panic.
use gs_core::io::{SceneFormat, decode_as};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = decode_as(data, SceneFormat::InriaPly, &Default::default());
});
