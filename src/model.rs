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
//! ONNX Runtime is loaded at run time (`ort`'s `load-dynamic`): from the path in
//! [`RuntimeOptions::library`], else `ORT_DYLIB_PATH`, else
//! `libonnxruntime.so` beside the executable or in `target/onnxruntime/`
//! (where `tools/fetch-onnxruntime.sh` puts PyPI's build).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::camera::Intrinsics;
use crate::error::{Error, Result};
use crate::gravity::{AlignedImage, Normalisation};
use crate::rays::ColumnCamera;

/// The schema name of every manifest.
pub const SCHEMA: &str = "f3loc.model";

/// What a model computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// One image → per-column depth (the paper's mono net).
    Monocular,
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

/// Tensor names of the network's inputs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InputNames {
    /// The image, `[1, 3, height, width]` float32.
    pub image: String,
    /// The observability mask, `[1, height, width]` float32 (1 = observed).
    pub mask: String,
}

/// Tensor names of the network's outputs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OutputNames {
    /// Per-column depth, `[1, columns]` float32, metres.
    pub depth: String,
    /// Per-column distribution over the hypotheses, `[1, columns, count]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prob: Option<String>,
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
    /// The ONNX file, relative to the manifest.
    pub file: String,
    /// The input image.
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
        let m: Manifest = serde_json::from_str(&text)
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

fn runtime_candidates(explicit: Option<&Path>) -> Vec<PathBuf> {
    let name = format!(
        "{}onnxruntime{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    );
    let mut c = Vec::new();
    if let Some(p) = explicit {
        c.push(p.to_path_buf());
        return c;
    }
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        c.push(PathBuf::from(p));
        return c;
    }
    if let Ok(exe) = std::env::current_exe() {
        let mut dir = exe.parent().map(Path::to_path_buf);
        // The executable's directory, and target/onnxruntime of a cargo build
        // (target/release/f3loc, target/release/deps/test-…).
        for _ in 0..3 {
            let Some(d) = dir else { break };
            c.push(d.join(&name));
            c.push(d.join("onnxruntime").join(&name));
            dir = d.parent().map(Path::to_path_buf);
        }
    }
    c.push(
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("target/onnxruntime")
            .join(&name),
    );
    c
}

static ENVIRONMENT: OnceLock<
    std::result::Result<(ort::environment::Environment, PathBuf), String>,
> = OnceLock::new();

/// The process's ONNX Runtime environment, loading the library on first use.
/// The library is loaded once per process: a later call with another path
/// gets the first one.
pub fn runtime(options: &RuntimeOptions) -> Result<ort::environment::Environment> {
    let got = ENVIRONMENT.get_or_init(|| {
        let candidates = runtime_candidates(options.library.as_deref());
        let Some(path) = candidates.iter().find(|p| p.is_file()) else {
            return Err(format!(
                "no ONNX Runtime library found (looked for {}); run tools/fetch-onnxruntime.sh, or set ORT_DYLIB_PATH to libonnxruntime.so.1.31.1 from PyPI's onnxruntime==1.31.1",
                candidates.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
            ));
        };
        let builder = ort::init_from(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let env = builder
            .with_name("f3loc")
            .build()
            .map_err(|e| format!("{}: {e}", path.display()))?;
        Ok((env, path.clone()))
    });
    match got {
        Ok((env, _)) => Ok(env.clone()),
        Err(m) => Err(Error::model(
            options
                .library
                .clone()
                .unwrap_or_else(|| PathBuf::from("onnxruntime")),
            m.clone(),
        )),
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

impl MonoModel {
    /// Loads the model of the manifest at `manifest_path` and checks its
    /// inputs and outputs against the manifest.
    pub fn load(manifest_path: impl AsRef<Path>, options: &RuntimeOptions) -> Result<MonoModel> {
        let manifest_path = manifest_path.as_ref();
        let manifest = Manifest::load(manifest_path)?;
        let onnx = manifest_path
            .parent()
            .unwrap_or(Path::new("."))
            .join(&manifest.file);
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
        let env = runtime(options)?;
        let err = |e: String| Error::model(path, e);
        let mut builder = ort::session::Session::builder(&env)
            .map_err(|e| err(e.to_string()))?
            .with_intra_threads(options.intra_threads.max(1))
            .map_err(|e| err(e.to_string()))?
            .with_inter_threads(1)
            .map_err(|e| err(e.to_string()))?;
        let eps = execution_providers(&options.execution_providers).map_err(|m| err(m))?;
        if !eps.is_empty() {
            builder = builder
                .with_execution_providers(eps)
                .map_err(|e| err(e.to_string()))?;
        }
        let session = builder
            .commit_from_memory(onnx)
            .map_err(|e| err(format!("not a loadable ONNX model: {e}")))?;
        let (w, h) = (manifest.input.width as i64, manifest.input.height as i64);
        let want_in = [
            (&manifest.inputs.image, vec![1, 3, h, w]),
            (&manifest.inputs.mask, vec![1, h, w]),
        ];
        for (name, shape) in &want_in {
            let Some(o) = session.inputs().iter().find(|o| o.name() == name.as_str()) else {
                return Err(err(format!(
                    "has no input `{name}` (expected {shape:?}); its inputs are {:?}",
                    session
                        .inputs()
                        .iter()
                        .map(|o| o.name())
                        .collect::<Vec<_>>()
                )));
            };
            match tensor_shape(o) {
                Some(s) if shape_matches(&s, shape) => {}
                s => {
                    return Err(err(format!(
                        "input `{name}` has shape {s:?}, the manifest says {shape:?}"
                    )))
                }
            }
        }
        if session.inputs().len() != 2 {
            return Err(err(format!(
                "has {} inputs, expected 2 (image, mask)",
                session.inputs().len()
            )));
        }
        let c = manifest.columns as i64;
        let mut want_out = vec![(manifest.outputs.depth.clone(), vec![1, c])];
        if let Some(p) = &manifest.outputs.prob {
            want_out.push((p.clone(), vec![1, c, manifest.depth.count as i64]));
        }
        for (name, shape) in &want_out {
            let Some(o) = session.outputs().iter().find(|o| o.name() == name.as_str()) else {
                return Err(err(format!(
                    "has no output `{name}` (expected {shape:?}); its outputs are {:?}",
                    session
                        .outputs()
                        .iter()
                        .map(|o| o.name())
                        .collect::<Vec<_>>()
                )));
            };
            match tensor_shape(o) {
                Some(s) if shape_matches(&s, shape) => {}
                s => {
                    return Err(err(format!(
                        "output `{name}` has shape {s:?}, the manifest says {shape:?}"
                    )))
                }
            }
        }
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
        let (w, h) = (
            self.manifest.input.width as usize,
            self.manifest.input.height as usize,
        );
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
        if depth.len() != self.manifest.columns {
            return Err(Error::invalid(
                "depth",
                format!(
                    "{} values for {} columns",
                    depth.len(),
                    self.manifest.columns
                ),
            ));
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
                self.manifest.inputs.image.as_str() => image,
                self.manifest.inputs.mask.as_str() => mask,
            ])
            .map_err(err)?;
        let out = outputs
            .get(&self.manifest.outputs.depth)
            .ok_or_else(|| Error::model(path, "no depth output"))?;
        let (_, values) = out.try_extract_tensor::<f32>().map_err(err)?;
        if values.len() != depth.len() {
            return Err(Error::model(
                path,
                format!(
                    "depth output has {} values, expected {}",
                    values.len(),
                    depth.len()
                ),
            ));
        }
        depth.copy_from_slice(values);
        Ok(())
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
}
