//! Rays from per-column depths: the observation the histogram filter takes.
//!
//! An observation model predicts, for each of `columns` equal-width columns of
//! the gravity-aligned image, the floorplan depth (metres, along the optical
//! axis) of the wall seen there. The filter wants `count` rays spaced
//! `spacing` radians apart, centred on the optical axis and ordered left to
//! right (clockwise seen from above), each the *distance* (metres) along its
//! own direction. Ray `k` has the angle `α_k = (k − (count − 1)/2) · spacing`
//! (negative = left); its column is `a0 + tan(α_k) · columns · f_w` (fractional,
//! column centres at integers), its length the linearly interpolated depth
//! there divided by `cos α_k`: the reference implementation's
//! `get_ray_from_depth`.

use crate::camera::Intrinsics;
use crate::error::{Error, Result};

/// Where the columns of a model's output look: the principal point in column
/// units and the focal length over the image width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColumnCamera {
    /// Number of columns.
    pub columns: usize,
    /// Principal point in columns (the reference's `a0`; `(columns − 1)/2` when
    /// centred).
    pub a0: f64,
    /// Focal length divided by the image width (the reference's `F_W`, 3/8).
    pub f_w: f64,
}

impl ColumnCamera {
    /// The columns of a model with camera `k` and `columns` output columns,
    /// each `k.width / columns` pixels wide.
    pub fn from_intrinsics(k: &Intrinsics, columns: usize) -> ColumnCamera {
        let w = k.width as f64;
        ColumnCamera {
            columns,
            a0: (k.cx + 0.5) * columns as f64 / w - 0.5,
            f_w: k.fx / w,
        }
    }

    /// The fractional column of the direction `alpha` (radians from the optical
    /// axis, positive to the right).
    pub fn column_of(&self, alpha: f64) -> f64 {
        self.a0 + alpha.tan() * self.columns as f64 * self.f_w
    }

    /// The direction of (fractional) column `column`: radians from the
    /// optical axis, positive to the right; the inverse of
    /// [`ColumnCamera::column_of`].
    pub fn angle_of(&self, column: f64) -> f64 {
        ((column - self.a0) / (self.columns as f64 * self.f_w)).atan()
    }
}

/// A fan of rays: `count` rays `spacing` radians apart, centred on the optical
/// axis, left to right. The reference: 11 rays, 10°.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct RayFan {
    /// Number of rays.
    pub count: usize,
    /// Angle between neighbouring rays, radians.
    pub spacing: f64,
    /// On a camera frame, a ray is used only where the camera saw its
    /// column: at least this fraction (0–1) of the column's pixels observed
    /// in the gravity-aligned model image ([`RayFan::observed_count`]). A
    /// phone camera narrower than the model's 106° sees only the fan's middle
    /// (±30° of ±50° at 64°); the network's depths for the unseen columns are
    /// guesses, and the filter then takes the centred rays up to the first
    /// unseen one on either side. 0 uses every ray whatever was seen (the
    /// reference's behaviour).
    pub min_coverage: f64,
}

impl Default for RayFan {
    fn default() -> Self {
        RayFan {
            count: 11,
            spacing: 10f64.to_radians(),
            min_coverage: DEFAULT_MIN_COVERAGE,
        }
    }
}

/// The default [`RayFan::min_coverage`]: a ray's column must be a fifth
/// observed (the share a 64° 4:3 camera's view leaves is about half).
pub const DEFAULT_MIN_COVERAGE: f64 = 0.2;

impl RayFan {
    /// The angle of ray `k`, radians from the optical axis, positive right.
    pub fn angle(&self, k: usize) -> f64 {
        (k as f64 - (self.count as f64 - 1.0) / 2.0) * self.spacing
    }

