//! Synthetic camera images from a floorplan: walls extruded to a ceiling,
//! floor and ceiling, furniture boxes that the floorplan does not show,
//! procedural textures, lighting, exposure and sensor noise; and the training
//! label the networks learn, the floorplan depth of every image column.
//!
//! Frames: the world is the floorplan's (x right, y up the image, metres) with
//! z up from the floor. The camera frame is the image's: x right, y down, z
//! forward along the optical axis. [`CameraPose`] gives the camera's position
//! and its heading (yaw, counter-clockwise from +x), pitch (up positive) and roll
//! (clockwise as seen from behind the camera positive).

use rand::{RngExt, SeedableRng};

use f3loc::desdf::Blocking;
use f3loc::floorplan::{Cell, Floorplan};
use f3loc::recording::{Intrinsics, RgbImage};

/// Where the camera is and how it is held. Metres and radians, see the module
/// documentation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraPose {
    /// World x, metres.
    pub x: f64,
    /// World y, metres.
    pub y: f64,
    /// Height above the floor, metres.
    pub z: f64,
    /// Heading of the optical axis projected on the floor, CCW from +x.
    pub yaw: f64,
    /// Elevation of the optical axis, up positive.
    pub pitch: f64,
    /// Rotation about the optical axis; positive turns the image clockwise.
    pub roll: f64,
}

impl CameraPose {
    /// The rotation world_from_camera as columns (camera x, y, z in the world).
    pub fn axes(&self) -> [[f64; 3]; 3] {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        let f = [cp * cy, cp * sy, sp];
        let r0 = [sy, -cy, 0.0];
        // down = forward × right (camera y = z × x).
        let d0 = [
            f[1] * r0[2] - f[2] * r0[1],
            f[2] * r0[0] - f[0] * r0[2],
            f[0] * r0[1] - f[1] * r0[0],
        ];
        let (sr, cr) = self.roll.sin_cos();
        let r = [
            cr * r0[0] + sr * d0[0],
            cr * r0[1] + sr * d0[1],
            cr * r0[2] + sr * d0[2],
        ];
        let d = [
            -sr * r0[0] + cr * d0[0],
            -sr * r0[1] + cr * d0[1],
            -sr * r0[2] + cr * d0[2],
        ];
        [r, d, f]
    }

    /// Gravity (9.81 m/s², pointing down) in the camera frame.
    pub fn gravity_in_camera(&self) -> [f64; 3] {
        let [x, y, z] = self.axes();
        // g_world = (0, 0, −9.81); components along each camera axis.
        [-9.81 * x[2], -9.81 * y[2], -9.81 * z[2]]
    }
}

/// A furniture box standing on the floor: world rectangle and height, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Furniture {
    /// Lower x.
    pub x0: f64,
    /// Lower y.
    pub y0: f64,
    /// Upper x.
    pub x1: f64,
    /// Upper y.
    pub y1: f64,
    /// Height, metres.
    pub height: f64,
    /// Albedo, RGB in [0, 1].
    pub color: [f32; 3],
}

/// Height of a closed door's leaf, metres; the wall continues above it.
const DOOR_HEIGHT_M: f64 = 2.05;

/// A renderable scene built from a floorplan.
pub struct Scene {
    map: Floorplan,
    blk: Blocking,
    /// Per door of the floorplan's door layer, whether it is closed now.
    closed: Vec<bool>,
    any_closed: bool,
    door_color: [f32; 3],
    /// Ceiling height, metres.
    pub ceiling_m: f64,
    /// Furniture boxes.
    pub furniture: Vec<Furniture>,
    wall_colors: Vec<[f32; 3]>,
    floor_color: [f32; 3],
    ceiling_color: [f32; 3],
    floor_pattern: u8,
    seed: u64,
    look: Look,
}

/// How a scene's surfaces are lit and textured, beyond their colours.
///
/// [`Look::classic`] is the simulator's fixed appearance (every recording made
/// before looks existed is rendered with it, byte for byte): light from above
/// the camera that falls off with distance and a wall grain of fixed scale,
/// which a network trained on it learns to read as depth. [`Look::random`]
/// draws each of them per scene — the fall-off (none, towards the camera or
/// away from it), a brightness that varies over the floorplan and with height,
/// per wall the brightness of its 2 m colour cell, the scale and strength of
/// the wall, door, floor and ceiling textures and the skirting — so that no
/// shading or texture statistic stays tied to distance: only geometry predicts
/// depth. Lengths are metres, frequencies per metre, gains multiply the
/// albedo (1 = unchanged).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Look {
    /// Light = `light_base + light_gain / (1 + falloff · d²)`, d the hit's
    /// distance from the camera (metres) along the ray; clamped at 0.05.
    light_base: f32,
    light_gain: f32,
    falloff: f32,
    /// A brightness field over the floorplan: `1 + field_amp · sin(x·kx + φx) ·
    /// sin(y·ky + φy)` (k in radians per metre), times `1 + height_gain ·
    /// (z / ceiling − ½)`.
    field_amp: f32,
    field_k: [f64; 2],
    field_phase: [f64; 2],
    height_gain: f32,
    /// Each wall colour cell's brightness varies by up to ± this.
    wall_cell_amp: f32,
    /// Wall grain: `grain_base + grain_amp · noise` at `grain_freq` cells per
    /// metre along the wall.
    grain_base: f32,
    grain_amp: f32,
    grain_freq: f64,
    /// Door leaf grain across the leaf, cells per metre of height.
    door_grain_freq: f64,
    /// Skirting board height (metres) and its brightness factor.
    skirting_m: f64,
    skirting_gain: f32,
    /// The floor pattern's coordinates are multiplied by this (2 = patterns half
    /// the size).
    floor_scale: f64,
    /// Ceiling panels per metre and their brightness variation.
    ceiling_freq: f64,
    ceiling_amp: f32,
    /// Whether the brightness field, the height gain and the light's floor
    /// apply (false for the classic look, which has none of them).
    varied: bool,
}

impl Look {
    /// The simulator's fixed appearance.
    pub fn classic() -> Look {
        Look {
            light_base: 0.35,
            light_gain: 0.65,
            falloff: 0.04,
            field_amp: 0.0,
            field_k: [0.0; 2],
            field_phase: [0.0; 2],
            height_gain: 0.0,
            wall_cell_amp: 0.0,
            grain_base: 0.94,
            grain_amp: 0.06,
            grain_freq: 40.0,
            door_grain_freq: 60.0,
            skirting_m: 0.1,
            skirting_gain: 0.6,
            floor_scale: 1.0,
            ceiling_freq: 2.0,
            ceiling_amp: 0.04,
            varied: false,
        }
    }

    /// An appearance drawn from `seed` (see the type's documentation).
    pub fn random(seed: u64) -> Look {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed ^ 0x100c_5eed);
        // Log-uniform in [lo, hi].
        let log = |rng: &mut rand_pcg::Pcg64, lo: f64, hi: f64| -> f64 {
            (rng.random_range(lo.ln()..hi.ln())).exp()
        };
        let grain_amp = rng.random_range(0.0f32..0.14);
        let tau = std::f64::consts::TAU;
        // Negative gain: the far walls brighter (a window, a lit hall beyond).
        // The light next to the camera stays at most 1.1 (a lit white wall
        // saturates no more than the classic look's).
        let light_gain = rng.random_range(-0.5f32..0.7);
        let light_base = rng.random_range(0.25f32..0.9).min(1.1 - light_gain);
        Look {
            light_base,
            light_gain,
            falloff: if rng.random_bool(0.25) {
                0.0
            } else {
                log(&mut rng, 0.005, 0.4) as f32
            },
            field_amp: rng.random_range(0.0f32..0.35),
            field_k: [tau / log(&mut rng, 1.0, 8.0), tau / log(&mut rng, 1.0, 8.0)],
            field_phase: [rng.random_range(0.0..tau), rng.random_range(0.0..tau)],
            height_gain: rng.random_range(-0.5f32..0.5),
            wall_cell_amp: rng.random_range(0.0f32..0.3),
            grain_base: 1.0 - grain_amp,
            grain_amp,
            grain_freq: log(&mut rng, 3.0, 200.0),
            door_grain_freq: log(&mut rng, 10.0, 200.0),
            skirting_m: if rng.random_bool(0.2) {
                0.0
            } else {
                rng.random_range(0.04..0.16)
            },
            skirting_gain: rng.random_range(0.4f32..1.3),
            floor_scale: log(&mut rng, 0.4, 2.5),
            ceiling_freq: log(&mut rng, 0.3, 4.0),
            ceiling_amp: rng.random_range(0.0f32..0.12),
            varied: true,
        }
    }
}

/// Which [`Look`] a simulated recording is rendered with.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LookKind {
    /// [`Look::classic`] (the default).
    #[default]
    Classic,
    /// [`Look::random`] drawn from the recording's seed.
    Random,
}

