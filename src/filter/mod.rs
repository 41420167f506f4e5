//! The SE(2) histogram filter over a DESDF grid.
//!
//! The belief is a probability volume over (orientation, row, col) of the grid
//! (see [`crate::GridGeometry`]); it sums to 1. Each observation multiplies it by
//! the likelihood of a ray scan (reference: `exp(−‖r̂ − r‖₁ / λ)`), each motion
//! convolves it with a transition kernel per orientation, then along
//! orientations. Both steps renormalise, so the volume neither underflows nor
//! drifts over any number of steps; values below 10⁻²⁵ of the total are set to
//! zero, and only the rectangle that holds mass is processed.
//!
//! Layout and threads: one contiguous plane per orientation (row-major), so the
//! inner loops run over contiguous columns. Steps run on the current rayon pool
//! (install a one-thread pool for single-threaded use).

pub mod estimate;
pub mod kernels;
pub mod transition;

use std::sync::{Arc, Mutex};

use rayon::prelude::*;

use crate::desdf::{Desdf, DesdfData};
use crate::error::{Error, Result};
use crate::floorplan::{Cell, Floorplan};
use crate::geometry::GridMotion;
use crate::grid::{Convention, GridGeometry};
pub use estimate::{Estimate, EstimateConfig, GridEstimate, GridMode};
use kernels::Sample;
pub use transition::{MotionNoise, TransitionModel};

/// Which cells may ever hold probability.
#[derive(Debug, Clone)]
pub struct MassMask {
    allowed: Vec<f32>,
    count: usize,
}

impl MassMask {
    /// Every cell (the reference's behaviour).
    pub fn everywhere(g: &GridGeometry) -> MassMask {
        MassMask { allowed: vec![1.0; g.cells()], count: g.cells() }
    }

    /// Cells where a camera can be: the map cell under the sample point is free,
    /// it is not in free space connected to the map's border (outside the
    /// building; ignored when every free cell touches the border), and the DESDF
    /// says no wall is nearer than `min_clearance_m` in any direction.
    pub fn free_space(map: &Floorplan, desdf: &Desdf, min_clearance_m: f64) -> MassMask {
        let g = desdf.geometry();
        let exterior = exterior_free(map);
        let f = g.factor;
        let mut allowed = vec![0f32; g.cells()];
        let mut count = 0;
        for i in 0..g.rows {
            for j in 0..g.cols {
                let (r_img, c_img) = match g.convention {
                    Convention::Reference => (i * f, j * f),
                    Convention::Centre => (map.height() - 1 - (i * f + f / 2), j * f + f / 2),
                };
                if map.cell(r_img, c_img) != Cell::Free || exterior[r_img * map.width() + c_img] {
                    continue;
                }
                if min_clearance_m > 0.0 && (0..g.orientations).any(|o| (desdf.get(i, j, o) as f64) < min_clearance_m) {
                    continue;
                }
                allowed[i * g.cols + j] = 1.0;
                count += 1;
            }
        }
        MassMask { allowed, count }
    }

    /// Number of allowed cells.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Whether cell (row, col) of a grid with `cols` columns may hold mass.
    pub fn allows(&self, row: usize, col: usize, cols: usize) -> bool {
        self.allowed[row * cols + col] != 0.0
    }
}

/// Free map cells 4-connected to the border (outside the building). All false
/// when every free cell is connected to the border.
fn exterior_free(map: &Floorplan) -> Vec<bool> {
    let (w, h) = (map.width(), map.height());
    let mut ext = vec![false; w * h];
    let mut stack = Vec::new();
    for r in 0..h {
        for c in 0..w {
            if (r == 0 || c == 0 || r == h - 1 || c == w - 1) && map.cell(r, c) == Cell::Free {
                ext[r * w + c] = true;
                stack.push((r, c));
            }
        }
    }
    while let Some((r, c)) = stack.pop() {
        let mut visit = |rr: usize, cc: usize| {
            if map.cell(rr, cc) == Cell::Free && !ext[rr * w + cc] {
                ext[rr * w + cc] = true;
                stack.push((rr, cc));
            }
        };
        if r > 0 {
            visit(r - 1, c);
        }
        if r + 1 < h {
            visit(r + 1, c);
        }
        if c > 0 {
            visit(r, c - 1);
        }
        if c + 1 < w {
            visit(r, c + 1);
        }
    }
    let free = map.cells().iter().filter(|c| **c == Cell::Free).count();
    if ext.iter().filter(|e| **e).count() == free {
        ext.fill(false);
    }
    ext
}

