//! Helpers shared by f3loc's tests: where the repository's fixtures are,
//! reading the reference's `.npy` arrays, running a tool, replaying a
//! recording frame by frame.

use std::io::Write;
use std::path::{Path, PathBuf};

use f3loc::recording::{Frame, Recording, RgbImage};
use f3loc::{
    CameraFrame, Cell, Floorplan, Localizer, LocalizerConfig, Location, Pose2, Result, VioDelta,
};

/// The repository's root, where `tests/` (the fixtures), `models/` and
/// `target/` are.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .expect("the repository root")
}

/// `target/release`, asserting that `cargo build --release -p f3loc-ffi` has
/// put the shared and the static library there (the C, JNI, Kotlin and
/// bindings tests load them; `cargo test` does not build them).
pub fn lib_dir() -> PathBuf {
    let d = root().join("target/release");
    assert!(
        d.join("libf3loc.so").is_file() && d.join("libf3loc.a").is_file(),
        "target/release/libf3loc.so and libf3loc.a are missing: run tools/test.sh (it builds them first)"
    );
    d
}

/// The SONAME of the shared library on Linux (`crates/f3loc-ffi/build.rs`):
/// `libf3loc.so.0.MINOR` while the version is 0.x, `libf3loc.so.MAJOR` after.
pub fn soname() -> String {
    let (major, minor) = (
        env!("CARGO_PKG_VERSION_MAJOR"),
        env!("CARGO_PKG_VERSION_MINOR"),
    );
    if major == "0" {
        format!("libf3loc.so.0.{minor}")
    } else {
        format!("libf3loc.so.{major}")
    }
}

/// A directory in `dir` holding `libf3loc.so` and its SONAME as links to
/// `target/release/libf3loc.so`: what a program linked with `-lf3loc` needs
/// at run time (an install tree's `lib/` has the same two names).
pub fn shared_lib_dir(dir: &Path) -> PathBuf {
    let lib = lib_dir().join("libf3loc.so");
    let d = dir.join("lib");
    std::fs::create_dir_all(&d).unwrap();
    for name in ["libf3loc.so".to_string(), soname()] {
        let link = d.join(name);
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&lib, &link).unwrap();
    }
    d
}

/// Runs `cmd` with the checkout's models and ONNX Runtime
/// (`F3LOC_MODEL_DIR`, `ORT_DYLIB_PATH`: each unless the command sets or
/// removes it itself) and prints its output: (exit code, −1 for a signal;
/// stdout then stderr).
pub fn run(cmd: &mut std::process::Command) -> (i32, String) {
    let has = |cmd: &std::process::Command, key: &str| cmd.get_envs().any(|(k, _)| k == key);
    if !has(cmd, "F3LOC_MODEL_DIR") {
        cmd.env("F3LOC_MODEL_DIR", root().join("models"));
    }
    if !has(cmd, "ORT_DYLIB_PATH") {
        cmd.env(
            "ORT_DYLIB_PATH",
            root().join("target/onnxruntime/libonnxruntime.so"),
        );
    }
    let o = cmd
        .output()
        .unwrap_or_else(|e| panic!("{:?}: {e}", cmd.get_program()));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    println!("{text}");
    (o.status.code().unwrap_or(-1), text)
}

/// Reads a NumPy `.npy` file of float32 or float64 values: (shape, values as f64).
pub fn read_npy(path: &Path) -> (Vec<u64>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    let data = match npy.dtype() {
        npyz::DType::Plain(t) if t.size_field() == 4 => npy
            .into_vec::<f32>()
            .unwrap()
            .into_iter()
            .map(|v| v as f64)
            .collect(),
        _ => npy.into_vec::<f64>().unwrap(),
    };
    (shape, data)
}

/// Whether this is a CI run (`CI` set to anything but `false` or empty):
/// there a test whose tool is missing fails instead of saying it is skipped.
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false" && v != "0")
}

/// A test that needs `tool` and cannot find it: fails under CI, otherwise
/// prints that it is skipped. Returns (so the test can `return`) only outside CI.
pub fn missing_tool(test: &str, tool: &str) {
    assert!(
        !in_ci(),
        "{test}: {tool} is missing, and with CI set a test whose tool is missing fails"
    );
    eprintln!("{test}: skipped ({tool} missing; with CI=true this fails)");
}