impl LookKind {
    fn is_classic(&self) -> bool {
        *self == LookKind::Classic
    }

    /// The look of a scene drawn from `seed`.
    pub fn look(self, seed: u64) -> Look {
        match self {
            LookKind::Classic => Look::classic(),
            LookKind::Random => Look::random(seed),
        }
    }
}

fn hash(mut x: u64) -> u64 {
    x ^= x >> 33;
    x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
    x ^= x >> 33;
    x = x.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
    x ^ (x >> 33)
}

fn unit(h: u64) -> f32 {
    (h >> 40) as f32 / (1u64 << 24) as f32
}

impl Scene {
    /// A scene over `map`, its appearance and furniture drawn from `seed`:
    /// a ceiling of 2.4–3.2 m, 2–5 wall colours, a floor colour and pattern, and
    /// `furniture_per_100m2` boxes (tables, shelves, sofas) standing in free space
    /// clear of the walls' doors (never on a cell within 0.6 m of a wall opening).
    pub fn new(map: &Floorplan, seed: u64, furniture_per_100m2: f64) -> Scene {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed ^ 0x5eed_f10c);
        let ceiling_m = rng.random_range(2.4..3.2);
        let ncol = rng.random_range(2..=5);
        let pastel = |rng: &mut rand_pcg::Pcg64| {
            let base: f32 = rng.random_range(0.35..0.95);
            [
                (base * rng.random_range(0.75f32..1.0)).min(1.0),
                (base * rng.random_range(0.75f32..1.0)).min(1.0),
                (base * rng.random_range(0.75f32..1.0)).min(1.0),
            ]
        };
        let wall_colors = (0..ncol).map(|_| pastel(&mut rng)).collect();
        let floor_color = pastel(&mut rng);
        let ceiling_color = [0.92, 0.92, 0.9];
        let floor_pattern = rng.random_range(0..3u8);
        let area = map.width_m() * map.height_m() * map.free_fraction();
        let n = (area / 100.0 * furniture_per_100m2).round() as usize;
        let mut furniture = Vec::new();
        let res = map.resolution();
        for _ in 0..n * 20 {
            if furniture.len() >= n {
                break;
            }
            let (w, d) = (rng.random_range(0.4..2.0), rng.random_range(0.4..1.0));
            let h = *[0.45, 0.75, 0.9, 1.8, 2.0]
                .get(rng.random_range(0..5usize))
                .unwrap();
            let (x0, y0) = (
                rng.random_range(0.0..map.width_m() - w),
                rng.random_range(0.0..map.height_m() - d),
            );
            let (bw, bd) = if rng.random_bool(0.5) { (w, d) } else { (d, w) };
            // Every map cell under the box and 0.6 m around it must be free.
            let m = 0.6;
            let mut ok = true;
            let mut y = y0 - m;
            while ok && y <= y0 + bd + m {
                let mut x = x0 - m;
                while x <= x0 + bw + m {
                    match map.world_to_cell(map.origin().x + x, map.origin().y + y) {
                        Some((r, c)) if map.cell(r, c) == Cell::Free => {}
                        _ => {
                            ok = false;
                            break;
                        }
                    }
                    x += res;
                }
                y += res;
            }
            if ok {
                furniture.push(Furniture {
                    x0: map.origin().x + x0,
                    y0: map.origin().y + y0,
                    x1: map.origin().x + x0 + bw,
                    y1: map.origin().y + y0 + bd,
                    height: h,
                    color: pastel(&mut rng),
                });
            }
        }
        let door_color = [
            rng.random_range(0.35f32..0.6),
            rng.random_range(0.2f32..0.4),
            rng.random_range(0.1f32..0.25),
        ];
        Scene {
            map: map.clone(),
            blk: Blocking::up(map),
            closed: vec![false; map.door_count()],
            any_closed: false,
            door_color,
            ceiling_m,
            furniture,
            wall_colors,
            floor_color,
            ceiling_color,
            floor_pattern,
            seed,
            look: Look::classic(),
        }
    }

    /// The same scene rendered with `look`.
    pub fn with_look(mut self, look: Look) -> Scene {
        self.look = look;
        self
    }

    /// The floorplan.
    pub fn floorplan(&self) -> &Floorplan {
        &self.map
    }

    /// Opens and closes the floorplan's doors: `closed[d]` for door `d` of its
    /// door layer (missing entries are open). A closed door is a wooden leaf
    /// filling the doorway: it stops rays, walks and renders like a wall.
    pub fn set_doors_closed(&mut self, closed: &[bool]) {
        let n = self.map.door_count();
        self.closed = (0..n)
            .map(|d| closed.get(d).copied().unwrap_or(false))
            .collect();
        self.any_closed = self.closed.iter().any(|c| *c);
        let c = &self.closed;
        self.blk = Blocking::up(&self.map.with_doors_closed(|d| c[d]));
    }

    /// Per door, whether it is closed now.
    pub fn doors_closed(&self) -> &[bool] {
        &self.closed
    }

    /// The smallest of 12 wall distances (every 30°, up to 3 m) from world
    /// (x, y), metres: how far a walker standing there is from a wall.
    // 0.5236 rather than π/6: the walks a seed gives depend on it.
    #[allow(clippy::approx_constant)]
    pub(crate) fn clearance(&self, x: f64, y: f64) -> f64 {
        (0..12)
            .map(|i| self.wall_distance(x, y, i as f64 * 0.5236, 3.0))
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether world (x, y) is more than 0.3 m outside every furniture box.
    pub(crate) fn clear_of_furniture(&self, x: f64, y: f64) -> bool {
        self.furniture
            .iter()
            .all(|f| x < f.x0 - 0.3 || x > f.x1 + 0.3 || y < f.y0 - 0.3 || y > f.y1 + 0.3)
    }

    /// Distance in metres along the horizontal direction `heading` (CCW from
    /// +x) from world (x, y) to the first floorplan wall, up to `max_m`.
    pub fn wall_distance(&self, x: f64, y: f64, heading: f64, max_m: f64) -> f64 {
        let (lx, ly) = self.map.world_to_local(x, y);
        let res = self.map.resolution();
        let h = heading - self.map.origin().yaw;
        self.blk
            .cast_centre(lx / res, ly / res, h.cos(), h.sin(), max_m / res)
            * res
    }

    /// The floorplan depth of every image column: for the gravity-aligned
    /// image of a camera at `pose` (roll and pitch removed), the depth along the
    /// optical axis of the first floorplan wall seen through the column's centre
    /// (furniture ignored), metres, up to `max_m` (as the reference dataset's
    /// per-column depth).
    pub fn floorplan_depth(
        &self,
        pose: &CameraPose,
        k: &Intrinsics,
        columns: usize,
        max_m: f64,
    ) -> Vec<f32> {
        (0..columns)
            .map(|i| {
                // Column centre in the full-resolution image.
                let u = (i as f64 + 0.5) * k.width as f64 / columns as f64 - 0.5;
                let a = ((u - k.cx) / k.fx).atan();
                let l = self.wall_distance(pose.x, pose.y, pose.yaw - a, max_m / a.cos().max(1e-3));
                ((l * a.cos()).min(max_m)) as f32
            })
            .collect()
    }

    /// Renders the camera's image. `exposure` scales the light (1 = nominal),
    /// `noise` is the standard deviation of the sensor noise in [0, 1] units,
    /// `frame` seeds the noise.
    pub fn render(
        &self,
        pose: &CameraPose,
        k: &Intrinsics,
        exposure: f32,
        noise: f32,
        frame: u64,
    ) -> RgbImage {
        let (w, h) = (k.width as usize, k.height as usize);
        let mut data = vec![0u8; w * h * 3];
        let [ax, ay, az] = pose.axes();
        let view = self.view_from(pose);
        use rayon::prelude::*;
        data.par_chunks_mut(w * 3).enumerate().for_each(|(v, row)| {
            for u in 0..w {
                let xn = (u as f64 + 0.5 - k.cx) / k.fx;
                let yn = (v as f64 + 0.5 - k.cy) / k.fy;
                let d = [
                    ax[0] * xn + ay[0] * yn + az[0],
                    ax[1] * xn + ay[1] * yn + az[1],
                    ax[2] * xn + ay[2] * yn + az[2],
                ];
                let c = self.shade(pose, &view, d, exposure);
                let n = (unit(hash(self.seed ^ (frame << 32) ^ ((v * w + u) as u64))) - 0.5)
                    * 3.46
                    * noise;
                for ch in 0..3 {
                    row[u * 3 + ch] = ((c[ch] + n).clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                }
            }
        });
        RgbImage {
            width: k.width,
            height: k.height,
            data,
        }
    }

    /// The z-depth image a depth sensor at `pose` with intrinsics `k` would
    /// give (a phone's LiDAR: the colour camera's view at a lower
    /// resolution), millimetres, 0 = no measurement: beyond `max_range_m`
    /// (along the pixel's ray), and a share `dropout` of the pixels at
    /// random; Gaussian noise of `noise` times the depth (σ), drawn from
    /// `frame` and the scene's seed.
    pub fn depth_image(
        &self,
        pose: &CameraPose,
        k: &Intrinsics,
        max_range_m: f64,
        noise: f64,
        dropout: f64,
        frame: u64,
    ) -> Vec<u16> {
        let (w, h) = (k.width as usize, k.height as usize);
        let mut out = vec![0u16; w * h];
        let [ax, ay, az] = pose.axes();
        let view = self.view_from(pose);
        use rayon::prelude::*;
        out.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
            for (u, o) in row.iter_mut().enumerate() {
                let xn = (u as f64 - k.cx) / k.fx;
                let yn = (v as f64 - k.cy) / k.fy;
                let d = [
                    ax[0] * xn + ay[0] * yn + az[0],
                    ax[1] * xn + ay[1] * yn + az[1],
                    ax[2] * xn + ay[2] * yn + az[2],
                ];
                let (t, ..) = self.trace(pose, &view, d);
                let len = (1.0 + xn * xn + yn * yn).sqrt();
                let key = self.seed ^ (frame << 32) ^ ((v * w + u) as u64) ^ 0xde97;
                if !t.is_finite() || t * len > max_range_m || (unit(hash(key)) as f64) < dropout {
                    continue;
                }
                // d's component along the optical axis is 1: t is the z-depth.
                let g =
                    (unit(hash(key ^ 1)) + unit(hash(key ^ 2)) + unit(hash(key ^ 3)) - 1.5) * 2.0;
                *o = (t * (1.0 + noise * g as f64) * 1000.0)
                    .round()
                    .clamp(1.0, 65535.0) as u16;
            }
        });
        out
    }

    /// The colour seen along direction `d` (world, not normalised) from the camera.
    /// Per-frame tables: the wall distance for HEADINGS headings around the
    /// camera, and for each of BOX_BINS heading sectors the furniture in it.
    fn view_from(&self, p: &CameraPose) -> View {
        use rayon::prelude::*;
        let walls: Vec<f64> = (0..HEADINGS)
            .into_par_iter()
            .map(|i| {
                self.wall_distance(
                    p.x,
                    p.y,
                    i as f64 * std::f64::consts::TAU / HEADINGS as f64,
                    50.0,
                )
            })
            .collect();
        let mut boxes = vec![Vec::new(); BOX_BINS];
        let sector = std::f64::consts::TAU / BOX_BINS as f64;
        for (bi, f) in self.furniture.iter().enumerate() {
            let corners = [(f.x0, f.y0), (f.x1, f.y0), (f.x0, f.y1), (f.x1, f.y1)];
            let inside = p.x >= f.x0 && p.x <= f.x1 && p.y >= f.y0 && p.y <= f.y1;
            if inside {
                boxes.iter_mut().for_each(|b| b.push(bi));
                continue;
            }
            // The box's angular extent seen from the camera (less than π: the
            // camera is outside it).
            let angs: Vec<f64> = corners
                .iter()
                .map(|(x, y)| (y - p.y).atan2(x - p.x))
                .collect();
            let a0 = angs[0];
            let rel: Vec<f64> = angs
                .iter()
                .map(|a| f3loc::geometry::wrap_angle(a - a0))
                .collect();
            let lo = a0 + rel.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = a0 + rel.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let (b0, b1) = (
                (lo / sector).floor() as i64 - 1,
                (hi / sector).floor() as i64 + 1,
            );
            for b in b0..=b1 {
                boxes[b.rem_euclid(BOX_BINS as i64) as usize].push(bi);
            }
        }
        View { walls, boxes }
    }

    /// What direction `d` (world, not normalised) from the camera meets
    /// first: the ray parameter `t` (the point is `p + t d`), the surface (1
    /// floor, 2 ceiling, 3 wall, 4 furniture) and, on furniture, its colour
    /// and whether it is a top face; `t` infinite when nothing is met.
    fn trace(&self, p: &CameraPose, view: &View, d: [f64; 3]) -> (f64, u8, [f32; 3], bool) {
        let hn = (d[0] * d[0] + d[1] * d[1]).sqrt();
        // The ray's heading in [0, 2π), shared by the wall table and the furniture bins.
        let heading = fast_atan2(d[1], d[0]).rem_euclid(std::f64::consts::TAU);
        // Planes: floor z = 0, ceiling z = H.
        let mut t = f64::INFINITY;
        let mut hit = 0u8; // 1 floor, 2 ceiling, 3 wall, 4 furniture
        if d[2] < -1e-9 {
            t = -p.z / d[2];
            hit = 1;
        } else if d[2] > 1e-9 {
            t = (self.ceiling_m - p.z) / d[2];
            hit = 2;
        }
        // Walls: the floorplan traversal up to where the ray meets floor or ceiling.
        if hn > 1e-9 {
            let max_h = if t.is_finite() { t * hn } else { 50.0 };
            // Linear interpolation in the per-frame table (0.044° apart).
            let fi = heading / std::f64::consts::TAU * HEADINGS as f64;
            let fl = floor(fi);
            let (i0, fr) = (fl as usize % HEADINGS, fi - fl);
            let (w0, w1) = (view.walls[i0], view.walls[(i0 + 1) % HEADINGS]);
            let s = if (w0 - w1).abs() < 0.2 {
                w0 + (w1 - w0) * fr
            } else if fr < 0.5 {
                w0
            } else {
                w1
            };
            if s < max_h {
                t = s / hn;
                hit = 3;
            }
        }
        // Furniture: slab tests.
        let mut fcol = [0f32; 3];
        let mut fnormal_z = false;
        let bin = ((heading / std::f64::consts::TAU * BOX_BINS as f64) as usize).min(BOX_BINS - 1);
        for &bi in &view.boxes[bin] {
            let f = &self.furniture[bi];
            if let Some((tf, top)) = ray_box(p, d, f) {
                if tf < t {
                    t = tf;
                    hit = 4;
                    fcol = f.color;
                    fnormal_z = top;
                }
            }
        }
        (t, hit, fcol, fnormal_z)
    }

    fn shade(&self, p: &CameraPose, view: &View, d: [f64; 3], exposure: f32) -> [f32; 3] {
        let hn = (d[0] * d[0] + d[1] * d[1]).sqrt();
        let norm = (hn * hn + d[2] * d[2]).sqrt();
        let (t, hit, fcol, fnormal_z) = self.trace(p, view, d);
        if !t.is_finite() {
            return [0.0; 3];
        }
        let q = [p.x + t * d[0], p.y + t * d[1], p.z + t * d[2]];
        let dist = (t * norm) as f32;
        let lk = &self.look;
        let (albedo, tex) = match hit {
            1 => (
                self.floor_color,
                self.floor_texture(q[0] * lk.floor_scale, q[1] * lk.floor_scale),
            ),
            2 => (
                self.ceiling_color,
                1.0 - lk.ceiling_amp
                    * unit(hash(
                        (floor(q[0] * lk.ceiling_freq) as i64 as u64)
                            ^ ((floor(q[1] * lk.ceiling_freq) as i64 as u64) << 20),
                    )),
            ),
            3 if q[2] < DOOR_HEIGHT_M
                && self.closed_door_at(q[0] + 0.02 * d[0] / hn, q[1] + 0.02 * d[1] / hn) =>
            {
                // A wooden door leaf with a faint horizontal grain (the wall
                // continues above it).
                let grain = 0.9 + 0.1 * unit(hash((q[2] * lk.door_grain_freq) as i64 as u64));
                (self.door_color, grain)
            }
            3 => {
                // The colour cell (2 m) of a point 2 cm inside the wall: the
                // surface itself lies on the grid, where rounding would flicker.
                let (ix, iy) = (q[0] + 0.02 * d[0] / hn, q[1] + 0.02 * d[1] / hn);
                let (cell_x, cell_y) = (floor(ix / 2.0) as i64, floor(iy / 2.0) as i64);
                let cell = hash(
                    self.seed
                        ^ (cell_x as u64).wrapping_mul(31)
                        ^ (cell_y as u64).wrapping_mul(1_000_003),
                );
                let k = cell as usize % self.wall_colors.len();
                // A darker skirting board and faint vertical grain.
                let grain = lk.grain_base
                    + lk.grain_amp * unit(hash(((q[0] + q[1]) * lk.grain_freq) as i64 as u64));
                let skirting = if q[2] < lk.skirting_m {
                    lk.skirting_gain
                } else {
                    1.0
                };
                let lit = if lk.wall_cell_amp > 0.0 {
                    1.0 + lk.wall_cell_amp * (2.0 * unit(hash(cell ^ 0x11)) - 1.0)
                } else {
                    1.0
                };
                (self.wall_colors[k], grain * skirting * lit)
            }
            _ => (fcol, if fnormal_z { 1.05 } else { 0.85 }),
        };
        // Light from the ceiling above the camera, falling off with distance.
        let mut light =
            exposure * (lk.light_base + lk.light_gain / (1.0 + lk.falloff * dist * dist));
        if lk.varied {
            let field = 1.0
                + lk.field_amp
                    * ((q[0] * lk.field_k[0] + lk.field_phase[0]).sin()
                        * (q[1] * lk.field_k[1] + lk.field_phase[1]).sin())
                        as f32;
            let height = 1.0 + lk.height_gain * ((q[2] / self.ceiling_m) as f32 - 0.5);
            light = (light * field * height).max(0.05 * exposure);
        }
        [
            albedo[0] * tex * light,
            albedo[1] * tex * light,
            albedo[2] * tex * light,
        ]
    }

    /// Whether world (x, y) lies in a closed door.
    fn closed_door_at(&self, x: f64, y: f64) -> bool {
        if !self.any_closed {
            return false;
        }
        match self.map.world_to_cell(x, y) {
            Some((r, c)) => self.map.door_at(r, c).is_some_and(|d| self.closed[d]),
            None => false,
        }
    }

    fn floor_texture(&self, x: f64, y: f64) -> f32 {
        match self.floor_pattern {
            0 => {
                // Tiles of 0.5 m with grout lines.
                let (fx, fy) = ((x * 2.0).fract().abs(), (y * 2.0).fract().abs());
                if fx < 0.03 || fy < 0.03 {
                    0.7
                } else {
                    0.95 + 0.05
                        * unit(hash(
                            floor(x * 2.0) as i64 as u64 ^ ((floor(y * 2.0) as i64 as u64) << 24),
                        ))
                }
            }
            1 => {
                // Wooden boards 0.15 m wide along x.
                let board = floor(y / 0.15) as i64;
                0.8 + 0.2 * unit(hash(board as u64))
                    + 0.05 * ((x * 7.0 + board as f64).sin() as f32)
            }
            _ => {
                0.9 + 0.1
                    * unit(hash(
                        ((x * 10.0) as i64 as u64) ^ (((y * 10.0) as i64 as u64) << 24),
                    ))
            }
        }
    }
}

