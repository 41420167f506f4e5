//! # f3loc-core
//!
//! The geometric core of f3loc (F³Loc, CVPR 2024): floorplans, the directional
//! distance field (DESDF) and the SE(2) histogram filter. Pure Rust: no
//! networks, no ONNX Runtime, no simulator. Apps use it through the `f3loc`
//! crate, which re-exports everything here; a robot with its own range sensor
//! can use it alone.
//!
//! Data flows one way: [`Floorplan`] → [`Desdf`] → [`HistogramFilter`] ← rays.
//!
//! Frames: world poses ([`Pose2`]) are metres in the floorplan's map_server
//! frame (x right, y up the image) with yaw counter-clockwise from +x; grid poses
//! ([`GridPose`]) are continuous cell indices with θ from +col towards +row, and
//! [`GridGeometry`] converts between them.
//!
//! ```
//! use std::sync::Arc;
//! use f3loc_core::*;
//!
//! # fn main() -> f3loc_core::Result<()> {
//! let budget = MemoryBudget::default();
//! let map = Floorplan::from_yaml(concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/maps/small.yaml"), &budget)?;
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

pub mod desdf;
pub mod error;
pub mod filter;
pub mod floorplan;
pub mod geo;
pub mod geometry;
pub mod grid;
pub mod venue;

pub use desdf::{Desdf, DesdfParams, DoorDistances, Progress};
pub use error::{Error, Result};
pub use filter::{
    DoorModel, Estimate, FilterConfig, GridEstimate, HistogramFilter, MassMask, MotionNoise,
    TransitionModel,
};
pub use floorplan::{Cell, Floorplan, MemoryBudget};
pub use geo::{Georeference, LatLon};
pub use geometry::{GridMotion, GridPose, Motion2, Pose2};
pub use grid::{Convention, GridGeometry};
pub use venue::{Connector, ConnectorKind, ImdfOptions, ImportReport, Level, Venue};
