//! Observation models: ONNX networks that turn a gravity-aligned image into
//! per-column floorplan depth, run through ONNX Runtime (`ort`), each described
//! by a JSON manifest beside its `.onnx` file (`docs/model-format.md`).
//!
//! The manifest fixes the model's camera (intrinsics and resolution of the
//! level camera its input is resampled into, see [`crate::gravity`]), the input
//! normalisation, the number of output columns and the depth hypotheses. A
//! model is validated when loaded: a missing file, an input of another shape or
//! a missing output is an [`Error::Model`] saying what was expected.
//!
//! ONNX Runtime is loaded at run time (feature `onnxruntime-dynamic`, the
//! default; `ort`'s `load-dynamic`):
//! from [`RuntimeOptions::library`] (a path, or a bare name such as
//! `libonnxruntime.so` for the dynamic loader: on Android after
//! `System.loadLibrary("onnxruntime")`), else `ORT_DYLIB_PATH`, else beside
//! the f3loc library, else beside the executable (and in `onnxruntime/`
//! there or up to two directories up, where `tools/fetch-onnxruntime.sh`
//! puts PyPI's build for a cargo build), else by its bare name (and on Linux
//! by its SONAME `libonnxruntime.so.1`) for the dynamic loader: a library
//! the process already loaded, or one on the loader's search path. A failed
//! load can be retried with another path.
//!
//! With the feature `onnxruntime-linked` instead (`--no-default-features`),
//! ONNX Runtime is linked when the app is built — statically, as an iOS App
//! Store build needs (`ORT_IOS_XCFWK_PATH` names the xcframework, or
//! `ORT_LIB_PATH` a directory with `libonnxruntime.a`), or against a shared
//! library (`ORT_LIB_PATH` and `ORT_PREFER_DYNAMIC_LINK=1`); nothing is
//! looked up at run time and [`RuntimeOptions::library`] is not used.

#[cfg(all(feature = "onnxruntime-dynamic", feature = "onnxruntime-linked"))]
compile_error!("the features `onnxruntime-dynamic` (the default) and `onnxruntime-linked` exclude each other: build with `--no-default-features --features onnxruntime-linked`");
#[cfg(not(any(feature = "onnxruntime-dynamic", feature = "onnxruntime-linked")))]
compile_error!("f3loc needs ONNX Runtime one way: the feature `onnxruntime-dynamic` (the default: loaded at run time) or `onnxruntime-linked` (linked when built)");

#[cfg(unix)]
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::camera::Intrinsics;
use crate::error::{Error, Result};
use crate::gravity::{AlignedImage, Normalisation};
use crate::rays::ColumnCamera;

/// The schema name of every manifest.
pub const SCHEMA: &str = "f3loc.model";

/// What a model computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ModelKind {
    /// One image → per-column depth (the paper's mono net).
    #[serde(rename = "monocular")]
    Monocular,
    /// A keyframe and its `sources` predecessors with their SE(2) poses →
    /// per-column depth by plane sweep (the paper's multi-view net), in two
    /// graphs: an encoder run once per keyframe (image → column features) and
    /// a matcher (features of the keyframe and its sources, poses → depth).
    #[serde(rename = "multi_view")]
    MultiView,
    /// The mono and the multi-view distributions and the poses → one
    /// distribution (the paper's selection MLP).
    #[serde(rename = "fusion")]
    Fusion,
}

/// The input image the network takes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InputSpec {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Tensor layout; only `nchw` (batch 1, RGB planes).
    pub layout: String,
    /// Channel order; only `rgb`.
    pub color: String,
    /// Mean of R, G, B in [0, 1] subtracted before dividing by `std`.
    pub mean: [f32; 3],
    /// Standard deviation of R, G, B in [0, 1] units.
    pub std: [f32; 3],
}

/// Pinhole intrinsics of the model camera, pixels of the input image.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraSpec {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point column, pixels.
    pub cx: f64,
    /// Principal point row, pixels.
    pub cy: f64,
}

/// The depth hypotheses of the network's per-column distribution.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DepthSpec {
    /// Number of hypotheses (the paper: 128).
    pub count: usize,
    /// Nearest, metres.
    pub min: f64,
    /// Farthest, metres.
    pub max: f64,
    /// `inverse_power`: uniform in `d^power` (the paper: power −0.2).
    pub spacing: String,
    /// The exponent of `inverse_power` spacing.
    pub power: f64,
}

impl DepthSpec {
    /// The hypotheses, metres, nearest first.
    pub fn values(&self) -> Vec<f64> {
        let (a, b) = (self.min.powf(self.power), self.max.powf(self.power));
        (0..self.count)
            .map(|i| {
                let t = if self.count > 1 {
                    i as f64 / (self.count - 1) as f64
                } else {
                    0.0
                };
                (a + (b - a) * t).powf(1.0 / self.power)
            })
            .collect()
    }
}

/// Tensor names of the network's inputs. Which are required depends on the
/// [`ModelKind`]; `L` is the manifest's `sources`, `C` its `channels`.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InputNames {
    /// Monocular and multi-view (its encoder): the image, `[1, 3, height,
    /// width]` float32.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<String>,
    /// Monocular and multi-view (its encoder): the observability mask, `[1,
    /// height, width]` float32 (1 = observed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask: Option<String>,
    /// Multi-view: the keyframe's column features, `[1, C, columns]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<String>,
    /// Multi-view: the source keyframes' column features, newest first, `[1, L,
    /// C, columns]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sources: Option<String>,
    /// Multi-view and fusion: each source's pose in the keyframe's level frame,
    /// newest first, `[1, L, 3]`: forward, left (metres), yaw (radians, CCW) —
    /// [`crate::Motion2`] from the keyframe to the source.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poses: Option<String>,
    /// Fusion: the mono distribution, `[1, columns, count]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mono_prob: Option<String>,
    /// Fusion: the multi-view distribution, `[1, columns, count]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mv_prob: Option<String>,
}

