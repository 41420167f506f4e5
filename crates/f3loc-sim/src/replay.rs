//! Replaying recordings through the localizer, with the paper's metrics.
//!
//! Metrics (F³Loc, Table 3): a sequence *succeeds at X m* when the estimate is
//! within X m of the ground truth at each of its last 10 frames; the RMSE is
//! over those 10 frames; the first fix is the first frame within 1 m.

use std::io::Write;
use std::path::{Path, PathBuf};

use f3loc::error::{Error, Result};
use f3loc::geometry::Pose2;
use f3loc::localizer::{CameraFrame, Localizer, LocalizerConfig, Location, StageTimes, VioDelta};
use f3loc::recording::Recording;
use f3loc::venue_localizer::{LevelPolicy, VenueLocalizer};

/// How to replay.
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// The localizer's configuration (model, filter, keyframes, ...).
    pub config: LocalizerConfig,
    /// Where to write `estimates.csv`, `estimates.jsonl`, `trajectory.png` and
    /// `posterior_<frame>.png`; nothing is written when `None`.
    pub out: Option<PathBuf>,
    /// Frames whose posterior is drawn (keyframes at or after each).
    pub posterior_frames: Vec<u64>,
    /// The floorplan, when not the recording's own.
    pub floorplan: Option<PathBuf>,
    /// The oracle of door experiments: draw the doors that the recording's
    /// ground truth lists as closed (its first frame's `doors_closed` label)
    /// into the floorplan as walls and use the reference likelihood
    /// (`DoorModel::Open`) on it, as a localizer that knew which doors are
    /// shut would. Needs recordings from `f3loc sim` on a plan with a door layer.
    pub oracle_doors: bool,
    /// The ray oracle: feed each frame's ground-truth rays (the simulator's
    /// `rays` label: the true distances to the plan's walls) to
    /// [`Localizer::push_rays`] instead of its image to the networks, with the
    /// tracker's motion reduced to the plane by the frame's gravity: what the
    /// filter does with perfect observations. Needs recordings from `f3loc sim`.
    pub oracle_rays: bool,
    /// Each frame's depth sensor image (its `depth`, [`f3loc::recording::Header::depth`])
    /// to [`Localizer::push_depth`] instead of its photograph to the
    /// networks (no photograph is read, no network loaded; a walk through a
    /// venue through [`VenueLocalizer::push_depth`]). Needs a recording
    /// with depth images.
    pub sensor_depth: bool,
    /// Each frame's photograph together with its depth sensor image to
    /// [`Localizer::push_frame_with_depth`]: the sensor's rays where it sees
    /// a wall, the network's elsewhere (a walk through a venue through
    /// [`VenueLocalizer::push_frame_with_depth`]). Needs a recording with
    /// depth images.
    pub with_depth: bool,
}

/// One frame's result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FrameResult {
    /// The localizer's answer.
    #[serde(flatten)]
    pub location: Location,
    /// The ground truth, when the recording has it.
    pub truth: Option<Pose2>,
    /// Distance between estimate and truth, metres.
    pub error_m: Option<f64>,
    /// Heading error, radians (absolute, wrapped).
    pub heading_error_rad: Option<f64>,
    /// On an observed keyframe: the network's column depths and the rays taken
    /// from them ([`Localizer::last_observation`]); absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub observation: Option<f3loc::KeyframeColumns>,
    /// On a walk through a venue: the true level (IMDF id); the estimate's
    /// is `level`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub level_truth: Option<String>,
    /// On a walk through a venue: how sure the localizer is of the level,
    /// in [0, 1] ([`f3loc::VenueLocation::level_certainty`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub level_certainty: Option<f64>,
}

