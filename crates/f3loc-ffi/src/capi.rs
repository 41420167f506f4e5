//! The C ABI (`include/f3loc.h`, generated from this file by cbindgen).
//!
//! A thin layer: it converts C values to the crate's types, calls the
//! [`Localizer`](sdk::Localizer) and converts back. Every entry point
//! catches panics (none should happen; a panic becomes `F3LOC_STATUS_PANIC`)
//! and checks its pointers, so no panic and no null dereference crosses the
//! boundary.
//!
//! Conventions, as rav1e's and wasmtime's C APIs:
//! * functions return an [`F3locStatus`] (`f3loc_status_string` names it);
//!   results come back through out-pointers;
//! * the message of the calling thread's last failed call is
//!   `f3loc_last_error()`: per thread, so under concurrent use no thread
//!   reads another's message;
//! * handles are created by `f3loc_localizer_create*` and freed by
//!   `f3loc_localizer_destroy`;
//! * structs the caller fills and the library reads (`F3locConfig`) begin
//!   with `struct_size`: the library reads that many bytes, so an app built
//!   against an older header keeps working with a newer library (its
//!   missing fields take their defaults).
//!
//! Safety: each `unsafe extern` function states in `# Safety` what its
//! pointers must be; every pointer is checked for NULL before it is read, and
//! no other validity can be checked from here.
//!
//! Threading: a handle may be used from several threads at once.
//! `f3loc_localizer_push_frame` calls are processed one at a time (a second
//! waits); `f3loc_localizer_estimate` does not wait for a frame in progress.
//! `f3loc_localizer_destroy` must not race with any other call on the same
//! handle. Using a handle after destroying it, or destroying it twice, is
//! undefined behaviour; a destroyed handle's magic number is cleared first, so
//! such use is *often* detected and answered with `F3LOC_STATUS_INVALID_HANDLE`,
//! but this cannot be relied on.

use std::cell::RefCell;
use std::ffi::{c_char, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

use sdk::camera::{ImageView, Intrinsics, PixelFormat};
use sdk::error::Error;
use sdk::geometry::{Motion2, Pose2};
use sdk::localizer::{CameraFrame, Localizer, LocalizerConfig, Location, VioDelta};

use crate::convert::{
    state_of, AdaptiveLambdaSettings, DepthSensorSettings, DoorHandling, ErrorClass,
    LargeFloorSettings, LargeFloorState, LocalizationReason, LocalizationState,
    MotionNoiseSettings, Settings, TrackerFromMapSettings,
};

/// What a call did.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum F3locStatus {
    /// Success.
    Ok = 0,
    /// An argument is out of range (NaN gravity, an absurd motion, a wrong
    /// buffer size, a timestamp that does not increase, ...). The localizer is
    /// unchanged.
    InvalidArgument = 1,
    /// A required pointer was NULL.
    NullPointer = 2,
    /// The handle is not a live localizer (detected use after destroy).
    InvalidHandle = 3,
    /// A file could not be read or written.
    Io = 4,
    /// The floorplan (YAML or image) is invalid.
    Map = 5,
    /// The model or ONNX Runtime could not be loaded or run.
    Model = 6,
    /// The floorplan would need more memory than the budget allows.
    MemoryBudget = 7,
    /// A configuration (JSON) is invalid.
    Config = 8,
    /// An internal error (a bug): please report it with the message.
    Panic = 9,
}

/// Pixel layout of an [`F3locImage`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum F3locPixelFormat {
    /// R, G, B, A bytes.
    Rgba8 = 0,
    /// R, G, B bytes.
    Rgb8 = 1,
    /// B, G, R, A bytes (iOS `kCVPixelFormatType_32BGRA`).
    Bgra8 = 2,
    /// Y plane, then interleaved U, V at half resolution.
    Nv12 = 3,
    /// Y plane, then interleaved V, U at half resolution (Android).
    Nv21 = 4,
}

/// A camera image, borrowed for the duration of the call.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct F3locImage {
    /// First plane (RGB(A) pixels or Y), `stride` bytes per row.
    pub data: *const u8,
    /// Bytes readable at `data`.
    pub data_len: usize,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Bytes per row of the first plane.
    pub stride: usize,
    /// The pixel format: an `F3locPixelFormat` value (an integer, so that a
    /// value outside the enum is refused with `F3LOC_STATUS_INVALID_ARGUMENT`
    /// instead of being undefined behaviour).
    pub format: u32,
    /// NV12/NV21: the chroma plane, or NULL when it follows the Y plane in
    /// `data` (at `stride × height`, same stride).
    pub chroma: *const u8,
    /// Bytes readable at `chroma`.
    pub chroma_len: usize,
    /// Bytes per row of the chroma plane.
    pub chroma_stride: usize,
}

/// How a depth image's pixels are stored.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum F3locDepthFormat {
    /// Metres as 32-bit floats (ARKit's `sceneDepth.depthMap`,
    /// `kCVPixelFormatType_DepthFloat32`).
    MetresF32 = 0,
    /// Millimetres as unsigned 16-bit integers (ARCore's
    /// `acquireDepthImage16Bits`).
    MillimetresU16 = 1,
}

/// A depth sensor's image, borrowed for the duration of the call: z-depth
/// (along the optical axis) in the camera frame of its own intrinsics; 0, a
/// negative or non-finite value is no measurement, and so is a pixel whose
/// confidence is below `min_confidence` when `confidence` is set. Zero the
/// struct (`= {0}`, `memset`) before filling it: the confidence fields were
/// appended in 0.1.0 after the first six, so code built against an earlier
/// header must be rebuilt.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct F3locDepthImage {
    /// The pixels, `stride` bytes per row, aligned for their type (4 bytes
    /// for `MetresF32`, 2 for `MillimetresU16`).
    pub data: *const std::ffi::c_void,
    /// Bytes readable at `data`.
    pub data_len: usize,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Bytes per row (a `CVPixelBuffer`'s `bytesPerRow`): a multiple of the
    /// pixel's size.
    pub stride: usize,
    /// The pixel format: an `F3locDepthFormat` value (an integer, so that a
    /// value outside the enum is refused with `F3LOC_STATUS_INVALID_ARGUMENT`).
    pub format: u32,
    /// The sensor's confidence of each pixel, one byte a pixel of the same
    /// `width × height`, `confidence_stride` bytes per row; NULL: none, every
    /// measured pixel is taken. ARKit's `ARDepthData.confidenceMap`
    /// (`ARConfidenceLevel`: 0 low, 1 medium, 2 high), ARCore's
    /// `acquireRawDepthConfidenceImage` (0–255).
    pub confidence: *const u8,
    /// Bytes readable at `confidence`.
    pub confidence_len: usize,
    /// Bytes per row of `confidence` (≥ `width`).
    pub confidence_stride: usize,
    /// A pixel whose confidence is below this holds no measurement (ARKit:
    /// 1 drops the low-confidence pixels; 0 keeps every pixel).
    pub min_confidence: u8,
}

/// Pinhole intrinsics of the image, pixels (OpenCV convention; the image's
/// width and height are the image's).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct F3locIntrinsics {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x (column), pixels.
    pub cx: f64,
    /// Principal point y (row), pixels.
    pub cy: f64,
}

impl F3locIntrinsics {
    /// The camera of an image of `width` × `height` pixels with these intrinsics.
    fn camera(&self, width: u32, height: u32) -> Intrinsics {
        Intrinsics {
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            width,
            height,
        }
    }
}

/// The tracker's motion since the previous frame: the pose of the current
/// camera in the previous camera's frame, ARKit / ARCore camera axes (x right,
/// y up, looking along −z); translation in metres, rotation a unit quaternion
/// x, y, z, w.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct F3locVioDelta {
    /// Translation, metres.
    pub translation: [f64; 3],
    /// Rotation quaternion x, y, z, w.
    pub rotation: [f64; 4],
}

/// An estimate: the camera on the floorplan (world frame of the map_server
/// YAML: metres, x right, y up, yaw counter-clockwise from +x, radians).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct F3locEstimate {
    /// Frame index (0, 1, ... over accepted frames).
    pub frame: u64,
    /// The frame's timestamp, seconds.
    pub timestamp_s: f64,
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// Heading, radians.
    pub yaw: f64,
    /// Horizontal accuracy (1σ), metres.
    pub horizontal_accuracy_m: f64,
    /// Heading accuracy (1σ), radians.
    pub heading_accuracy_rad: f64,
    /// The state.
    pub state: LocalizationState,
    /// Candidate poses (Localizing).
    pub modes: u32,
    /// Why.
    pub reason: LocalizationReason,
    /// 1 when this frame ran the networks and the measurement update.
    pub keyframe: u8,
    /// 1 when this keyframe's depth came from the multi-view model: fused with
    /// the mono depth, or alone when `multi_view.fuse` is 0; 0 for the mono
    /// model alone, or when not a keyframe. (It sits in what was the struct's
    /// tail padding: the size is unchanged.)
    pub fused: u8,
}

/// A tracker's absolute pose of the camera, `world_from_camera`, as ARKit's
/// `ARCamera.transform` and ARCore's `Camera.getPose()` give it: metres, the
/// camera's axes x right, y up, looking along −z, in a gravity-aligned world
/// with +y up.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct F3locTrackerPose {
    /// The camera's position in the tracker's world, metres.
    pub position: [f64; 3],
    /// Its orientation, a unit quaternion `x, y, z, w`.
    pub rotation: [f64; 4],
}

/// When the multi-view model runs (with the full observation model). See
/// `f3loc::MultiViewPolicy`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct F3locMultiViewPolicy {
    /// The farthest source keyframe must be at least this far from the
    /// keyframe, metres.
    pub min_baseline_m: f64,
    /// No source keyframe may be farther than this, metres.
    pub max_baseline_m: f64,
    /// No source keyframe may be older than this, seconds.
    pub max_age_s: f64,
    /// Non-zero: fuse the multi-view depth with the mono depth (the fusion
    /// model); 0: the multi-view depth alone where it runs.
    pub fuse: u8,
}

impl From<sdk::MultiViewPolicy> for F3locMultiViewPolicy {
    fn from(p: sdk::MultiViewPolicy) -> Self {
        // Destructured, as `mirror_from!` does: a new field must be mirrored.
        let sdk::MultiViewPolicy {
            min_baseline_m,
            max_baseline_m,
            max_age_s,
            fuse,
        } = p;
        F3locMultiViewPolicy {
            min_baseline_m,
            max_baseline_m,
            max_age_s,
            fuse: fuse as u8,
        }
    }
}

impl From<F3locMultiViewPolicy> for sdk::MultiViewPolicy {
    fn from(p: F3locMultiViewPolicy) -> Self {
        sdk::MultiViewPolicy {
            min_baseline_m: p.min_baseline_m,
            max_baseline_m: p.max_baseline_m,
            max_age_s: p.max_age_s,
            fuse: p.fuse != 0,
        }
    }
}