/// Tensor names of the network's outputs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OutputNames {
    /// Per-column depth, `[1, columns]` float32, metres.
    pub depth: String,
    /// Per-column distribution over the hypotheses, `[1, columns, count]`
    /// (required for multi-view and fusion models, and of a mono model used
    /// with a fusion model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prob: Option<String>,
    /// Multi-view (its encoder): the column features, `[1, C, columns]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub features: Option<String>,
    /// Fusion, optional: the weight of the mono distribution per column, `[1,
    /// columns]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight: Option<String>,
}

/// A model manifest (`<name>.json` beside `<name>.onnx`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// Always [`SCHEMA`].
    pub schema: String,
    /// Format version (1).
    pub version: u32,
    /// What the model computes.
    pub kind: ModelKind,
    /// The ONNX file, relative to the manifest (of a multi-view model: the
    /// matcher).
    pub file: String,
    /// Multi-view: the encoder's ONNX file, relative to the manifest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder: Option<String>,
    /// Multi-view and fusion: the number of source keyframes `L` (the paper: 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sources: Option<usize>,
    /// Multi-view: channels `C` of the column features.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channels: Option<usize>,
    /// Multi-view: columns of the features when not `columns` (the official
    /// network matches at 160 and gives its depth at 40).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feature_columns: Option<usize>,
    /// The input image (of a fusion model: the camera whose columns it fuses,
    /// which must be its mono and multi-view models').
    pub input: InputSpec,
    /// The model camera's intrinsics.
    pub camera: CameraSpec,
    /// Number of output columns, equal widths across the input image.
    pub columns: usize,
    /// The depth hypotheses.
    pub depth: DepthSpec,
    /// Input tensor names.
    pub inputs: InputNames,
    /// Output tensor names.
    pub outputs: OutputNames,
    /// How the model was trained (free-form, kept for the record).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training: Option<serde_json::Value>,
}

impl Manifest {
    /// Reads and checks a manifest.
    pub fn load(path: impl AsRef<Path>) -> Result<Manifest> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Manifest::from_json(&text, path)
    }

    /// Parses and checks a manifest's JSON text (`path` names it in errors).
    pub fn from_json(text: &str, path: &Path) -> Result<Manifest> {
        let m: Manifest = serde_json::from_str(text)
            .map_err(|e| Error::model(path, format!("not a model manifest: {e}")))?;
        m.check().map_err(|msg| Error::model(path, msg))?;
        Ok(m)
    }

    fn check(&self) -> std::result::Result<(), String> {
        if self.schema != SCHEMA {
            return Err(format!("schema is `{}`, expected `{SCHEMA}`", self.schema));
        }
        if self.version != 1 {
            return Err(format!(
                "version {} (this build reads version 1)",
                self.version
            ));
        }
        if self.input.layout != "nchw" || self.input.color != "rgb" {
            return Err(format!(
                "input layout `{}` / colour `{}`: only `nchw` / `rgb` are supported",
                self.input.layout, self.input.color
            ));
        }
        if self.input.std.iter().any(|s| !(s.is_finite() && *s > 0.0))
            || self.input.mean.iter().any(|m| !m.is_finite())
        {
            return Err("input.mean must be finite and input.std positive".into());
        }
        self.intrinsics().validate()?;
        if self.columns < 2 || self.columns > self.input.width as usize {
            return Err(format!(
                "columns = {} must be in 2..={}",
                self.columns, self.input.width
            ));
        }
        let d = &self.depth;
        if d.spacing != "inverse_power"
            || d.power == 0.0
            || !(d.min > 0.0 && d.max > d.min)
            || d.count < 2
        {
            return Err("depth: `inverse_power` spacing with power ≠ 0, 0 < min < max and count ≥ 2 expected".into());
        }
        let need = |what: &str, v: &Option<String>| match v {
            Some(n) if !n.is_empty() => Ok(()),
            _ => Err(format!(
                "a {:?} model needs `{what}` in its manifest",
                self.kind
            )),
        };
        let i = &self.inputs;
        let o = &self.outputs;
        match self.kind {
            ModelKind::Monocular => {
                need("inputs.image", &i.image)?;
                need("inputs.mask", &i.mask)?;
            }
            ModelKind::MultiView => {
                need("encoder", &self.encoder)?;
                need("inputs.image", &i.image)?;
                need("inputs.mask", &i.mask)?;
                need("inputs.reference", &i.reference)?;
                need("inputs.sources", &i.sources)?;
                need("inputs.poses", &i.poses)?;
                need("outputs.prob", &o.prob)?;
                need("outputs.features", &o.features)?;
            }
            ModelKind::Fusion => {
                need("inputs.poses", &i.poses)?;
                need("inputs.mono_prob", &i.mono_prob)?;
                need("inputs.mv_prob", &i.mv_prob)?;
                need("outputs.prob", &o.prob)?;
            }
        }
        if self.kind != ModelKind::Monocular {
            match self.sources {
                Some(l) if (1..=16).contains(&l) => {}
                s => {
                    return Err(format!(
                        "sources = {s:?}: 1 to 16 source keyframes expected"
                    ))
                }
            }
        }
        if self.kind == ModelKind::MultiView {
            match self.channels {
                Some(c) if (1..=4096).contains(&c) => {}
                c => return Err(format!("channels = {c:?}: 1 to 4096 expected")),
            }
            match self.feature_columns {
                None => {}
                Some(c) if (1..=4096).contains(&c) => {}
                c => return Err(format!("feature_columns = {c:?}: 1 to 4096 expected")),
            }
        }
        Ok(())
    }

    /// Checks that `other` (a model used together with this one) sees through
    /// the same camera and gives the same columns and hypotheses.
    pub fn check_compatible(&self, other: &Manifest) -> std::result::Result<(), String> {
        if self.input.width != other.input.width
            || self.input.height != other.input.height
            || self.camera != other.camera
        {
            return Err(format!(
                "its camera ({} × {}, {:?}) is not the mono model's ({} × {}, {:?})",
                other.input.width,
                other.input.height,
                other.camera,
                self.input.width,
                self.input.height,
                self.camera
            ));
        }
        if self.columns != other.columns || self.depth != other.depth {
            return Err(format!(
                "its columns / depth hypotheses ({}, {:?}) are not the mono model's ({}, {:?})",
                other.columns, other.depth, self.columns, self.depth
            ));
        }
        Ok(())
    }

    /// The model camera as intrinsics with the input resolution.
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            fx: self.camera.fx,
            fy: self.camera.fy,
            cx: self.camera.cx,
            cy: self.camera.cy,
            width: self.input.width,
            height: self.input.height,
        }
    }

    /// The input normalisation.
    pub fn normalisation(&self) -> Normalisation {
        Normalisation {
            mean: self.input.mean,
            std: self.input.std,
        }
    }

    /// Where the output columns look.
    pub fn column_camera(&self) -> ColumnCamera {
        ColumnCamera::from_intrinsics(&self.intrinsics(), self.columns)
    }
}