/// The summary of one recording (the JSON object `f3loc replay --json` ends with).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct ReplaySummary {
    /// The recording's directory.
    pub recording: String,
    /// Frames replayed.
    pub frames: u64,
    /// Keyframes (network and measurement update ran).
    pub keyframes: u64,
    /// Keyframes whose depth came from the fused mono + multi-view observation.
    pub fused_keyframes: u64,
    /// Within 0.5 m at each of the last 10 frames (null without ground truth).
    pub success_05m: Option<bool>,
    /// Within 1 m at each of the last 10 frames.
    pub success_1m: Option<bool>,
    /// RMSE of the position over the last 10 frames, metres.
    pub rmse_last10_m: Option<f64>,
    /// The last frame's estimate within 1 m of the ground truth.
    #[serde(default)]
    pub success_last_frame_1m: Option<bool>,
    /// The last frame's heading error, degrees (absolute, wrapped).
    #[serde(default)]
    pub heading_error_last_frame_deg: Option<f64>,
    /// First frame within 1 m (null if never).
    pub first_fix_frame: Option<u64>,
    /// Mean time per keyframe, all stages, milliseconds.
    pub ms_per_keyframe: f64,
    /// Mean time per frame between keyframes, milliseconds.
    pub ms_per_frame_between_keyframes: f64,
    /// Mean stage times over keyframes, milliseconds.
    pub stages_ms: StageTimes,
    /// The final state.
    pub final_state: String,
    /// On a walk through a venue: the fraction of the frames from the first
    /// fix on (`first_fix_frame`) whose estimated level is the true one
    /// (null for one plan, or without a fix).
    #[serde(default)]
    pub right_level_fraction: Option<f64>,
    /// On a walk through a venue: the frames from the first fix on, the
    /// denominator of `right_level_fraction`.
    #[serde(default)]
    pub level_frames: Option<u64>,
}

/// The floorplan to replay `rec` (at `dir`) on: the options' if given, else
/// the recording's own.
fn floorplan_of(dir: &Path, rec: &Recording, options: &ReplayOptions) -> Result<PathBuf> {
    match (&options.floorplan, rec.floorplan_path()) {
        (Some(p), _) => Ok(p.clone()),
        (None, Some(p)) => Ok(p),
        (None, None) => Err(Error::Recording {
            path: dir.to_path_buf(),
            frame: None,
            message: "names no floorplan; pass one".into(),
        }),
    }
}

/// `map` as it was when `rec` was recorded: the doors its ground truth lists
/// as closed at its first frame (the `doors_closed` label of `f3loc sim`;
/// none when the label is absent) drawn in as walls. Errors name the
/// recording: a plan without a door layer, a recording without frames or
/// labels, a listed door the plan does not have.
pub fn floorplan_as_recorded(map: &f3loc::Floorplan, rec: &Recording) -> Result<f3loc::Floorplan> {
    let bad = |message: String| Error::Recording {
        path: rec.dir().to_path_buf(),
        frame: Some(0),
        message,
    };
    if map.door_count() == 0 {
        return Err(bad("the floorplan has no door layer".into()));
    }
    let first = rec
        .frames()?
        .next()
        .ok_or_else(|| bad("has no frames".into()))??;
    let closed: Vec<usize> = match first.labels.as_ref().map(|l| l.get("doors_closed")) {
        // Recordings without closed doors carry no list.
        Some(None) => Vec::new(),
        Some(Some(serde_json::Value::Array(ids))) => ids
            .iter()
            .map(|d| {
                d.as_u64()
                    .map(|d| d as usize)
                    .filter(|d| *d < map.door_count())
                    .ok_or_else(|| bad(format!("doors_closed: {d} is not a door of the plan")))
            })
            .collect::<Result<_>>()?,
        _ => return Err(bad("no doors_closed ground truth in its labels".into())),
    };
    Ok(map.with_doors_closed(|d| closed.contains(&d)))
}

