//! Simulated walks through a venue's levels ([`Venue`]): the walker wanders
//! on a level as [`crate::sim::record`]'s does, walks to a connector (stairs,
//! elevator, escalator, ramp) that the next level shares, climbs or descends
//! a level's height there and wanders on the other level, and so on.
//!
//! What it records on top of a one-plan walk: the climb in the tracker's
//! poses (its world y; VIO scale error on it as on the horizontal motion),
//! and per frame the true level (`level`: the IMDF id, and `level_ordinal`,
//! in the labels) — the level whose floor is nearest below the camera's
//! feet, so it changes half-way up the stairs or the elevator's ride. The
//! header names the venue (`venue`, saved into the recording as
//! `venue/venue.yaml` with every level's plan) and, as `floorplan`, the
//! level the walk starts on.
//!
//! The pictures are rendered on the true level's plan at the walker's eye
//! height: a stairwell is drawn as the enclosed unit it is on the plan,
//! without steps. Doors stay open.

use std::collections::VecDeque;
use std::path::Path;

use rand::{RngExt, SeedableRng};

use crate::sim::{
    gauss, imu_gravity, intrinsics_of, shoot, vio_motion, vio_pose_of, CameraPose, Hold, Scene,
    SimConfig, Walker,
};
use f3loc::floorplan::{Cell, Floorplan};
use f3loc::geometry::Pose2;
use f3loc::recording::{Frame, Header, ImageFormat, RecordingWriter};
use f3loc::venue::{Connector, ConnectorKind, Venue};

/// Parameters of a walk through a venue ([`record_venue`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VenueWalkConfig {
    /// The camera, the sensors and the frame count, as for one plan (its
    /// door settings are not used: doors stay open).
    pub sim: SimConfig,
    /// How many times the walk changes level (fewer when the frames run out
    /// or no connector can be reached).
    pub level_changes: usize,
    /// Seconds of wandering on a level before walking to a connector.
    pub wander_s: f64,
    /// The height between consecutive levels, metres.
    pub level_height_m: f64,
    /// The IMDF id of the level the walk starts on (`None`: chosen by the seed).
    pub start_level: Option<String>,
}

impl Default for VenueWalkConfig {
    fn default() -> Self {
        VenueWalkConfig {
            sim: SimConfig {
                frames: 600,
                ..SimConfig::default()
            },
            level_changes: 2,
            wander_s: 12.0,
            level_height_m: 3.5,
            start_level: None,
        }
    }
}

/// What [`record_venue`] wrote.
#[derive(Debug, Clone, serde::Serialize)]
pub struct VenueWalkSummary {
    /// Frames written.
    pub frames: usize,
    /// Frames rendered per second of wall time.
    pub render_fps: f64,
    /// Horizontal length of the walk, metres.
    pub path_m: f64,
    /// The levels in the order the walk visited them (IMDF ids).
    pub levels: Vec<String>,
    /// The connectors it changed level at (IMDF unit ids).
    pub connectors: Vec<String>,
}

/// The walker's current activity.
enum Phase {
    /// Wandering for this many more seconds.
    Wander(f64),
    /// Walking along `path` (world metres) to the connector, `next` the
    /// waypoint ahead; then climbing to level `to`.
    Travel {
        path: Vec<(f64, f64)>,
        next: usize,
        to: usize,
        kind: ConnectorKind,
    },
    /// On the connector: `done_m` of `level_height_m` climbed (or descended,
    /// `up` false) towards level `to`; `wait_s` still to stand before (an
    /// elevator's doors) and `after_s` after.
    Climb {
        to: usize,
        up: bool,
        done_m: f64,
        rate: f64,
        wait_s: f64,
        after_s: f64,
    },
}

