//! The `f3loc` command-line tool. `main` is `run(parse())`: argument checks here,
//! the work in the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use f3loc::{Convention, Desdf, DesdfParams, Floorplan, MemoryBudget};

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
        #[arg(long)]
        map: PathBuf,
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

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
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
                if p.done == p.total || p.done % (p.total / 10).max(1) == 0 {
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
                d.write_npy(&out).map_err(|e| e.to_string())?;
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
            Ok(())
        }
        Command::Sim {
            map,
            resolution,
            seed,
            frames,
            out,
            fov,
            roll_pitch,
            fps,
            image_size,
        } => {
            let (w, h): (u32, u32) = parse_size("--image-size", &image_size, "pixels")?;
            let fp = Floorplan::load(&map, resolution, &MemoryBudget::default())
                .map_err(|e| e.to_string())?;
            let cfg = f3loc::sim::SimConfig {
                seed,
                frames,
                fps,
                hfov_deg: fov,
                width: w,
                height: h,
                roll_pitch_deg: roll_pitch,
                ..Default::default()
            };
            let s = f3loc::sim::record(&fp, &cfg, &out).map_err(|e| e.to_string())?;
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
            let params = f3loc::layout::LayoutParams {
                width_m: w,
                height_m: h,
                resolution,
                ..Default::default()
            };
            let l = f3loc::layout::generate(&params, seed).map_err(|e| e.to_string())?;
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
        Command::Bench {
            map,
            resolution,
            json,
            desdf_runs,
            step_runs,
        } => {
            let fp = Floorplan::load(&map, resolution, &MemoryBudget::default())
                .map_err(|e| e.to_string())?;
            let opts = f3loc::bench::BenchOptions {
                desdf_runs,
                step_runs,
                ..Default::default()
            };
            if !json {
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
            f3loc::bench::run(&fp, &opts, |f| {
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
            })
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