/// Configuration of a [`HistogramFilter`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FilterConfig {
    /// λ of the likelihood `exp(−‖r̂ − r‖₁ / λ)`, metres (reference: 40).
    pub lambda: f64,
    /// Angle between neighbouring rays, in orientation bins (1 = 10° at 36 bins).
    pub ray_step_bins: usize,
    /// The motion update.
    pub transition: TransitionModel,
    /// Probabilities below this fraction of the total are set to zero (≥ 0).
    pub prune_below: f64,
    /// Estimate extraction.
    pub estimate: EstimateConfig,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            lambda: 40.0,
            ray_step_bins: 1,
            transition: TransitionModel::Exact(MotionNoise::default()),
            prune_below: 1e-25,
            estimate: EstimateConfig::default(),
        }
    }
}

impl FilterConfig {
    /// The reference evaluation's filter: λ = 40, its transition with σ = 0.1,
    /// 7 × 7 and 7 (use with [`MassMask::everywhere`] to match it exactly).
    pub fn reference() -> Self {
        FilterConfig { transition: TransitionModel::reference_eval(), ..Default::default() }
    }

    fn validate(&self, g: &GridGeometry) -> Result<()> {
        if !(self.lambda.is_finite() && self.lambda > 0.0) {
            return Err(Error::invalid("lambda", format!("{} is not a positive number of metres", self.lambda)));
        }
        if self.ray_step_bins == 0 || self.ray_step_bins > g.orientations {
            return Err(Error::invalid("ray_step_bins", format!("{} is outside 1 ..= {}", self.ray_step_bins, g.orientations)));
        }
        if !(self.prune_below.is_finite() && (0.0..1e-3).contains(&self.prune_below)) {
            return Err(Error::invalid("prune_below", format!("{} is outside [0, 1e-3)", self.prune_below)));
        }
        self.transition.validate().map_err(|m| Error::invalid("transition", m))?;
        self.estimate.validate()
    }
}

/// What an observation update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateReport {
    /// The observation's likelihood averaged over the prior, Σ p·L: how well the
    /// evidence fits the belief (1 = perfect; falls as it stops fitting).
    pub evidence: f64,
    /// The belief had collapsed (no cell kept any mass) and was reset to uniform.
    pub collapsed: bool,
}

/// What a motion update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictReport {
    /// Fraction of the mass that stayed inside the map's allowed cells.
    pub kept: f64,
    /// All mass left the allowed cells and the belief was reset to uniform.
    pub collapsed: bool,
}

/// A rectangle of cells, half-open: rows `r0..r1`, cols `c0..c1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// First row.
    pub r0: usize,
    /// One past the last row.
    pub r1: usize,
    /// First column.
    pub c0: usize,
    /// One past the last column.
    pub c1: usize,
}

impl Window {
    fn is_empty(&self) -> bool {
        self.r0 >= self.r1 || self.c0 >= self.c1
    }
    /// Number of cells.
    pub fn cells(&self) -> usize {
        if self.is_empty() {
            0
        } else {
            (self.r1 - self.r0) * (self.c1 - self.c0)
        }
    }
    fn grow(&self, dr: usize, dc: usize, rows: usize, cols: usize) -> Window {
        Window { r0: self.r0.saturating_sub(dr), r1: (self.r1 + dr).min(rows), c0: self.c0.saturating_sub(dc), c1: (self.c1 + dc).min(cols) }
    }
}