/// Renders a walk through `venue`'s levels as a phone would record it into
/// `out` (see the module documentation and `docs/recording-format.md`).
// The ranges ±3.14 and 0..6.28 as in `record`.
#[allow(clippy::approx_constant)]
pub fn record_venue(
    venue: &Venue,
    cfg: &VenueWalkConfig,
    out: &Path,
) -> f3loc::Result<VenueWalkSummary> {
    let sc = &cfg.sim;
    if venue.levels.is_empty() {
        return Err(f3loc::Error::invalid("venue", "has no level"));
    }
    if !(sc.fps > 0.0
        && sc.fps <= 120.0
        && sc.frames > 0
        && sc.hfov_deg > 10.0
        && sc.hfov_deg < 170.0
        && (0.0..=20.0).contains(&sc.roll_pitch_deg))
    {
        return Err(f3loc::Error::invalid(
            "config",
            "fps in (0, 120], frames ≥ 1, hfov in (10°, 170°), roll_pitch_deg in [0, 20]",
        ));
    }
    if !(cfg.level_height_m > 0.5 && cfg.level_height_m < 20.0 && cfg.wander_s >= 0.0) {
        return Err(f3loc::Error::invalid(
            "config",
            "level_height_m in (0.5, 20) metres, wander_s ≥ 0",
        ));
    }
    let mut rng = rand_pcg::Pcg64::seed_from_u64(sc.seed ^ 0x0e1e_7a7e);
    let scenes: Vec<Scene> = venue
        .levels
        .iter()
        .enumerate()
        .map(|(k, l)| {
            let seed = sc.seed ^ ((k as u64) << 32);
            Scene::new(&l.floorplan, seed, sc.furniture_per_100m2).with_look(sc.look.look(seed))
        })
        .collect();
    let mut level = match &cfg.start_level {
        Some(id) => venue
            .levels
            .iter()
            .position(|l| &l.id == id)
            .ok_or_else(|| {
                f3loc::Error::invalid("start_level", format!("{id} is no level of the venue"))
            })?,
        None => rng.random_range(0..venue.levels.len()),
    };
    let (x0, y0) = free_spot(&scenes[level], &mut rng)?;
    let mut walker = Walker::new(x0, y0, rng.random_range(-3.14..3.14));
    let height = rng.random_range(1.2..1.7);
    let k = intrinsics_of(sc);
    let dt = 1.0 / sc.fps;
    let hold = Hold {
        height,
        roll_pitch_rad: sc.roll_pitch_deg.to_radians(),
        roll_phase: rng.random_range(0.0..6.28),
        pitch_phase: rng.random_range(0.0..6.28),
    };

    std::fs::create_dir_all(out).map_err(|e| f3loc::Error::io(out, e))?;
    venue.save(out.join("venue"))?;
    let stems = venue.level_stems();
    let mut header = Header::new(k);
    header.venue = Some("venue/venue.yaml".into());
    header.floorplan = Some(format!("venue/{}.yaml", stems[level]));
    header.source = Some(format!("f3loc sim --venue, seed {}", sc.seed));
    header.extra = Some(serde_json::to_value(cfg).expect("config serialises"));
    header.depth = sc.depth.map(|d| d.stream(&k)).transpose()?;
    let mut w = RecordingWriter::create(out, &header, ImageFormat::Jpeg(90))?;

    let offset = Pose2::new(
        rng.random_range(-5.0..5.0),
        rng.random_range(-5.0..5.0),
        rng.random_range(-3.14..3.14),
    );
    let t0 = std::time::Instant::now();
    let mut path_m = 0.0;
    let mut vio = offset;
    let mut last_truth = Pose2::new(walker.x, walker.y, walker.yaw);
    // The camera's floor elevation above the start level's, metres, truth
    // and as the tracker measures it.
    let (mut elevation, mut vio_elevation) = (0.0f64, 0.0f64);
    let mut phase = Phase::Wander(cfg.wander_s);
    let mut changes = 0usize;
    let mut visited = vec![venue.levels[level].id.clone()];
    let mut used = Vec::new();
    for i in 0..sc.frames {
        let t = i as f64 * dt;
        let mut climb = 0.0;
        let (fwd, dyaw) = match &mut phase {
            Phase::Wander(left) => {
                *left -= dt;
                let step = walker.advance(&mut rng, &scenes[level], t, dt);
                if *left <= 0.0 && changes < cfg.level_changes {
                    phase = match plan_trip(venue, &scenes, level, (walker.x, walker.y), &mut rng) {
                        Some(Trip { path, to, kind, id }) => {
                            used.push(id);
                            Phase::Travel {
                                path,
                                next: 0,
                                to,
                                kind,
                            }
                        }
                        // Nowhere to go: wander on.
                        None => Phase::Wander(cfg.wander_s),
                    };
                }
                step
            }
            Phase::Travel {
                path,
                next,
                to,
                kind,
            } => {
                let (step, arrived) = follow(&mut walker, path, next, dt);
                if arrived {
                    let up = venue.levels[*to].ordinal > venue.levels[level].ordinal;
                    let (rate, wait_s, after_s) = match kind {
                        ConnectorKind::Elevator => (1.0, 3.0, 2.0),
                        ConnectorKind::Escalator => (0.3, 0.0, 0.0),
                        ConnectorKind::Stairs => (0.25, 0.0, 0.0),
                        ConnectorKind::Ramp => (0.12, 0.0, 0.0),
                    };
                    phase = Phase::Climb {
                        to: *to,
                        up,
                        done_m: 0.0,
                        rate,
                        wait_s,
                        after_s,
                    };
                }
                step
            }
            Phase::Climb {
                to,
                up,
                done_m,
                rate,
                wait_s,
                after_s,
            } => {
                if *wait_s > 0.0 {
                    *wait_s -= dt;
                } else if *done_m < cfg.level_height_m {
                    let d = (*rate * dt).min(cfg.level_height_m - *done_m);
                    let before = *done_m;
                    *done_m += d;
                    climb = if *up { d } else { -d };
                    // Half-way: the other level's floor is the nearer.
                    if before < cfg.level_height_m / 2.0 && *done_m >= cfg.level_height_m / 2.0 {
                        level = *to;
                        visited.push(venue.levels[level].id.clone());
                        changes += 1;
                    }
                } else if *after_s > 0.0 {
                    *after_s -= dt;
                } else {
                    phase = Phase::Wander(cfg.wander_s);
                }
                // Looking about while riding or climbing.
                let dyaw = 0.4 * (t * 1.3).cos() * dt;
                walker.yaw = f3loc::geometry::wrap_angle(walker.yaw + dyaw);
                (0.0, dyaw)
            }
        };
        path_m += fwd;
        elevation += climb;
        let (x, y, yaw) = (walker.x, walker.y, walker.yaw);
        let pose = hold.pose(x, y, yaw, t);
        let g_noise = [gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)];
        let v_noise = [gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)];
        let exposure = rng.random_range(0.7f32..1.3);
        let gravity = imu_gravity(&pose, sc, g_noise);
        let truth = Pose2::new(x, y, yaw);
        let mv = vio_motion(
            &last_truth.motion_to(&truth),
            sc,
            dt,
            [v_noise[0], v_noise[1]],
        );
        vio = if i == 0 { offset } else { vio.compose(&mv) };
        vio_elevation += climb * sc.vio_scale + sc.vio_noise * dt.sqrt() * v_noise[2];
        last_truth = truth;
        let vio_pose = vio_pose_of(&CameraPose {
            x: vio.x,
            y: vio.y,
            z: vio_elevation + pose.z,
            yaw: vio.yaw,
            ..pose
        });
        let (img, depth, rays) = shoot(&scenes[level], &pose, &k, exposure, i, (dyaw, dt));
        let l = &venue.levels[level];
        let frame = Frame {
            index: 0,
            t,
            image: String::new(),
            gravity,
            vio: vio_pose,
            truth: Some(truth),
            labels: Some(serde_json::json!({
                "depth40": depth,
                "rays": rays,
                "roll": pose.roll,
                "pitch": pose.pitch,
                "level": l.id,
                "level_ordinal": l.ordinal,
                "elevation_m": elevation,
            })),
            depth: None,
        };
        match &sc.depth {
            Some(d) => {
                w.write_with_depth(frame, &img, &d.image(&scenes[level], &pose, &k, i as u64))?
            }
            None => w.write(frame, &img)?,
        }
    }
    w.finish()?;
    Ok(VenueWalkSummary {
        frames: sc.frames,
        render_fps: sc.frames as f64 / t0.elapsed().as_secs_f64(),
        path_m,
        levels: visited,
        connectors: used,
    })
}

