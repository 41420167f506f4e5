//! The `f3loc` command-line tool. `main` is `run(parse())`: argument checks here,
//! the work in the library.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use f3loc::{Convention, Desdf, DesdfParams, Floorplan, MemoryBudget};

mod bench;

#[derive(Parser)]
#[command(
    name = "f3loc",
    version,
    about = "Floorplan localization from a camera (F3Loc)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build the directional distance field (DESDF) of a floorplan.
    Desdf {
        /// A map_server YAML, or a PNG with --resolution.
        map: PathBuf,
        /// Output: `.npy` writes (H, W, O) float32 metres; any other name the cache format.
        #[arg(long)]
        out: PathBuf,
        /// Metres per pixel, for a bare PNG.
        #[arg(long)]
        resolution: Option<f64>,
        /// Orientation bins over 360°.
        #[arg(long, default_value_t = 36)]
        orientations: usize,
        /// Maximum range, metres.
        #[arg(long = "max-range", default_value_t = 10.0)]
        max_range: f64,
        /// Grid cell size, metres (rounded to a multiple of the map's resolution).
        #[arg(long = "cell-size", default_value_t = 0.1)]
        cell_size: f64,
        /// `reference` (the reference implementation's arrays) or `centre`.
        #[arg(long, default_value = "centre")]
        convention: Convention,
        /// Memory budget, MB.
        #[arg(long = "memory-budget-mb", default_value_t = 1024.0)]
        memory_budget_mb: f64,
    },
    /// Render a synthetic phone recording of a walk through a floorplan.
    Sim {
        /// A map_server YAML, or a PNG with --resolution.
        #[arg(long, required_unless_present = "venue", conflicts_with = "venue")]
        map: Option<PathBuf>,
        /// Walk through a venue's levels instead of one plan: its
        /// `venue.yaml` (from `f3loc import-imdf`), changing level at its
        /// stairs, elevators, escalators and ramps (doors stay open).
        #[arg(long)]
        venue: Option<PathBuf>,
        /// With --venue: how many times the walk changes level.
        #[arg(long = "level-changes", default_value_t = 2, requires = "venue")]
        level_changes: usize,
        /// With --venue: seconds of wandering on a level before walking to a connector.
        #[arg(long = "wander-s", default_value_t = 12.0, requires = "venue")]
        wander_s: f64,
        /// With --venue: the IMDF id of the level to start on (default: chosen by the seed).
        #[arg(long = "start-level", requires = "venue")]
        start_level: Option<String>,
        /// Metres per pixel, for a bare PNG.
        #[arg(long)]
        resolution: Option<f64>,
        /// Seed: the same seed gives the same recording.
        #[arg(long)]
        seed: u64,
        /// Number of frames.
        #[arg(long, default_value_t = 100)]
        frames: usize,
        /// Output directory (the recording).
        #[arg(long)]
        out: PathBuf,
        /// Horizontal field of view, degrees.
        #[arg(long, default_value_t = 106.260_204_708_311_96)]
        fov: f64,
        /// Largest roll and pitch wobble, degrees (0–20).
        #[arg(long = "roll-pitch", default_value_t = 10.0)]
        roll_pitch: f64,
        /// Frames per second.
        #[arg(long, default_value_t = 15.0)]
        fps: f64,
        /// Image size, WIDTHxHEIGHT pixels.
        #[arg(long = "image-size", default_value = "640x480")]
        image_size: String,
        /// Fraction of the floorplan's doors (its door layer) closed at the start, 0–1.
        #[arg(long = "doors-closed", default_value_t = 0.0)]
        doors_closed: f64,
        /// Doors opening or closing per minute during the walk.
        #[arg(long = "door-changes-per-min", default_value_t = 0.0)]
        door_changes_per_min: f64,
        /// Walk as if every door were open and keep the doors the walk passes
        /// open: --doors-closed is then the share of the other doors, and the
        /// walk is the same as with every door open.
        #[arg(long = "keep-path-doors-open")]
        keep_path_doors_open: bool,
        /// `random`: a phone-like camera (field of view and aspect ratio) chosen
        /// by the seed, overriding --fov and --image-size.
        #[arg(long)]
        camera: Option<String>,
        /// How surfaces are lit and textured: `classic` (the simulator's fixed
        /// light fall-off and texture scales) or `random` (drawn per recording
        /// from the seed, so that no shading or texture statistic predicts
        /// depth: for training data).
        #[arg(long, default_value = "classic")]
        look: String,
        /// Also write a depth sensor's images (an iPhone LiDAR's: the
        /// camera's view this many pixels along its longer side, 1 % noise,
        /// 2 % missing, nothing beyond --depth-range), for `--sensor-depth`.
        #[arg(long = "depth-width")]
        depth_width: Option<u32>,
        /// The simulated depth sensor's reach, metres.
        #[arg(long = "depth-range", default_value_t = 5.0, requires = "depth_width")]
        depth_range: f64,
    },
    /// Generate a procedural floorplan (rooms, corridors, doors, halls, L-shapes)

    /// as a map_server YAML + PNG.
    SimMap {
        /// Seed: the same seed gives the same floorplan.
        #[arg(long)]
        seed: u64,
        /// Size in metres, WIDTHxHEIGHT (e.g. 20x15).
        #[arg(long, default_value = "20x15")]
        size: String,
        /// Output directory (map.yaml and map.png are written there).
        #[arg(long)]
        out: PathBuf,
        /// Metres per pixel.
        #[arg(long, default_value_t = 0.1)]
        resolution: f64,
    },
    /// Import an IMDF archive (a directory of .geojson files or the .zip):
    /// one map_server floorplan per level (walls from unit outlines, openings
    /// as the door layer, placed on Earth) and DIR/venue.yaml; prints a JSON
    /// report.
    ImportImdf {
        /// The IMDF archive: a directory of `*.geojson` or the `.zip`.
        imdf: PathBuf,
        /// Output directory (created).
        #[arg(long)]
        out: PathBuf,
        /// Metres per cell.
        #[arg(long, default_value_t = 0.1)]
        resolution: f64,
        /// Thickness of the walls drawn along unit outlines, metres.
        #[arg(long, default_value_t = 0.2)]
        wall_thickness: f64,
        /// Fail on a malformed unit or opening (default: skip it, and list it
        /// in the report's `problems`).
        #[arg(long)]
        strict: bool,
    },
    /// Run a recording through the localizer: per-frame estimates, the paper's
    /// metrics when the recording has ground truth, time per stage.
    Replay {
        /// The recording's directory.
        recording: PathBuf,
        #[command(flatten)]
        localizer: LocalizerArgs,
        #[command(flatten)]
        replay: ReplayArgs,
        /// Write estimates.csv, estimates.jsonl, trajectory.png and posterior pictures here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Draw the posterior at these frames (comma-separated).
        #[arg(long, value_delimiter = ',')]
        posterior: Vec<u64>,
        /// End with one JSON object on its own line (and print frames as JSON lines).
        #[arg(long)]
        json: bool,
    },
    /// Evaluate many recordings (directories, searched recursively) as the paper's Table 3.
    Eval {
        /// Recordings, or directories holding recordings.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        #[command(flatten)]
        localizer: LocalizerArgs,
        #[command(flatten)]
        replay: ReplayArgs,
        /// End with one JSON object on its own line (and print one per recording).
        #[arg(long)]
        json: bool,
        /// Single-frame localization instead (the paper's Table 1): each frame
        /// from a uniform belief; recall at 0.1, 0.5, 1 m and 1 m 30°, of the
        /// refined pose and of the argmax voxel (the paper's estimate).
        #[arg(long = "single-frame")]
        single_frame: bool,
        /// With --single-frame: evaluate every N-th frame.
        #[arg(long, default_value_t = 1)]
        every: usize,
    },
    /// Run the observation model on one photograph: its column depths and
    /// rays as JSON, and a picture of the floor line they imply over the
    /// gravity-aligned image the network was given.
    Observe {
        /// The image (PNG or JPEG).
        image: PathBuf,
        /// Focal length along x, pixels (of this image's size).
        #[arg(long)]
        fx: f64,
        /// Focal length along y, pixels (default: fx).
        #[arg(long)]
        fy: Option<f64>,
        /// Principal point x, pixels (default: the image's centre).
        #[arg(long)]
        cx: Option<f64>,
        /// Principal point y, pixels (default: the image's centre).
        #[arg(long)]
        cy: Option<f64>,
        /// Gravity in the camera frame (x right, y down, z forward), any
        /// magnitude, as X,Y,Z (default: a level camera, 0,9.81,0).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        gravity: Option<Vec<f64>>,
        /// The camera's height above the floor for the picture's floor line, metres.
        #[arg(long = "camera-height", default_value_t = 1.5)]
        camera_height: f64,
        /// Write the picture here (PNG).
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        localizer: LocalizerArgs,
    },
    /// Print the localizer's whole default configuration as JSON: the file
    /// `--config` (and the C ABI's f3loc_localizer_create_from_file) takes.
    /// Any subset of it, at any level, may be given; the rest keeps these values.
    DefaultConfig,
    /// Localize the bundled recording on its bundled floorplan with the default
    /// models, printing the estimates as they converge and writing pictures.
    Demo {
        /// Where the pictures and estimates go.
        #[arg(long, default_value = "target/demo")]
        out: PathBuf,
    },
    /// Measure the DESDF build and one filter step (median time, peak memory).
    Bench {
        /// A map_server YAML, or a PNG with --resolution.
        #[arg(long)]
        map: PathBuf,
        /// Metres per pixel, for a bare PNG.
        #[arg(long)]
        resolution: Option<f64>,
        /// Print one JSON object per line and figure.
        #[arg(long)]
        json: bool,
        /// Timed DESDF builds per thread count.
        #[arg(long = "desdf-runs", default_value_t = 3)]
        desdf_runs: usize,
        /// Timed filter steps per figure.
        #[arg(long = "step-runs", default_value_t = 15)]
        step_runs: usize,
        /// The likelihood's door model, for a map with a door layer (see `replay --doors`).
        #[arg(long)]
        doors: Option<String>,
    },
}

