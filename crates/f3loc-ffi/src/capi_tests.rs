//! The C ABI called from Rust: what a C program that passes a value outside an
//! enum, an old or a short config struct, or reads errors from two threads
//! gets (the C programs themselves are in tests/c, run by tests/it/c_api.rs).

use std::ffi::{CStr, CString};
use std::path::PathBuf;

use f3loc_testkit::recorded_frames as frames;
use sdk::recording::Recording;

use super::*;

fn demo() -> PathBuf {
    f3loc_testkit::root().join("tests/data/demo_small")
}

fn map() -> CString {
    let rec = Recording::open(demo()).unwrap();
    CString::new(rec.floorplan_path().unwrap().to_str().unwrap()).unwrap()
}

/// This thread's last error message.
fn last_error() -> String {
    // SAFETY: f3loc_last_error returns a NUL-terminated string that lives
    // until this thread's next failing call.
    unsafe { CStr::from_ptr(f3loc_last_error()) }
        .to_string_lossy()
        .into_owned()
}

/// The defaults as a C caller gets them.
fn default_config() -> F3locConfig {
    let mut config = std::mem::MaybeUninit::<F3locConfig>::zeroed();
    // SAFETY: `config` is writable for size_of::<F3locConfig>() bytes.
    let s =
        unsafe { f3loc_config_default(config.as_mut_ptr(), std::mem::size_of::<F3locConfig>()) };
    assert_eq!(s, F3locStatus::Ok);
    // SAFETY: f3loc_config_default filled every byte of it.
    unsafe { config.assume_init() }
}

/// A localizer for the demo map with `config`, or the failure.
fn create(config: *const F3locConfig) -> Result<*mut F3locLocalizer, (F3locStatus, String)> {
    let map = map();
    let mut h: *mut F3locLocalizer = std::ptr::null_mut();
    // SAFETY: `map` is NUL-terminated, `config` NULL or filled by
    // f3loc_config_default, `h` writable.
    let s = unsafe { f3loc_localizer_create(map.as_ptr(), config, &mut h) };
    if s == F3locStatus::Ok {
        Ok(h)
    } else {
        assert!(h.is_null());
        Err((s, last_error()))
    }
}

fn destroy(h: *mut F3locLocalizer) {
    // SAFETY: `h` came from f3loc_localizer_create and is not used again.
    unsafe { f3loc_localizer_destroy(h) };
}

#[test]
fn bad_input_unsupported_pixel_format_through_the_c_abi() {
    let rec = Recording::open(demo()).unwrap();
    let fr = frames(&rec);
    let push = |h: *mut F3locLocalizer, k: usize, format: u32| {
        let (f, img, d) = &fr[k];
        let c = rec.header().camera;
        let image = F3locImage {
            data: img.data.as_ptr(),
            data_len: img.data.len(),
            width: img.width,
            height: img.height,
            stride: img.width as usize * 3,
            format,
            chroma: std::ptr::null(),
            chroma_len: 0,
            chroma_stride: 0,
        };
        let k = F3locIntrinsics {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
        };
        let m = F3locVioDelta {
            translation: d.translation,
            rotation: d.rotation,
        };
        let mut est = std::mem::MaybeUninit::<F3locEstimate>::zeroed();
        // SAFETY: every pointer is valid for what the call reads or writes.
        let s = unsafe {
            f3loc_localizer_push_frame(h, f.t, &image, &k, f.gravity.as_ptr(), &m, est.as_mut_ptr())
        };
        // SAFETY: zeroed is a valid F3locEstimate (state and reason 0).
        (s, unsafe { est.assume_init() })
    };
    let h = create(std::ptr::null()).unwrap();
    for k in 0..10 {
        assert_eq!(push(h, k, 1).0, F3locStatus::Ok);
    }
    let (s, _) = push(h, 10, 99);
    assert_eq!(s, F3locStatus::InvalidArgument);
    assert!(last_error().contains("image.format"), "{}", last_error());
    // The handle's accessor reads the same per-thread message.
    // SAFETY: a NUL-terminated string, valid until the next failure here.
    let via_handle = unsafe { CStr::from_ptr(f3loc_localizer_last_error(h)) };
    assert_eq!(via_handle.to_string_lossy(), last_error());
    let (s, e) = push(h, 10, 1);
    assert_eq!(s, F3locStatus::Ok);
    assert_eq!(e.frame, 10);
    // An out-of-range reason gives an empty hint, not undefined behaviour.
    // SAFETY: static NUL-terminated strings.
    let hint = unsafe { CStr::from_ptr(f3loc_reason_hint(1000)) };
    assert_eq!(hint.to_bytes(), b"");
    destroy(h);
}