/// A free spot with 0.6 m clearance and no furniture on `scene`'s plan.
fn free_spot(scene: &Scene, rng: &mut rand_pcg::Pcg64) -> f3loc::Result<(f64, f64)> {
    let map = scene.floorplan();
    for _ in 0..10_000 {
        let r = rng.random_range(0..map.height());
        let c = rng.random_range(0..map.width());
        let (x, y) = map.cell_center(r, c);
        if map.cell(r, c) == Cell::Free
            && scene.clearance(x, y) > 0.6
            && scene.clear_of_furniture(x, y)
        {
            return Ok((x, y));
        }
    }
    Err(f3loc::Error::invalid(
        "venue",
        "a level has no free spot with 0.6 m clearance",
    ))
}

/// A planned trip: the path (world metres), the level it leads to, the
/// connector's kind and IMDF id.
struct Trip {
    path: Vec<(f64, f64)>,
    to: usize,
    kind: ConnectorKind,
    id: String,
}

/// A trip from `from` on level `level` to a connector the next level up or
/// down shares (a connector of that level contains the arrival point): the
/// path (world metres), the level it leads to, its kind and id. Up or down
/// at random where both exist; the nearest reachable connector first.
fn plan_trip(
    venue: &Venue,
    scenes: &[Scene],
    level: usize,
    from: (f64, f64),
    rng: &mut rand_pcg::Pcg64,
) -> Option<Trip> {
    let here = &venue.levels[level];
    let neighbour = |step: i32| {
        venue
            .levels
            .iter()
            .position(|l| l.ordinal == here.ordinal + step)
    };
    let mut targets: Vec<usize> = [neighbour(1), neighbour(-1)]
        .into_iter()
        .flatten()
        .collect();
    if targets.len() == 2 && rng.random_bool(0.5) {
        targets.swap(0, 1);
    }
    let reach = Reach::from(&scenes[level], from)?;
    for to in targets {
        let mut options: Vec<&Connector> = here.connectors.iter().collect();
        options.sort_by(|a, b| {
            let da = (a.x - from.0).hypot(a.y - from.1);
            let db = (b.x - from.0).hypot(b.y - from.1);
            da.total_cmp(&db)
        });
        for c in options {
            let Some(path) = reach.path_into(c) else {
                continue;
            };
            let &(ex, ey) = path.last()?;
            let shared = venue.levels[to]
                .connectors
                .iter()
                .any(|o| o.category == c.category && o.contains(ex, ey, 0.3));
            // The arrival spot must be free on the other level too.
            let other = scenes[to].floorplan();
            let free = other
                .world_to_cell(ex, ey)
                .is_some_and(|(r, cc)| other.cell(r, cc) == Cell::Free);
            if shared && free {
                return Some(Trip {
                    path,
                    to,
                    kind: c.category,
                    id: c.id.clone(),
                });
            }
        }
    }
    None
}

