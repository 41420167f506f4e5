//! The localizer: camera frames in, a pose on the floorplan out.
//!
//! Per frame ([`Localizer::push_frame`]): the tracker's relative motion is
//! reduced to the plane of gravity and accumulated; on a *keyframe* (the device
//! moved ≥ `min_distance_m`, turned ≥ `min_rotation_rad`, or `max_interval_s`
//! passed; AMCL's `update_min_d` / `update_min_a`) the accumulated motion
//! moves the belief, the image is gravity-aligned into the model's camera, the
//! observation model gives per-column floorplan depths, those become rays and
//! the rays update the belief. Between keyframes the last keyframe's estimate
//! is moved by the accumulated motion: cheap, no network, no filter pass.
//! A device that measures the rays itself (LiDAR, a laser scanner) hands
//! them to [`Localizer::push_rays`] instead, and the networks do not run.
//!
//! Frames: the estimate's pose is in the floorplan's world frame ([`Pose2`]:
//! metres, x right, y up the map image, yaw counter-clockwise from +x) and
//! describes the camera's optical axis projected on the floor. The IMU gravity
//! is in the camera frame of the image (x right, y down, z forward, any
//! magnitude); the tracker's motion is a [`VioDelta`] (ARKit / ARCore camera
//! axes) or an already planar [`Motion2`].
//!
//! Threading: [`Localizer`] is `Send + Sync`. Frames are processed one at a time
//! (a second `push_frame` waits for the first); [`Localizer::estimate`] never
//! waits for a frame in progress: it returns the latest published estimate.
//!
//! Bad input: `push_frame` is all or nothing. A frame with a non-finite or
//! zero gravity, a non-unit quaternion, an absurd motion, a timestamp that does
//! not increase or an image that does not match its description is refused
//! with an [`Error::InvalidArgument`] naming the argument, and the localizer is
//! exactly as before; the caller folds that frame's motion into the next delta
//! (or hands it to [`Localizer::push_motion`]). A frame tilted beyond
//! `max_tilt_rad` is used for its motion only, and the estimate's hint says to
//! hold the phone more upright.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, RwLock};
use std::time::Instant;

use crate::camera::{ImageView, Intrinsics};
use crate::depth::{DepthFrame, DepthRays, DepthScanner};
use crate::desdf::{Desdf, DesdfParams, Progress};
use crate::error::{Error, Result};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::filter::{FilterConfig, HistogramFilter, MassMask, MotionNoise, TransitionModel};
use crate::floorplan::{Floorplan, MemoryBudget};
use crate::geometry::{wrap_angle, Motion2, Pose2};
use crate::gravity::{AlignedImage, Aligner, Tilt};
use crate::large_floor::{LargeFloorPolicy, LargeFloorStatus, Windows};
use crate::model::{ModelBytes, MonoModel, RuntimeOptions};
use crate::observation::{KeyframeColumns, MultiViewPolicy, Observer};
use crate::rays::{ColumnCamera, RayFan};
use crate::recording::VioPose;
use crate::tracker::TrackerFromMap;

/// When to run the networks and the measurement update.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct KeyframePolicy {
    /// Distance moved since the last keyframe, metres.
    pub min_distance_m: f64,
    /// Rotation since the last keyframe, radians.
    pub min_rotation_rad: f64,
    /// Time since the last keyframe, seconds.
    pub max_interval_s: f64,
}

impl Default for KeyframePolicy {
    fn default() -> Self {
        KeyframePolicy {
            min_distance_m: 0.25,
            min_rotation_rad: 15f64.to_radians(),
            max_interval_s: 1.0,
        }
    }
}

/// When the estimate counts as tracking, and when as lost.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct StatePolicy {
    /// Tracking needs a horizontal accuracy (1σ of the mass around the best mode) of at most this, metres.
    pub tracking_accuracy_m: f64,
    /// ... and at least this much of the belief within 1 m of the best mode.
    pub tracking_mass: f64,
    /// A keyframe whose rays differ from the floorplan's at the estimate by
    /// more than this (mean absolute difference, metres) does not fit.
    pub misfit_m: f64,
    /// After this many consecutive misfits while tracking, the localizer is
    /// lost and re-injects mass everywhere.
    pub lost_after: u32,
    /// Fraction of uniform mass injected at every keyframe while lost (AMCL's
    /// recovery).
    pub recovery_injection: f64,
}

impl Default for StatePolicy {
    fn default() -> Self {
        StatePolicy {
            tracking_accuracy_m: 0.5,
            tracking_mass: 0.6,
            misfit_m: 1.0,
            lost_after: 4,
            recovery_injection: 0.2,
        }
    }
}

/// The likelihood's temperature λ following how well the rays fit the
/// floorplan: λ = `per_misfit` × the running mean of the keyframes' ray
/// misfit (mean |observed − floorplan| over the rays at the estimate,
/// metres; [`Location::ray_misfit_m`]), kept within [`min_m`, `max_m`].
/// Rays that fit the plan to a few decimetres keep a sharp likelihood;
/// a network that reads a building's photographs a metre off gets a wider
/// one, so a wrong place that happens to fit a few frames better does not
/// take the belief. Until the first misfit is known, `filter.lambda`. The
/// misfit is taken at the estimate, so while the estimate is wrong it also
/// measures that, and λ is wider then too. The running mean survives
/// [`Localizer::relocalize`] and [`Localizer::reset`] clears it. Not used
/// by the venue localizer (its levels' evidences need one λ). Each fine
/// window of a large floor starts its own. Measured in docs/accuracy.md
/// ("The likelihood's temperature").
///
/// [`min_m`]: AdaptiveLambda::min_m
/// [`max_m`]: AdaptiveLambda::max_m
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct AdaptiveLambda {
    /// Metres of λ per metre of running misfit.
    pub per_misfit: f64,
    /// Smallest λ, metres.
    pub min_m: f64,
    /// Largest λ, metres.
    pub max_m: f64,
    /// Weight of each new keyframe's misfit in the running mean, in (0, 1].
    pub smoothing: f64,
}

impl Default for AdaptiveLambda {
    fn default() -> Self {
        AdaptiveLambda {
            per_misfit: 10.0,
            min_m: 5.0,
            max_m: 30.0,
            smoothing: 0.2,
        }
    }
}

impl AdaptiveLambda {
    /// λ for a running misfit of `misfit_m` metres.
    pub fn lambda(&self, misfit_m: f64) -> f64 {
        (self.per_misfit * misfit_m).clamp(self.min_m, self.max_m)
    }

    fn check(&self) -> Result<()> {
        require_positive(&[
            ("adaptive_lambda.per_misfit", self.per_misfit),
            ("adaptive_lambda.min_m", self.min_m),
            ("adaptive_lambda.max_m", self.max_m),
        ])?;
        if self.max_m < self.min_m {
            return Err(Error::invalid(
                "adaptive_lambda.max_m",
                format!("{} is below min_m {}", self.max_m, self.min_m),
            ));
        }
        if !(self.smoothing > 0.0 && self.smoothing <= 1.0) {
            return Err(Error::invalid(
                "adaptive_lambda.smoothing",
                format!("{} is not in (0, 1]", self.smoothing),
            ));
        }
        Ok(())
    }
}

/// Everything a [`Localizer`] needs besides the floorplan.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct LocalizerConfig {
    /// The monocular model's manifest (`mono.json` in [`default_models_dir`]
    /// by default).
    pub model: PathBuf,
    /// The mono model held in memory (an app's assets or bundle); when set,
    /// `model` is not read. Default: the models built into the library with
    /// the feature `bundled-models`, none without it. Not part of the JSON
    /// form; `use_models` and a JSON `model` clear it.
    #[serde(skip)]
    pub model_bytes: Option<ModelBytes>,
    /// The multi-view model's manifest (`mv.json`); `None` (the default): the
    /// mono model alone. Needs `fusion` too. Off by default: on the measured
    /// walks it adds nothing to the mono model's accuracy for 8–10 ms more
    /// per keyframe (docs/accuracy.md); [`LocalizerConfig::use_multi_view`]
    /// turns it on.
    pub multi_view: Option<PathBuf>,
    /// The fusion model's manifest (`fusion.json`), with `multi_view`.
    pub fusion: Option<PathBuf>,
    /// When the multi-view model runs.
    pub multi_view_policy: MultiViewPolicy,
    /// ONNX Runtime: library, threads, execution providers.
    pub runtime: RuntimeOptions,
    /// The DESDF's grid.
    pub desdf: DesdfParams,
    /// Where to cache the DESDF (built and written when missing or stale).
    pub desdf_cache: Option<PathBuf>,
    /// A directory to cache DESDFs in, one file per floorplan
    /// ([`desdf_cache_file`]: named by the floorplan's checksum), for an app
    /// that opens several plans (Android's `Context.cacheDir`, iOS's
    /// `Caches`); created when missing. `desdf_cache`, when set, wins.
    pub desdf_cache_dir: Option<PathBuf>,
    /// Called while the DESDF is built (not when it comes from the cache),
    /// from the builder's worker threads: a 75 × 81 m plan takes seconds the
    /// first time. Not part of the JSON form.
    #[serde(skip)]
    pub desdf_progress: Option<DesdfProgress>,
    /// The histogram filter.
    pub filter: FilterConfig,
    /// λ following the rays' fit to the floorplan ([`AdaptiveLambda`], on
    /// by default); `None` (JSON `null`): `filter.lambda` throughout.
    pub adaptive_lambda: Option<AdaptiveLambda>,
    /// Cells nearer a wall than this cannot hold the camera, metres.
    pub wall_clearance_m: f64,
    /// The rays taken from the model's columns.
    pub rays: RayFan,
    /// How a depth image becomes rays ([`Localizer::push_depth`]).
    pub depth: DepthRays,
    /// Keyframe selection.
    pub keyframes: KeyframePolicy,
    /// Tracking / lost decisions.
    pub states: StatePolicy,
    /// Frames tilted further than this from upright (angle between the image's
    /// down axis and gravity, radians) are used for their motion only.
    pub max_tilt_rad: f64,
    /// A motion longer than this between two frames is refused, metres.
    pub max_step_m: f64,
    /// No observation model: the localizer takes scans
    /// ([`Localizer::push_rays`]) only, loads no network and needs no ONNX
    /// Runtime, and refuses camera frames. For devices that measure the
    /// rays themselves (LiDAR, a laser scanner). `model`, `multi_view`,
    /// `fusion` and `runtime` are then unused.
    pub scans_only: bool,
    /// Floors too large for one dense belief ([`crate::large_floor::is_large`]:
    /// above about 11 500 m² at 0.1 m) are localized coarse to fine with this
    /// policy ([`crate::large_floor`]); `None` (JSON `null`): always dense,
    /// which the memory budget may refuse.
    pub large_floor: Option<LargeFloorPolicy>,
}

impl Default for LocalizerConfig {
    fn default() -> Self {
        LocalizerConfig {
            model: default_model(),
            model_bytes: bundled_model(),
            multi_view: None,
            fusion: None,
            multi_view_policy: MultiViewPolicy::default(),
            runtime: RuntimeOptions::default(),
            desdf: DesdfParams::default(),
            desdf_cache: None,
            desdf_cache_dir: None,
            desdf_progress: None,
            filter: FilterConfig {
                lambda: DEFAULT_LAMBDA,
                transition: TransitionModel::Exact(DEFAULT_MOTION_NOISE),
                ..FilterConfig::default()
            },
            adaptive_lambda: Some(AdaptiveLambda::default()),
            wall_clearance_m: 0.1,
            rays: RayFan::default(),
            depth: DepthRays::default(),
            keyframes: KeyframePolicy::default(),
            states: StatePolicy::default(),
            max_tilt_rad: 40f64.to_radians(),
            max_step_m: 3.0,
            scans_only: false,
            large_floor: Some(LargeFloorPolicy::default()),
        }
    }
}