/// The localizer a replay of `rec` (at `dir`) runs: on its floorplan, or with
/// `options.oracle_doors` on [`floorplan_as_recorded`] with the reference
/// likelihood.
fn localizer_for(dir: &Path, rec: &Recording, options: &ReplayOptions) -> Result<Localizer> {
    let map_path = floorplan_of(dir, rec, options)?;
    let mut config = options.config.clone();
    // The ray oracle and the depth sensor need no network.
    config.scans_only |= options.oracle_rays || options.sensor_depth;
    if !options.oracle_doors {
        return Localizer::from_map_file(&map_path, config);
    }
    let map = f3loc::Floorplan::from_yaml(&map_path, &config.floorplan_budget())?;
    config.filter.doors = f3loc::DoorModel::Open;
    Localizer::new(
        std::sync::Arc::new(floorplan_as_recorded(&map, rec)?),
        config,
    )
}

/// What a replay runs: one plan's localizer, or a venue's over its levels
/// (a recording whose header names a venue), started without a level hint.
enum Target {
    One(Box<Localizer>),
    Venue(Box<VenueLocalizer>),
}

impl Target {
    fn for_recording(dir: &Path, rec: &Recording, options: &ReplayOptions) -> Result<Target> {
        let Some(venue) = rec.venue_path().filter(|_| options.floorplan.is_none()) else {
            return localizer_for(dir, rec, options).map(|l| Target::One(Box::new(l)));
        };
        if options.oracle_doors {
            return Err(Error::invalid(
                "oracle_doors",
                "not for a walk through a venue (its doors stay open)",
            ));
        }
        let mut config = options.config.clone();
        config.scans_only |= options.oracle_rays || options.sensor_depth;
        let venue = f3loc::Venue::load(&venue, &config.floorplan_budget())?;
        VenueLocalizer::new(&venue, config, LevelPolicy::default(), None)
            .map(|v| Target::Venue(Box::new(v)))
    }

    /// The localizer of the plan (the active level's).
    fn localizer(&self) -> &Localizer {
        match self {
            Target::One(l) => l,
            Target::Venue(v) => v.active(),
        }
    }
}

/// Replays `recording` through a new localizer, calling `each` per frame. A
/// recording through a venue's levels (`f3loc sim --venue`) runs through a
/// [`VenueLocalizer`] without a level hint; on a floor too large for one
/// dense belief ([`f3loc::large_floor::is_large`]) the localizer runs coarse
/// to fine (the posterior pictures are its coarse belief's).
pub fn replay(
    recording: impl AsRef<Path>,
    options: &ReplayOptions,
    mut each: impl FnMut(&FrameResult),
) -> Result<(ReplaySummary, Vec<FrameResult>)> {
    let dir = recording.as_ref();
    let rec = Recording::open(dir)?;
    let target = Target::for_recording(dir, &rec, options)?;
    let map = target.localizer().floorplan();
    let mut results: Vec<FrameResult> = Vec::new();
    let mut between_ms = (0.0, 0u64);
    let mut pending_posteriors: Vec<u64> = options.posterior_frames.clone();
    pending_posteriors.sort_unstable();
    if let Some(out) = &options.out {
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    }
    let mut prev = None;
    for f in rec.frames()? {
        let f = f?;
        let (l, took_ms, level_certainty) = push_recorded(&target, &rec, dir, &f, prev, options)?;
        let loc = target.localizer();
        prev = Some((f.vio, f.gravity));
        if !l.keyframe {
            between_ms.0 += took_ms;
            between_ms.1 += 1;
        }
        if l.keyframe {
            if let (Some(out), Some(&next)) = (&options.out, pending_posteriors.first()) {
                if l.frame >= next {
                    pending_posteriors.remove(0);
                    let (g, xy) = loc.posterior_xy();
                    let pic = crate::picture::posterior(&map, &g, &xy, Some(&l.pose), 4);
                    let p = out.join(format!("posterior_{:04}.png", l.frame));
                    pic.save(&p)
                        .map_err(|e| Error::invalid("out", format!("{}: {e}", p.display())))?;
                }
            }
        }
        let error_m = f.truth.map(|t| t.distance(&l.pose));
        let heading_error_rad = f
            .truth
            .map(|t| f3loc::geometry::wrap_angle(t.yaw - l.pose.yaw).abs());
        let mut seen = f3loc::KeyframeColumns::default();
        let observation = (l.keyframe
            && !options.oracle_rays
            && loc.last_observation(&mut seen)
            && seen.frame == l.frame)
            .then_some(seen);
        let r = FrameResult {
            location: l,
            truth: f.truth,
            error_m,
            heading_error_rad,
            observation,
            level_truth: f.true_level().map(String::from),
            level_certainty,
        };
        each(&r);
        results.push(r);
    }
    let summary = summarise(dir, &results, between_ms);
    if let Some(out) = &options.out {
        write_outputs(out, &map, &results)?;
    }
    Ok((summary, results))
}

