//! `Localizer::push_frame` with arbitrary buffers, sizes, strides, pixel
//! formats, intrinsics, gravity, motion and timestamps, on a small generated
//! floorplan with a door (`fuzz/data/tiny`, 8 x 6 m, so that a keyframe is
//! quick under the sanitizer) and the shipped model (needs ONNX Runtime:
//! ORT_DYLIB_PATH or target/onnxruntime). Every input gives an estimate or an
//! error, never a panic, and after any sequence a good frame is still accepted
//! (checked every 16th input).
#![no_main]
use std::sync::OnceLock;

use f3loc::*;
use libfuzzer_sys::fuzz_target;

fn localizer() -> &'static Localizer {
    static L: OnceLock<Localizer> = OnceLock::new();
    L.get_or_init(|| {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let cfg = LocalizerConfig {
            model: root.join("models/mono.json"),
            ..Default::default()
        };
        Localizer::from_map_file(root.join("fuzz/data/tiny/map.yaml"), cfg)
            .expect("the demo localizer")
    })
}

struct Bytes<'a>(&'a [u8]);
impl Bytes<'_> {
    fn u8(&mut self) -> u8 {
        let (b, rest) = self.0.split_first().map(|(b, r)| (*b, r)).unwrap_or((0, &[]));
        self.0 = rest;
        b
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }
    /// A double: mostly sensible values, sometimes special ones.
    fn f64(&mut self) -> f64 {
        match self.u8() % 8 {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => -1e300,
            3 => 0.0,
            _ => (self.u16() as f64 - 32768.0) / 1000.0,
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let loc = localizer();
    let mut b = Bytes(data);
    let format = [
        PixelFormat::Rgba8,
        PixelFormat::Rgb8,
        PixelFormat::Bgra8,
        PixelFormat::Nv12,
        PixelFormat::Nv21,
    ][b.u8() as usize % 5];
    let width = (b.u16() % 700) as u32;
    let height = (b.u16() % 500) as u32;
    let stride = b.u16() as usize % 3000;
    let len = b.u16() as usize * 16 % 1_200_000;
    let fill = b.u8();
    let pixels = vec![fill; len];
    let camera = Intrinsics {
        fx: b.f64() * 100.0,
        fy: b.f64() * 100.0,
        cx: b.f64() * 100.0,
        cy: b.f64() * 100.0,
        width,
        height,
    };
    let gravity = [b.f64(), b.f64() * 3.0, b.f64()];
    let delta = VioDelta {
        translation: [b.f64(), b.f64(), b.f64()],
        rotation: [b.f64(), b.f64(), b.f64(), b.f64()],
    };
    let t = b.f64() * 10.0;
    if let Ok(image) = ImageView::new(&pixels, width, height, stride, format) {
        let frame = CameraFrame {
            timestamp_s: t,
            image,
            camera,
            gravity,
        };
        if let Ok(l) = loc.push_frame(&frame, &delta) {
            assert!(l.pose.is_finite());
        }
    }
    if b.u8() % 16 == 0 {
        loc.reset();
    }
    static COUNT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    if COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed) % 16 != 0 {
        return;
    }
    // A good frame is still accepted (after a reset if time went backwards).
    let (w, h) = (320u32, 240u32);
    let good = vec![128u8; (w * h * 3) as usize];
    let image = ImageView::new(&good, w, h, w as usize * 3, PixelFormat::Rgb8).unwrap();
    let frame = CameraFrame {
        timestamp_s: 1e6,
        image,
        camera: Intrinsics {
            fx: 160.0,
            fy: 160.0,
            cx: 160.0,
            cy: 120.0,
            width: w,
            height: h,
        },
        gravity: [0.0, 9.81, 0.0],
    };
    loc.reset();
    loc.push_frame(&frame, &VioDelta::IDENTITY).expect("a good frame after fuzzed ones");
});