/// Writes the raw frame file `tests/c/frames.h` (and the Kotlin test) reads, from `frames` frames of a recording.
pub fn write_frames(rec_dir: &Path, frames: usize, out: &Path) {
    let rec = Recording::open(rec_dir).unwrap();
    let k = rec.header().camera;
    let all: Vec<_> = rec
        .frames()
        .unwrap()
        .take(frames)
        .map(|f| f.unwrap())
        .collect();
    let mut w = std::io::BufWriter::new(std::fs::File::create(out).unwrap());
    w.write_all(b"F3LF").unwrap();
    for v in [all.len() as u32, k.width, k.height] {
        w.write_all(&v.to_le_bytes()).unwrap();
    }
    for v in [k.fx, k.fy, k.cx, k.cy] {
        w.write_all(&v.to_le_bytes()).unwrap();
    }
    let mut prev = None;
    for f in &all {
        let d = prev
            .map(|p| VioDelta::between(&p, &f.vio))
            .unwrap_or(VioDelta::IDENTITY);
        prev = Some(f.vio);
        let truth = f.truth.map(|t| [t.x, t.y, t.yaw]).unwrap_or([f64::NAN; 3]);
        let vals = [&[f.t][..], &f.gravity, &d.translation, &d.rotation, &truth].concat();
        for v in vals {
            w.write_all(&v.to_le_bytes()).unwrap();
        }
        w.write_all(&rec.load_image(f).unwrap().data).unwrap();
    }
}

/// The recording's frames with their images and VIO deltas.
pub fn recorded_frames(rec: &Recording) -> Vec<(Frame, RgbImage, VioDelta)> {
    let mut prev = None;
    rec.frames()
        .unwrap()
        .map(|f| {
            let f = f.unwrap();
            let img = rec.load_image(&f).unwrap();
            let d = prev
                .map(|p| VioDelta::between(&p, &f.vio))
                .unwrap_or(VioDelta::IDENTITY);
            prev = Some(f.vio);
            (f, img, d)
        })
        .collect()
}

pub fn push_recorded(
    loc: &Localizer,
    rec: &Recording,
    f: &Frame,
    img: &RgbImage,
    d: &VioDelta,
) -> Result<Location> {
    let view = img.view()?;
    loc.push_frame(
        &CameraFrame {
            timestamp_s: f.t,
            image: view,
            camera: rec.header().camera,
            gravity: f.gravity,
        },
        d,
    )
}

/// Asserts that `r` is refused as an [`f3loc::Error::InvalidArgument`] naming
/// the argument `name` (as documented); returns the message.
#[track_caller]
pub fn assert_invalid<T: std::fmt::Debug>(r: Result<T>, name: &str) -> String {
    match r {
        Err(f3loc::Error::InvalidArgument { name: got, message }) => {
            assert_eq!(got, name, "refused, but naming `{got}`: {message}");
            message
        }
        other => panic!("expected InvalidArgument naming `{name}`, got {other:?}"),
    }
}

/// The rays of a camera at (`x`, `y`) facing `yaw` on `map`, cast on its cells.
pub fn cast_fan(map: &Floorplan, x: f64, y: f64, yaw: f64) -> Vec<f32> {
    let fan = LocalizerConfig::default().rays;
    (0..fan.count)
        .map(|k| {
            let a = yaw - fan.angle(k);
            let mut d = 0.0;
            while d < 10.0 {
                match map.world_to_cell(x + d * a.cos(), y + d * a.sin()) {
                    Some((r, c)) if map.cell(r, c) == Cell::Free => d += 0.01,
                    _ => break,
                }
            }
            d as f32
        })
        .collect()
}

/// A 160 × 120 m floor (too large for one dense belief at 0.1 m): rooms of
/// irregular sizes off a corridor along y = 60 m, each with a door.
pub fn large_floor() -> Floorplan {
    let (w, h, res) = (1600usize, 1200usize, 0.1);
    let mut cells = vec![Cell::Free; w * h];
    let mut wall = |c0: usize, r0: usize, c1: usize, r1: usize| {
        for r in r0..r1 {
            for c in c0..c1 {
                cells[r * w + c] = Cell::Occupied;
            }
        }
    };
    // The outline.
    wall(0, 0, w, 2);
    wall(0, h - 2, w, h);
    wall(0, 0, 2, h);
    wall(w - 2, 0, w, h);
    // The corridor's walls (rows 580 and 620, 4 m apart), doors cut below.
    wall(0, 578, w, 582);
    wall(0, 618, w, 622);
    // Room walls across, at irregular spacing, and doors into the corridor.
    let mut x = 2usize;
    let mut k = 0usize;
    while x < w - 60 {
        let width = 50 + (k * 37) % 70; // 5–12 m rooms
        x += width;
        if x >= w - 2 {
            break;
        }
        wall(x, 2, x + 3, 578);
        wall(x + 20, 622, x + 23, h - 2);
        k += 1;
    }
    let mut cells_out = cells;
    // Doors: 1 m gaps in the corridor walls, one per room, at irregular places.
    let mut x = 2usize;
    let mut k = 0usize;
    while x < w - 60 {
        let width = 50 + (k * 37) % 70;
        let d = x + 10 + (k * 13) % (width - 20);
        for r in 578..582 {
            for c in d..d + 10 {
                cells_out[r * w + c] = Cell::Free;
            }
        }
        for r in 618..622 {
            for c in d + 25..d + 35 {
                if c < w - 2 {
                    cells_out[r * w + c] = Cell::Free;
                }
            }
        }
        x += width;
        k += 1;
    }
    Floorplan::from_cells("large", w, h, res, Pose2::new(0.0, 0.0, 0.0), cells_out).unwrap()
}
