//! Depth images from a depth sensor — a phone's LiDAR or time-of-flight
//! camera (ARKit's `sceneDepth`), ARCore's Depth API, a headset's depth
//! camera, a Kinect — turned into the fan's rays: what
//! [`crate::Localizer::push_depth`] takes in place of a photograph, with no
//! network in between.
//!
//! Frames: a depth image holds **z-depth** (metres along the optical axis, not
//! along the pixel's ray) in the OpenCV camera frame of its own
//! [`Intrinsics`] (x right, y down, z forward; pixel (0, 0) the centre of the
//! top-left pixel), as ARKit and ARCore deliver it; gravity is the IMU's in
//! that camera frame, any magnitude, as for a [`crate::CameraFrame`]. A pixel
//! of 0, a negative value or one that is not finite is no measurement, and so
//! is one whose confidence is below the image's minimum, when the image has
//! the sensor's confidence plane ([`DepthImage::with_confidence`]).
//!
//! How a ray is found ([`DepthRays`] holds the settings): gravity levels each
//! measured point into the camera's level frame — forward is the optical axis
//! levelled (the heading the fan is centred on), right, up — where it has a
//! bearing (radians from the heading, positive right, as
//! [`crate::rays::RayFan::angle`]), a horizontal range and a height relative
//! to the camera. Ray k takes the points whose bearing lies within
//! `window_rad` of its angle and bins their ranges (`bin_m`); its length is
//! the farthest range at which the points, of that bin and the next nearer
//! one, rise over at least `wall_span_m`: a **vertical** surface — a wall, a
//! door leaf, a cupboard —, never the floor, a table top or the ceiling, whose
//! points sit at one height for each range. In a room the walls are the
//! farthest vertical thing a ray meets: furniture stands in front of them, and
//! floor and ceiling end at them. Through an open door a ray reads what lies
//! beyond, as the plan's true ray does with the door open. A ray whose window
//! the image does not cover on both sides of its angle, or where no vertical
//! surface is found within `max_range_m` (a long corridor beyond the sensor's
//! reach), is not observed (NaN): the filter leaves it out and takes the
//! others at their own angles.

use crate::camera::Intrinsics;
use crate::error::{Error, Result};
use crate::gravity::Tilt;
use crate::localizer::require_positive;
use crate::rays::RayFan;

/// The pixels of a depth image.
#[derive(Debug, Clone, Copy)]
pub enum DepthPixels<'a> {
    /// Metres as 32-bit floats (ARKit's `sceneDepth.depthMap`, Float32).
    Metres(&'a [f32]),
    /// Millimetres as unsigned 16-bit integers (ARCore's
    /// `acquireDepthImage16Bits`, a Kinect's or a HoloLens's depth PNGs).
    Millimetres(&'a [u16]),
}

/// A borrowed depth image: `width × height` z-depths, row-major, rows
/// `stride` elements apart (not bytes: a `CVPixelBuffer`'s bytes per row
/// divided by 4 for Float32); optionally with the sensor's per-pixel
/// confidence ([`DepthImage::with_confidence`]).
#[derive(Debug, Clone, Copy)]
pub struct DepthImage<'a> {
    pixels: DepthPixels<'a>,
    width: u32,
    height: u32,
    stride: usize,
    confidence: Option<Confidence<'a>>,
}

/// A depth image's confidence plane: one byte a pixel, rows `stride` bytes
/// apart; pixels below `min` hold no measurement.
#[derive(Debug, Clone, Copy)]
struct Confidence<'a> {
    values: &'a [u8],
    stride: usize,
    min: u8,
}