/// An execution provider of ONNX Runtime (each behind its cargo feature).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExecutionProvider {
    /// The CPU (always there).
    Cpu,
    /// Android's NNAPI (cargo feature `nnapi`).
    Nnapi,
    /// Apple's Core ML (cargo feature `coreml`).
    Coreml,
    /// XNNPACK, fast on ARM CPUs (cargo feature `xnnpack`).
    Xnnpack,
}

/// How models are run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct RuntimeOptions {
    /// The ONNX Runtime shared library; `None`: see the module documentation.
    pub library: Option<PathBuf>,
    /// Threads inside one inference (1 = the caller's thread only).
    pub intra_threads: usize,
    /// Execution providers in order of preference; the CPU is the fallback.
    pub execution_providers: Vec<ExecutionProvider>,
}

impl Default for RuntimeOptions {
    fn default() -> Self {
        RuntimeOptions {
            library: None,
            intra_threads: 1,
            execution_providers: vec![],
        }
    }
}

/// The file name of ONNX Runtime's shared library on this platform
/// (`libonnxruntime.so`, `libonnxruntime.dylib`, `onnxruntime.dll`).
#[cfg(feature = "onnxruntime-dynamic")]
fn runtime_file_name() -> String {
    format!(
        "{}onnxruntime{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    )
}

/// Whether `p` is a bare library name (`libonnxruntime.so`): handed to the
/// dynamic loader as it is, which finds it among the libraries already loaded
/// (Android's `System.loadLibrary("onnxruntime")`) or on its search path.
#[cfg(feature = "onnxruntime-dynamic")]
fn is_bare_name(p: &Path) -> bool {
    p.components().count() == 1 && !p.as_os_str().is_empty()
}

/// The directory of the shared library (or executable) this code is in.
#[cfg(unix)]
pub(crate) fn own_directory() -> Option<PathBuf> {
    let mut info = std::mem::MaybeUninit::<libc::Dl_info>::zeroed();
    let addr = own_directory as *const () as *const libc::c_void;
    // SAFETY: `addr` is the address of a function of this object, and
    // `info` is writable; dladdr only fills it.
    let ok = unsafe { libc::dladdr(addr, info.as_mut_ptr()) };
    if ok == 0 {
        return None;
    }
    // SAFETY: dladdr succeeded, so `info` is initialised; `dli_fname` is
    // NULL or a NUL-terminated path owned by the loader.
    let info = unsafe { info.assume_init() };
    if info.dli_fname.is_null() {
        return None;
    }
    // SAFETY: see above.
    let name = unsafe { std::ffi::CStr::from_ptr(info.dli_fname) };
    let path = PathBuf::from(std::ffi::OsStr::from_bytes(name.to_bytes()));
    path.parent().map(Path::to_path_buf)
}

#[cfg(not(unix))]
pub(crate) fn own_directory() -> Option<PathBuf> {
    None
}

/// Where ONNX Runtime is looked for, in order: the configured library (a
/// path, or a bare name for the dynamic loader); `ORT_DYLIB_PATH`; beside the
/// f3loc library itself (an install tree's `lib/`, an app's native library
/// directory); beside the executable, and in `onnxruntime/` there and one or
/// two directories up (a cargo build: `target/onnxruntime/`); last, the bare
/// name for the dynamic loader. Nothing of the machine the library was built
/// on is compiled in.
#[cfg(feature = "onnxruntime-dynamic")]
fn runtime_candidates(explicit: Option<&Path>) -> Vec<PathBuf> {
    if let Some(p) = explicit {
        return vec![p.to_path_buf()];
    }
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return vec![PathBuf::from(p)];
    }
    let name = runtime_file_name();
    let mut c = Vec::new();
    if let Some(d) = own_directory() {
        c.push(d.join(&name));
    }
    if let Ok(exe) = std::env::current_exe() {
        let mut dir = exe.parent().map(Path::to_path_buf);
        for _ in 0..3 {
            let Some(d) = dir else { break };
            c.push(d.join(&name));
            c.push(d.join("onnxruntime").join(&name));
            dir = d.parent().map(Path::to_path_buf);
        }
    }
    c.dedup();
    c.push(PathBuf::from(name));
    // Linux: ONNX Runtime 1.x's SONAME, which names it once a loader (the
    // JVM's System.loadLibrary, a program linked against it) has it.
    if cfg!(all(target_os = "linux", not(target_os = "android"))) {
        c.push(PathBuf::from("libonnxruntime.so.1"));
    }
    c
}

/// The runtime once loaded (loading succeeds once per process; a failure is
/// not kept, so a later call with the right path succeeds).
#[cfg(feature = "onnxruntime-dynamic")]
static ENVIRONMENT: Mutex<Option<(ort::environment::Environment, PathBuf)>> = Mutex::new(None);