/// Feeds recorded frame `f` (of `rec`, at `dir`) to `loc`: its image, or with
/// the ray oracle its true rays, with the tracker's motion since the previous
/// frame (`prev`: that frame's VIO pose and gravity; `None` on the first).
/// Returns the location, the milliseconds the push took (reading the image
/// excluded) and, on a venue, the level certainty.
fn push_recorded(
    target: &Target,
    rec: &Recording,
    dir: &Path,
    f: &f3loc::recording::Frame,
    prev: Option<(f3loc::recording::VioPose, [f64; 3])>,
    options: &ReplayOptions,
) -> Result<(Location, f64, Option<f64>)> {
    let at_frame = |message: String| Error::Recording {
        path: dir.to_path_buf(),
        frame: Some(f.index),
        message,
    };
    let delta = match &prev {
        Some((p, _)) => VioDelta::between(p, &f.vio),
        None => VioDelta::IDENTITY,
    };
    if options.oracle_rays {
        let rays = f.true_rays().ok_or_else(|| {
            at_frame("no `rays` label (the ray oracle needs a recording from `f3loc sim`)".into())
        })?;
        let motion = match prev {
            Some((_, g)) => delta
                .planar(g)
                .ok_or_else(|| at_frame("the previous camera looked straight up or down".into()))?,
            None => f3loc::geometry::Motion2::new(0.0, 0.0, 0.0),
        };
        let t0 = std::time::Instant::now();
        let l = match target {
            Target::One(loc) => loc.push_rays(f.t, &rays, &motion).map(|l| (l, None)),
            Target::Venue(v) => {
                let climb = prev.map(|(_, g)| delta.climb_m(g)).unwrap_or(0.0);
                v.push_rays(f.t, &rays, &motion, climb)
                    .map(|l| (l.location, Some(l.level_certainty)))
            }
        };
        let took = t0.elapsed().as_secs_f64() * 1e3;
        return l
            .map(|(l, c)| (l, took, c))
            .map_err(|e| at_frame(e.to_string()));
    }
    let depth = if options.sensor_depth || options.with_depth {
        let flag = if options.sensor_depth {
            "--sensor-depth"
        } else {
            "--with-depth"
        };
        let depth = rec.load_depth(f)?.ok_or_else(|| {
            at_frame(format!(
                "no depth image (`{flag}` needs a recording with a depth sensor's images)"
            ))
        })?;
        let stream = rec
            .header()
            .depth
            .ok_or_else(|| at_frame("no depth stream".into()))?;
        Some((depth, stream.camera))
    } else {
        None
    };
    let depth_frame = match &depth {
        Some((image, camera)) => Some(f3loc::DepthFrame {
            timestamp_s: f.t,
            depth: image.view()?,
            camera: *camera,
            gravity: f.gravity,
            camera_height_m: None,
        }),
        None => None,
    };
    if let (true, Some(d)) = (options.sensor_depth, &depth_frame) {
        let t0 = std::time::Instant::now();
        let l = match target {
            Target::One(loc) => loc.push_depth(d, &delta).map(|l| (l, None)),
            Target::Venue(v) => v
                .push_depth(d, &delta)
                .map(|l| (l.location, Some(l.level_certainty))),
        };
        let took = t0.elapsed().as_secs_f64() * 1e3;
        return l
            .map(|(l, c)| (l, took, c))
            .map_err(|e| at_frame(e.to_string()));
    }
    let img = rec.load_image(f)?;
    let frame = CameraFrame {
        timestamp_s: f.t,
        image: img.view()?,
        camera: rec.header().camera,
        gravity: f.gravity,
    };
    let t0 = std::time::Instant::now();
    if let Some(d) = &depth_frame {
        let l = match target {
            Target::One(loc) => loc
                .push_frame_with_depth(&frame, d, &delta)
                .map(|l| (l, None)),
            Target::Venue(v) => v
                .push_frame_with_depth(&frame, d, &delta)
                .map(|l| (l.location, Some(l.level_certainty))),
        };
        let took = t0.elapsed().as_secs_f64() * 1e3;
        return l
            .map(|(l, c)| (l, took, c))
            .map_err(|e| at_frame(e.to_string()));
    }
    let l = match target {
        Target::One(loc) => loc.push_frame(&frame, &delta).map(|l| (l, None)),
        Target::Venue(v) => v
            .push_frame(&frame, &delta)
            .map(|l| (l.location, Some(l.level_certainty))),
    };
    let took = t0.elapsed().as_secs_f64() * 1e3;
    l.map(|(l, c)| (l, took, c))
        .map_err(|e| at_frame(e.to_string()))
}