/// A raw pointer to the belief that worker threads write through, each to
/// rows no other thread touches.
#[derive(Clone, Copy)]
struct Planes {
    ptr: *mut f32,
    len: usize,
}
// SAFETY: used only for disjoint (plane, row) ranges, see the callers.
unsafe impl Send for Planes {}
unsafe impl Sync for Planes {}
impl Planes {
    /// # Safety
    /// No other live reference may overlap `start..start + n`.
    #[allow(clippy::mut_from_ref)]
    unsafe fn slice(&self, start: usize, n: usize) -> &mut [f32] {
        assert!(start + n <= self.len);
        std::slice::from_raw_parts_mut(self.ptr.add(start), n)
    }
}

/// Reusable scratch buffers, handed to worker threads.
#[derive(Default)]
struct Pool(Mutex<Vec<Vec<f32>>>);
struct Lease<'a> {
    pool: &'a Pool,
    buf: Vec<f32>,
}
impl Pool {
    fn lease(&self, n: usize) -> Lease<'_> {
        let mut buf = self.0.lock().unwrap_or_else(|e| e.into_inner()).pop().unwrap_or_default();
        if buf.len() < n {
            buf.resize(n, 0.0);
        }
        Lease { pool: self, buf }
    }
}
impl Drop for Lease<'_> {
    fn drop(&mut self) {
        let b = std::mem::take(&mut self.buf);
        self.pool.0.lock().unwrap_or_else(|e| e.into_inner()).push(b);
    }
}

/// The histogram filter. See the module documentation.
pub struct HistogramFilter {
    desdf: Arc<Desdf>,
    g: GridGeometry,
    config: FilterConfig,
    mask: MassMask,
    belief: Vec<f32>,
    /// Probability = stored value × scale.
    scale: f64,
    active: Window,
    kernels: transition::TransitionKernels,
    pool: Pool,
    est: estimate::Scratch,
}

impl std::fmt::Debug for HistogramFilter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HistogramFilter").field("geometry", &self.g).field("config", &self.config).field("active", &self.active).finish()
    }
}

impl HistogramFilter {
    /// A filter over `desdf`'s grid with mass allowed where `mask` says, starting
    /// uniform over the allowed cells.
    pub fn new(desdf: Arc<Desdf>, mask: MassMask, config: FilterConfig) -> Result<HistogramFilter> {
        let g = *desdf.geometry();
        config.validate(&g)?;
        if mask.allowed.len() != g.cells() {
            return Err(Error::invalid("mask", format!("has {} cells, the grid {}", mask.allowed.len(), g.cells())));
        }
        if mask.count == 0 {
            return Err(Error::invalid("mask", "no cell of the floorplan can hold the camera (no free cell)"));
        }
        let n = g.cells() * g.orientations;
        let mut f = HistogramFilter {
            desdf,
            g,
            config,
            mask,
            belief: vec![0.0; n],
            scale: 1.0,
            active: Window { r0: 0, r1: 0, c0: 0, c1: 0 },
            kernels: Default::default(),
            pool: Pool::default(),
            est: estimate::Scratch::default(),
        };
        f.reset_uniform();
        Ok(f)
    }

    /// The grid.
    pub fn geometry(&self) -> &GridGeometry {
        &self.g
    }
    /// The configuration.
    pub fn config(&self) -> &FilterConfig {
        &self.config
    }
    /// The DESDF.
    pub fn desdf(&self) -> &Arc<Desdf> {
        &self.desdf
    }
    /// The rectangle of cells that holds all the mass.
    pub fn active_window(&self) -> Window {
        self.active
    }
    /// Bytes held by the belief and scratch buffers (not the DESDF).
    pub fn heap_bytes(&self) -> usize {
        let pool: usize = self.pool.0.lock().map(|p| p.iter().map(|b| b.len() * 4).sum()).unwrap_or(0);
        self.belief.len() * 4 + self.mask.allowed.len() * 4 + pool + self.est.heap_bytes()
    }

    /// Uniform over the allowed cells and all orientations.
    pub fn reset_uniform(&mut self) {
        let cells = self.g.cells();
        for o in 0..self.g.orientations {
            self.belief[o * cells..(o + 1) * cells].copy_from_slice(&self.mask.allowed);
        }
        self.scale = 1.0 / (self.mask.count as f64 * self.g.orientations as f64);
        self.active = self.bounding_window();
    }

