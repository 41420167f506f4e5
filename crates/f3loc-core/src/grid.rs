//! How a DESDF / filter grid sits on a floorplan and in the world.

use crate::floorplan::Floorplan;
use crate::geometry::{wrap_angle, GridMotion, GridPose, Motion2, Pose2};

/// Where a grid cell's rays start and which way its rows run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Convention {
    /// The reference implementation's: grid rows are the image rows (row 0 at the
    /// top), a cell's rays start at its top-left corner (array coordinates
    /// (r, c)), θ runs from +col towards +row, which is *clockwise* in the world.
    /// The ray caster is the reference's, quirks included (see
    /// `crate::desdf`). For conformance with the reference's arrays.
    Reference,
    /// f3loc's default: grid rows run up the world (row 0 at the bottom of the
    /// image), rays start at the cell's centre, θ runs from +col towards +row,
    /// which is the world's counter-clockwise yaw (minus the map origin's yaw).
    /// Exact grid traversal: the first blocking cell the ray enters.
    Centre,
}

impl std::str::FromStr for Convention {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "reference" => Ok(Convention::Reference),
            "centre" | "center" => Ok(Convention::Centre),
            _ => Err(format!("`{s}` is not a convention (reference, centre)")),
        }
    }
}

impl std::fmt::Display for Convention {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Convention::Reference => "reference",
            Convention::Centre => "centre",
        })
    }
}

/// The geometry of a grid of `rows × cols` cells over a floorplan with
/// `orientations` equal angular bins.
///
/// Grid coordinates: `(row, col)` continuous cell indices, θ from +col towards
/// +row (orientation `o` is θ = o · 2π / orientations). The cell (i, j) is
/// represented by its sample point (where its rays start): the corner (i, j) in
/// the reference convention, the centre (i + ½, j + ½) in the default one.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GridGeometry {
    /// Number of grid rows.
    pub rows: usize,
    /// Number of grid columns.
    pub cols: usize,
    /// Number of orientation bins over 2π.
    pub orientations: usize,
    /// Metres per grid cell.
    pub cell_size: f64,
    /// Map cells per grid cell along each axis (the grid may be coarser than the map).
    pub factor: usize,
    /// The floorplan's height in metres (needed to flip rows for the reference convention).
    pub map_height_m: f64,
    /// The floorplan's map_server origin (world pose of its lower-left corner).
    pub origin: Pose2,
    /// The convention of the grid.
    pub convention: Convention,
}

impl GridGeometry {
    /// The grid of `convention` with cells of `factor` × `factor` map cells over `map`.
    pub fn for_floorplan(
        map: &Floorplan,
        factor: usize,
        orientations: usize,
        convention: Convention,
    ) -> GridGeometry {
        GridGeometry {
            rows: map.height() / factor,
            cols: map.width() / factor,
            orientations,
            cell_size: map.resolution() * factor as f64,
            factor,
            map_height_m: map.height_m(),
            origin: map.origin(),
            convention,
        }
    }

    /// Number of cells (rows × cols).
    pub fn cells(&self) -> usize {
        self.rows * self.cols
    }

    /// The angle step between orientation bins, radians.
    pub fn orientation_step(&self) -> f64 {
        std::f64::consts::TAU / self.orientations as f64
    }

    /// True when θ increases counter-clockwise in the world (the default
    /// convention); false for the reference convention, whose grid is the world's
    /// mirror image (θ clockwise).
    pub fn is_right_handed(&self) -> bool {
        self.convention == Convention::Centre
    }

    fn sample_offset(&self) -> f64 {
        match self.convention {
            Convention::Reference => 0.0,
            Convention::Centre => 0.5,
        }
    }

    /// Map-local position (metres from the floorplan's lower-left corner) of the
    /// continuous grid coordinate (row, col) — where the sample point of cell
    /// (row, col) lies when they are integers.
    pub fn grid_to_local(&self, row: f64, col: f64) -> (f64, f64) {
        let off = self.sample_offset();
        let lx = (col + off) * self.cell_size;
        let ly = match self.convention {
            Convention::Reference => self.map_height_m - (row + off) * self.cell_size,
            Convention::Centre => (row + off) * self.cell_size,
        };
        (lx, ly)
    }

    /// Inverse of [`Self::grid_to_local`].
    pub fn local_to_grid(&self, lx: f64, ly: f64) -> (f64, f64) {
        let off = self.sample_offset();
        let col = lx / self.cell_size - off;
        let row = match self.convention {
            Convention::Reference => (self.map_height_m - ly) / self.cell_size - off,
            Convention::Centre => ly / self.cell_size - off,
        };
        (row, col)
    }