fn summarise(dir: &Path, results: &[FrameResult], between_ms: (f64, u64)) -> ReplaySummary {
    let n = results.len();
    let keys: Vec<&FrameResult> = results.iter().filter(|r| r.location.keyframe).collect();
    let mut stages = StageTimes::default();
    for k in &keys {
        let t = &k.location.times;
        stages.align_ms += t.align_ms;
        stages.inference_ms += t.inference_ms;
        stages.multi_view_ms += t.multi_view_ms;
        stages.likelihood_ms += t.likelihood_ms;
        stages.transition_ms += t.transition_ms;
        stages.estimate_ms += t.estimate_ms;
    }
    let nk = keys.len().max(1) as f64;
    stages.align_ms /= nk;
    stages.inference_ms /= nk;
    stages.multi_view_ms /= nk;
    stages.likelihood_ms /= nk;
    stages.transition_ms /= nk;
    stages.estimate_ms /= nk;
    let per_key = stages.align_ms
        + stages.inference_ms
        + stages.likelihood_ms
        + stages.transition_ms
        + stages.estimate_ms;
    let errs: Option<Vec<f64>> = results.iter().map(|r| r.error_m).collect();
    let (s05, s1, rmse, first) = match errs {
        Some(e) if !e.is_empty() => {
            let last = &e[e.len().saturating_sub(10)..];
            let rmse = (last.iter().map(|v| v * v).sum::<f64>() / last.len() as f64).sqrt();
            (
                Some(last.iter().all(|&v| v <= 0.5)),
                Some(last.iter().all(|&v| v <= 1.0)),
                Some(rmse),
                e.iter()
                    .position(|&v| v <= 1.0)
                    .map(|i| results[i].location.frame),
            )
        }
        _ => (None, None, None, None),
    };
    let last = results.last();
    // On a venue: the frames from the first fix on, and those on the right level.
    let on_venue = results.iter().any(|r| r.level_truth.is_some());
    let level_frames: Option<Vec<&FrameResult>> = (on_venue)
        .then(|| first.map(|f| results.iter().filter(|r| r.location.frame >= f).collect()))
        .flatten();
    let right_level_fraction = level_frames.as_ref().map(|v| {
        v.iter()
            .filter(|r| r.level_truth.is_some() && r.level_truth == r.location.level)
            .count() as f64
            / v.len().max(1) as f64
    });
    ReplaySummary {
        recording: dir.display().to_string(),
        frames: n as u64,
        keyframes: keys.len() as u64,
        fused_keyframes: keys.iter().filter(|k| k.location.fused).count() as u64,
        success_05m: s05,
        success_1m: s1,
        rmse_last10_m: rmse,
        success_last_frame_1m: last.and_then(|r| r.error_m).map(|e| e <= 1.0),
        heading_error_last_frame_deg: last.and_then(|r| r.heading_error_rad).map(f64::to_degrees),
        first_fix_frame: first,
        ms_per_keyframe: per_key,
        ms_per_frame_between_keyframes: if between_ms.1 > 0 {
            between_ms.0 / between_ms.1 as f64
        } else {
            0.0
        },
        stages_ms: stages,
        final_state: results
            .last()
            .map(|r| {
                serde_json::to_value(r.location.state)
                    .ok()
                    .and_then(|v| v["state"].as_str().map(String::from))
                    .unwrap_or_default()
            })
            .unwrap_or_default(),
        right_level_fraction,
        level_frames: level_frames.map(|v| v.len() as u64),
    }
}

