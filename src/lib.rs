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

#![warn(missing_docs)]

pub mod bench;
pub mod desdf;
pub mod error;
pub mod filter;
pub mod floorplan;
pub mod geometry;
pub mod grid;

pub use desdf::{Desdf, DesdfParams, Progress};
pub use error::{Error, Result};
pub use filter::{
    Estimate, FilterConfig, GridEstimate, HistogramFilter, MassMask, MotionNoise, TransitionModel,
};
pub use floorplan::{Cell, Floorplan, MemoryBudget};
pub use geometry::{GridMotion, GridPose, Motion2, Pose2};
pub use grid::{Convention, GridGeometry};