/// A DESDF build's progress callback ([`LocalizerConfig::desdf_progress`]):
/// called with rows done and rows in all, from worker threads, at most about
/// a hundred times a build.
#[derive(Clone)]
pub struct DesdfProgress(Arc<dyn Fn(Progress) + Send + Sync>);

impl DesdfProgress {
    /// Wraps `f`.
    pub fn new(f: impl Fn(Progress) + Send + Sync + 'static) -> DesdfProgress {
        DesdfProgress(Arc::new(f))
    }

    fn callback(&self) -> &(dyn Fn(Progress) + Sync) {
        &*self.0
    }
}

impl std::fmt::Debug for DesdfProgress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("DesdfProgress(..)")
    }
}

impl PartialEq for DesdfProgress {
    /// The same callback.
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

/// The DESDF cache file of `map` in the directory `dir`
/// (`f3loc-desdf-<checksum>.bin`, the floorplan's CRC-32 in hex, doors
/// included): what [`LocalizerConfig::desdf_cache_dir`] uses. A cache built
/// with other DESDF parameters is rebuilt and rewritten in place.
pub fn desdf_cache_file(dir: &Path, map: &Floorplan) -> PathBuf {
    dir.join(format!("f3loc-desdf-{:08x}.bin", map.checksum()))
}

/// λ of the localizer's likelihood, metres: sharper than the reference's 40
/// (which `FilterConfig::reference()` keeps). On the held-out simulated walks of
/// the README (100 frames each, default model), success at 1 m over the last
/// 10 frames is 78 % with λ = 40, 90 % with 15, 94 % with 8 and 96 % with 5.
pub const DEFAULT_LAMBDA: f64 = 5.0;

/// The localizer's motion noise between keyframes: 1.5 cm + 3 % of the
/// distance, 0.6° + 3 % of the turn (and 3 % cross terms), tighter than the
/// filter's generic [`MotionNoise::default`] (5 cm + 10 %, 1.7° + 10 %) and
/// still several times the drift of phone VIO (about 1 % of the distance).
/// Chosen on a tuning set of 40 simulated walks on layouts used by nothing
/// else (`tools/make_eval_set.sh /data/tune 40 2 15 50000`): success at 1 m
/// 90 % with either, RMSE of the successful 0.143 → 0.119 m (roll/pitch ±2°)
/// and 0.143 → 0.121 m (±15°); 2.5 cm + 5 % gave 0.126 / 0.128 m.
pub const DEFAULT_MOTION_NOISE: MotionNoise = MotionNoise {
    trans_floor_m: 0.015,
    rot_floor_rad: 0.01,
    alpha1: 0.03,
    alpha2: 0.03,
    alpha3: 0.03,
    alpha4: 0.03,
};

/// Overlays the user's settings `user` on the defaults `base` (both JSON): an
/// object merges field by field, recursively; anything else replaces the
/// default. An enum's value (an object tagged `kind`, or serde's `{"Variant":
/// {...}}`) merges only into the same variant; another variant replaces it
/// whole. `path` names the setting in errors (`filter.lambda`).
fn merge_settings(
    base: &mut serde_json::Value,
    user: serde_json::Value,
    path: &str,
) -> std::result::Result<(), String> {
    use serde_json::Value;
    let variant = |v: &serde_json::Map<String, Value>| -> Option<String> {
        if let Some(Value::String(k)) = v.get("kind") {
            return Some(k.clone());
        }
        match (v.len(), v.iter().next()) {
            (1, Some((k, Value::Object(_)))) if k.starts_with(|c: char| c.is_ascii_uppercase()) => {
                Some(k.clone())
            }
            _ => None,
        }
    };
    match (base, user) {
        (Value::Object(b), Value::Object(u)) => {
            let (bv, uv) = (variant(b), variant(&u));
            if bv.is_some() && uv.is_some() && bv != uv {
                *b = u;
                return Ok(());
            }
            for (k, v) in u {
                let at = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match b.get_mut(&k) {
                    Some(slot) => merge_settings(slot, v, &at)?,
                    None => {
                        let known: Vec<&str> = b.keys().map(String::as_str).collect();
                        return Err(format!(
                            "unknown setting `{at}` (known here: {})",
                            known.join(", ")
                        ));
                    }
                }
            }
            Ok(())
        }
        (slot, u) => {
            *slot = u;
            Ok(())
        }
    }
}

/// The models built into the library (feature `bundled-models`).
fn bundled_model() -> Option<ModelBytes> {
    #[cfg(feature = "bundled-models")]
    return Some(ModelBytes::bundled());
    #[cfg(not(feature = "bundled-models"))]
    None
}

/// The default mono model: `mono.json` in [`default_models_dir`].
pub fn default_model() -> PathBuf {
    default_models_dir().join("mono.json")
}

/// The directory of the default models, found at run time (nothing of the
/// machine the library was built on is compiled in): `F3LOC_MODEL_DIR` when
/// set; else the first directory holding `mono.json` among
/// `share/f3loc/models/` beside the f3loc library's directory (an install
/// tree from `tools/dist.sh`: `lib/` and `share/`), and `models/` beside the
/// library or the executable or up to three directories above either (an
/// app's files; a cargo build in the checkout: `target/release/…`); else
/// `models` in the working directory. An app names its models instead ([`LocalizerConfig::use_models`]).
pub fn default_models_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("F3LOC_MODEL_DIR").filter(|d| !d.is_empty()) {
        return PathBuf::from(d);
    }
    let mut candidates = Vec::new();
    let lib = crate::model::own_directory();
    if let Some(up) = lib.as_deref().and_then(Path::parent) {
        candidates.push(up.join("share/f3loc/models"));
    }
    let exe = std::env::current_exe().ok();
    let exe_dir = exe.as_deref().and_then(Path::parent);
    for base in lib.as_deref().into_iter().chain(exe_dir) {
        candidates.extend(base.ancestors().take(4).map(|d| d.join("models")));
    }
    candidates
        .into_iter()
        .find(|d| d.join("mono.json").is_file())
        .unwrap_or_else(|| PathBuf::from("models"))
}

impl LocalizerConfig {
    /// The memory budget a floorplan to be localized with this configuration
    /// loads with (`Floorplan::from_yaml`, `Venue::load`,
    /// `Venue::from_imdf`): with [`LocalizerConfig::large_floor`], the
    /// coarse grid's (a floor too large for a dense belief still loads),
    /// else the default.
    pub fn floorplan_budget(&self) -> MemoryBudget {
        match &self.large_floor {
            Some(p) => p.budget(),
            None => MemoryBudget::default(),
        }
    }

    /// A configuration from JSON (what `f3loc default-config` prints): any
    /// subset of the fields, at any level of nesting — `{"filter":
    /// {"lambda": 6}}` changes λ alone — and every field not given keeps
    /// [`LocalizerConfig::default`]'s value (the localizer's defaults, e.g.
    /// λ = [`DEFAULT_LAMBDA`], not [`FilterConfig::default`]'s; with the
    /// default `adaptive_lambda`, `filter.lambda` weighs the first keyframe
    /// and the running misfit the rest, within its bounds). A setting
    /// that does not exist is refused with its path, so a typo never passes
    /// silently; so is a value of the wrong type.
    pub fn from_json(text: &str) -> Result<LocalizerConfig> {
        let bad = |m: String| Error::invalid("config", m);
        let user: serde_json::Value =
            serde_json::from_str(text).map_err(|e| bad(format!("not JSON: {e}")))?;
        let mut merged = serde_json::to_value(LocalizerConfig::default())
            .map_err(|e| bad(format!("the defaults do not serialise: {e}")))?;
        let names_model = user.get("model").is_some();
        merge_settings(&mut merged, user, "").map_err(bad)?;
        let mut c: LocalizerConfig =
            serde_json::from_value(merged).map_err(|e| bad(e.to_string()))?;
        // A model named in the JSON is read from its file; otherwise the
        // built-in one stays the default.
        c.model_bytes = if names_model { None } else { bundled_model() };
        Ok(c)
    }

    /// The transition's motion noise (standard deviations in metres and
    /// radians, see [`MotionNoise`]): that of [`TransitionModel::Exact`], or
    /// `None` with the reference's fixed kernel.
    pub fn motion_noise(&self) -> Option<MotionNoise> {
        match self.filter.transition {
            TransitionModel::Exact(n) => Some(n),
            _ => None,
        }
    }

    /// Uses the exact transition with `noise`.
    pub fn set_motion_noise(&mut self, noise: MotionNoise) {
        self.filter.transition = TransitionModel::Exact(noise);
    }

    /// Uses the mono model held in memory (`bytes`) instead of a file.
    pub fn use_model_bytes(&mut self, bytes: ModelBytes) {
        self.model_bytes = Some(bytes);
    }

    /// Uses the mono model at `path`: a directory holding `mono.json`, or a
    /// mono manifest. The multi-view setting is left as it is.
    pub fn use_models(&mut self, path: impl AsRef<Path>) {
        let path = path.as_ref();
        self.model_bytes = None;
        self.model = if path.is_dir() {
            path.join("mono.json")
        } else {
            path.to_path_buf()
        };
    }

    /// Adds the multi-view and fusion models of the directory `dir`
    /// (`mv.json` and `fusion.json`: the paper's full observation model) to
    /// the mono model; they are checked when the localizer loads them.
    pub fn use_multi_view(&mut self, dir: impl AsRef<Path>) {
        let dir = dir.as_ref();
        self.multi_view = Some(dir.join("mv.json"));
        self.fusion = Some(dir.join("fusion.json"));
    }

    /// The mono model alone (no multi-view, no fusion): the paper's "mono only".
    pub fn mono_only(mut self) -> Self {
        self.multi_view = None;
        self.fusion = None;
        self
    }

    /// No observation model: scans only ([`LocalizerConfig::scans_only`]).
    pub fn without_camera(mut self) -> Self {
        self.scans_only = true;
        self
    }
}

/// The tracker's relative motion between two frames: the pose of the current
/// camera in the previous camera's frame (`prev_from_cur = world_from_prev⁻¹ ·
/// world_from_cur`), with ARKit's and ARCore's camera axes (x right, y up,
/// looking along −z): translation in metres, rotation a unit quaternion
/// `[x, y, z, w]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VioDelta {
    /// Translation, metres, previous camera's axes.
    pub translation: [f64; 3],
    /// Rotation, unit quaternion `[x, y, z, w]`.
    pub rotation: [f64; 4],
}

impl VioDelta {
    /// No motion.
    pub const IDENTITY: VioDelta = VioDelta {
        translation: [0.0; 3],
        rotation: [0.0, 0.0, 0.0, 1.0],
    };

    /// The delta between two tracker poses (`world_from_camera`):
    /// `prev⁻¹ · cur`.
    pub fn between(prev: &crate::recording::VioPose, cur: &crate::recording::VioPose) -> VioDelta {
        VioDelta::from_isometry(&(prev.isometry().inverse() * cur.isometry()))
    }

    /// The delta of the isometry `prev_from_cur` (metres).
    pub fn from_isometry(iso: &Isometry3<f64>) -> VioDelta {
        let q = iso.rotation.quaternion();
        VioDelta {
            translation: iso.translation.vector.into(),
            rotation: [q.i, q.j, q.k, q.w],
        }
    }