    /// Replaces the belief with a Gaussian around a grid pose: position σ in
    /// metres, heading σ in radians (restricted to the allowed cells). Fails,
    /// leaving the belief as it was, when no allowed cell is within 3σ.
    pub fn set_gaussian(&mut self, center: &crate::geometry::GridPose, sigma_m: f64, sigma_rad: f64) -> Result<()> {
        if !(center.row.is_finite() && center.col.is_finite() && center.theta.is_finite()) {
            return Err(Error::invalid("center", "must be finite"));
        }
        if !(sigma_m.is_finite() && sigma_m > 0.0 && sigma_rad.is_finite() && sigma_rad > 0.0) {
            return Err(Error::invalid("sigma", "standard deviations must be positive and finite"));
        }
        let (rows, cols, on) = (self.g.rows, self.g.cols, self.g.orientations);
        let sc = (sigma_m / self.g.cell_size).max(0.3);
        let step = self.g.orientation_step();
        let mut new = vec![0f32; self.belief.len()];
        let mut total = 0f64;
        let ow: Vec<f64> = (0..on)
            .map(|o| {
                let d = crate::geometry::wrap_angle(o as f64 * step - center.theta);
                (-0.5 * (d / sigma_rad.max(step / 4.0)).powi(2)).exp()
            })
            .collect();
        let reach = (3.0 * sc).ceil() as i64 + 1;
        let (rc, cc) = (center.row.round() as i64, center.col.round() as i64);
        for r in (rc - reach).max(0)..(rc + reach + 1).min(rows as i64) {
            for c in (cc - reach).max(0)..(cc + reach + 1).min(cols as i64) {
                let (r, c) = (r as usize, c as usize);
                if self.mask.allowed[r * cols + c] == 0.0 {
                    continue;
                }
                let d2 = (r as f64 - center.row).powi(2) + (c as f64 - center.col).powi(2);
                let wp = (-0.5 * d2 / (sc * sc)).exp();
                for o in 0..on {
                    let v = wp * ow[o];
                    new[(o * rows + r) * cols + c] = v as f32;
                    total += v;
                }
            }
        }
        if !(total > 0.0) {
            return Err(Error::invalid("center", "no cell that can hold the camera lies within 3 sigma"));
        }
        self.belief = new;
        self.scale = 1.0 / total;
        self.active = self.bounding_window();
        Ok(())
    }

