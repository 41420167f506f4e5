//! The localizer end to end on recorded sessions with the shipped default
//! models (`models/`), through ONNX Runtime; and what bad input does to it.
//!
//! Needs ONNX Runtime (`tools/fetch-onnxruntime.sh`, or ORT_DYLIB_PATH).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use f3loc::recording::{Recording, RgbImage};
use f3loc::replay::{replay, ReplayOptions};
use f3loc::*;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn demo() -> PathBuf {
    root().join("tests/data/demo_small")
}

fn localizer() -> (Localizer, Recording) {
    let rec = Recording::open(demo()).unwrap();
    let loc = Localizer::from_map_file(rec.floorplan_path().unwrap(), LocalizerConfig::default())
        .unwrap();
    (loc, rec)
}

/// The recording's frames with their images and VIO deltas.
fn frames(rec: &Recording) -> Vec<(f3loc::recording::Frame, RgbImage, VioDelta)> {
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

fn push(
    loc: &Localizer,
    rec: &Recording,
    f: &f3loc::recording::Frame,
    img: &RgbImage,
    d: &VioDelta,
) -> Result<Location> {
    let view = ImageView::new(
        &img.data,
        img.width,
        img.height,
        img.width as usize * 3,
        PixelFormat::Rgb8,
    )?;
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

#[test]
fn localizes_the_demo_recording_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let opts = ReplayOptions {
        out: Some(dir.path().to_path_buf()),
        posterior_frames: vec![0, 50],
        ..Default::default()
    };
    let (s, frames) = replay(demo(), &opts, |_| {}).unwrap();
    println!("{}", serde_json::to_string_pretty(&s).unwrap());
    assert_eq!(s.frames, 200);
    assert!(
        s.keyframes > 20 && s.keyframes < 200,
        "{} keyframes",
        s.keyframes
    );
    assert_eq!(s.success_1m, Some(true), "{s:?}");
    assert!(s.rmse_last10_m.unwrap() < 0.5, "{s:?}");
    assert!(s.first_fix_frame.is_some());
    let last = &frames.last().unwrap().location;
    assert_eq!(last.state, TrackingState::Tracking, "{last:?}");
    // Every estimate stays on the floorplan.
    let map = Floorplan::from_yaml(demo().join("map/map.yaml"), &MemoryBudget::default()).unwrap();
    for f in &frames {
        assert!(map
            .world_to_cell(f.location.pose.x, f.location.pose.y)
            .is_some());
    }
    for name in [
        "estimates.csv",
        "estimates.jsonl",
        "trajectory.png",
        "posterior_0000.png",
    ] {
        assert!(dir.path().join(name).is_file(), "{name}");
    }
}

#[test]
fn frames_between_keyframes_are_predicted_without_an_update() {
    let (loc, rec) = localizer();
    let fr = frames(&rec);
    let mut keyframes = 0;
    for (f, img, d) in fr.iter().take(40) {
        let l = push(&loc, &rec, f, img, d).unwrap();
        if l.keyframe {
            keyframes += 1;
            assert!(l.times.inference_ms > 0.0);
        } else {
            assert_eq!(l.times.inference_ms, 0.0);
            assert!(l.ray_misfit_m.is_none());
        }
    }
    assert_eq!(loc.keyframes(), keyframes);
    assert!(keyframes > 3 && keyframes < 40, "{keyframes}");
}

fn assert_send_sync<T: Send + Sync>() {}

#[test]
fn one_thread_pushes_while_others_read() {
    assert_send_sync::<Localizer>();
    let (loc, rec) = localizer();
    let loc = Arc::new(loc);
    let fr = frames(&rec);
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let readers: Vec<_> = (0..3)
        .map(|_| {
            let (loc, stop) = (loc.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut seen = 0u64;
                let mut last = 0u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    if let Some(e) = loc.estimate() {
                        // Frames only move forward.
                        assert!(e.frame >= last);
                        last = e.frame;
                        assert!(e.pose.is_finite());
                        seen += 1;
                    }
                    std::thread::yield_now();
                }
                seen
            })
        })
        .collect();
    for (f, img, d) in fr.iter().take(60) {
        push(&loc, &rec, f, img, d).unwrap();
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for r in readers {
        assert!(r.join().unwrap() > 0);
    }
}

/// Runs the first `n` frames, then the bad frame `bad` (must be refused), then
/// the rest; the result must equal a run without the bad frame.
fn refused_and_harmless(
    n: usize,
    bad: impl Fn(
        &Localizer,
        &Recording,
        &[(f3loc::recording::Frame, RgbImage, VioDelta)],
    ) -> Result<Location>,
) {
    let (a, rec) = localizer();
    let (b, _) = localizer();
    let fr = frames(&rec);
    for (f, img, d) in &fr[..n] {
        push(&a, &rec, f, img, d).unwrap();
        push(&b, &rec, f, img, d).unwrap();
    }
    let before = b.estimate();
    let err = bad(&b, &rec, &fr[n..]);
    assert!(err.is_err(), "the bad frame was accepted: {err:?}");
    println!("refused: {}", err.unwrap_err());
    assert_eq!(b.estimate(), before, "a refused frame changed the estimate");
    for (f, img, d) in &fr[n..n + 30] {
        let la = push(&a, &rec, f, img, d).unwrap();
        let lb = push(&b, &rec, f, img, d).unwrap();
        assert_eq!(la.pose, lb.pose);
        assert_eq!(la.state, lb.state);
    }
}