    /// How many of the fan's rays a camera frame observed, centred: writes
    /// each ray's coverage (the observed fraction, 0–1, of the pixels of the
    /// model column its direction falls in; 0 outside the columns) into
    /// `coverage` (`count` values, left to right) and returns the largest
    /// odd `2m + 1 ≤ count` whose rays all reach [`RayFan::min_coverage`]
    /// (0 when the centre ray does not; `count` when `min_coverage` is 0).
    /// `mask`: the gravity-aligned model image's observability, `width ×
    /// height` row-major, 1 = observed; `cam`: its columns.
    pub fn observed_count(
        &self,
        mask: &[f32],
        width: usize,
        height: usize,
        cam: &ColumnCamera,
        coverage: &mut [f32],
    ) -> Result<usize> {
        if mask.len() != width * height || width < cam.columns || coverage.len() != self.count {
            return Err(Error::invalid(
                "mask",
                format!(
                    "a {}-value mask for {width} × {height} pixels and {} columns, {} coverages for a fan of {}",
                    mask.len(),
                    cam.columns,
                    coverage.len(),
                    self.count
                ),
            ));
        }
        let per = width as f64 / cam.columns as f64;
        for (k, c) in coverage.iter_mut().enumerate() {
            let a = self.angle(k);
            let w = cam.column_of(a);
            *c = if a.abs() >= std::f64::consts::FRAC_PI_2
                || !(-0.5..cam.columns as f64 - 0.5).contains(&w)
            {
                0.0
            } else {
                // The pixels of the model column the ray's direction falls in.
                let col = (w.round() as usize).min(cam.columns - 1);
                let x0 = (col as f64 * per).round() as usize;
                let x1 = (((col + 1) as f64 * per).round() as usize).clamp(x0 + 1, width);
                let seen: f32 = mask
                    .chunks_exact(width)
                    .map(|row| row[x0..x1].iter().sum::<f32>())
                    .sum();
                seen / ((x1 - x0) * height.max(1)) as f32
            };
        }
        if self.min_coverage <= 0.0 {
            return Ok(self.count);
        }
        let centre = (self.count - 1) / 2;
        let ok = |k: usize| coverage[k] as f64 >= self.min_coverage;
        if !ok(centre) {
            return Ok(0);
        }
        let m = (1..=centre)
            .take_while(|&j| ok(centre - j) && ok(centre + j))
            .count();
        Ok(2 * m + 1)
    }