/// The process's ONNX Runtime environment, loading the library on first use
/// (see `runtime_candidates` for where it is looked for). A library loaded
/// once stays for the process: a later call naming another path gets the
/// loaded one (and a log line saying so). A failed load is not remembered:
/// a wrong path, then the right one, loads the right one.
#[cfg(feature = "onnxruntime-dynamic")]
pub fn runtime(options: &RuntimeOptions) -> Result<ort::environment::Environment> {
    let mut slot = ENVIRONMENT.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((env, loaded)) = slot.as_ref() {
        if let Some(want) = &options.library {
            if want != loaded {
                log::warn!(
                    "ONNX Runtime is already loaded from {}; {} is not loaded again",
                    loaded.display(),
                    want.display()
                );
            }
        }
        return Ok(env.clone());
    }
    let candidates = runtime_candidates(options.library.as_deref());
    let mut tried = Vec::new();
    for path in &candidates {
        if !is_bare_name(path) && !path.is_file() {
            tried.push(format!("{} (no such file)", path.display()));
            continue;
        }
        match load_runtime(path) {
            Ok(env) => {
                log::info!("ONNX Runtime loaded from {}", path.display());
                *slot = Some((env.clone(), path.clone()));
                return Ok(env);
            }
            Err(e) => tried.push(format!("{}: {e}", path.display())),
        }
    }
    Err(Error::model(
        options
            .library
            .clone()
            .unwrap_or_else(|| PathBuf::from(runtime_file_name())),
        format!(
            "no ONNX Runtime 1.31 could be loaded (tried {}); name the library (a path, or a bare name after the app loaded it, as Android's System.loadLibrary(\"onnxruntime\") does), set ORT_DYLIB_PATH, or put it beside libf3loc",
            tried.join("; ")
        ),
    ))
}

/// Loads the library at `path` (a path or a bare name) and makes the environment.
#[cfg(feature = "onnxruntime-dynamic")]
fn load_runtime(path: &Path) -> std::result::Result<ort::environment::Environment, String> {
    ort::init_from(path)
        .map_err(|e| e.to_string())?
        .with_name("f3loc")
        .build()
        .map_err(|e| e.to_string())
}

/// The process's ONNX Runtime environment, linked into the app when it was
/// built (feature `onnxruntime-linked`): made on first use and shared.
/// [`RuntimeOptions::library`] is not used (a log line says so when set).
#[cfg(feature = "onnxruntime-linked")]
pub fn runtime(options: &RuntimeOptions) -> Result<ort::environment::Environment> {
    static ENVIRONMENT: Mutex<Option<ort::environment::Environment>> = Mutex::new(None);
    let mut slot = ENVIRONMENT.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = &options.library {
        log::warn!(
            "ONNX Runtime is linked into this build (feature onnxruntime-linked); {} is not loaded",
            p.display()
        );
    }
    if let Some(env) = slot.as_ref() {
        return Ok(env.clone());
    }
    let env = ort::init().with_name("f3loc").build().map_err(|e| {
        Error::model(
            "onnxruntime (linked)",
            format!("the linked ONNX Runtime did not start: {e}"),
        )
    })?;
    log::info!("ONNX Runtime linked at build time");
    *slot = Some(env.clone());
    Ok(env)
}

/// A monocular model held in memory: its manifest's JSON text and its ONNX
/// file's bytes — from an app's assets or bundle, a download, or built into
/// the library ([`ModelBytes::bundled`], feature `bundled-models`). Cheap to
/// clone (shared buffers).
#[derive(Clone)]
pub struct ModelBytes {
    /// The manifest (`mono.json`), JSON text.
    pub manifest: Arc<str>,
    /// The ONNX file the manifest describes, bytes.
    pub onnx: Arc<[u8]>,
}

impl ModelBytes {
    /// A model from its manifest's text and its ONNX bytes (checked when a
    /// localizer loads it).
    pub fn new(manifest_json: impl Into<String>, onnx: impl Into<Vec<u8>>) -> ModelBytes {
        ModelBytes {
            manifest: Arc::from(manifest_json.into()),
            onnx: Arc::from(onnx.into()),
        }
    }

    /// The default mono model, built into the library at compile time
    /// (`models/mono.json` and `models/mono.onnx` of the source tree; their
    /// bytes, not their paths).
    #[cfg(feature = "bundled-models")]
    pub fn bundled() -> ModelBytes {
        static MANIFEST: &str = include_str!("../../../models/mono.json");
        static ONNX: &[u8] = include_bytes!("../../../models/mono.onnx");
        ModelBytes {
            manifest: Arc::from(MANIFEST),
            onnx: Arc::from(ONNX),
        }
    }

    /// Loads the model (`name` says where it came from in errors).
    pub fn load(&self, name: &Path, options: &RuntimeOptions) -> Result<MonoModel> {
        let manifest = Manifest::from_json(&self.manifest, name)?;
        MonoModel::from_bytes(manifest, name, &self.onnx, options)
    }
}

impl std::fmt::Debug for ModelBytes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModelBytes")
            .field("manifest_bytes", &self.manifest.len())
            .field("onnx_bytes", &self.onnx.len())
            .finish()
    }
}

impl PartialEq for ModelBytes {
    fn eq(&self, other: &Self) -> bool {
        (Arc::ptr_eq(&self.onnx, &other.onnx) || self.onnx == other.onnx)
            && self.manifest == other.manifest
    }
}

/// A loaded monocular model: `run` takes an aligned image and gives column
/// depths (metres, left to right).
pub struct MonoModel {
    manifest: Manifest,
    path: PathBuf,
    session: ort::session::Session,
}

impl std::fmt::Debug for MonoModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MonoModel")
            .field("path", &self.path)
            .field("manifest", &self.manifest)
            .finish()
    }
}