    /// Replaces the belief with `hwo`, (H, W, O) non-negative values in the
    /// reference's layout (normalised here; cells the mask forbids are zeroed).
    /// Fails, leaving the belief as it was, on a wrong size, a negative or
    /// non-finite value, or no mass on allowed cells.
    pub fn set_belief_hwo(&mut self, hwo: &[f32]) -> Result<()> {
        let g = self.g;
        if hwo.len() != self.belief.len() {
            return Err(Error::invalid("hwo", format!("expected {} values, got {}", self.belief.len(), hwo.len())));
        }
        if hwo.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(Error::invalid("hwo", "values must be finite and non-negative"));
        }
        let mut total = 0f64;
        let mut new = vec![0f32; self.belief.len()];
        for r in 0..g.rows {
            for c in 0..g.cols {
                let a = self.mask.allowed[r * g.cols + c];
                for o in 0..g.orientations {
                    let v = hwo[(r * g.cols + c) * g.orientations + o] * a;
                    new[(o * g.rows + r) * g.cols + c] = v;
                    total += v as f64;
                }
            }
        }
        if !(total > 0.0) {
            return Err(Error::invalid("hwo", "no mass on cells that can hold the camera"));
        }
        self.belief = new;
        self.scale = 1.0 / total;
        self.active = self.bounding_window();
        Ok(())
    }

    /// Probability of the voxel (row, col, orientation `o`).
    pub fn probability(&self, row: usize, col: usize, o: usize) -> f64 {
        self.belief[(o * self.g.rows + row) * self.g.cols + col] as f64 * self.scale
    }

    /// The belief as (H, W, O) probabilities (the reference's layout), for
    /// inspection.
    pub fn belief_hwo(&self) -> Vec<f32> {
        let g = &self.g;
        let mut out = vec![0f32; self.belief.len()];
        for o in 0..g.orientations {
            for r in 0..g.rows {
                for c in 0..g.cols {
                    out[(r * g.cols + c) * g.orientations + o] = (self.belief[(o * g.rows + r) * g.cols + c] as f64 * self.scale) as f32;
                }
            }
        }
        out
    }

    /// Sum of the belief (1 up to rounding).
    pub fn total_mass(&self) -> f64 {
        self.belief.iter().map(|v| *v as f64).sum::<f64>() * self.scale
    }

    /// The observation update with a ray scan: `rays[k]` in metres, left to right
    /// in the grid's sense (ray k looks (c − k)·step bins anticlockwise of the
    /// heading in grid θ, c = (V−1)/2; see [`GridGeometry::rays_to_grid_order`]).
    /// The number of rays must be odd. Invalid rays (NaN, negative, wrong count)
    /// are refused and the belief is untouched.
    pub fn update(&mut self, rays: &[f32]) -> Result<UpdateReport> {
        let offs = ray_offsets(rays, self.g.orientations, self.config.ray_step_bins)?;
        let inv_lambda = (1.0 / self.config.lambda) as f32;
        let w = self.active;
        if w.is_empty() {
            self.reset_uniform();
            return Ok(UpdateReport { evidence: 0.0, collapsed: true });
        }
        let (rows, cols, on) = (self.g.rows, self.g.cols, self.g.orientations);
        let n = w.c1 - w.c0;
        let planes = Planes { ptr: self.belief.as_mut_ptr(), len: self.belief.len() };
        let scale = self.scale as f32;
        let thr = self.config.prune_below as f32;
        let allowed = &self.mask.allowed;
        let pool = &self.pool;
        let desdf = &self.desdf;
        let row_stats = |i: usize| -> RowStat {
            let mut lease = pool.lease(2 * n);
            let (acc, lik) = lease.buf.split_at_mut(n);
            let lik = &mut lik[..n];
            let mut st = RowStat::empty();
            let arow = &allowed[i * cols + w.c0..i * cols + w.c1];
            for o in 0..on {
                match desdf.data() {
                    DesdfData::Millimetres(d) => lik_row(d, rows, cols, on, i, w.c0, n, o, &offs, rays, inv_lambda, acc, lik),
                    DesdfData::Metres(d) => lik_row(d, rows, cols, on, i, w.c0, n, o, &offs, rays, inv_lambda, acc, lik),
                }
                // SAFETY: row i of plane o is touched by this task only.
                let b = unsafe { planes.slice((o * rows + i) * cols + w.c0, n) };
                let mut sum = 0f32;
                for j in 0..n {
                    let v = b[j] * lik[j] * scale * arow[j];
                    b[j] = v;
                    sum += v;
                }
                st.sum += sum as f64;
            }
            st
        };
        let stats: Vec<RowStat> = (w.r0..w.r1).into_par_iter().map(row_stats).collect();
        let z: f64 = stats.iter().map(|s| s.sum).sum();
        if !(z.is_finite() && z > 0.0) {
            self.reset_uniform();
            return Ok(UpdateReport { evidence: 0.0, collapsed: true });
        }
        self.scale = 1.0 / z;
        self.prune_and_shrink(thr * z as f32);
        Ok(UpdateReport { evidence: z, collapsed: false })
    }

    /// Zeroes values below `thr` (stored units) inside the active window and
    /// shrinks the window to the rows and columns that still hold mass.
    fn prune_and_shrink(&mut self, thr: f32) {
        let w = self.active;
        let (rows, cols, on) = (self.g.rows, self.g.cols, self.g.orientations);
        let planes = Planes { ptr: self.belief.as_mut_ptr(), len: self.belief.len() };
        let stats: Vec<(usize, RowStat)> = (w.r0..w.r1)
            .into_par_iter()
            .map(|i| {
                let mut st = RowStat::empty();
                for o in 0..on {
                    // SAFETY: row i of plane o is touched by this task only.
                    let b = unsafe { planes.slice((o * rows + i) * cols + w.c0, w.c1 - w.c0) };
                    for (j, v) in b.iter_mut().enumerate() {
                        if *v < thr {
                            *v = 0.0;
                        } else {
                            st.lo = st.lo.min(w.c0 + j);
                            st.hi = st.hi.max(w.c0 + j + 1);
                        }
                    }
                }
                (i, st)
            })
            .collect();
        let mut nw = Window { r0: usize::MAX, r1: 0, c0: usize::MAX, c1: 0 };
        for (i, st) in stats {
            if st.hi > st.lo {
                nw.r0 = nw.r0.min(i);
                nw.r1 = nw.r1.max(i + 1);
                nw.c0 = nw.c0.min(st.lo);
                nw.c1 = nw.c1.max(st.hi);
            }
        }
        self.active = if nw.r1 > nw.r0 { nw } else { Window { r0: 0, r1: 0, c0: 0, c1: 0 } };
    }

    fn bounding_window(&self) -> Window {
        let w = Window { r0: 0, r1: self.g.rows, c0: 0, c1: self.g.cols };
        let mut me = HistogramFilterWindow { belief: &self.belief, g: &self.g };
        me.shrink(w)
    }

    /// The motion update for a grid-frame motion (metres and radians, see
    /// [`GridMotion`]). Call it once per keyframe with the motion accumulated
    /// since the last one. Non-finite motions are refused, leaving the belief as
    /// it was.
    pub fn predict(&mut self, motion: &GridMotion) -> Result<PredictReport> {
        if !motion.is_finite() {
            return Err(Error::invalid("motion", "components must be finite"));
        }
        let (rows, cols, on) = (self.g.rows, self.g.cols, self.g.orientations);
        transition::build(&self.config.transition, motion, self.g.cell_size, on, &mut self.kernels);
        let win = self.active;
        if win.is_empty() {
            self.reset_uniform();
            return Ok(PredictReport { kept: 0.0, collapsed: true });
        }
        let rx = self.kernels.x.iter().map(|k| k.reach()).max().unwrap_or(0) as usize;
        let ry = self.kernels.y.iter().map(|k| k.reach()).max().unwrap_or(0) as usize;
        let wout = win.grow(ry, rx, rows, cols);
        let cells = rows * cols;
        let scale = self.scale as f32;
        let kx = &self.kernels.x;
        let ky = &self.kernels.y;
        let pool = &self.pool;
        // Translation, one orientation plane at a time.
        self.belief.par_chunks_mut(cells).enumerate().for_each(|(o, plane)| {
            let (ncols, nrows_in) = (wout.c1 - wout.c0, win.r1 - win.r0);
            let mut lease = pool.lease(nrows_in * ncols);
            let tmp = &mut lease.buf[..nrows_in * ncols];
            tmp.fill(0.0);
            let k = &kx[o];
            // x-pass: plane rows in `win` → tmp (cols of `wout`).
            for (ri, i) in (win.r0..win.r1).enumerate() {
                let src = &plane[i * cols..(i + 1) * cols];
                let dst = &mut tmp[ri * ncols..(ri + 1) * ncols];
                for (t, &wt) in k.taps.iter().enumerate() {
                    let sh = k.start + t as i64;
                    // dst col j (absolute) takes src col j − sh, both in range.
                    let j_lo = (win.c0 as i64 + sh).max(wout.c0 as i64);
                    let j_hi = (win.c1 as i64 + sh).min(wout.c1 as i64);
                    if j_hi <= j_lo {
                        continue;
                    }
                    let s0 = (j_lo - sh) as usize;
                    let d0 = j_lo as usize - wout.c0;
                    let len = (j_hi - j_lo) as usize;
                    kernels::axpy(&mut dst[d0..d0 + len], &src[s0..s0 + len], wt * scale);
                }
            }
            // y-pass: tmp → plane rows of `wout`.
            for i in wout.r0..wout.r1 {
                plane[i * cols + wout.c0..i * cols + wout.c1].fill(0.0);
            }
            let k = &ky[o];
            for (t, &wt) in k.taps.iter().enumerate() {
                let sh = k.start + t as i64;
                let i_lo = (win.r0 as i64 + sh).max(wout.r0 as i64);
                let i_hi = (win.r1 as i64 + sh).min(wout.r1 as i64);
                for i in i_lo..i_hi {
                    let ri = (i - sh) as usize - win.r0;
                    let i = i as usize;
                    kernels::axpy(&mut plane[i * cols + wout.c0..i * cols + wout.c1], &tmp[ri * ncols..(ri + 1) * ncols], wt);
                }
            }
        });
        // Rotation, per row over all orientations, in column blocks.
        let rot = &self.kernels.rot;
        let planes = Planes { ptr: self.belief.as_mut_ptr(), len: self.belief.len() };
        let allowed = &self.mask.allowed;
        const BLOCK: usize = 256;
        let sums: Vec<f64> = (wout.r0..wout.r1)
            .into_par_iter()
            .map(|i| {
                let mut lease = pool.lease(on * BLOCK * 2);
                let (inp, out) = lease.buf.split_at_mut(on * BLOCK);
                let mut sum = 0f64;
                let mut c = wout.c0;
                while c < wout.c1 {
                    let n = BLOCK.min(wout.c1 - c);
                    for o in 0..on {
                        // SAFETY: row i of every plane is touched by this task only.
                        let b = unsafe { planes.slice((o * rows + i) * cols + c, n) };
                        inp[o * BLOCK..o * BLOCK + n].copy_from_slice(b);
                    }
                    out[..on * BLOCK].fill(0.0);
                    for o in 0..on {
                        let dst = &mut out[o * BLOCK..o * BLOCK + n];
                        for (t, &wt) in rot.taps.iter().enumerate() {
                            let src_o = (o as i64 - rot.start - t as i64).rem_euclid(on as i64) as usize;
                            kernels::axpy(dst, &inp[src_o * BLOCK..src_o * BLOCK + n], wt);
                        }
                    }
                    let arow = &allowed[i * cols + c..i * cols + c + n];
                    for o in 0..on {
                        // SAFETY: as above.
                        let b = unsafe { planes.slice((o * rows + i) * cols + c, n) };
                        let src = &out[o * BLOCK..o * BLOCK + n];
                        let mut s = 0f32;
                        for j in 0..n {
                            let v = src[j] * arow[j];
                            b[j] = v;
                            s += v;
                        }
                        sum += s as f64;
                    }
                    c += n;
                }
                sum
            })
            .collect();
        let z: f64 = sums.iter().sum();
        self.active = wout;
        if !(z.is_finite() && z > 0.0) {
            self.reset_uniform();
            return Ok(PredictReport { kept: 0.0, collapsed: true });
        }
        // Mass kept: the translation kernels sum to 1 per orientation (exact mode), so
        // z relative to the rotation kernel's sum is what stayed inside.
        let rot_sum: f64 = rot.taps.iter().map(|t| *t as f64).sum();
        self.scale = 1.0 / z;
        let thr = (self.config.prune_below * z) as f32;
        self.prune_and_shrink(thr);
        Ok(PredictReport { kept: (z / rot_sum).min(1.0), collapsed: false })
    }

    /// The estimate from the current belief (see [`GridEstimate`]).
    pub fn estimate(&mut self) -> GridEstimate {
        estimate::compute(self)
    }
}