/// Settings of a localizer: `f3loc_config_default(&config, sizeof config)`
/// fills the defaults, then change fields. Later versions append fields, and
/// `struct_size` tells the library how many the caller knows.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct F3locConfig {
    /// `sizeof(F3locConfig)` as the caller compiled it (`f3loc_config_default`
    /// sets it): the library reads this many bytes, and fields past it take
    /// their defaults. Smaller than the first version's size is refused.
    pub struct_size: usize,
    /// The mono model (UTF-8 path): a directory with `mono.json`, or its
    /// manifest; NULL for the default models (`F3LOC_MODEL_DIR`, else
    /// `models/` beside the library or `share/f3loc/models/` of its install
    /// tree).
    pub model_path: *const c_char,
    /// A directory (UTF-8 path) with `mv.json` and `fusion.json`: adds the
    /// multi-view path (the paper's full observation model); NULL (the
    /// default): the mono model alone.
    pub multi_view_path: *const c_char,
    /// The ONNX Runtime library (UTF-8 path), or NULL: `ORT_DYLIB_PATH`, then
    /// beside the library, then beside the executable, then the bare name.
    pub onnxruntime_path: *const c_char,
    /// A DESDF cache file (UTF-8 path), or NULL for none.
    pub desdf_cache_path: *const c_char,
    /// Threads of the network (≥ 1).
    pub threads: u32,
    /// Keyframe after this distance, metres.
    pub keyframe_distance_m: f64,
    /// Keyframe after this rotation, radians.
    pub keyframe_rotation_rad: f64,
    /// Keyframe after this time, seconds.
    pub keyframe_interval_s: f64,
    /// An `F3locDoorModel` value (an integer: any other value is refused with
    /// `F3LOC_STATUS_INVALID_ARGUMENT`).
    pub door_model: u32,
    /// With `F3LOC_DOOR_MODEL_PRIOR`: the prior probability, in [0, 1], that a
    /// door is closed.
    pub door_prior_closed: f64,
    /// The transition's motion noise (negative or non-finite values are
    /// refused with `F3LOC_STATUS_INVALID_ARGUMENT`).
    pub motion_noise: MotionNoiseSettings,
    /// When the multi-view model runs.
    pub multi_view: F3locMultiViewPolicy,
    /// 1: no observation model — the localizer takes scans
    /// (`f3loc_localizer_push_rays`) only, loads no network and needs no ONNX
    /// Runtime, and refuses camera frames; 0 (the default): camera frames.
    pub scans_only: u8,
    // Version 2 (0.1.1): the fields below. A caller compiled against version
    // 1 gets their defaults.
    /// A directory (UTF-8 path, created when missing) to cache DESDFs in, one
    /// file per floorplan named by its checksum (an app's cache directory);
    /// NULL for none. `desdf_cache_path`, when set, wins.
    pub desdf_cache_dir: *const c_char,
    /// Called while the DESDF is built (not when it is loaded from a cache),
    /// from the library's worker threads during `f3loc_localizer_create*`,
    /// with rows done and rows in all and `desdf_progress_user`; NULL for
    /// none. It must not call back into the library.
    pub desdf_progress: F3locProgressCallback,
    /// Passed to `desdf_progress` as is.
    pub desdf_progress_user: *mut std::ffi::c_void,
    // Version 3: the fields below. A caller compiled against an earlier
    // version gets their defaults.
    /// 1 (the default): a floor too large for one dense belief is localized
    /// coarse to fine as `large_floor` says (see
    /// `f3loc_localizer_large_floor`); 0: always densely (the memory budget
    /// may then refuse a large floor).
    pub large_floor_enabled: u8,
    /// How floors too large for one dense belief are localized (out-of-range
    /// values are refused with `F3LOC_STATUS_INVALID_ARGUMENT`, naming the
    /// field).
    pub large_floor: LargeFloorSettings,
    // Version 4: the fields below. A caller compiled against an earlier
    // version gets their defaults.
    /// λ of the likelihood `exp(−‖r̂ − r‖₁ / λ)`, metres (default 5,
    /// positive): fixed when `adaptive_lambda_enabled` is 0, else λ until the
    /// first keyframe's misfit is known.
    pub lambda_m: f64,
    /// 1 (the default): λ follows how well the rays fit the floorplan, as
    /// `adaptive_lambda` says; 0: `lambda_m` throughout.
    pub adaptive_lambda_enabled: u8,
    /// How λ follows the rays' fit (out-of-range values are refused with
    /// `F3LOC_STATUS_INVALID_ARGUMENT`, naming the field).
    pub adaptive_lambda: AdaptiveLambdaSettings,
    // Version 5: the fields below. A caller compiled against an earlier
    // version gets their defaults.
    /// How depth images become rays (`f3loc_localizer_push_depth`,
    /// `f3loc_localizer_push_frame_with_depth`): set `max_range_m` to the
    /// sensor's reach. Out-of-range values are refused with
    /// `F3LOC_STATUS_INVALID_ARGUMENT`, naming the field. Version 6 appended
    /// `depth.fused_weight` (the struct's last field): a version-5 caller
    /// gets its default.
    pub depth: DepthSensorSettings,
}

/// A DESDF build's progress: `(done, total, user)`, rows of the grid's
/// orientation planes; `done` reaches `total` at the end.
pub type F3locProgressCallback =
    Option<unsafe extern "C" fn(done: u64, total: u64, user: *mut std::ffi::c_void)>;

const MAGIC: u64 = 0x6633_6c6f_635f_6c7a; // "f3loc_lz"

/// The size of the first version of [`F3locConfig`] (up to `scans_only`, with
/// its padding): a smaller `struct_size` is refused.
const CONFIG_V1_SIZE: usize = std::mem::offset_of!(F3locConfig, desdf_cache_dir);

/// An opaque localizer handle.
pub struct F3locLocalizer {
    magic: u64,
    inner: Localizer,
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

/// A failed call: its status and message.
type Failure = (F3locStatus, String);

fn cstring(s: &str) -> CString {
    CString::new(s.replace('\0', " ")).unwrap_or_default()
}

fn set_last_error(m: &str) {
    LAST_ERROR.with(|e| *e.borrow_mut() = cstring(m));
}

fn status_of(e: &Error) -> F3locStatus {
    match ErrorClass::of(e) {
        ErrorClass::InvalidArgument => F3locStatus::InvalidArgument,
        ErrorClass::Io => F3locStatus::Io,
        ErrorClass::Map => F3locStatus::Map,
        ErrorClass::MemoryBudget => F3locStatus::MemoryBudget,
        ErrorClass::Model => F3locStatus::Model,
    }
}

/// Runs `f`, catching a panic, and records a failure's message for this
/// thread (`f3loc_last_error`).
fn guard(f: impl FnOnce() -> Result<(), Failure>) -> F3locStatus {
    let (status, msg) = match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => return F3locStatus::Ok,
        Ok(Err((s, m))) => (s, m),
        Err(p) => {
            let m = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            (F3locStatus::Panic, format!("internal error: {m}"))
        }
    };
    set_last_error(&msg);
    status
}

fn err(e: Error) -> Failure {
    (status_of(&e), e.to_string())
}

fn null(name: &str) -> Failure {
    (F3locStatus::NullPointer, format!("`{name}` is NULL"))
}

/// An opaque handle type: its magic number (cleared on destroy) and names.
trait Handle {
    const MAGIC: u64;
    /// The argument's name in errors.
    const ARG: &'static str;
    /// What it is, in errors.
    const WHAT: &'static str;
    fn magic(&self) -> u64;
    /// Clears the magic number (on destroy).
    fn clear_magic(&mut self);
}

impl Handle for F3locLocalizer {
    const MAGIC: u64 = MAGIC;
    const ARG: &'static str = "localizer";
    const WHAT: &'static str = "localizer";
    fn magic(&self) -> u64 {
        self.magic
    }
    fn clear_magic(&mut self) {
        self.magic = 0;
    }
}

/// The handle `h` points to, checked.
///
/// # Safety
/// `h` is NULL or points to a `T` made by its create function (a destroyed
/// one is detected by its cleared magic number only while its memory has not
/// been reused).
unsafe fn live<'a, T: Handle>(h: *const T) -> Result<&'a T, Failure> {
    // SAFETY: the caller's contract: NULL or a live handle.
    let r = unsafe { h.as_ref() }.ok_or_else(|| null(T::ARG))?;
    if r.magic() != T::MAGIC {
        return Err((
            F3locStatus::InvalidHandle,
            format!("not a live {} (destroyed?)", T::WHAT),
        ));
    }
    Ok(r)
}

/// Frees the handle `h` made by `Box::into_raw`; NULL and a detected dead
/// handle are ignored.
///
/// # Safety
/// `h` is NULL or a live handle that no other call is using and that is not
/// used again.
unsafe fn destroy<T: Handle>(h: *mut T) {
    if h.is_null() {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: a live handle, used by no other call (the contract).
        let r = unsafe { &mut *h };
        if r.magic() != T::MAGIC {
            return; // already destroyed (best effort; undefined behaviour)
        }
        r.clear_magic();
        // SAFETY: made by `Box::into_raw` in its create call, freed once.
        drop(unsafe { Box::from_raw(h) });
    }));
}

/// The localizer behind `h`.
///
/// # Safety
/// As [`live`].
unsafe fn handle<'a>(h: *const F3locLocalizer) -> Result<&'a F3locLocalizer, Failure> {
    // SAFETY: the caller's contract.
    unsafe { live(h) }
}

/// Runs `f` on the localizer behind `h` (see [`guard`]).
///
/// # Safety
/// As [`handle`].
unsafe fn with_handle(
    h: *const F3locLocalizer,
    f: impl FnOnce(&Localizer) -> Result<(), Failure>,
) -> F3locStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let hd = unsafe { handle(h) }?;
        f(&hd.inner)
    })
}

/// A C string argument as a path: `None` for NULL.
///
/// # Safety
/// `p` is NULL or a NUL-terminated string.
unsafe fn opt_path(p: *const c_char, name: &str) -> Result<Option<PathBuf>, Failure> {
    if p.is_null() {
        return Ok(None);
    }
    // SAFETY: not NULL, and NUL-terminated (the caller's contract).
    let s = unsafe { CStr::from_ptr(p) }.to_str().map_err(|_| {
        (
            F3locStatus::InvalidArgument,
            format!("`{name}` is not UTF-8"),
        )
    })?;
    Ok(Some(PathBuf::from(s)))
}

/// Writes `v` to `out` when `out` is not NULL.
///
/// # Safety
/// `out` is NULL or valid for writes of a `T`.
unsafe fn put<T>(out: *mut T, v: T) {
    // SAFETY: the caller's contract.
    if let Some(o) = unsafe { out.as_mut() } {
        *o = v;
    }
}

fn to_c(l: &Location) -> F3locEstimate {
    let (state, modes, reason) = state_of(l);
    F3locEstimate {
        frame: l.frame,
        timestamp_s: l.timestamp_s,
        x: l.pose.x,
        y: l.pose.y,
        yaw: l.pose.yaw,
        horizontal_accuracy_m: l.horizontal_accuracy_m,
        heading_accuracy_rad: l.heading_accuracy_rad,
        state,
        modes,
        reason,
        keyframe: l.keyframe as u8,
        fused: l.fused as u8,
    }
}

