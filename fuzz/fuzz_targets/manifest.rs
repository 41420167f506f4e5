//! The model manifest parser: any JSON must give a validated manifest or an
//! error naming what is wrong, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("mono.json");
    std::fs::write(&p, data).unwrap();
    if let Ok(m) = f3loc::model::Manifest::load(&p) {
        let _ = m.intrinsics();
        let _ = m.column_camera();
        let _ = m.normalisation();
    }
});