struct HistogramFilterWindow<'a> {
    belief: &'a [f32],
    g: &'a GridGeometry,
}
impl HistogramFilterWindow<'_> {
    fn shrink(&mut self, w: Window) -> Window {
        let (rows, cols) = (self.g.rows, self.g.cols);
        let mut nw = Window { r0: usize::MAX, r1: 0, c0: usize::MAX, c1: 0 };
        for o in 0..self.g.orientations {
            for i in w.r0..w.r1 {
                let row = &self.belief[(o * rows + i) * cols..(o * rows + i + 1) * cols];
                if let Some(first) = row[w.c0..w.c1].iter().position(|v| *v != 0.0) {
                    let last = row[w.c0..w.c1].iter().rposition(|v| *v != 0.0).unwrap();
                    nw.r0 = nw.r0.min(i);
                    nw.r1 = nw.r1.max(i + 1);
                    nw.c0 = nw.c0.min(w.c0 + first);
                    nw.c1 = nw.c1.max(w.c0 + last + 1);
                }
            }
        }
        if nw.r1 > nw.r0 {
            nw
        } else {
            Window { r0: 0, r1: 0, c0: 0, c1: 0 }
        }
    }
}


/// For each ray k (left to right), the orientation offset (c − k)·step mod O of
/// the DESDF plane it is compared with; validates the rays.
fn ray_offsets(rays: &[f32], on: usize, step: usize) -> Result<Vec<usize>> {
    let v = rays.len();
    if v == 0 || v % 2 == 0 || (v - 1) * step >= on {
        return Err(Error::invalid(
            "rays",
            format!("{v} rays: expected an odd number whose span (V − 1) × {step} bins is under {on} orientations"),
        ));
    }
    if let Some(bad) = rays.iter().find(|r| !r.is_finite() || **r < 0.0) {
        return Err(Error::invalid("rays", format!("distances must be finite and non-negative metres, found {bad}")));
    }
    let c = (v as i64 - 1) / 2;
    Ok((0..v).map(|k| ((c - k as i64) * step as i64).rem_euclid(on as i64) as usize).collect())
}