impl<'a> DepthImage<'a> {
    /// A depth image of `pixels`, checked: a non-zero size, `stride ≥ width`
    /// elements, and enough elements for `height` rows. Errors name `depth`.
    pub fn new(
        pixels: DepthPixels<'a>,
        width: u32,
        height: u32,
        stride: usize,
    ) -> Result<DepthImage<'a>> {
        let len = match pixels {
            DepthPixels::Metres(d) => d.len(),
            DepthPixels::Millimetres(d) => d.len(),
        };
        if width == 0 || height == 0 || width > 16384 || height > 16384 {
            return Err(Error::invalid(
                "depth",
                format!("{width} × {height} is not a usable depth image size"),
            ));
        }
        if !plane_fits(len, width as usize, height as usize, stride) {
            return Err(Error::invalid(
                "depth",
                format!(
                    "{len} values with a stride of {stride} cannot hold {width} × {height} pixels (need a stride ≥ {width} and (height − 1) × stride + width values)"
                ),
            ));
        }
        Ok(DepthImage {
            pixels,
            width,
            height,
            stride,
            confidence: None,
        })
    }

    /// This image with the sensor's confidence of each pixel: `values`, one
    /// byte a pixel of the same `width × height`, rows `stride` bytes apart
    /// (≥ width); a pixel whose confidence is below `min` holds no
    /// measurement, as a 0 depth does. The scales are the platforms':
    /// ARKit's `ARDepthData.confidenceMap` (OneComponent8) holds
    /// `ARConfidenceLevel` — 0 low, 1 medium, 2 high: `min` 1 drops the
    /// low-confidence pixels, which ARKit gives at depth edges and on far or
    /// dark surfaces —, ARCore's `acquireRawDepthConfidenceImage` (Y8) 0 to
    /// 255, beside `acquireRawDepthImage16Bits`. `min` 0 keeps every pixel.
    /// Errors name `depth.confidence`.
    pub fn with_confidence(
        self,
        values: &'a [u8],
        stride: usize,
        min: u8,
    ) -> Result<DepthImage<'a>> {
        let (w, h) = (self.width as usize, self.height as usize);
        if !plane_fits(values.len(), w, h, stride) {
            return Err(Error::invalid(
                "depth.confidence",
                format!(
                    "{} values with a stride of {stride} cannot hold the depth image's {w} × {h} confidences (need a stride ≥ {w} and (height − 1) × stride + width values)",
                    values.len()
                ),
            ));
        }
        Ok(DepthImage {
            confidence: Some(Confidence {
                values,
                stride,
                min,
            }),
            ..self
        })
    }

    /// A packed image of metres (`stride = width`).
    pub fn metres(data: &'a [f32], width: u32, height: u32) -> Result<DepthImage<'a>> {
        DepthImage::new(DepthPixels::Metres(data), width, height, width as usize)
    }

    /// A packed image of millimetres (`stride = width`).
    pub fn millimetres(data: &'a [u16], width: u32, height: u32) -> Result<DepthImage<'a>> {
        DepthImage::new(
            DepthPixels::Millimetres(data),
            width,
            height,
            width as usize,
        )
    }

    /// Width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The z-depth at column `u`, row `v`, metres; `None` where the pixel
    /// holds no measurement (0, negative, not finite, or a confidence below
    /// the image's minimum). Panics outside the image.
    pub fn at(&self, u: usize, v: usize) -> Option<f32> {
        if let Some(c) = &self.confidence {
            if c.values[v * c.stride + u] < c.min {
                return None;
            }
        }
        let i = v * self.stride + u;
        let z = match self.pixels {
            DepthPixels::Metres(d) => d[i],
            DepthPixels::Millimetres(d) => d[i] as f32 * 1e-3,
        };
        (z.is_finite() && z > 0.0).then_some(z)
    }
}

/// Whether `len` elements hold `height` rows of `width`, rows `stride`
/// elements apart (the last row unpadded): `stride ≥ width` and
/// `(height − 1) × stride + width ≤ len`; `height ≥ 1`.
fn plane_fits(len: usize, width: usize, height: usize, stride: usize) -> bool {
    let need = (height - 1)
        .checked_mul(stride)
        .and_then(|n| n.checked_add(width));
    stride >= width && need.is_some_and(|need| len >= need)
}

/// One depth frame as the localizer takes it ([`crate::Localizer::push_depth`]).
#[derive(Debug, Clone, Copy)]
pub struct DepthFrame<'a> {
    /// Capture time, seconds (any epoch; must increase from frame to frame).
    pub timestamp_s: f64,
    /// The depth image.
    pub depth: DepthImage<'a>,
    /// Intrinsics of the depth image (its width and height must be the
    /// image's): for ARKit's depth map, the colour camera's scaled to it.
    pub camera: Intrinsics,
    /// IMU gravity in the depth image's camera frame (x right, y down, z
    /// forward), any magnitude.
    pub gravity: [f64; 3],
    /// The camera's height above the floor, metres, when the app knows it
    /// (ARKit's and ARCore's detected floor plane); `None`: found from the
    /// floor the image sees ([`DepthRays::wall_top_above_floor_m`]).
    pub camera_height_m: Option<f64>,
}

impl DepthFrame<'_> {
    /// Checks the image against its intrinsics and the gravity; errors name
    /// `depth`, `camera` or `imu_gravity`.
    pub fn check(&self) -> Result<()> {
        let (w, h) = (self.depth.width(), self.depth.height());
        if (w, h) != (self.camera.width, self.camera.height) {
            return Err(Error::invalid(
                "depth",
                format!(
                    "the depth image is {w} × {h} but its intrinsics are for {} × {}",
                    self.camera.width, self.camera.height
                ),
            ));
        }
        self.camera
            .validate()
            .map_err(|m| Error::invalid("camera", m))?;
        if let Some(h) = self
            .camera_height_m
            .filter(|h| !(h.is_finite() && *h > 0.0))
        {
            return Err(Error::invalid(
                "camera_height_m",
                format!("{h} must be positive"),
            ));
        }
        Tilt::from_gravity(self.gravity).map(|_| ())
    }
}