/// Blurs an RGB image along its rows with a box of `px` pixels (motion blur of a
/// camera turning about its vertical axis); `px` ≤ 1 leaves it unchanged.
pub fn motion_blur_horizontal(img: &mut RgbImage, px: usize) {
    if px <= 1 {
        return;
    }
    let w = img.width as usize;
    let half = px / 2;
    let mut row = vec![0u8; w * 3];
    for line in img.data.chunks_exact_mut(w * 3) {
        row.copy_from_slice(line);
        for ch in 0..3 {
            // Running sum over the clamped window [j − half, j + half].
            let at = |j: i64| row[(j.clamp(0, w as i64 - 1) as usize) * 3 + ch] as u32;
            let mut sum: u32 = (-(half as i64)..=half as i64).map(at).sum();
            let n = (2 * half + 1) as u32;
            for j in 0..w as i64 {
                line[j as usize * 3 + ch] = ((sum + n / 2) / n) as u8;
                sum = sum + at(j + half as i64 + 1) - at(j - half as i64);
            }
        }
    }
}

/// Headings in the per-frame wall-distance table.
const HEADINGS: usize = 8192;
/// Heading sectors of the per-frame furniture lists.
const BOX_BINS: usize = 360;

/// Per-frame lookup tables of [`Scene::render`].
struct View {
    walls: Vec<f64>,
    boxes: Vec<Vec<usize>>,
}

