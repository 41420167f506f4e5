//! Floors too large for one dense belief (airports, malls: 100 000 m²):
//! coarse to fine.
//!
//! A dense 0.1 m belief and DESDF over a 316 × 316 m floor would need about
//! 2.5 GB. [`LargeFloorLocalizer`] keeps instead
//!
//! - a **coarse** [`Localizer`] over the whole floor on a grid of
//!   [`LargeFloorPolicy::coarse_cell_m`] (0.5 m: 25 times fewer cells), which
//!   runs the observation model on every keyframe and localizes globally;
//! - once the coarse estimate tracks, a **fine** window: a scans-only
//!   [`Localizer`] at the configured cell size (0.1 m) on a
//!   [`LargeFloorPolicy::window_m`] square of the floorplan
//!   ([`Floorplan::crop`]) around the estimate, started there with the coarse
//!   accuracy, fed the same keyframe rays and every frame's motion. Its DESDF
//!   is built for the window (or loaded from `desdf_cache_dir`: window
//!   centres sit on a grid, so a revisited place loads its file); the window
//!   moves (a new one, started at the fine estimate) when the estimate is
//!   farther from the window's centre than half the side less the rays'
//!   reach (10 m for 40 m), so no ray it uses leaves the window, and is
//!   dropped when it loses track (the coarse belief, still updated, takes
//!   over again).
//!
//! The estimate is the fine window's while it tracks, the coarse one's
//! otherwise. Everything is in the floorplan's world frame.

use std::path::Path;
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::floorplan::{Floorplan, MemoryBudget};
use crate::geometry::{Motion2, Pose2};
use crate::localizer::{
    CameraFrame, Localizer, LocalizerConfig, Location, TrackingState, VioDelta,
};
use crate::observation::KeyframeColumns;

/// How a large floor is split.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct LargeFloorPolicy {
    /// The coarse grid's cell, metres (default 0.5).
    pub coarse_cell_m: f64,
    /// The side of the fine window, metres (default 40). The estimate may
    /// roam up to `window_m / 2 −` the rays' reach (10 m) from the window's
    /// centre before the window moves, so no ray it uses leaves the window.
    pub window_m: f64,
}

impl Default for LargeFloorPolicy {
    fn default() -> Self {
        LargeFloorPolicy {
            coarse_cell_m: 0.5,
            window_m: 40.0,
        }
    }
}

impl LargeFloorPolicy {
    /// The memory budget to load a floorplan localized this way with
    /// (`Floorplan::from_yaml`): the default one, with the coarse cell.
    pub fn budget(&self) -> MemoryBudget {
        MemoryBudget {
            desdf_cell_m: self.coarse_cell_m,
            ..MemoryBudget::default()
        }
    }
}

/// Whether `map` at `config`'s cell size would need more than a quarter of
/// the default memory budget densely (what [`LargeFloorLocalizer`] is for):
/// above about 11 500 m² at 0.1 m. Smaller floors stay dense: on a 10 000 m²
/// floor the dense belief localized 6 of 6 simulated walks with the shipped
/// model, the coarse-to-fine one 2 of 6 (docs/venues.md).
pub fn is_large(map: &Floorplan, config: &LocalizerConfig) -> bool {
    let cell = config.desdf.cell_size_m.max(map.resolution());
    let cells = map.width_m() * map.height_m() / (cell * cell);
    let bytes = cells * (config.desdf.orientations as f64 * 6.0 + 16.0);
    bytes > MemoryBudget::default().max_bytes as f64 / 4.0
}

struct Fine {
    localizer: Localizer,
    /// The window's centre, world metres.
    centre: (f64, f64),
}

struct State {
    fine: Option<Fine>,
    last_gravity: Option<[f64; 3]>,
    seen: KeyframeColumns,
    /// Windows made so far (for the figures).
    windows: u64,
}

/// A localizer for a floor too large for one dense belief (see the module
/// documentation). Thread-safe as [`Localizer`] is.
pub struct LargeFloorLocalizer {
    coarse: Localizer,
    map: Arc<Floorplan>,
    fine_config: LocalizerConfig,
    policy: LargeFloorPolicy,
    state: Mutex<State>,
}

/// Which stage gave an estimate.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LargeFloorLocation {
    /// The estimate (the fine window's while it tracks, else the coarse one).
    #[serde(flatten)]
    pub location: Location,
    /// True when it is the fine window's.
    pub fine: bool,
    /// Fine windows made so far.
    pub windows: u64,
}

