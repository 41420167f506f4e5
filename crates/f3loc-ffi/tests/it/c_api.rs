//! C and C++ programs (`tests/c/`) localize a recorded session through
//! `include/f3loc.h`, linked against the shared and the static library, built
//! with `-Wall -Werror`; the C program also runs under valgrind (no errors, no
//! definite leaks).
//!
//! Needs `cargo build --release -p f3loc-ffi --features jni` first (cargo
//! test does not build the cdylib and staticlib: tools/test.sh does) and ONNX Runtime (`tools/fetch-onnxruntime.sh`).

use std::path::{Path, PathBuf};
use std::process::Command;

use f3loc_testkit::{lib_dir, root, run, shared_lib_dir, write_frames};

fn compile(compiler: &str, src: &str, out: &Path, link: &[&str], extra: &[&str]) {
    let mut c = Command::new(compiler);
    c.args(["-Wall", "-Wextra", "-Werror", "-O1", "-g"])
        .args(extra)
        .arg("-I")
        .arg(root().join("include"))
        .arg("-I")
        .arg(root().join("tests/c"))
        .arg(root().join("tests/c").join(src))
        .arg("-o")
        .arg(out)
        .args(link)
        .arg("-lm");
    let o = c.output().unwrap();
    assert!(
        o.status.success(),
        "{compiler} {src}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn map() -> PathBuf {
    root().join("tests/data/demo_small/map/map.yaml")
}

#[test]
fn c_program_localizes_through_the_shared_library() {
    let dir = tempfile::tempdir().unwrap();
    let lib = shared_lib_dir(dir.path());
    let frames = dir.path().join("frames.bin");
    write_frames(&root().join("tests/data/demo_small"), 200, &frames);
    let exe = dir.path().join("localize");
    let rpath = format!("-Wl,-rpath,{}", lib.display());
    let l = format!("-L{}", lib.display());
    compile(
        "gcc",
        "localize.c",
        &exe,
        &[&l, &rpath, "-lf3loc"],
        &["-std=c99"],
    );
    let rec_dir = dir.path().join("recorded");
    let (code, text) = run(Command::new(&exe)
        .env("F3LOC_RECORD_DIR", &rec_dir)
        .arg(map())
        .arg(&frames)
        .arg("3"));
    assert_eq!(code, 0, "{text}");
    // What the program recorded reads back as a recording: its 20 frames,
    // the images as pushed (PNG, lossless).
    let rec = sdk::recording::Recording::open(&rec_dir).unwrap();
    let demo = sdk::recording::Recording::open(root().join("tests/data/demo_small")).unwrap();
    assert_eq!(rec.header().camera, demo.header().camera);
    let got: Vec<_> = rec.frames().unwrap().map(|f| f.unwrap()).collect();
    let want: Vec<_> = demo
        .frames()
        .unwrap()
        .take(20)
        .map(|f| f.unwrap())
        .collect();
    assert_eq!(got.len(), 20);
    for (g, w) in got.iter().zip(&want) {
        assert_eq!((g.t, g.gravity), (w.t, w.gravity));
        assert_eq!(
            rec.load_image(g).unwrap(),
            demo.load_image(w).unwrap(),
            "frame {}",
            g.index
        );
    }
}

#[test]
fn c_and_cpp_programs_localize_through_the_static_library() {
    let lib = lib_dir();
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames.bin");
    write_frames(&root().join("tests/data/demo_small"), 200, &frames);
    let a = lib.join("libf3loc.a");
    let a = a.to_str().unwrap();
    let exe = dir.path().join("localize_static");
    compile(
        "gcc",
        "localize.c",
        &exe,
        &[a, "-lpthread", "-ldl"],
        &["-std=c99"],
    );
    // With F3LOC_TEST_IMDF the program also imports the IMDF test venue.
    let (code, text) = run(Command::new(&exe)
        .env(
            "F3LOC_TEST_IMDF",
            root().join("tests/data/imdf/two_levels.zip"),
        )
        .arg(map())
        .arg(&frames));
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("imported 2 levels"), "{text}");
    let exe = dir.path().join("localize_cpp");
    compile(
        "g++",
        "localize.cpp",
        &exe,
        &[a, "-lpthread", "-ldl"],
        &["-std=c++17"],
    );
    let (code, text) = run(Command::new(&exe).arg(map()).arg(&frames));
    assert_eq!(code, 0, "{text}");
}

