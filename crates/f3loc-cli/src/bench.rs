//! Benchmarks behind `f3loc bench`: the DESDF build and one filter step,
//! single-threaded and on all cores, with median times and peak memory.
//!
//! Peak memory is the process's resident high-water mark (Linux `VmHWM`),
//! reset before each figure through `/proc/self/clear_refs`; elsewhere it is
//! reported as unavailable.

use std::sync::Arc;
use std::time::Instant;

use f3loc::desdf::{Desdf, DesdfParams};
use f3loc::error::{Error, Result};
use f3loc::filter::{FilterConfig, HistogramFilter, MassMask};
use f3loc::floorplan::{Floorplan, MemoryBudget};
use f3loc::geometry::GridMotion;

/// One measured figure.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Figure {
    /// The map's file name.
    pub map: String,
    /// `desdf` (the build), `desdf_cached` (loading it from its cache file),
    /// `step` (belief spread over the whole map) or `step_converged`; on a
    /// floor too large for one dense belief (`run_large`) `open`,
    /// `open_cached`, `step` and `step_converged` of the coarse-to-fine
    /// localizer.
    pub what: &'static str,
    /// Worker threads.
    pub threads: usize,
    /// Median wall time, milliseconds.
    pub median_ms: f64,
    /// Fastest run, milliseconds.
    pub min_ms: f64,
    /// Number of timed runs.
    pub runs: usize,
    /// Peak resident memory of the process while measuring, MB (10^6 bytes); None where unknown.
    pub peak_mb: Option<f64>,
    /// The reference implementation's time on this machine (METHOD.md), when known.
    pub reference_ms: Option<f64>,
    /// reference_ms / median_ms.
    pub speedup: Option<f64>,
    /// For filter steps: cells processed (active window × orientations).
    pub voxels: Option<usize>,
    /// For filter steps: the time the step's minimum memory traffic takes at the
    /// measured single-core bandwidth, milliseconds.
    pub memory_bound_ms: Option<f64>,
    /// The filter kernels that ran: `avx512`, `avx2` or `portable` (see
    /// `F3LOC_SIMD` in the README).
    pub simd: &'static str,
}

/// Reference figures on this project's machines, from METHOD.md: (width, height)
/// → (DESDF ms, step ms, peak MB).
fn reference_for(map: &Floorplan) -> Option<(f64, f64, f64)> {
    match (map.width(), map.height()) {
        (184, 155) => Some((77_000.0, 260.0, 800.0)),
        (750, 810) => Some((3.0 * 3600.0 * 1000.0, 6_000.0, 3_200.0)),
        _ => None,
    }
}

/// Resets the resident-memory high-water mark (Linux); returns false elsewhere.
pub fn reset_peak_memory() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// The resident-memory high-water mark in MB, where the platform tells.
pub fn peak_memory_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0 / 1e6)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Single-core streaming bandwidth (read + write), bytes per second.
pub fn measure_bandwidth() -> f64 {
    let n = 32 << 20; // 128 MB of f32 each way: beyond the caches.
    let src = vec![1.0f32; n];
    let mut dst = vec![0.0f32; n];
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        for (d, s) in dst.iter_mut().zip(&src) {
            *d = *s * 1.0001;
        }
        std::hint::black_box(&dst);
        best = best.min(t.elapsed().as_secs_f64());
    }
    (2 * n * 4) as f64 / best
}

impl Figure {
    /// A figure from the timed runs (milliseconds); the peak memory is read now.
    fn from_times(
        map: &Floorplan,
        what: &'static str,
        threads: usize,
        mut times: Vec<f64>,
        reference_ms: Option<f64>,
        voxels: Option<usize>,
        memory_bound_ms: Option<f64>,
    ) -> Figure {
        let min_ms = times.iter().cloned().fold(f64::INFINITY, f64::min);
        let median_ms = median(&mut times);
        Figure {
            map: map.name().to_string(),
            what,
            threads,
            median_ms,
            min_ms,
            runs: times.len(),
            peak_mb: peak_memory_mb(),
            reference_ms,
            speedup: reference_ms.map(|r| r / median_ms),
            voxels,
            memory_bound_ms,
            simd: f3loc::filter::kernels::simd_path(),
        }
    }
}