    /// The delta as the isometry `prev_from_cur` (metres; the quaternion
    /// normalised).
    pub fn isometry(&self) -> Isometry3<f64> {
        let [x, y, z, w] = self.rotation;
        Isometry3::from_parts(
            Translation3::from(Vector3::from(self.translation)),
            UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z)),
        )
    }

    fn check(&self, max_step_m: f64) -> Result<()> {
        if self
            .translation
            .iter()
            .chain(&self.rotation)
            .any(|v| !v.is_finite())
        {
            return Err(Error::invalid("vio_delta", "has a non-finite value"));
        }
        let n = self.rotation.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return Err(Error::invalid(
                "vio_delta",
                format!("the rotation quaternion has norm {n:.6}, expected a unit quaternion"),
            ));
        }
        let d = self.translation.iter().map(|v| v * v).sum::<f64>().sqrt();
        if d > max_step_m {
            return Err(Error::invalid(
                "vio_delta",
                format!("a step of {d:.2} m between two frames is not plausible (limit {max_step_m} m): a tracker reset?"),
            ));
        }
        Ok(())
    }

    /// The camera's climb: the component of the translation along up, metres
    /// (positive up), with the previous camera's gravity (IMU, OpenCV camera
    /// frame, any magnitude) `gravity_cv`; 0 without gravity.
    pub fn climb_m(&self, gravity_cv: [f64; 3]) -> f64 {
        let g = gravity_cv;
        let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        if !(n > 0.0) {
            return 0.0;
        }
        // Up in the previous camera's GL axes (x right, y up, z backwards):
        // −gravity with y and z flipped.
        let up = [-g[0] / n, g[1] / n, g[2] / n];
        let t = &self.translation;
        t[0] * up[0] + t[1] * up[1] + t[2] * up[2]
    }

    /// The planar motion (forward, left, yaw) of the camera in the level frame
    /// of the previous camera, whose gravity (IMU, OpenCV camera frame) was
    /// `gravity_cv`. `None` when the previous camera looked (nearly) straight
    /// up or down, where heading is undefined.
    pub fn planar(&self, gravity_cv: [f64; 3]) -> Option<Motion2> {
        // Up in the previous camera's GL axes: −gravity with y and z flipped.
        let up = Vector3::new(-gravity_cv[0], gravity_cv[1], gravity_cv[2]).normalize();
        let level = |v: Vector3<f64>| v - up * v.dot(&up);
        // The previous camera's heading (its −z, levelled) and its right.
        let f = level(-Vector3::z());
        let fl = f.norm();
        if fl < 0.05 {
            return None;
        }
        let f = f / fl;
        let r = f.cross(&up);
        let iso = self.isometry();
        let t = iso.translation.vector;
        // The current camera's viewing direction in the previous one's axes.
        let dir = iso.rotation * -Vector3::z();
        let (a, b) = (dir.dot(&f), dir.dot(&r));
        Some(Motion2::new(t.dot(&f), -t.dot(&r), (-b).atan2(a)))
    }
}

/// One camera frame as the localizer takes it.
#[derive(Debug, Clone, Copy)]
pub struct CameraFrame<'a> {
    /// Capture time, seconds (any epoch; must increase from frame to frame).
    pub timestamp_s: f64,
    /// The image.
    pub image: ImageView<'a>,
    /// Intrinsics of the image (its width and height must be the image's).
    pub camera: Intrinsics,
    /// IMU gravity in the camera frame of the image (x right, y down, z
    /// forward), any magnitude.
    pub gravity: [f64; 3],
}

/// What the estimate is good for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum TrackingState {
    /// No observation used yet.
    Initializing,
    /// Several places fit: `modes` candidate poses.
    Localizing {
        /// Number of distinct candidates holding ≥ 5 % of the belief each
        /// (`mode_count` in JSON, beside the list `modes` of `Location`).
        #[serde(rename = "mode_count")]
        modes: usize,
    },
    /// One pose, accurate to `tracking_accuracy_m`.
    Tracking,
    /// The views stopped fitting the floorplan; relocalizing.
    Lost,
}

/// Why the state is what it is (for logs and UIs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StateReason {
    /// Nothing to report.
    None,
    /// Not enough frames yet.
    NotEnoughFrames,
    /// Several places of the floorplan fit what the camera saw.
    Ambiguous,
    /// The estimate is still too uncertain.
    Uncertain,
    /// The last frames did not fit the floorplan at the estimate.
    ViewsDoNotFit,
    /// The camera is held too far from upright to be used.
    TooTilted,
    /// The belief lost all its mass and restarted.
    Restarted,
}

impl StateReason {
    /// A short hint a UI can show.
    pub fn hint(self) -> &'static str {
        self.hint_c().to_str().unwrap_or("")
    }

    /// The hint as a NUL-terminated string (for the C ABI).
    pub fn hint_c(self) -> &'static std::ffi::CStr {
        match self {
            StateReason::None => c"",
            StateReason::NotEnoughFrames => c"point the camera at the walls and walk a few steps",
            StateReason::Ambiguous => {
                c"walk a few steps or turn around slowly so more of the walls are seen"
            }
            StateReason::Uncertain => c"keep walking with the camera pointing ahead",
            StateReason::ViewsDoNotFit => c"walk a few steps; localization is restarting",
            StateReason::TooTilted => c"hold the phone more upright",
            StateReason::Restarted => c"walk a few steps; localization restarted",
        }
    }
}

/// A candidate pose and its share of the belief.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Mode {
    /// World pose (floorplan frame).
    pub pose: Pose2,
    /// Fraction of the belief around it.
    pub probability: f64,
}

/// Milliseconds spent in each stage of the last keyframe.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageTimes {
    /// Gravity alignment and resampling.
    pub align_ms: f64,
    /// The networks (mono, and multi-view with fusion when they ran).
    pub inference_ms: f64,
    /// Of `inference_ms`, the multi-view encoder, matcher and fusion.
    #[serde(default)]
    pub multi_view_ms: f64,
    /// The measurement update (likelihood). When the motion update ran with
    /// it (a keyframe after the first), both are one fused pass over the
    /// belief, timed here, and `transition_ms` is 0.
    pub likelihood_ms: f64,
    /// The motion update (transition), when it ran alone.
    pub transition_ms: f64,
    /// Estimate extraction.
    pub estimate_ms: f64,
}

/// The localizer's answer for a frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Location {
    /// Index of the frame (0, 1, …, counting accepted frames).
    pub frame: u64,
    /// The frame's timestamp, seconds.
    pub timestamp_s: f64,
    /// The camera on the floorplan (world frame: metres, yaw CCW from +x):
    /// the belief's most likely voxel refined in x, y and heading over its
    /// own neighbourhood (`FilterConfig::estimate`).
    pub pose: Pose2,
    /// The most likely voxel's pose itself, as the reference implementation
    /// (and the paper's figures) take the estimate: a cell centre and an
    /// orientation bin.
    #[serde(default)]
    pub argmax_pose: Pose2,
    /// Horizontal accuracy, metres (1σ of the belief around the best mode).
    pub horizontal_accuracy_m: f64,
    /// Heading accuracy, radians (1σ).
    pub heading_accuracy_rad: f64,
    /// The separated modes of the belief, the one with the most probability
    /// first.
    pub modes: Vec<Mode>,
    /// What the estimate is good for (in JSON: `state`, and `mode_count`
    /// while localizing).
    #[serde(flatten)]
    pub state: TrackingState,
    /// Why.
    pub reason: StateReason,
    /// A hint for the user (empty when none).
    pub hint: String,
    /// Whether this frame was a keyframe (networks and measurement update ran).
    pub keyframe: bool,
    /// Whether this keyframe's depth came from the multi-view model: fused
    /// with the mono depth, or alone without `MultiViewPolicy::fuse` (false:
    /// the mono model alone, or not a keyframe).
    #[serde(default)]
    pub fused: bool,
    /// Mean absolute difference between the observed rays and the floorplan's
    /// at the estimate, metres (keyframes only); with a door layer and a
    /// door model that lets doors be shut, each ray's nearer of its open and
    /// shut distances.
    pub ray_misfit_m: Option<f64>,
    /// How well this keyframe's rays fit the belief before they were applied:
    /// the likelihood averaged over the predicted belief, Σ p·L (1 a perfect
    /// fit, falling as the views stop fitting; observed keyframes only). The
    /// product over keyframes is the plan's evidence for the views: a
    /// [`crate::VenueLocalizer`] weighs levels by it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub evidence: Option<f64>,
    /// Stage times of this frame, milliseconds.
    pub times: StageTimes,
    /// Where the floorplan lies in the tracker's world, for a frame pushed
    /// with its absolute tracker pose ([`Localizer::push_frame_at`]); `None`
    /// otherwise. As good as the estimate: check `state`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracker_from_map: Option<TrackerFromMap>,
    /// The estimate's latitude, WGS84 degrees north, when the floorplan is
    /// placed on Earth ([`Floorplan::georeference`]; an IMDF import is).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latitude: Option<f64>,
    /// The estimate's longitude, WGS84 degrees east (see `latitude`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub longitude: Option<f64>,
    /// The venue level of the floorplan (its IMDF level id), when it has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub level: Option<String>,
}

/// The camera side of a localizer: the observation models and their buffers.
struct Camera {
    observer: Observer,
    aligner: Aligner,
    columns: ColumnCamera,
    aligned: AlignedImage,
    /// The last observed keyframe's depths and rays (the rays in the fan's
    /// order, left to right), its buffers reused.
    last: KeyframeColumns,
    /// True once `last` holds an accepted keyframe.
    has_last: bool,
    /// The mono model's manifest, for errors.
    model: PathBuf,
}

impl Camera {
    /// The models `config` names, checked against its ray fan.
    fn load(config: &LocalizerConfig) -> Result<Camera> {
        let (mono, name) = match &config.model_bytes {
            Some(b) => {
                let name = PathBuf::from("mono model (bytes)");
                (b.load(&name, &config.runtime)?, name)
            }
            None => (
                MonoModel::load(&config.model, &config.runtime)?,
                config.model.clone(),
            ),
        };
        let observer = Observer::with_mono(
            mono,
            &name,
            config.multi_view.as_deref(),
            config.fusion.as_deref(),
            &config.runtime,
            config.multi_view_policy,
        )?;
        let manifest = observer.manifest().clone();
        let columns = manifest.column_camera();
        config
            .rays
            .check_fits(&columns)
            .map_err(|e| Error::model(&config.model, e.to_string()))?;
        let aligner = Aligner::new(manifest.intrinsics(), manifest.normalisation())?;
        let last = KeyframeColumns {
            frame: 0,
            depths_m: vec![0.0; manifest.columns],
            column_angles_rad: (0..manifest.columns)
                .map(|c| columns.angle_of(c as f64) as f32)
                .collect(),
            rays_m: vec![0.0; config.rays.count],
            ray_angles_rad: (0..config.rays.count)
                .map(|k| config.rays.angle(k) as f32)
                .collect(),
            ray_coverage: vec![0.0; config.rays.count],
            rays_used: 0,
            fused: false,
            depth_rays_m: Vec::with_capacity(config.rays.count),
            sensor_weight: 1,
        };
        Ok(Camera {
            observer,
            aligner,
            columns,
            aligned: AlignedImage::default(),
            last,
            has_last: false,
            model: name,
        })
    }

