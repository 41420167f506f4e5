//! # f3loc
//!
//! Floorplan localization (F³Loc, CVPR 2024) for phones, headsets and robots:
//! where a camera stands on a building's floorplan, in real time and on the device.
//!
//! Data flows one way: [`Floorplan`] → [`Desdf`] → [`HistogramFilter`] ← rays
//! from the observation models.
//!
//! Frames: world poses ([`Pose2`]) are metres in the floorplan's map_server
//! frame (x right, y up the image) with yaw counter-clockwise from +x; grid poses
//! ([`GridPose`]) are continuous cell indices with θ from +col towards +row, and
//! [`GridGeometry`] converts between them.
//!
//! ```
//! use std::sync::Arc;
//! use f3loc::*;
//!
//! # fn main() -> f3loc::Result<()> {
//! let budget = MemoryBudget::default();
//! let map = Floorplan::from_yaml(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/maps/small.yaml"), &budget)?;
//! let desdf = Arc::new(Desdf::build(&map, &DesdfParams::default(), &budget, None)?);
//! let mask = MassMask::free_space(&map, &desdf, 0.0);
//! let mut filter = HistogramFilter::new(desdf.clone(), mask, FilterConfig::default())?;
//!
//! // One observation: 11 ray distances in metres, left to right, 10° apart.
//! let g = *desdf.geometry();
//! let mut rays = desdf.rays_at(60, 90, 0, 11);
//! g.rays_to_grid_order(&mut rays);
//! let report = filter.update(&rays)?;
//! assert!(!report.collapsed);
//!
//! // The estimate in the world frame (metres, yaw counter-clockwise from +x).
//! let estimate = filter.estimate().to_world(&g);
//! assert!(estimate.pose.is_finite());
//!
//! // At the next keyframe, the motion since this one (0.5 m forward, a 10° turn
//! // to the left) and the new rays, in one pass over the belief (the same as
//! // `predict` then `update`).
//! let motion = g.motion_to_grid(&Motion2::new(0.5, 0.0, 10f64.to_radians()));
//! let (moved, observed) = filter.step(&motion, &rays)?;
//! assert!(!moved.collapsed && !observed.collapsed);
//! # Ok(())
//! # }
//! ```

#![warn(missing_docs)]
// `!(x > 0.0)` is how this crate rejects NaN together with the values out of
// range, on purpose.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

/// `From` both ways between a core struct and its FFI mirror with the same
/// field names and types: `mirror_from!(crate::MotionNoise, F3locMotionNoise,
/// { trans_floor_m, … })`. The conversions destructure, so a field added to
/// either side without the other fails to compile.
macro_rules! mirror_from {
    ($a:path, $b:ident, { $($f:ident),+ $(,)? }) => {
        impl From<$a> for $b {
            fn from(v: $a) -> Self {
                let $a { $($f),+ } = v;
                $b { $($f),+ }
            }
        }
        impl From<$b> for $a {
            fn from(v: $b) -> Self {
                let $b { $($f),+ } = v;
                $a { $($f),+ }
            }
        }
    };
}

pub mod bench;
pub mod camera;
pub mod capi;
pub mod desdf;
pub mod error;
pub mod filter;
pub mod floorplan;
pub mod geometry;
pub mod gravity;
pub mod grid;
pub mod jni_camera;
pub mod layout;
pub mod localizer;
pub mod model;
pub mod observation;
pub mod picture;
pub mod rays;
pub mod recording;
pub mod replay;
pub mod sim;
pub mod uniffi_api;

uniffi::setup_scaffolding!();

pub use camera::{ImageView, Intrinsics, PixelFormat};
pub use desdf::{Desdf, DesdfParams, DoorDistances, Progress};
pub use error::{Error, Result};
pub use filter::{
    DoorModel, Estimate, FilterConfig, GridEstimate, HistogramFilter, MassMask, MotionNoise,
    TransitionModel,
};
pub use floorplan::{Cell, Floorplan, MemoryBudget};
pub use geometry::{GridMotion, GridPose, Motion2, Pose2};
pub use grid::{Convention, GridGeometry};
pub use localizer::{
    CameraFrame, Localizer, LocalizerConfig, Location, StateReason, TrackingState, VioDelta,
};
pub use observation::{MultiViewPolicy, Observation, Observer};
