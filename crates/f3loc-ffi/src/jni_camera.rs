//! The JNI camera path for Android: `android.media.Image` / CameraX
//! `ImageProxy` planes, and ARCore's `DEPTH16` depth planes with them, go
//! straight from their direct `ByteBuffer`s into the localizer, without the
//! copy a JNA call would make. The Java side is
//! `org.f3loc.CameraPath` (`android/f3loc/src/main/java/org/f3loc/CameraPath.java`).
//!
//! A handle is a `FloorplanLocalizer` shared with the Kotlin (uniffi) object:
//! `FloorplanLocalizer.cameraHandle()` gives one (the listener set from Kotlin
//! hears about frames pushed here), `CameraPath.create` makes a standalone one,
//! and `CameraPath.release` gives it back. Every entry point catches panics
//! (jni's `with_env`) and turns errors into Java exceptions:
//! `IllegalArgumentException` for bad input (the localizer is unchanged),
//! `IllegalStateException` for the rest.
//!
//! Estimates come back as a `double[12]`: frame, timestamp (s), x, y (m), yaw
//! (rad), horizontal accuracy (m), heading accuracy (rad), state (0
//! initializing, 1 localizing, 2 tracking, 3 lost), modes, reason (the
//! `LocalizationReason` ordinal), keyframe (0/1), fused (0/1: the keyframe's
//! depth came from the multi-view model, fused with the mono depth).

use std::sync::Arc;

use jni::objects::{JByteBuffer, JClass, JDoubleArray, JString};
use jni::strings::JNIString;
use jni::sys::{jdouble, jint, jlong};
use jni::{Env, EnvUnowned};

use sdk::localizer::Location;

use crate::convert::{state_of, Settings};
use crate::uniffi_api::{FloorplanLocalizer, LocationEstimate};
use sdk::camera::{ImageView, Intrinsics, PixelFormat};
use sdk::localizer::CameraFrame;
use sdk::{DepthFrame, DepthImage, DepthPixels};

/// An error for Java: bad input or something else.
enum JavaError {
    Argument(String),
    State(String),
    Jni(jni::errors::Error),
}

impl From<jni::errors::Error> for JavaError {
    fn from(e: jni::errors::Error) -> Self {
        JavaError::Jni(e)
    }
}

impl From<sdk::Error> for JavaError {
    fn from(e: sdk::Error) -> Self {
        match e {
            sdk::Error::InvalidArgument { .. } => JavaError::Argument(e.to_string()),
            other => JavaError::State(other.to_string()),
        }
    }
}

fn throw(env: &mut Env, e: JavaError) {
    let (class, msg) = match e {
        JavaError::Argument(m) => ("java/lang/IllegalArgumentException", m),
        JavaError::State(m) => ("java/lang/IllegalStateException", m),
        JavaError::Jni(e) => ("java/lang/IllegalStateException", format!("JNI: {e}")),
    };
    // An exception may already be pending (a JNI call failed): keep it.
    if !env.exception_check() {
        let _ = env.throw_new(JNIString::from(class), JNIString::from(msg));
    }
}

/// Runs `f`; errors become Java exceptions and `T::default()` is returned.
fn java<'l, T: Default>(
    mut env: EnvUnowned<'l>,
    f: impl FnOnce(&mut Env<'l>) -> Result<T, JavaError>,
) -> T {
    env.with_env(|env| -> Result<T, jni::errors::Error> {
        match f(env) {
            Ok(v) => Ok(v),
            Err(e) => {
                throw(env, e);
                Ok(T::default())
            }
        }
    })
    .resolve::<jni::errors::ThrowRuntimeExAndDefault>()
}

/// The localizer behind a handle, without taking over its reference.
fn handle(h: jlong) -> Result<&'static FloorplanLocalizer, JavaError> {
    if h == 0 {
        return Err(JavaError::Argument(
            "localizer handle is 0 (released?)".into(),
        ));
    }
    // SAFETY: handles come from `into_handle` and stay valid until `release`;
    // using one after release is the caller's error (documented in Java).
    Ok(unsafe { &*(h as usize as *const FloorplanLocalizer) })
}