/// Ray (from the camera, direction `d`) against a furniture box; the entry
/// parameter and whether the top face is hit.
/// `x.floor()` without a libm call (baseline x86-64 has no rounding
/// instruction), for |x| < 2⁶³.
#[inline(always)]
fn floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// `y.atan2(x)` to within 2·10⁻⁵ rad (a minimax polynomial for atan on [0, 1]
/// and the octant fix-ups), several times faster than libm's; 0 at the origin.
#[inline(always)]
fn fast_atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    if hi == 0.0 {
        return 0.0;
    }
    let a = lo / hi;
    let s = a * a;
    let mut r = a
        * (0.999_977_26
            + s * (-0.332_623_47
                + s * (0.193_543_46
                    + s * (-0.116_432_87 + s * (0.052_653_32 - s * 0.011_721_20)))));
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 {
        -r
    } else {
        r
    }
}

fn ray_box(p: &CameraPose, d: [f64; 3], f: &Furniture) -> Option<(f64, bool)> {
    let o = [p.x, p.y, p.z];
    let lo = [f.x0, f.y0, 0.0];
    let hi = [f.x1, f.y1, f.height];
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    let mut axis = 0;
    for a in 0..3 {
        if d[a].abs() < 1e-12 {
            if o[a] < lo[a] || o[a] > hi[a] {
                return None;
            }
            continue;
        }
        let (mut ta, mut tb) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        if ta > t0 {
            t0 = ta;
            axis = a;
        }
        t1 = t1.min(tb);
        if t0 > t1 {
            return None;
        }
    }
    if t0 <= 0.0 {
        return None; // inside the box or behind
    }
    Some((t0, axis == 2))
}

#[cfg(test)]
mod tests {
    use super::*;
    use f3loc::VioDelta;

    #[test]
    fn simulated_vio_deltas_reduce_to_the_plane() {
        // A camera walking 1 m along its heading and turning 30° left, tilted.
        let a = CameraPose {
            x: 1.0,
            y: 2.0,
            z: 1.5,
            yaw: 0.3,
            pitch: -0.2,
            roll: 0.1,
        };
        let mut b = a;
        b.x += 0.3f64.cos();
        b.y += 0.3f64.sin();
        b.yaw += 30f64.to_radians();
        b.pitch = 0.15;
        b.roll = -0.05;
        let d = VioDelta::between(&vio_pose_of(&a), &vio_pose_of(&b));
        let m = d.planar(a.gravity_in_camera()).unwrap();
        assert!(
            (m.forward - 1.0).abs() < 1e-9 && m.left.abs() < 1e-9,
            "{m:?}"
        );
        assert!((m.yaw - 30f64.to_radians()).abs() < 1e-9, "{m:?}");
        // Sideways to the left.
        let mut c = a;
        c.x += -(0.3f64.sin()) * 0.5;
        c.y += 0.3f64.cos() * 0.5;
        let m = VioDelta::between(&vio_pose_of(&a), &vio_pose_of(&c))
            .planar(a.gravity_in_camera())
            .unwrap();
        assert!(
            m.forward.abs() < 1e-9 && (m.left - 0.5).abs() < 1e-9,
            "{m:?}"
        );
    }
    use f3loc::desdf::{Desdf, DesdfParams};
    use f3loc::geometry::Pose2;
    use f3loc::MemoryBudget;

    fn room() -> Floorplan {
        let (w, h) = (60, 40);
        let cells = (0..w * h)
            .map(|k| {
                let (r, c) = (k / w, k % w);
                if r < 2 || c < 2 || r >= h - 2 || c >= w - 2 {
                    Cell::Occupied
                } else {
                    Cell::Free
                }
            })
            .collect();
        Floorplan::from_cells("room", w, h, 0.1, Pose2::default(), cells).unwrap()
    }

    fn cam() -> Intrinsics {
        Intrinsics {
            fx: 60.0,
            fy: 60.0,
            cx: 40.0,
            cy: 30.0,
            width: 80,
            height: 60,
        }
    }

    #[test]
    fn fast_atan2_and_floor_match_libm() {
        let mut worst = 0f64;
        for i in 0..2000 {
            for j in 0..50 {
                let a = i as f64 * 0.00314159;
                let r = 0.01 + j as f64 * 0.7;
                let (y, x) = (r * a.sin(), r * a.cos());
                let e = f3loc::geometry::wrap_angle(fast_atan2(y, x) - y.atan2(x)).abs();
                worst = worst.max(e);
            }
        }
        assert!(worst < 2e-5, "{worst}");
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
        for v in [-2.5, -2.0, -0.1, 0.0, 0.3, 1.0, 7.9, -1e9, 1e12] {
            assert_eq!(floor(v), v.floor(), "{v}");
        }
    }