/// Makes a localizer for `map_yaml` with `config` into `*out` (NULL on failure).
///
/// # Safety
/// `map_yaml` NULL or a NUL-terminated string; `out` NULL or valid for writes.
unsafe fn create(
    map_yaml: *const c_char,
    config: impl FnOnce() -> Result<LocalizerConfig, Failure>,
    out: *mut *mut F3locLocalizer,
) -> F3locStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        create_with(out, || {
            // SAFETY: the contract on `map_yaml`.
            let map = opt_path(map_yaml, "map_yaml")?.ok_or_else(|| null("map_yaml"))?;
            Localizer::from_map_file(&map, config()?).map_err(err)
        })
    }
}

/// Makes a localizer with `make` into `*out` (NULL on failure).
///
/// # Safety
/// `out` NULL or valid for writes.
unsafe fn create_with(
    out: *mut *mut F3locLocalizer,
    make: impl FnOnce() -> Result<Localizer, Failure>,
) -> F3locStatus {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        // SAFETY: `out` is not NULL and, by the contract, valid for writes.
        unsafe { *out = std::ptr::null_mut() };
        crate::logging::install();
        let loc = make()?;
        let h = Box::new(F3locLocalizer {
            magic: MAGIC,
            inner: loc,
        });
        // SAFETY: as above.
        unsafe { *out = Box::into_raw(h) };
        Ok(())
    })
}

/// A session being recorded (`f3loc_recorder_create`): what an app pushes,
/// written in the recording format `f3loc replay` reads.
pub struct F3locRecorder {
    inner: std::sync::Mutex<Option<sdk::recording::RecordingWriter>>,
}

/// Starts a recording in the directory `dir` (created; UTF-8 path) of a
/// camera with `intrinsics` and images of `width` × `height`, stored as JPEG
/// of `jpeg_quality` (1–100) or PNG (0). On failure `*out` is NULL and
/// `f3loc_last_error()` says why. Give it back with `f3loc_recorder_finish`.
///
/// # Safety
/// `dir` is NULL or NUL-terminated; `intrinsics` NULL or valid for reads;
/// `out` NULL or valid for writes.
#[no_mangle]
pub unsafe extern "C" fn f3loc_recorder_create(
    dir: *const c_char,
    intrinsics: *const F3locIntrinsics,
    width: u32,
    height: u32,
    jpeg_quality: u32,
    out: *mut *mut F3locRecorder,
) -> F3locStatus {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        // SAFETY: not NULL, valid for writes (the contract).
        unsafe { *out = std::ptr::null_mut() };
        // SAFETY: the contract on `dir` and `intrinsics`.
        let dir = unsafe { opt_path(dir, "dir") }?.ok_or_else(|| null("dir"))?;
        // SAFETY: as above.
        let k = unsafe { intrinsics.as_ref() }.ok_or_else(|| null("intrinsics"))?;
        let camera = k.camera(width, height);
        let mut header = sdk::recording::Header::new(camera);
        header.source = Some(format!(
            "f3loc {} C ABI recorder",
            env!("CARGO_PKG_VERSION")
        ));
        let format = match jpeg_quality {
            0 => sdk::recording::ImageFormat::Png,
            q => sdk::recording::ImageFormat::Jpeg(q.min(100) as u8),
        };
        let w = sdk::recording::RecordingWriter::create(&dir, &header, format).map_err(err)?;
        let r = Box::new(F3locRecorder {
            inner: std::sync::Mutex::new(Some(w)),
        });
        // SAFETY: as above.
        unsafe { *out = Box::into_raw(r) };
        Ok(())
    })
}

/// Appends a frame: the image (of the recorder's size, any pixel format),
/// the IMU's gravity (3 doubles, camera frame) and the tracker's absolute
/// pose. Refused input writes nothing.
///
/// # Safety
/// `recorder` is NULL or a live recorder; `image`, `gravity` (3 doubles)
/// and `world_from_camera` NULL or valid for reads, `image`'s planes valid
/// for their lengths.
#[no_mangle]
pub unsafe extern "C" fn f3loc_recorder_push(
    recorder: *const F3locRecorder,
    timestamp_s: f64,
    image: *const F3locImage,
    gravity: *const f64,
    world_from_camera: *const F3locTrackerPose,
) -> F3locStatus {
    guard(|| {
        // SAFETY: the contract above; each pointer is checked for NULL first.
        let (r, img, g, p) = unsafe {
            (
                recorder.as_ref().ok_or_else(|| null("recorder"))?,
                image.as_ref().ok_or_else(|| null("image"))?,
                gravity
                    .cast::<[f64; 3]>()
                    .as_ref()
                    .ok_or_else(|| null("gravity"))?,
                world_from_camera
                    .as_ref()
                    .ok_or_else(|| null("world_from_camera"))?,
            )
        };
        // SAFETY: `img`'s planes are valid for their lengths (the contract).
        let view = unsafe { image_view(img) }?;
        let pose = sdk::VioPose {
            p: p.position,
            q: p.rotation,
        };
        let mut w = r.inner.lock().unwrap_or_else(|e| e.into_inner());
        let w = w.as_mut().ok_or_else(|| {
            (
                F3locStatus::InvalidHandle,
                "the recorder is finished".to_string(),
            )
        })?;
        w.push(timestamp_s, &view, *g, &pose).map_err(err)
    })
}

/// Ends a recording: flushes it and frees the recorder (NULL is ignored).
/// Returns the status of the flush.
///
/// # Safety
/// `recorder` is NULL or a live recorder, not used again afterwards.
#[no_mangle]
pub unsafe extern "C" fn f3loc_recorder_finish(recorder: *mut F3locRecorder) -> F3locStatus {
    guard(|| {
        if recorder.is_null() {
            return Ok(());
        }
        // SAFETY: a live recorder from f3loc_recorder_create (the contract),
        // owned again here.
        let r = unsafe { Box::from_raw(recorder) };
        let w = r.inner.lock().unwrap_or_else(|e| e.into_inner()).take();
        match w {
            Some(w) => w.finish().map_err(err),
            None => Ok(()),
        }
    })
}

/// A log sink: `level` 1 error … 5 trace, `target` the module, `message` the
/// line (both NUL-terminated, valid during the call), `user` as given to
/// `f3loc_set_log_callback`.
pub type F3locLogCallback = Option<
    unsafe extern "C" fn(
        level: u32,
        target: *const c_char,
        message: *const c_char,
        user: *mut std::ffi::c_void,
    ),
>;

/// Sends the library's log lines to `callback` (NULL: stop): `level` 1
/// error, 2 warning, 3 info, 4 debug, 5 trace; `target` the module and
/// `message` the line, NUL-terminated and valid during the call; `user` as
/// given here. Lines above `max_level` (0: none … 5: all) are not made. The
/// callback may be called from any thread, also during another f3loc call,
/// and must not call f3loc. On Android the lines also go to logcat.
#[no_mangle]
pub extern "C" fn f3loc_set_log_callback(
    callback: F3locLogCallback,
    user: *mut std::ffi::c_void,
    max_level: u32,
) {
    crate::logging::set_c_callback(callback, user, max_level);
}

/// Imports the IMDF archive `imdf_path` (a directory of `*.geojson` or the
/// `.zip`; UTF-8 path) into `out_dir` (created): one map_server floorplan
/// per level, placed on Earth, and `out_dir/venue.yaml` listing them with
/// their ordinals and connectors (docs/venues.md). `resolution_m`: metres
/// per cell (0: the default 0.1). `*levels_out` (may be NULL) gets the number
/// of levels written. A localizer is then made from a level's YAML.
///
/// # Safety
/// `imdf_path` and `out_dir` are NULL or NUL-terminated; `levels_out` is
/// NULL or valid for writes.
#[no_mangle]
pub unsafe extern "C" fn f3loc_import_imdf(
    imdf_path: *const c_char,
    out_dir: *const c_char,
    resolution_m: f64,
    levels_out: *mut u32,
) -> F3locStatus {
    guard(|| {
        // SAFETY: the contract on the two paths.
        let imdf = unsafe { opt_path(imdf_path, "imdf_path") }?.ok_or_else(|| null("imdf_path"))?;
        // SAFETY: as above.
        let out = unsafe { opt_path(out_dir, "out_dir") }?.ok_or_else(|| null("out_dir"))?;
        let options = sdk::ImdfOptions {
            resolution_m: if resolution_m == 0.0 {
                sdk::ImdfOptions::default().resolution_m
            } else {
                resolution_m
            },
            ..Default::default()
        };
        let (venue, _) =
            sdk::Venue::from_imdf(&imdf, &options, &sdk::LargeFloorPolicy::default().budget())
                .map_err(err)?;
        venue.save(&out).map_err(err)?;
        if !levels_out.is_null() {
            // SAFETY: not NULL, valid for writes (the contract).
            unsafe { *levels_out = venue.levels.len() as u32 };
        }
        Ok(())
    })
}

/// The library's version, e.g. "0.1.0" (static storage).
#[no_mangle]
pub extern "C" fn f3loc_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// The name of a status, e.g. "F3LOC_STATUS_IO: a file could not be read or
/// written" (static storage, UTF-8); "unknown status" for a value outside
/// `F3locStatus`.
#[no_mangle]
pub extern "C" fn f3loc_status_string(status: u32) -> *const c_char {
    let s: &'static std::ffi::CStr = match status {
        0 => c"F3LOC_STATUS_OK: success",
        1 => c"F3LOC_STATUS_INVALID_ARGUMENT: an argument is out of range; nothing changed",
        2 => c"F3LOC_STATUS_NULL_POINTER: a required pointer was NULL",
        3 => c"F3LOC_STATUS_INVALID_HANDLE: not a live localizer",
        4 => c"F3LOC_STATUS_IO: a file could not be read or written",
        5 => c"F3LOC_STATUS_MAP: the floorplan is invalid",
        6 => c"F3LOC_STATUS_MODEL: a model or ONNX Runtime could not be loaded or run",
        7 => c"F3LOC_STATUS_MEMORY_BUDGET: the floorplan needs more memory than the budget",
        8 => c"F3LOC_STATUS_CONFIG: the configuration is invalid",
        9 => c"F3LOC_STATUS_PANIC: an internal error",
        _ => c"unknown status",
    };
    s.as_ptr()
}

/// Fills `config` with the defaults: the first `struct_size` bytes (pass
/// `sizeof(F3locConfig)`), `config->struct_size` included.
/// `F3LOC_STATUS_NULL_POINTER` for NULL, `F3LOC_STATUS_INVALID_ARGUMENT` for a
/// size smaller than the first version's.
///
/// # Safety
/// `config` is NULL or valid for writes of `struct_size` bytes.
#[no_mangle]
pub unsafe extern "C" fn f3loc_config_default(
    config: *mut F3locConfig,
    struct_size: usize,
) -> F3locStatus {
    guard(|| {
        if config.is_null() {
            return Err(null("config"));
        }
        if struct_size < CONFIG_V1_SIZE {
            return Err((
                F3locStatus::InvalidArgument,
                format!("struct_size: {struct_size} bytes is smaller than an F3locConfig ({CONFIG_V1_SIZE})"),
            ));
        }
        let d = config_of(&Settings::default(), struct_size);
        // SAFETY: `config` is not NULL and valid for `struct_size` bytes, of
        // which the library's own struct is the first
        // `min(struct_size, size_of::<F3locConfig>())`; any tail (a newer
        // header's fields) is left as it is.
        unsafe {
            std::ptr::copy_nonoverlapping(
                (&d as *const F3locConfig).cast::<u8>(),
                config.cast::<u8>(),
                struct_size.min(std::mem::size_of::<F3locConfig>()),
            )
        };
        Ok(())
    })
}