fn write_outputs(
    out: &Path,
    map: &f3loc::floorplan::Floorplan,
    results: &[FrameResult],
) -> Result<()> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |e: std::io::Error| Error::io(p.clone(), e)
    };
    let csv = out.join("estimates.csv");
    let mut w = std::io::BufWriter::new(std::fs::File::create(&csv).map_err(io(&csv))?);
    writeln!(w, "frame,t,keyframe,x,y,yaw,horizontal_accuracy_m,heading_accuracy_rad,state,truth_x,truth_y,truth_yaw,error_m").map_err(io(&csv))?;
    for r in results {
        let l = &r.location;
        let state = serde_json::to_value(l.state)
            .ok()
            .and_then(|v| v["state"].as_str().map(String::from))
            .unwrap_or_default();
        let t = |f: fn(&Pose2) -> f64| {
            r.truth
                .as_ref()
                .map(|p| format!("{:.4}", f(p)))
                .unwrap_or_default()
        };
        writeln!(
            w,
            "{},{:.4},{},{:.4},{:.4},{:.4},{:.4},{:.4},{},{},{},{},{}",
            l.frame,
            l.timestamp_s,
            l.keyframe,
            l.pose.x,
            l.pose.y,
            l.pose.yaw,
            l.horizontal_accuracy_m,
            l.heading_accuracy_rad,
            state,
            t(|p| p.x),
            t(|p| p.y),
            t(|p| p.yaw),
            r.error_m.map(|e| format!("{e:.4}")).unwrap_or_default()
        )
        .map_err(io(&csv))?;
    }
    w.flush().map_err(io(&csv))?;
    let jl = out.join("estimates.jsonl");
    let mut w = std::io::BufWriter::new(std::fs::File::create(&jl).map_err(io(&jl))?);
    for r in results {
        serde_json::to_writer(&mut w, r).map_err(|e| Error::io(&jl, e.into()))?;
        writeln!(w).map_err(io(&jl))?;
    }
    w.flush().map_err(io(&jl))?;
    let truth: Vec<Pose2> = results.iter().filter_map(|r| r.truth).collect();
    let est: Vec<Pose2> = results.iter().map(|r| r.location.pose).collect();
    let pic = crate::picture::trajectory(map, &truth, &est, 4);
    let p = out.join("trajectory.png");
    pic.save(&p)
        .map_err(|e| Error::invalid("out", format!("{}: {e}", p.display())))?;
    Ok(())
}