fn tensor_shape(outlet: &ort::value::Outlet) -> Option<Vec<i64>> {
    outlet
        .dtype()
        .tensor_shape()
        .map(|s| s.iter().copied().collect())
}

fn shape_matches(got: &[i64], want: &[i64]) -> bool {
    // -1 (a symbolic dimension) matches anything.
    got.len() == want.len() && got.iter().zip(want).all(|(g, w)| *g == *w || *g < 0)
}

/// A tensor name the manifest check guaranteed is there.
fn named(n: &Option<String>) -> &str {
    n.as_deref().unwrap_or_default()
}

/// Reads the manifest at `manifest_path`, checks that it is of `kind`, and
/// reads the ONNX file `file(manifest)` beside it.
fn read_model(
    manifest_path: &Path,
    kind: ModelKind,
    file: impl Fn(&Manifest) -> &str,
) -> Result<(Manifest, PathBuf, Vec<u8>)> {
    let manifest = Manifest::load(manifest_path)?;
    if manifest.kind != kind {
        return Err(Error::model(
            manifest_path,
            format!("is a {:?} model, expected {kind:?}", manifest.kind),
        ));
    }
    let onnx = manifest_path
        .parent()
        .unwrap_or(Path::new("."))
        .join(file(&manifest));
    if !onnx.is_file() {
        return Err(Error::model(
            &onnx,
            format!(
                "the ONNX file named by {} is missing",
                manifest_path.display()
            ),
        ));
    }
    let bytes = std::fs::read(&onnx).map_err(|e| Error::io(&onnx, e))?;
    Ok((manifest, onnx, bytes))
}

/// An ONNX Runtime session for the model bytes `onnx` (`path` names it in
/// errors) whose inputs are exactly `inputs` and whose outputs include
/// `outputs` (name, shape; −1 in the graph matches any size).
fn open_session(
    path: &Path,
    onnx: &[u8],
    options: &RuntimeOptions,
    inputs: &[(&str, Vec<i64>)],
    outputs: &[(&str, Vec<i64>)],
) -> Result<ort::session::Session> {
    let env = runtime(options)?;
    let err = |e: String| Error::model(path, e);
    let mut builder = ort::session::Session::builder(&env)
        .map_err(|e| err(e.to_string()))?
        .with_intra_threads(options.intra_threads.max(1))
        .map_err(|e| err(e.to_string()))?
        .with_inter_threads(1)
        .map_err(|e| err(e.to_string()))?;
    let eps = execution_providers(&options.execution_providers).map_err(err)?;
    if !eps.is_empty() {
        builder = builder
            .with_execution_providers(eps)
            .map_err(|e| err(e.to_string()))?;
    }
    let session = builder
        .commit_from_memory(onnx)
        .map_err(|e| err(format!("not a loadable ONNX model: {e}")))?;
    let check =
        |what: &str, have: &[ort::value::Outlet], want: &[(&str, Vec<i64>)]| -> Result<()> {
            for (name, shape) in want {
                let Some(o) = have.iter().find(|o| o.name() == *name) else {
                    return Err(err(format!(
                        "has no {what} `{name}` (expected {shape:?}); its {what}s are {:?}",
                        have.iter().map(|o| o.name()).collect::<Vec<_>>()
                    )));
                };
                match tensor_shape(o) {
                    Some(s) if shape_matches(&s, shape) => {}
                    s => {
                        return Err(err(format!(
                            "{what} `{name}` has shape {s:?}, the manifest says {shape:?}"
                        )))
                    }
                }
            }
            Ok(())
        };
    check("input", session.inputs(), inputs)?;
    if session.inputs().len() != inputs.len() {
        return Err(err(format!(
            "has {} inputs, expected {} ({:?})",
            session.inputs().len(),
            inputs.len(),
            inputs.iter().map(|(n, _)| *n).collect::<Vec<_>>()
        )));
    }
    check("output", session.outputs(), outputs)?;
    Ok(session)
}

/// Copies the float32 output `name` of `outputs` into `dst`, which must have
/// its exact size.
fn copy_output(
    path: &Path,
    outputs: &ort::session::SessionOutputs<'_>,
    name: &str,
    dst: &mut [f32],
) -> Result<()> {
    let out = outputs
        .get(name)
        .ok_or_else(|| Error::model(path, format!("no output `{name}`")))?;
    let (_, values) = out
        .try_extract_tensor::<f32>()
        .map_err(|e| Error::model(path, format!("inference failed: {e}")))?;
    if values.len() != dst.len() {
        return Err(Error::model(
            path,
            format!(
                "output `{name}` has {} values, expected {}",
                values.len(),
                dst.len()
            ),
        ));
    }
    dst.copy_from_slice(values);
    Ok(())
}

fn check_len(what: &'static str, got: usize, want: usize) -> Result<()> {
    if got != want {
        return Err(Error::invalid(
            what,
            format!("{got} values, the model takes {want}"),
        ));
    }
    Ok(())
}

/// Checks that `input` is aligned into the camera of `m`.
fn check_aligned(m: &Manifest, input: &AlignedImage) -> Result<(usize, usize)> {
    let (w, h) = (m.input.width as usize, m.input.height as usize);
    if input.width != w
        || input.height != h
        || input.chw.len() != 3 * w * h
        || input.mask.len() != w * h
    {
        return Err(Error::invalid(
            "input",
            format!(
                "the aligned image is {} × {}, the model takes {w} × {h}",
                input.width, input.height
            ),
        ));
    }
    Ok((w, h))
}

fn image_inputs(m: &Manifest) -> Vec<(&str, Vec<i64>)> {
    let (w, h) = (m.input.width as i64, m.input.height as i64);
    vec![
        (named(&m.inputs.image), vec![1, 3, h, w]),
        (named(&m.inputs.mask), vec![1, h, w]),
    ]
}

