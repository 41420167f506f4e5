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

use crate::desdf::Blocking;
use crate::floorplan::{Cell, Floorplan};
use crate::recording::{Intrinsics, RgbImage};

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

/// A renderable scene built from a floorplan.
pub struct Scene {
    map: Floorplan,
    blk: Blocking,
    /// Ceiling height, metres.
    pub ceiling_m: f64,
    /// Furniture boxes.
    pub furniture: Vec<Furniture>,
    wall_colors: Vec<[f32; 3]>,
    floor_color: [f32; 3],
    ceiling_color: [f32; 3],
    floor_pattern: u8,
    seed: u64,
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
        Scene {
            map: map.clone(),
            blk: Blocking::up(map),
            ceiling_m,
            furniture,
            wall_colors,
            floor_color,
            ceiling_color,
            floor_pattern,
            seed,
        }
    }

    /// The floorplan.
    pub fn floorplan(&self) -> &Floorplan {
        &self.map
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
        let [ax, ay, az] = self.axes_of(pose);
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

    fn axes_of(&self, p: &CameraPose) -> [[f64; 3]; 3] {
        p.axes()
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
                .map(|a| crate::geometry::wrap_angle(a - a0))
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

    fn shade(&self, p: &CameraPose, view: &View, d: [f64; 3], exposure: f32) -> [f32; 3] {
        let hn = d[0].hypot(d[1]);
        let norm = (hn * hn + d[2] * d[2]).sqrt();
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
            let heading = d[1].atan2(d[0]).rem_euclid(std::f64::consts::TAU);
            let max_h = if t.is_finite() { t * hn } else { 50.0 };
            // Linear interpolation in the per-frame table (0.044° apart).
            let fi = heading / std::f64::consts::TAU * HEADINGS as f64;
            let (i0, fr) = (fi.floor() as usize % HEADINGS, fi.fract());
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
        let heading = d[1].atan2(d[0]).rem_euclid(std::f64::consts::TAU);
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
        if !t.is_finite() {
            return [0.0; 3];
        }
        let q = [p.x + t * d[0], p.y + t * d[1], p.z + t * d[2]];
        let dist = (t * norm) as f32;
        let (albedo, tex) = match hit {
            1 => (self.floor_color, self.floor_texture(q[0], q[1])),
            2 => (
                self.ceiling_color,
                1.0 - 0.04
                    * unit(hash(
                        ((q[0] * 2.0).floor() as i64 as u64)
                            ^ (((q[1] * 2.0).floor() as i64 as u64) << 20),
                    )),
            ),
            3 => {
                let (cell_x, cell_y) = ((q[0] / 2.0).floor() as i64, (q[1] / 2.0).floor() as i64);
                let k = hash(
                    self.seed
                        ^ (cell_x as u64).wrapping_mul(31)
                        ^ (cell_y as u64).wrapping_mul(1_000_003),
                ) as usize
                    % self.wall_colors.len();
                // A darker skirting board and faint vertical grain.
                let grain = 0.94 + 0.06 * unit(hash(((q[0] + q[1]) * 40.0) as i64 as u64));
                let skirting = if q[2] < 0.1 { 0.6 } else { 1.0 };
                (self.wall_colors[k], grain * skirting)
            }
            _ => (fcol, if fnormal_z { 1.05 } else { 0.85 }),
        };
        // Light from the ceiling above the camera, falling off with distance.
        let light = exposure * (0.35 + 0.65 / (1.0 + 0.04 * dist * dist));
        [
            albedo[0] * tex * light,
            albedo[1] * tex * light,
            albedo[2] * tex * light,
        ]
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
                            (x * 2.0).floor() as i64 as u64
                                ^ (((y * 2.0).floor() as i64 as u64) << 24),
                        ))
                }
            }
            1 => {
                // Wooden boards 0.15 m wide along x.
                let board = (y / 0.15).floor() as i64;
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
    use crate::desdf::{Desdf, DesdfParams};
    use crate::geometry::Pose2;
    use crate::MemoryBudget;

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
        let w = g.grid_to_world(&crate::GridPose {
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