#[test]
fn c_program_is_clean_under_valgrind() {
    if Command::new("valgrind").arg("--version").output().is_err() {
        f3loc_testkit::missing_tool("c_program_is_clean_under_valgrind", "valgrind");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let lib = shared_lib_dir(dir.path());
    let frames = dir.path().join("frames.bin");
    // A short stretch: under valgrind each frame takes about 35 s here
    // (ONNX Runtime's kernels, for both localizers), against 10 ms natively.
    // The multi-view model first runs at the sixth frame; 8 leave a margin.
    write_frames(&root().join("tests/data/demo_small"), 8, &frames);
    let exe = dir.path().join("localize");
    let rpath = format!("-Wl,-rpath,{}", lib.display());
    let l = format!("-L{}", lib.display());
    compile(
        "gcc",
        "localize.c",
        &exe,
        &[&l, &rpath, "-lf3loc"],
        &["-std=c99"],
    );
    let (code, text) = run(Command::new("valgrind")
        .args([
            "--error-exitcode=99",
            "--leak-check=full",
            "--errors-for-leak-kinds=definite",
            "--show-leak-kinds=definite",
        ])
        .arg(format!(
            "--suppressions={}",
            root().join("tests/c/valgrind.supp").display()
        ))
        .arg(&exe)
        .arg(map())
        .arg(&frames)
        .arg("0")
        // A DESDF cache: the first localizer casts the DESDF and writes it,
        // the later ones read it back, so the cache's write and read paths
        // run under valgrind too.
        .arg(dir.path().join("map.f3desdf")));
    // 0 or 2 (too few frames to converge); 99 would be a memory error or leak.
    assert!(code == 0 || code == 2, "valgrind: exit {code}\n{text}");
    assert!(
        text.contains("definitely lost: 0 bytes") || text.contains("no leaks are possible"),
        "{text}"
    );
    assert!(text.contains("ERROR SUMMARY: 0 errors"), "{text}");
}

/// Creates and destroys localizers through the C ABI, then localizes a few
/// frames, in a C program built with AddressSanitizer / LeakSanitizer: any
/// leak, overflow or use after free fails it. `F3LOC_ASAN_LOOPS` sets the
/// create/destroy count (default 20; the README's figure is for 1 000).
#[test]
fn c_program_is_clean_under_address_sanitizer() {
    let probe = Command::new("gcc")
        .args(["-fsanitize=address", "-x", "c", "-", "-o", "/dev/null"])
        .stdin(std::process::Stdio::piped())
        .spawn()
        .and_then(|mut c| {
            use std::io::Write;
            c.stdin
                .take()
                .unwrap()
                .write_all(b"int main(void){return 0;}")?;
            c.wait()
        });
    if !probe.is_ok_and(|s| s.success()) {
        f3loc_testkit::missing_tool(
            "c_program_is_clean_under_address_sanitizer",
            "gcc's AddressSanitizer (libasan)",
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let lib = shared_lib_dir(dir.path());
    let frames = dir.path().join("frames.bin");
    write_frames(&root().join("tests/data/demo_small"), 12, &frames);
    let exe = dir.path().join("localize_asan");
    let rpath = format!("-Wl,-rpath,{}", lib.display());
    let l = format!("-L{}", lib.display());
    compile(
        "gcc",
        "localize.c",
        &exe,
        &[&l, &rpath, "-lf3loc"],
        &[
            "-std=c99",
            "-fsanitize=address",
            "-fno-omit-frame-pointer",
            "-g",
        ],
    );
    let loops = std::env::var("F3LOC_ASAN_LOOPS").unwrap_or_else(|_| "20".into());
    let t = std::time::Instant::now();
    let (code, text) = run(Command::new(&exe)
        .env("ASAN_OPTIONS", "detect_leaks=1:exitcode=99")
        .arg(map())
        .arg(&frames)
        .arg(&loops)
        .arg(dir.path().join("map.f3desdf")));
    println!(
        "{loops} create/destroy loops under ASan in {:?}",
        t.elapsed()
    );
    // 0 or 2 (too few frames to converge); 99 is a sanitizer report.
    assert!(code == 0 || code == 2, "ASan: exit {code}\n{text}");
    assert!(!text.contains("ERROR: LeakSanitizer"), "{text}");
    assert!(!text.contains("ERROR: AddressSanitizer"), "{text}");
}