/// The C struct of `d`, with `struct_size`.
fn config_of(d: &Settings, struct_size: usize) -> F3locConfig {
    F3locConfig {
        struct_size,
        model_path: std::ptr::null(),
        multi_view_path: std::ptr::null(),
        onnxruntime_path: std::ptr::null(),
        desdf_cache_path: std::ptr::null(),
        threads: d.threads,
        keyframe_distance_m: d.keyframe_distance_m,
        keyframe_rotation_rad: d.keyframe_rotation_rad,
        keyframe_interval_s: d.keyframe_interval_s,
        door_model: d.door_model as u32,
        door_prior_closed: d.door_prior_closed,
        motion_noise: d.motion_noise,
        multi_view: d.multi_view.into(),
        scans_only: d.scans_only as u8,
        desdf_cache_dir: std::ptr::null(),
        desdf_progress: None,
        desdf_progress_user: std::ptr::null_mut(),
        large_floor_enabled: d.large_floor.is_some() as u8,
        large_floor: d
            .large_floor
            .unwrap_or_else(|| sdk::LargeFloorPolicy::default().into()),
        lambda_m: d.lambda_m,
        adaptive_lambda_enabled: d.adaptive_lambda.is_some() as u8,
        adaptive_lambda: d
            .adaptive_lambda
            .unwrap_or_else(|| sdk::AdaptiveLambda::default().into()),
        depth: d.depth,
    }
}

/// The C progress callback and its user pointer, callable from the DESDF
/// builder's worker threads.
struct CProgress {
    callback: unsafe extern "C" fn(u64, u64, *mut std::ffi::c_void),
    user: *mut std::ffi::c_void,
}

// SAFETY: the caller of `f3loc_localizer_create*` hands the callback and its
// user pointer to the library for calls from its worker threads (the
// `desdf_progress` contract in the header); the library only passes the
// pointer back.
unsafe impl Send for CProgress {}
// SAFETY: as for Send: the pointer is never dereferenced by the library.
unsafe impl Sync for CProgress {}

impl CProgress {
    fn report(&self, p: sdk::Progress) {
        // SAFETY: the caller's function, called as the header documents it.
        unsafe { (self.callback)(p.done as u64, p.total as u64, self.user) }
    }
}

/// The settings in a caller's `F3locConfig`: its first `struct_size` bytes
/// over the defaults.
///
/// # Safety
/// `config` is NULL or points to an `F3locConfig` whose `struct_size` bytes
/// are readable, with its paths NULL or NUL-terminated strings.
unsafe fn settings_of(config: *const F3locConfig) -> Result<Settings, Failure> {
    if config.is_null() {
        return Ok(Settings::default());
    }
    // SAFETY: not NULL; `struct_size` is the struct's first field, readable
    // by the contract.
    let size = unsafe { std::ptr::addr_of!((*config).struct_size).read_unaligned() };
    if size < CONFIG_V1_SIZE {
        return Err((
            F3locStatus::InvalidArgument,
            format!(
                "config->struct_size: {size} bytes is smaller than an F3locConfig ({CONFIG_V1_SIZE}); fill it with f3loc_config_default(&config, sizeof config)"
            ),
        ));
    }
    let mut c = config_of(&Settings::default(), size);
    // SAFETY: `size` bytes of `*config` are readable (the contract); the
    // library's own struct takes the first `min(size, size_of)` of them.
    unsafe {
        std::ptr::copy_nonoverlapping(
            config.cast::<u8>(),
            (&mut c as *mut F3locConfig).cast::<u8>(),
            size.min(std::mem::size_of::<F3locConfig>()),
        )
    };
    // SAFETY: the five paths are NULL or NUL-terminated (the contract).
    let (model_path, multi_view_path, onnxruntime_path, desdf_cache_path, desdf_cache_dir) = unsafe {
        (
            opt_path(c.model_path, "model_path")?,
            opt_path(c.multi_view_path, "multi_view_path")?,
            opt_path(c.onnxruntime_path, "onnxruntime_path")?,
            opt_path(c.desdf_cache_path, "desdf_cache_path")?,
            opt_path(c.desdf_cache_dir, "desdf_cache_dir")?,
        )
    };
    let desdf_progress = c.desdf_progress.map(|callback| {
        let p = CProgress {
            callback,
            user: c.desdf_progress_user,
        };
        sdk::DesdfProgress::new(move |v| p.report(v))
    });
    Ok(Settings {
        model_path,
        multi_view_path,
        onnxruntime_path,
        desdf_cache_path,
        desdf_cache_dir,
        desdf_progress,
        threads: c.threads,
        keyframe_distance_m: c.keyframe_distance_m,
        keyframe_rotation_rad: c.keyframe_rotation_rad,
        keyframe_interval_s: c.keyframe_interval_s,
        door_model: DoorHandling::from_code(c.door_model, "door_model").map_err(err)?,
        door_prior_closed: c.door_prior_closed,
        motion_noise: c.motion_noise,
        multi_view: c.multi_view.into(),
        scans_only: c.scans_only != 0,
        large_floor: (c.large_floor_enabled != 0).then_some(c.large_floor),
        lambda_m: c.lambda_m,
        adaptive_lambda: (c.adaptive_lambda_enabled != 0).then_some(c.adaptive_lambda),
        depth: c.depth,
    })
}

/// Creates a localizer for the floorplan `map_yaml` (a map_server YAML, UTF-8
/// path) with `config` (NULL: the defaults). On success `*out` is the handle;
/// on failure it is NULL and `f3loc_last_error()` says why.
///
/// # Safety
/// `map_yaml` is NULL or a NUL-terminated string; `config` is NULL or an
/// `F3locConfig` filled by `f3loc_config_default` (its `struct_size` bytes
/// readable, its paths NULL or NUL-terminated); `out` is NULL or valid for
/// writes of a pointer.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_create(
    map_yaml: *const c_char,
    config: *const F3locConfig,
    out: *mut *mut F3locLocalizer,
) -> F3locStatus {
    // SAFETY: the contract above, which `create` and `settings_of` need.
    unsafe { create(map_yaml, || Ok(settings_of(config)?.config()), out) }
}

/// A read-only byte buffer: `len` bytes at `data` (NULL with `len` 0: none).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct F3locBytes {
    /// The first byte, or NULL for none.
    pub data: *const u8,
    /// Number of bytes.
    pub len: usize,
}

/// The bytes of `b`, `None` when `data` is NULL; `name` in errors.
///
/// # Safety
/// `b.data` is NULL or valid for reads of `b.len` bytes for `'a`.
unsafe fn bytes_of<'a>(b: &F3locBytes, name: &str) -> Result<Option<&'a [u8]>, Failure> {
    if b.data.is_null() {
        return if b.len == 0 {
            Ok(None)
        } else {
            Err(null(name))
        };
    }
    // SAFETY: not NULL, `len` bytes readable (the contract).
    Ok(Some(unsafe { std::slice::from_raw_parts(b.data, b.len) }))
}

/// Creates a localizer from a floorplan held in memory (an app's assets or
/// bundle): `map_yaml`, the map_server YAML's text (UTF-8, NUL-terminated);
/// `image`, the bytes of the image it names (PNG or JPEG); `doors`, those of
/// its door layer (`{NULL, 0}` when it has none). The YAML's file names are
/// not opened. `model_manifest` (the mono model's `mono.json` text, or NULL)
/// with `model_onnx` (its ONNX bytes) gives the model from memory too;
/// NULL and `{NULL, 0}` take `config->model_path` (or the default models).
/// `config` NULL: the defaults. On failure `*out` is NULL and
/// `f3loc_last_error()` says why.
///
/// # Safety
/// `map_yaml` and `model_manifest` are NULL or NUL-terminated; each
/// `F3locBytes` is `{NULL, 0}` or `len` readable bytes at `data`; `config`
/// as for `f3loc_localizer_create`; `out` NULL or valid for writes.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_create_from_memory(
    map_yaml: *const c_char,
    image: F3locBytes,
    doors: F3locBytes,
    config: *const F3locConfig,
    model_manifest: *const c_char,
    model_onnx: F3locBytes,
    out: *mut *mut F3locLocalizer,
) -> F3locStatus {
    // SAFETY: the contract above: every pointer is checked for NULL before
    // it is read and is valid for what is read when it is not.
    unsafe {
        create_with(out, || {
            let text = |p: *const c_char, name: &str| -> Result<Option<String>, Failure> {
                if p.is_null() {
                    return Ok(None);
                }
                CStr::from_ptr(p)
                    .to_str()
                    .map(|s| Some(s.to_string()))
                    .map_err(|_| (F3locStatus::InvalidArgument, format!("{name} is not UTF-8")))
            };
            let yaml = text(map_yaml, "map_yaml")?.ok_or_else(|| null("map_yaml"))?;
            let image = bytes_of(&image, "image")?.ok_or_else(|| null("image"))?;
            let doors = bytes_of(&doors, "doors")?;
            let mut cfg = settings_of(config)?.config();
            match (
                text(model_manifest, "model_manifest")?,
                bytes_of(&model_onnx, "model_onnx")?,
            ) {
                (Some(m), Some(o)) => {
                    cfg.use_model_bytes(sdk::model::ModelBytes::new(m, o.to_vec()))
                }
                (None, None) => {}
                (Some(_), None) => return Err(null("model_onnx")),
                (None, Some(_)) => return Err(null("model_manifest")),
            }
            Localizer::from_map_bytes(&yaml, image, doors, cfg).map_err(err)
        })
    }
}

/// Creates a localizer with the configuration in the JSON file `config_json`
/// (what `f3loc default-config` prints: any subset of its fields at any level;
/// the rest keeps the defaults; an unknown setting is refused with
/// `F3LOC_STATUS_CONFIG`, naming it).
///
/// # Safety
/// `map_yaml` and `config_json` are NULL or NUL-terminated strings; `out` is
/// NULL or valid for writes of a pointer.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_create_from_file(
    map_yaml: *const c_char,
    config_json: *const c_char,
    out: *mut *mut F3locLocalizer,
) -> F3locStatus {
    let read = || -> Result<LocalizerConfig, Failure> {
        // SAFETY: the contract on `config_json`.
        let p =
            unsafe { opt_path(config_json, "config_json") }?.ok_or_else(|| null("config_json"))?;
        let text = std::fs::read_to_string(&p)
            .map_err(|e| (F3locStatus::Io, format!("{}: {e}", p.display())))?;
        LocalizerConfig::from_json(&text)
            .map_err(|e| (F3locStatus::Config, format!("{}: {e}", p.display())))
    };
    // SAFETY: the contract above.
    unsafe { create(map_yaml, read, out) }
}