/// The aggregate over many recordings (the JSON object `f3loc eval --json`
/// ends with), as the paper's Table 3.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct EvalSummary {
    /// Recordings evaluated.
    pub recordings: usize,
    /// Fraction succeeding at 1 m.
    pub success_1m_rate: f64,
    /// Fraction succeeding at 0.5 m.
    pub success_05m_rate: f64,
    /// RMSE (last 10 frames, pooled) over the recordings succeeding at 1 m, metres.
    pub rmse_succeeded_m: Option<f64>,
    /// RMSE (last 10 frames, pooled) over all recordings, metres.
    pub rmse_all_m: f64,
    /// Mean time per keyframe, milliseconds.
    pub ms_per_keyframe: f64,
    /// Over walks through venues: the fraction of frames from each one's
    /// first fix on whose estimated level is the true one (pooled over
    /// frames; null without such walks, or none with a fix).
    #[serde(default)]
    pub right_level_fraction: Option<f64>,
    /// Walks through venues that had a first fix (those
    /// `right_level_fraction` pools).
    #[serde(default)]
    pub venue_walks_fixed: usize,
}

/// Aggregates per-recording summaries (those with ground truth).
pub fn aggregate(summaries: &[ReplaySummary]) -> EvalSummary {
    let with: Vec<&ReplaySummary> = summaries
        .iter()
        .filter(|s| s.success_1m.is_some())
        .collect();
    let n = with.len().max(1) as f64;
    let rate = |f: fn(&ReplaySummary) -> Option<bool>| {
        with.iter().filter(|s| f(s) == Some(true)).count() as f64 / n
    };
    let pooled = |it: &mut dyn Iterator<Item = &&ReplaySummary>| {
        let v: Vec<f64> = it.filter_map(|s| s.rmse_last10_m).collect();
        if v.is_empty() {
            None
        } else {
            Some((v.iter().map(|r| r * r).sum::<f64>() / v.len() as f64).sqrt())
        }
    };
    EvalSummary {
        recordings: with.len(),
        success_1m_rate: rate(|s| s.success_1m),
        success_05m_rate: rate(|s| s.success_05m),
        rmse_succeeded_m: pooled(&mut with.iter().filter(|s| s.success_1m == Some(true))),
        rmse_all_m: pooled(&mut with.iter()).unwrap_or(f64::NAN),
        ms_per_keyframe: with.iter().map(|s| s.ms_per_keyframe).sum::<f64>() / n,
        right_level_fraction: {
            let (right, all) = with
                .iter()
                .filter_map(|s| Some((s.right_level_fraction?, s.level_frames?)))
                .fold((0.0, 0u64), |(r, a), (f, n)| (r + f * n as f64, a + n));
            (all > 0).then(|| right / all as f64)
        },
        venue_walks_fixed: with.iter().filter(|s| s.level_frames.is_some()).count(),
    }
}

/// The recordings under `dirs`: each directory that holds a `session.json`,
/// found recursively, in sorted order.
pub fn find_recordings(dirs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    fn walk(d: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
        if d.join("session.json").is_file() {
            out.push(d.to_path_buf());
            return Ok(());
        }
        let mut entries: Vec<PathBuf> = std::fs::read_dir(d)
            .map_err(|e| Error::io(d, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_dir())
            .collect();
        entries.sort();
        for e in entries {
            walk(&e, out)?;
        }
        Ok(())
    }
    for d in dirs {
        walk(d, &mut out)?;
    }
    Ok(out)
}

/// Single-frame localization over many recordings, as the paper's Table 1:
/// each evaluated frame is localized from a uniform belief with its own
/// observation only (the localizer is reset before it), and the estimate is
/// compared with the ground truth. The `recall_*` figures are those of the
/// localizer's pose ([`Location::pose`], refined around the most likely
/// voxel); the `argmax_recall_*` figures those of the most likely voxel
/// itself, as the paper takes its estimate (like for like with its tables).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct SingleFrameSummary {
    /// Frames evaluated.
    pub frames: u64,
    /// Fraction within 0.1 m.
    pub recall_01m: f64,
    /// Fraction within 0.5 m.
    pub recall_05m: f64,
    /// Fraction within 1 m.
    pub recall_1m: f64,
    /// Fraction within 1 m and 30° of heading.
    pub recall_1m_30deg: f64,
    /// The argmax voxel within 0.1 m.
    #[serde(default)]
    pub argmax_recall_01m: f64,
    /// The argmax voxel within 0.5 m.
    #[serde(default)]
    pub argmax_recall_05m: f64,
    /// The argmax voxel within 1 m.
    #[serde(default)]
    pub argmax_recall_1m: f64,
    /// The argmax voxel within 1 m and 30°.
    #[serde(default)]
    pub argmax_recall_1m_30deg: f64,
    /// Mean time per frame (alignment, network, one update from uniform), ms.
    pub ms_per_frame: f64,
}