/// Options of [`run`].
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Timed runs of the DESDF build per thread count.
    pub desdf_runs: usize,
    /// Timed filter steps per figure.
    pub step_runs: usize,
    /// Thread counts to measure (e.g. `[1, available]`).
    pub threads: Vec<usize>,
    /// The likelihood's door model (matters only on a map with a door layer).
    pub doors: f3loc::filter::DoorModel,
}

impl Default for BenchOptions {
    fn default() -> Self {
        let all = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        let mut threads = vec![1];
        if all > 1 {
            threads.push(all);
        }
        BenchOptions {
            desdf_runs: 3,
            step_runs: 15,
            threads,
            doors: Default::default(),
        }
    }
}

fn pool(threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::invalid("threads", e.to_string()))
}

/// Measures the DESDF build and the filter step on `map`; calls `emit` with each
/// figure as soon as it is measured.
pub fn run(
    map: &Floorplan,
    opts: &BenchOptions,
    mut emit: impl FnMut(&Figure),
) -> Result<Vec<Figure>> {
    let budget = MemoryBudget::default();
    let params = DesdfParams::default();
    let reference = reference_for(map);
    let bw = measure_bandwidth();
    let mut figures = Vec::new();
    let mut push = |f: Figure, figures: &mut Vec<Figure>| {
        emit(&f);
        figures.push(f);
    };
    let mut desdf = None;
    for &threads in &opts.threads {
        let p = pool(threads)?;
        let mut times = Vec::new();
        reset_peak_memory();
        for _ in 0..opts.desdf_runs.max(1) {
            drop(desdf.take()); // free the previous one before building again
            let t = Instant::now();
            let d = p.install(|| Desdf::build(map, &params, &budget, None))?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
            desdf = Some(d);
        }
        push(
            Figure::from_times(
                map,
                "desdf",
                threads,
                times,
                reference.map(|r| r.0),
                None,
                None,
            ),
            &mut figures,
        );
    }
    let desdf = Arc::new(desdf.expect("built at least once"));
    // Every later open: the DESDF from its cache file.
    {
        let dir = tempfile::tempdir().map_err(|e| Error::io(std::env::temp_dir(), e))?;
        let file = dir.path().join("desdf.bin");
        desdf.save_cache(&file)?;
        let mut times = Vec::new();
        reset_peak_memory();
        for _ in 0..opts.desdf_runs.max(1) {
            let t = Instant::now();
            std::hint::black_box(Desdf::load_cache(&file, &budget)?);
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        push(
            Figure::from_times(map, "desdf_cached", 1, times, None, None, None),
            &mut figures,
        );
    }
    let mask = MassMask::free_space(map, &desdf, 0.0);
    let g = *desdf.geometry();
    // A free cell near the middle to observe from.
    let (r0, c0) = {
        let mut best = (0, 0);
        let mut bd = f64::INFINITY;
        for i in 0..g.rows {
            for j in 0..g.cols {
                let d = (i as f64 - g.rows as f64 / 2.0).powi(2)
                    + (j as f64 - g.cols as f64 / 2.0).powi(2);
                if mask.allows(i, j, g.cols) && d < bd && desdf.get(i, j, 0) > 1.0 {
                    bd = d;
                    best = (i, j);
                }
            }
        }
        best
    };
    let rays = desdf.rays_at(r0, c0, 0, 11);
    let motion = GridMotion::new(0.3, 0.0, 0.1);
    let config = FilterConfig {
        doors: opts.doors,
        ..FilterConfig::default()
    };
    // One fused pass: the belief read and written (f32), the DESDF read (u16);
    // the estimate's per-cell planes add a third of a byte: see README.
    let bytes_per_voxel = 10.0;
    for &threads in &opts.threads {
        let p = pool(threads)?;
        // Spread: reset to uniform before each step (not timed).
        let mut f = HistogramFilter::new(desdf.clone(), mask.clone(), config)?;
        let mut times = Vec::new();
        reset_peak_memory();
        let mut voxels = 0;
        // The whole loop runs on the pool's thread (as on an app's worker
        // thread), so that a step's time does not include handing it to the
        // pool and waking its thread.
        p.install(|| -> Result<()> {
            for k in 0..opts.step_runs + 2 {
                f.reset_uniform();
                let t = Instant::now();
                voxels = f.active_window().cells() * g.orientations;
                f.step(&motion, &rays)?;
                std::hint::black_box(f.estimate());
                if k >= 2 {
                    times.push(t.elapsed().as_secs_f64() * 1e3);
                }
            }
            Ok(())
        })?;
        let bound = Some(voxels as f64 * bytes_per_voxel / bw * 1e3);
        push(
            Figure::from_times(
                map,
                "step",
                threads,
                times,
                reference.map(|r| r.1),
                Some(voxels),
                bound,
            ),
            &mut figures,
        );

        // Converged: a belief concentrated around the camera (σ 0.3 m, 10°), as
        // after tracking; perfect rays; turning in place by one bin per step.
        drop(f);
        let mut f = HistogramFilter::new(desdf.clone(), mask.clone(), config)?;

        let mut times = Vec::new();
        reset_peak_memory();
        let mut voxels = 0;
        let center = f3loc::geometry::GridPose {
            row: r0 as f64,
            col: c0 as f64,
            theta: 0.0,
        };
        f.set_gaussian(&center, 0.3, 10f64.to_radians())?;
        p.install(|| -> Result<()> {
            for k in 0..opts.step_runs + 2 {
                let o = k % g.orientations;
                let r = desdf.rays_at(r0, c0, o, 11);
                let m = GridMotion::new(0.0, 0.0, g.orientation_step());
                let t = Instant::now();
                let active = f.active_window().cells() * g.orientations;
                f.step(&m, &r)?;
                let e = f.estimate();
                let dt = t.elapsed().as_secs_f64() * 1e3;
                if k >= 2 {
                    debug_assert!(e.mass_near_mode > 0.9);
                    times.push(dt);
                    voxels = active;
                }
            }
            Ok(())
        })?;

        let bound = Some(voxels as f64 * bytes_per_voxel / bw * 1e3);
        push(
            Figure::from_times(
                map,
                "step_converged",
                threads,
                times,
                reference.map(|r| r.1),
                Some(voxels),
                bound,
            ),
            &mut figures,
        );
    }
    Ok(figures)
}

/// The rays of a camera at world (`x`, `y`) facing `yaw` on `map`: 11
/// distances to the first cell that is not free, 10° apart left to right,
/// marched at a fifth of a cell, metres (at most 10).
fn cast_rays(map: &Floorplan, x: f64, y: f64, yaw: f64) -> Vec<f32> {
    let step = map.resolution() / 5.0;
    (0..11)
        .map(|k| {
            let a = yaw + (5.0 - k as f64) * 10f64.to_radians();
            let mut d = 0.0;
            while d < 10.0 {
                match map.world_to_cell(x + d * a.cos(), y + d * a.sin()) {
                    Some((r, c)) if map.cell(r, c) == f3loc::Cell::Free => d += step,
                    _ => break,
                }
            }
            d as f32
        })
        .collect()
}

/// A free spot near the middle of `map` with 1 m clearance (world metres).
fn middle_spot(map: &Floorplan) -> Result<(f64, f64)> {
    let (h, w) = (map.height(), map.width());
    let mut best = None;
    let mut bd = f64::INFINITY;
    let stride = (1.0 / map.resolution()).round().max(1.0) as usize;
    for r in (0..h).step_by(stride) {
        for c in (0..w).step_by(stride) {
            let d = (r as f64 - h as f64 / 2.0).powi(2) + (c as f64 - w as f64 / 2.0).powi(2);
            if d >= bd || map.cell(r, c) != f3loc::Cell::Free {
                continue;
            }
            let (x, y) = map.cell_center(r, c);
            let clear = (0..12).all(|k| {
                let a = k as f64 * std::f64::consts::PI / 6.0;
                matches!(map.world_to_cell(x + a.cos(), y + a.sin()),
                    Some((rr, cc)) if map.cell(rr, cc) == f3loc::Cell::Free)
            });
            if clear {
                bd = d;
                best = Some((x, y));
            }
        }
    }
    best.ok_or_else(|| Error::invalid("map", "no free spot with 1 m clearance"))
}

/// Measures a floor too large for one dense belief on the coarse-to-fine
/// localizer ([`f3loc::large_floor`], scans only, default policy):
/// `open` (the first open: the coarse DESDF built into an empty cache
/// directory), `open_cached` (every later open), `step` (a keyframe from a
/// belief spread over the whole floor) and `step_converged` (a keyframe
/// while tracking: the coarse belief converged and the fine window's step),
/// each at the thread counts of `opts`; `peak_mb` the process's resident
/// high-water mark since that thread count's first open (the floorplan
/// included).
pub fn run_large(
    map: &Arc<Floorplan>,
    opts: &BenchOptions,
    mut emit: impl FnMut(&Figure),
) -> Result<Vec<Figure>> {
    use f3loc::geometry::{Motion2, Pose2};
    use f3loc::{Localizer, LocalizerConfig};
    let mut figures = Vec::new();
    let mut push = |f: Figure, figures: &mut Vec<Figure>| {
        emit(&f);
        figures.push(f);
    };
    let (x, y) = middle_spot(map)?;
    for &threads in &opts.threads {
        // From here: this thread count's localizers (the floorplan, loaded
        // before, stays resident).
        reset_peak_memory();
        let p = pool(threads)?;
        let cache = tempfile::tempdir().map_err(|e| Error::io(std::env::temp_dir(), e))?;
        let config = LocalizerConfig {
            scans_only: true,
            desdf_cache_dir: Some(cache.path().to_path_buf()),
            ..LocalizerConfig::default()
        };
        let open = || p.install(|| Localizer::new(map.clone(), config.clone()));
        let t = Instant::now();
        let lf = open()?;
        let first = vec![t.elapsed().as_secs_f64() * 1e3];
        push(
            Figure::from_times(map, "open", threads, first, None, None, None),
            &mut figures,
        );
        drop(lf);
        let mut times = Vec::new();
        let mut lf = None;
        for _ in 0..opts.desdf_runs.max(1) {
            drop(lf.take());
            let t = Instant::now();
            lf = Some(open()?);
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        push(
            Figure::from_times(map, "open_cached", threads, times, None, None, None),
            &mut figures,
        );
        let lf = lf.expect("opened at least once");
        let still = Motion2::new(0.0, 0.0, 0.0);
        let mut ts = 0.0;
        // Spread: every step from a uniform coarse belief.
        let mut times = Vec::new();
        p.install(|| -> Result<()> {
            for k in 0..opts.step_runs + 2 {
                lf.relocalize();
                let rays = cast_rays(map, x, y, k as f64 * 0.3);
                ts += 1.0;
                let t = Instant::now();
                std::hint::black_box(lf.push_rays(ts, &rays, &still)?);
                if k >= 2 {
                    times.push(t.elapsed().as_secs_f64() * 1e3);
                }
            }
            Ok(())
        })?;
        push(
            Figure::from_times(map, "step", threads, times, None, None, None),
            &mut figures,
        );
        // Converged: the coarse belief started at the camera, then a walk
        // of 0.3 m keyframes turning 10° each; timed once the fine window
        // tracks.
        let mut times = Vec::new();
        let (mut px, mut py, mut yaw) = (x, y, 0.0f64);
        lf.reset();
        lf.set_initial_pose(&Pose2::new(px, py, yaw), 0.3, 0.1)?;
        p.install(|| -> Result<()> {
            let mut fine_steps = 0;
            for k in 0..opts.step_runs * 4 + 20 {
                // Back and forth along a metre, turning.
                let fwd = if (k / 4) % 2 == 0 { 0.25 } else { -0.25 };
                let m = Motion2::new(fwd, 0.0, 10f64.to_radians());
                px += fwd * yaw.cos();
                py += fwd * yaw.sin();
                yaw += 10f64.to_radians();
                let rays = cast_rays(map, px, py, yaw);
                ts += 1.0;
                let t = Instant::now();
                let l = lf.push_rays(ts, &rays, &m)?;
                let dt = t.elapsed().as_secs_f64() * 1e3;
                let fine = lf.large_floor().is_some_and(|s| s.fine);
                if fine && l.keyframe {
                    fine_steps += 1;
                    if fine_steps > 2 && times.len() < opts.step_runs {
                        times.push(dt);
                    }
                }
            }
            Ok(())
        })?;
        if times.is_empty() {
            return Err(Error::invalid(
                "map",
                "the fine window never tracked the benchmark's walk",
            ));
        }
        push(
            Figure::from_times(map, "step_converged", threads, times, None, None, None),
            &mut figures,
        );
    }
    Ok(figures)
}