/// How a depth image becomes rays (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct DepthRays {
    /// Half-width of each ray's window of bearings, radians; at most half
    /// the fan's spacing.
    pub window_rad: f64,
    /// Points nearer than this (horizontally) are ignored, metres.
    pub min_range_m: f64,
    /// Points farther than this are ignored, metres: at most the sensor's
    /// reliable reach (an iPhone's LiDAR about 5 m, ARCore's Depth API 8 m;
    /// the default suits a sensor that returns nothing beyond its reach).
    pub max_range_m: f64,
    /// The range bins, metres.
    pub bin_m: f64,
    /// The height a surface must rise over to count as a wall, metres.
    pub wall_span_m: f64,
    /// The height above the floor a wall must reach, metres: furniture
    /// (desks 0.75 m, counters 0.9 m, sofa backs) stays below it. The floor
    /// is the frame's `camera_height_m` below the camera, or else the lowest
    /// level at least 0.5 m below the camera holding `floor_share` of the
    /// points read.
    pub wall_top_above_floor_m: f64,
    /// See `wall_top_above_floor_m`: a share, 0–1.
    pub floor_share: f64,
    /// Where no floor is known (none in view): the height relative to the
    /// camera a wall must reach, metres (negative: below the camera).
    pub wall_top_m: f64,
    /// The points a wall needs (of those read), in its range bin and the
    /// next nearer one.
    pub min_points: u32,
    /// At most about this many pixels are read a frame: the image is
    /// subsampled evenly above it.
    pub max_points: u32,
    /// How many of the network's rays one of the sensor's counts as when a
    /// photograph and its depth image are fused
    /// ([`crate::Localizer::push_frame_with_depth`]): its term of the
    /// likelihood is taken this many times (1: as one of the network's; the
    /// default 2), from 1 to [`f3loc_core::filter::MAX_RAY_WEIGHT`]; with a
    /// fan of more than 31 rays it is capped at ⌊63 / the fan's rays⌋ (the
    /// filter's 63 terms).
    pub fused_weight: u32,
}

impl Default for DepthRays {
    fn default() -> Self {
        DepthRays {
            window_rad: 2f64.to_radians(),
            min_range_m: 0.2,
            max_range_m: 10.0,
            bin_m: 0.05,
            wall_span_m: 0.3,
            wall_top_above_floor_m: 1.0,
            floor_share: 0.02,
            wall_top_m: -0.3,
            min_points: 10,
            max_points: 40_000,
            fused_weight: 2,
        }
    }
}

/// The most range bins a ray may have (`max_range_m / bin_m`).
const MAX_BINS: usize = 4096;

/// The height cells of a range bin, metres.
const CELL_M: f32 = 0.1;
/// The lowest cell's bottom, metres relative to the camera (64 cells up to
/// 3.2 m above it).
const CELL_LOWEST_M: f32 = -3.2;

/// A vertical surface with more points seen beyond it than this share of its
/// own (and [`MIN_PAST`]) does not end the view: it is not the wall.
const SEEN_PAST: f32 = 0.05;
/// See [`SEEN_PAST`]: a few stray points beyond a wall are allowed.
const MIN_PAST: u32 = 3;

/// How deep a wall's points may reach across a ray's window, as a share of
/// its range: a wall seen at 75° from square across a ±2° window, with margin.
const MAX_WALL_DEPTH: f32 = 0.3;

impl DepthRays {
    /// Checks the settings against the fan `fan`; errors name the field.
    pub fn check(&self, fan: &RayFan) -> Result<()> {
        require_positive(&[
            ("depth.window_rad", self.window_rad),
            ("depth.max_range_m", self.max_range_m),
            ("depth.bin_m", self.bin_m),
            ("depth.wall_span_m", self.wall_span_m),
        ])?;
        if self.window_rad > fan.spacing / 2.0 {
            return Err(Error::invalid(
                "depth.window_rad",
                format!(
                    "{:.2}° is more than half the fan's spacing ({:.2}°): neighbouring rays would share points",
                    self.window_rad.to_degrees(),
                    fan.spacing.to_degrees()
                ),
            ));
        }
        if !(self.min_range_m >= 0.0 && self.min_range_m < self.max_range_m) {
            return Err(Error::invalid(
                "depth.min_range_m",
                format!(
                    "{} must be ≥ 0 and below max_range_m {}",
                    self.min_range_m, self.max_range_m
                ),
            ));
        }
        if self.max_range_m / self.bin_m > MAX_BINS as f64 {
            return Err(Error::invalid(
                "depth.bin_m",
                format!(
                    "{} m bins up to {} m are more than {MAX_BINS}",
                    self.bin_m, self.max_range_m
                ),
            ));
        }
        if !(self.wall_top_m.is_finite() && self.wall_top_above_floor_m.is_finite()) {
            return Err(Error::invalid(
                "depth.wall_top_m",
                "wall_top_m and wall_top_above_floor_m must be finite",
            ));
        }
        if !(self.floor_share > 0.0 && self.floor_share <= 1.0) {
            return Err(Error::invalid(
                "depth.floor_share",
                format!("{} is not in (0, 1]", self.floor_share),
            ));
        }
        if self.min_points == 0 || self.max_points == 0 {
            return Err(Error::invalid(
                "depth.min_points",
                "min_points and max_points must be at least 1",
            ));
        }
        let most = f3loc_core::filter::MAX_RAY_WEIGHT as u32;
        if !(1..=most).contains(&self.fused_weight) {
            return Err(Error::invalid(
                "depth.fused_weight",
                format!("{} is not in 1..={most}", self.fused_weight),
            ));
        }
        Ok(())
    }

