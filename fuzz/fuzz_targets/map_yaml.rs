//! The map_server YAML + image loader: the input is a YAML document, a 0xFF
//! byte, then the bytes of the image it names (`map.png`) and, after a second
//! 0xFF, of the door mask (`doors.png`). Any input must give a floorplan or an
//! error, never a panic, and never more memory than the budget.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut parts = data.splitn(3, |b| *b == 0xff);
    let yaml = parts.next().unwrap_or_default();
    let png = parts.next().unwrap_or_default();
    let doors = parts.next().unwrap_or_default();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("map.yaml"), yaml).unwrap();
    std::fs::write(dir.path().join("map.png"), png).unwrap();
    std::fs::write(dir.path().join("doors.png"), doors).unwrap();
    let budget = f3loc::MemoryBudget {
        max_bytes: 64 << 20,
        ..Default::default()
    };
    if let Ok(map) = f3loc::Floorplan::from_yaml(dir.path().join("map.yaml"), &budget) {
        assert!(map.width() * map.height() > 0);
        let _ = map.checksum();
        // Small maps: the DESDF too.
        if map.width() * map.height() <= 4096 {
            let p = f3loc::DesdfParams::default();
            let _ = f3loc::Desdf::build(&map, &p, &budget, None);
        }
    }
});