fn frame_with<'a>(
    rec: &Recording,
    f: &f3loc::recording::Frame,
    view: ImageView<'a>,
    gravity: [f64; 3],
) -> CameraFrame<'a> {
    CameraFrame {
        timestamp_s: f.t,
        image: view,
        camera: rec.header().camera,
        gravity,
    }
}

#[test]
fn bad_input_nan_gravity() {
    refused_and_harmless(20, |loc, rec, rest| {
        let (f, img, d) = &rest[0];
        let view = ImageView::new(
            &img.data,
            img.width,
            img.height,
            img.width as usize * 3,
            PixelFormat::Rgb8,
        )?;
        loc.push_frame(&frame_with(rec, f, view, [f64::NAN, 9.8, 0.0]), d)
    });
}

#[test]
fn bad_input_zero_gravity() {
    refused_and_harmless(20, |loc, rec, rest| {
        let (f, img, d) = &rest[0];
        let view = ImageView::new(
            &img.data,
            img.width,
            img.height,
            img.width as usize * 3,
            PixelFormat::Rgb8,
        )?;
        loc.push_frame(&frame_with(rec, f, view, [0.0; 3]), d)
    });
}

#[test]
fn bad_input_vio_delta_of_100_m() {
    refused_and_harmless(20, |loc, rec, rest| {
        let (f, img, d) = &rest[0];
        let view = ImageView::new(
            &img.data,
            img.width,
            img.height,
            img.width as usize * 3,
            PixelFormat::Rgb8,
        )?;
        let far = VioDelta {
            translation: [100.0, 0.0, 0.0],
            ..*d
        };
        loc.push_frame(&frame_with(rec, f, view, f.gravity), &far)
    });
}

#[test]
fn bad_input_vio_delta_nan_and_non_unit_quaternion() {
    refused_and_harmless(20, |loc, rec, rest| {
        let (f, img, d) = &rest[0];
        let view = ImageView::new(
            &img.data,
            img.width,
            img.height,
            img.width as usize * 3,
            PixelFormat::Rgb8,
        )?;
        let nan = VioDelta {
            translation: [f64::NAN, 0.0, 0.0],
            ..*d
        };
        assert!(loc
            .push_frame(&frame_with(rec, f, view, f.gravity), &nan)
            .is_err());
        let q = VioDelta {
            rotation: [0.0, 0.0, 0.5, 0.5],
            ..*d
        };
        loc.push_frame(&frame_with(rec, f, view, f.gravity), &q)
    });
}

#[test]
fn bad_input_timestamp_going_backwards() {
    refused_and_harmless(20, |loc, rec, rest| {
        let (f, img, d) = &rest[0];
        let view = ImageView::new(
            &img.data,
            img.width,
            img.height,
            img.width as usize * 3,
            PixelFormat::Rgb8,
        )?;
        let mut fr = frame_with(rec, f, view, f.gravity);
        fr.timestamp_s -= 10.0;
        loc.push_frame(&fr, d)
    });
}

#[test]
fn bad_input_image_wrong_size_for_the_camera() {
    refused_and_harmless(20, |loc, rec, rest| {
        let (f, img, d) = &rest[0];
        // Half the width described as the full camera.
        let view = ImageView::new(
            &img.data,
            img.width / 2,
            img.height,
            img.width as usize * 3,
            PixelFormat::Rgb8,
        )?;
        loc.push_frame(&frame_with(rec, f, view, f.gravity), d)
    });
}

#[test]
fn bad_input_image_truncated_wrong_stride_zero_size() {
    let (_, rec) = localizer();
    let fr = frames(&rec);
    let img = &fr[0].1;
    let (w, h) = (img.width, img.height);
    assert!(ImageView::new(
        &img.data[..img.data.len() - 1],
        w,
        h,
        w as usize * 3,
        PixelFormat::Rgb8
    )
    .is_err());
    assert!(ImageView::new(&img.data, w, h, w as usize * 3 - 1, PixelFormat::Rgb8).is_err());
    assert!(ImageView::new(&img.data, w, h, w as usize * 4, PixelFormat::Rgb8).is_err());
    assert!(ImageView::new(&[], 0, 0, 0, PixelFormat::Rgba8).is_err());
    assert!(ImageView::new(&img.data, w, h, w as usize, PixelFormat::Nv21).is_ok());
}