/// The cells reachable from a point on a scene's plan with 0.3 m clearance
/// and clear of furniture (8-connected breadth-first search), with each
/// cell's predecessor.
struct Reach<'a> {
    map: &'a Floorplan,
    parent: Vec<u32>,
}

const UNSEEN: u32 = u32::MAX;

impl<'a> Reach<'a> {
    fn from(scene: &'a Scene, from: (f64, f64)) -> Option<Reach<'a>> {
        let map = scene.floorplan();
        let (w, h) = (map.width(), map.height());
        let ok = |r: usize, c: usize| {
            let (x, y) = map.cell_center(r, c);
            map.cell(r, c) == Cell::Free
                && scene.clearance(x, y) >= 0.3
                && scene.clear_of_furniture(x, y)
        };
        let (r0, c0) = map.world_to_cell(from.0, from.1)?;
        let mut parent = vec![UNSEEN; w * h];
        let start = r0 * w + c0;
        parent[start] = start as u32;
        let mut queue = VecDeque::from([start]);
        while let Some(k) = queue.pop_front() {
            let (r, c) = ((k / w) as i64, (k % w) as i64);
            for (dr, dc) in [
                (-1, 0),
                (1, 0),
                (0, -1),
                (0, 1),
                (-1, -1),
                (-1, 1),
                (1, -1),
                (1, 1),
            ] {
                let (nr, nc) = (r + dr, c + dc);
                if nr < 0 || nc < 0 || nr >= h as i64 || nc >= w as i64 {
                    continue;
                }
                let n = nr as usize * w + nc as usize;
                if parent[n] == UNSEEN && ok(nr as usize, nc as usize) {
                    parent[n] = k as u32;
                    queue.push_back(n);
                }
            }
        }
        Some(Reach { map, parent })
    }

    /// The path (world metres, every third cell) to the reachable cell inside
    /// `c`'s outline nearest its centre; `None` when none is reachable.
    fn path_into(&self, c: &Connector) -> Option<Vec<(f64, f64)>> {
        let w = self.map.width();
        let goal = (0..self.parent.len())
            .filter(|&k| self.parent[k] != UNSEEN)
            .filter_map(|k| {
                let (x, y) = self.map.cell_center(k / w, k % w);
                c.contains(x, y, 0.0).then(|| (k, (x - c.x).hypot(y - c.y)))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))?
            .0;
        let mut cells = vec![goal];
        let mut k = goal;
        while self.parent[k] as usize != k {
            k = self.parent[k] as usize;
            cells.push(k);
        }
        cells.reverse();
        let last = cells.len() - 1;
        Some(
            cells
                .iter()
                .enumerate()
                .filter(|(i, _)| i % 3 == 0 || *i == last)
                .map(|(_, &k)| self.map.cell_center(k / w, k % w))
                .collect(),
        )
    }
}

/// One frame of `dt` seconds along `path` from waypoint `next`: turn towards
/// a point 0.5 m ahead (2 rad/s at most), walk at 1 m/s when facing it.
/// Returns the forward distance and turn, and whether the walker arrived.
fn follow(
    walker: &mut Walker,
    path: &[(f64, f64)],
    next: &mut usize,
    dt: f64,
) -> ((f64, f64), bool) {
    while *next + 1 < path.len() && (path[*next].0 - walker.x).hypot(path[*next].1 - walker.y) < 0.5
    {
        *next += 1;
    }
    let (tx, ty) = path[*next];
    let d = (tx - walker.x).hypot(ty - walker.y);
    if *next + 1 == path.len() && d < 0.15 {
        return ((0.0, 0.0), true);
    }
    let want = (ty - walker.y).atan2(tx - walker.x);
    let err = f3loc::geometry::wrap_angle(want - walker.yaw);
    let dyaw = err.clamp(-2.0 * dt, 2.0 * dt);
    walker.yaw = f3loc::geometry::wrap_angle(walker.yaw + dyaw);
    let fwd = if err.abs() < 0.8 {
        (1.0 * dt).min(d)
    } else {
        0.0
    };
    walker.x += fwd * walker.yaw.cos();
    walker.y += fwd * walker.yaw.sin();
    ((fwd, dyaw), false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use f3loc::recording::Recording;

    fn test_venue() -> Venue {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/data/imdf/two_levels");
        Venue::from_imdf(
            &dir,
            &f3loc::venue::ImdfOptions::default(),
            &f3loc::MemoryBudget::default(),
        )
        .unwrap()
        .0
    }

    /// A walk through the test venue changes level at a connector half-way
    /// through a level's climb, in the tracker's poses and in the truth.
    #[test]
    fn a_venue_walk_climbs_at_a_connector_and_records_the_level() {
        let venue = test_venue();
        let dir = tempfile::tempdir().unwrap();
        let cfg = VenueWalkConfig {
            sim: SimConfig {
                frames: 1000,
                width: 64,
                height: 48,
                hfov_deg: 90.0,
                vio_scale: 1.0,
                vio_noise: 0.0,
                ..SimConfig::default()
            },
            level_changes: 1,
            wander_s: 1.0,
            start_level: Some(venue.levels[0].id.clone()),
            ..VenueWalkConfig::default()
        };
        let s = record_venue(&venue, &cfg, dir.path()).unwrap();
        assert_eq!(
            s.levels,
            [venue.levels[0].id.clone(), venue.levels[1].id.clone()],
            "{s:?}"
        );
        let rec = Recording::open(dir.path()).unwrap();
        let back = Venue::load(rec.venue_path().unwrap(), &f3loc::MemoryBudget::default()).unwrap();
        assert_eq!(back.levels.len(), 2);
        let frames: Vec<Frame> = rec.frames().unwrap().collect::<f3loc::Result<_>>().unwrap();
        let switch = frames
            .iter()
            .position(|f| f.true_level() == Some(venue.levels[1].id.as_str()))
            .unwrap();
        assert!(frames[..switch]
            .iter()
            .all(|f| f.true_level() == Some(venue.levels[0].id.as_str())));
        assert!(frames[switch..]
            .iter()
            .all(|f| f.true_level() == Some(venue.levels[1].id.as_str())));
        // The tracker climbed half a level by the switch (its world y is up).
        let climbed = frames[switch].vio.p[1] - frames[0].vio.p[1];
        assert!((climbed - 1.75).abs() < 0.3, "{climbed}");
        // At a connector that both levels have.
        let at = frames[switch].truth.unwrap();
        for l in &venue.levels {
            assert!(
                l.connectors.iter().any(|c| c.contains(at.x, at.y, 0.0)),
                "{at:?}"
            );
        }
    }
}