fn doubles<const N: usize>(env: &Env, a: &JDoubleArray, name: &str) -> Result<[f64; N], JavaError> {
    if a.is_null() {
        return Err(JavaError::Argument(format!("`{name}` is null")));
    }
    let n = a.len(env)?;
    if n != N {
        return Err(JavaError::Argument(format!(
            "`{name}` has {n} values, expected {N}"
        )));
    }
    let mut out = [0.0; N];
    a.get_region(env, 0, &mut out)?;
    Ok(out)
}

fn buffer<'a>(env: &Env, b: &JByteBuffer, name: &str) -> Result<&'a [u8], JavaError> {
    if b.is_null() {
        return Err(JavaError::Argument(format!("`{name}` is null")));
    }
    let p = env
        .get_direct_buffer_address(b)
        .map_err(|_| JavaError::Argument(format!("`{name}` is not a direct ByteBuffer")))?;
    let n = env.get_direct_buffer_capacity(b)?;
    if p.is_null() {
        return Err(JavaError::Argument(format!(
            "`{name}` is not a direct ByteBuffer"
        )));
    }
    // SAFETY: a direct buffer's memory is valid for its capacity while the
    // buffer is alive, which it is for the duration of the native call.
    Ok(unsafe { std::slice::from_raw_parts(p, n) })
}

fn estimate_array<'l>(env: &mut Env<'l>, l: &Location) -> Result<JDoubleArray<'l>, JavaError> {
    let (state, modes, reason) = state_of(l);
    let v: [jdouble; 12] = [
        l.frame as f64,
        l.timestamp_s,
        l.pose.x,
        l.pose.y,
        l.pose.yaw,
        l.horizontal_accuracy_m,
        l.heading_accuracy_rad,
        state as u32 as f64,
        modes as f64,
        reason as u32 as f64,
        l.keyframe as u8 as f64,
        l.fused as u8 as f64,
    ];
    let a = JDoubleArray::new(env, v.len())?;
    a.set_region(env, 0, &v)?;
    Ok(a)
}

fn push(
    env: &mut Env<'_>,
    loc: &FloorplanLocalizer,
    timestamp_s: f64,
    image: ImageView,
    intrinsics: [f64; 4],
    gravity: [f64; 3],
    motion: [f64; 7],
) -> Result<Location, JavaError> {
    push_with(
        env,
        loc,
        timestamp_s,
        image,
        intrinsics,
        gravity,
        motion,
        None,
    )
}

/// A camera's intrinsics from Java's `double[4]` (fx, fy, cx, cy, pixels)
/// and its image's size, pixels.
fn intrinsics_of(k: [f64; 4], width: u32, height: u32) -> Intrinsics {
    Intrinsics {
        fx: k[0],
        fy: k[1],
        cx: k[2],
        cy: k[3],
        width,
        height,
    }
}

/// `push` with an optional depth image of the same camera (its image,
/// intrinsics, timestamp and the camera's height; in the photograph's
/// gravity).
#[allow(clippy::too_many_arguments)]
fn push_with(
    env: &mut Env<'_>,
    loc: &FloorplanLocalizer,
    timestamp_s: f64,
    image: ImageView,
    intrinsics: [f64; 4],
    gravity: [f64; 3],
    motion: [f64; 7],
    depth: Option<(DepthImage, Intrinsics, f64, Option<f64>)>,
) -> Result<Location, JavaError> {
    let _ = env;
    let frame = CameraFrame {
        timestamp_s,
        image,
        camera: intrinsics_of(intrinsics, image.width(), image.height()),
        gravity,
    };
    let delta = sdk::VioDelta {
        translation: [motion[0], motion[1], motion[2]],
        rotation: [motion[3], motion[4], motion[5], motion[6]],
    };
    let l = match depth {
        None => loc.localizer().push_frame(&frame, &delta)?,
        Some((depth, camera, depth_timestamp_s, camera_height_m)) => {
            let d = DepthFrame {
                timestamp_s: depth_timestamp_s,
                depth,
                camera,
                gravity,
                camera_height_m,
            };
            loc.localizer().push_frame_with_depth(&frame, &d, &delta)?
        }
    };
    loc.notify(&LocationEstimate::from(&l));
    Ok(l)
}