    /// Runs the observation path on `frame` (tilted by `tilt`), `pending`
    /// after the last keyframe: alignment, the models, the rays of
    /// `config.rays` (clamped to the DESDF's range) into `self.last`.
    /// Changes nothing the next keyframe depends on (see
    /// [`Observer::commit`]).
    fn observe(
        &mut self,
        frame: &CameraFrame,
        pending: &Motion2,
        tilt: &Tilt,
        config: &LocalizerConfig,
        times: &mut StageTimes,
    ) -> Result<()> {
        let t0 = Instant::now();
        self.aligner
            .align(&frame.image, &frame.camera, tilt, &mut self.aligned)?;
        times.align_ms = ms(t0);
        let obs = self.observer.observe(
            frame.timestamp_s,
            pending,
            &self.aligned,
            &mut self.last.depths_m,
        )?;
        times.inference_ms = obs.mono_ms + obs.multi_view_ms;
        times.multi_view_ms = obs.multi_view_ms;
        self.last.fused = obs.fused;
        config
            .rays
            .from_depths(&self.last.depths_m, &self.columns, &mut self.last.rays_m)?;
        if self.last.rays_m.iter().any(|r| !r.is_finite()) {
            return Err(Error::model(
                &self.model,
                "the network gave a non-finite depth",
            ));
        }
        let max = config.desdf.max_range_m as f32;
        for r in self.last.rays_m.iter_mut() {
            *r = r.clamp(0.0, max);
        }
        let a = &self.aligned;
        self.last.rays_used = config.rays.observed_count(
            &a.mask,
            a.width,
            a.height,
            &self.columns,
            &mut self.last.ray_coverage,
        )?;
        Ok(())
    }
}

/// The localizer's observation path on single images, without a floorplan
/// or a filter: gravity alignment, the monocular model, the rays. For
/// looking at what the network sees in a photograph (`f3loc observe`) and
/// for checking a camera's set-up before localizing with it.
pub struct ImageObserver {
    camera: Camera,
    config: LocalizerConfig,
}

impl std::fmt::Debug for ImageObserver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImageObserver")
            .field("model", &self.config.model)
            .finish()
    }
}

impl ImageObserver {
    /// The observation models of `config` (its mono model: a single image
    /// has no baseline for the multi-view one), checked against its ray fan.
    pub fn new(config: &LocalizerConfig) -> Result<ImageObserver> {
        let config = config.clone().mono_only();
        check_config(&config)?;
        Ok(ImageObserver {
            camera: Camera::load(&config)?,
            config,
        })
    }

    /// The model's level camera (the intrinsics of the aligned image).
    pub fn model_camera(&self) -> &Intrinsics {
        self.camera.aligner.model_camera()
    }

    /// Column depths and rays of `image` (taken with intrinsics `camera`,
    /// gravity `gravity` in the camera frame: x right, y down, z forward, any
    /// magnitude) into `out` (its buffers reused; `out.frame` is left as it
    /// is). Errors name the argument: a tilt beyond the configuration's
    /// `max_tilt_rad` is refused as `imu_gravity`.
    pub fn observe(
        &mut self,
        image: &ImageView,
        camera: &Intrinsics,
        gravity: [f64; 3],
        out: &mut KeyframeColumns,
    ) -> Result<()> {
        camera.validate().map_err(|m| Error::invalid("camera", m))?;
        let tilt = Tilt::from_gravity(gravity)?;
        if tilt.angle() > self.config.max_tilt_rad {
            return Err(Error::invalid(
                "imu_gravity",
                format!(
                    "the camera is {:.1}° from upright, more than max_tilt_rad ({:.1}°)",
                    tilt.angle().to_degrees(),
                    self.config.max_tilt_rad.to_degrees()
                ),
            ));
        }
        let mut times = StageTimes::default();
        let frame = CameraFrame {
            timestamp_s: 0.0,
            image: *image,
            camera: *camera,
            gravity,
        };
        let zero = Motion2::new(0.0, 0.0, 0.0);
        self.camera
            .observe(&frame, &zero, &tilt, &self.config, &mut times)?;
        let frame = out.frame;
        out.clone_from(&self.camera.last);
        out.frame = frame;
        Ok(())
    }

    /// `image` resampled into the model's level camera as 8-bit RGB
    /// (unobserved pixels black): what the network is given.
    pub fn aligned_rgb(
        &self,
        image: &ImageView,
        camera: &Intrinsics,
        gravity: [f64; 3],
    ) -> Result<crate::recording::RgbImage> {
        let tilt = Tilt::from_gravity(gravity)?;
        self.camera.aligner.align_rgb(image, camera, &tilt)
    }
}

struct Inner {
    map: Arc<Floorplan>,
    filter: HistogramFilter,
    /// `None` for a localizer of scans only.
    camera: Option<Camera>,
    rays: Vec<f32>,
    /// The depth images' ray finder and its fan-sized output.
    depth: DepthScanner,
    depth_rays: Vec<f32>,
    /// The last keyframe's rays, left to right, when a depth image gave
    /// some of them (NaN where neither it nor the camera saw one); empty
    /// otherwise.
    fused_rays: Vec<f32>,
    /// The keyframe's weight per ray of `rays` (grid order) for the filter;
    /// empty: each 1.
    ray_weights: Vec<u8>,
    /// `fused_rays`' weights, left to right (empty: each 1).
    fused_weights: Vec<u8>,
    /// The last depth keyframe's rays, for [`Localizer::last_observation`]
    /// (`None` before the first, and after a reset).
    depth_seen: Option<KeyframeColumns>,
    config: LocalizerConfig,
    frames: u64,
    last_t: Option<f64>,
    last_gravity: Option<[f64; 3]>,
    /// Motion since the last keyframe (its body frame).
    pending: Motion2,
    last_keyframe_t: Option<f64>,
    keyframes: u64,
    /// The estimate at the last keyframe, before `pending`.
    base: Option<Location>,
    misfits: u32,
    /// Running mean of the keyframes' ray misfit, metres (for
    /// `adaptive_lambda`); `None` before the first.
    misfit_mean: Option<f64>,
    lost: bool,
    /// The tracker pose of the last frame pushed with one
    /// ([`Localizer::push_frame_at`]).
    tracker: Option<VioPose>,
}

/// The localizer. See the module documentation.
pub struct Localizer {
    inner: Mutex<Inner>,
    latest: RwLock<Option<Location>>,
    desdf: Arc<Desdf>,
    /// On a large floor, the fine windows (then `inner` is the coarse belief).
    windows: Option<Windows>,
}

impl std::fmt::Debug for Localizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Localizer")
            .field("grid", self.desdf.geometry())
            .finish()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panic while holding the lock cannot leave `Inner` half-updated in a way
    // that matters more than refusing every later call would.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The smallest floorplan a localizer accepts, metres along each axis.
pub const MIN_FLOORPLAN_M: f64 = 1.0;

fn check_floorplan(map: &Floorplan) -> Result<()> {
    if map.width_m() < MIN_FLOORPLAN_M || map.height_m() < MIN_FLOORPLAN_M {
        return Err(Error::invalid(
            "floorplan",
            format!(
                "{} is {:.2} x {:.2} m; a floorplan must be at least {MIN_FLOORPLAN_M} m across both ways",
                map.name(),
                map.width_m(),
                map.height_m()
            ),
        ));
    }
    Ok(())
}

impl Localizer {
    /// A localizer for the floorplan at `map_yaml` (map_server YAML).
    pub fn from_map_file(map_yaml: impl AsRef<Path>, config: LocalizerConfig) -> Result<Localizer> {
        let map = Floorplan::from_yaml(map_yaml, &config.floorplan_budget())?;
        Localizer::new(Arc::new(map), config)
    }

    /// A localizer for a floorplan held in memory (an app's assets or
    /// bundle): the map_server YAML's text, the bytes of the image it names
    /// and of its door layer when it has one (see
    /// [`Floorplan::from_yaml_bytes`]). With [`LocalizerConfig::model_bytes`]
    /// nothing is read from files.
    pub fn from_map_bytes(
        map_yaml: &str,
        image: &[u8],
        doors: Option<&[u8]>,
        config: LocalizerConfig,
    ) -> Result<Localizer> {
        let map = Floorplan::from_yaml_bytes(map_yaml, image, doors, &config.floorplan_budget())?;
        Localizer::new(Arc::new(map), config)
    }

    /// A localizer for `map`: builds (or loads from `config.desdf_cache`) the
    /// DESDF and loads the model. Refuses a floorplan under 1 m across (no
    /// room for a camera) and one with no free cell. A floor too large for
    /// one dense belief ([`crate::large_floor::is_large`]) is localized
    /// coarse to fine when `config.large_floor` is set (the default; see
    /// [`crate::large_floor`]): the DESDF, the posterior and the observation
    /// this localizer shows are then the coarse grid's.
    pub fn new(map: Arc<Floorplan>, config: LocalizerConfig) -> Result<Localizer> {
        check_floorplan(&map)?;
        if let Some(policy) = config
            .large_floor
            .filter(|_| crate::large_floor::is_large(&map, &config))
        {
            let (coarse, windows) = Windows::split(&map, &config, policy)?;
            check_config(&config)?;
            let mut l = Localizer::new(map, coarse)?;
            l.windows = Some(windows);
            return Ok(l);
        }
        let desdf = build_desdf(&map, &config)?;
        Localizer::with_desdf(map, Arc::new(desdf), config)
    }

    /// A localizer from a floorplan and its already built DESDF.
    pub fn with_desdf(
        map: Arc<Floorplan>,
        desdf: Arc<Desdf>,
        config: LocalizerConfig,
    ) -> Result<Localizer> {
        check_config(&config)?;
        check_floorplan(&map)?;
        desdf.check_matches(&map, &config.desdf)?;
        let camera = if config.scans_only {
            None
        } else {
            Some(Camera::load(&config)?)
        };
        let mask = MassMask::free_space(&map, &desdf, config.wall_clearance_m);
        // The mask is made from the floorplan here: its faults are the floorplan's.
        let filter =
            HistogramFilter::new(desdf.clone(), mask, config.filter).map_err(|e| match e {
                Error::InvalidArgument {
                    name: "mask",
                    message,
                } => Error::invalid("floorplan", format!("{}: {message}", map.name())),
                e => e,
            })?;
        let inner = Inner {
            map,
            filter,
            camera,
            rays: vec![0.0; config.rays.count],
            depth: DepthScanner::new(),
            depth_rays: vec![0.0; config.rays.count],
            fused_rays: Vec::with_capacity(config.rays.count),
            ray_weights: Vec::with_capacity(config.rays.count),
            fused_weights: Vec::with_capacity(config.rays.count),
            depth_seen: None,
            config,
            frames: 0,
            last_t: None,
            last_gravity: None,
            pending: Motion2::new(0.0, 0.0, 0.0),
            last_keyframe_t: None,
            keyframes: 0,
            base: None,
            misfits: 0,
            misfit_mean: None,
            lost: false,
            tracker: None,
        };
        Ok(Localizer {
            inner: Mutex::new(inner),
            latest: RwLock::new(None),
            desdf,
            windows: None,
        })
    }

    /// On a floor localized coarse to fine ([`crate::large_floor`]): which
    /// stage gave the last estimate and the windows so far; `None` on a
    /// dense floor.
    pub fn large_floor(&self) -> Option<LargeFloorStatus> {
        self.windows.as_ref().map(Windows::status)
    }

    /// On a large floor, the fine window's answer for the coarse location
    /// `loc` of a frame with planar motion `motion` (rays: the keyframe's
    /// observed ones, from the camera's last observation when `rays` is
    /// `None` and the frame was observed); `loc` itself on a dense floor.
    fn refine(
        &self,
        inner: &Inner,
        loc: Location,
        motion: &Motion2,
        rays: Option<(&[f32], &[u8])>,
    ) -> Location {
        let Some(w) = &self.windows else {
            return loc;
        };
        let observed = inner
            .camera
            .as_ref()
            .filter(|c| loc.keyframe && c.has_last && c.last.frame == loc.frame)
            .map(|c| (c.last.used_rays(), &[][..]))
            .filter(|(r, _)| !r.is_empty());
        let rays = if loc.keyframe {
            rays.or(observed)
        } else {
            None
        };
        w.follow(loc, motion, rays)
    }

