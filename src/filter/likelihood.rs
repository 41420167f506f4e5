//! The observation likelihood of one ray scan, a grid row at a time.
//!
//! [`Scan`] holds what every row needs (the DESDF, the rays and the plane each
//! is compared with, λ, the door model) and fills the likelihood of one grid
//! row over a run of columns for every orientation, so that the observation
//! update and the fused motion + observation pass share one implementation.

use super::{kernels, DoorModel, FilterConfig, Pool};
use crate::desdf::{Desdf, DesdfData, DoorDistances};
use crate::error::{Error, Result};

/// Largest number of orientation bins the door bookkeeping handles on the stack.
const MAX_ORIENTATIONS: usize = 720;

/// A validated ray scan against a DESDF.
pub(crate) struct Scan<'a> {
    desdf: &'a Desdf,
    rays: &'a [f32],
    /// Per ray k (left to right), the orientation offset of its DESDF plane.
    offs: Vec<usize>,
    inv_lambda: f32,
    doors: Option<&'a DoorDistances>,
    /// Extra cost in metres of the (open, closed) hypothesis.
    penalties: [f32; 2],
}

impl<'a> Scan<'a> {
    /// Validates `rays` (metres, grid order) for `desdf` under `config`.
    pub(crate) fn new(desdf: &'a Desdf, rays: &'a [f32], config: &FilterConfig) -> Result<Self> {
        let on = desdf.geometry().orientations;
        let offs = ray_offsets(rays, on, config.ray_step_bins)?;
        if on > MAX_ORIENTATIONS {
            return Err(Error::invalid(
                "orientations",
                format!("{on} is over {MAX_ORIENTATIONS}"),
            ));
        }
        let doors = match config.doors {
            DoorModel::Open => None,
            _ => desdf.doors().filter(|d| !d.is_empty()),
        };
        let (po, pc) = config.doors.penalties(config.lambda);
        Ok(Scan {
            desdf,
            rays,
            offs,
            inv_lambda: (1.0 / config.lambda) as f32,
            doors,
            penalties: [po, pc],
        })
    }

    /// Floats of pool scratch that [`Scan::row`] leases for `n` columns.
    fn scratch_len(&self, n: usize) -> usize {
        self.desdf.geometry().orientations * n
    }

    /// The likelihood of grid row `i` over columns `c0..c1` for every
    /// orientation: `out[o * n + j]` for column `c0 + j`, `n = c1 − c0`
    /// (`out` at least O·n long).
    pub(crate) fn row(&self, i: usize, c0: usize, c1: usize, pool: &Pool, out: &mut [f32]) {
        let g = self.desdf.geometry();
        let (cols, on) = (g.cols, g.orientations);
        let n = c1 - c0;
        let block = on * cols;
        // The row of every orientation plane in metres (converted once, read V times).
        let mut lease = pool.lease(self.scratch_len(n));
        let conv = &mut lease.buf[..on * n];
        let (src, stride): (&[f32], usize) = match self.desdf.data() {
            DesdfData::Millimetres(d) => {
                for o in 0..on {
                    let at = (i * on + o) * cols;
                    kernels::mm_to_m(&d[at + c0..at + c1], &mut conv[o * n..(o + 1) * n]);
                }
                (&conv[..], n)
            }
            DesdfData::Metres(d) => (&d[i * block + c0..], cols),
        };
        let mut starts = [0usize; 64];
        let v = self.offs.len();
        // Door rows: the distances with the doors closed (metres, dense over
        // the columns) of every orientation plane that has a door in reach
        // here: the open ones with the closed ones written over them. For
        // the best of the two, each such plane becomes the midpoint and the
        // half gap of the two distances (see `likelihood_row_nearest`).
        let mut door_lease = None;
        let mut has = [false; MAX_ORIENTATIONS];
        let nearest = self.penalties == [0.0, 0.0];
        let per_plane = if nearest { 2 * n } else { n };
        if let Some(dd) = self.doors.filter(|d| d.row_has_entries(i, on)) {
            let closed = &mut door_lease.insert(pool.lease(on * per_plane)).buf[..on * per_plane];
            for (p, hp) in has.iter_mut().enumerate().take(on) {
                let (dcols, dmm) = dd.entries(i, p, on);
                let first = dcols.partition_point(|c| (*c as usize) < c0);
                let last = dcols.partition_point(|c| (*c as usize) < c1);
                if first == last {
                    continue;
                }
                *hp = true;
                let open = &src[p * stride..p * stride + n];
                let cp = &mut closed[p * per_plane..(p + 1) * per_plane];
                cp[..n].copy_from_slice(open);
                if nearest {
                    cp[n..].fill(0.0);
                    for (c, mm) in dcols[first..last].iter().zip(&dmm[first..last]) {
                        let j = *c as usize - c0;
                        let (a, b) = (open[j], *mm as f32 * 0.001);
                        cp[j] = 0.5 * (a + b);
                        cp[n + j] = 0.5 * (a - b).abs();
                    }
                } else {
                    for (c, mm) in dcols[first..last].iter().zip(&dmm[first..last]) {
                        cp[*c as usize - c0] = *mm as f32 * 0.001;
                    }
                }
            }
        }
        for o in 0..on {
            for (k, off) in self.offs.iter().enumerate() {
                starts[k] = ((o + off) % on) * stride;
            }
            let lik = &mut out[o * n..(o + 1) * n];
            let mut cst = [usize::MAX; 64];
            for (k, off) in self.offs.iter().enumerate() {
                let p = (o + off) % on;
                if has[p] {
                    cst[k] = p * per_plane;
                }
            }
            match &door_lease {
                Some(mh) if nearest && cst[..v].iter().any(|c| *c != usize::MAX) => {
                    kernels::likelihood_row_nearest(
                        src,
                        &starts[..v],
                        &mh.buf,
                        &cst[..v],
                        self.rays,
                        self.inv_lambda,
                        lik,
                    );
                }
                Some(closed) if cst[..v].iter().any(|c| *c != usize::MAX) => {
                    kernels::likelihood_row_doors(
                        src,
                        &starts[..v],
                        &closed.buf,
                        &cst[..v],
                        self.rays,
                        self.penalties,
                        self.inv_lambda,
                        lik,
                    );
                }
                _ => kernels::likelihood_row(src, &starts[..v], self.rays, self.inv_lambda, lik),
            }
        }
    }
}

/// For each ray k (left to right), the orientation offset (c − k)·step mod O of
/// the DESDF plane it is compared with; validates the rays.
pub(crate) fn ray_offsets(rays: &[f32], on: usize, step: usize) -> Result<Vec<usize>> {
    let v = rays.len();
    if v == 0 || v % 2 == 0 || v > 63 || (v - 1) * step >= on {
        return Err(Error::invalid(
            "rays",
            format!("{v} rays: expected an odd number (at most 63) whose span (V − 1) × {step} bins is under {on} orientations"),
        ));
    }
    if let Some(bad) = rays.iter().find(|r| !r.is_finite() || **r < 0.0) {
        return Err(Error::invalid(
            "rays",
            format!("distances must be finite and non-negative metres, found {bad}"),
        ));
    }
    let c = (v as i64 - 1) / 2;
    Ok((0..v)
        .map(|k| ((c - k as i64) * step as i64).rem_euclid(on as i64) as usize)
        .collect())
}