    #[test]
    fn axes_are_orthonormal_and_gravity_points_down() {
        let p = CameraPose {
            x: 0.0,
            y: 0.0,
            z: 1.5,
            yaw: 0.7,
            pitch: 0.2,
            roll: -0.15,
        };
        let a = p.axes();
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| a[i][k] * a[j][k]).sum();
                assert!((dot - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
        let level = CameraPose {
            pitch: 0.0,
            roll: 0.0,
            ..p
        };
        let g = level.gravity_in_camera();
        assert!(
            g[0].abs() < 1e-9 && (g[1] - 9.81).abs() < 1e-9 && g[2].abs() < 1e-9,
            "{g:?}"
        );
        // Pitching up makes gravity point partly backwards (−z).
        assert!(
            CameraPose {
                pitch: 0.3,
                ..level
            }
            .gravity_in_camera()[2]
                < 0.0
        );
    }

    #[test]
    fn floorplan_depth_agrees_with_the_desdf() {
        let map = room();
        let scene = Scene::new(&map, 1, 0.0);
        let d = Desdf::build(
            &map,
            &DesdfParams::default(),
            &MemoryBudget::default(),
            None,
        )
        .unwrap();
        let g = *d.geometry();
        // The camera at the centre of grid cell (20, 30), looking along bin 0 (+x).
        let w = g.grid_to_world(&f3loc::GridPose {
            row: 20.0,
            col: 30.0,
            theta: 0.0,
        });
        let pose = CameraPose {
            x: w.x,
            y: w.y,
            z: 1.5,
            yaw: w.yaw,
            pitch: 0.0,
            roll: 0.0,
        };
        // A camera whose columns sit at the ray angles 0 and ±30°.
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 100.0,
            cy: 50.0,
            width: 201,
            height: 100,
        };
        let depth = scene.floorplan_depth(&pose, &k, 201, 10.0);
        let centre = depth[100] as f64;
        assert!(
            (centre - d.get(20, 30, 0) as f64).abs() < 0.01,
            "{centre} vs {}",
            d.get(20, 30, 0)
        );
        // Column at +30° to the right: bin −3 (clockwise), ray length = depth / cos.
        let u = 100.0 + 100.0 * 30f64.to_radians().tan();
        let col = (u + 0.5 - 0.5).round() as usize;
        let a = ((col as f64 - 100.0) / 100.0).atan();
        let ray = depth[col] as f64 / a.cos();
        let want = d.get(20, 30, 33) as f64;
        assert!((a - 30f64.to_radians()).abs() < 0.01);
        assert!((ray - want).abs() < 0.1, "{ray} vs {want}");
    }

    #[test]
    fn random_looks_untie_brightness_from_distance() {
        // The wall straight ahead 5.3 m and 0.8 m away, its mean brightness in
        // the image centre. The classic look always shows the near wall
        // brighter (that is what a network learns to read as depth); random
        // looks show either, and the ratio varies widely.
        let map = room();
        let at = |x: f64| CameraPose {
            x,
            y: 2.0,
            z: 1.5,
            yaw: 0.0,
            pitch: 0.0,
            roll: 0.0,
        };
        let centre = |im: &RgbImage| {
            let mut sum = 0.0;
            for v in 25..35 {
                for u in 35..45 {
                    let k = (v * 80 + u) * 3;
                    sum += im.data[k..k + 3].iter().map(|c| *c as f64).sum::<f64>();
                }
            }
            sum / 300.0
        };
        let ratio = |scene: &Scene| {
            let near = centre(&scene.render(&at(5.0), &cam(), 1.0, 0.0, 0));
            let far = centre(&scene.render(&at(0.5), &cam(), 1.0, 0.0, 0));
            near / far.max(1.0)
        };
        let classic = Scene::new(&map, 3, 0.0);
        assert_eq!(classic.look, Look::classic());
        assert!(ratio(&classic) > 1.5, "{}", ratio(&classic));
        let ratios: Vec<f64> = (0..60)
            .map(|seed| ratio(&Scene::new(&map, 3, 0.0).with_look(Look::random(seed))))
            .collect();
        let brighter_near = ratios.iter().filter(|r| **r > 1.0).count();
        assert!(
            (15..=45).contains(&brighter_near),
            "near wall brighter in {brighter_near} of 60 random looks"
        );
        assert!(ratios.iter().any(|r| *r < 0.8) && ratios.iter().any(|r| *r > 1.25));
        // A look is a function of its seed.
        assert_eq!(Look::random(7), Look::random(7));
        assert_ne!(Look::random(7), Look::random(8));
    }

    #[test]
    fn render_is_deterministic_and_sees_walls_floor_ceiling() {
        let map = room();
        let scene = Scene::new(&map, 3, 0.0);
        let pose = CameraPose {
            x: 3.0,
            y: 2.0,
            z: 1.5,
            yaw: 0.0,
            pitch: 0.0,
            roll: 0.0,
        };
        let a = scene.render(&pose, &cam(), 1.0, 0.02, 0);
        let b = scene.render(&pose, &cam(), 1.0, 0.02, 0);
        assert_eq!(a, b);
        let px = |u: usize, v: usize| -> [u8; 3] {
            let k = (v * 80 + u) * 3;
            [a.data[k], a.data[k + 1], a.data[k + 2]]
        };
        // Top rows see the ceiling (bright), the middle row the wall, the bottom the floor.
        assert!(px(40, 0).iter().all(|c| *c > 120), "{:?}", px(40, 0));
        assert_ne!(px(40, 30), px(40, 59));
        // Exposure scales brightness.
        let dark = scene.render(&pose, &cam(), 0.3, 0.0, 0);
        let mean =
            |im: &RgbImage| im.data.iter().map(|v| *v as f64).sum::<f64>() / im.data.len() as f64;
        assert!(mean(&dark) < 0.5 * mean(&a));
    }

    #[test]
    fn motion_blur_smooths_rows_and_keeps_the_mean() {
        let w = 64u32;
        let data: Vec<u8> = (0..w * 4 * 3)
            .map(|k| if (k / 3) % 2 == 0 { 200 } else { 20 })
            .collect();
        let mut img = RgbImage {
            width: w,
            height: 4,
            data: data.clone(),
        };
        motion_blur_horizontal(&mut img, 1);
        assert_eq!(img.data, data);
        motion_blur_horizontal(&mut img, 5);
        // The alternating pattern is flattened towards its mean (110) away from the edges.
        for j in 4..60 {
            let v = img.data[j * 3] as i32;
            assert!((v - 110).abs() <= 40, "{j}: {v}");
        }
        let mean = |d: &[u8]| d.iter().map(|v| *v as f64).sum::<f64>() / d.len() as f64;
        assert!((mean(&img.data) - mean(&data)).abs() < 3.0);
    }

    #[test]
    fn furniture_occludes_and_stays_clear_of_walls() {
        let map = room();
        let scene = Scene::new(&map, 9, 40.0);
        assert!(!scene.furniture.is_empty());
        for f in &scene.furniture {
            assert!(
                f.x0 >= 0.8 && f.y0 >= 0.8 && f.x1 <= 5.2 && f.y1 <= 3.2,
                "{f:?}"
            );
        }
        let f = scene.furniture[0];
        // Looking at the box from above it, straight down: the box's top is hit
        // before the floor.
        let cx = 0.5 * (f.x0 + f.x1);
        let cy = 0.5 * (f.y0 + f.y1);
        let p = CameraPose {
            x: cx,
            y: cy,
            z: f.height + 0.5,
            yaw: 0.0,
            pitch: 0.0,
            roll: 0.0,
        };
        let (t, top) = ray_box(&p, [0.0, 0.0, -1.0], &f).unwrap();
        assert!(top && (t - 0.5).abs() < 1e-9);
    }
}

/// Parameters of a simulated recording ([`record`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SimConfig {
    /// Seed of everything random (path, appearance, sensors).
    pub seed: u64,
    /// Number of frames.
    pub frames: usize,
    /// Frames per second (10–30 for phones).
    pub fps: f64,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Image width and height, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Largest roll and pitch wobble, degrees (up to 20).
    pub roll_pitch_deg: f64,
    /// Furniture boxes per 100 m² of free space.
    pub furniture_per_100m2: f64,
    /// Standard deviation of the IMU gravity noise, m/s² per axis.
    pub gravity_noise: f64,
    /// VIO scale error (1 = exact), e.g. 1.02.
    pub vio_scale: f64,
    /// VIO yaw drift, radians per second.
    pub vio_yaw_drift: f64,
    /// VIO position noise, metres per √s (random walk).
    pub vio_noise: f64,
    /// Fraction of the floorplan's doors (its door layer) closed when the
    /// walk starts, in [0, 1] (default 0).
    #[serde(default)]
    pub doors_closed: f64,
    /// Door state changes per minute over the walk (a random door more than
    /// 1.5 m from the camera opens or closes), for long walks (default 0).
    #[serde(default)]
    pub door_changes_per_min: f64,
    /// Plan the walk on the open plan and keep the doors it passes (a door
    /// cell within 0.6 m of the camera) open: `doors_closed` is then the share
    /// of the other doors, and the walk is the one with every door open, so
    /// that walks with and without closed doors compare like for like
    /// (default false: the doors close first and the walk steers around them).
    #[serde(default)]
    pub keep_path_doors_open: bool,
    /// How surfaces are lit and textured (default [`LookKind::Classic`],
    /// which is not written, so that classic recordings stay as they were).
    #[serde(default, skip_serializing_if = "LookKind::is_classic")]
    pub look: LookKind,
    /// A depth sensor's images beside the photographs (the recording's
    /// depth stream); `None` (the default): none, and nothing is written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<SimDepth>,
}