/// Frees a localizer. NULL is ignored. See the header's threading rules.
///
/// # Safety
/// `localizer` is NULL or a handle from `f3loc_localizer_create*` that no
/// other call is using and that is not used again.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_destroy(localizer: *mut F3locLocalizer) {
    // SAFETY: the contract above.
    unsafe { destroy(localizer) }
}

/// The message of the calling thread's last failed call (empty if none),
/// UTF-8; valid until this thread's next failing call. `localizer` is not
/// read: the message is per thread, whichever handle failed. (Kept for
/// callers of earlier versions; `f3loc_last_error` is the same.)
#[no_mangle]
pub extern "C" fn f3loc_localizer_last_error(localizer: *const F3locLocalizer) -> *const c_char {
    let _ = localizer;
    f3loc_last_error()
}

/// The message of the calling thread's last failed call (empty if none),
/// UTF-8; valid until this thread's next failing call.
#[no_mangle]
pub extern "C" fn f3loc_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// A short hint a UI can show for `reason`, an `F3locReason` value (static
/// storage, UTF-8; an empty string for a value outside the enum).
#[no_mangle]
pub extern "C" fn f3loc_reason_hint(reason: u32) -> *const c_char {
    match LocalizationReason::from_code(reason) {
        Some(r) => r.to_sdk().hint_c().as_ptr(),
        None => c"".as_ptr(),
    }
}

/// The image view of `img`.
///
/// # Safety
/// `img.data` is NULL or valid for reads of `img.data_len` bytes, and
/// `img.chroma` NULL or valid for reads of `img.chroma_len` bytes, for `'a`.
unsafe fn image_view<'a>(img: &F3locImage) -> Result<ImageView<'a>, Failure> {
    if img.data.is_null() {
        return Err(null("image.data"));
    }
    const RGBA8: u32 = F3locPixelFormat::Rgba8 as u32;
    const RGB8: u32 = F3locPixelFormat::Rgb8 as u32;
    const BGRA8: u32 = F3locPixelFormat::Bgra8 as u32;
    const NV12: u32 = F3locPixelFormat::Nv12 as u32;
    const NV21: u32 = F3locPixelFormat::Nv21 as u32;
    let format = match img.format {
        RGBA8 => PixelFormat::Rgba8,
        RGB8 => PixelFormat::Rgb8,
        BGRA8 => PixelFormat::Bgra8,
        NV12 => PixelFormat::Nv12,
        NV21 => PixelFormat::Nv21,
        other => {
            return Err((
                F3locStatus::InvalidArgument,
                format!("image.format: {other} is not an F3locPixelFormat (0 ..= 4)"),
            ))
        }
    };
    // SAFETY: not NULL; `data_len` readable bytes (the contract).
    let data = unsafe { std::slice::from_raw_parts(img.data, img.data_len) };
    if format.is_yuv() && !img.chroma.is_null() {
        // SAFETY: not NULL; `chroma_len` readable bytes (the contract).
        let uv = unsafe { std::slice::from_raw_parts(img.chroma, img.chroma_len) };
        ImageView::semi_planar(
            data,
            img.stride,
            uv,
            img.chroma_stride,
            img.width,
            img.height,
            format,
        )
        .map_err(err)
    } else {
        ImageView::new(data, img.width, img.height, img.stride, format).map_err(err)
    }
}

/// The frame and the tracker motion of a `push_frame` call, each pointer
/// checked for NULL.
///
/// # Safety
/// `image`, `intrinsics` and `motion` are NULL or valid for reads, and
/// `image`'s planes valid for their lengths, for `'a`; `gravity` is NULL or
/// valid for reads of 3 doubles.
unsafe fn frame_args<'a>(
    timestamp_s: f64,
    image: *const F3locImage,
    intrinsics: *const F3locIntrinsics,
    gravity: *const f64,
    motion: *const F3locVioDelta,
) -> Result<(CameraFrame<'a>, VioDelta), Failure> {
    // SAFETY: the contract above; each pointer is checked for NULL first.
    unsafe {
        let img = image.as_ref().ok_or_else(|| null("image"))?;
        let k = intrinsics.as_ref().ok_or_else(|| null("intrinsics"))?;
        let g = gravity
            .cast::<[f64; 3]>()
            .as_ref()
            .ok_or_else(|| null("gravity"))?;
        let m = motion.as_ref().ok_or_else(|| null("motion"))?;
        let frame = CameraFrame {
            timestamp_s,
            image: image_view(img)?,
            camera: k.camera(img.width, img.height),
            gravity: *g,
        };
        let delta = VioDelta {
            translation: m.translation,
            rotation: m.rotation,
        };
        Ok((frame, delta))
    }
}

/// Processes a frame. `gravity`: 3 doubles, IMU gravity in the image's camera
/// frame (x right, y down, z forward), any magnitude. `motion`: the tracker's
/// motion since the previous frame (ignored on the first). On success `*out`
/// (if not NULL) receives the estimate. On failure nothing changed.
///
/// # Safety
/// `localizer` is NULL or a live handle; `image`, `intrinsics` and `motion`
/// are NULL or valid for reads, and `image`'s planes valid for their lengths;
/// `gravity` is NULL or valid for reads of 3 doubles; `out` is NULL or valid
/// for writes.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_push_frame(
    localizer: *const F3locLocalizer,
    timestamp_s: f64,
    image: *const F3locImage,
    intrinsics: *const F3locIntrinsics,
    gravity: *const f64,
    motion: *const F3locVioDelta,
    out: *mut F3locEstimate,
) -> F3locStatus {
    // SAFETY: the contract above: each pointer is checked for NULL before it
    // is read, and is valid for what is read when it is not.
    unsafe {
        with_handle(localizer, |loc| {
            let (frame, delta) = frame_args(timestamp_s, image, intrinsics, gravity, motion)?;
            let l = loc.push_frame(&frame, &delta).map_err(err)?;
            put(out, to_c(&l));
            Ok(())
        })
    }
}

/// The depth image of a `push_depth` call, checked: format, alignment,
/// stride and size, and its confidence plane's where it has one.
///
/// # Safety
/// `d.data` is NULL or valid for reads of `d.data_len` bytes for `'a`, and
/// `d.confidence` NULL or valid for reads of `d.confidence_len` bytes.
unsafe fn depth_view<'a>(d: &F3locDepthImage) -> Result<sdk::DepthImage<'a>, Failure> {
    if d.data.is_null() {
        return Err(null("depth.data"));
    }
    let (size, align) = match d.format {
        0 => (4, std::mem::align_of::<f32>()),
        1 => (2, std::mem::align_of::<u16>()),
        other => {
            return Err((
                F3locStatus::InvalidArgument,
                format!("depth.format: {other} is not an F3locDepthFormat (0 or 1)"),
            ))
        }
    };
    if !(d.data as usize).is_multiple_of(align) || !d.stride.is_multiple_of(size) {
        return Err((
            F3locStatus::InvalidArgument,
            format!(
                "depth: the data must be aligned to and the stride ({} bytes) a multiple of the pixel's {size} bytes",
                d.stride
            ),
        ));
    }
    let (n, stride) = (d.data_len / size, d.stride / size);
    // SAFETY: not NULL, aligned, `data_len` readable bytes (the contract).
    let pixels = unsafe {
        if size == 4 {
            sdk::DepthPixels::Metres(std::slice::from_raw_parts(d.data.cast::<f32>(), n))
        } else {
            sdk::DepthPixels::Millimetres(std::slice::from_raw_parts(d.data.cast::<u16>(), n))
        }
    };
    let image = sdk::DepthImage::new(pixels, d.width, d.height, stride).map_err(err)?;
    if d.confidence.is_null() {
        return Ok(image);
    }
    // SAFETY: not NULL, `confidence_len` readable bytes (the contract).
    let confidence = unsafe { std::slice::from_raw_parts(d.confidence, d.confidence_len) };
    image
        .with_confidence(confidence, d.confidence_stride, d.min_confidence)
        .map_err(err)
}

/// Processes a depth sensor's image in place of a camera frame (a phone's
/// LiDAR or time-of-flight camera, ARCore's Depth API, a headset's depth
/// camera): the rays are the farthest vertical surfaces it sees, no network
/// runs, and a localizer of scans only takes it too. `intrinsics`: the
/// depth image's (for ARKit's depth map, the colour camera's scaled to it).
/// `gravity`: 3 doubles, IMU gravity in the depth image's camera frame (x
/// right, y down, z forward), any magnitude. `camera_height_m`: the camera's
/// height above the floor in metres when the app knows it (ARKit's and
/// ARCore's floor plane), 0 when not (the floor in view is used). `motion`:
/// the tracker's motion since the previous frame (ignored on the first). On
/// success `*out` (if not NULL) receives the estimate. On failure nothing
/// changed.
///
/// # Safety
/// `localizer` is NULL or a live handle; `depth`, `intrinsics` and `motion`
/// are NULL or valid for reads, and `depth`'s data (and confidence, when
/// not NULL) valid for their lengths; `gravity` is NULL or valid for reads
/// of 3 doubles; `out` is NULL or valid for writes.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn f3loc_localizer_push_depth(
    localizer: *const F3locLocalizer,
    timestamp_s: f64,
    depth: *const F3locDepthImage,
    intrinsics: *const F3locIntrinsics,
    gravity: *const f64,
    camera_height_m: f64,
    motion: *const F3locVioDelta,
    out: *mut F3locEstimate,
) -> F3locStatus {
    // SAFETY: the contract above: each pointer is checked for NULL before it
    // is read, and is valid for what is read when it is not.
    unsafe {
        with_handle(localizer, |loc| {
            let g = gravity
                .cast::<[f64; 3]>()
                .as_ref()
                .ok_or_else(|| null("gravity"))?;
            let frame = depth_args(
                timestamp_s,
                depth,
                intrinsics,
                "intrinsics",
                *g,
                camera_height_m,
            )?;
            let m = motion.as_ref().ok_or_else(|| null("motion"))?;
            let delta = VioDelta {
                translation: m.translation,
                rotation: m.rotation,
            };
            let l = loc.push_depth(&frame, &delta).map_err(err)?;
            put(out, to_c(&l));
            Ok(())
        })
    }
}

