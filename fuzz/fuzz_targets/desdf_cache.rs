//! The DESDF cache reader: any file must load as a valid DESDF or be refused
//! with an error, never panic or allocate past the budget.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.f3d");
    std::fs::write(&p, data).unwrap();
    let budget = f3loc::MemoryBudget {
        max_bytes: 64 << 20,
        ..Default::default()
    };
    if let Ok(d) = f3loc::Desdf::load_cache(&p, &budget) {
        let g = *d.geometry();
        // Every stored distance is readable and within range.
        for r in 0..g.rows.min(8) {
            for c in 0..g.cols.min(8) {
                for o in 0..g.orientations {
                    let v = d.get_closed(r, c, o);
                    assert!(v >= 0.0 && v as f64 <= d.max_range_m() + 1e-3);
                }
            }
        }
    }
});