/// A simulated depth sensor (a phone's LiDAR): the colour camera's view at
/// `width` pixels along its longer side (the image's aspect kept: 256 × 192
/// for a 4:3 landscape camera, 192 × 256 for a portrait one), z-depth in
/// millimetres, none beyond `max_range_m` along the pixel's ray, a share
/// `dropout` of the pixels missing, Gaussian noise of `noise` times the
/// depth (σ).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SimDepth {
    /// The depth images' longer side, pixels.
    pub width: u32,
    /// The sensor's reach, metres.
    pub max_range_m: f64,
    /// Relative noise (σ / depth).
    pub noise: f64,
    /// Share of missing pixels, 0–1.
    pub dropout: f64,
}

impl Default for SimDepth {
    /// An iPhone's LiDAR as ARKit gives it: 256 pixels across, 5 m, 1 %, 2 %.
    fn default() -> Self {
        SimDepth {
            width: 256,
            max_range_m: 5.0,
            noise: 0.01,
            dropout: 0.02,
        }
    }
}

impl SimDepth {
    /// The recording's depth stream for the colour camera `k`, checked:
    /// `width` in 8 ..= the image's longer side, `max_range_m` > 0, `noise`
    /// in [0, 0.5), `dropout` in [0, 1); errors name `depth`.
    pub fn stream(&self, k: &Intrinsics) -> f3loc::Result<f3loc::recording::DepthStream> {
        if !(self.width >= 8
            && self.width <= k.width.max(k.height)
            && self.max_range_m > 0.0
            && (0.0..0.5).contains(&self.noise)
            && (0.0..1.0).contains(&self.dropout))
        {
            return Err(f3loc::Error::invalid(
                "depth",
                "width in 8 ..= the image's longer side, max_range_m > 0, noise in [0, 0.5), dropout in [0, 1)",
            ));
        }
        Ok(f3loc::recording::DepthStream {
            camera: self.intrinsics(k),
            scale_m: 1e-3,
        })
    }

    /// Frame `index`'s depth image (millimetres) of `scene` from `pose`
    /// through the colour camera `k`'s view.
    pub fn image(&self, scene: &Scene, pose: &CameraPose, k: &Intrinsics, index: u64) -> Vec<u16> {
        let kd = self.intrinsics(k);
        scene.depth_image(pose, &kd, self.max_range_m, self.noise, self.dropout, index)
    }

    /// The depth images' intrinsics for the colour camera `k` (the same
    /// field of view, pixel centres at integers).
    pub fn intrinsics(&self, k: &Intrinsics) -> Intrinsics {
        let s = self.width as f64 / k.width.max(k.height) as f64;
        let (width, height) = (
            ((k.width as f64 * s).round() as u32).max(1),
            ((k.height as f64 * s).round() as u32).max(1),
        );
        Intrinsics {
            fx: k.fx * s,
            fy: k.fy * s,
            cx: width as f64 / 2.0 - 0.5,
            cy: height as f64 / 2.0 - 0.5,
            width,
            height,
        }
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 0,
            frames: 100,
            fps: 15.0,
            hfov_deg: 106.260_204_708_311_96,
            width: 640,
            height: 480,
            roll_pitch_deg: 10.0,
            furniture_per_100m2: 4.0,
            gravity_noise: 0.05,
            vio_scale: 1.01,
            vio_yaw_drift: 0.2f64.to_radians(),
            vio_noise: 0.005,
            doors_closed: 0.0,
            door_changes_per_min: 0.0,
            keep_path_doors_open: false,
            look: LookKind::Classic,
            depth: None,
        }
    }
}

/// Phone-like cameras for [`phone_camera`]: (name, horizontal field of view in
/// degrees, width, height) — the reference dataset's wide 4:3, the usual main
/// cameras at 4:3 and 16:9 (landscape and portrait), and an ultra-wide.
pub const PHONE_CAMERAS: [(&str, f64, u32, u32); 5] = [
    ("reference-4:3", 106.260_204_708_311_96, 640, 480),
    ("main-4:3", 66.0, 640, 480),
    ("main-16:9", 70.0, 640, 360),
    ("main-16:9-portrait", 42.0, 360, 640),
    ("ultrawide-4:3", 100.0, 640, 480),
];

/// One of [`PHONE_CAMERAS`], chosen by `seed` (so that a set of recordings
/// made with consecutive seeds mixes them): (name, hfov degrees, width, height).
pub fn phone_camera(seed: u64) -> (&'static str, f64, u32, u32) {
    PHONE_CAMERAS[(hash(seed ^ 0x00ca_3e7a) % PHONE_CAMERAS.len() as u64) as usize]
}

/// What [`record`] wrote.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SimSummary {
    /// Frames written.
    pub frames: usize,
    /// Frames rendered per second of wall time.
    pub render_fps: f64,
    /// Length of the walk, metres.
    pub path_m: f64,
}

/// The tracker pose (ARKit/ARCore convention, see `f3loc::recording`) of a
/// camera held as `pose` in a planar tracker frame (X, Y, Z up): world =
/// (X, Z, −Y), camera axes x right, y up, looking along −z.
pub fn vio_pose_of(pose: &CameraPose) -> f3loc::recording::VioPose {
    use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
    let [r, d, f] = pose.axes().map(Vector3::from);
    // The planar frame (X, Y, Z up) in the tracker's world (X, Z, −Y).
    let to_world = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
    // Camera axes x right, y up, z backwards: r, −d, −f.
    let axes = to_world * Matrix3::from_columns(&[r, -d, -f]);
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(axes));
    let position = to_world * Vector3::new(pose.x, pose.y, pose.z);
    f3loc::recording::VioPose::from_isometry(&Isometry3::from_parts(
        Translation3::from(position),
        rotation,
    ))
}

/// How a simulated phone is held: eye height (metres above the floor) and the
/// wobble of its roll and pitch (amplitude, radians, and phases).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Hold {
    pub(crate) height: f64,
    pub(crate) roll_pitch_rad: f64,
    pub(crate) roll_phase: f64,
    pub(crate) pitch_phase: f64,
}

impl Hold {
    /// The camera of a walker at (`x`, `y`) heading `yaw` at time `t` (s).
    pub(crate) fn pose(&self, x: f64, y: f64, yaw: f64, t: f64) -> CameraPose {
        let rp = self.roll_pitch_rad;
        CameraPose {
            x,
            y,
            z: self.height + 0.02 * (t * 11.0).sin(),
            yaw,
            pitch: rp * (0.6 * (t * 0.9 + self.pitch_phase).sin() + 0.4 * (t * 2.3).sin()),
            roll: rp * (0.6 * (t * 0.7 + self.roll_phase).sin() + 0.4 * (t * 1.9).cos()),
        }
    }
}

/// A standard normal deviate (Box–Muller).
pub(crate) fn gauss(rng: &mut rand_pcg::Pcg64) -> f64 {
    let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random_range(0.0..1.0));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The pinhole camera of `cfg` (square pixels, centred principal point).
pub(crate) fn intrinsics_of(cfg: &SimConfig) -> Intrinsics {
    let fx = cfg.width as f64 / 2.0 / (cfg.hfov_deg.to_radians() / 2.0).tan();
    Intrinsics {
        fx,
        fy: fx,
        cx: cfg.width as f64 / 2.0,
        cy: cfg.height as f64 / 2.0,
        width: cfg.width,
        height: cfg.height,
    }
}

/// The IMU's gravity for `pose` with `cfg`'s noise times the standard
/// normal deviates `noise`.
pub(crate) fn imu_gravity(pose: &CameraPose, cfg: &SimConfig, noise: [f64; 3]) -> [f64; 3] {
    let g = pose.gravity_in_camera();
    [
        g[0] + cfg.gravity_noise * noise[0],
        g[1] + cfg.gravity_noise * noise[1],
        g[2] + cfg.gravity_noise * noise[2],
    ]
}

/// The tracker's planar motion for the true motion `m` over `dt` seconds:
/// scale error, position noise (times the deviates `noise`) and yaw drift.
pub(crate) fn vio_motion(
    m: &f3loc::geometry::Motion2,
    cfg: &SimConfig,
    dt: f64,
    noise: [f64; 2],
) -> f3loc::geometry::Motion2 {
    let ns = cfg.vio_noise * dt.sqrt();
    f3loc::geometry::Motion2::new(
        m.forward * cfg.vio_scale + ns * noise[0],
        m.left * cfg.vio_scale + ns * noise[1],
        m.yaw + cfg.vio_yaw_drift * dt,
    )
}