/// Processes a photograph together with the depth image the same camera
/// took with it (ARKit's `capturedImage` and `sceneDepth` of one `ARFrame`,
/// ARCore's camera image and its Depth API image): each ray is the depth
/// sensor's where it sees a wall, the network's where it does not (beyond
/// the sensor's reach, outside its view). `image`, `intrinsics`, `gravity`
/// and `motion` as for `f3loc_localizer_push_frame`; `depth` and
/// `depth_intrinsics` the depth image and its intrinsics (the colour
/// camera's scaled to it), in the same orientation as the photograph, so
/// `gravity` holds for both; `camera_height_m` as for
/// `f3loc_localizer_push_depth` (0: unknown). On success `*out` (if not
/// NULL) receives the estimate. On failure nothing changed.
///
/// # Safety
/// `localizer` is NULL or a live handle; `image`, `intrinsics`, `depth`,
/// `depth_intrinsics` and `motion` are NULL or valid for reads, `image`'s
/// planes and `depth`'s data (and confidence, when not NULL) valid for
/// their lengths; `gravity` is NULL or valid for reads of 3 doubles; `out`
/// is NULL or valid for writes.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn f3loc_localizer_push_frame_with_depth(
    localizer: *const F3locLocalizer,
    timestamp_s: f64,
    image: *const F3locImage,
    intrinsics: *const F3locIntrinsics,
    gravity: *const f64,
    depth: *const F3locDepthImage,
    depth_intrinsics: *const F3locIntrinsics,
    camera_height_m: f64,
    motion: *const F3locVioDelta,
    out: *mut F3locEstimate,
) -> F3locStatus {
    // SAFETY: the contract above: each pointer is checked for NULL before it
    // is read, and is valid for what is read when it is not.
    unsafe {
        with_handle(localizer, |loc| {
            let (frame, delta) = frame_args(timestamp_s, image, intrinsics, gravity, motion)?;
            let depth = depth_args(
                timestamp_s,
                depth,
                depth_intrinsics,
                "depth_intrinsics",
                frame.gravity,
                camera_height_m,
            )?;
            let l = loc
                .push_frame_with_depth(&frame, &depth, &delta)
                .map_err(err)?;
            put(out, to_c(&l));
            Ok(())
        })
    }
}

/// Processes a frame with the tracker's absolute pose of its camera
/// (`world_from_camera`); the library keeps the previous frame's pose and
/// derives the motion between the two (none on the first frame, or the
/// first after a reset). `gravity`: 3 doubles, the IMU's gravity in the
/// image's camera frame (x right, y down, z forward), or NULL to take it
/// from the pose (the tracker's world being gravity-aligned, +y up). On
/// success `*out` (if not NULL) receives the estimate and `*transform` (if
/// not NULL) where the floorplan lies in the tracker's world (all NaN when
/// the camera looks straight up or down). On failure nothing changed, the
/// kept pose included. Do not mix with `f3loc_localizer_push_frame` on one
/// localizer without a reset.
///
/// # Safety
/// `localizer` is NULL or a live handle; `image`, `intrinsics` and
/// `world_from_camera` are NULL or valid for reads, and `image`'s planes
/// valid for their lengths; `gravity` is NULL or valid for reads of 3
/// doubles; `out` and `transform` are NULL or valid for writes.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_push_frame_at(
    localizer: *const F3locLocalizer,
    timestamp_s: f64,
    image: *const F3locImage,
    intrinsics: *const F3locIntrinsics,
    world_from_camera: *const F3locTrackerPose,
    gravity: *const f64,
    out: *mut F3locEstimate,
    transform: *mut TrackerFromMapSettings,
) -> F3locStatus {
    // SAFETY: the contract above: each pointer is checked for NULL before it
    // is read, and is valid for what is read when it is not.
    unsafe {
        with_handle(localizer, |loc| {
            let img = image.as_ref().ok_or_else(|| null("image"))?;
            let k = intrinsics.as_ref().ok_or_else(|| null("intrinsics"))?;
            let pose = world_from_camera
                .as_ref()
                .ok_or_else(|| null("world_from_camera"))?;
            let g = gravity.cast::<[f64; 3]>().as_ref().copied();
            let camera = k.camera(img.width, img.height);
            let vio = sdk::VioPose {
                p: pose.position,
                q: pose.rotation,
            };
            let l = loc
                .push_frame_at(timestamp_s, &image_view(img)?, &camera, &vio, g)
                .map_err(err)?;
            put(out, to_c(&l));
            put(transform, transform_of(&l));
            Ok(())
        })
    }
}

/// Where the floorplan lies in the tracker's world for `l`: all NaN when
/// the camera looked straight up or down.
fn transform_of(l: &sdk::Location) -> TrackerFromMapSettings {
    let nan = TrackerFromMapSettings {
        x: f64::NAN,
        y: f64::NAN,
        yaw: f64::NAN,
        accuracy_m: f64::NAN,
        heading_accuracy_rad: f64::NAN,
        camera_x: f64::NAN,
        camera_y: f64::NAN,
    };
    l.tracker_from_map.map_or(nan, Into::into)
}

/// The tracker pose, and the gravity (3 doubles, or NULL: from the pose), of
/// an `…_at` call.
///
/// # Safety
/// `world_from_camera` is NULL or valid for reads; `gravity` is NULL or
/// valid for reads of 3 doubles.
unsafe fn pose_args(
    world_from_camera: *const F3locTrackerPose,
    gravity: *const f64,
) -> Result<(sdk::VioPose, [f64; 3]), Failure> {
    // SAFETY: the contract above; each pointer is checked for NULL first.
    unsafe {
        let pose = world_from_camera
            .as_ref()
            .ok_or_else(|| null("world_from_camera"))?;
        let vio = sdk::VioPose {
            p: pose.position,
            q: pose.rotation,
        };
        let g = gravity.cast::<[f64; 3]>().as_ref().copied();
        Ok((vio, g.unwrap_or_else(|| vio.gravity())))
    }
}

/// `f3loc_localizer_push_depth` with the tracker's absolute pose of the
/// depth image's camera (`world_from_camera`, as
/// `f3loc_localizer_push_frame_at` takes it; `gravity` NULL: from the pose).
/// On success `*out` and `*transform` (each if not NULL) receive the
/// estimate and where the floorplan lies in the tracker's world. On failure
/// nothing changed. Mixes with `f3loc_localizer_push_frame_at` and
/// `f3loc_localizer_push_frame_with_depth_at`.
///
/// # Safety
/// `localizer` is NULL or a live handle; `depth`, `intrinsics` and
/// `world_from_camera` are NULL or valid for reads, `depth`'s data (and
/// confidence, when not NULL) valid for their lengths; `gravity` is NULL or valid for reads of 3 doubles; `out` and
/// `transform` are NULL or valid for writes.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn f3loc_localizer_push_depth_at(
    localizer: *const F3locLocalizer,
    timestamp_s: f64,
    depth: *const F3locDepthImage,
    intrinsics: *const F3locIntrinsics,
    world_from_camera: *const F3locTrackerPose,
    gravity: *const f64,
    camera_height_m: f64,
    out: *mut F3locEstimate,
    transform: *mut TrackerFromMapSettings,
) -> F3locStatus {
    // SAFETY: the contract above: each pointer is checked for NULL before it
    // is read, and is valid for what is read when it is not.
    unsafe {
        with_handle(localizer, |loc| {
            let (vio, g) = pose_args(world_from_camera, gravity)?;
            let frame = depth_args(
                timestamp_s,
                depth,
                intrinsics,
                "intrinsics",
                g,
                camera_height_m,
            )?;
            let l = loc.push_depth_at(&frame, &vio).map_err(err)?;
            put(out, to_c(&l));
            put(transform, transform_of(&l));
            Ok(())
        })
    }
}

/// `f3loc_localizer_push_frame_with_depth` with the tracker's absolute pose
/// of the camera (`world_from_camera`, as `f3loc_localizer_push_frame_at`
/// takes it; `gravity` NULL: from the pose). On success `*out` and
/// `*transform` (each if not NULL) receive the estimate and where the
/// floorplan lies in the tracker's world. On failure nothing changed.
///
/// # Safety
/// `localizer` is NULL or a live handle; `image`, `intrinsics`, `depth`,
/// `depth_intrinsics` and `world_from_camera` are NULL or valid for reads,
/// `image`'s planes and `depth`'s data (and confidence, when not NULL)
/// valid for their lengths; `gravity` is NULL or valid for reads of 3 doubles; `out` and `transform` are NULL or
/// valid for writes.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn f3loc_localizer_push_frame_with_depth_at(
    localizer: *const F3locLocalizer,
    timestamp_s: f64,
    image: *const F3locImage,
    intrinsics: *const F3locIntrinsics,
    depth: *const F3locDepthImage,
    depth_intrinsics: *const F3locIntrinsics,
    world_from_camera: *const F3locTrackerPose,
    gravity: *const f64,
    camera_height_m: f64,
    out: *mut F3locEstimate,
    transform: *mut TrackerFromMapSettings,
) -> F3locStatus {
    // SAFETY: the contract above: each pointer is checked for NULL before it
    // is read, and is valid for what is read when it is not.
    unsafe {
        with_handle(localizer, |loc| {
            let img = image.as_ref().ok_or_else(|| null("image"))?;
            let k = intrinsics.as_ref().ok_or_else(|| null("intrinsics"))?;
            let (vio, g) = pose_args(world_from_camera, gravity)?;
            let frame = CameraFrame {
                timestamp_s,
                image: image_view(img)?,
                camera: k.camera(img.width, img.height),
                gravity: g,
            };
            let depth = depth_args(
                timestamp_s,
                depth,
                depth_intrinsics,
                "depth_intrinsics",
                g,
                camera_height_m,
            )?;
            let l = loc
                .push_frame_with_depth_at(&frame, &depth, &vio)
                .map_err(err)?;
            put(out, to_c(&l));
            put(transform, transform_of(&l));
            Ok(())
        })
    }
}

/// The floorplan point (`x`, `y`, metres) in the tracker's world at the
/// height `world_y` (the tracker's y of what is drawn, e.g. a detected
/// floor plane's) into `out_world` (3 doubles: x, y, z).
///
/// # Safety
/// `transform` is NULL or valid for reads; `out_world` is NULL or valid for
/// writes of 3 doubles.
#[no_mangle]
pub unsafe extern "C" fn f3loc_tracker_from_map_to_tracker(
    transform: *const TrackerFromMapSettings,
    x: f64,
    y: f64,
    world_y: f64,
    out_world: *mut f64,
) -> F3locStatus {
    guard(|| {
        // SAFETY: the contract above; both are checked for NULL first.
        let t = unsafe { transform.as_ref() }.ok_or_else(|| null("transform"))?;
        if out_world.is_null() {
            return Err(null("out_world"));
        }
        let w = sdk::TrackerFromMap::from(*t).map_to_tracker(x, y, world_y);
        // SAFETY: not NULL, valid for 3 doubles (the contract).
        unsafe { out_world.cast::<[f64; 3]>().write_unaligned(w) };
        Ok(())
    })
}

/// A point of the tracker's world (`world`: 3 doubles, e.g. a tapped AR hit)
/// on the floorplan, metres, into `out_xy` (2 doubles); its height is
/// dropped.
///
/// # Safety
/// `transform` and `world` are NULL or valid for reads (`world`: 3 doubles);
/// `out_xy` is NULL or valid for writes of 2 doubles.
#[no_mangle]
pub unsafe extern "C" fn f3loc_tracker_from_map_to_map(
    transform: *const TrackerFromMapSettings,
    world: *const f64,
    out_xy: *mut f64,
) -> F3locStatus {
    guard(|| {
        // SAFETY: the contract above; each is checked for NULL first.
        let t = unsafe { transform.as_ref() }.ok_or_else(|| null("transform"))?;
        // SAFETY: as above; 3 doubles when not NULL.
        let w = unsafe { world.cast::<[f64; 3]>().as_ref() }.ok_or_else(|| null("world"))?;
        if out_xy.is_null() {
            return Err(null("out_xy"));
        }
        let (x, y) = sdk::TrackerFromMap::from(*t).tracker_to_map(*w);
        // SAFETY: not NULL, valid for 2 doubles (the contract).
        unsafe { out_xy.cast::<[f64; 2]>().write_unaligned([x, y]) };
        Ok(())
    })
}