impl MonoModel {
    /// Loads the model of the manifest at `manifest_path` and checks its
    /// inputs and outputs against the manifest.
    pub fn load(manifest_path: impl AsRef<Path>, options: &RuntimeOptions) -> Result<MonoModel> {
        let (manifest, onnx, bytes) =
            read_model(manifest_path.as_ref(), ModelKind::Monocular, |m| &m.file)?;
        Self::from_bytes(manifest, &onnx, &bytes, options)
    }

    /// A model from a manifest and the ONNX file's bytes (`path` names it in
    /// errors).
    pub fn from_bytes(
        manifest: Manifest,
        path: &Path,
        onnx: &[u8],
        options: &RuntimeOptions,
    ) -> Result<MonoModel> {
        manifest.check().map_err(|m| Error::model(path, m))?;
        if manifest.kind != ModelKind::Monocular {
            return Err(Error::model(
                path,
                format!("is a {:?} model, expected Monocular", manifest.kind),
            ));
        }
        let c = manifest.columns as i64;
        let mut outputs = vec![(manifest.outputs.depth.as_str(), vec![1, c])];
        if let Some(p) = &manifest.outputs.prob {
            outputs.push((p.as_str(), vec![1, c, manifest.depth.count as i64]));
        }
        let session = open_session(path, onnx, options, &image_inputs(&manifest), &outputs)?;
        Ok(MonoModel {
            manifest,
            path: path.to_path_buf(),
            session,
        })
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Runs the network on `input` (aligned into this model's camera) and
    /// writes the column depths (metres, left to right) into `depth`.
    pub fn run(&mut self, input: &AlignedImage, depth: &mut [f32]) -> Result<()> {
        self.run_with_prob(input, depth, None)
    }

    /// As [`MonoModel::run`], and writes the per-column distribution over the
    /// depth hypotheses (`columns × count`, column-major rows) into `prob`
    /// when given; a model without a `prob` output refuses that.
    pub fn run_with_prob(
        &mut self,
        input: &AlignedImage,
        depth: &mut [f32],
        prob: Option<&mut [f32]>,
    ) -> Result<()> {
        let m = &self.manifest;
        let (w, h) = check_aligned(m, input)?;
        check_len("depth", depth.len(), m.columns)?;
        if let Some(p) = &prob {
            check_len("prob", p.len(), m.columns * m.depth.count)?;
            if m.outputs.prob.is_none() {
                return Err(Error::model(&self.path, "the model has no `prob` output"));
            }
        }
        let path = &self.path;
        let err = |e: ort::Error| Error::model(path, format!("inference failed: {e}"));
        let image = ort::value::TensorRef::from_array_view(([1usize, 3, h, w], &input.chw[..]))
            .map_err(err)?;
        let mask = ort::value::TensorRef::from_array_view(([1usize, h, w], &input.mask[..]))
            .map_err(err)?;
        let outputs = self
            .session
            .run(ort::inputs![
                named(&m.inputs.image) => image,
                named(&m.inputs.mask) => mask,
            ])
            .map_err(err)?;
        copy_output(path, &outputs, &m.outputs.depth, depth)?;
        if let Some(p) = prob {
            copy_output(path, &outputs, named(&m.outputs.prob), p)?;
        }
        Ok(())
    }
}

/// A loaded multi-view model: [`MultiViewModel::encode`] turns each keyframe's
/// aligned image into column features once; [`MultiViewModel::run`] matches a
/// keyframe's features against those of its `sources()` predecessors.
pub struct MultiViewModel {
    manifest: Manifest,
    path: PathBuf,
    encoder: ort::session::Session,
    matcher: ort::session::Session,
    poses: Vec<f32>,
    stacked: Vec<f32>,
}

impl std::fmt::Debug for MultiViewModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MultiViewModel")
            .field("path", &self.path)
            .field("manifest", &self.manifest)
            .finish()
    }
}