/// Parses `WIDTHxHEIGHT` for the flag `flag`.
fn parse_size<T: std::str::FromStr>(flag: &str, s: &str, unit: &str) -> Result<(T, T), String> {
    s.split_once(['x', 'X'])
        .and_then(|(a, b)| Some((a.trim().parse().ok()?, b.trim().parse().ok()?)))
        .ok_or_else(|| format!("{flag}: `{s}` is not WIDTHxHEIGHT in {unit}"))
}

fn budget(mb: f64) -> Result<MemoryBudget, String> {
    if !(mb.is_finite() && mb > 0.0) {
        return Err(format!("--memory-budget-mb: {mb} is not a positive number"));
    }
    Ok(MemoryBudget {
        max_bytes: (mb * 1e6) as u64,
        ..Default::default()
    })
}

/// Parses `--doors`.
fn door_model(s: &str) -> Result<f3loc::DoorModel, String> {
    match s {
        "best-of" => Ok(f3loc::DoorModel::BestOf),
        "open" => Ok(f3loc::DoorModel::Open),
        _ => s
            .strip_prefix("prior=")
            .and_then(|p| p.parse::<f64>().ok())
            .filter(|p| (0.0..=1.0).contains(p))
            .map(|p_closed| f3loc::DoorModel::Prior { p_closed })
            .ok_or_else(|| {
                format!("--doors: `{s}` is not best-of, open or prior=P with P in [0, 1]")
            }),
    }
}