impl LargeFloorLocalizer {
    /// A coarse-to-fine localizer for `map` with `config` (its DESDF cell
    /// size is the fine one; `desdf_cache_dir` caches the coarse DESDF and
    /// every window's).
    pub fn new(
        map: Arc<Floorplan>,
        config: LocalizerConfig,
        policy: LargeFloorPolicy,
    ) -> Result<LargeFloorLocalizer> {
        let fine_cell = config.desdf.cell_size_m.max(map.resolution());
        if !(policy.coarse_cell_m >= fine_cell && policy.coarse_cell_m <= 2.0) {
            return Err(Error::invalid(
                "coarse_cell_m",
                format!(
                    "{} m: between the fine cell ({fine_cell} m) and 2 m",
                    policy.coarse_cell_m
                ),
            ));
        }
        let range = config.desdf.max_range_m;
        if !(policy.window_m.is_finite() && policy.window_m >= 2.0 * range + 4.0) {
            return Err(Error::invalid(
                "window_m",
                format!(
                    "{} m: at least twice the rays' reach ({range} m) and 4 m",
                    policy.window_m
                ),
            ));
        }
        let mut coarse_config = config.clone();
        coarse_config.desdf.cell_size_m = policy.coarse_cell_m;
        if config.desdf_cache.is_some() {
            return Err(Error::invalid(
                "desdf_cache",
                "a large floor caches several DESDFs: give desdf_cache_dir",
            ));
        }
        let coarse = Localizer::new(map.clone(), coarse_config)?;
        let mut fine_config = config;
        fine_config.scans_only = true;
        fine_config.desdf_progress = None;
        Ok(LargeFloorLocalizer {
            coarse,
            map,
            fine_config,
            policy,
            state: Mutex::new(State {
                fine: None,
                last_gravity: None,
                seen: KeyframeColumns::default(),
                windows: 0,
            }),
        })
    }

    /// Loads the floorplan at `map_yaml` with the coarse cell's budget and
    /// makes the localizer.
    pub fn from_map_file(
        map_yaml: impl AsRef<Path>,
        config: LocalizerConfig,
        policy: LargeFloorPolicy,
    ) -> Result<LargeFloorLocalizer> {
        let map = Floorplan::from_yaml(map_yaml, &policy.budget())?;
        LargeFloorLocalizer::new(Arc::new(map), config, policy)
    }

    /// The coarse localizer (its posterior, its last observation).
    pub fn coarse(&self) -> &Localizer {
        &self.coarse
    }

    /// The floorplan.
    pub fn floorplan(&self) -> Arc<Floorplan> {
        self.map.clone()
    }

    /// Processes a camera frame with the tracker's 6-DoF motion since the
    /// previous frame (as [`Localizer::push_frame`]).
    pub fn push_frame(
        &self,
        frame: &CameraFrame,
        vio_delta: &VioDelta,
    ) -> Result<LargeFloorLocation> {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let loc = self.coarse.push_frame(frame, vio_delta)?;
        let planar = s
            .last_gravity
            .and_then(|g| vio_delta.planar(g))
            .unwrap_or_default();
        s.last_gravity = Some(frame.gravity);
        let observed =
            loc.keyframe && self.coarse.last_observation(&mut s.seen) && s.seen.frame == loc.frame;
        // The rays lent out of the scratch buffer (and put back: no
        // allocation per keyframe).
        let rays = std::mem::take(&mut s.seen.rays_m);
        let l = self.follow(&mut s, loc, planar, observed.then_some(rays.as_slice()));
        s.seen.rays_m = rays;
        l
    }

    /// Processes a scan (as [`Localizer::push_rays`]).
    pub fn push_rays(
        &self,
        timestamp_s: f64,
        rays: &[f32],
        motion: &Motion2,
    ) -> Result<LargeFloorLocation> {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let loc = self.coarse.push_rays(timestamp_s, rays, motion)?;
        let rays = loc.keyframe.then_some(rays);
        self.follow(&mut s, loc, *motion, rays)
    }