impl MultiViewModel {
    /// Loads the encoder and the matcher of the manifest at `manifest_path`
    /// and checks both graphs against it.
    pub fn load(
        manifest_path: impl AsRef<Path>,
        options: &RuntimeOptions,
    ) -> Result<MultiViewModel> {
        let mp = manifest_path.as_ref();
        let (manifest, matcher_path, matcher) = read_model(mp, ModelKind::MultiView, |m| &m.file)?;
        let (_, encoder_path, encoder) =
            read_model(mp, ModelKind::MultiView, |m| named(&m.encoder))?;
        let (l, c) = (
            manifest.sources.unwrap_or(0),
            manifest.channels.unwrap_or(0),
        );
        let fcols = manifest.feature_columns.unwrap_or(manifest.columns);
        let (li, ci, fi, coli) = (l as i64, c as i64, fcols as i64, manifest.columns as i64);
        let features = named(&manifest.outputs.features);
        let encoder = open_session(
            &encoder_path,
            &encoder,
            options,
            &image_inputs(&manifest),
            &[(features, vec![1, ci, fi])],
        )?;
        let i = &manifest.inputs;
        let matcher = open_session(
            &matcher_path,
            &matcher,
            options,
            &[
                (named(&i.reference), vec![1, ci, fi]),
                (named(&i.sources), vec![1, li, ci, fi]),
                (named(&i.poses), vec![1, li, 3]),
            ],
            &[
                (manifest.outputs.depth.as_str(), vec![1, coli]),
                (
                    named(&manifest.outputs.prob),
                    vec![1, coli, manifest.depth.count as i64],
                ),
            ],
        )?;
        Ok(MultiViewModel {
            path: matcher_path,
            encoder,
            matcher,
            poses: vec![0.0; 3 * l],
            stacked: vec![0.0; l * c * fcols],
            manifest,
        })
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The number of source keyframes `L` the matcher takes.
    pub fn sources(&self) -> usize {
        self.manifest.sources.unwrap_or(0)
    }

    /// Columns of the features (`feature_columns`, else `columns`).
    pub fn feature_columns(&self) -> usize {
        self.manifest
            .feature_columns
            .unwrap_or(self.manifest.columns)
    }

    /// Values of one keyframe's features: channels × feature columns.
    pub fn feature_len(&self) -> usize {
        self.manifest.channels.unwrap_or(0) * self.feature_columns()
    }

    /// The column features of one aligned image (`feature_len()` values,
    /// `[C, feature columns]` row-major) into `features`.
    pub fn encode(&mut self, input: &AlignedImage, features: &mut [f32]) -> Result<()> {
        let n = self.feature_len();
        let m = &self.manifest;
        let (w, h) = check_aligned(m, input)?;
        check_len("features", features.len(), n)?;
        let path = &self.path;
        let err = |e: ort::Error| Error::model(path, format!("inference failed: {e}"));
        let image = ort::value::TensorRef::from_array_view(([1usize, 3, h, w], &input.chw[..]))
            .map_err(err)?;
        let mask = ort::value::TensorRef::from_array_view(([1usize, h, w], &input.mask[..]))
            .map_err(err)?;
        let outputs = self
            .encoder
            .run(ort::inputs![
                named(&m.inputs.image) => image,
                named(&m.inputs.mask) => mask,
            ])
            .map_err(err)?;
        copy_output(path, &outputs, named(&m.outputs.features), features)
    }

    /// Depth (metres per column) and its distribution (`columns × count`) of
    /// the keyframe whose features are `reference`, from `sources` (the
    /// features of the `sources()` previous keyframes, newest first) and
    /// `poses` (each source's pose in the keyframe's level frame: forward,
    /// left in metres, yaw in radians CCW, newest first).
    pub fn run(
        &mut self,
        reference: &[f32],
        sources: &[&[f32]],
        poses: &[crate::Motion2],
        depth: &mut [f32],
        prob: &mut [f32],
    ) -> Result<()> {
        let n = self.feature_len();
        let l = self.sources();
        let m = &self.manifest;
        check_len("reference", reference.len(), n)?;
        check_len("sources", sources.len(), l)?;
        check_len("poses", poses.len(), l)?;
        check_len("depth", depth.len(), m.columns)?;
        check_len("prob", prob.len(), m.columns * m.depth.count)?;
        for (k, (s, p)) in sources.iter().zip(poses).enumerate() {
            check_len("sources", s.len(), n)?;
            if !p.is_finite() {
                return Err(Error::invalid("poses", "a source pose is not finite"));
            }
            self.stacked[k * n..(k + 1) * n].copy_from_slice(s);
            self.poses[3 * k..3 * k + 3].copy_from_slice(&[
                p.forward as f32,
                p.left as f32,
                p.yaw as f32,
            ]);
        }
        let (c, cols) = (m.channels.unwrap_or(0), self.feature_columns());
        let path = &self.path;
        let err = |e: ort::Error| Error::model(path, format!("inference failed: {e}"));
        let r =
            ort::value::TensorRef::from_array_view(([1usize, c, cols], reference)).map_err(err)?;
        let s = ort::value::TensorRef::from_array_view(([1usize, l, c, cols], &self.stacked[..]))
            .map_err(err)?;
        let p = ort::value::TensorRef::from_array_view(([1usize, l, 3], &self.poses[..]))
            .map_err(err)?;
        let i = &m.inputs;
        let outputs = self
            .matcher
            .run(ort::inputs![
                named(&i.reference) => r,
                named(&i.sources) => s,
                named(&i.poses) => p,
            ])
            .map_err(err)?;
        copy_output(path, &outputs, &m.outputs.depth, depth)?;
        copy_output(path, &outputs, named(&m.outputs.prob), prob)
    }
}

/// A loaded fusion model: one distribution per column from the mono and the
/// multi-view ones and the source poses.
pub struct FusionModel {
    manifest: Manifest,
    path: PathBuf,
    session: ort::session::Session,
    poses: Vec<f32>,
}

impl std::fmt::Debug for FusionModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FusionModel")
            .field("path", &self.path)
            .field("manifest", &self.manifest)
            .finish()
    }
}