#[test]
fn a_too_tilted_frame_keeps_its_motion_and_says_so() {
    let (loc, rec) = localizer();
    let fr = frames(&rec);
    for (f, img, d) in &fr[..10] {
        push(&loc, &rec, f, img, d).unwrap();
    }
    let (f, img, d) = &fr[10];
    let view = ImageView::new(
        &img.data,
        img.width,
        img.height,
        img.width as usize * 3,
        PixelFormat::Rgb8,
    )
    .unwrap();
    // Camera looking at the floor: gravity along the optical axis. The tracker
    // motion is still used; a keyframe at that time does no update.
    let mut fr10 = frame_with(&rec, f, view, [0.0, 3.0, 9.3]);
    fr10.timestamp_s += 5.0; // force a keyframe
    let l = loc.push_frame(&fr10, d).unwrap();
    assert!(l.keyframe);
    assert_eq!(l.reason, StateReason::TooTilted, "{l:?}");
    assert!(l.hint.contains("upright"));
    assert!(l.ray_misfit_m.is_none());
}

#[test]
fn pixel_formats_give_the_same_estimate() {
    // The same frames as RGB8 and as BGRA8 with a padded stride.
    let (a, rec) = localizer();
    let (b, _) = localizer();
    for (f, img, d) in frames(&rec).iter().take(15) {
        let la = push(&a, &rec, f, img, d).unwrap();
        let stride = img.width as usize * 4 + 64;
        let mut bgra = vec![0u8; stride * img.height as usize];
        for v in 0..img.height as usize {
            for u in 0..img.width as usize {
                let s = &img.data[(v * img.width as usize + u) * 3..][..3];
                bgra[v * stride + u * 4..][..4].copy_from_slice(&[s[2], s[1], s[0], 255]);
            }
        }
        let view =
            ImageView::new(&bgra, img.width, img.height, stride, PixelFormat::Bgra8).unwrap();
        let lb = b
            .push_frame(&frame_with(&rec, f, view, f.gravity), d)
            .unwrap();
        assert_eq!(la.pose, lb.pose);
    }
}

#[test]
fn bad_input_model_missing_not_onnx_or_wrong_shape() {
    let dir = tempfile::tempdir().unwrap();
    let map = demo().join("map/map.yaml");
    let cfg = |model: &Path| LocalizerConfig {
        model: model.to_path_buf(),
        ..Default::default()
    };
    // Missing manifest.
    let e = Localizer::from_map_file(&map, cfg(&dir.path().join("nope.json"))).unwrap_err();
    assert!(e.to_string().contains("nope.json"), "{e}");
    // A manifest whose ONNX file is missing, or not ONNX.
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root().join("models/mono.json")).unwrap())
            .unwrap();
    let m = dir.path().join("mono.json");
    std::fs::write(&m, manifest.to_string()).unwrap();
    let e = Localizer::from_map_file(&map, cfg(&m)).unwrap_err();
    assert!(e.to_string().contains("missing"), "{e}");
    std::fs::write(dir.path().join("mono.onnx"), b"this is not an ONNX model").unwrap();
    let e = Localizer::from_map_file(&map, cfg(&m)).unwrap_err();
    assert!(e.to_string().contains("not a loadable ONNX model"), "{e}");
    // The real network under a manifest that promises another input size.
    std::fs::copy(
        root().join("models/mono.onnx"),
        dir.path().join("mono.onnx"),
    )
    .unwrap();
    let mut wrong = manifest.clone();
    wrong["input"]["width"] = 200.into();
    std::fs::write(&m, wrong.to_string()).unwrap();
    let e = Localizer::from_map_file(&map, cfg(&m)).unwrap_err();
    assert!(e.to_string().contains("shape"), "{e}");
    println!("{e}");
}

#[test]
fn kidnapped_localizer_recovers() {
    // Converge on the demo walk, then teleport: continue with frames of a
    // different walk through the same floorplan, without telling the
    // localizer. It must notice and find the new place.
    let (loc, rec) = localizer();
    let fr = frames(&rec);
    for (f, img, d) in &fr[..120] {
        push(&loc, &rec, f, img, d).unwrap();
    }
    assert_eq!(loc.estimate().unwrap().state, TrackingState::Tracking);
    let other = Recording::open(root().join("tests/data/demo_small_kidnap")).unwrap();
    let of = frames(&other);
    let t0 = fr[119].0.t;
    let mut last = None;
    let mut lost_seen = false;
    for (i, (f, img, d)) in of.iter().enumerate() {
        let view = ImageView::new(
            &img.data,
            img.width,
            img.height,
            img.width as usize * 3,
            PixelFormat::Rgb8,
        )
        .unwrap();
        let fr = CameraFrame {
            timestamp_s: t0 + 0.1 * (i + 1) as f64,
            image: view,
            camera: other.header().camera,
            gravity: f.gravity,
        };
        let d = if i == 0 { VioDelta::IDENTITY } else { *d };
        let l = loc.push_frame(&fr, &d).unwrap();
        lost_seen |= l.state == TrackingState::Lost;
        last = Some((l, f.truth.unwrap()));
    }
    let (l, truth) = last.unwrap();
    println!(
        "after the kidnap: lost seen {lost_seen}, final {:?} error {:.2} m",
        l.state,
        l.pose.distance(&truth)
    );
    assert!(lost_seen);
    assert!(
        l.pose.distance(&truth) < 1.0,
        "error {:.2} m",
        l.pose.distance(&truth)
    );
}