    /// Checks that every ray of the fan falls inside the columns of `cam`.
    pub fn check_fits(&self, cam: &ColumnCamera) -> Result<()> {
        let last = (cam.columns - 1) as f64;
        for k in [0, self.count - 1] {
            let a = self.angle(k);
            let c = cam.column_of(a);
            if a.abs() >= std::f64::consts::FRAC_PI_2 || !(0.0..=last).contains(&c) {
                return Err(Error::invalid(
                    "rays",
                    format!(
                        "a ray at {:.1}° falls at column {c:.2}, outside the model's {} columns: the camera's field of view is too narrow for {} rays {:.1}° apart",
                        a.to_degrees(),
                        cam.columns,
                        self.count,
                        self.spacing.to_degrees()
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Writes the fan's ray lengths (metres, left to right) from the column
    /// depths `depth` (metres, left to right, `cam.columns` of them) into
    /// `out` (`count` values). Errors when the sizes disagree; a ray that falls
    /// outside the columns is NaN, as the reference's (a model whose camera
    /// cannot hold the fan is refused when loaded, see [`RayFan::check_fits`]).
    pub fn from_depths(&self, depth: &[f32], cam: &ColumnCamera, out: &mut [f32]) -> Result<()> {
        if depth.len() != cam.columns || out.len() != self.count {
            return Err(Error::invalid(
                "depth",
                format!(
                    "{} column depths for {} columns and {} rays for a fan of {}",
                    depth.len(),
                    cam.columns,
                    out.len(),
                    self.count
                ),
            ));
        }
        for (k, o) in out.iter_mut().enumerate() {
            let a = self.angle(k);
            let w = cam.column_of(a);
            if !(0.0..=(cam.columns - 1) as f64).contains(&w)
                || a.abs() >= std::f64::consts::FRAC_PI_2
            {
                *o = f32::NAN;
                continue;
            }
            let i = (w.floor() as usize).min(cam.columns - 2);
            let t = w - i as f64;
            let d = depth[i] as f64 * (1.0 - t) + depth[i + 1] as f64 * t;
            *o = (d / a.cos()) as f32;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flat_wall_gives_rays_of_depth_over_cosine() {
        let cam = ColumnCamera {
            columns: 40,
            a0: 19.5,
            f_w: 0.375,
        };
        let fan = RayFan::default();
        let mut out = [0f32; 11];
        fan.from_depths(&[2.0; 40], &cam, &mut out).unwrap();
        assert!((out[5] - 2.0).abs() < 1e-6);
        assert!((out[0] - (2.0 / 50f64.to_radians().cos()) as f32).abs() < 1e-5);
        assert_eq!(out[0], out[10]);
        // A 60° field of view cannot hold ±50°.
        let narrow = ColumnCamera { f_w: 0.866, ..cam };
        assert!(fan.check_fits(&narrow).is_err());
        fan.from_depths(&[2.0; 40], &narrow, &mut out).unwrap();
        assert!(out[0].is_nan() && out[5] == 2.0);
        let e = fan.from_depths(&[2.0; 39], &cam, &mut out).unwrap_err();
        assert_eq!(e.argument(), Some("depth"), "{e}");
    }

    #[test]
    fn the_observed_count_is_the_centred_rays_whose_columns_were_seen() {
        let k = Intrinsics {
            fx: 60.0,
            fy: 60.0,
            cx: 79.5,
            cy: 59.5,
            width: 160,
            height: 120,
        };
        let cam = ColumnCamera::from_intrinsics(&k, 40);
        let fan = RayFan::default();
        let (w, h) = (160, 120);
        let mut cov = [0f32; 11];
        // Everything seen: every ray, each fully covered.
        let all = vec![1f32; w * h];
        assert_eq!(fan.observed_count(&all, w, h, &cam, &mut cov).unwrap(), 11);
        assert!(cov.iter().all(|&c| c == 1.0), "{cov:?}");
        // A level 64° camera: pixels within ±32° and the rows it reaches.
        let half = 32f64.to_radians().tan() * k.fx;
        let rows = 0.75 * half;
        let narrow: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64 - k.cx, (i / w) as f64 - k.cy);
                (x.abs() <= half && y.abs() <= rows) as u8 as f32
            })
            .collect();
        assert_eq!(
            fan.observed_count(&narrow, w, h, &cam, &mut cov).unwrap(),
            7
        );
        assert!(cov[5] > 0.4 && cov[5] < 0.55, "{cov:?}");
        assert!(
            cov[0] == 0.0 && cov[1] == 0.0 && cov[9] == 0.0 && cov[10] == 0.0,
            "{cov:?}"
        );
        // Seen on one side only: the fan is cut where either side stops.
        let left: Vec<f32> = (0..w * h)
            .map(|i| ((i % w) as f64 <= k.cx + 0.1 * half) as u8 as f32)
            .collect();
        assert_eq!(fan.observed_count(&left, w, h, &cam, &mut cov).unwrap(), 1);
        // Nothing at the centre: no ray; coverage 0 takes them all.
        let none = vec![0f32; w * h];
        assert_eq!(fan.observed_count(&none, w, h, &cam, &mut cov).unwrap(), 0);
        let every = RayFan {
            min_coverage: 0.0,
            ..fan
        };
        assert_eq!(
            every.observed_count(&none, w, h, &cam, &mut cov).unwrap(),
            11
        );
        // Sizes that do not fit are refused.
        let e = fan
            .observed_count(&all[1..], w, h, &cam, &mut cov)
            .unwrap_err();
        assert_eq!(e.argument(), Some("mask"), "{e}");
        assert!(fan
            .observed_count(&all, w, h, &cam, &mut cov[..10])
            .is_err());
    }

    #[test]
    fn intrinsics_give_the_reference_columns() {
        let k = Intrinsics {
            fx: 240.0,
            fy: 240.0,
            cx: 319.5,
            cy: 239.5,
            width: 640,
            height: 480,
        };
        let c = ColumnCamera::from_intrinsics(&k, 40);
        assert!((c.a0 - 19.5).abs() < 1e-12 && (c.f_w - 0.375).abs() < 1e-12);
    }
}
