//! Localizing over a venue's levels ([`Venue`]): the level is part of the
//! state. One [`Localizer`] per level (each with its floorplan's DESDF) and
//! one active level; the frames go to the active level's localizer, and the
//! tracker's vertical motion decides when the camera changed level:
//!
//! - the climb since the last level change is summed from the tracker's
//!   motion along gravity (metres, up positive);
//! - when it passes `climb_fraction` of a level's height up or down and a
//!   level with the next ordinal exists, the camera changed level. If the
//!   estimate is at one of the active level's connectors (stairs, elevator,
//!   escalator, ramp, within `connector_slack_m` plus the estimate's
//!   accuracy), the new level's belief starts there (same x, y: every level
//!   shares the world frame) and the level certainty stays high; otherwise the
//!   estimate was wrong, and the new level starts from its connectors'
//!   neighbourhood unknown: a uniform belief (`Localizing`, then recovery as on
//!   one floorplan) and a certainty of one half;
//! - mass never moves between levels otherwise.
//!
//! The level certainty ([`VenueLocation::level_certainty`]) is a heuristic
//! today: 1 with a level hint, after a change at a connector and whenever the
//! active level's localizer tracks (its plan explains the views); ½ after a
//! change away from connectors and 1/levels without a hint, until it tracks.
//! It is not a posterior over levels: only the active level's belief is
//! evaluated.

use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::geometry::{Motion2, Pose2};
use crate::localizer::{
    CameraFrame, Localizer, LocalizerConfig, Location, TrackingState, VioDelta,
};
use f3loc_core::venue::{Connector, Venue};

/// How levels change.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct LevelPolicy {
    /// The height between consecutive levels, metres (default 3.5).
    pub level_height_m: f64,
    /// The share of `level_height_m` the camera must climb (or descend)
    /// before the level changes (default 0.6).
    pub climb_fraction: f64,
    /// How far outside a connector's outline the estimate may be and still
    /// count as at it, metres, on top of the estimate's accuracy (default 1.5).
    pub connector_slack_m: f64,
}

impl Default for LevelPolicy {
    fn default() -> Self {
        LevelPolicy {
            level_height_m: 3.5,
            climb_fraction: 0.6,
            connector_slack_m: 1.5,
        }
    }
}

/// An estimate over a venue: the active level's [`Location`] (its `level`
/// set) and what is known of the level.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct VenueLocation {
    /// The estimate on the active level.
    #[serde(flatten)]
    pub location: Location,
    /// The active level's ordinal.
    pub level_ordinal: i32,
    /// How sure the level is, in [0, 1] (see the module documentation).
    pub level_certainty: f64,
    /// True on the frame where the level changed.
    pub level_changed: bool,
    /// The tracker's climb since the last level change, metres (up positive).
    pub climb_m: f64,
}

struct LevelSlot {
    id: String,
    ordinal: i32,
    connectors: Vec<Connector>,
    localizer: Localizer,
}

struct State {
    active: usize,
    climb_m: f64,
    certainty: f64,
}

/// A localizer over a venue's levels. Thread-safe as [`Localizer`] is: one
/// thread pushes frames, any thread reads.
pub struct VenueLocalizer {
    levels: Vec<LevelSlot>,
    policy: LevelPolicy,
    state: Mutex<State>,
}

impl VenueLocalizer {
    /// A localizer over `venue`'s levels, each with `config` (its DESDF built,
    /// or loaded from `config.desdf_cache_dir`, per level; the observation
    /// model loaded once per level). `initial_level`: the IMDF id of the
    /// level the camera starts on, when known (an app's last level, the
    /// entrance's); `None`: the ground floor (ordinal 0, else the lowest) with
    /// a certainty of 1/levels.
    pub fn new(
        venue: &Venue,
        config: LocalizerConfig,
        policy: LevelPolicy,
        initial_level: Option<&str>,
    ) -> Result<VenueLocalizer> {
        if venue.levels.is_empty() {
            return Err(Error::invalid("venue", "has no level"));
        }
        if !(policy.level_height_m > 0.0
            && policy.climb_fraction > 0.0
            && policy.climb_fraction < 1.0
            && policy.connector_slack_m >= 0.0)
        {
            return Err(Error::invalid(
                "policy",
                "level_height_m > 0, climb_fraction in (0, 1), connector_slack_m >= 0",
            ));
        }
        let mut levels = Vec::with_capacity(venue.levels.len());
        for l in &venue.levels {
            levels.push(LevelSlot {
                id: l.id.clone(),
                ordinal: l.ordinal,
                connectors: l.connectors.clone(),
                localizer: Localizer::new(Arc::new(l.floorplan.clone()), config.clone())?,
            });
        }
        let n = levels.len();
        let (active, certainty) = match initial_level {
            Some(id) => (
                levels.iter().position(|l| l.id == id).ok_or_else(|| {
                    Error::invalid("initial_level", format!("{id} is no level of the venue"))
                })?,
                1.0,
            ),
            None => (
                levels
                    .iter()
                    .position(|l| l.ordinal == 0)
                    .unwrap_or_else(|| (0..n).min_by_key(|&k| levels[k].ordinal).unwrap_or(0)),
                1.0 / n as f64,
            ),
        };
        Ok(VenueLocalizer {
            levels,
            policy,
            state: Mutex::new(State {
                active,
                climb_m: 0.0,
                certainty,
            }),
        })
    }