/// Counts of frames within 0.1, 0.5, 1 m and 1 m 30° of the truth.
#[derive(Default, Clone, Copy)]
struct Recalls([u64; 4]);

impl Recalls {
    fn add(&mut self, p: &Pose2, truth: &Pose2) {
        let e = (p.x - truth.x).hypot(p.y - truth.y);
        let h = f3loc::geometry::wrap_angle(p.yaw - truth.yaw).abs();
        for (k, ok) in [
            e <= 0.1,
            e <= 0.5,
            e <= 1.0,
            e <= 1.0 && h <= 30f64.to_radians(),
        ]
        .into_iter()
        .enumerate()
        {
            self.0[k] += ok as u64;
        }
    }

    fn fractions(&self, n: u64) -> [f64; 4] {
        self.0
            .map(|k| if n > 0 { k as f64 / n as f64 } else { 0.0 })
    }
}

/// Runs the single-frame evaluation on every `every`-th frame of `recordings`
/// (which need ground truth).
pub fn single_frame(
    recordings: &[PathBuf],
    options: &ReplayOptions,
    every: usize,
) -> Result<SingleFrameSummary> {
    let every = every.max(1);
    let (mut n, mut refined, mut argmax) = (0u64, Recalls::default(), Recalls::default());
    let mut ms = 0.0;
    for dir in recordings {
        let rec = Recording::open(dir)?;
        if rec.venue_path().is_some() && options.floorplan.is_none() {
            return Err(Error::Recording {
                path: dir.clone(),
                frame: None,
                message: "walks through a venue's levels have no single-frame evaluation (it takes one plan): replay or eval it without --single-frame".into(),
            });
        }
        let target = Target::One(Box::new(localizer_for(dir, &rec, options)?));
        let loc = target.localizer();
        let mut prev = None;
        for f in rec.frames()? {
            let f = f?;
            // Every frame goes through the localizer (so the multi-view model
            // has its previous keyframes); the belief restarts from uniform
            // before each evaluated one.
            let evaluated = f.index % every as u64 == 0 && f.truth.is_some();
            if evaluated {
                loc.relocalize();
            }
            let (l, took_ms, _) = push_recorded(&target, &rec, dir, &f, prev, options)?;
            prev = Some((f.vio, f.gravity));
            let Some(truth) = f.truth.filter(|_| evaluated) else {
                continue;
            };
            ms += took_ms;
            n += 1;
            refined.add(&l.pose, &truth);
            argmax.add(&l.argmax_pose, &truth);
        }
    }
    let [recall_01m, recall_05m, recall_1m, recall_1m_30deg] = refined.fractions(n);
    let [argmax_recall_01m, argmax_recall_05m, argmax_recall_1m, argmax_recall_1m_30deg] =
        argmax.fractions(n);
    Ok(SingleFrameSummary {
        frames: n,
        recall_01m,
        recall_05m,
        recall_1m,
        recall_1m_30deg,
        argmax_recall_01m,
        argmax_recall_05m,
        argmax_recall_1m,
        argmax_recall_1m_30deg,
        ms_per_frame: if n > 0 { ms / n as f64 } else { 0.0 },
    })
}