    /// A grid pose as a world pose (metres, yaw CCW from +x).
    pub fn grid_to_world(&self, p: &GridPose) -> Pose2 {
        let (lx, ly) = self.grid_to_local(p.row, p.col);
        let (s, c) = self.origin.yaw.sin_cos();
        let yaw_local = if self.is_right_handed() {
            p.theta
        } else {
            -p.theta
        };
        Pose2 {
            x: self.origin.x + c * lx - s * ly,
            y: self.origin.y + s * lx + c * ly,
            yaw: wrap_angle(self.origin.yaw + yaw_local),
        }
    }

    /// A world pose as a grid pose (inverse of [`Self::grid_to_world`]).
    pub fn world_to_grid(&self, p: &Pose2) -> GridPose {
        let (s, c) = self.origin.yaw.sin_cos();
        let dx = p.x - self.origin.x;
        let dy = p.y - self.origin.y;
        let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
        let (row, col) = self.local_to_grid(lx, ly);
        let yaw_local = wrap_angle(p.yaw - self.origin.yaw);
        let theta = if self.is_right_handed() {
            yaw_local
        } else {
            -yaw_local
        };
        GridPose {
            row,
            col,
            theta: theta.rem_euclid(std::f64::consts::TAU),
        }
    }

    /// A body-frame world motion in this grid's terms (mirrored for a
    /// left-handed grid).
    pub fn motion_to_grid(&self, m: &Motion2) -> GridMotion {
        if self.is_right_handed() {
            GridMotion {
                x: m.forward,
                y: m.left,
                theta: m.yaw,
            }
        } else {
            GridMotion {
                x: m.forward,
                y: -m.left,
                theta: -m.yaw,
            }
        }
    }

    /// Puts a camera's rays (left to right, as [`crate::filter::Rays`] expects
    /// them for a right-handed grid) into this grid's order: reversed for a
    /// left-handed grid, whose θ runs clockwise. Anything kept per ray (its
    /// length in metres, its weight) goes through the same rule, so rays and
    /// their weights stay paired.
    pub fn rays_to_grid_order<T>(&self, rays: &mut [T]) {
        if !self.is_right_handed() {
            rays.reverse();
        }
    }

    /// The continuous grid pose of orientation bin `o` at cell (row, col).
    pub fn cell_pose(&self, row: usize, col: usize, o: usize) -> GridPose {
        GridPose {
            row: row as f64,
            col: col as f64,
            theta: o as f64 * self.orientation_step(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::floorplan::Cell;

    fn map() -> Floorplan {
        Floorplan::from_cells(
            "t",
            10,
            8,
            0.1,
            Pose2::new(5.0, -3.0, 0.4),
            vec![Cell::Free; 80],
        )
        .unwrap()
    }

    #[test]
    fn world_grid_round_trip_both_conventions() {
        for conv in [Convention::Reference, Convention::Centre] {
            let g = GridGeometry::for_floorplan(&map(), 1, 36, conv);
            let p = GridPose {
                row: 3.3,
                col: 7.1,
                theta: 1.2,
            };
            let w = g.grid_to_world(&p);
            let q = g.world_to_grid(&w);
            assert!(
                (p.row - q.row).abs() < 1e-9 && (p.col - q.col).abs() < 1e-9,
                "{conv}"
            );
            assert!(wrap_angle(p.theta - q.theta).abs() < 1e-9, "{conv}");
        }
    }

    #[test]
    fn centre_grid_row_zero_is_the_bottom_row() {
        let m = map();
        let g = GridGeometry::for_floorplan(&m, 1, 36, Convention::Centre);
        let w = g.grid_to_world(&GridPose {
            row: 0.0,
            col: 0.0,
            theta: 0.0,
        });
        let (x, y) = m.cell_center(m.height() - 1, 0);
        assert!((w.x - x).abs() < 1e-12 && (w.y - y).abs() < 1e-12);
        assert!((w.yaw - 0.4).abs() < 1e-12);
    }

    #[test]
    fn reference_grid_is_mirrored() {
        let m =
            Floorplan::from_cells("t", 10, 8, 0.1, Pose2::default(), vec![Cell::Free; 80]).unwrap();
        let g = GridGeometry::for_floorplan(&m, 1, 36, Convention::Reference);
        // θ = +90° points to +row, i.e. down the image: world yaw −90°.
        let w = g.grid_to_world(&GridPose {
            row: 0.0,
            col: 0.0,
            theta: std::f64::consts::FRAC_PI_2,
        });
        assert!((w.yaw + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((w.y - 0.8).abs() < 1e-12 && w.x.abs() < 1e-12);
        let gm = g.motion_to_grid(&Motion2::new(1.0, 0.5, 0.2));
        assert_eq!((gm.x, gm.y, gm.theta), (1.0, -0.5, -0.2));
    }
}