    /// Copies what the observation model saw on the last observed keyframe
    /// (its column depths and rays, [`KeyframeColumns`]; a depth keyframe's
    /// rays) into `out`, reusing its buffers; false (and `out` untouched)
    /// before the first observed keyframe, after a reset, or for a localizer
    /// of scans only that took no depth frame. Call it
    /// after a `push_frame` whose `Location::keyframe` is true to see that
    /// keyframe's depths (`out.frame` says which frame they are of).
    pub fn last_observation(&self, out: &mut KeyframeColumns) -> bool {
        let inner = lock(&self.inner);
        let camera = inner
            .camera
            .as_ref()
            .filter(|c| c.has_last)
            .map(|c| &c.last);
        let newest = match (camera, inner.depth_seen.as_ref()) {
            (Some(c), Some(d)) => Some(if d.frame > c.frame { d } else { c }),
            (c, d) => c.or(d),
        };
        match newest {
            Some(seen) => {
                out.clone_from(seen);
                true
            }
            None => false,
        }
    }

    /// The DESDF the filter runs on.
    pub fn desdf(&self) -> &Arc<Desdf> {
        &self.desdf
    }

    /// The floorplan.
    pub fn floorplan(&self) -> Arc<Floorplan> {
        lock(&self.inner).map.clone()
    }