    /// The localizer of the level with this IMDF id (to set an initial pose,
    /// apply a fix or read its floorplan).
    pub fn level(&self, id: &str) -> Option<&Localizer> {
        self.levels
            .iter()
            .find(|l| l.id == id)
            .map(|l| &l.localizer)
    }

    /// The active level's IMDF id.
    pub fn active_level(&self) -> String {
        let s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        self.levels[s.active].id.clone()
    }

    /// Processes a camera frame with the tracker's 6-DoF motion since the
    /// previous frame (as [`Localizer::push_frame`]); its component along
    /// gravity is the climb.
    pub fn push_frame(&self, frame: &CameraFrame, vio_delta: &VioDelta) -> Result<VenueLocation> {
        let climb = vertical(&vio_delta.translation, &frame.gravity);
        self.step(climb, |loc| loc.push_frame(frame, vio_delta))
    }

    /// Processes a scan (as [`Localizer::push_rays`]) with the vertical
    /// motion since the previous one, metres (up positive).
    pub fn push_rays(
        &self,
        timestamp_s: f64,
        rays: &[f32],
        motion: &Motion2,
        climb_m: f64,
    ) -> Result<VenueLocation> {
        if !climb_m.is_finite() {
            return Err(Error::invalid("climb_m", "must be finite"));
        }
        self.step(climb_m, |loc| loc.push_rays(timestamp_s, rays, motion))
    }

    fn step(
        &self,
        climb: f64,
        push: impl FnOnce(&Localizer) -> Result<Location>,
    ) -> Result<VenueLocation> {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let slot = &self.levels[s.active];
        let loc = push(&slot.localizer)?;
        if climb.is_finite() {
            s.climb_m += climb;
        }
        let mut changed = false;
        let need = self.policy.climb_fraction * self.policy.level_height_m;
        if s.climb_m.abs() >= need {
            let up = s.climb_m > 0.0;
            let want = slot.ordinal + if up { 1 } else { -1 };
            if let Some(next) = self.levels.iter().position(|l| l.ordinal == want) {
                let slack = self.policy.connector_slack_m + loc.horizontal_accuracy_m.min(5.0);
                let at_connector = matches!(loc.state, TrackingState::Tracking)
                    && slot
                        .connectors
                        .iter()
                        .any(|c| c.contains(loc.pose.x, loc.pose.y, slack));
                let target = &self.levels[next].localizer;
                target.reset();
                if at_connector {
                    target.set_initial_pose(
                        &Pose2::new(loc.pose.x, loc.pose.y, loc.pose.yaw),
                        loc.horizontal_accuracy_m.max(0.5),
                        loc.heading_accuracy_rad.max(0.2),
                    )?;
                } else {
                    s.certainty = 0.5;
                }
                log::info!(
                    "level {} -> {} (climb {:.1} m{})",
                    slot.ordinal,
                    want,
                    s.climb_m,
                    if at_connector {
                        ", at a connector"
                    } else {
                        ", away from connectors: relocalizing"
                    }
                );
                s.active = next;
                s.climb_m -= if up { 1.0 } else { -1.0 } * self.policy.level_height_m;
                changed = true;
            }
        }
        if !changed && matches!(loc.state, TrackingState::Tracking) {
            // The level's plan explains the views.
            s.certainty = 1.0;
        }
        let active = &self.levels[s.active];
        let mut location = loc;
        if changed {
            // Measured on the old level; the pose carries over (the levels
            // share the world frame).
            location.level = Some(active.id.clone());
        }
        Ok(VenueLocation {
            location,
            level_ordinal: active.ordinal,
            level_certainty: s.certainty,
            level_changed: changed,
            climb_m: s.climb_m,
        })
    }
}

/// The component of `t` (the tracker's translation, previous camera axes:
/// x right, y up, z backwards) along up, from `gravity` (camera axes x right,
/// y down, z forward); 0 without gravity.
fn vertical(t: &[f64; 3], gravity: &[f64; 3]) -> f64 {
    let n = (gravity[0] * gravity[0] + gravity[1] * gravity[1] + gravity[2] * gravity[2]).sqrt();
    if !(n > 0.0) {
        return 0.0;
    }
    // Up in the tracker's camera axes: gravity (x, y, z) is (x, −y, −z)
    // there, and up is its opposite.
    let up = [-gravity[0] / n, gravity[1] / n, gravity[2] / n];
    t[0] * up[0] + t[1] * up[1] + t[2] * up[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn climb_is_the_motion_along_up() {
        // An upright camera: gravity along +y (down) in camera axes; the
        // tracker's +y is up.
        assert!((vertical(&[0.0, 0.3, 0.0], &[0.0, 9.81, 0.0]) - 0.3).abs() < 1e-12);
        assert!((vertical(&[0.5, 0.0, -1.0], &[0.0, 9.81, 0.0])).abs() < 1e-12);
        // Looking straight down (gravity along +z forward): up is the
        // tracker's +z (backwards).
        assert!((vertical(&[0.0, 0.0, 0.2], &[0.0, 0.0, 9.81]) - 0.2).abs() < 1e-12);
        assert_eq!(vertical(&[1.0, 1.0, 1.0], &[0.0, 0.0, 0.0]), 0.0);
    }
}