#[test]
fn bad_input_door_model_through_the_c_abi() {
    let mut config = default_config();
    assert_eq!(config.door_model, DoorHandling::BestOf as u32);
    assert_eq!(config.struct_size, std::mem::size_of::<F3locConfig>());
    for (model, p, ok) in [
        (7u32, 0.5, false),
        (2, 1.5, false),
        (2, 0.3, true),
        (1, 0.0, true),
    ] {
        config.door_model = model;
        config.door_prior_closed = p;
        match create(&config) {
            Ok(h) => {
                assert!(ok, "{model} {p}");
                destroy(h);
            }
            Err((s, msg)) => {
                assert!(!ok, "{model} {p}: {msg}");
                assert_eq!(s, F3locStatus::InvalidArgument, "{model} {p}");
                assert!(msg.contains("door"), "{msg}");
            }
        }
    }
}

#[test]
fn config_struct_size_lets_old_and_new_callers_in_and_refuses_short_ones() {
    let size = std::mem::size_of::<F3locConfig>();
    // A caller built against a newer header: a larger struct whose tail the
    // library does not know; it fills its own fields and leaves the tail.
    let mut aligned = vec![0u64; (size + 16).div_ceil(8)];
    let p = aligned.as_mut_ptr().cast::<F3locConfig>();
    // SAFETY: `aligned` is 8-aligned and writable for at least size + 16 bytes.
    let s = unsafe { f3loc_config_default(p, size + 16) };
    assert_eq!(s, F3locStatus::Ok);
    // SAFETY: the first `size` bytes are an F3locConfig now.
    let c = unsafe { *p };
    assert_eq!(c.struct_size, size + 16);
    assert_eq!(c.threads, default_config().threads);
    // The tail is the caller's: untouched.
    // SAFETY: `aligned` holds at least size + 16 bytes.
    let tail = unsafe { std::slice::from_raw_parts(p.cast::<u8>().add(size), 16) };
    assert!(tail.iter().all(|b| *b == 0));
    // Such a config creates a localizer (the unknown tail is ignored).
    let h = create(p).unwrap();
    destroy(h);
    // A caller built against the first version of the header: its struct
    // ends at `scans_only`; whatever follows in its memory is not read (here
    // garbage where version 2 has the cache directory and the callback).
    let mut old = vec![0xffu64; size.div_ceil(8)];
    let p = old.as_mut_ptr().cast::<F3locConfig>();
    // SAFETY: `old` is 8-aligned and writable for `size` bytes, more than asked.
    let status = unsafe { f3loc_config_default(p, CONFIG_V1_SIZE) };
    assert_eq!(status, F3locStatus::Ok);
    // SAFETY: `old` holds `size` readable bytes; only the first
    // CONFIG_V1_SIZE are the caller's struct.
    let s = unsafe { settings_of(p) }.unwrap();
    assert!(s.desdf_cache_dir.is_none() && s.desdf_progress.is_none());
    assert_eq!(s.large_floor, Settings::default().large_floor);
    let h = create(p).unwrap();
    destroy(h);
    // One built against version 2 (up to the progress callback): the
    // large-floor policy is the default, whatever follows.
    let v2 = std::mem::offset_of!(F3locConfig, large_floor_enabled);
    let mut old = vec![0xffu64; size.div_ceil(8)];
    let p = old.as_mut_ptr().cast::<F3locConfig>();
    // SAFETY: `old` is 8-aligned and writable for `size` bytes, more than asked.
    assert_eq!(unsafe { f3loc_config_default(p, v2) }, F3locStatus::Ok);
    // SAFETY: as above; only the first `v2` bytes are the caller's.
    let s = unsafe { settings_of(p) }.unwrap();
    assert!(s.large_floor.is_some());
    assert_eq!(s.large_floor, Settings::default().large_floor);
    // Too small a size is refused by both calls, naming the field.
    let mut small = default_config();
    // SAFETY: `small` is writable for `size` bytes, more than asked.
    let s = unsafe { f3loc_config_default(&mut small, 8) };
    assert_eq!(s, F3locStatus::InvalidArgument);
    assert!(last_error().contains("struct_size"), "{}", last_error());
    small.struct_size = 8;
    let (s, msg) = create(&small).unwrap_err();
    assert_eq!(s, F3locStatus::InvalidArgument);
    assert!(msg.contains("struct_size"), "{msg}");
    // SAFETY: NULL is allowed.
    let s = unsafe { f3loc_config_default(std::ptr::null_mut(), size) };
    assert_eq!(s, F3locStatus::NullPointer);
}

