//! The JNI camera path on the host JVM: `tests/jni/LocalizeJni.java` feeds an
//! NV21 recording through `org.f3loc.CameraPath` with Android-style planes
//! (direct ByteBuffers, pixel stride 2) and must localize. `CameraPath`
//! loads `libonnxruntime.so` and `libf3loc.so` itself from
//! `java.library.path`, as `System.loadLibrary` does on Android, and the
//! localizer finds ONNX Runtime by its bare name among the loaded libraries
//! (no `ORT_DYLIB_PATH`, nothing beside `libf3loc.so`).
//! `tests/jni/LocalizeJniDepth.java` adds `DEPTH16` depth planes
//! (`pushYuv420WithDepth`) and is compared with the Rust API bit for bit.
//!
//! Needs javac/java, `cargo build --release` and ONNX Runtime.

use std::io::Write;
use std::process::Command;

use f3loc_testkit::{lib_dir, root, run};
use sdk::recording::Recording;
use sdk::VioDelta;

#[test]
fn jni_camera_path_localizes_nv21_planes() {
    if Command::new("javac").arg("-version").output().is_err() {
        f3loc_testkit::missing_tool("jni", "javac (a JDK)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // The recording as NV21 (full-range BT.601).
    let rec = Recording::open(root().join("tests/data/demo_small")).unwrap();
    let k = rec.header().camera;
    let frames: Vec<_> = rec.frames().unwrap().map(|f| f.unwrap()).collect();
    let path = dir.path().join("frames_nv21.bin");
    let mut w = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    w.write_all(b"F3LN").unwrap();
    for v in [frames.len() as u32, k.width, k.height] {
        w.write_all(&v.to_le_bytes()).unwrap();
    }
    for v in [k.fx, k.fy, k.cx, k.cy] {
        w.write_all(&v.to_le_bytes()).unwrap();
    }
    let mut prev = None;
    for f in &frames {
        let d = prev
            .map(|p| VioDelta::between(&p, &f.vio))
            .unwrap_or(VioDelta::IDENTITY);
        prev = Some(f.vio);
        let t = f.truth.unwrap();
        for v in [
            &[f.t][..],
            &f.gravity,
            &d.translation,
            &d.rotation,
            &[t.x, t.y, t.yaw],
        ]
        .concat()
        {
            w.write_all(&v.to_le_bytes()).unwrap();
        }
        let (y, vu) = nv21(&rec.load_image(f).unwrap());
        w.write_all(&y).unwrap();
        w.write_all(&vu).unwrap();
    }
    drop(w);
    let classes = javac(dir.path(), "LocalizeJni");
    let (code, text) = java(
        &classes,
        "LocalizeJni",
        &[
            std::path::Path::new("unused"),
            &root().join("tests/data/demo_small/map/map.yaml"),
            &path,
        ],
    );
    assert_eq!(code, 0, "{text}");
}

/// An RGB image as NV21 planes (full-range BT.601): Y, then V and U
/// interleaved at half resolution.
fn nv21(img: &sdk::recording::RgbImage) -> (Vec<u8>, Vec<u8>) {
    let (iw, ih) = (img.width as usize, img.height as usize);
    let px = |u: usize, v: usize| {
        let p = &img.data[(v * iw + u) * 3..][..3];
        (p[0] as f64, p[1] as f64, p[2] as f64)
    };
    let mut y = vec![0u8; iw * ih];
    for v in 0..ih {
        for u in 0..iw {
            let (r, g, b) = px(u, v);
            y[v * iw + u] = (0.299 * r + 0.587 * g + 0.114 * b)
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
    let mut vu = vec![0u8; iw * ih / 2];
    for v in 0..ih / 2 {
        for u in 0..iw / 2 {
            let (r, g, b) = px(2 * u, 2 * v);
            let cb = 128.0 - 0.168_736 * r - 0.331_264 * g + 0.5 * b;
            let cr = 128.0 + 0.5 * r - 0.418_688 * g - 0.081_312 * b;
            vu[v * iw + 2 * u] = cr.round().clamp(0.0, 255.0) as u8;
            vu[v * iw + 2 * u + 1] = cb.round().clamp(0.0, 255.0) as u8;
        }
    }
    (y, vu)
}

/// Compiles `CameraPath.java` and the test program `tests/jni/NAME.java`
/// into `dir/classes`.
fn javac(dir: &std::path::Path, name: &str) -> std::path::PathBuf {
    let classes = dir.join("classes");
    let o = Command::new("javac")
        .arg("-d")
        .arg(&classes)
        .arg(root().join("android/f3loc/src/main/java/org/f3loc/CameraPath.java"))
        .arg(root().join(format!("tests/jni/{name}.java")))
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "javac: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    classes
}

/// `java` with `CameraPath`'s libraries on `java.library.path` (ONNX
/// Runtime found by its bare name, no `ORT_DYLIB_PATH`).
fn java(classes: &std::path::Path, main: &str, args: &[&std::path::Path]) -> (i32, String) {
    assert!(
        !lib_dir().join("libonnxruntime.so").exists(),
        "ONNX Runtime beside libf3loc.so would hide the bare-name lookup"
    );
    let path_dirs = format!(
        "{}:{}",
        lib_dir().display(),
        root().join("target/onnxruntime").display()
    );
    run(Command::new("java")
        .env_remove("ORT_DYLIB_PATH")
        .arg(format!("-Djava.library.path={path_dirs}"))
        .arg("-cp")
        .arg(classes)
        .arg(main)
        .args(args))
}

/// `CameraPath.pushYuv420WithDepth` reads ARCore-style `DEPTH16` planes in
/// place (rows padded past the image; one plane at an odd address, read
/// through the copy) and gives, bit for bit, the estimates of
/// `Localizer::push_frame_with_depth` on the same planes: the real office
/// excerpt's photographs as NV21 with its HoloLens depth images. Bad depth
/// images (a heap buffer, an odd stride, too few rows, half a second old)
/// are refused naming `depth` and change nothing. From frame 20 on
/// `pushYuv420WithRawDepth` reads a padded `Y8` confidence plane with them,
/// as `DepthImage::with_confidence` does; three bad planes are refused
/// naming `depth.confidence`.
#[test]
fn jni_camera_path_takes_depth_planes_in_place() {
    if Command::new("javac").arg("-version").output().is_err() {
        f3loc_testkit::missing_tool("jni", "javac (a JDK)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let rec = Recording::open(root().join("tests/data/hololens_office")).unwrap();
    let k = rec.header().camera;
    let dk = rec.header().depth.as_ref().unwrap().camera;
    let frames: Vec<_> = rec.frames().unwrap().map(|f| f.unwrap()).collect();
    let map = rec.floorplan_path().unwrap();
    let path = dir.path().join("frames.bin");
    let mut w = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    w.write_all(b"F3LD").unwrap();
    for v in [frames.len() as u32, k.width, k.height] {
        w.write_all(&v.to_le_bytes()).unwrap();
    }
    for v in [k.fx, k.fy, k.cx, k.cy] {
        w.write_all(&v.to_le_bytes()).unwrap();
    }
    for v in [dk.width, dk.height] {
        w.write_all(&v.to_le_bytes()).unwrap();
    }
    for v in [dk.fx, dk.fy, dk.cx, dk.cy] {
        w.write_all(&v.to_le_bytes()).unwrap();
    }
    let mut cfg = sdk::LocalizerConfig::default();
    cfg.runtime.intra_threads = 1;
    let rust = sdk::Localizer::from_map_file(&map, cfg.clone()).unwrap();
    let alone = sdk::Localizer::from_map_file(&map, cfg).unwrap();
    let (mut last_alone, mut last_fused) = (None, None);
    let mut expected = Vec::new();
    let mut prev = None;
    for f in &frames {
        let d = prev
            .map(|p| VioDelta::between(&p, &f.vio))
            .unwrap_or(VioDelta::IDENTITY);
        prev = Some(f.vio);
        for v in [&[f.t][..], &f.gravity, &d.translation, &d.rotation].concat() {
            w.write_all(&v.to_le_bytes()).unwrap();
        }
        let img = rec.load_image(f).unwrap();
        let (y, vu) = nv21(&img);
        w.write_all(&y).unwrap();
        w.write_all(&vu).unwrap();
        let depth = rec.load_depth(f).unwrap().expect("a depth image per frame");
        let mm: Vec<u16> = depth
            .metres
            .iter()
            .map(|m| {
                if m.is_finite() {
                    (m * 1000.0).round() as u16
                } else {
                    0
                }
            })
            .collect();
        for v in &mm {
            w.write_all(&v.to_le_bytes()).unwrap();
        }
        let view = sdk::ImageView::yuv420(
            &y,
            img.width as usize,
            &vu[1..],
            &vu[..vu.len() - 1],
            img.width as usize,
            2,
            img.width,
            img.height,
            sdk::PixelFormat::Nv21,
        )
        .unwrap();
        let frame = sdk::CameraFrame {
            timestamp_s: f.t,
            image: view,
            camera: k,
            gravity: f.gravity,
        };
        // From frame 20 on, with the Java program's confidence plane.
        let conf: Vec<u8> = (0..dk.height as usize)
            .flat_map(|r| (0..dk.width as usize).map(move |c| ((7 * r + 3 * c) % 256) as u8))
            .collect();
        let mut image = sdk::DepthImage::millimetres(&mm, dk.width, dk.height).unwrap();
        if expected.len() >= 20 {
            image = image.with_confidence(&conf, dk.width as usize, 64).unwrap();
        }
        let depth = sdk::DepthFrame {
            timestamp_s: f.t,
            depth: image,
            camera: dk,
            gravity: f.gravity,
            camera_height_m: None,
        };
        let l = rust.push_frame_with_depth(&frame, &depth, &d).unwrap();
        last_fused = Some((l.pose.x, l.pose.y));
        last_alone = Some(
            alone
                .push_frame(&frame, &d)
                .map(|a| (a.pose.x, a.pose.y))
                .unwrap(),
        );
        expected.push(format!(
            "E {} {:x} {:x} {:x} {}",
            expected.len(),
            l.pose.x.to_bits(),
            l.pose.y.to_bits(),
            l.pose.yaw.to_bits(),
            l.keyframe as u8
        ));
    }
    drop(w);
    let classes = javac(dir.path(), "LocalizeJniDepth");
    let (code, text) = java(&classes, "LocalizeJniDepth", &[&map, &path]);
    assert_eq!(code, 0, "{text}");
    let got: Vec<&str> = text.lines().filter(|l| l.starts_with("E ")).collect();
    assert_eq!(got, expected, "{text}");
    assert_eq!(text.matches("refused as expected").count(), 7, "{text}");
    // The depth images counted: the photographs alone end elsewhere.
    assert_ne!(last_alone, last_fused);
}