/// Processes a scan of measured distances instead of a camera frame (a depth
/// sensor: a phone's LiDAR, a robot's laser scanner). `rays`: `rays_len`
/// floats, the fan's horizontal distances from the camera to the first wall
/// in metres, left to right, 10° apart and centred on the heading (11 of
/// them by default, or their centred middle, an odd number fewer: a sensor
/// narrower than the fan; NaN where a ray was not measured). `forward_m`,
/// `left_m`, `yaw_rad`: the planar motion since the previous frame or scan
/// (metres, radians counter-clockwise, in the previous level frame; ignored
/// on the first). On success `*out` (if
/// not NULL) receives the estimate. On failure (a wrong count, a negative or
/// infinite distance, every ray NaN, an absurd motion) nothing changed.
///
/// # Safety
/// `localizer` is NULL or a live handle; `rays` is NULL or valid for reads
/// of `rays_len` floats; `out` is NULL or valid for writes.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn f3loc_localizer_push_rays(
    localizer: *const F3locLocalizer,
    timestamp_s: f64,
    rays: *const f32,
    rays_len: usize,
    forward_m: f64,
    left_m: f64,
    yaw_rad: f64,
    out: *mut F3locEstimate,
) -> F3locStatus {
    // SAFETY: the contract above; `rays` is checked for NULL first.
    unsafe {
        with_handle(localizer, |loc| {
            if rays.is_null() {
                return Err(null("rays"));
            }
            let rays = std::slice::from_raw_parts(rays, rays_len);
            let l = loc
                .push_rays(timestamp_s, rays, &Motion2::new(forward_m, left_m, yaw_rad))
                .map_err(err)?;
            put(out, to_c(&l));
            Ok(())
        })
    }
}

/// Applies a planar motion without an image (metres forward and left, radians
/// counter-clockwise, in the previous camera's level frame).
///
/// # Safety
/// `localizer` is NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_push_motion(
    localizer: *const F3locLocalizer,
    forward_m: f64,
    left_m: f64,
    yaw_rad: f64,
) -> F3locStatus {
    // SAFETY: the contract above.
    unsafe {
        with_handle(localizer, |loc| {
            loc.push_motion(&Motion2::new(forward_m, left_m, yaw_rad))
                .map(|_| ())
                .map_err(err)
        })
    }
}

/// The latest estimate. `F3LOC_STATUS_INVALID_ARGUMENT` before the first frame.
///
/// # Safety
/// `localizer` is NULL or a live handle; `out` is NULL or valid for writes.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_estimate(
    localizer: *const F3locLocalizer,
    out: *mut F3locEstimate,
) -> F3locStatus {
    // SAFETY: the contract above; `out` is checked for NULL first.
    unsafe {
        with_handle(localizer, |loc| {
            if out.is_null() {
                return Err(null("out"));
            }
            let l = loc
                .estimate()
                .ok_or_else(|| (F3locStatus::InvalidArgument, "no frame yet".to_string()))?;
            put(out, to_c(&l));
            Ok(())
        })
    }
}

/// Where the localizer stands on a floor too large for one dense belief:
/// whether the last estimate was a fine window's, the open window and the
/// windows so far. On a floor localized densely `out->coarse_to_fine` is 0
/// and the rest zero.
///
/// # Safety
/// `localizer` is NULL or a live handle; `out` is NULL or valid for writes.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_large_floor(
    localizer: *const F3locLocalizer,
    out: *mut LargeFloorState,
) -> F3locStatus {
    // SAFETY: the contract above; `out` is checked for NULL first.
    unsafe {
        with_handle(localizer, |loc| {
            if out.is_null() {
                return Err(null("out"));
            }
            put(out, LargeFloorState::of(loc.large_floor()));
            Ok(())
        })
    }
}

/// Starts from a known pose (world frame) with position σ (metres) and heading σ (radians).
///
/// # Safety
/// `localizer` is NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_set_initial_pose(
    localizer: *const F3locLocalizer,
    x: f64,
    y: f64,
    yaw: f64,
    sigma_m: f64,
    sigma_rad: f64,
) -> F3locStatus {
    // SAFETY: the contract above.
    unsafe {
        with_handle(localizer, |loc| {
            loc.set_initial_pose(&Pose2::new(x, y, yaw), sigma_m, sigma_rad)
                .map_err(err)
        })
    }
}

/// An external position fix (world x, y in metres, accuracy 1σ in metres).
///
/// # Safety
/// `localizer` is NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_apply_fix(
    localizer: *const F3locLocalizer,
    x: f64,
    y: f64,
    accuracy_m: f64,
) -> F3locStatus {
    // SAFETY: the contract above.
    unsafe {
        with_handle(localizer, |loc| {
            loc.apply_fix(x, y, accuracy_m).map_err(err)
        })
    }
}

/// An external position fix on Earth: WGS84 latitude and longitude (degrees)
/// with its horizontal accuracy (1σ, metres), for a floorplan placed on
/// Earth (its YAML's `georeference`, as `f3loc import-imdf` writes it);
/// `F3LOC_STATUS_INVALID_ARGUMENT` otherwise or out of range.
///
/// # Safety
/// `localizer` is NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_apply_fix_wgs84(
    localizer: *const F3locLocalizer,
    latitude: f64,
    longitude: f64,
    accuracy_m: f64,
) -> F3locStatus {
    // SAFETY: the contract above.
    unsafe {
        with_handle(localizer, |loc| {
            loc.apply_fix_wgs84(latitude, longitude, accuracy_m)
                .map_err(err)
        })
    }
}

/// A world point of the floorplan (`x`, `y`, metres: an estimate's) in
/// WGS84 degrees, written to `*latitude` and `*longitude`;
/// `F3LOC_STATUS_INVALID_ARGUMENT` when the floorplan is not placed on Earth.
///
/// # Safety
/// `localizer` is NULL or a live handle; `latitude` and `longitude` are NULL
/// or valid for writes.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_to_wgs84(
    localizer: *const F3locLocalizer,
    x: f64,
    y: f64,
    latitude: *mut f64,
    longitude: *mut f64,
) -> F3locStatus {
    // SAFETY: the contract above.
    unsafe {
        with_handle(localizer, |loc| {
            if latitude.is_null() || longitude.is_null() {
                return Err(null("latitude/longitude"));
            }
            let ll = loc.floorplan().to_wgs84(x, y).ok_or_else(|| {
                (
                    F3locStatus::InvalidArgument,
                    "the floorplan is not placed on Earth (no `georeference` in its YAML)"
                        .to_string(),
                )
            })?;
            // Both are valid for writes (the contract above; this closure
            // runs inside the function's unsafe block).
            latitude.write(ll.latitude);
            longitude.write(ll.longitude);
            Ok(())
        })
    }
}

/// Forgets everything (uniform belief, no frames).
///
/// # Safety
/// `localizer` is NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn f3loc_localizer_reset(localizer: *const F3locLocalizer) -> F3locStatus {
    // SAFETY: the contract above.
    unsafe {
        with_handle(localizer, |loc| {
            loc.reset();
            Ok(())
        })
    }
}

// ---------------------------------------------------------------------------
// A venue's levels.

/// The level side of an estimate over a venue
/// (`f3loc_venue_localizer_push_*`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct F3locVenueLevel {
    /// The active level: its index in `venue.yaml`'s `levels`
    /// (`f3loc_venue_localizer_level_id` names it).
    pub level_index: u32,
    /// Its IMDF ordinal (0 the ground floor, negative below).
    pub ordinal: i32,
    /// How sure the level is, in [0, 1] (a heuristic, docs/venues.md).
    pub certainty: f64,
    /// 1 on the frame where the level changed.
    pub changed: u8,
    /// Levels still evaluated: all of them before the first fix when created
    /// without an initial level, else 1.
    pub candidates: u32,
    /// The tracker's climb since the last level change, metres (up positive).
    pub climb_m: f64,
}

const VENUE_MAGIC: u64 = 0x6633_6c6f_635f_7665; // "f3loc_ve"

/// An opaque localizer over a venue's levels.
pub struct F3locVenueLocalizer {
    magic: u64,
    inner: sdk::VenueLocalizer,
    /// The levels' IMDF ids, in `venue.yaml`'s order.
    ids: Vec<CString>,
}

impl Handle for F3locVenueLocalizer {
    const MAGIC: u64 = VENUE_MAGIC;
    const ARG: &'static str = "venue_localizer";
    const WHAT: &'static str = "venue localizer";
    fn magic(&self) -> u64 {
        self.magic
    }
    fn clear_magic(&mut self) {
        self.magic = 0;
    }
}

/// The venue localizer behind `h`.
///
/// # Safety
/// As [`live`].
unsafe fn venue_handle<'a>(
    h: *const F3locVenueLocalizer,
) -> Result<&'a F3locVenueLocalizer, Failure> {
    // SAFETY: the caller's contract.
    unsafe { live(h) }
}

/// The C view of a venue location, writing the estimate to `out` and the
/// level to `level_out` (each when not NULL).
///
/// # Safety
/// `out` and `level_out` NULL or valid for writes.
unsafe fn put_venue(
    h: &F3locVenueLocalizer,
    l: &sdk::VenueLocation,
    out: *mut F3locEstimate,
    level_out: *mut F3locVenueLevel,
) {
    let index = l
        .location
        .level
        .as_deref()
        .and_then(|id| h.ids.iter().position(|c| c.to_bytes() == id.as_bytes()))
        .unwrap_or(0) as u32;
    // SAFETY: the caller's contract.
    unsafe {
        put(out, to_c(&l.location));
        put(
            level_out,
            F3locVenueLevel {
                level_index: index,
                ordinal: l.level_ordinal,
                certainty: l.level_certainty,
                changed: l.level_changed as u8,
                candidates: l.level_candidates as u32,
                climb_m: l.climb_m,
            },
        );
    }
}

/// Creates a localizer over a venue's levels: `venue_yaml` (UTF-8 path) is
/// the `venue.yaml` that `f3loc_import_imdf` writes; each level gets a
/// localizer with `config` (NULL: the defaults). `initial_level`: the IMDF id
/// of the level the camera starts on, or NULL to evaluate every level until
/// one explains the views. On failure `*out` is NULL and `f3loc_last_error()`
/// says why. Free it with `f3loc_venue_localizer_destroy`.
///
/// # Safety
/// `venue_yaml` and `initial_level` are NULL or NUL-terminated; `config` as
/// for `f3loc_localizer_create`; `out` NULL or valid for writes.
#[no_mangle]
pub unsafe extern "C" fn f3loc_venue_localizer_create(
    venue_yaml: *const c_char,
    config: *const F3locConfig,
    initial_level: *const c_char,
    out: *mut *mut F3locVenueLocalizer,
) -> F3locStatus {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        // SAFETY: `out` is not NULL and, by the contract, valid for writes.
        unsafe { *out = std::ptr::null_mut() };
        crate::logging::install();
        // SAFETY: the contract on `venue_yaml`.
        let path =
            unsafe { opt_path(venue_yaml, "venue_yaml") }?.ok_or_else(|| null("venue_yaml"))?;
        // SAFETY: the contract on `initial_level`.
        let initial = unsafe { opt_path(initial_level, "initial_level") }?
            .map(|p| p.to_string_lossy().into_owned());
        // SAFETY: the contract on `config`.
        let cfg = unsafe { settings_of(config) }?.config();
        let venue = sdk::Venue::load(&path, &cfg.floorplan_budget()).map_err(err)?;
        let inner =
            sdk::VenueLocalizer::new(&venue, cfg, sdk::LevelPolicy::default(), initial.as_deref())
                .map_err(err)?;
        let ids = venue.levels.iter().map(|l| cstring(&l.id)).collect();
        let h = Box::new(F3locVenueLocalizer {
            magic: VENUE_MAGIC,
            inner,
            ids,
        });
        // SAFETY: as above.
        unsafe { *out = Box::into_raw(h) };
        Ok(())
    })
}

