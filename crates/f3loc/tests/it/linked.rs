//! ONNX Runtime linked when the library is built (feature
//! `onnxruntime-linked`, the iOS way), checked here against PyPI's shared
//! library: `tools/test.sh` builds this binary with
//! `--no-default-features --features onnxruntime-linked`, `ORT_LIB_PATH` and
//! `ORT_PREFER_DYNAMIC_LINK=1`. Without the feature these tests are not built.

use std::path::PathBuf;

use f3loc::recording::Recording;
use f3loc::*;
use f3loc_testkit::{push_recorded as push, recorded_frames as frames};

/// The runtime is in the process before any model is loaded: the program
/// itself needs it (the loader mapped it), nothing looked it up.
#[cfg(target_os = "linux")]
#[test]
fn onnxruntime_is_mapped_before_any_model_loads() {
    let maps = std::fs::read_to_string("/proc/self/maps").unwrap();
    assert!(
        maps.contains("libonnxruntime"),
        "libonnxruntime is not mapped at start: it was not linked"
    );
}

/// The demo recording localizes with the linked runtime, and a library path
/// in the configuration (or in `ORT_DYLIB_PATH`, which tools/test.sh sets
/// for this run) is not used: both point nowhere.
#[test]
fn the_demo_localizes_with_the_linked_runtime_and_no_library_path() {
    let mut cfg = LocalizerConfig::default();
    cfg.runtime.library = Some(PathBuf::from("/nonexistent/libonnxruntime.so"));
    let rec = Recording::open(f3loc_testkit::root().join("tests/data/demo_small")).unwrap();
    let loc = Localizer::from_map_file(rec.floorplan_path().unwrap(), cfg).unwrap();
    let fr = frames(&rec);
    let n = fr.len();
    let mut within = 0;
    for (i, (f, img, d)) in fr.iter().enumerate() {
        let l = push(&loc, &rec, f, img, d).unwrap();
        if i + 10 >= n && l.pose.distance(&f.truth.unwrap()) < 1.0 {
            within += 1;
        }
    }
    assert_eq!(within, 10, "the last 10 frames are not all within 1 m");
}