    /// [`DepthRays::fused_weight`] as a fan of `rays` rays can take it:
    /// capped so that the fan's terms stay within the filter's 63.
    pub fn fused_weight_for(&self, rays: usize) -> u32 {
        self.fused_weight.min((63 / rays.max(1)) as u32).max(1)
    }

    fn bins(&self) -> usize {
        (self.max_range_m / self.bin_m).ceil() as usize
    }
}

/// One range bin of one ray.
#[derive(Debug, Clone, Copy)]
struct Bin {
    n: u32,
    h_min: f32,
    h_max: f32,
    /// The height cells ([`CELL_M`] each, from [`CELL_LOWEST_M`] relative to
    /// the camera up) holding points, as bits.
    cells: u64,
    /// Σ range, Σ offset, Σ offset², Σ range · offset (offset: the point's
    /// bearing from the ray's angle, radians).
    r: f32,
    o: f32,
    oo: f32,
    ro: f32,
}

impl Bin {
    const EMPTY: Bin = Bin {
        n: 0,
        h_min: f32::INFINITY,
        h_max: f32::NEG_INFINITY,
        cells: 0,
        r: 0.0,
        o: 0.0,
        oo: 0.0,
        ro: 0.0,
    };

    /// The height its points fill without a gap, metres: the longest run of
    /// occupied cells (a wall fills its height; the floor and the ceiling
    /// seen at one range are two thin layers).
    fn rise(&self) -> f32 {
        let (mut m, mut run) = (self.cells, 0u32);
        while m != 0 {
            m &= m << 1;
            run += 1;
        }
        run as f32 * CELL_M
    }

    fn add(&mut self, other: &Bin) {
        self.n += other.n;
        self.h_min = self.h_min.min(other.h_min);
        self.h_max = self.h_max.max(other.h_max);
        self.cells |= other.cells;
        self.r += other.r;
        self.o += other.o;
        self.oo += other.oo;
        self.ro += other.ro;
    }

    /// The range at offset 0 of a line fitted to range against offset (an
    /// oblique wall's range changes across the window), or the mean range
    /// where the offsets do not spread.
    fn range_at_centre(&self) -> f32 {
        let n = self.n as f32;
        let (mr, mo) = (self.r / n, self.o / n);
        let var = self.oo / n - mo * mo;
        if var <= 1e-8 {
            return mr;
        }
        let slope = (self.ro / n - mr * mo) / var;
        mr - slope * mo
    }
}

/// Turns depth frames into rays, keeping its buffers from frame to frame
/// (they grow on the first frame and when the settings grow; nothing is
/// allocated after).
#[derive(Debug, Default, Clone)]
pub struct DepthScanner {
    bins: Vec<Bin>,
    /// Per ray: the smallest and largest bearing offset from its angle among
    /// the points in its window, radians.
    spread: Vec<(f32, f32)>,
    cols: Vec<f32>,
    rows: Vec<f32>,
    /// Points per height band below the camera ([`FLOOR_BAND_M`] each, from
    /// [`FLOOR_NEAREST_M`] down).
    floor: Vec<u32>,
}

/// The floor is looked for this far below the camera and more, metres.
const FLOOR_NEAREST_M: f32 = 0.5;
/// ... down to this far, metres.
const FLOOR_FARTHEST_M: f32 = 2.5;
/// The floor's height bands, metres.
const FLOOR_BAND_M: f32 = 0.02;

impl DepthScanner {
    /// A scanner with empty buffers.
    pub fn new() -> DepthScanner {
        DepthScanner::default()
    }