/// What replay and eval replay a recording on, and with which oracle.
#[derive(clap::Args, Default)]
struct ReplayArgs {
    /// The floorplan, when not the recording's own (map_server YAML).
    #[arg(long)]
    map: Option<PathBuf>,
    /// The door oracle: the doors each simulated recording's ground truth
    /// lists as closed (at its first frame) drawn into its floorplan as
    /// walls, with the reference likelihood (overrides --doors).
    #[arg(long = "oracle-doors")]
    oracle_doors: bool,
    /// The ray oracle: each frame's ground-truth rays (its `rays` label: the
    /// true distances to the plan's walls) instead of the networks' (no image
    /// is read): what the filter does with perfect observations.
    #[arg(long = "oracle-rays")]
    oracle_rays: bool,
    /// Each frame's depth sensor image (a recording with a `depth` stream:
    /// LiDAR, time of flight, a headset's depth camera) instead of its
    /// photograph: the rays are the farthest vertical surfaces the sensor
    /// sees, no network runs.
    #[arg(long = "sensor-depth", conflicts_with = "oracle_rays")]
    sensor_depth: bool,
    /// Each frame's photograph with its depth sensor image (a recording
    /// with a `depth` stream): the sensor's rays where it sees a wall, the
    /// network's elsewhere (beyond its reach, outside its view).
    #[arg(long = "with-depth", conflicts_with_all = ["oracle_rays", "sensor_depth"])]
    with_depth: bool,
}

impl ReplayArgs {
    fn options(self, config: f3loc::LocalizerConfig) -> f3loc_sim::replay::ReplayOptions {
        f3loc_sim::replay::ReplayOptions {
            config,
            floorplan: self.map,
            oracle_doors: self.oracle_doors,
            oracle_rays: self.oracle_rays,
            sensor_depth: self.sensor_depth,
            with_depth: self.with_depth,
            ..Default::default()
        }
    }
}