#[derive(Clone, Copy)]
struct RowStat {
    sum: f64,
    lo: usize,
    hi: usize,
}
impl RowStat {
    fn empty() -> Self {
        RowStat { sum: 0.0, lo: usize::MAX, hi: 0 }
    }
}

#[allow(clippy::too_many_arguments)]
#[inline]
fn lik_row<T: Sample>(
    d: &[T],
    rows: usize,
    cols: usize,
    on: usize,
    i: usize,
    c0: usize,
    n: usize,
    o: usize,
    offs: &[usize],
    rays: &[f32],
    inv_lambda: f32,
    acc: &mut [f32],
    lik: &mut [f32],
) {
    let mut planes: [&[T]; 64] = [&[]; 64];
    let v = offs.len().min(64);
    for k in 0..v {
        let po = (o + offs[k]) % on;
        let start = (po * rows + i) * cols + c0;
        planes[k] = &d[start..start + n];
    }
    kernels::likelihood_row(&planes[..v], &rays[..v], inv_lambda, acc, lik);
}

/// The reference's `localize` likelihood volume for one ray scan: (O, rows, cols)
/// values `exp(−Σ_k |rays[k] − D[(o + (c − k)·step) mod O]| / λ)`.
pub fn likelihood_volume(desdf: &Desdf, rays: &[f32], lambda: f64, ray_step_bins: usize) -> Result<Vec<f32>> {
    let g = *desdf.geometry();
    if !(lambda.is_finite() && lambda > 0.0) {
        return Err(Error::invalid("lambda", format!("{lambda} is not a positive number of metres")));
    }
    let offs = ray_offsets(rays, g.orientations, ray_step_bins.max(1))?;
    let (rows, cols, on) = (g.rows, g.cols, g.orientations);
    let mut out = vec![0f32; rows * cols * on];
    let mut acc = vec![0f32; cols];
    let inv = (1.0 / lambda) as f32;
    for o in 0..on {
        for i in 0..rows {
            let dst = &mut out[(o * rows + i) * cols..(o * rows + i + 1) * cols];
            match desdf.data() {
                DesdfData::Millimetres(d) => lik_row(d, rows, cols, on, i, 0, cols, o, &offs, rays, inv, &mut acc, dst),
                DesdfData::Metres(d) => lik_row(d, rows, cols, on, i, 0, cols, o, &offs, rays, inv, &mut acc, dst),
            }
        }
    }
    Ok(out)
}