    /// The fine window after the coarse step: moved by `planar`, updated by
    /// `rays` on a keyframe; made where the coarse estimate tracks, moved
    /// when the estimate nears its edge, dropped when it loses track.
    fn follow(
        &self,
        s: &mut State,
        coarse: Location,
        planar: Motion2,
        rays: Option<&[f32]>,
    ) -> Result<LargeFloorLocation> {
        let t = coarse.timestamp_s;
        let mut fine_loc = None;
        if let Some(f) = &s.fine {
            fine_loc = match rays {
                Some(r) => Some(f.localizer.push_rays(t, r, &planar)?),
                None => f.localizer.push_motion(&planar)?,
            };
        }
        if let Some(l) = &fine_loc {
            if matches!(l.state, TrackingState::Lost) {
                log::info!("the fine window lost track: back to the coarse belief");
                s.fine = None;
                fine_loc = None;
            }
        }
        // A window where the coarse estimate tracks and none is open yet,
        // or a new one when the estimate has moved off the window's middle.
        let start = match (&s.fine, &fine_loc) {
            (None, _) if rays.is_some() && matches!(coarse.state, TrackingState::Tracking) => {
                Some((
                    coarse.pose,
                    coarse.horizontal_accuracy_m,
                    coarse.heading_accuracy_rad,
                ))
            }
            (Some(f), Some(l)) if l.keyframe => {
                let q = self.roam_m();
                ((l.pose.x - f.centre.0).abs() > q || (l.pose.y - f.centre.1).abs() > q)
                    .then_some((l.pose, l.horizontal_accuracy_m, l.heading_accuracy_rad))
            }
            _ => None,
        };
        if let (Some((pose, acc, head)), Some(r)) = (start, rays) {
            match self.window_at(&pose, acc, head, t, r) {
                Ok((f, l)) => {
                    s.fine = Some(f);
                    s.windows += 1;
                    fine_loc = Some(l);
                }
                Err(e) => log::warn!("no fine window at ({:.1}, {:.1}): {e}", pose.x, pose.y),
            }
        }
        let windows = s.windows;
        Ok(match fine_loc {
            Some(mut l) if matches!(l.state, TrackingState::Tracking) => {
                l.frame = coarse.frame;
                l.times = coarse.times;
                LargeFloorLocation {
                    location: l,
                    fine: true,
                    windows,
                }
            }
            _ => LargeFloorLocation {
                location: coarse,
                fine: false,
                windows,
            },
        })
    }

    /// How far the estimate may roam from the window's centre, metres (also
    /// the grid the centres snap to).
    fn roam_m(&self) -> f64 {
        self.policy.window_m / 2.0 - self.fine_config.desdf.max_range_m
    }

    /// A fine window around `pose` (its centre snapped to a grid of
    /// [`Self::roam_m`]), started at `pose` with `acc_m` / `head_rad` (at least
    /// 0.5 m and 0.2 rad) and updated by this keyframe's `rays`.
    fn window_at(
        &self,
        pose: &Pose2,
        acc_m: f64,
        head_rad: f64,
        t: f64,
        rays: &[f32],
    ) -> Result<(Fine, Location)> {
        let m = &self.map;
        let side = self.policy.window_m;
        let g = self.roam_m();
        let snap = |v: f64| (v / g).round() * g;
        let (cx, cy) = (snap(pose.x), snap(pose.y));
        // The window's cells: its centre's cell ± half the side.
        let res = m.resolution();
        let half = (side / 2.0 / res).round() as i64;
        let (lx, ly) = m.world_to_local(cx, cy);
        let col = (lx / res).floor() as i64;
        let row = m.height() as i64 - 1 - (ly / res).floor() as i64;
        let clamp = |v: i64, n: usize| v.clamp(0, n as i64) as usize;
        let (r0, c0) = (clamp(row - half, m.height()), clamp(col - half, m.width()));
        let (r1, c1) = (clamp(row + half, m.height()), clamp(col + half, m.width()));
        let crop = m
            .crop(r0, c0, r1.saturating_sub(r0), c1.saturating_sub(c0))
            .ok_or_else(|| Error::invalid("pose", "outside the floorplan"))?;
        let localizer = Localizer::new(Arc::new(crop), self.fine_config.clone())?;
        localizer.set_initial_pose(pose, acc_m.max(0.5), head_rad.max(0.2))?;
        let l = localizer.push_rays(t, rays, &Motion2::default())?;
        log::info!(
            "fine window at ({cx:.0}, {cy:.0}) m, {} x {} cells",
            c1 - c0,
            r1 - r0
        );
        Ok((
            Fine {
                localizer,
                centre: (cx, cy),
            },
            l,
        ))
    }
}