#[test]
fn the_likelihood_lambda_settings_reach_the_config_and_bad_ones_are_refused_by_name() {
    let size = std::mem::size_of::<F3locConfig>();
    let d = Settings::default();
    assert_eq!(d.lambda_m, sdk::localizer::DEFAULT_LAMBDA);
    assert_eq!(
        d.adaptive_lambda,
        Some(sdk::AdaptiveLambda::default().into())
    );
    // A caller built against version 3 (up to the large-floor policy) gets
    // the default λ and its adaptation, whatever follows in its memory.
    let v3 = std::mem::offset_of!(F3locConfig, lambda_m);
    let mut old = vec![0xffu64; size.div_ceil(8)];
    let p = old.as_mut_ptr().cast::<F3locConfig>();
    // SAFETY: `old` is 8-aligned and writable for `size` bytes, more than asked.
    assert_eq!(unsafe { f3loc_config_default(p, v3) }, F3locStatus::Ok);
    // SAFETY: as above; only the first `v3` bytes are the caller's.
    let s = unsafe { settings_of(p) }.unwrap();
    assert_eq!(
        (s.lambda_m, s.adaptive_lambda),
        (d.lambda_m, d.adaptive_lambda)
    );
    assert_eq!(s.config(), LocalizerConfig::default());
    // The fields become the configuration: a fixed λ of 12 m, or the
    // adaptation with a lower ceiling.
    let mut c = default_config();
    assert_eq!(c.adaptive_lambda_enabled, 1);
    c.lambda_m = 12.0;
    c.adaptive_lambda_enabled = 0;
    // SAFETY: `c` is a whole F3locConfig with NULL paths.
    let cfg = unsafe { settings_of(&c) }.unwrap().config();
    assert_eq!((cfg.filter.lambda, cfg.adaptive_lambda), (12.0, None));
    c.adaptive_lambda_enabled = 1;
    c.adaptive_lambda.max_m = 20.0;
    // SAFETY: as above.
    let cfg = unsafe { settings_of(&c) }.unwrap().config();
    let a = cfg.adaptive_lambda.expect("adaptive λ enabled");
    assert_eq!(
        (a.max_m, a.min_m),
        (20.0, sdk::AdaptiveLambda::default().min_m)
    );
    // Out-of-range values are refused when the localizer is made, naming
    // the field; a disabled adaptation is not checked.
    let mut base = default_config();
    base.scans_only = 1;
    assert!(create(&base).map(destroy).is_ok());
    type Spoil = fn(&mut F3locConfig);
    let cases: [(Spoil, &str); 4] = [
        (|c| c.lambda_m = 0.0, "filter.lambda"),
        (|c| c.lambda_m = f64::NAN, "filter.lambda"),
        (|c| c.adaptive_lambda.max_m = 1.0, "adaptive_lambda.max_m"),
        (
            |c| c.adaptive_lambda.smoothing = 1.5,
            "adaptive_lambda.smoothing",
        ),
    ];
    for (spoil, field) in cases {
        let mut bad = base;
        spoil(&mut bad);
        let (s, msg) = create(&bad).unwrap_err();
        assert_eq!(s, F3locStatus::InvalidArgument, "{field}: {msg}");
        assert!(msg.contains(field), "{field}: {msg}");
    }
    let mut off = base;
    off.adaptive_lambda.max_m = 1.0;
    off.adaptive_lambda_enabled = 0;
    assert!(create(&off).map(destroy).is_ok());
}

#[test]
fn errors_are_per_thread_and_statuses_have_names() {
    let mut config = default_config();
    config.door_model = 9;
    let bad = config;
    let (s, msg) = create(&bad).unwrap_err();
    assert_eq!(s, F3locStatus::InvalidArgument);
    assert!(msg.contains("door_model"), "{msg}");
    // Another thread's failure does not overwrite this thread's message, and
    // it sees its own.
    let other = std::thread::spawn(move || {
        let map = CString::new("/nonexistent/map.yaml").unwrap();
        let mut h: *mut F3locLocalizer = std::ptr::null_mut();
        // SAFETY: valid string and out-pointer; the config is NULL.
        let s = unsafe { f3loc_localizer_create(map.as_ptr(), std::ptr::null(), &mut h) };
        (s, last_error())
    })
    .join()
    .unwrap();
    assert_eq!(other.0, F3locStatus::Io);
    assert!(other.1.contains("/nonexistent/map.yaml"), "{}", other.1);
    assert!(last_error().contains("door_model"), "{}", last_error());
    for (status, name) in [
        (F3locStatus::Ok, "F3LOC_STATUS_OK"),
        (F3locStatus::Io, "F3LOC_STATUS_IO"),
        (F3locStatus::Panic, "F3LOC_STATUS_PANIC"),
    ] {
        // SAFETY: static NUL-terminated strings.
        let text = unsafe { CStr::from_ptr(f3loc_status_string(status as u32)) };
        assert!(text.to_string_lossy().starts_with(name), "{text:?}");
    }
    // SAFETY: as above.
    let text = unsafe { CStr::from_ptr(f3loc_status_string(77)) };
    assert_eq!(text.to_bytes(), b"unknown status");
}