/// Frame `i`'s picture of `scene` from `pose` (exposure `exposure`, the
/// sideways smear of a 1/60 s exposure while turning `dyaw` radians in `dt`
/// seconds) and its labels: the floorplan depth of 40 columns and 11 rays
/// 10° apart, left to right, metres.
pub(crate) fn shoot(
    scene: &Scene,
    pose: &CameraPose,
    k: &Intrinsics,
    exposure: f32,
    i: usize,
    (dyaw, dt): (f64, f64),
) -> (RgbImage, Vec<f32>, Vec<f32>) {
    let mut img = scene.render(pose, k, exposure, 0.015, i as u64);
    let blur_px = (dyaw.abs() / dt * k.fx / 60.0).round() as usize;
    motion_blur_horizontal(&mut img, blur_px);
    let depth = scene.floorplan_depth(pose, k, 40, 15.0);
    let rays = (0..11)
        .map(|j| {
            let a = pose.yaw + (5.0 - j as f64) * 10f64.to_radians();
            scene.wall_distance(pose.x, pose.y, a, 15.0) as f32
        })
        .collect();
    (img, depth, rays)
}

/// The simulated walker's pose and behaviour (walk, turn in place, pause,
/// look around), in world metres and radians (yaw CCW from +x).
#[derive(Clone)]
pub(crate) struct Walker {
    pub(crate) x: f64,
    pub(crate) y: f64,
    pub(crate) yaw: f64,
    /// 0 walk, 1 turn in place, 2 pause, 3 look around.
    mode: u8,
    /// Seconds left in the current mode.
    mode_left: f64,
    /// Walking speed, m/s.
    speed: f64,
    /// Turning rate in place, rad/s.
    turn_rate: f64,
}

impl Walker {
    pub(crate) fn new(x: f64, y: f64, yaw: f64) -> Walker {
        Walker {
            x,
            y,
            yaw,
            mode: 0,
            mode_left: 0.0,
            speed: 1.0,
            turn_rate: 0.0,
        }
    }

    /// Moves one frame of `dt` seconds at time `t` (seconds), steering by
    /// `scene`'s walls, closed doors and furniture; returns the distance
    /// walked forward (metres) and the turn (radians).
    pub(crate) fn advance(
        &mut self,
        rng: &mut rand_pcg::Pcg64,
        scene: &Scene,
        t: f64,
        dt: f64,
    ) -> (f64, f64) {
        if self.mode_left <= 0.0 {
            let pick: f64 = rng.random_range(0.0..1.0);
            (self.mode, self.mode_left) = if pick < 0.6 {
                (0, rng.random_range(2.0..6.0))
            } else if pick < 0.75 {
                (1, rng.random_range(1.0..2.5))
            } else if pick < 0.87 {
                (2, rng.random_range(0.5..2.0))
            } else {
                (3, rng.random_range(2.0..4.0))
            };
            self.speed = rng.random_range(0.7..1.4);
            self.turn_rate = rng.random_range(-1.2..1.2);
        }
        self.mode_left -= dt;
        let (x, y, yaw) = (self.x, self.y, self.yaw);
        let (mut fwd, mut dyaw) = match self.mode {
            0 => (self.speed * dt, rng.random_range(-0.3..0.3) * dt),
            1 => (0.0, self.turn_rate * 1.5 * dt),
            2 => (0.0, 0.0),
            _ => (0.0, 0.8 * (t * 2.0).cos() * dt),
        };
        // Steer away from walls and furniture ahead.
        let ahead = scene.wall_distance(x, y, yaw, 3.0);
        if self.mode == 0 && ahead < 1.2 {
            let left = scene.wall_distance(x, y, yaw + 0.8, 3.0);
            let right = scene.wall_distance(x, y, yaw - 0.8, 3.0);
            dyaw += if left > right { 1.5 } else { -1.5 } * dt;
            if ahead < 0.6 {
                fwd = 0.0;
            }
        }
        let (nx, ny) = (x + fwd * yaw.cos(), y + fwd * yaw.sin());
        if fwd > 0.0 {
            if scene.clearance(nx, ny) > 0.3 && scene.clear_of_furniture(nx, ny) {
                self.x = nx;
                self.y = ny;
            } else {
                // Blocked (a wall beside or furniture ahead): turn towards open space.
                let left = scene.wall_distance(x, y, yaw + 1.2, 3.0);
                let right = scene.wall_distance(x, y, yaw - 1.2, 3.0);
                dyaw += if left > right { 2.5 } else { -2.5 } * dt;
                fwd = 0.0;
            }
        }
        self.yaw = f3loc::geometry::wrap_angle(yaw + dyaw);
        (fwd, dyaw)
    }
}