/// A `YUV_420_888` image's planes as `Image.getPlanes()` gives them.
fn yuv_view<'a>(env: &Env, p: &YuvPlanes) -> Result<ImageView<'a>, JavaError> {
    let (yb, ub, vb) = (
        buffer(env, p.y, "y")?,
        buffer(env, p.u, "u")?,
        buffer(env, p.v, "v")?,
    );
    let dims = [
        p.y_row_stride,
        p.uv_row_stride,
        p.uv_pixel_stride,
        p.width,
        p.height,
    ];
    if dims.iter().any(|d| *d <= 0) {
        return Err(JavaError::Argument(format!(
            "strides and sizes must be positive: {dims:?}"
        )));
    }
    Ok(ImageView::yuv420(
        yb,
        p.y_row_stride as usize,
        ub,
        vb,
        p.uv_row_stride as usize,
        p.uv_pixel_stride as usize,
        p.width as u32,
        p.height as u32,
        PixelFormat::Nv21,
    )?)
}

/// A `DEPTH16` image's plane (ARCore's `acquireDepthImage16Bits`: 16-bit
/// millimetres in the platform's byte order, 0 for no measurement) read in
/// place; copied only when the buffer's memory is not 2-byte aligned.
/// Errors name `depth`.
fn depth_image<'a>(
    env: &Env,
    depth: &JByteBuffer,
    row_stride: jint,
    width: jint,
    height: jint,
    copy: &'a mut Vec<u16>,
) -> Result<DepthImage<'a>, JavaError> {
    let bytes = buffer(env, depth, "depth")?;
    if row_stride <= 0 || row_stride % 2 != 0 || width <= 0 || height <= 0 {
        return Err(JavaError::Argument(format!(
            "`depth`: the row stride must be a positive even number of bytes and the size positive: stride {row_stride}, {width} × {height}"
        )));
    }
    let mm: &'a [u16] = if bytes.as_ptr().align_offset(std::mem::align_of::<u16>()) == 0 {
        // SAFETY: the pointer is aligned for u16 (checked), the memory valid
        // for `bytes.len()` bytes (so for `len / 2` u16s) for 'a, and every
        // bit pattern is a valid u16.
        unsafe { std::slice::from_raw_parts(bytes.as_ptr().cast::<u16>(), bytes.len() / 2) }
    } else {
        copy.clear();
        copy.extend(
            bytes
                .chunks_exact(2)
                .map(|b| u16::from_ne_bytes([b[0], b[1]])),
        );
        copy
    };
    Ok(DepthImage::new(
        DepthPixels::Millimetres(mm),
        width as u32,
        height as u32,
        row_stride as usize / 2,
    )?)
}

/// `long CameraPath.create(String mapYaml, String modelPath /* nullable */, int threads)`
#[unsafe(no_mangle)]
pub extern "system" fn Java_org_f3loc_CameraPath_create<'l>(
    env: EnvUnowned<'l>,
    _class: JClass<'l>,
    map_yaml: JString<'l>,
    model: JString<'l>,
    threads: jint,
) -> jlong {
    java(env, |_env| {
        if map_yaml.is_null() {
            return Err(JavaError::Argument("`mapYaml` is null".into()));
        }
        let map = map_yaml.to_string();
        let settings = Settings {
            model_path: (!model.is_null()).then(|| model.to_string().into()),
            threads: threads.max(1) as u32,
            ..Settings::default()
        };
        crate::logging::install();
        let inner = sdk::Localizer::from_map_file(&map, settings.config())?;
        Ok(
            FloorplanLocalizer::camera_handle(Arc::new(FloorplanLocalizer::from_localizer(inner)))
                as jlong,
        )
    })
}