/// A floor too large for one dense belief (160 × 120 m) opens through
/// `f3loc_localizer_create` and is localized coarse to fine: from a given
/// pose, a 7.5 m walk of scans ends within 0.3 m of the truth, as the Rust
/// `Localizer` on the same scans.
#[test]
fn a_large_floor_opens_and_tracks_through_the_c_abi() {
    let plan = f3loc_testkit::large_floor();
    let dir = tempfile::tempdir().unwrap();
    let yaml = plan.save_map_server(dir.path(), "large").unwrap();
    let path = CString::new(yaml.to_str().unwrap()).unwrap();
    let mut config = default_config();
    config.scans_only = 1;
    let mut h: *mut F3locLocalizer = std::ptr::null_mut();
    // SAFETY: `path` is NUL-terminated, `config` filled by
    // f3loc_config_default, `h` writable.
    let s = unsafe { f3loc_localizer_create(path.as_ptr(), &config, &mut h) };
    assert_eq!(s, F3locStatus::Ok, "{}", last_error());
    let rust = sdk::Localizer::from_map_file(
        &yaml,
        sdk::LocalizerConfig {
            scans_only: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(rust.large_floor().is_some());
    let (mut x, y) = (20.0, 60.0);
    // SAFETY: `h` is live.
    let s = unsafe { f3loc_localizer_set_initial_pose(h, x, y, 0.0, 0.5, 0.1) };
    assert_eq!(s, F3locStatus::Ok);
    rust.set_initial_pose(&sdk::Pose2::new(x, y, 0.0), 0.5, 0.1)
        .unwrap();
    let mut est = std::mem::MaybeUninit::<F3locEstimate>::zeroed();
    for k in 0..30 {
        let step = if k == 0 { 0.0 } else { 0.25 };
        x += step;
        let plan = rust.floorplan();
        let rays = f3loc_testkit::cast_fan(&plan, x, y, 0.0);
        let t = k as f64 * 0.5;
        // SAFETY: `h` is live, `rays` valid for its length, `est` writable.
        let s = unsafe {
            f3loc_localizer_push_rays(
                h,
                t,
                rays.as_ptr(),
                rays.len(),
                step,
                0.0,
                0.0,
                est.as_mut_ptr(),
            )
        };
        assert_eq!(s, F3locStatus::Ok, "{}", last_error());
        rust.push_rays(t, &rays, &sdk::Motion2::new(step, 0.0, 0.0))
            .unwrap();
    }
    // SAFETY: the last push filled it.
    let est = unsafe { est.assume_init() };
    let r = rust.estimate().unwrap();
    assert!(rust.large_floor().unwrap().fine, "the fine window tracks");
    assert!(
        (est.x - x).hypot(est.y - y) < 0.3,
        "({}, {}) for ({x}, {y})",
        est.x,
        est.y
    );
    assert!((est.x - r.pose.x).hypot(est.y - r.pose.y) < 1e-6);
    assert_eq!(est.state, LocalizationState::Tracking);
    let mut state = LargeFloorState::default();
    // SAFETY: `h` is live, `state` writable.
    let s = unsafe { f3loc_localizer_large_floor(h, &mut state) };
    assert_eq!(s, F3locStatus::Ok);
    assert_eq!(state, LargeFloorState::of(rust.large_floor()));
    assert!(state.coarse_to_fine && state.fine && state.window_open && state.windows >= 1);
    // SAFETY: NULL `out` is refused.
    let s = unsafe { f3loc_localizer_large_floor(h, std::ptr::null_mut()) };
    assert_eq!(s, F3locStatus::NullPointer);
    destroy(h);
    // A policy out of range is refused, naming its field.
    let mut bad = config;
    bad.large_floor.window_m = 5.0;
    let mut h: *mut F3locLocalizer = std::ptr::null_mut();
    // SAFETY: as above.
    let s = unsafe { f3loc_localizer_create(path.as_ptr(), &bad, &mut h) };
    assert_eq!(s, F3locStatus::InvalidArgument);
    assert!(
        h.is_null() && last_error().contains("large_floor.window_m"),
        "{}",
        last_error()
    );
    // The demo's small floor is localized densely, and so is any floor
    // with `large_floor_enabled` 0.
    let mut dense = default_config();
    dense.scans_only = 1;
    for enabled in [1, 0] {
        dense.large_floor_enabled = enabled;
        let h = create(&dense).unwrap();
        let mut state = LargeFloorState {
            coarse_to_fine: true,
            ..Default::default()
        };
        // SAFETY: `h` is live, `state` writable.
        let s = unsafe { f3loc_localizer_large_floor(h, &mut state) };
        assert_eq!(s, F3locStatus::Ok);
        assert_eq!(state, LargeFloorState::default());
        destroy(h);
    }
}

/// A depth image goes through `f3loc_localizer_push_depth` as through the
/// Rust API (the same estimate); a NULL pointer, a format outside the enum,
/// misaligned data or a stride that is not a whole number of pixels are
/// refused by name and leave the localizer usable.
#[test]
fn depth_images_through_the_c_abi() {
    let mut config = default_config();
    config.scans_only = 1;
    let h = create(&config).unwrap();
    let rust = sdk::Localizer::from_map_file(
        Recording::open(demo()).unwrap().floorplan_path().unwrap(),
        sdk::LocalizerConfig {
            scans_only: true,
            ..Default::default()
        },
    )
    .unwrap();
    // A level camera 2 m from a wall that fills its view.
    let (w, hgt) = (64u32, 48u32);
    let metres = vec![2.0f32; (w * hgt) as usize];
    let mm: Vec<u16> = vec![2000; (w * hgt) as usize + 1];
    let k = F3locIntrinsics {
        fx: 40.0,
        fy: 40.0,
        cx: 31.5,
        cy: 23.5,
    };
    let gravity = [0.0, 9.81, 0.0];
    let still = F3locVioDelta {
        translation: [0.0; 3],
        rotation: [0.0, 0.0, 0.0, 1.0],
    };
    let image =
        |data: *const std::ffi::c_void, bytes: usize, stride: usize, format: u32| F3locDepthImage {
            data,
            data_len: bytes,
            width: w,
            height: hgt,
            stride,
            format,
            confidence: std::ptr::null(),
            confidence_len: 0,
            confidence_stride: 0,
            min_confidence: 0,
        };
    let f32_image = image(metres.as_ptr().cast(), metres.len() * 4, w as usize * 4, 0);
    let push = |t: f64, d: *const F3locDepthImage, out: *mut F3locEstimate| {
        // SAFETY: `h` is live; `d` NULL or valid with its data; `k`,
        // `gravity`, `still` valid; `out` writable.
        unsafe { f3loc_localizer_push_depth(h, t, d, &k, gravity.as_ptr(), 0.0, &still, out) }
    };
    let mut est = std::mem::MaybeUninit::<F3locEstimate>::zeroed();
    assert_eq!(
        push(0.0, &f32_image, est.as_mut_ptr()),
        F3locStatus::Ok,
        "{}",
        last_error()
    );
    let frame = sdk::DepthFrame {
        timestamp_s: 0.0,
        depth: sdk::DepthImage::metres(&metres, w, hgt).unwrap(),
        camera: k.camera(w, hgt),
        gravity,
        camera_height_m: None,
    };
    let r = rust.push_depth(&frame, &sdk::VioDelta::IDENTITY).unwrap();
    // SAFETY: the push filled it.
    let est = unsafe { est.assume_init() };
    assert_eq!((est.x, est.y, est.yaw), (r.pose.x, r.pose.y, r.pose.yaw));
    assert!(r.times.align_ms > 0.0);
    let mut seen = sdk::KeyframeColumns::default();
    assert!(rust.last_observation(&mut seen));
    let found = |seen: &sdk::KeyframeColumns| seen.rays_m.iter().filter(|r| r.is_finite()).count();
    assert_eq!(found(&seen), 7, "{seen:?}");
    for (r, a) in seen.rays_m[2..9].iter().zip(&seen.ray_angles_rad[2..9]) {
        assert!((r - 2.0 / a.cos()).abs() < 0.06, "{r} at {a}");
    }
    // Held in portrait, its landscape depth map rolled 90°: still a wall.
    let portrait = sdk::DepthFrame {
        timestamp_s: 10.0,
        gravity: [9.81, 0.0, 0.0],
        ..frame
    };
    let l = rust
        .push_depth(&portrait, &sdk::VioDelta::IDENTITY)
        .unwrap();
    assert!(l.keyframe);
    assert!(rust.last_observation(&mut seen));
    assert_eq!(seen.frame, l.frame);
    assert!(found(&seen) >= 5, "{seen:?}");

    // Refused by name, nothing changed.
    assert_eq!(
        push(1.0, std::ptr::null(), std::ptr::null_mut()),
        F3locStatus::NullPointer
    );
    assert!(last_error().contains("depth"), "{}", last_error());
    let bad_format = image(metres.as_ptr().cast(), metres.len() * 4, w as usize * 4, 7);
    assert_eq!(
        push(1.0, &bad_format, std::ptr::null_mut()),
        F3locStatus::InvalidArgument
    );
    assert!(last_error().contains("depth.format"), "{}", last_error());
    // SAFETY: one byte into `mm`, still inside it.
    let odd = unsafe { mm.as_ptr().cast::<u8>().add(1) };
    let misaligned = image(odd.cast(), (w * hgt) as usize * 2, w as usize * 2, 1);
    assert_eq!(
        push(1.0, &misaligned, std::ptr::null_mut()),
        F3locStatus::InvalidArgument
    );
    assert!(last_error().contains("aligned"), "{}", last_error());
    let odd_stride = image(mm.as_ptr().cast(), mm.len() * 2, w as usize * 2 + 1, 1);
    assert_eq!(
        push(1.0, &odd_stride, std::ptr::null_mut()),
        F3locStatus::InvalidArgument
    );
    let short = image(mm.as_ptr().cast(), 100, w as usize * 2, 1);
    assert_eq!(
        push(1.0, &short, std::ptr::null_mut()),
        F3locStatus::InvalidArgument
    );
    assert!(last_error().contains("depth"), "{}", last_error());
    // A confidence plane (ARKit's levels) whose left half is low: the
    // left half of the wall holds no measurement, so its rays are not seen,
    // as with the Rust image's `with_confidence`.
    let conf: Vec<u8> = (0..(w * hgt) as usize)
        .map(|i| {
            if (i % w as usize) < w as usize / 2 {
                0
            } else {
                2
            }
        })
        .collect();
    let confident = F3locDepthImage {
        confidence: conf.as_ptr(),
        confidence_len: conf.len(),
        confidence_stride: w as usize,
        min_confidence: 1,
        ..f32_image
    };
    assert_eq!(
        push(2.0, &confident, std::ptr::null_mut()),
        F3locStatus::Ok,
        "{}",
        last_error()
    );
    let mut c_seen = sdk::KeyframeColumns::default();
    // SAFETY: `h` is live and no call runs on it.
    assert!(unsafe { &(*h).inner }.last_observation(&mut c_seen));
    let half = sdk::DepthFrame {
        timestamp_s: 20.0,
        depth: sdk::DepthImage::metres(&metres, w, hgt)
            .unwrap()
            .with_confidence(&conf, w as usize, 1)
            .unwrap(),
        ..frame
    };
    rust.push_depth(&half, &sdk::VioDelta::IDENTITY).unwrap();
    assert!(rust.last_observation(&mut seen));
    assert_eq!(
        c_seen
            .rays_m
            .iter()
            .map(|r| r.to_bits())
            .collect::<Vec<_>>(),
        seen.rays_m.iter().map(|r| r.to_bits()).collect::<Vec<_>>()
    );
    let (left, right) = c_seen.rays_m.split_at(c_seen.rays_m.len() / 2);
    assert!(
        left.iter().all(|r| r.is_nan()) && right.iter().filter(|r| r.is_finite()).count() >= 3,
        "{c_seen:?}"
    );
    let short = F3locDepthImage {
        confidence_len: conf.len() - 1,
        ..confident
    };
    assert_eq!(
        push(3.0, &short, std::ptr::null_mut()),
        F3locStatus::InvalidArgument
    );
    assert!(
        last_error().contains("depth.confidence"),
        "{}",
        last_error()
    );
    // Millimetres, later: accepted.
    let u16_image = image(
        mm.as_ptr().cast(),
        (w * hgt) as usize * 2,
        w as usize * 2,
        1,
    );
    assert_eq!(
        push(4.0, &u16_image, std::ptr::null_mut()),
        F3locStatus::Ok,
        "{}",
        last_error()
    );
    destroy(h);
}

/// A photograph with its depth image goes through
/// `f3loc_localizer_push_frame_with_depth` as through the Rust API (the same
/// estimate, the depth image's rays taken); a NULL depth image or depth
/// intrinsics is refused by name and changes nothing.
#[test]
fn photographs_with_depth_through_the_c_abi() {
    let rec = Recording::open(demo()).unwrap();
    let fr = frames(&rec);
    let (f, img, _) = &fr[0];
    let c = rec.header().camera;
    let h = create(std::ptr::null()).unwrap();
    let rust = sdk::Localizer::from_map_file(
        rec.floorplan_path().unwrap(),
        sdk::LocalizerConfig::default(),
    )
    .unwrap();
    let image = F3locImage {
        data: img.data.as_ptr(),
        data_len: img.data.len(),
        width: img.width,
        height: img.height,
        stride: img.width as usize * 3,
        format: 1,
        chroma: std::ptr::null(),
        chroma_len: 0,
        chroma_stride: 0,
    };
    let k = F3locIntrinsics {
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
    };
    // The depth map at a quarter of the photograph's size: a wall 2 m
    // ahead, along the optical axis, fills it.
    let (w, hgt) = (img.width / 4, img.height / 4);
    let metres = vec![2.0f32; (w * hgt) as usize];
    let dk = F3locIntrinsics {
        fx: c.fx / 4.0,
        fy: c.fy / 4.0,
        cx: (c.cx + 0.5) / 4.0 - 0.5,
        cy: (c.cy + 0.5) / 4.0 - 0.5,
    };
    let depth = F3locDepthImage {
        data: metres.as_ptr().cast(),
        data_len: metres.len() * 4,
        width: w,
        height: hgt,
        stride: w as usize * 4,
        format: 0,
        confidence: std::ptr::null(),
        confidence_len: 0,
        confidence_stride: 0,
        min_confidence: 0,
    };
    let still = F3locVioDelta {
        translation: [0.0; 3],
        rotation: [0.0, 0.0, 0.0, 1.0],
    };
    let push = |t: f64, d: *const F3locDepthImage, dk: *const F3locIntrinsics| {
        let mut est = std::mem::MaybeUninit::<F3locEstimate>::zeroed();
        // SAFETY: `h` is live; `image`, `k`, the gravity and `still` valid;
        // `d` and `dk` NULL or valid with the depth data; `est` writable.
        let s = unsafe {
            f3loc_localizer_push_frame_with_depth(
                h,
                t,
                &image,
                &k,
                f.gravity.as_ptr(),
                d,
                dk,
                0.0,
                &still,
                est.as_mut_ptr(),
            )
        };
        // SAFETY: zeroed is a valid F3locEstimate.
        (s, unsafe { est.assume_init() })
    };
    assert_eq!(push(f.t, std::ptr::null(), &dk).0, F3locStatus::NullPointer);
    assert!(last_error().contains("depth"), "{}", last_error());
    assert_eq!(
        push(f.t, &depth, std::ptr::null()).0,
        F3locStatus::NullPointer
    );
    assert!(
        last_error().contains("depth_intrinsics"),
        "{}",
        last_error()
    );
    let (s, est) = push(f.t, &depth, &dk);
    assert_eq!(s, F3locStatus::Ok, "{}", last_error());
    // (The NULLs were refused before the localizer saw the call.)
    assert_eq!(est.frame, 0);

    let frame = sdk::CameraFrame {
        timestamp_s: f.t,
        image: img.view().unwrap(),
        camera: c,
        gravity: f.gravity,
    };
    let d = sdk::DepthFrame {
        timestamp_s: f.t,
        depth: sdk::DepthImage::metres(&metres, w, hgt).unwrap(),
        camera: dk.camera(w, hgt),
        gravity: f.gravity,
        camera_height_m: None,
    };
    let r = rust
        .push_frame_with_depth(&frame, &d, &sdk::VioDelta::IDENTITY)
        .unwrap();
    assert_eq!((est.x, est.y, est.yaw), (r.pose.x, r.pose.y, r.pose.yaw));
    let mut seen = sdk::KeyframeColumns::default();
    assert!(rust.last_observation(&mut seen));
    assert!(!seen.depths_m.is_empty());
    let found = seen.depth_rays_m.iter().filter(|r| r.is_finite()).count();
    assert!(found >= 5, "{seen:?}");
    destroy(h);

    // With the tracker's absolute pose (level, gravity from it): the
    // photograph with its depth image, then the depth image alone, as the
    // Rust API takes them, each placed in the tracker's world.
    let h = create(std::ptr::null()).unwrap();
    let rust = sdk::Localizer::from_map_file(
        rec.floorplan_path().unwrap(),
        sdk::LocalizerConfig::default(),
    )
    .unwrap();
    let pose = F3locTrackerPose {
        position: [0.0, 1.5, 0.0],
        rotation: [0.0, 0.0, 0.0, 1.0],
    };
    let vio = sdk::VioPose {
        p: pose.position,
        q: pose.rotation,
    };
    let mut est = std::mem::MaybeUninit::<F3locEstimate>::zeroed();
    let mut tfm = std::mem::MaybeUninit::<TrackerFromMapSettings>::zeroed();
    // SAFETY: `h` is live; every pointer valid for what is read or written;
    // gravity NULL (from the pose).
    let s = unsafe {
        f3loc_localizer_push_frame_with_depth_at(
            h,
            f.t,
            &image,
            &k,
            &depth,
            &dk,
            &pose,
            std::ptr::null(),
            0.0,
            est.as_mut_ptr(),
            tfm.as_mut_ptr(),
        )
    };
    assert_eq!(s, F3locStatus::Ok, "{}", last_error());
    let level = sdk::CameraFrame {
        gravity: vio.gravity(),
        ..frame
    };
    let level_depth = sdk::DepthFrame {
        gravity: vio.gravity(),
        ..d
    };
    let r = rust
        .push_frame_with_depth_at(&level, &level_depth, &vio)
        .unwrap();
    // SAFETY: the push filled both.
    let (e, t) = unsafe { (est.assume_init(), tfm.assume_init()) };
    assert_eq!((e.x, e.y, e.yaw), (r.pose.x, r.pose.y, r.pose.yaw));
    assert_eq!(t, r.tracker_from_map.unwrap().into());
    let later = sdk::DepthFrame {
        timestamp_s: f.t + 1.0,
        ..level_depth
    };
    // SAFETY: as above.
    let s = unsafe {
        f3loc_localizer_push_depth_at(
            h,
            f.t + 1.0,
            &depth,
            &dk,
            &pose,
            std::ptr::null(),
            0.0,
            est.as_mut_ptr(),
            tfm.as_mut_ptr(),
        )
    };
    assert_eq!(s, F3locStatus::Ok, "{}", last_error());
    let r = rust.push_depth_at(&later, &vio).unwrap();
    // SAFETY: the push filled both.
    let (e, t) = unsafe { (est.assume_init(), tfm.assume_init()) };
    assert_eq!((e.x, e.y, e.yaw), (r.pose.x, r.pose.y, r.pose.yaw));
    assert_eq!(t, r.tracker_from_map.unwrap().into());
    // A NULL pose is refused by name.
    // SAFETY: as above, the pose NULL.
    let s = unsafe {
        f3loc_localizer_push_depth_at(
            h,
            f.t + 2.0,
            &depth,
            &dk,
            std::ptr::null(),
            std::ptr::null(),
            0.0,
            std::ptr::null_mut(),
            std::ptr::null_mut(),
        )
    };
    assert_eq!(s, F3locStatus::NullPointer);
    assert!(
        last_error().contains("world_from_camera"),
        "{}",
        last_error()
    );
    destroy(h);
}

/// The depth sensor's settings (`F3locConfig::depth`, version 5) reach the
/// configuration; a caller built against version 4 gets the defaults
/// whatever follows in its memory; an out-of-range value is refused when the
/// localizer is made, naming the field.
#[test]
fn the_depth_sensor_settings_reach_the_config_and_bad_ones_are_refused_by_name() {
    let size = std::mem::size_of::<F3locConfig>();
    let v4 = std::mem::offset_of!(F3locConfig, depth);
    let mut old = vec![0xffu64; size.div_ceil(8)];
    let p = old.as_mut_ptr().cast::<F3locConfig>();
    // SAFETY: `old` is 8-aligned and writable for `size` bytes, more than asked.
    assert_eq!(unsafe { f3loc_config_default(p, v4) }, F3locStatus::Ok);
    // SAFETY: as above; only the first `v4` bytes are the caller's.
    let s = unsafe { settings_of(p) }.unwrap();
    assert_eq!(s.config().depth, sdk::DepthRays::default());
    // Version 5 ends before `depth.fused_weight` (version 6): its default,
    // whatever follows; the fields before it are the caller's.
    let v5 = v4 + std::mem::offset_of!(DepthSensorSettings, fused_weight);
    let mut old = vec![0xffu64; size.div_ceil(8)];
    let p = old.as_mut_ptr().cast::<F3locConfig>();
    // SAFETY: as above.
    assert_eq!(unsafe { f3loc_config_default(p, v5) }, F3locStatus::Ok);
    // SAFETY: as above; only the first `v5` bytes are the caller's.
    unsafe { (*p).depth.max_range_m = 5.0 };
    // SAFETY: as above.
    let d = unsafe { settings_of(p) }.unwrap().config().depth;
    assert_eq!(
        (d.fused_weight, d.max_range_m),
        (sdk::DepthRays::default().fused_weight, 5.0)
    );
    let mut c = default_config();
    assert_eq!(c.depth, sdk::DepthRays::default().into());
    c.depth.max_range_m = 5.0;
    c.depth.wall_top_above_floor_m = 1.2;
    // SAFETY: `c` is a whole F3locConfig with NULL paths.
    let cfg = unsafe { settings_of(&c) }.unwrap().config();
    assert_eq!(
        (cfg.depth.max_range_m, cfg.depth.wall_top_above_floor_m),
        (5.0, 1.2)
    );
    assert_eq!(cfg.depth.bin_m, sdk::DepthRays::default().bin_m);
    let mut bad = default_config();
    bad.scans_only = 1;
    bad.depth.max_range_m = -1.0;
    let (s, msg) = create(&bad).unwrap_err();
    assert_eq!(s, F3locStatus::InvalidArgument);
    assert!(msg.contains("depth."), "{msg}");
    bad.depth = c.depth;
    assert!(create(&bad).map(destroy).is_ok());
    for w in [0, 9] {
        bad.depth.fused_weight = w;
        let (s, msg) = create(&bad).unwrap_err();
        assert_eq!(s, F3locStatus::InvalidArgument);
        assert!(msg.contains("depth.fused_weight"), "{msg}");
    }
    bad.depth.fused_weight = 8;
    assert!(create(&bad).map(destroy).is_ok());
}