/// Renders a walk through `map` as a phone would record it into `out` (see
/// `docs/recording-format.md`): human-like motion through free space (walking,
/// turning in place, pausing, looking around), camera height 1.2–1.7 m with roll
/// and pitch wobble, IMU gravity with noise, VIO with scale error, yaw drift and
/// noise, the ground truth, and per frame the labels `depth40` (floorplan depth
/// of 40 columns of the gravity-aligned image, metres) and `rays` (11 floorplan
/// ray lengths 10° apart, left to right, metres).
// The ranges ±3.14 and 0..6.28 rather than ±π and 0..2π: the recordings a
// seed gives depend on them.
#[allow(clippy::approx_constant)]
pub fn record(
    map: &Floorplan,
    cfg: &SimConfig,
    out: &std::path::Path,
) -> f3loc::Result<SimSummary> {
    use f3loc::geometry::Pose2;
    use f3loc::recording::{Frame, Header, ImageFormat, RecordingWriter};
    if !(cfg.fps > 0.0 && cfg.fps <= 120.0)
        || cfg.frames == 0
        || !(cfg.hfov_deg > 10.0 && cfg.hfov_deg < 170.0)
    {
        return Err(f3loc::Error::invalid(
            "config",
            "fps in (0, 120], frames ≥ 1, hfov in (10°, 170°)",
        ));
    }
    if !(0.0..=20.0).contains(&cfg.roll_pitch_deg) {
        return Err(f3loc::Error::invalid(
            "roll_pitch_deg",
            format!("{} is outside 0 ..= 20", cfg.roll_pitch_deg),
        ));
    }
    if !((0.0..=1.0).contains(&cfg.doors_closed)
        && cfg.door_changes_per_min.is_finite()
        && cfg.door_changes_per_min >= 0.0)
    {
        return Err(f3loc::Error::invalid(
            "doors",
            "doors_closed in [0, 1], door_changes_per_min ≥ 0",
        ));
    }
    let look = cfg.look.look(cfg.seed);
    let mut scene = Scene::new(map, cfg.seed, cfg.furniture_per_100m2).with_look(look);
    // Doors draw from their own generator, so that recordings without closed
    // doors are the same as before doors could close.
    let mut door_rng = rand_pcg::Pcg64::seed_from_u64(cfg.seed ^ 0xd00c);
    let door_cells = map.door_cells();
    let door_centres: Vec<(f64, f64)> = door_cells
        .iter()
        .map(|cells| {
            let n = cells.len() as f64;
            let (sx, sy) = cells.iter().fold((0.0, 0.0), |(sx, sy), k| {
                let (x, y) = map.cell_center(k / map.width(), k % map.width());
                (sx + x, sy + y)
            });
            (sx / n, sy / n)
        })
        .collect();
    // With `keep_path_doors_open` the walk is planned on the open plan and the
    // doors are closed after it (below); otherwise they close before the walk
    // starts and it steers around them.
    let keep_path = cfg.keep_path_doors_open && cfg.doors_closed > 0.0;
    // Closes the share `cfg.doors_closed` of the doors in `pool`, drawn in a
    // shuffled order of every door (the same order with or without a path).
    let close_share = |scene: &mut Scene, door_rng: &mut rand_pcg::Pcg64, pool: &[bool]| {
        let n = door_centres.len();
        let mut order: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            order.swap(i, door_rng.random_range(0..=i));
        }
        let eligible = pool.iter().filter(|p| **p).count();
        let k = (cfg.doors_closed * eligible as f64).round() as usize;
        let mut closed = vec![false; n];
        for d in order.into_iter().filter(|d| pool[*d]).take(k) {
            closed[d] = true;
        }
        scene.set_doors_closed(&closed);
    };
    if cfg.doors_closed > 0.0 && !door_centres.is_empty() && !keep_path {
        close_share(&mut scene, &mut door_rng, &vec![true; door_centres.len()]);
    }
    // The scene the walker steers by: the open plan when the walk keeps to
    // the doors it passes, else the scene it is filmed in.
    let open_scene =
        keep_path.then(|| Scene::new(map, cfg.seed, cfg.furniture_per_100m2).with_look(look));
    let mut rng = rand_pcg::Pcg64::seed_from_u64(cfg.seed ^ 0x7a1c);
    let k = intrinsics_of(cfg);
    // Start: a free spot with clearance.
    let mut start = None;
    {
        let steer = open_scene.as_ref().unwrap_or(&scene);
        for _ in 0..10_000 {
            let r = rng.random_range(0..map.height());
            let c = rng.random_range(0..map.width());
            let (x, y) = map.cell_center(r, c);
            if map.cell(r, c) == Cell::Free
                && steer.clearance(x, y) > 0.6
                && steer.clear_of_furniture(x, y)
            {
                start = Some((x, y));
                break;
            }
        }
    }
    let (x0, y0) =
        start.ok_or_else(|| f3loc::Error::invalid("map", "no free spot with 0.6 m clearance"))?;
    let mut walker = Walker::new(x0, y0, rng.random_range(-3.14..3.14));
    let height = rng.random_range(1.2..1.7);
    let dt = 1.0 / cfg.fps;
    let (ph_r, ph_p) = (rng.random_range(0.0..6.28), rng.random_range(0.0..6.28));
    let hold = Hold {
        height,
        roll_pitch_rad: cfg.roll_pitch_deg.to_radians(),
        roll_phase: ph_r,
        pitch_phase: ph_p,
    };
    let mut header = Header::new(k);
    std::fs::create_dir_all(out).map_err(|e| f3loc::Error::io(out, e))?;
    map.save_map_server(out.join("map"), "map")?;
    header.floorplan = Some("map/map.yaml".into());
    header.source = Some(format!("f3loc sim, seed {}", cfg.seed));
    header.extra = Some(serde_json::to_value(cfg).expect("config serialises"));
    header.depth = cfg.depth.map(|d| d.stream(&k)).transpose()?;
    let mut w = RecordingWriter::create(out, &header, ImageFormat::Jpeg(90))?;
    let t0 = std::time::Instant::now();
    let mut path_m = 0.0;
    // VIO state: a planar pose in the tracker frame, started at a random offset.
    let offset = Pose2::new(
        rng.random_range(-5.0..5.0),
        rng.random_range(-5.0..5.0),
        rng.random_range(-3.14..3.14),
    );
    // A frame's sensor noise, drawn in one go after its motion (so that a dry
    // run of the walk stays in step): gravity (3 standard normal deviates),
    // the VIO translation (forward, left) and the exposure.
    let sensor_noise = |rng: &mut rand_pcg::Pcg64| -> ([f64; 3], [f64; 2], f32) {
        let g = [gauss(rng), gauss(rng), gauss(rng)];
        let v = [gauss(rng), gauss(rng)];
        (g, v, rng.random_range(0.7f32..1.3))
    };
    // Doors the walk passes (a door cell within 0.6 m of the camera at some
    // frame) stay open; the share of the others closes.
    let mut on_path = vec![false; door_centres.len()];
    if let Some(open) = open_scene.as_ref().filter(|_| !door_centres.is_empty()) {
        let (mut dry, mut dry_rng) = (walker.clone(), rng.clone());
        let res = map.resolution();
        for i in 0..cfg.frames {
            dry.advance(&mut dry_rng, open, i as f64 * dt, dt);
            sensor_noise(&mut dry_rng);
            for (d, cells) in door_cells.iter().enumerate() {
                on_path[d] = on_path[d]
                    || cells.iter().any(|k| {
                        let (cx, cy) = map.cell_center(k / map.width(), k % map.width());
                        (cx - dry.x).hypot(cy - dry.y) < 0.6 + 0.5 * res
                    });
            }
        }
        let off_path: Vec<bool> = on_path.iter().map(|p| !p).collect();
        close_share(&mut scene, &mut door_rng, &off_path);
    }
    let truth0 = Pose2::new(walker.x, walker.y, walker.yaw);
    let mut vio = offset;
    let mut last_truth = truth0;
    for i in 0..cfg.frames {
        let t = i as f64 * dt;
        if cfg.door_changes_per_min > 0.0
            && !door_centres.is_empty()
            && door_rng.random_bool((cfg.door_changes_per_min * dt / 60.0).min(1.0))
        {
            let d = door_rng.random_range(0..door_centres.len());
            let (dx, dy) = door_centres[d];
            if (dx - walker.x).hypot(dy - walker.y) > 1.5 && !on_path[d] {
                let mut closed = scene.doors_closed().to_vec();
                closed[d] = !closed[d];
                scene.set_doors_closed(&closed);
            }
        }
        let (fwd, dyaw) = walker.advance(&mut rng, open_scene.as_ref().unwrap_or(&scene), t, dt);
        path_m += fwd;
        let (x, y, yaw) = (walker.x, walker.y, walker.yaw);
        let pose = hold.pose(x, y, yaw, t);
        // Sensors.
        let (g_noise, v_noise, exposure) = sensor_noise(&mut rng);
        let gravity = imu_gravity(&pose, cfg, g_noise);
        let truth = Pose2::new(x, y, yaw);
        let mv = vio_motion(&last_truth.motion_to(&truth), cfg, dt, v_noise);
        vio = if i == 0 { offset } else { vio.compose(&mv) };
        last_truth = truth;
        let vio_pose = vio_pose_of(&CameraPose {
            x: vio.x,
            y: vio.y,
            yaw: vio.yaw,
            ..pose
        });
        let (img, depth, rays) = shoot(&scene, &pose, &k, exposure, i, (dyaw, dt));
        let frame = Frame {
            index: 0,
            t,
            image: String::new(),
            gravity,
            vio: vio_pose,
            truth: Some(truth),
            labels: Some(if scene.doors_closed().is_empty() {
                serde_json::json!({ "depth40": depth, "rays": rays, "roll": pose.roll, "pitch": pose.pitch })
            } else {
                let closed: Vec<usize> = (0..scene.doors_closed().len())
                    .filter(|d| scene.doors_closed()[*d])
                    .collect();
                serde_json::json!({ "depth40": depth, "rays": rays, "roll": pose.roll, "pitch": pose.pitch, "doors_closed": closed })
            }),
            depth: None,
        };
        match &cfg.depth {
            Some(d) => w.write_with_depth(frame, &img, &d.image(&scene, &pose, &k, i as u64))?,
            None => w.write(frame, &img)?,
        }
    }
    w.finish()?;
    Ok(SimSummary {
        frames: cfg.frames,
        render_fps: cfg.frames as f64 / t0.elapsed().as_secs_f64(),
        path_m,
    })
}

#[cfg(test)]
mod record_tests {
    use super::*;
    use f3loc::recording::Recording;

    #[test]
    fn vio_pose_round_trips_through_the_planar_reduction() {
        let p = CameraPose {
            x: 1.5,
            y: -2.0,
            z: 1.4,
            yaw: 0.8,
            pitch: 0.1,
            roll: -0.2,
        };
        let v = vio_pose_of(&p);
        let q = v.planar().unwrap();
        assert!(
            (q.x - 1.5).abs() < 1e-9 && (q.y + 2.0).abs() < 1e-9,
            "{q:?}"
        );
        assert!(
            f3loc::geometry::wrap_angle(q.yaw - 0.8).abs() < 1e-9,
            "{q:?}"
        );
        assert!((v.q.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_simulated_recording_reads_back_with_consistent_sensors() {
        let l = crate::layout::generate(&crate::layout::LayoutParams::default(), 2).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let cfg = SimConfig {
            frames: 30,
            width: 160,
            height: 120,
            hfov_deg: 90.0,
            vio_scale: 1.05,
            vio_noise: 0.0,
            vio_yaw_drift: 0.0,
            ..Default::default()
        };
        let s = record(&l.floorplan, &cfg, dir.path()).unwrap();
        assert_eq!(s.frames, 30);
        let r = Recording::open(dir.path()).unwrap();
        let frames: Vec<_> = r.frames().unwrap().collect::<f3loc::Result<_>>().unwrap();
        assert_eq!(frames.len(), 30);
        let map = f3loc::Floorplan::from_yaml(
            r.floorplan_path().unwrap(),
            &f3loc::MemoryBudget::default(),
        )
        .unwrap();
        assert_eq!(map.cells(), l.floorplan.cells());
        let img = r.load_image(&frames[3]).unwrap();
        assert_eq!((img.width, img.height), (160, 120));
        // VIO motion = truth motion × scale, in the body frame.
        let (mut dv, mut dt) = (0.0, 0.0);
        for w in frames.windows(2) {
            let m = w[1].vio.motion_since(&w[0].vio).unwrap();
            let t = w[0].truth.unwrap().motion_to(&w[1].truth.unwrap());
            dv += m.forward.hypot(m.left);
            dt += t.forward.hypot(t.left);
            assert!(f3loc::geometry::wrap_angle(m.yaw - t.yaw).abs() < 1e-6);
        }
        if dt > 0.5 {
            assert!((dv / dt - 1.05).abs() < 1e-3, "scale {}", dv / dt);
        }
        // Gravity points down in the camera: mostly +y.
        for f in &frames {
            assert!(f.gravity[1] > 8.0, "{:?}", f.gravity);
        }
        // Labels: 40 depths and 11 rays.
        let labels = frames[0].labels.as_ref().unwrap();
        assert_eq!(labels["depth40"].as_array().unwrap().len(), 40);
        assert_eq!(labels["rays"].as_array().unwrap().len(), 11);
    }
}