/// `void CameraPath.release(long handle)`: gives a handle back (0 is ignored).
#[unsafe(no_mangle)]
pub extern "system" fn Java_org_f3loc_CameraPath_release<'l>(
    env: EnvUnowned<'l>,
    _class: JClass<'l>,
    h: jlong,
) {
    java(env, |_env| {
        if h != 0 {
            // SAFETY: see `handle`.
            drop(unsafe { Arc::from_raw(h as usize as *const FloorplanLocalizer) });
        }
        Ok(())
    })
}

/// `double[] CameraPath.pushYuv420(long handle, double timestampS,
///   ByteBuffer y, int yRowStride, ByteBuffer u, ByteBuffer v, int uvRowStride,
///   int uvPixelStride, int width, int height, double[4] fxFyCxCy,
///   double[3] gravity, double[7] motion)` — the planes of a `YUV_420_888`
/// image as `Image.getPlanes()` gives them.
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub extern "system" fn Java_org_f3loc_CameraPath_pushYuv420<'l>(
    env: EnvUnowned<'l>,
    _class: JClass<'l>,
    h: jlong,
    timestamp_s: jdouble,
    y: JByteBuffer<'l>,
    y_row_stride: jint,
    u: JByteBuffer<'l>,
    v: JByteBuffer<'l>,
    uv_row_stride: jint,
    uv_pixel_stride: jint,
    width: jint,
    height: jint,
    intrinsics: JDoubleArray<'l>,
    gravity: JDoubleArray<'l>,
    motion: JDoubleArray<'l>,
) -> JDoubleArray<'l> {
    java(env, |env| {
        let loc = handle(h)?;
        let photo = YuvPlanes {
            y: &y,
            y_row_stride,
            u: &u,
            v: &v,
            uv_row_stride,
            uv_pixel_stride,
            width,
            height,
        };
        let view = yuv_view(env, &photo)?;
        let k = doubles::<4>(env, &intrinsics, "intrinsics")?;
        let g = doubles::<3>(env, &gravity, "gravity")?;
        let m = doubles::<7>(env, &motion, "motion")?;
        let l = push(env, loc, timestamp_s, view, k, g, m)?;
        estimate_array(env, &l)
    })
}

/// `double[] CameraPath.pushYuv420WithDepth(long handle, double timestampS,
///   ByteBuffer y, int yRowStride, ByteBuffer u, ByteBuffer v, int uvRowStride,
///   int uvPixelStride, int width, int height, double[4] fxFyCxCy,
///   double[3] gravity, double[7] motion, ByteBuffer depth, int depthRowStride,
///   int depthWidth, int depthHeight, double[4] depthFxFyCxCy,
///   double depthTimestampS, double cameraHeightM)` — `pushYuv420` with the
/// depth image the same camera took with it (ARCore's
/// `acquireDepthImage16Bits`: its plane's buffer and row stride in bytes,
/// the intrinsics scaled to it, its own timestamp: refused as `depth` when
/// not within 0.1 s of the photograph's), read in place; `cameraHeightM`
/// NaN when the app does not know it.
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub extern "system" fn Java_org_f3loc_CameraPath_pushYuv420WithDepth<'l>(
    env: EnvUnowned<'l>,
    _class: JClass<'l>,
    h: jlong,
    timestamp_s: jdouble,
    y: JByteBuffer<'l>,
    y_row_stride: jint,
    u: JByteBuffer<'l>,
    v: JByteBuffer<'l>,
    uv_row_stride: jint,
    uv_pixel_stride: jint,
    width: jint,
    height: jint,
    intrinsics: JDoubleArray<'l>,
    gravity: JDoubleArray<'l>,
    motion: JDoubleArray<'l>,
    depth: JByteBuffer<'l>,
    depth_row_stride: jint,
    depth_width: jint,
    depth_height: jint,
    depth_intrinsics: JDoubleArray<'l>,
    depth_timestamp_s: jdouble,
    camera_height_m: jdouble,
) -> JDoubleArray<'l> {
    java(env, |env| {
        let photo = YuvPlanes {
            y: &y,
            y_row_stride,
            u: &u,
            v: &v,
            uv_row_stride,
            uv_pixel_stride,
            width,
            height,
        };
        let plane = DepthPlane {
            depth: &depth,
            row_stride: depth_row_stride,
            width: depth_width,
            height: depth_height,
            confidence: None,
        };
        push_yuv_with_depth(
            env,
            h,
            timestamp_s,
            &photo,
            [&intrinsics, &gravity, &motion],
            &plane,
            &depth_intrinsics,
            depth_timestamp_s,
            camera_height_m,
        )
    })
}

