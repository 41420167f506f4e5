//! The recording reader: the input is `session.json`, a 0xFF byte,
//! `frames.jsonl`, a 0xFF byte, and the bytes of `frames/000000.jpg`. Opening,
//! iterating the frames and decoding their images must give values or errors,
//! never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut parts = data.splitn(3, |b| *b == 0xff);
    let session = parts.next().unwrap_or_default();
    let frames = parts.next().unwrap_or_default();
    let image = parts.next().unwrap_or_default();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("session.json"), session).unwrap();
    std::fs::write(dir.path().join("frames.jsonl"), frames).unwrap();
    std::fs::create_dir(dir.path().join("frames")).unwrap();
    std::fs::write(dir.path().join("frames/000000.jpg"), image).unwrap();
    if let Ok(rec) = f3loc::recording::Recording::open(dir.path()) {
        if let Ok(it) = rec.frames() {
            for f in it.take(64) {
                match f {
                    Ok(f) => {
                        assert!(f.t.is_finite());
                        let _ = rec.load_image(&f);
                    }
                    Err(_) => break,
                }
            }
        }
    }
});