    /// The latest estimate (`None` before the first frame). Never waits for a
    /// frame in progress.
    pub fn estimate(&self) -> Option<Location> {
        self.latest
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// The belief's marginal over headings per grid cell ((row, col) order of
    /// the returned grid), as of the last keyframe: for pictures.
    pub fn posterior_xy(&self) -> (crate::grid::GridGeometry, Vec<f32>) {
        let inner = lock(&self.inner);
        let g = *inner.filter.geometry();
        let hwo = inner.filter.belief_hwo();
        let o = g.orientations;
        let xy = hwo.chunks_exact(o).map(|c| c.iter().sum()).collect();
        (g, xy)
    }

    /// Number of keyframes so far.
    pub fn keyframes(&self) -> u64 {
        lock(&self.inner).keyframes
    }

    /// λ, metres, of the likelihood the next observed keyframe will be
    /// weighed with: `filter.lambda`, or with `adaptive_lambda` the
    /// temperature the rays' running misfit gives ([`AdaptiveLambda`]). On
    /// a large floor, the coarse belief's (scaled by `coarse_lambda_scale`).
    pub fn likelihood_lambda_m(&self) -> f64 {
        lock(&self.inner).next_lambda()
    }

    /// Processes a frame with the tracker's 6-DoF motion since the previous
    /// frame (ignored on the first frame). See the module documentation.
    pub fn push_frame(&self, frame: &CameraFrame, vio_delta: &VioDelta) -> Result<Location> {
        let mut inner = lock(&self.inner);
        let motion = inner.delta_motion(vio_delta)?;
        let loc = inner.frame(frame, motion, None)?;
        let loc = self.refine(&inner, loc, &motion, None);
        self.publish(&loc);
        Ok(loc)
    }

    /// Processes a frame with the tracker's absolute pose of its camera,
    /// `world_from_camera` as ARKit's `ARCamera.transform` and ARCore's
    /// `Camera.getPose()` give it ([`VioPose`]: metres, camera x right, y up,
    /// looking along −z, a gravity-aligned y-up world). The localizer keeps
    /// the previous frame's pose and derives the motion between the two (the
    /// first frame, and the first after a reset, has none); `gravity` in the
    /// camera frame (x right, y down, z forward) when the IMU's is at hand,
    /// `None` to take it from the pose ([`VioPose::gravity`]). The location
    /// carries [`Location::tracker_from_map`]. Errors name the argument
    /// (`world_from_camera`, `imu_gravity`, …); a refused frame changes
    /// nothing, the kept pose included. Do not mix with `push_frame` on one
    /// localizer without a reset: the motion since a frame pushed another
    /// way is unknown here, and is taken as none.
    pub fn push_frame_at(
        &self,
        timestamp_s: f64,
        image: &ImageView,
        camera: &Intrinsics,
        world_from_camera: &VioPose,
        gravity: Option<[f64; 3]>,
    ) -> Result<Location> {
        world_from_camera.check()?;
        let mut inner = lock(&self.inner);
        let frame = CameraFrame {
            timestamp_s,
            image: *image,
            camera: *camera,
            gravity: gravity.unwrap_or_else(|| world_from_camera.gravity()),
        };
        let motion = inner.tracker_motion(world_from_camera)?;
        let loc = inner.frame(&frame, motion, None)?;
        let loc = self.refine(&inner, loc, &motion, None);
        Ok(self.placed_in_tracker(&mut inner, loc, world_from_camera))
    }

    /// Keeps the tracker pose of an accepted frame and gives its location
    /// `tracker_from_map`; publishes it.
    fn placed_in_tracker(
        &self,
        inner: &mut Inner,
        mut loc: Location,
        world_from_camera: &VioPose,
    ) -> Location {
        inner.tracker = Some(*world_from_camera);
        loc.tracker_from_map = TrackerFromMap::new(
            &loc.pose,
            world_from_camera,
            loc.horizontal_accuracy_m,
            loc.heading_accuracy_rad,
        );
        self.publish(&loc);
        loc
    }

    /// Processes a frame with the planar motion since the previous frame
    /// (forward, left in metres, yaw in radians CCW, in the previous camera's
    /// level frame), for callers whose tracker is already planar.
    pub fn push_frame_planar(&self, frame: &CameraFrame, motion: &Motion2) -> Result<Location> {
        let mut inner = lock(&self.inner);
        check_motion(motion, inner.config.max_step_m)?;
        let m = if inner.last_gravity.is_some() {
            *motion
        } else {
            Motion2::new(0.0, 0.0, 0.0)
        };
        let loc = inner.frame(frame, m, None)?;
        let loc = self.refine(&inner, loc, &m, None);
        self.publish(&loc);
        Ok(loc)
    }

    /// Processes a photograph together with the depth image the same camera
    /// took with it (ARKit's `capturedImage` and `sceneDepth` of one
    /// `ARFrame`, ARCore's camera image and its Depth API image): each ray is
    /// the depth sensor's where it sees a wall ([`crate::depth`], settings
    /// `config.depth`), the network's where it does not (beyond the sensor's
    /// reach, outside its view). The photograph goes through the networks as
    /// in [`Localizer::push_frame`]; a photograph tilted beyond
    /// `max_tilt_rad` leaves the depth image's rays alone, and a depth image
    /// pitched beyond it the photograph's. `depth.timestamp_s` must be
    /// within 0.1 s of `frame.timestamp_s`; `depth.gravity` is in the depth
    /// image's camera frame (ARKit's and ARCore's are the photograph's).
    /// `vio_delta` as for `push_frame`. [`Localizer::last_observation`]
    /// gives the network's rays and the sensor's
    /// ([`KeyframeColumns::depth_rays_m`]). Errors name the argument
    /// (`image`, `depth`, `camera`, `imu_gravity`, `timestamp_s`,
    /// `vio_delta`); a refused frame changes nothing.
    pub fn push_frame_with_depth(
        &self,
        frame: &CameraFrame,
        depth: &DepthFrame,
        vio_delta: &VioDelta,
    ) -> Result<Location> {
        let mut inner = lock(&self.inner);
        let motion = inner.delta_motion(vio_delta)?;
        let loc = inner.frame(frame, motion, Some(depth))?;
        let loc = self.refine(&inner, loc, &motion, inner.fused_used());
        self.publish(&loc);
        Ok(loc)
    }

    /// [`Localizer::push_frame_with_depth`] with the tracker's absolute pose
    /// of the camera (`world_from_camera`, as [`Localizer::push_frame_at`]
    /// takes it); the location carries [`Location::tracker_from_map`].
    /// Mixes with `push_frame_at` and `push_depth_at` on one localizer.
    pub fn push_frame_with_depth_at(
        &self,
        frame: &CameraFrame,
        depth: &DepthFrame,
        world_from_camera: &VioPose,
    ) -> Result<Location> {
        world_from_camera.check()?;
        let mut inner = lock(&self.inner);
        let motion = inner.tracker_motion(world_from_camera)?;
        let loc = inner.frame(frame, motion, Some(depth))?;
        let loc = self.refine(&inner, loc, &motion, inner.fused_used());
        Ok(self.placed_in_tracker(&mut inner, loc, world_from_camera))
    }

    /// Processes a scan of measured floorplan distances instead of a camera
    /// frame: for a device with a depth sensor (a phone's LiDAR, a robot's
    /// laser scanner), and for experiments with known rays. `rays`: the
    /// fan's `config.rays.count` horizontal distances from the camera to the
    /// first wall, metres, left to right at the angles [`RayFan::angle`]
    /// gives (`spacing` apart, centred on the heading) — what the networks'
    /// depths become on a camera frame —, or its centred middle (`count −
    /// 2m` rays: a sensor that sees less than the fan); NaN where a ray was
    /// not measured (the filter leaves it out, the others keep their
    /// angles); longer ones are clamped to the DESDF's range. `motion`: the
    /// planar motion since the previous frame or scan, as for
    /// [`Localizer::push_frame_planar`] (ignored on the first). The keyframe
    /// policy applies as to frames. All or nothing: a wrong count, a negative
    /// or infinite distance, every ray NaN, an absurd motion or a timestamp
    /// that does not increase is refused and changes nothing.
    /// (A later `push_frame` reduces its tracker motion with the gravity of
    /// the last camera frame.)
    pub fn push_rays(&self, timestamp_s: f64, rays: &[f32], motion: &Motion2) -> Result<Location> {
        self.push_weighted_rays(timestamp_s, rays, &[], motion)
    }

    /// [`Localizer::push_rays`] with a weight per ray, left to right as the
    /// rays: ray k's term of the likelihood counts `weights[k]` times (see
    /// [`f3loc_core::filter::HistogramFilter::update_weighted`]; what
    /// [`KeyframeColumns::filter_weights`] gives for a keyframe fused from
    /// a photograph and its depth image). `weights` empty: each 1; else one
    /// per ray, each in `1..=`[`f3loc_core::filter::MAX_RAY_WEIGHT`], the
    /// observed rays' summing to at most 63. Refused weights (named
    /// `weights`) change nothing.
    pub fn push_weighted_rays(
        &self,
        timestamp_s: f64,
        rays: &[f32],
        weights: &[u8],
        motion: &Motion2,
    ) -> Result<Location> {
        let mut inner = lock(&self.inner);
        check_motion(motion, inner.config.max_step_m)?;
        f3loc_core::filter::check_ray_weights(rays, weights)?;
        let m = if inner.last_t.is_some() {
            *motion
        } else {
            Motion2::new(0.0, 0.0, 0.0)
        };
        let loc = inner.scan(timestamp_s, rays, weights, m)?;
        let loc = self.refine(&inner, loc, &m, Some((rays, weights)));
        self.publish(&loc);
        Ok(loc)
    }

    /// Processes a depth image (a phone's LiDAR or time-of-flight camera,
    /// ARCore's Depth API, a headset's depth camera) in place of a
    /// photograph: its rays are the farthest vertical surfaces it sees
    /// ([`crate::depth`], settings `config.depth`), no network runs, and
    /// a localizer of scans only (`scans_only`) takes it too. `vio_delta`:
    /// the tracker's 6-DoF motion since the previous frame, as for
    /// [`Localizer::push_frame`] (ignored on the first). The filter takes
    /// the rays the image shows a wall for, each at its own angle; a depth
    /// frame with none (walls beyond the sensor's reach) or pitched up or
    /// down by more than `max_tilt_rad` is used for its motion only. Any
    /// roll is fine (a phone in portrait with its landscape depth map); the location's `times.align_ms` is the conversion's.
    /// Errors name the argument (`depth`, `camera`, `imu_gravity`,
    /// `timestamp_s`, `vio_delta`); a refused frame changes nothing.
    pub fn push_depth(&self, frame: &DepthFrame, vio_delta: &VioDelta) -> Result<Location> {
        let mut inner = lock(&self.inner);
        let motion = inner.delta_motion(vio_delta)?;
        let loc = inner.depth_frame(frame, motion)?;
        let loc = self.refine(
            &inner,
            loc,
            &motion,
            inner.depth_used().map(|r| (r, &[][..])),
        );
        self.publish(&loc);
        Ok(loc)
    }

    /// [`Localizer::push_depth`] with the tracker's absolute pose of the
    /// depth image's camera, as [`Localizer::push_frame_at`] takes it
    /// (`world_from_camera`: ARKit's `ARCamera.transform`, ARCore's
    /// `Camera.getPose()`); the location carries
    /// [`Location::tracker_from_map`]. `frame.gravity` may come from the pose
    /// ([`VioPose::gravity`]). Mixes with `push_frame_at` on one localizer
    /// (a LiDAR frame where there is one, a photograph where not), not with
    /// `push_frame` or `push_depth` without a reset.
    pub fn push_depth_at(
        &self,
        frame: &DepthFrame,
        world_from_camera: &VioPose,
    ) -> Result<Location> {
        world_from_camera.check()?;
        let mut inner = lock(&self.inner);
        let motion = inner.tracker_motion(world_from_camera)?;
        let loc = inner.depth_frame(frame, motion)?;
        let loc = self.refine(
            &inner,
            loc,
            &motion,
            inner.depth_used().map(|r| (r, &[][..])),
        );
        Ok(self.placed_in_tracker(&mut inner, loc, world_from_camera))
    }

    /// Applies a planar motion without an image (a frame that was refused, or
    /// motion while the camera is covered). Returns the predicted estimate.
    pub fn push_motion(&self, motion: &Motion2) -> Result<Option<Location>> {
        let mut inner = lock(&self.inner);
        check_motion(motion, inner.config.max_step_m)?;
        inner.pending = compose(&inner.pending, motion);
        let loc = inner
            .predicted(inner.last_t.unwrap_or(0.0), false, StageTimes::default())
            .map(|l| self.refine(&inner, l, motion, None));
        if let Some(l) = &loc {
            self.publish(l);
        }
        Ok(loc)
    }

    /// Starts from a known pose (world frame) with its uncertainty (position
    /// σ in metres, heading σ in radians) instead of the whole floorplan.
    pub fn set_initial_pose(&self, pose: &Pose2, sigma_m: f64, sigma_rad: f64) -> Result<()> {
        let mut inner = lock(&self.inner);
        if !pose.is_finite() {
            return Err(Error::invalid("pose", "must be finite"));
        }
        let g = *inner.filter.geometry();
        inner.flush_motion()?;
        inner
            .filter
            .set_gaussian(&g.world_to_grid(pose), sigma_m, sigma_rad)?;
        inner.lost = false;
        inner.misfits = 0;
        if let Some(w) = &self.windows {
            w.start_at(pose, sigma_m, sigma_rad);
        }
        Ok(())
    }

    /// An external position fix on Earth (the GPS at an entrance, a geo
    /// anchor): WGS84 latitude and longitude in degrees with its horizontal
    /// accuracy (1σ, metres), for a floorplan placed on Earth
    /// ([`Floorplan::georeference`]); otherwise as [`Localizer::apply_fix`].
    pub fn apply_fix_wgs84(&self, latitude: f64, longitude: f64, accuracy_m: f64) -> Result<()> {
        let g = {
            let inner = lock(&self.inner);
            inner.map.georeference().copied()
        };
        let g = g.ok_or_else(|| {
            Error::invalid(
                "latitude/longitude",
                "the floorplan is not placed on Earth (no `georeference`): give the fix in plan coordinates",
            )
        })?;
        if !(latitude.is_finite() && latitude.abs() < 90.0) {
            return Err(Error::invalid(
                "latitude",
                format!("{latitude} must be in (-90, 90) degrees"),
            ));
        }
        if !(longitude.is_finite() && longitude.abs() <= 180.0) {
            return Err(Error::invalid(
                "longitude",
                format!("{longitude} must be in [-180, 180] degrees"),
            ));
        }
        let (x, y) = g.from_wgs84(latitude, longitude);
        self.apply_fix(x, y, accuracy_m)
    }

    /// An external position fix (a scanned QR code, a beacon): world x, y in
    /// metres with its accuracy (1σ, metres). Fuses with the belief, or
    /// restarts from the fix when they contradict.
    pub fn apply_fix(&self, x: f64, y: f64, accuracy_m: f64) -> Result<()> {
        let mut inner = lock(&self.inner);
        let g = *inner.filter.geometry();
        let gp = g.world_to_grid(&Pose2::new(x, y, 0.0));
        inner.flush_motion()?;
        inner
            .filter
            .apply_position_fix(gp.row, gp.col, accuracy_m)?;
        inner.lost = false;
        inner.misfits = 0;
        if let Some(w) = &self.windows {
            w.fix(x, y, accuracy_m);
        }
        Ok(())
    }

    /// Restarts global localization: a uniform belief over free space, as if
    /// lost, while keeping the frame timing and the keyframe history the
    /// multi-view model matches against. The next frame is a keyframe. (For a
    /// user who says "this is wrong", and for the single-frame evaluation.)
    pub fn relocalize(&self) {
        let mut inner = lock(&self.inner);
        inner.filter.reset_uniform();
        inner.last_keyframe_t = None;
        inner.misfits = 0;
        inner.lost = false;
        inner.tracker = None;
        if let Some(w) = &self.windows {
            w.clear();
        }
    }

    /// Forgets everything: uniform belief, no frames seen.
    pub fn reset(&self) {
        let mut inner = lock(&self.inner);
        inner.filter.reset_uniform();
        if let Some(cam) = inner.camera.as_mut() {
            cam.observer.clear();
            cam.has_last = false;
        }
        inner.depth_seen = None;
        inner.frames = 0;
        inner.last_t = None;
        inner.last_gravity = None;
        inner.pending = Motion2::new(0.0, 0.0, 0.0);
        inner.last_keyframe_t = None;
        inner.keyframes = 0;
        inner.base = None;
        inner.misfits = 0;
        inner.misfit_mean = None;
        inner.lost = false;
        if let Some(w) = &self.windows {
            w.clear();
        }
        *self.latest.write().unwrap_or_else(|e| e.into_inner()) = None;
    }

    fn publish(&self, loc: &Location) {
        *self.latest.write().unwrap_or_else(|e| e.into_inner()) = Some(loc.clone());
    }
}

/// The DESDF of `map` for `config`: loaded from its cache file
/// (`desdf_cache`, else one in `desdf_cache_dir`) when it is there and
/// matches, else built (and written there).
pub(crate) fn build_desdf(map: &Floorplan, config: &LocalizerConfig) -> Result<Desdf> {
    let budget = MemoryBudget::default();
    let progress = config.desdf_progress.as_ref().map(|p| p.callback());
    let cache = match (&config.desdf_cache, &config.desdf_cache_dir) {
        (Some(file), _) => Some(file.clone()),
        (None, Some(dir)) => {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
            Some(desdf_cache_file(dir, map))
        }
        (None, None) => None,
    };
    Ok(match &cache {
        Some(p) => Desdf::load_or_build(map, &config.desdf, &budget, p, progress)?.0,
        None => Desdf::build(map, &config.desdf, &budget, progress)?,
    })
}

fn check_config(c: &LocalizerConfig) -> Result<()> {
    let k = &c.keyframes;
    require_positive(&[
        ("keyframes.min_distance_m", k.min_distance_m),
        ("keyframes.min_rotation_rad", k.min_rotation_rad),
        ("keyframes.max_interval_s", k.max_interval_s),
        ("max_tilt_rad", c.max_tilt_rad),
        ("max_step_m", c.max_step_m),
        ("states.tracking_accuracy_m", c.states.tracking_accuracy_m),
        ("states.misfit_m", c.states.misfit_m),
        ("filter.lambda", c.filter.lambda),
    ])?;
    if !(0.0..=1.0).contains(&c.states.recovery_injection)
        || !(0.0..=1.0).contains(&c.states.tracking_mass)
    {
        return Err(Error::invalid(
            "states",
            "tracking_mass and recovery_injection must be in [0, 1]",
        ));
    }
    if c.rays.count < 2 || !(c.rays.spacing > 0.0) {
        return Err(Error::invalid(
            "rays",
            "at least 2 rays with a positive spacing",
        ));
    }
    if !(0.0..=1.0).contains(&c.rays.min_coverage) {
        return Err(Error::invalid(
            "rays",
            format!(
                "min_coverage {} is not a fraction in [0, 1]",
                c.rays.min_coverage
            ),
        ));
    }
    if let Some(a) = &c.adaptive_lambda {
        a.check()?;
    }
    c.depth.check(&c.rays)?;
    // Checked on every floor, not only on the large ones it applies to.
    if let Some(p) = &c.large_floor {
        p.check(c.desdf.cell_size_m, c.desdf.max_range_m)?;
    }
    Ok(())
}

/// Refuses the first of `fields` (a setting's name, its value) that is not
/// finite and positive, naming it.
pub(crate) fn require_positive(fields: &[(&'static str, f64)]) -> Result<()> {
    match fields.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
        Some(&(name, v)) => Err(Error::invalid(name, format!("{v} must be positive"))),
        None => Ok(()),
    }
}

/// Refuses a depth image taken more than 0.1 s from its photograph
/// (`depth_t`, `photo_t`: seconds): the two are one view of one camera.
fn check_same_instant(photo_t: f64, depth_t: f64) -> Result<()> {
    if (photo_t - depth_t).abs() <= 0.1 {
        return Ok(());
    }
    Err(Error::invalid(
        "depth",
        format!(
            "the depth image is of {depth_t} s, its photograph of {photo_t} s: give the depth image taken with the photograph"
        ),
    ))
}

/// A ray clamped to `max` metres (the DESDF's range); NaN (not measured)
/// stays NaN, as `f32::min` would not keep it.
fn clamp_ray(r: f32, max: f32) -> f32 {
    if r > max {
        max
    } else {
        r
    }
}

fn check_motion(m: &Motion2, max_step_m: f64) -> Result<()> {
    if !m.is_finite() {
        return Err(Error::invalid("motion", "has a non-finite value"));
    }
    if m.distance() > max_step_m {
        return Err(Error::invalid(
            "motion",
            format!(
                "a step of {:.2} m between two frames is not plausible (limit {max_step_m} m)",
                m.distance()
            ),
        ));
    }
    Ok(())
}

/// `a` then `b`, both body-frame motions.
pub(crate) fn compose(a: &Motion2, b: &Motion2) -> Motion2 {
    let p = Pose2::new(0.0, 0.0, 0.0).compose(a).compose(b);
    Motion2::new(p.x, p.y, wrap_angle(a.yaw + b.yaw))
}

/// Milliseconds since `t`.
pub(crate) fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Inner {
    /// A camera frame, with the depth image the same camera took with it
    /// when there is one (see [`Localizer::push_frame_with_depth`]).
    fn frame(
        &mut self,
        frame: &CameraFrame,
        motion: Motion2,
        depth: Option<&DepthFrame>,
    ) -> Result<Location> {
        // Validate everything before changing anything (this buffer is
        // scratch: only this frame's keyframe fills it).
        self.fused_rays.clear();
        self.fused_weights.clear();
        if self.camera.is_none() {
            return Err(Error::invalid(
                "frame",
                "this localizer takes scans only (`scans_only`): it has no observation model for camera frames; use push_rays",
            ));
        }
        let t = frame.timestamp_s;
        self.check_timestamp(t)?;
        let tilt = Tilt::from_gravity(frame.gravity)?;
        if let Some(d) = depth {
            check_same_instant(t, d.timestamp_s)?;
            d.check()?;
        }
        if frame.image.width() != frame.camera.width || frame.image.height() != frame.camera.height
        {
            return Err(Error::invalid(
                "image",
                format!(
                    "the image is {} × {} but the camera's intrinsics are for {} × {}",
                    frame.image.width(),
                    frame.image.height(),
                    frame.camera.width,
                    frame.camera.height
                ),
            ));
        }
        frame
            .camera
            .validate()
            .map_err(|m| Error::invalid("camera", m))?;

        let pending = compose(&self.pending, &motion);
        if !self.keyframe_due(t, &pending) {
            self.commit_frame(t, Some(frame.gravity), pending);
            // A keyframe always came before (the first frame is one).
            return self
                .predicted(t, false, StageTimes::default())
                .ok_or_else(|| Error::invalid("frame", "no keyframe yet"));
        }

        let too_tilted = tilt.angle() > self.config.max_tilt_rad;
        let mut times = StageTimes::default();
        // The depth image's rays (NaN where it sees no wall); as for
        // `push_depth`, its pitch alone is bounded.
        let t0 = Instant::now();
        let depth_found = match depth {
            Some(d) if Tilt::from_gravity(d.gravity)?.pitch.abs() <= self.config.max_tilt_rad => {
                self.depth.rays(
                    d,
                    &self.config.rays,
                    &self.config.depth,
                    &mut self.depth_rays,
                )?
            }
            _ => {
                self.depth_rays.fill(f32::NAN);
                0
            }
        };
        let depth_ms = if depth.is_some() { ms(t0) } else { 0.0 };
        let mut seen = false;
        let mut fused = false;
        if let (false, Some(cam)) = (too_tilted, self.camera.as_mut()) {
            cam.observe(frame, &pending, &tilt, &self.config, &mut times)?;
            fused = cam.last.fused;
            seen = cam.last.rays_used > 0;
        }
        times.align_ms += depth_ms;
        // The rays the filter takes, left to right: the depth sensor's where
        // it found a wall, else the network's centred rays the camera saw
        // (none at all: motion only).
        let max = self.config.desdf.max_range_m as f32;
        self.rays.clear();
        match self.camera.as_mut().filter(|_| seen) {
            Some(cam) => {
                cam.last.depth_rays_m.clear();
                cam.last.sensor_weight = 1;
                if depth.is_some() {
                    cam.last
                        .depth_rays_m
                        .extend(self.depth_rays.iter().map(|&d| clamp_ray(d, max)));
                    cam.last.sensor_weight =
                        self.config.depth.fused_weight_for(self.config.rays.count);
                }
                cam.last.filter_rays(&mut self.rays);
                cam.last.filter_weights(&mut self.ray_weights);
                if depth_found > 0 {
                    self.fused_rays.extend_from_slice(&self.rays);
                    self.fused_weights.extend_from_slice(&self.ray_weights);
                }
            }
            None if depth_found > 0 => {
                self.fused_rays
                    .extend(self.depth_rays.iter().map(|&d| clamp_ray(d, max)));
                self.rays.extend_from_slice(&self.fused_rays);
                self.ray_weights.clear();
            }
            None => self.ray_weights.clear(),
        }
        let g = *self.filter.geometry();
        g.rays_to_grid_order(&mut self.rays);
        g.rays_to_grid_order(&mut self.ray_weights);
        let observed = !self.rays.is_empty();
        // From here on the frame is accepted.
        let index = self.frames;
        if depth_found > 0 && !seen {
            // The photograph gave nothing (too tilted): a depth keyframe.
            self.remember_depth();
        }
        self.commit_frame(t, Some(frame.gravity), pending);
        if let Some(cam) = self.camera.as_mut() {
            cam.observer.commit(t, &pending, seen);
            if seen {
                cam.last.frame = index;
                cam.has_last = true;
            }
        }
        self.keyframe(t, observed, fused, too_tilted && depth_found == 0, times)
    }

    /// Whether a frame at `t` with `pending` motion since the last keyframe
    /// is a keyframe.
    fn keyframe_due(&self, t: f64, pending: &Motion2) -> bool {
        let k = &self.config.keyframes;
        match self.last_keyframe_t {
            None => true,
            Some(kt) => {
                pending.distance() >= k.min_distance_m
                    || pending.yaw.abs() >= k.min_rotation_rad
                    || t - kt >= k.max_interval_s
            }
        }
    }

    /// Checks a frame's timestamp `t` (seconds) against the previous frame's.
    fn check_timestamp(&self, t: f64) -> Result<()> {
        if !t.is_finite() {
            return Err(Error::invalid("timestamp_s", format!("{t} is not finite")));
        }
        if let Some(last) = self.last_t {
            if t <= last {
                return Err(Error::invalid(
                    "timestamp_s",
                    format!("{t} s does not come after the previous frame's {last} s"),
                ));
            }
        }
        Ok(())
    }

    /// A scan of measured rays instead of a camera frame (see
    /// [`Localizer::push_rays`]).
    fn scan(&mut self, t: f64, rays: &[f32], weights: &[u8], motion: Motion2) -> Result<Location> {
        self.check_timestamp(t)?;
        let fan = self.config.rays;
        if rays.len() > fan.count || !(rays.len() + fan.count).is_multiple_of(2) || rays.is_empty()
        {
            return Err(Error::invalid(
                "rays",
                format!(
                    "{} rays given, the localizer's fan has {} ({:.1}° apart): give all of them or a centred part ({} − 2m rays)",
                    rays.len(),
                    fan.count,
                    fan.spacing.to_degrees(),
                    fan.count
                ),
            ));
        }
        if let Some((k, r)) = rays
            .iter()
            .enumerate()
            .find(|(_, r)| !(r.is_nan() || (r.is_finite() && **r >= 0.0)))
        {
            return Err(Error::invalid(
                "rays",
                format!("ray {k} is {r}: distances must be finite and ≥ 0 m (NaN: not measured)"),
            ));
        }
        if rays.iter().all(|r| r.is_nan()) {
            return Err(Error::invalid(
                "rays",
                "every ray is NaN: push_motion takes a frame without measurements",
            ));
        }
        let pending = compose(&self.pending, &motion);
        let gravity = self.last_gravity;
        if !self.keyframe_due(t, &pending) {
            self.commit_frame(t, gravity, pending);
            return self
                .predicted(t, false, StageTimes::default())
                .ok_or_else(|| Error::invalid("rays", "no keyframe yet"));
        }
        let max = self.config.desdf.max_range_m as f32;
        self.rays.clear();
        self.rays.extend(rays.iter().map(|&r| clamp_ray(r, max)));
        self.filter.geometry().rays_to_grid_order(&mut self.rays);
        self.ray_weights.clear();
        self.ray_weights.extend_from_slice(weights);
        self.filter
            .geometry()
            .rays_to_grid_order(&mut self.ray_weights);
        self.commit_frame(t, gravity, pending);
        // No image: nothing for the multi-view history.
        if let Some(cam) = self.camera.as_mut() {
            cam.observer.commit(t, &pending, false);
        }
        self.keyframe(t, true, false, false, StageTimes::default())
    }

    /// The tracker's motion `vio_delta` in the previous frame's level frame
    /// (none before the first frame); refused as `vio_delta` when
    /// implausible or without heading.
    fn delta_motion(&self, vio_delta: &VioDelta) -> Result<Motion2> {
        vio_delta.check(self.config.max_step_m)?;
        match self.last_gravity {
            Some(g) => vio_delta.planar(g).ok_or_else(|| {
                Error::invalid(
                    "vio_delta",
                    "the previous camera looked straight up or down: no heading",
                )
            }),
            None => Ok(Motion2::new(0.0, 0.0, 0.0)),
        }
    }

    /// The planar motion from the last frame's tracker pose to
    /// `world_from_camera` (none on the first frame with a pose); refused as
    /// `world_from_camera` when implausible or without heading.
    fn tracker_motion(&self, world_from_camera: &VioPose) -> Result<Motion2> {
        let delta = match &self.tracker {
            Some(prev) => VioDelta::between(prev, world_from_camera),
            None => VioDelta::IDENTITY,
        };
        delta.check(self.config.max_step_m)?;
        Ok(match (self.last_gravity, self.tracker.is_some()) {
            (Some(g), true) => delta.planar(g).ok_or_else(|| {
                Error::invalid(
                    "world_from_camera",
                    "the previous camera looked straight up or down: no heading",
                )
            })?,
            _ => Motion2::new(0.0, 0.0, 0.0),
        })
    }

    /// A depth frame (see [`Localizer::push_depth`]).
    fn depth_frame(&mut self, frame: &DepthFrame, motion: Motion2) -> Result<Location> {
        let t = frame.timestamp_s;
        self.check_timestamp(t)?;
        // A depth image's points are levelled with the whole gravity, so any
        // roll is fine (a phone held in portrait gives its landscape depth
        // map 90°); `max_tilt_rad` bounds the optical axis's pitch alone: a
        // view steeply down sees furniture cut by the image's top edge, and
        // takes it for walls.
        let tilt = Tilt::from_gravity(frame.gravity)?;
        let too_tilted = tilt.pitch.abs() > self.config.max_tilt_rad;
        let pending = compose(&self.pending, &motion);
        let due = self.keyframe_due(t, &pending);
        let t0 = Instant::now();
        // Converted (and so checked) before anything changes; between
        // keyframes only the sizes are checked.
        let n = if due && !too_tilted {
            self.depth.rays(
                frame,
                &self.config.rays,
                &self.config.depth,
                &mut self.depth_rays,
            )?
        } else {
            frame.check()?;
            self.depth_rays.fill(f32::NAN);
            0
        };
        if !due {
            self.commit_frame(t, Some(frame.gravity), pending);
            return self
                .predicted(t, false, StageTimes::default())
                .ok_or_else(|| Error::invalid("depth", "no keyframe yet"));
        }
        let times = StageTimes {
            align_ms: ms(t0),
            ..StageTimes::default()
        };
        // The whole fan, NaN where the sensor saw no wall: the filter leaves
        // those out.
        self.rays.clear();
        if n > 0 {
            let max = self.config.desdf.max_range_m as f32;
            self.rays
                .extend(self.depth_rays.iter().map(|&r| clamp_ray(r, max)));
        }
        self.filter.geometry().rays_to_grid_order(&mut self.rays);
        self.ray_weights.clear();
        if n > 0 {
            self.remember_depth();
        }
        self.commit_frame(t, Some(frame.gravity), pending);
        if let Some(cam) = self.camera.as_mut() {
            cam.observer.commit(t, &pending, false);
        }
        self.keyframe(t, n > 0, false, too_tilted, times)
    }

    /// Keeps the depth keyframe about to be committed, which observed a ray,
    /// for [`Localizer::last_observation`]: the fan's rays (NaN where not
    /// observed; all of them what the filter took) and their angles,
    /// coverage 1 or 0, no columns.
    fn remember_depth(&mut self) {
        let fan = self.config.rays;
        let max = self.config.desdf.max_range_m as f32;
        let seen = self.depth_seen.get_or_insert_with(KeyframeColumns::default);
        seen.frame = self.frames;
        seen.depths_m.clear();
        seen.column_angles_rad.clear();
        seen.rays_m.clear();
        // NaN (not observed) stays NaN: `f32::min` would give `max`.
        seen.rays_m.extend(
            self.depth_rays
                .iter()
                .map(|&r| if r > max { max } else { r }),
        );
        seen.ray_angles_rad.clear();
        seen.ray_angles_rad
            .extend((0..fan.count).map(|k| fan.angle(k) as f32));
        seen.ray_coverage.clear();
        seen.ray_coverage.extend(
            self.depth_rays
                .iter()
                .map(|r| f32::from(u8::from(r.is_finite()))),
        );
        seen.depth_rays_m.clear();
        seen.depth_rays_m.extend_from_slice(&seen.rays_m);
        seen.rays_used = fan.count;
        seen.fused = false;
        seen.sensor_weight = 1;
    }

    /// The last keyframe's rays when a depth image gave some of them (the
    /// fan, left to right, NaN where not observed).
    fn fused_used(&self) -> Option<(&[f32], &[u8])> {
        (!self.fused_rays.is_empty()).then_some((&self.fused_rays[..], &self.fused_weights[..]))
    }

    /// The rays of the last depth frame (the fan, left to right, NaN where
    /// not observed); `None` when it observed none or was not a keyframe.
    fn depth_used(&self) -> Option<&[f32]> {
        self.depth_rays
            .iter()
            .any(|r| r.is_finite())
            .then_some(&self.depth_rays[..])
    }

    /// The rest of an accepted keyframe: the filter's motion and observation
    /// (`observed`: `self.rays` hold the keyframe's rays in grid order), the
    /// estimate and the tracking state.
    fn keyframe(
        &mut self,
        t: f64,
        observed: bool,
        fused: bool,
        too_tilted: bool,
        mut times: StageTimes,
    ) -> Result<Location> {
        let g = *self.filter.geometry();
        let moving = self.keyframes > 0 || self.base.is_some();
        let gm = g.motion_to_grid(&self.pending);
        if observed && self.config.adaptive_lambda.is_some() {
            self.filter.set_lambda(self.next_lambda())?;
        }
        let t0 = Instant::now();
        let update = match (moving, observed) {
            (true, true) => Some(
                self.filter
                    .step_weighted(&gm, &self.rays, &self.ray_weights)?
                    .1,
            ),
            (true, false) => {
                self.filter.predict(&gm)?;
                times.transition_ms = ms(t0);
                None
            }
            (false, true) => Some(self.filter.update_weighted(&self.rays, &self.ray_weights)?),
            (false, false) => None,
        };
        self.pending = Motion2::new(0.0, 0.0, 0.0);
        self.last_keyframe_t = Some(t);
        let mut restarted = false;
        let evidence = update.map(|r| r.evidence);
        if let Some(report) = update {
            times.likelihood_ms = ms(t0);
            restarted = report.collapsed;
            self.keyframes += 1;
        }
        let t0 = Instant::now();
        let est = self.filter.estimate().to_world(&g);
        times.estimate_ms = ms(t0);
        let misfit = if observed {
            Some(self.misfit(&est.pose))
        } else {
            None
        };
        if let (Some(m), Some(a)) = (misfit, self.config.adaptive_lambda) {
            self.misfit_mean = Some(match self.misfit_mean {
                Some(mean) => mean + a.smoothing * (m - mean),
                None => m,
            });
        }
        let s = self.config.states;
        if let Some(m) = misfit {
            if m > s.misfit_m {
                self.misfits += 1;
            } else {
                self.misfits = 0;
                if self.lost && est.horizontal_accuracy_m <= s.tracking_accuracy_m {
                    self.lost = false;
                }
            }
        }
        let was_tracking = matches!(
            self.base.as_ref().map(|b| b.state),
            Some(TrackingState::Tracking)
        );
        if self.misfits >= s.lost_after && (was_tracking || self.lost) {
            self.lost = true;
        }
        if self.lost && observed {
            self.filter.inject_uniform(s.recovery_injection)?;
        }
        let modes: Vec<Mode> = est
            .modes
            .iter()
            .map(|(p, m)| Mode {
                pose: *p,
                probability: *m,
            })
            .collect();
        let n_modes = modes
            .iter()
            .filter(|m| m.probability >= 0.05)
            .count()
            .max(1);
        let (state, reason) = if self.keyframes == 0 {
            (
                TrackingState::Initializing,
                if too_tilted {
                    StateReason::TooTilted
                } else {
                    StateReason::NotEnoughFrames
                },
            )
        } else if self.lost {
            (TrackingState::Lost, StateReason::ViewsDoNotFit)
        } else if restarted {
            (
                TrackingState::Localizing { modes: n_modes },
                StateReason::Restarted,
            )
        } else if est.horizontal_accuracy_m <= s.tracking_accuracy_m
            && est.mass_near_mode >= s.tracking_mass
        {
            (
                TrackingState::Tracking,
                if too_tilted {
                    StateReason::TooTilted
                } else {
                    StateReason::None
                },
            )
        } else if too_tilted {
            (
                TrackingState::Localizing { modes: n_modes },
                StateReason::TooTilted,
            )
        } else if n_modes > 1 {
            (
                TrackingState::Localizing { modes: n_modes },
                StateReason::Ambiguous,
            )
        } else {
            (
                TrackingState::Localizing { modes: n_modes },
                StateReason::Uncertain,
            )
        };
        let loc = Location {
            frame: self.frames - 1,
            timestamp_s: t,
            pose: est.pose,
            argmax_pose: est.argmax_pose,
            horizontal_accuracy_m: est.horizontal_accuracy_m,
            heading_accuracy_rad: est.heading_std_rad,
            modes,
            state,
            reason,
            hint: reason.hint().to_string(),
            keyframe: true,
            fused,
            ray_misfit_m: misfit,
            evidence,
            times,
            tracker_from_map: None,
            latitude: None,
            longitude: None,
            level: self.map.level().map(str::to_string),
        };
        let mut loc = loc;
        self.place_on_earth(&mut loc);
        self.base = Some(loc.clone());
        Ok(loc)
    }

    /// Sets the estimate's latitude and longitude from its pose, when the
    /// floorplan is placed on Earth.
    fn place_on_earth(&self, loc: &mut Location) {
        if let Some(ll) = self.map.to_wgs84(loc.pose.x, loc.pose.y) {
            loc.latitude = Some(ll.latitude);
            loc.longitude = Some(ll.longitude);
        }
    }

    fn commit_frame(&mut self, t: f64, gravity: Option<[f64; 3]>, pending: Motion2) {
        self.frames += 1;
        self.last_t = Some(t);
        self.last_gravity = gravity;
        self.pending = pending;
    }

    /// The last keyframe's estimate moved by the pending motion.
    fn predicted(&self, t: f64, keyframe: bool, times: StageTimes) -> Option<Location> {
        let base = self.base.as_ref()?;
        let mv = |p: &Pose2| {
            let q = p.compose(&self.pending);
            Pose2::new(q.x, q.y, wrap_angle(q.yaw))
        };
        let mut loc = base.clone();
        loc.frame = self.frames.saturating_sub(1);
        loc.timestamp_s = t;
        loc.pose = mv(&base.pose);
        loc.argmax_pose = mv(&base.argmax_pose);
        for m in &mut loc.modes {
            m.pose = mv(&m.pose);
        }
        loc.keyframe = keyframe;
        loc.fused = false;
        loc.ray_misfit_m = None;
        loc.evidence = None;
        loc.times = times;
        self.place_on_earth(&mut loc);
        Some(loc)
    }

    /// Applies pending motion to the filter (before a fix or initial pose).
    fn flush_motion(&mut self) -> Result<()> {
        if self.pending.distance() > 0.0 || self.pending.yaw != 0.0 {
            let g = *self.filter.geometry();
            self.filter.predict(&g.motion_to_grid(&self.pending))?;
            if let Some(cam) = self.camera.as_mut() {
                cam.observer.advance(&self.pending);
            }
            self.pending = Motion2::new(0.0, 0.0, 0.0);
        }
        Ok(())
    }

    /// λ for the next observed keyframe: from the running misfit with
    /// `adaptive_lambda`, else (and before the first misfit) `filter.lambda`.
    fn next_lambda(&self) -> f64 {
        match (self.config.adaptive_lambda, self.misfit_mean) {
            (Some(a), Some(m)) => a.lambda(m),
            _ => self.config.filter.lambda,
        }
    }

    /// Mean |observed − floorplan| over the rays at `pose`, metres; where
    /// the likelihood lets doors be shut (a door layer, any door model but
    /// `Open`), each ray's nearer of its open and shut distances.
    fn misfit(&self, pose: &Pose2) -> f64 {
        let g = *self.filter.geometry();
        let gp = g.world_to_grid(pose);
        let (row, col) = (
            (gp.row.round().max(0.0) as usize).min(g.rows - 1),
            (gp.col.round().max(0.0) as usize).min(g.cols - 1),
        );
        let o = ((gp.theta / g.orientation_step()).round() as i64).rem_euclid(g.orientations as i64)
            as usize;
        let desdf = self.filter.desdf();
        let mut want = desdf.rays_at(row, col, o, self.rays.len());
        // `rays_at` is left to right; ours are in grid order.
        g.rays_to_grid_order(&mut want);
        let shut = self.config.filter.doors.doors_of(desdf).map(|_| {
            let mut c = desdf.rays_at_closed(row, col, o, self.rays.len());
            g.rays_to_grid_order(&mut c);
            c
        });
        // Without doors in play the shut distances are the open ones.
        let shut = shut.as_deref().unwrap_or(&want);
        // NaN rays (not measured) are left out.
        let (sum, n) = self
            .rays
            .iter()
            .zip(want.iter().zip(shut))
            .filter(|(a, _)| !a.is_nan())
            .fold((0.0, 0usize), |(sum, n), (a, (b, s))| {
                (sum + (a - b).abs().min((a - s).abs()) as f64, n + 1)
            });
        sum / n.max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vio_deltas_out_of_range_are_refused() {
        assert!(VioDelta {
            rotation: [0.0, 0.0, 0.0, 2.0],
            ..VioDelta::IDENTITY
        }
        .check(3.0)
        .is_err());
        assert!(VioDelta {
            translation: [100.0, 0.0, 0.0],
            ..VioDelta::IDENTITY
        }
        .check(3.0)
        .is_err());
        assert!(VioDelta {
            translation: [f64::NAN, 0.0, 0.0],
            ..VioDelta::IDENTITY
        }
        .check(3.0)
        .is_err());
    }

    #[test]
    fn adaptive_lambda_is_proportional_to_the_misfit_within_its_bounds() {
        let a = AdaptiveLambda::default();
        assert_eq!(a.lambda(0.0), a.min_m);
        assert_eq!(a.lambda(0.2), a.min_m);
        assert!((a.lambda(1.2) - 1.2 * a.per_misfit).abs() < 1e-12);
        assert_eq!(a.lambda(100.0), a.max_m);
        assert!(a.check().is_ok());
    }

    #[test]
    fn motions_compose_in_the_body_frame() {
        let a = Motion2::new(1.0, 0.0, std::f64::consts::FRAC_PI_2);
        let b = Motion2::new(1.0, 0.0, 0.0);
        let c = compose(&a, &b);
        assert!((c.forward - 1.0).abs() < 1e-12 && (c.left - 1.0).abs() < 1e-12);
    }
}