/// The localizer's settings on the command line (replay and eval).
#[derive(clap::Args, Default)]
struct LocalizerArgs {
    /// The mono model: a directory with mono.json, or its manifest;
    /// default: the shipped models/.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Add the multi-view and fusion models (mv.json, fusion.json) of this
    /// directory: the paper's full observation model (off by default).
    #[arg(long = "multi-view")]
    multi_view: Option<PathBuf>,
    /// Threads of the network.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// A JSON file with localizer settings (`LocalizerConfig`'s fields; missing ones take defaults).
    #[arg(long)]
    config: Option<PathBuf>,
    /// How the likelihood treats the floorplan's doors: `best-of` (default;
    /// a closed door costs nothing), `open` (the floorplan as drawn, the
    /// reference) or `prior=P` (prior P that a door is closed; 0.5 = best-of).
    #[arg(long)]
    doors: Option<String>,
    /// The mono model alone (the default; overrides --multi-view).
    #[arg(long = "mono-only")]
    mono_only: bool,
    /// With --multi-view: the multi-view model's depth alone where it runs
    /// (no fusion; mono while it cannot run), to evaluate that network.
    #[arg(
        long = "multi-view-only",
        conflicts_with = "mono_only",
        requires = "multi_view"
    )]
    multi_view_only: bool,
}

impl LocalizerArgs {
    /// The localizer configuration these arguments give.
    fn config(&self) -> Result<f3loc::LocalizerConfig, String> {
        let mut c = match &self.config {
            Some(p) => {
                let text =
                    std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
                f3loc::LocalizerConfig::from_json(&text)
                    .map_err(|e| format!("{}: {e}", p.display()))?
            }
            None => f3loc::LocalizerConfig::default(),
        };
        if let Some(m) = &self.models {
            c.use_models(m);
        }
        if let Some(d) = &self.multi_view {
            c.use_multi_view(d);
        }
        if self.mono_only {
            c = c.mono_only();
        } else if self.multi_view_only {
            c.multi_view_policy.fuse = false;
        }
        c.runtime.intra_threads = self.threads;
        if let Some(d) = &self.doors {
            c.filter.doors = door_model(d)?;
        }
        Ok(c)
    }
}

fn state_name(l: &f3loc::Location) -> String {
    match l.state {
        f3loc::TrackingState::Localizing { modes } => format!("localizing ({modes} modes)"),
        s => serde_json::to_value(s)
            .ok()
            .and_then(|v| v["state"].as_str().map(String::from))
            .unwrap_or_default(),
    }
}