    /// Writes the fan's `fan.count` rays (horizontal metres from the camera to
    /// the wall, left to right; NaN where not observed) for `frame` into
    /// `out` and returns how many were observed.
    /// Errors on a depth image whose size is not its intrinsics', bad
    /// intrinsics or gravity, or settings [`DepthRays::check`] refuses.
    pub fn rays(
        &mut self,
        frame: &DepthFrame,
        fan: &RayFan,
        cfg: &DepthRays,
        out: &mut [f32],
    ) -> Result<usize> {
        cfg.check(fan)?;
        frame.check()?;
        let (w, h) = (frame.depth.width(), frame.depth.height());
        if out.len() != fan.count {
            return Err(Error::invalid(
                "rays",
                format!("{} outputs for a fan of {}", out.len(), fan.count),
            ));
        }
        let nb = cfg.bins();
        self.bins.clear();
        self.bins.resize(fan.count * nb, Bin::EMPTY);
        self.spread.clear();
        self.spread
            .resize(fan.count, (f32::INFINITY, f32::NEG_INFINITY));
        let bands = ((FLOOR_FARTHEST_M - FLOOR_NEAREST_M) / FLOOR_BAND_M).round() as usize;
        self.floor.clear();
        self.floor.resize(bands, 0);
        let mut read = 0u32;

        // The level frame in the camera's axes: up, forward (the optical
        // axis levelled), right = forward × up.
        let g = frame.gravity;
        let gn = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        let up = [-g[0] / gn, -g[1] / gn, -g[2] / gn];
        let fwd = [-up[2] * up[0], -up[2] * up[1], 1.0 - up[2] * up[2]];
        let fl = (fwd[0] * fwd[0] + fwd[1] * fwd[1] + fwd[2] * fwd[2]).sqrt();
        out.fill(f32::NAN);
        if fl < 0.05 {
            // Looking straight up or down: no heading.
            return Ok(0);
        }
        let fwd = fwd.map(|v| v / fl);
        let right = [
            fwd[1] * up[2] - fwd[2] * up[1],
            fwd[2] * up[0] - fwd[0] * up[2],
            fwd[0] * up[1] - fwd[1] * up[0],
        ];

        // Read every `step`-th pixel in both directions.
        let px = w as f64 * h as f64;
        let step = ((px / cfg.max_points as f64).sqrt().ceil() as usize).max(1);
        let k = &frame.camera;
        self.cols.clear();
        self.cols.extend(
            (0..w as usize)
                .step_by(step)
                .map(|u| ((u as f64 - k.cx) / k.fx) as f32),
        );
        self.rows.clear();
        self.rows.extend(
            (0..h as usize)
                .step_by(step)
                .map(|v| ((v as f64 - k.cy) / k.fy) as f32),
        );
        let f32v = |v: [f64; 3]| v.map(|x| x as f32);
        let (up, fwd, right) = (f32v(up), f32v(fwd), f32v(right));
        let half = (fan.count as f32 - 1.0) / 2.0;
        let spacing = fan.spacing as f32;
        let window = cfg.window_rad as f32;
        let (r_min, r_max) = (cfg.min_range_m as f32, cfg.max_range_m as f32);
        let inv_bin = 1.0 / cfg.bin_m as f32;
        for (j, &yn) in self.rows.iter().enumerate() {
            let v = j * step;
            // The row's part of each level axis: p = z (xn, yn, 1).
            let (a0, b0, h0) = (
                yn * fwd[1] + fwd[2],
                yn * right[1] + right[2],
                yn * up[1] + up[2],
            );
            for (i, &xn) in self.cols.iter().enumerate() {
                let Some(z) = frame.depth.at(i * step, v) else {
                    continue;
                };
                read += 1;
                let height = z * (xn * up[0] + h0);
                let below = -height - FLOOR_NEAREST_M;
                if below >= 0.0 {
                    if let Some(c) = self.floor.get_mut((below / FLOOR_BAND_M) as usize) {
                        *c += 1;
                    }
                }
                let a = z * (xn * fwd[0] + a0);
                if a <= 0.0 {
                    continue;
                }
                let b = z * (xn * right[0] + b0);
                let range = a.hypot(b);
                let bearing = b.atan2(a);
                let ray = (bearing / spacing + half).round();
                if !(0.0..fan.count as f32).contains(&ray) {
                    continue;
                }
                let ray = ray as usize;
                let off = bearing - (ray as f32 - half) * spacing;
                if off.abs() > window {
                    continue;
                }
                let s = &mut self.spread[ray];
                s.0 = s.0.min(off);
                s.1 = s.1.max(off);
                if !(r_min..r_max).contains(&range) {
                    continue;
                }
                let bin = ((range * inv_bin) as usize).min(nb - 1);
                let c = &mut self.bins[ray * nb + bin];
                c.n += 1;
                c.h_min = c.h_min.min(height);
                c.h_max = c.h_max.max(height);
                let cell = (height - CELL_LOWEST_M) / CELL_M;
                if (0.0..64.0).contains(&cell) {
                    c.cells |= 1u64 << (cell as u32);
                }
                c.r += range;
                c.o += off;
                c.oo += off * off;
                c.ro += range * off;
            }
        }

        // The farthest vertical surface of each ray whose window was covered.
        let span = cfg.wall_span_m as f32;
        let floor = match frame.camera_height_m {
            Some(h) => Some(-h as f32),
            None => {
                // The lowest band (with its two neighbours) holding a share.
                let need = (cfg.floor_share * read as f64) as u32;
                let w = |b: usize| {
                    self.floor[b.saturating_sub(1)..(b + 2).min(bands)]
                        .iter()
                        .sum::<u32>()
                };
                (0..bands)
                    .rev()
                    .find(|&b| read > 0 && w(b) > need)
                    .map(|b| -(FLOOR_NEAREST_M + (b as f32 + 0.5) * FLOOR_BAND_M))
            }
        };
        let top = match floor {
            Some(f) => f + cfg.wall_top_above_floor_m as f32,
            None => cfg.wall_top_m as f32,
        };
        for (ray, o) in out.iter_mut().enumerate() {
            let (lo, hi) = self.spread[ray];
            if !(lo < 0.0 && hi > 0.0) {
                continue;
            }
            let bins = &self.bins[ray * nb..(ray + 1) * nb];
            // The farthest bin that, with its nearer neighbour, rises over
            // `wall_span_m` and reaches `top`, and ends the view: a wall
            // hides what is behind it, so next to nothing is seen beyond it
            // in its window. Seen beyond it — over furniture or a box
            // standing in the room, under a door header, past a door jamb
            // into the doorway — the wall lies farther, out of the sensor's
            // reach or returns: the ray is not observed, and no nearer
            // surface is taken for it.
            let mut beyond = 0u32;
            let mut found = None;
            for b in (0..nb).rev() {
                if b + 2 < nb {
                    beyond += bins[b + 2].n;
                }
                let mut both = bins[b];
                if b > 0 {
                    both.add(&bins[b - 1]);
                }
                if bins[b].n > 0
                    && both.n >= cfg.min_points
                    && both.rise() >= span
                    && both.h_max >= top
                {
                    if beyond as f32 <= (both.n as f32 * SEEN_PAST).max(MIN_PAST as f32) {
                        found = Some(b);
                    }
                    break;
                }
            }
            let Some(far) = found else {
                continue;
            };
            // ... and the vertical bins in a row nearer than it: an oblique
            // wall's points spread over several ranges across the window.
            let reach = (far as f32 + 1.0) / inv_bin * MAX_WALL_DEPTH;
            let mut wall = bins[far];
            for b in (0..far).rev() {
                let c = &bins[b];
                if c.n == 0 || (far - b) as f32 / inv_bin > reach || c.rise() < span / 2.0 {
                    break;
                }
                wall.add(c);
            }
            let lo = (far as f32 + 1.0) / inv_bin - reach - cfg.bin_m as f32;
            *o = wall
                .range_at_centre()
                .clamp(lo.max(0.0), (far as f32 + 1.0) / inv_bin);
        }
        Ok(out.iter().filter(|r| r.is_finite()).count())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A camera `height` m above the floor, pitched down by `pitch` (radians),
    /// in a room whose wall straight ahead is `ahead` m away (perpendicular to
    /// the heading) under a `ceiling` m ceiling; a box `box_m` m ahead, 0.8 m
    /// tall, covers the bearings within `box_half` radians of the heading.
    /// Returns the z-depth image and the camera's gravity.
    fn room(
        k: &Intrinsics,
        height: f64,
        pitch: f64,
        ahead: f64,
        ceiling: f64,
        obstacle: Option<(f64, f64)>,
    ) -> (Vec<f32>, [f64; 3]) {
        let (cp, sp) = (pitch.cos(), pitch.sin());
        let mut d = vec![0f32; (k.width * k.height) as usize];
        for v in 0..k.height as usize {
            for u in 0..k.width as usize {
                // The pixel's ray in the camera frame, then in the level frame
                // (forward, right, up): pitch down rotates about x.
                let (xn, yn) = ((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy);
                let (f, r, up) = (cp - yn * sp, xn, -yn * cp - sp);
                let mut t = ahead / f;
                if f <= 0.0 {
                    t = f64::INFINITY;
                }
                if up < 0.0 {
                    t = t.min(height / -up);
                }
                if up > 0.0 {
                    t = t.min((ceiling - height) / up);
                }
                if let Some((dist, half)) = obstacle {
                    let tb = dist / f;
                    if f > 0.0 && (r / f).atan().abs() < half && height + up * tb < 0.8 {
                        t = t.min(tb);
                    }
                }
                // z-depth: the distance along the optical axis.
                d[v * k.width as usize + u] = t as f32;
            }
        }
        (d, [0.0, 9.81 * cp, 9.81 * sp])
    }

    /// A depth frame at time 0 of `depth` with intrinsics `k` and gravity `g`.
    fn at_rest(depth: DepthImage<'_>, k: Intrinsics, g: [f64; 3]) -> DepthFrame<'_> {
        DepthFrame {
            timestamp_s: 0.0,
            depth,
            camera: k,
            gravity: g,
            camera_height_m: None,
        }
    }

    fn camera() -> Intrinsics {
        Intrinsics {
            fx: 200.0,
            fy: 200.0,
            cx: 127.5,
            cy: 95.5,
            width: 256,
            height: 192,
        }
    }

    #[test]
    fn a_wall_ahead_gives_rays_of_its_distance_over_cosine() {
        let k = camera();
        let (d, g) = room(&k, 1.5, 0.2, 3.0, 2.6, None);
        let frame = at_rest(DepthImage::metres(&d, k.width, k.height).unwrap(), k, g);
        let fan = RayFan::default();
        let mut out = vec![0.0; fan.count];
        let n = DepthScanner::new()
            .rays(&frame, &fan, &DepthRays::default(), &mut out)
            .unwrap();
        // 65° across: the rays at ±30° are inside, those at ±40° are not.
        assert_eq!(n, 7, "{out:?}");
        for (kk, r) in out.iter().enumerate() {
            let a = fan.angle(kk);
            if a.abs() < 0.55 {
                let want = 3.0 / a.cos();
                assert!(
                    (*r as f64 - want).abs() < 0.06,
                    "ray {kk}: {r} against {want}"
                );
            } else {
                assert!(r.is_nan(), "ray {kk} outside the view: {r}");
            }
        }
    }

    #[test]
    fn furniture_before_the_wall_and_the_floor_do_not_shorten_rays() {
        let k = camera();
        // A 0.8 m box 1.2 m ahead across ±15°: the wall shows above it.
        let (d, g) = room(&k, 1.5, 0.3, 4.0, 2.6, Some((1.2, 0.26)));
        let frame = at_rest(DepthImage::metres(&d, k.width, k.height).unwrap(), k, g);
        let fan = RayFan::default();
        let mut out = vec![0.0; fan.count];
        DepthScanner::new()
            .rays(&frame, &fan, &DepthRays::default(), &mut out)
            .unwrap();
        assert!((out[5] - 4.0).abs() < 0.06, "{out:?}");
        // Without the wall in range only the box stands vertical: it is
        // furniture (0.8 m tall, below `wall_top_above_floor_m`), not a wall,
        // found from the floor in view and from a given camera height alike.
        let cfg = DepthRays {
            max_range_m: 3.0,
            ..DepthRays::default()
        };
        for h in [None, Some(1.5)] {
            let frame = DepthFrame {
                camera_height_m: h,
                ..frame
            };
            let n = DepthScanner::new()
                .rays(&frame, &fan, &cfg, &mut out)
                .unwrap();
            assert_eq!(n, 0, "{h:?}: {out:?}");
            assert!(out.iter().all(|r| r.is_nan()), "{h:?}: {out:?}");
        }
        // Walls need only reach 0.5 m: the box still ends no view (the floor
        // is seen beyond it, over its top), so it is no wall.
        let low = DepthRays {
            wall_top_above_floor_m: 0.5,
            ..cfg
        };
        let n = DepthScanner::new()
            .rays(&frame, &fan, &low, &mut out)
            .unwrap();
        assert_eq!(n, 0, "{out:?}");
        let bad = DepthFrame {
            camera_height_m: Some(-1.0),
            ..frame
        };
        let e = DepthScanner::new()
            .rays(&bad, &fan, &cfg, &mut out)
            .unwrap_err();
        assert!(e.to_string().contains("camera_height_m"), "{e}");
    }

    #[test]
    fn millimetres_read_as_metres_and_holes_are_skipped() {
        let k = camera();
        let (d, g) = room(&k, 1.4, 0.1, 2.5, 2.5, None);
        let mm: Vec<u16> = d
            .iter()
            .enumerate()
            .map(|(i, z)| {
                if i % 7 == 0 {
                    0
                } else {
                    (z * 1000.0).round() as u16
                }
            })
            .collect();
        let frame = at_rest(
            DepthImage::millimetres(&mm, k.width, k.height).unwrap(),
            k,
            g,
        );
        let fan = RayFan::default();
        let mut out = vec![0.0; fan.count];
        let n = DepthScanner::new()
            .rays(&frame, &fan, &DepthRays::default(), &mut out)
            .unwrap();
        assert_eq!(n, 7);
        assert!((out[5] - 2.5).abs() < 0.05, "{out:?}");
    }

    #[test]
    fn low_confidence_pixels_hold_no_measurement() {
        let k = camera();
        let (clean, g) = room(&k, 1.5, 0.2, 3.0, 2.6, None);
        // The sensor's noise: every third pixel of a strip across the wall
        // ahead read 1.5 times too far, flagged low confidence (ARKit's
        // level 0; the rest 2).
        let mut d = clean.clone();
        let mut conf = vec![2u8; d.len()];
        let w = k.width as usize;
        for v in 10..150 {
            for u in (110..146).filter(|u| (u + v) % 3 == 0) {
                d[v * w + u] *= 1.5;
                conf[v * w + u] = 0;
            }
        }
        let fan = RayFan::default();
        let cfg = DepthRays::default();
        let rays = |img: DepthImage<'_>| {
            let mut out = vec![0.0; fan.count];
            DepthScanner::new()
                .rays(&at_rest(img, k, g), &fan, &cfg, &mut out)
                .unwrap();
            out
        };
        let want = rays(DepthImage::metres(&clean, k.width, k.height).unwrap());
        assert!((want[5] - 3.0).abs() < 0.06, "{want:?}");
        let noisy = DepthImage::metres(&d, k.width, k.height).unwrap();
        let taken = rays(noisy);
        assert!(
            !((taken[5] - 3.0).abs() < 0.06),
            "the noise must spoil the ray ahead when taken: {taken:?}"
        );
        let filtered = rays(noisy.with_confidence(&conf, w, 1).unwrap());
        for (kk, (f, c)) in filtered.iter().zip(&want).enumerate() {
            assert!(
                (f - c).abs() < 0.06 || (f.is_nan() && c.is_nan()),
                "ray {kk}: {f} against the clean image's {c}"
            );
        }
        // min 0 keeps every pixel: the same rays as without the plane, bit for bit.
        let all = rays(noisy.with_confidence(&conf, w, 0).unwrap());
        assert_eq!(
            all.iter().map(|r| r.to_bits()).collect::<Vec<_>>(),
            taken.iter().map(|r| r.to_bits()).collect::<Vec<_>>()
        );
        // A padded plane (rows 260 bytes apart) reads the same pixels.
        let mut padded = vec![0u8; 260 * k.height as usize];
        for v in 0..k.height as usize {
            padded[v * 260..v * 260 + w].copy_from_slice(&conf[v * w..(v + 1) * w]);
        }
        let p = rays(noisy.with_confidence(&padded, 260, 1).unwrap());
        assert_eq!(
            p.iter().map(|r| r.to_bits()).collect::<Vec<_>>(),
            filtered.iter().map(|r| r.to_bits()).collect::<Vec<_>>()
        );
        // A pixel at the minimum is kept, one below it is not.
        let one = DepthImage::metres(&clean[..4], 2, 2).unwrap();
        let levels = [1u8, 0, 2, 1];
        let read = one.with_confidence(&levels, 2, 1).unwrap();
        let seen: Vec<bool> = (0..4).map(|i| read.at(i % 2, i / 2).is_some()).collect();
        assert_eq!(seen, [true, false, true, true]);
        // A plane too small, or with a stride below the width, is refused.
        for (len, stride) in [(conf.len() - 1, w), (conf.len(), w - 1)] {
            let e = noisy.with_confidence(&conf[..len], stride, 1).unwrap_err();
            assert!(e.to_string().contains("depth.confidence"), "{e}");
        }
    }

    #[test]
    fn bad_images_and_settings_are_refused_by_name() {
        let k = camera();
        let d = vec![1f32; 10];
        let e = DepthImage::metres(&d, k.width, k.height).unwrap_err();
        assert!(e.to_string().contains("depth"), "{e}");
        let d = vec![1f32; 100 * 50];
        let frame = at_rest(
            DepthImage::metres(&d, 100, 50).unwrap(),
            k,
            [0.0, 9.81, 0.0],
        );
        let fan = RayFan::default();
        let mut out = vec![0.0; fan.count];
        let mut s = DepthScanner::new();
        let e = s
            .rays(&frame, &fan, &DepthRays::default(), &mut out)
            .unwrap_err();
        assert!(e.to_string().contains("intrinsics"), "{e}");
        let cfg = DepthRays {
            window_rad: 0.2,
            ..DepthRays::default()
        };
        let e = cfg.check(&fan).unwrap_err();
        assert!(e.to_string().contains("depth.window_rad"), "{e}");
        let cfg = DepthRays {
            bin_m: 0.0,
            ..DepthRays::default()
        };
        assert!(cfg
            .check(&fan)
            .unwrap_err()
            .to_string()
            .contains("depth.bin_m"));
    }

    #[test]
    fn straight_down_has_no_heading_and_no_rays() {
        let k = camera();
        let d = vec![1.5f32; (k.width * k.height) as usize];
        let frame = at_rest(
            DepthImage::metres(&d, k.width, k.height).unwrap(),
            k,
            [0.0, 0.0, 9.81],
        );
        let fan = RayFan::default();
        let mut out = vec![0.0; fan.count];
        let n = DepthScanner::new()
            .rays(&frame, &fan, &DepthRays::default(), &mut out)
            .unwrap();
        assert_eq!(n, 0);
        assert!(out.iter().all(|r| r.is_nan()));
    }
}