/// `double[] CameraPath.pushYuv420WithRawDepth(…, ByteBuffer depth, int
///   depthRowStride, int depthWidth, int depthHeight, ByteBuffer confidence,
///   int confidenceRowStride, int minConfidence, double[4] depthFxFyCxCy,
///   double depthTimestampS, double cameraHeightM)` — `pushYuv420WithDepth`
/// with ARCore's raw depth (`acquireRawDepthImage16Bits`) and its
/// confidence image (`acquireRawDepthConfidenceImage`, `Y8`: one byte a
/// pixel, 0–255, its plane's buffer and row stride in bytes), both read in
/// place: a pixel whose confidence is below `minConfidence` (0–255) holds no
/// measurement. Errors name `depth` or `depth.confidence`.
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub extern "system" fn Java_org_f3loc_CameraPath_pushYuv420WithRawDepth<'l>(
    env: EnvUnowned<'l>,
    _class: JClass<'l>,
    h: jlong,
    timestamp_s: jdouble,
    y: JByteBuffer<'l>,
    y_row_stride: jint,
    u: JByteBuffer<'l>,
    v: JByteBuffer<'l>,
    uv_row_stride: jint,
    uv_pixel_stride: jint,
    width: jint,
    height: jint,
    intrinsics: JDoubleArray<'l>,
    gravity: JDoubleArray<'l>,
    motion: JDoubleArray<'l>,
    depth: JByteBuffer<'l>,
    depth_row_stride: jint,
    depth_width: jint,
    depth_height: jint,
    confidence: JByteBuffer<'l>,
    confidence_row_stride: jint,
    min_confidence: jint,
    depth_intrinsics: JDoubleArray<'l>,
    depth_timestamp_s: jdouble,
    camera_height_m: jdouble,
) -> JDoubleArray<'l> {
    java(env, |env| {
        let photo = YuvPlanes {
            y: &y,
            y_row_stride,
            u: &u,
            v: &v,
            uv_row_stride,
            uv_pixel_stride,
            width,
            height,
        };
        let plane = DepthPlane {
            depth: &depth,
            row_stride: depth_row_stride,
            width: depth_width,
            height: depth_height,
            confidence: Some((&confidence, confidence_row_stride, min_confidence)),
        };
        push_yuv_with_depth(
            env,
            h,
            timestamp_s,
            &photo,
            [&intrinsics, &gravity, &motion],
            &plane,
            &depth_intrinsics,
            depth_timestamp_s,
            camera_height_m,
        )
    })
}

/// A `YUV_420_888` image's planes and their strides, as Java passed them.
struct YuvPlanes<'r, 'l> {
    y: &'r JByteBuffer<'l>,
    y_row_stride: jint,
    u: &'r JByteBuffer<'l>,
    v: &'r JByteBuffer<'l>,
    uv_row_stride: jint,
    uv_pixel_stride: jint,
    width: jint,
    height: jint,
}

