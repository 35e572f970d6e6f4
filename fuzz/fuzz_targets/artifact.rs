#![no_main]
//! The artifact container's header and tensor-table validation, through a real file (it reads lazily from disk).
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("aha-fuzz-artifact-{}", std::process::id()));
    if std::fs::write(&path, data).is_ok() {
        if let Ok(a) = gs_core::Artifact::open(&path) {
            for name in a.order.clone() {
                let _ = a.read_f32(&name);
            }
            let _ = gs_core::Track::open(&path);
        }
    }
});