impl FusionModel {
    /// Loads the model of the manifest at `manifest_path` and checks its graph.
    pub fn load(manifest_path: impl AsRef<Path>, options: &RuntimeOptions) -> Result<FusionModel> {
        let (manifest, path, bytes) =
            read_model(manifest_path.as_ref(), ModelKind::Fusion, |m| &m.file)?;
        let l = manifest.sources.unwrap_or(0);
        let cols = manifest.columns as i64;
        let d = manifest.depth.count as i64;
        let i = &manifest.inputs;
        let session = open_session(
            &path,
            &bytes,
            options,
            &[
                (named(&i.poses), vec![1, l as i64, 3]),
                (named(&i.mono_prob), vec![1, cols, d]),
                (named(&i.mv_prob), vec![1, cols, d]),
            ],
            &[
                (manifest.outputs.depth.as_str(), vec![1, cols]),
                (named(&manifest.outputs.prob), vec![1, cols, d]),
            ],
        )?;
        Ok(FusionModel {
            manifest,
            path,
            session,
            poses: vec![0.0; 3 * l],
        })
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The fused depth (metres per column) from the mono and multi-view
    /// distributions (`columns × count` each) and the source poses (as
    /// [`MultiViewModel::run`] took them).
    pub fn run(
        &mut self,
        poses: &[crate::Motion2],
        mono_prob: &[f32],
        mv_prob: &[f32],
        depth: &mut [f32],
    ) -> Result<()> {
        let m = &self.manifest;
        let (cols, d) = (m.columns, m.depth.count);
        let l = m.sources.unwrap_or(0);
        check_len("poses", poses.len(), l)?;
        check_len("mono_prob", mono_prob.len(), cols * d)?;
        check_len("mv_prob", mv_prob.len(), cols * d)?;
        check_len("depth", depth.len(), cols)?;
        for (k, p) in poses.iter().enumerate() {
            self.poses[3 * k..3 * k + 3].copy_from_slice(&[
                p.forward as f32,
                p.left as f32,
                p.yaw as f32,
            ]);
        }
        let path = &self.path;
        let err = |e: ort::Error| Error::model(path, format!("inference failed: {e}"));
        let p = ort::value::TensorRef::from_array_view(([1usize, l, 3], &self.poses[..]))
            .map_err(err)?;
        let a =
            ort::value::TensorRef::from_array_view(([1usize, cols, d], mono_prob)).map_err(err)?;
        let b =
            ort::value::TensorRef::from_array_view(([1usize, cols, d], mv_prob)).map_err(err)?;
        let i = &m.inputs;
        let outputs = self
            .session
            .run(ort::inputs![
                named(&i.poses) => p,
                named(&i.mono_prob) => a,
                named(&i.mv_prob) => b,
            ])
            .map_err(err)?;
        copy_output(path, &outputs, &m.outputs.depth, depth)
    }
}

fn execution_providers(
    list: &[ExecutionProvider],
) -> std::result::Result<Vec<ort::ep::ExecutionProviderDispatch>, String> {
    #[allow(unused_mut)]
    let mut v = Vec::new();
    for ep in list {
        match ep {
            ExecutionProvider::Cpu => {}
            #[cfg(feature = "nnapi")]
            ExecutionProvider::Nnapi => v.push(ort::ep::NNAPI::default().build()),
            #[cfg(feature = "coreml")]
            ExecutionProvider::Coreml => v.push(ort::ep::CoreML::default().build()),
            #[cfg(feature = "xnnpack")]
            ExecutionProvider::Xnnpack => v.push(ort::ep::XNNPACK::default().build()),
            #[allow(unreachable_patterns)]
            other => {
                return Err(format!(
                    "execution provider {other:?} needs f3loc built with its cargo feature (nnapi, coreml, xnnpack)"
                ))
            }
        }
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest() -> Manifest {
        serde_json::from_str(
            r#"{"schema":"f3loc.model","version":1,"kind":"monocular","file":"mono.onnx",
            "input":{"width":160,"height":120,"layout":"nchw","color":"rgb","mean":[0.5,0.5,0.5],"std":[0.5,0.5,0.5]},
            "camera":{"fx":60,"fy":60,"cx":80,"cy":60},"columns":40,
            "depth":{"count":128,"min":0.1,"max":15,"spacing":"inverse_power","power":-0.2},
            "inputs":{"image":"image","mask":"mask"},"outputs":{"depth":"depth","prob":"prob"}}"#,
        )
        .unwrap()
    }

    #[test]
    fn depth_hypotheses_are_the_papers() {
        let d = manifest().depth.values();
        assert_eq!(d.len(), 128);
        assert!((d[0] - 0.1).abs() < 1e-12 && (d[127] - 15.0).abs() < 1e-9);
        assert!(d.windows(2).all(|w| w[1] > w[0]));
    }

    #[test]
    fn manifests_are_checked() {
        assert!(manifest().check().is_ok());
        let mut m = manifest();
        m.input.layout = "nhwc".into();
        assert!(m.check().is_err());
        let mut m = manifest();
        m.columns = 1;
        assert!(m.check().is_err());
        let mut m = manifest();
        m.schema = "other".into();
        assert!(m.check().is_err());
        let c = manifest().column_camera();
        assert!((c.f_w - 0.375).abs() < 1e-12);
    }

    fn multi_view() -> Manifest {
        let mut m = manifest();
        m.kind = ModelKind::MultiView;
        m.file = "mv.onnx".into();
        m.encoder = Some("mv_encoder.onnx".into());
        m.sources = Some(3);
        m.channels = Some(32);
        m.inputs.reference = Some("reference".into());
        m.inputs.sources = Some("sources".into());
        m.inputs.poses = Some("poses".into());
        m.outputs.features = Some("features".into());
        m
    }

    #[test]
    fn multi_view_and_fusion_manifests_name_what_they_need() {
        assert!(multi_view().check().is_ok());
        let mut m = multi_view();
        m.encoder = None;
        assert!(m.check().unwrap_err().contains("encoder"));
        let mut m = multi_view();
        m.inputs.poses = None;
        assert!(m.check().unwrap_err().contains("inputs.poses"));
        let mut m = multi_view();
        m.sources = Some(0);
        assert!(m.check().unwrap_err().contains("sources"));
        let mut m = multi_view();
        m.channels = None;
        assert!(m.check().unwrap_err().contains("channels"));
        // A mono manifest's kind must be spelled as documented.
        let text = serde_json::to_string(&multi_view()).unwrap();
        assert!(text.contains(r#""kind":"multi_view""#), "{text}");

        let mut f = manifest();
        f.kind = ModelKind::Fusion;
        f.inputs = InputNames {
            poses: Some("poses".into()),
            mono_prob: Some("mono_prob".into()),
            ..InputNames::default()
        };
        f.sources = Some(3);
        assert!(f.check().unwrap_err().contains("inputs.mv_prob"));
        f.inputs.mv_prob = Some("mv_prob".into());
        assert!(f.check().is_ok());
        f.outputs.prob = None;
        assert!(f.check().unwrap_err().contains("outputs.prob"));

        // Models used together must share the camera, columns and hypotheses.
        let mono = manifest();
        assert!(mono.check_compatible(&multi_view()).is_ok());
        let mut other = multi_view();
        other.camera.fx = 100.0;
        assert!(mono
            .check_compatible(&other)
            .unwrap_err()
            .contains("camera"));
        let mut other = multi_view();
        other.depth.count = 64;
        assert!(mono.check_compatible(&other).unwrap_err().contains("depth"));
    }
}