/// A `DEPTH16` plane, its row stride in bytes and size, and optionally its
/// `Y8` confidence plane with its row stride in bytes and the minimum
/// confidence kept, as Java passed them.
struct DepthPlane<'r, 'l> {
    depth: &'r JByteBuffer<'l>,
    row_stride: jint,
    width: jint,
    height: jint,
    confidence: Option<(&'r JByteBuffer<'l>, jint, jint)>,
}

/// The two `pushYuv420With…Depth` calls: the photograph's planes read in
/// place, its `[intrinsics, gravity, motion]` arrays, the depth plane (and
/// its confidence) read in place, the depth image's intrinsics and
/// timestamp, the camera's height (NaN: unknown).
#[allow(clippy::too_many_arguments)]
fn push_yuv_with_depth<'l>(
    env: &mut Env<'l>,
    h: jlong,
    timestamp_s: f64,
    photo: &YuvPlanes,
    [intrinsics, gravity, motion]: [&JDoubleArray; 3],
    plane: &DepthPlane,
    depth_intrinsics: &JDoubleArray,
    depth_timestamp_s: f64,
    camera_height_m: f64,
) -> Result<JDoubleArray<'l>, JavaError> {
    let loc = handle(h)?;
    let view = yuv_view(env, photo)?;
    let k = doubles::<4>(env, intrinsics, "intrinsics")?;
    let g = doubles::<3>(env, gravity, "gravity")?;
    let m = doubles::<7>(env, motion, "motion")?;
    let mut copy = Vec::new();
    let mut d = depth_image(
        env,
        plane.depth,
        plane.row_stride,
        plane.width,
        plane.height,
        &mut copy,
    )?;
    if let Some((buf, row_stride, min)) = plane.confidence {
        let values = buffer(env, buf, "depth.confidence")?;
        let (Ok(stride), Ok(min)) = (usize::try_from(row_stride), u8::try_from(min)) else {
            return Err(JavaError::Argument(format!(
                "`depth.confidence`: the row stride must not be negative and the minimum 0–255: stride {row_stride}, minimum {min}"
            )));
        };
        d = d.with_confidence(values, stride, min)?;
    }
    let dk = doubles::<4>(env, depth_intrinsics, "depthIntrinsics")?;
    let camera = intrinsics_of(dk, d.width(), d.height());
    let height_m = (!camera_height_m.is_nan()).then_some(camera_height_m);
    let l = push_with(
        env,
        loc,
        timestamp_s,
        view,
        k,
        g,
        m,
        Some((d, camera, depth_timestamp_s, height_m)),
    )?;
    estimate_array(env, &l)
}

/// `double[] CameraPath.pushRgba(long handle, double timestampS, ByteBuffer
///   rgba, int rowStride, int width, int height, double[4], double[3], double[7])`
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub extern "system" fn Java_org_f3loc_CameraPath_pushRgba<'l>(
    env: EnvUnowned<'l>,
    _class: JClass<'l>,
    h: jlong,
    timestamp_s: jdouble,
    rgba: JByteBuffer<'l>,
    row_stride: jint,
    width: jint,
    height: jint,
    intrinsics: JDoubleArray<'l>,
    gravity: JDoubleArray<'l>,
    motion: JDoubleArray<'l>,
) -> JDoubleArray<'l> {
    java(env, |env| {
        let loc = handle(h)?;
        let b = buffer(env, &rgba, "rgba")?;
        if row_stride <= 0 || width <= 0 || height <= 0 {
            return Err(JavaError::Argument(
                "stride and sizes must be positive".into(),
            ));
        }
        let view = ImageView::new(
            b,
            width as u32,
            height as u32,
            row_stride as usize,
            PixelFormat::Rgba8,
        )?;
        let k = doubles::<4>(env, &intrinsics, "intrinsics")?;
        let g = doubles::<3>(env, &gravity, "gravity")?;
        let m = doubles::<7>(env, &motion, "motion")?;
        let l = push(env, loc, timestamp_s, view, k, g, m)?;
        estimate_array(env, &l)
    })
}
