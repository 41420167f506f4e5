//! # f3loc
//!
//! Floorplan localization (F³Loc, CVPR 2024) for phones, headsets and robots:
//! where a camera stands on a building's floorplan, in real time and on the device.
//!
//! Data flows one way: [`Floorplan`] → [`Desdf`] → [`HistogramFilter`] ← rays
//! from the observation models; the [`Localizer`] orchestrates. The geometric
//! core (floorplans, the DESDF, the filter) is the `f3loc-core` crate,
//! re-exported here; this crate adds the camera side: gravity alignment, the
//! observation models (ONNX Runtime), rays, the localizer and the recording
//! format.
//!
//! Frames: world poses ([`Pose2`]) are metres in the floorplan's map_server
//! frame (x right, y up the image) with yaw counter-clockwise from +x; grid poses
//! ([`GridPose`]) are continuous cell indices with θ from +col towards +row, and
//! [`GridGeometry`] converts between them. Camera frames: see [`localizer`].
//!
//! ```no_run
//! use f3loc::*;
//! # fn main() -> f3loc::Result<()> {
//! let loc = Localizer::from_map_file("floor.yaml", LocalizerConfig::default())?;
//! # let (rgba, w, h, timestamp_s) = (vec![0u8; 640 * 480 * 4], 640, 480, 0.0);
//! let camera = Intrinsics { fx: 480.0, fy: 480.0, cx: 320.0, cy: 240.0, width: w, height: h };
//! let frame = CameraFrame {
//!     timestamp_s,
//!     image: ImageView::new(&rgba, w, h, 4 * w as usize, PixelFormat::Rgba8)?,
//!     camera,
//!     gravity: [0.0, 9.81, 0.0],
//! };
//! let location = loc.push_frame(&frame, &VioDelta::IDENTITY)?;
//! println!("{:?} ±{:.2} m, {:?}", location.pose, location.horizontal_accuracy_m, location.state);
//! # Ok(())
//! # }
//! ```

#![warn(missing_docs)]
// `!(x > 0.0)` is how this crate rejects NaN together with the values out of
// range, on purpose.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub use f3loc_core::{desdf, error, filter, floorplan, geo, geometry, grid, venue};
/// The linear algebra of the 3-D boundary (tracker poses, camera rotations):
/// the version this crate is built with, so an app passes the same types.
pub use nalgebra;

pub mod camera;
pub mod depth;
pub mod gravity;
pub mod large_floor;
pub mod localizer;
pub mod model;
pub mod observation;
pub mod rays;
pub mod recording;
pub mod tracker;
pub mod venue_localizer;

pub use camera::{ImageView, Intrinsics, PixelFormat};
pub use depth::{DepthFrame, DepthImage, DepthPixels, DepthRays, DepthScanner};
pub use f3loc_core::{
    Cell, Convention, Desdf, DesdfParams, DoorDistances, DoorModel, Error, Estimate, FilterConfig,
    Floorplan, Georeference, GridEstimate, GridGeometry, GridMotion, GridPose, HistogramFilter,
    ImdfOptions, LatLon, Level, MassMask, MemoryBudget, Motion2, MotionNoise, Pose2, Progress,
    Result, TransitionModel, Venue,
};
pub use large_floor::{LargeFloorPolicy, LargeFloorStatus};
pub use localizer::{
    desdf_cache_file, AdaptiveLambda, CameraFrame, DesdfProgress, ImageObserver, Localizer,
    LocalizerConfig, Location, StateReason, TrackingState, VioDelta,
};
pub use observation::{KeyframeColumns, MultiViewPolicy, Observation, Observer};
pub use recording::VioPose;
pub use tracker::TrackerFromMap;
pub use venue_localizer::{LevelPolicy, VenueLocalizer, VenueLocation};