fn print_summary(s: &f3loc_sim::replay::ReplaySummary) {
    let b = |v: Option<bool>| {
        v.map(|v| if v { "yes" } else { "no" }.to_string())
            .unwrap_or_else(|| "-".into())
    };
    println!(
        "{}: {} frames, {} keyframes; success at 0.5 m: {}, at 1 m: {}; RMSE (last 10): {}; first fix within 1 m: {}",
        s.recording,
        s.frames,
        s.keyframes,
        b(s.success_05m),
        b(s.success_1m),
        s.rmse_last10_m.map(|v| format!("{v:.3} m")).unwrap_or_else(|| "-".into()),
        s.first_fix_frame.map(|v| format!("frame {v}")).unwrap_or_else(|| "never".into()),
    );
    if let (Some(f), Some(n)) = (s.right_level_fraction, s.level_frames) {
        println!(
            "right level on {:.1} % of the {n} frames from the first fix on",
            100.0 * f
        );
    }
    if s.success_last_frame_1m.is_some() {
        println!(
            "last frame: within 1 m: {}, heading error {}",
            b(s.success_last_frame_1m),
            s.heading_error_last_frame_deg
                .map(|v| format!("{v:.1}°"))
                .unwrap_or_else(|| "-".into()),
        );
    }
    let t = &s.stages_ms;
    println!(
        "time per keyframe {:.2} ms (alignment {:.2}, inference {:.2}, filter {:.2} [motion and likelihood in one pass], motion alone {:.2}, estimate {:.2}); between keyframes {:.3} ms per frame",
        s.ms_per_keyframe, t.align_ms, t.inference_ms, t.likelihood_ms, t.transition_ms, t.estimate_ms, s.ms_per_frame_between_keyframes
    );
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Replay {
            recording,
            localizer,
            replay,
            out,
            posterior,
            json,
        } => {
            let opts = f3loc_sim::replay::ReplayOptions {
                out,
                posterior_frames: posterior,
                ..replay.options(localizer.config()?)
            };
            let (summary, _) = f3loc_sim::replay::replay(&recording, &opts, |r| {
                if json {
                    println!("{}", serde_json::to_string(r).expect("frame serialises"));
                } else if r.location.keyframe {
                    let l = &r.location;
                    println!(
                        "frame {:>4}  x {:>7.2} y {:>7.2} yaw {:>7.1}°  ±{:.2} m  {}{}",
                        l.frame,
                        l.pose.x,
                        l.pose.y,
                        l.pose.yaw.to_degrees(),
                        l.horizontal_accuracy_m,
                        state_name(l),
                        r.error_m
                            .map(|e| format!("  error {e:.2} m"))
                            .unwrap_or_default()
                    );
                }
            })
            .map_err(|e| e.to_string())?;
            if json {
                println!(
                    "{}",
                    serde_json::to_string(&summary).expect("summary serialises")
                );
            } else {
                print_summary(&summary);
            }
            Ok(())
        }
        Command::Observe {
            image,
            fx,
            fy,
            cx,
            cy,
            gravity,
            camera_height,
            out,
            localizer,
        } => {
            if !(camera_height.is_finite() && camera_height > 0.0) {
                return Err(format!(
                    "--camera-height: {camera_height} is not a positive number of metres"
                ));
            }
            let bytes = std::fs::read(&image).map_err(|e| format!("{}: {e}", image.display()))?;
            let rgb = f3loc::recording::RgbImage::decode(&bytes)
                .map_err(|e| format!("{}: {e}", image.display()))?;
            let camera = f3loc::Intrinsics {
                fx,
                fy: fy.unwrap_or(fx),
                cx: cx.unwrap_or(rgb.width as f64 / 2.0),
                cy: cy.unwrap_or(rgb.height as f64 / 2.0),
                width: rgb.width,
                height: rgb.height,
            };
            let g = match gravity.as_deref() {
                None => [0.0, 9.81, 0.0],
                Some([x, y, z]) => [*x, *y, *z],
                Some(_) => return Err("--gravity: give X,Y,Z".into()),
            };
            let mut observer =
                f3loc::ImageObserver::new(&localizer.config()?).map_err(|e| e.to_string())?;
            let view = rgb.view().map_err(|e| e.to_string())?;
            let mut seen = f3loc::KeyframeColumns::default();
            observer
                .observe(&view, &camera, g, &mut seen)
                .map_err(|e| e.to_string())?;
            println!(
                "{}",
                serde_json::to_string(&seen).expect("columns serialise")
            );
            if let Some(out) = out {
                let aligned = observer
                    .aligned_rgb(&view, &camera, g)
                    .map_err(|e| e.to_string())?;
                let model = *observer.model_camera();
                let scale = (640 / aligned.width.max(1)).clamp(1, 8);
                f3loc_sim::picture::floor_line(&aligned, &model, &seen, camera_height, scale)
                    .save(&out)
                    .map_err(|e| format!("{}: {e}", out.display()))?;
                eprintln!("wrote {}", out.display());
            }
            Ok(())
        }
        Command::DefaultConfig => {
            println!(
                "{}",
                serde_json::to_string_pretty(&f3loc::LocalizerConfig::default())
                    .expect("the configuration serialises")
            );
            Ok(())
        }
        Command::Eval {
            dirs,
            localizer,
            replay,
            json,
            single_frame,
            every,
        } => {
            let recs = f3loc_sim::replay::find_recordings(&dirs).map_err(|e| e.to_string())?;
            if recs.is_empty() {
                return Err("no recordings (directories with a session.json) found".into());
            }
            let opts = replay.options(localizer.config()?);
            if single_frame {
                let s = f3loc_sim::replay::single_frame(&recs, &opts, every)
                    .map_err(|e| e.to_string())?;
                if json {
                    println!("{}", serde_json::to_string(&s).expect("summary serialises"));
                } else {
                    println!(
                        "{} frames of {} recordings, single frame: recall at 0.1 m {:.1} %, 0.5 m {:.1} %, 1 m {:.1} %, 1 m 30° {:.1} % (argmax voxel, as the paper: {:.1} / {:.1} / {:.1} / {:.1} %); {:.1} ms per frame",
                        s.frames,
                        recs.len(),
                        100.0 * s.recall_01m,
                        100.0 * s.recall_05m,
                        100.0 * s.recall_1m,
                        100.0 * s.recall_1m_30deg,
                        100.0 * s.argmax_recall_01m,
                        100.0 * s.argmax_recall_05m,
                        100.0 * s.argmax_recall_1m,
                        100.0 * s.argmax_recall_1m_30deg,
                        s.ms_per_frame
                    );
                }
                return Ok(());
            }
            let mut all = Vec::new();
            for r in &recs {
                let (s, _) =
                    f3loc_sim::replay::replay(r, &opts, |_| {}).map_err(|e| e.to_string())?;
                if json {
                    println!("{}", serde_json::to_string(&s).expect("summary serialises"));
                } else {
                    print_summary(&s);
                }
                all.push(s);
            }
            let agg = f3loc_sim::replay::aggregate(&all);
            if json {
                println!(
                    "{}",
                    serde_json::to_string(&agg).expect("summary serialises")
                );
            } else {
                println!(
                    "{} recordings: success at 1 m {:.1} %, at 0.5 m {:.1} %; RMSE of the successful {}, of all {:.3} m; {:.2} ms per keyframe",
                    agg.recordings,
                    100.0 * agg.success_1m_rate,
                    100.0 * agg.success_05m_rate,
                    agg.rmse_succeeded_m.map(|v| format!("{v:.3} m")).unwrap_or_else(|| "-".into()),
                    agg.rmse_all_m,
                    agg.ms_per_keyframe
                );
                if let Some(f) = agg.right_level_fraction {
                    println!(
                        "walks through venues: right level on {:.1} % of the frames from the first fix on ({} walks with a fix)",
                        100.0 * f,
                        agg.venue_walks_fixed
                    );
                }
            }
            Ok(())
        }
        Command::Demo { out } => {
            // The checkout's demo recording: from the working directory, or
            // above the executable (target/release/f3loc).
            let rel = Path::new("tests/data/demo_small");
            let exe = std::env::current_exe().ok();
            let recording = std::iter::once(PathBuf::from("."))
                .chain(exe.iter().flat_map(|e| e.ancestors().skip(1).take(4).map(Path::to_path_buf)))
                .map(|d| d.join(rel))
                .find(|d| d.join("session.json").is_file())
                .ok_or("demo: the bundled recording tests/data/demo_small is not found (run it in the checkout)")?;
            let opts = f3loc_sim::replay::ReplayOptions {
                config: LocalizerArgs {
                    threads: 1,
                    ..Default::default()
                }
                .config()?,
                out: Some(out.clone()),
                posterior_frames: vec![0, 10, 30, 60, 120],
                ..Default::default()
            };
            println!(
                "localizing {} with {}{}",
                recording.display(),
                opts.config.model.display(),
                match &opts.config.multi_view {
                    Some(mv) => format!(" and {} (+ fusion)", mv.display()),
                    None => String::new(),
                }
            );
            let mut last_state = String::new();
            let (summary, _) = f3loc_sim::replay::replay(&recording, &opts, |r| {
                let l = &r.location;
                let state = state_name(l);
                if l.keyframe && (state != last_state || l.frame % 10 == 0) {
                    println!(
                        "frame {:>4}  x {:>6.2} y {:>6.2} yaw {:>6.1}°  ±{:.2} m  {:<22}{}{}",
                        l.frame,
                        l.pose.x,
                        l.pose.y,
                        l.pose.yaw.to_degrees(),
                        l.horizontal_accuracy_m,
                        state,
                        r.error_m
                            .map(|e| format!("  error {e:.2} m"))
                            .unwrap_or_default(),
                        if l.hint.is_empty() {
                            String::new()
                        } else {
                            format!("  ({})", l.hint)
                        }
                    );
                    last_state = state;
                }
            })
            .map_err(|e| e.to_string())?;
            print_summary(&summary);
            println!("pictures and estimates in {}", out.display());
            Ok(())
        }
        Command::Desdf {
            map,
            out,
            resolution,
            orientations,
            max_range,
            cell_size,
            convention,
            memory_budget_mb,
        } => {
            let budget = budget(memory_budget_mb)?;
            let fp = Floorplan::load(&map, resolution, &budget).map_err(|e| e.to_string())?;
            let params = DesdfParams {
                orientations,
                max_range_m: max_range,
                cell_size_m: cell_size,
                convention,
            };
            let t = std::time::Instant::now();
            let progress = |p: f3loc::Progress| {
                if p.done == p.total || p.done.is_multiple_of((p.total / 10).max(1)) {
                    log::info!("DESDF {:.0} %", 100.0 * p.done as f64 / p.total as f64);
                }
            };
            let d =
                Desdf::build(&fp, &params, &budget, Some(&progress)).map_err(|e| e.to_string())?;
            let dt = t.elapsed();
            let npy = out
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("npy"));
            if npy {
                write_npy(&d, &out).map_err(|e| format!("{}: {e}", out.display()))?;
            } else {
                d.save_cache(&out).map_err(|e| e.to_string())?;
            }
            let g = d.geometry();
            eprintln!(
                "{}: {} x {} cells x {} orientations ({} convention, {} m cells) in {:.3} s -> {}",
                fp.name(),
                g.rows,
                g.cols,
                g.orientations,
                g.convention,
                g.cell_size,
                dt.as_secs_f64(),
                out.display()
            );
            if let Some(doors) = d.doors() {
                eprintln!(
                    "{} doors: {} of {} distances differ with the doors closed ({:.2} %), stored in {:.2} MB beside the {:.2} MB of open distances",
                    fp.door_count(),
                    doors.len(),
                    g.cells() * g.orientations,
                    100.0 * doors.len() as f64 / (g.cells() * g.orientations) as f64,
                    doors.heap_bytes() as f64 / 1e6,
                    (d.heap_bytes() - doors.heap_bytes()) as f64 / 1e6
                );
            }
            Ok(())
        }
        Command::Sim {
            map,
            venue,
            level_changes,
            wander_s,
            start_level,
            resolution,
            seed,
            frames,
            out,
            fov,
            roll_pitch,
            fps,
            image_size,
            doors_closed,
            door_changes_per_min,
            keep_path_doors_open,
            camera,
            look,
            depth_width,
            depth_range,
        } => {
            let look = match look.as_str() {
                "classic" => f3loc_sim::sim::LookKind::Classic,
                "random" => f3loc_sim::sim::LookKind::Random,
                other => return Err(format!("--look: `{other}` is not `classic` or `random`")),
            };
            let (mut w, mut h): (u32, u32) = parse_size("--image-size", &image_size, "pixels")?;
            let mut fov = fov;
            match camera.as_deref() {
                None => {}
                Some("random") => {
                    let (name, f, cw, ch) = f3loc_sim::sim::phone_camera(seed);
                    (fov, w, h) = (f, cw, ch);
                    eprintln!("camera {name}: {f:.1}° horizontal field of view, {cw} x {ch}");
                }
                Some(other) => return Err(format!("--camera: `{other}` is not `random`")),
            }
            let cfg = f3loc_sim::sim::SimConfig {
                seed,
                frames,
                fps,
                hfov_deg: fov,
                width: w,
                height: h,
                roll_pitch_deg: roll_pitch,
                doors_closed,
                door_changes_per_min,
                keep_path_doors_open,
                look,
                depth: depth_width.map(|width| f3loc_sim::sim::SimDepth {
                    width,
                    max_range_m: depth_range,
                    ..Default::default()
                }),
                ..Default::default()
            };
            if let Some(venue) = venue {
                let v = f3loc::Venue::load(&venue, &f3loc::LargeFloorPolicy::default().budget())
                    .map_err(|e| e.to_string())?;
                let walk = f3loc_sim::venue_walk::VenueWalkConfig {
                    sim: cfg,
                    level_changes,
                    wander_s,
                    start_level,
                    ..Default::default()
                };
                let s = f3loc_sim::venue_walk::record_venue(&v, &walk, &out)
                    .map_err(|e| e.to_string())?;
                eprintln!(
                    "{}: {} frames of {w} x {h}, {:.1} m walked, levels {} (at {}), {:.1} frames per second (render, encode and write)",
                    out.display(),
                    s.frames,
                    s.path_m,
                    s.levels.join(" -> "),
                    if s.connectors.is_empty() { "-".into() } else { s.connectors.join(", ") },
                    s.render_fps
                );
                return Ok(());
            }
            let map = map.expect("clap requires --map without --venue");
            // Rendering needs no DESDF: floors of any size the coarse-to-fine
            // localizer takes load.
            let fp = Floorplan::load(
                &map,
                resolution,
                &f3loc::LargeFloorPolicy::default().budget(),
            )
            .map_err(|e| e.to_string())?;
            let s = f3loc_sim::sim::record(&fp, &cfg, &out).map_err(|e| e.to_string())?;
            eprintln!(
                "{}: {} frames of {w} x {h}, {:.1} m walked, {:.1} frames per second (render, encode and write)",
                out.display(),
                s.frames,
                s.path_m,
                s.render_fps
            );
            Ok(())
        }
        Command::SimMap {
            seed,
            size,
            out,
            resolution,
        } => {
            let (w, h): (f64, f64) = parse_size("--size", &size, "metres (e.g. 20x15)")?;
            let params = f3loc_sim::layout::LayoutParams {
                width_m: w,
                height_m: h,
                resolution,
                ..Default::default()
            };
            let l = f3loc_sim::layout::generate(&params, seed).map_err(|e| e.to_string())?;
            let yaml = l
                .floorplan
                .save_map_server(&out, "map")
                .map_err(|e| e.to_string())?;
            let doors = serde_json::to_string_pretty(&l.doors).expect("doors serialise");
            let dp = out.join("doors.json");
            std::fs::write(&dp, doors).map_err(|e| format!("{}: {e}", dp.display()))?;
            eprintln!(
                "{}: {} x {} m, {} rooms, {} doors{}, {:.0} % free",
                yaml.display(),
                w,
                h,
                l.rooms,
                l.doors.len(),
                if l.l_shaped { ", L-shaped" } else { "" },
                100.0 * l.floorplan.free_fraction()
            );
            Ok(())
        }
        Command::ImportImdf {
            imdf,
            out,
            resolution,
            wall_thickness,
            strict,
        } => {
            let options = f3loc::ImdfOptions {
                resolution_m: resolution,
                wall_thickness_m: wall_thickness,
                strict,
                ..Default::default()
            };
            let (venue, report) = f3loc::Venue::from_imdf(
                &imdf,
                &options,
                &f3loc::LargeFloorPolicy::default().budget(),
            )
            .map_err(|e| e.to_string())?;
            let yaml = venue.save(&out).map_err(|e| e.to_string())?;
            let levels: Vec<_> = venue
                .levels
                .iter()
                .map(|l| {
                    let fp = &l.floorplan;
                    let free = fp.free_fraction() * fp.width_m() * fp.height_m();
                    serde_json::json!({
                        "id": l.id,
                        "name": l.name,
                        "ordinal": l.ordinal,
                        "width": fp.width(),
                        "height": fp.height(),
                        "free_m2": (free * 10.0).round() / 10.0,
                        "doors": fp.door_count(),
                        "connectors": l.connectors.len(),
                    })
                })
                .collect();
            println!(
                "{}",
                serde_json::json!({
                    "venue": venue.name,
                    "venue_yaml": yaml,
                    "georeference": venue.georeference,
                    "levels": levels,
                    "skipped": report.skipped,
                    "openings_unused": report.openings_unused,
                    "problems": report.problems,
                })
            );
            Ok(())
        }
        Command::Bench {
            map,
            resolution,
            json,
            desdf_runs,
            step_runs,
            doors,
        } => {
            let policy = f3loc::LargeFloorPolicy::default();
            let fp =
                Floorplan::load(&map, resolution, &policy.budget()).map_err(|e| e.to_string())?;
            let large = f3loc::large_floor::is_large(&fp, &f3loc::LocalizerConfig::default());
            let mut opts = bench::BenchOptions {
                desdf_runs,
                step_runs,
                ..Default::default()
            };
            if let Some(d) = doors {
                opts.doors = door_model(&d)?;
            }
            if !json {
                println!(
                    "filter kernels: {} (F3LOC_SIMD=avx2|portable caps them)",
                    f3loc::filter::kernels::simd_path()
                );
                println!(
                    "{:<12} {:<15} {:>7} {:>11} {:>10} {:>9} {:>12} {:>9}",
                    "map",
                    "what",
                    "threads",
                    "median ms",
                    "min ms",
                    "peak MB",
                    "reference ms",
                    "speedup"
                );
            }
            let print = |f: &bench::Figure| {
                if json {
                    println!("{}", serde_json::to_string(f).expect("figure serialises"));
                } else {
                    let opt = |v: Option<f64>, p: usize| {
                        v.map(|v| format!("{v:.p$}")).unwrap_or_else(|| "-".into())
                    };
                    println!(
                        "{:<12} {:<15} {:>7} {:>11.3} {:>10.3} {:>9} {:>12} {:>9}",
                        f.map,
                        f.what,
                        f.threads,
                        f.median_ms,
                        f.min_ms,
                        opt(f.peak_mb, 1),
                        opt(f.reference_ms, 0),
                        opt(f.speedup, 0)
                    );
                    if let Some(mb) = f.memory_bound_ms {
                        println!(
                            "{:<28} {:>7} memory-traffic bound {:.3} ms ({:.0} % of it), {} voxels",
                            "",
                            "",
                            mb,
                            100.0 * mb / f.median_ms,
                            f.voxels.unwrap_or(0)
                        );
                    }
                }
            };
            if large {
                if !json {
                    println!(
                        "{}: {:.0} m², too large for one dense belief: coarse to fine ({} m coarse cells, {} m fine windows)",
                        fp.name(),
                        fp.width_m() * fp.height_m(),
                        policy.coarse_cell_m,
                        policy.window_m
                    );
                }
                bench::run_large(&std::sync::Arc::new(fp), &opts, print)
            } else {
                bench::run(&fp, &opts, print)
            }
            .map_err(|e| e.to_string())?;
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("f3loc: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Writes a DESDF as (H, W, O) `float32` metres in a NumPy `.npy` file (with
/// `--convention reference`, laid out exactly as the reference's arrays).
fn write_npy(d: &Desdf, path: &std::path::Path) -> std::io::Result<()> {
    use npyz::WriterBuilder;
    use std::io::Write;
    let g = d.geometry();
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    let shape = [g.rows as u64, g.cols as u64, g.orientations as u64];
    let mut npy = npyz::WriteOptions::<f32>::new()
        .default_dtype()
        .shape(&shape)
        .writer(&mut w)
        .begin_nd()?;
    npy.extend(d.to_hwo_metres())?;
    npy.finish()?;
    w.flush()
}