/// Frees a venue localizer. NULL is ignored.
///
/// # Safety
/// `venue_localizer` is NULL or a handle from `f3loc_venue_localizer_create`
/// that no other call is using and that is not used again.
#[no_mangle]
pub unsafe extern "C" fn f3loc_venue_localizer_destroy(venue_localizer: *mut F3locVenueLocalizer) {
    // SAFETY: the contract above.
    unsafe { destroy(venue_localizer) }
}

/// The number of the venue's levels into `*count`.
///
/// # Safety
/// `venue_localizer` is NULL or a live handle; `count` NULL or valid for writes.
#[no_mangle]
pub unsafe extern "C" fn f3loc_venue_localizer_level_count(
    venue_localizer: *const F3locVenueLocalizer,
    count: *mut u32,
) -> F3locStatus {
    guard(|| {
        // SAFETY: the contract above.
        let h = unsafe { venue_handle(venue_localizer) }?;
        if count.is_null() {
            return Err(null("count"));
        }
        // SAFETY: not NULL, valid for writes (the contract).
        unsafe { *count = h.ids.len() as u32 };
        Ok(())
    })
}

/// The IMDF id of level `index` (in `venue.yaml`'s order), UTF-8, valid as
/// long as the handle; NULL for an index out of range or a bad handle.
///
/// # Safety
/// `venue_localizer` is NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn f3loc_venue_localizer_level_id(
    venue_localizer: *const F3locVenueLocalizer,
    index: u32,
) -> *const c_char {
    catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: the contract above.
        match unsafe { venue_handle(venue_localizer) } {
            Ok(h) => h
                .ids
                .get(index as usize)
                .map_or(std::ptr::null(), |c| c.as_ptr()),
            Err(_) => std::ptr::null(),
        }
    }))
    .unwrap_or(std::ptr::null())
}

/// Processes a camera frame on the active level, as
/// `f3loc_localizer_push_frame`; the motion's component along gravity is the
/// climb that changes level. `*out` and `*level_out` (each if not NULL)
/// receive the estimate and its level.
///
/// # Safety
/// As `f3loc_localizer_push_frame`, with `venue_localizer` NULL or a live
/// venue handle and `level_out` NULL or valid for writes.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn f3loc_venue_localizer_push_frame(
    venue_localizer: *const F3locVenueLocalizer,
    timestamp_s: f64,
    image: *const F3locImage,
    intrinsics: *const F3locIntrinsics,
    gravity: *const f64,
    motion: *const F3locVioDelta,
    out: *mut F3locEstimate,
    level_out: *mut F3locVenueLevel,
) -> F3locStatus {
    guard(|| {
        // SAFETY: the contract above: each pointer is checked for NULL before
        // it is read, and is valid for what is read when it is not.
        unsafe {
            let h = venue_handle(venue_localizer)?;
            let (frame, delta) = frame_args(timestamp_s, image, intrinsics, gravity, motion)?;
            let l = h.inner.push_frame(&frame, &delta).map_err(err)?;
            put_venue(h, &l, out, level_out);
            Ok(())
        }
    })
}

/// The depth frame of a C call: `depth` of `intrinsics` (NULL checked),
/// `gravity` in its camera frame, `camera_height_m` (0: unknown).
///
/// # Safety
/// `depth` and `intrinsics` are NULL or valid for reads, `depth`'s data
/// (and confidence, when not NULL) valid for their lengths for `'a`.
unsafe fn depth_args<'a>(
    timestamp_s: f64,
    depth: *const F3locDepthImage,
    intrinsics: *const F3locIntrinsics,
    intrinsics_name: &'static str,
    gravity: [f64; 3],
    camera_height_m: f64,
) -> Result<sdk::DepthFrame<'a>, Failure> {
    // SAFETY: the contract above; each pointer is checked for NULL first.
    unsafe {
        let d = depth.as_ref().ok_or_else(|| null("depth"))?;
        let k = intrinsics.as_ref().ok_or_else(|| null(intrinsics_name))?;
        Ok(sdk::DepthFrame {
            timestamp_s,
            depth: depth_view(d)?,
            camera: k.camera(d.width, d.height),
            gravity,
            camera_height_m: (camera_height_m != 0.0).then_some(camera_height_m),
        })
    }
}

/// Processes a photograph with its depth image on the active level, as
/// `f3loc_localizer_push_frame_with_depth`; the motion's component along
/// gravity is the climb. `*out` and `*level_out` (each if not NULL)
/// receive the estimate and its level.
///
/// # Safety
/// As `f3loc_localizer_push_frame_with_depth`, with `venue_localizer` NULL
/// or a live venue handle and `level_out` NULL or valid for writes.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn f3loc_venue_localizer_push_frame_with_depth(
    venue_localizer: *const F3locVenueLocalizer,
    timestamp_s: f64,
    image: *const F3locImage,
    intrinsics: *const F3locIntrinsics,
    gravity: *const f64,
    depth: *const F3locDepthImage,
    depth_intrinsics: *const F3locIntrinsics,
    camera_height_m: f64,
    motion: *const F3locVioDelta,
    out: *mut F3locEstimate,
    level_out: *mut F3locVenueLevel,
) -> F3locStatus {
    guard(|| {
        // SAFETY: the contract above: each pointer is checked for NULL before
        // it is read, and is valid for what is read when it is not.
        unsafe {
            let h = venue_handle(venue_localizer)?;
            let (frame, delta) = frame_args(timestamp_s, image, intrinsics, gravity, motion)?;
            let d = depth_args(
                timestamp_s,
                depth,
                depth_intrinsics,
                "depth_intrinsics",
                frame.gravity,
                camera_height_m,
            )?;
            let l = h
                .inner
                .push_frame_with_depth(&frame, &d, &delta)
                .map_err(err)?;
            put_venue(h, &l, out, level_out);
            Ok(())
        }
    })
}

/// Processes a depth image in place of a photograph on the active level,
/// as `f3loc_localizer_push_depth` (a venue of scans only takes it too);
/// the motion's component along gravity is the climb. `*out` and
/// `*level_out` (each if not NULL) receive the estimate and its level.
///
/// # Safety
/// As `f3loc_localizer_push_depth`, with `venue_localizer` NULL or a live
/// venue handle and `level_out` NULL or valid for writes.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn f3loc_venue_localizer_push_depth(
    venue_localizer: *const F3locVenueLocalizer,
    timestamp_s: f64,
    depth: *const F3locDepthImage,
    intrinsics: *const F3locIntrinsics,
    gravity: *const f64,
    camera_height_m: f64,
    motion: *const F3locVioDelta,
    out: *mut F3locEstimate,
    level_out: *mut F3locVenueLevel,
) -> F3locStatus {
    guard(|| {
        // SAFETY: the contract above: each pointer is checked for NULL before
        // it is read, and is valid for what is read when it is not.
        unsafe {
            let h = venue_handle(venue_localizer)?;
            let g = gravity
                .cast::<[f64; 3]>()
                .as_ref()
                .ok_or_else(|| null("gravity"))?;
            let m = motion.as_ref().ok_or_else(|| null("motion"))?;
            let d = depth_args(
                timestamp_s,
                depth,
                intrinsics,
                "intrinsics",
                *g,
                camera_height_m,
            )?;
            let delta = VioDelta {
                translation: m.translation,
                rotation: m.rotation,
            };
            let l = h.inner.push_depth(&d, &delta).map_err(err)?;
            put_venue(h, &l, out, level_out);
            Ok(())
        }
    })
}

/// Processes a scan on the active level, as `f3loc_localizer_push_rays`,
/// with the vertical motion since the previous one (`climb_m`, metres, up
/// positive). `*out` and `*level_out` (each if not NULL) receive the
/// estimate and its level.
///
/// # Safety
/// `venue_localizer` is NULL or a live venue handle; `rays` NULL or valid
/// for reads of `rays_len` floats; `out` and `level_out` NULL or valid for
/// writes.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn f3loc_venue_localizer_push_rays(
    venue_localizer: *const F3locVenueLocalizer,
    timestamp_s: f64,
    rays: *const f32,
    rays_len: usize,
    forward_m: f64,
    left_m: f64,
    yaw_rad: f64,
    climb_m: f64,
    out: *mut F3locEstimate,
    level_out: *mut F3locVenueLevel,
) -> F3locStatus {
    guard(|| {
        // SAFETY: the contract above; `rays` is checked for NULL first.
        unsafe {
            let h = venue_handle(venue_localizer)?;
            if rays.is_null() {
                return Err(null("rays"));
            }
            let rays = std::slice::from_raw_parts(rays, rays_len);
            let l = h
                .inner
                .push_rays(
                    timestamp_s,
                    rays,
                    &Motion2::new(forward_m, left_m, yaw_rad),
                    climb_m,
                )
                .map_err(err)?;
            put_venue(h, &l, out, level_out);
            Ok(())
        }
    })
}

/// A point of the venue's shared world frame (metres) on Earth: WGS84
/// degrees into `*latitude` and `*longitude`. `F3LOC_STATUS_INVALID_ARGUMENT`
/// when the venue is not placed on Earth.
///
/// # Safety
/// `venue_localizer` is NULL or a live venue handle; `latitude` and
/// `longitude` NULL or valid for writes.
#[no_mangle]
pub unsafe extern "C" fn f3loc_venue_localizer_to_wgs84(
    venue_localizer: *const F3locVenueLocalizer,
    x: f64,
    y: f64,
    latitude: *mut f64,
    longitude: *mut f64,
) -> F3locStatus {
    guard(|| {
        // SAFETY: the contract above.
        let h = unsafe { venue_handle(venue_localizer) }?;
        if latitude.is_null() || longitude.is_null() {
            return Err(null("latitude/longitude"));
        }
        let ll = h.inner.active().floorplan().to_wgs84(x, y).ok_or_else(|| {
            (
                F3locStatus::InvalidArgument,
                "the venue is not placed on Earth (no `georeference`)".to_string(),
            )
        })?;
        // SAFETY: both not NULL and valid for writes (the contract).
        unsafe {
            latitude.write(ll.latitude);
            longitude.write(ll.longitude);
        }
        Ok(())
    })
}

#[cfg(test)]
#[path = "capi_tests.rs"]
mod tests;
