//! Occupancy floorplans: loading, validation and the world frame.
//!
//! A [`Floorplan`] is a grid of [`Cell`]s stored in the image's row order (row 0 is
//! the top row of the PNG) with a resolution in metres per cell and the
//! map_server origin: the world pose of the lower-left corner of the lower-left
//! pixel. The world frame has x to the right of the image and y up the image, in
//! metres; yaw is counter-clockwise from +x.
//!
//! Two sources are understood:
//! * a ROS map_server YAML (`image`, `resolution`, `origin: [x, y, yaw]`, `negate`,
//!   `occupied_thresh`, `free_thresh`, `mode: trinary | scale | raw`), see
//!   [`Floorplan::from_yaml`];
//! * a bare PNG with a resolution, as the reference implementation's maps are
//!   (255 = free, anything darker = occupied), see [`Floorplan::from_png`].

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::geo::{Georeference, LatLon};
use crate::geometry::Pose2;

/// What one floorplan cell holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Cell {
    /// Free space: a camera may stand here and rays pass.
    Free = 0,
    /// A wall or other obstacle drawn in the floorplan: rays stop here.
    Occupied = 1,
    /// Unknown (map_server's grey, or a transparent pixel): rays stop here (the
    /// floorplan says nothing about it) and no probability is ever put here.
    Unknown = 2,
}

/// Limits applied while loading maps and building structures on them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemoryBudget {
    /// The most memory, in bytes, that a floorplan together with its DESDF and
    /// one histogram filter on it may need. Maps that would need more are refused
    /// before anything large is allocated.
    pub max_bytes: u64,
    /// The number of orientations assumed when estimating a DESDF's and a
    /// filter's size at load time (the DESDF builder checks again with its own).
    pub orientations: usize,
    /// The DESDF cell size, metres, assumed at load time (default 0.1; never
    /// finer than the map's resolution): a floor localized on a coarse grid
    /// (`f3loc::large_floor`) loads with its coarse cell.
    pub desdf_cell_m: f64,
}

impl Default for MemoryBudget {
    /// 1 GiB and 36 orientations.
    fn default() -> Self {
        MemoryBudget {
            max_bytes: 1 << 30,
            orientations: 36,
            desdf_cell_m: 0.1,
        }
    }
}

impl MemoryBudget {
    /// Bytes per map cell of the floorplan, its DESDF (u16 per orientation) and a
    /// histogram filter (f32 per orientation plus a few per-cell planes), at
    /// `orientations` orientations and `cells_per_desdf_cell` map cells per DESDF cell.
    pub(crate) fn bytes_for(&self, map_cells: u64, desdf_cells: u64, orientations: usize) -> u64 {
        map_cells * 2 + desdf_cells * (orientations as u64 * 6 + 16)
    }

    pub(crate) fn check(&self, what: impl FnOnce() -> String, needed: u64) -> Result<()> {
        if needed > self.max_bytes {
            return Err(Error::MemoryBudget {
                what: what(),
                needed_mb: needed as f64 / 1e6,
                budget_mb: self.max_bytes as f64 / 1e6,
            });
        }
        Ok(())
    }
}

/// How map_server interprets pixel values (`mode` in the YAML).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapMode {
    /// Occupied above `occupied_thresh`, free below `free_thresh`, unknown between.
    Trinary,
    /// As trinary for our purposes: values between the thresholds are unknown.
    Scale,
    /// The pixel value is the occupancy in percent (0–100); other values are unknown.
    Raw,
}

/// An occupancy floorplan with its place in the world.
#[derive(Debug, Clone)]
pub struct Floorplan {
    name: String,
    width: usize,
    height: usize,
    resolution: f64,
    origin: Pose2,
    cells: Vec<Cell>,
    /// The door layer: per cell (image row order) 0 for no door, else the
    /// 1-based index of the door (a 4-connected group of door cells). Empty when
    /// the map has no door layer.
    door_ids: Vec<u32>,
    doors: usize,
    /// Where the world frame lies on Earth, when known.
    georeference: Option<Georeference>,
    /// The venue level this plan is of (its IMDF id), when known.
    level: Option<String>,
}

#[derive(serde::Deserialize)]
struct MapYaml {
    image: Option<String>,
    resolution: Option<serde_yaml::Value>,
    origin: Option<Vec<serde_yaml::Value>>,
    #[serde(default)]
    negate: Option<serde_yaml::Value>,
    occupied_thresh: Option<serde_yaml::Value>,
    free_thresh: Option<serde_yaml::Value>,
    mode: Option<String>,
    /// f3loc's door layer: a mask image beside the YAML.
    doors: Option<String>,
    /// f3loc's door layer: the grey value that marks door cells in `image`.
    door_value: Option<serde_yaml::Value>,
    /// f3loc: the world frame's place on Earth.
    georeference: Option<serde_yaml::Value>,
    /// f3loc: the venue level of the plan.
    level: Option<serde_yaml::Value>,
}

fn yaml_number(path: &Path, field: &'static str, v: &serde_yaml::Value) -> Result<f64> {
    v.as_f64().ok_or_else(|| Error::MapField {
        path: path.to_path_buf(),
        field,
        message: format!(
            "expected a number, found {}",
            serde_yaml::to_string(v).unwrap_or_default().trim()
        ),
    })
}

impl Floorplan {
    /// A floorplan from cells in image row order (row 0 at the top, `width`
    /// cells per row), `resolution` metres per cell and the map_server `origin`
    /// (world pose of the lower-left corner of the lower-left cell).
    pub fn from_cells(
        name: impl Into<String>,
        width: usize,
        height: usize,
        resolution: f64,
        origin: Pose2,
        cells: Vec<Cell>,
    ) -> Result<Floorplan> {
        if width == 0 || height == 0 {
            return Err(Error::invalid(
                "width/height",
                format!("a floorplan needs at least one cell, got {width} x {height}"),
            ));
        }
        if cells.len() != width * height {
            return Err(Error::invalid(
                "cells",
                format!(
                    "expected {} cells for {width} x {height}, got {}",
                    width * height,
                    cells.len()
                ),
            ));
        }
        check_resolution(resolution).map_err(|m| Error::invalid("resolution", m))?;
        if !origin.is_finite() {
            return Err(Error::invalid("origin", "must be finite"));
        }
        Ok(Floorplan {
            name: name.into(),
            width,
            height,
            resolution,
            origin,
            cells,
            door_ids: Vec::new(),
            doors: 0,
            georeference: None,
            level: None,
        })
    }

    /// This floorplan placed on Earth ([`Georeference`]: the WGS84 position
    /// of the world origin and the bearing of +x); checked.
    pub fn with_georeference(mut self, g: Georeference) -> Result<Floorplan> {
        g.check().map_err(|m| Error::invalid("georeference", m))?;
        self.georeference = Some(g);
        Ok(self)
    }

    /// Where the world frame lies on Earth (`georeference:` in the YAML),
    /// when known.
    pub fn georeference(&self) -> Option<&Georeference> {
        self.georeference.as_ref()
    }

    /// This floorplan tagged as the venue level `id` (`level:` in the YAML).
    pub fn with_level(mut self, id: impl Into<String>) -> Floorplan {
        self.level = Some(id.into());
        self
    }

    /// The venue level this plan is of (an IMDF level id), when known.
    pub fn level(&self) -> Option<&str> {
        self.level.as_deref()
    }

    /// The world point (`x`, `y`, metres) in WGS84 degrees; `None` without a
    /// georeference.
    pub fn to_wgs84(&self, x: f64, y: f64) -> Option<LatLon> {
        self.georeference.map(|g| g.to_wgs84(x, y))
    }

    /// Adds a door layer: `mask[i]` (image row order, one per cell) marks the
    /// cells of doors. Door cells become free (the floorplan as drawn has its
    /// doors open); each 4-connected group of door cells is one door, numbered
    /// 0, 1, … in image order of its first cell. An IMDF `opening` or a CAD door
    /// maps onto this by rasterising the door leaf's footprint (the opening's
    /// segment, as thick as the wall) into the mask. A mask with no door cell
    /// removes the layer.
    pub fn with_door_mask(mut self, mask: &[bool]) -> Result<Floorplan> {
        if mask.len() != self.cells.len() {
            return Err(Error::invalid(
                "doors",
                format!(
                    "the door mask has {} cells, the {} x {} floorplan {}",
                    mask.len(),
                    self.width,
                    self.height,
                    self.cells.len()
                ),
            ));
        }
        let (w, h) = (self.width, self.height);
        let mut ids = vec![0u32; w * h];
        let mut n = 0u32;
        let mut stack = Vec::new();
        for start in 0..w * h {
            if !mask[start] || ids[start] != 0 {
                continue;
            }
            n += 1;
            ids[start] = n;
            stack.push(start);
            while let Some(k) = stack.pop() {
                let (r, c) = (k / w, k % w);
                let mut visit = |q: usize| {
                    if mask[q] && ids[q] == 0 {
                        ids[q] = n;
                        stack.push(q);
                    }
                };
                if c > 0 {
                    visit(k - 1);
                }
                if c + 1 < w {
                    visit(k + 1);
                }
                if r > 0 {
                    visit(k - w);
                }
                if r + 1 < h {
                    visit(k + w);
                }
            }
        }
        if n == 0 {
            self.door_ids = Vec::new();
            self.doors = 0;
            return Ok(self);
        }
        for (c, m) in self.cells.iter_mut().zip(mask) {
            if *m {
                *c = Cell::Free;
            }
        }
        self.door_ids = ids;
        self.doors = n as usize;
        Ok(self)
    }

    /// Number of doors in the door layer (0 without one).
    pub fn door_count(&self) -> usize {
        self.doors
    }

    /// Whether the map has a door layer with at least one door.
    pub fn has_doors(&self) -> bool {
        self.doors > 0
    }

    /// The door (0-based index) at image row `row` and column `col`, if any.
    #[inline]
    pub fn door_at(&self, row: usize, col: usize) -> Option<usize> {
        match self.door_ids.get(row * self.width + col) {
            Some(&id) if id > 0 => Some(id as usize - 1),
            _ => None,
        }
    }

    /// The cells (image row order) of each door: `result[d]` lists the flat
    /// indices `row * width + col` of door `d`.
    pub fn door_cells(&self) -> Vec<Vec<usize>> {
        let mut out = vec![Vec::new(); self.doors];
        for (k, &id) in self.door_ids.iter().enumerate() {
            if id > 0 {
                out[id as usize - 1].push(k);
            }
        }
        out
    }

    /// This floorplan with the doors for which `closed(d)` holds drawn as
    /// walls (occupied cells). The door layer is kept, so the result still
    /// knows where its doors are.
    pub fn with_doors_closed(&self, closed: impl Fn(usize) -> bool) -> Floorplan {
        let mut out = self.clone();
        for (c, &id) in out.cells.iter_mut().zip(&self.door_ids) {
            if id > 0 && closed(id as usize - 1) {
                *c = Cell::Occupied;
            }
        }
        out
    }

    /// The part of this floorplan in image rows `row0 .. row0 + height` and
    /// columns `col0 .. col0 + width` (clipped to the map), in the same world
    /// frame: a world point has the same coordinates on the crop. Its door
    /// layer keeps the doors it holds (renumbered in image order of their
    /// first cell); georeference and level carry over. `None` when the window
    /// misses the map.
    pub fn crop(&self, row0: usize, col0: usize, height: usize, width: usize) -> Option<Floorplan> {
        let (r1, c1) = (
            (row0 + height).min(self.height),
            (col0 + width).min(self.width),
        );
        if row0 >= r1 || col0 >= c1 {
            return None;
        }
        let (h, w) = (r1 - row0, c1 - col0);
        let mut cells = Vec::with_capacity(w * h);
        for r in row0..r1 {
            cells.extend_from_slice(&self.cells[r * self.width + col0..r * self.width + c1]);
        }
        // The crop's lower-left corner: `self.height - r1` rows up, `col0` right.
        let (x, y) = self.local_to_world(
            col0 as f64 * self.resolution,
            (self.height - r1) as f64 * self.resolution,
        );
        let mut out = Floorplan {
            name: format!("{} [{row0}+{h}, {col0}+{w}]", self.name),
            width: w,
            height: h,
            resolution: self.resolution,
            origin: Pose2::new(x, y, self.origin.yaw),
            cells,
            door_ids: Vec::new(),
            doors: 0,
            georeference: self.georeference,
            level: self.level.clone(),
        };
        if self.doors > 0 {
            let mut renumber = vec![0u32; self.doors + 1];
            let mut n = 0u32;
            let mut ids = Vec::with_capacity(w * h);
            for r in row0..r1 {
                for &id in &self.door_ids[r * self.width + col0..r * self.width + c1] {
                    if id > 0 && renumber[id as usize] == 0 {
                        n += 1;
                        renumber[id as usize] = n;
                    }
                    ids.push(renumber[id as usize]);
                }
            }
            if n > 0 {
                out.door_ids = ids;
                out.doors = n as usize;
            }
        }
        Some(out)
    }

    /// Loads a map from a map_server YAML, or from a PNG when `png_resolution`
    /// is given (metres per pixel). Chooses by the file's extension.
    pub fn load(
        path: impl AsRef<Path>,
        png_resolution: Option<f64>,
        budget: &MemoryBudget,
    ) -> Result<Floorplan> {
        let path = path.as_ref();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        match ext.as_str() {
            "yaml" | "yml" => Floorplan::from_yaml(path, budget),
            _ => {
                let res = png_resolution.ok_or_else(|| {
                    Error::invalid(
                        "resolution",
                        format!(
                            "{}: a bare image needs a resolution in metres per pixel",
                            path.display()
                        ),
                    )
                })?;
                Floorplan::from_png(path, res, budget)
            }
        }
    }

    /// Loads a ROS map_server YAML and its image (the image path is relative to
    /// the YAML's folder). Cells are free when the occupancy probability
    /// `p = (255 − v) / 255` (or `v / 255` with `negate: 1`) is below
    /// `free_thresh`, occupied above `occupied_thresh`, unknown otherwise;
    /// fully transparent pixels are unknown.
    pub fn from_yaml(path: impl AsRef<Path>, budget: &MemoryBudget) -> Result<Floorplan> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Floorplan::parse_yaml(path, &text, |_, file| {
            let p = dir.join(file);
            let bytes = std::fs::read(&p).map_err(|e| Error::io(&p, e))?;
            decode_image(&p, &bytes, budget)
        })
    }

    /// A floorplan from a map_server YAML and its images held in memory (an
    /// app's assets or bundle, a download): `yaml` is the YAML's text,
    /// `image` the bytes of the image it names (PNG or JPEG), `doors` those
    /// of its door layer when it names one (`doors:`). The file names in the
    /// YAML are not opened; errors name `floorplan (bytes)` and the field.
    pub fn from_yaml_bytes(
        yaml: &str,
        image: &[u8],
        doors: Option<&[u8]>,
        budget: &MemoryBudget,
    ) -> Result<Floorplan> {
        let path = Path::new("floorplan (bytes)");
        Floorplan::parse_yaml(path, yaml, |field, file| match (field, doors) {
            ("doors", None) => Err(Error::MapField {
                path: path.to_path_buf(),
                field: "doors",
                message: format!(
                    "the YAML names a door layer `{file}` but no door image bytes were given"
                ),
            }),
            ("doors", Some(d)) => decode_image(&path.join(file), d, budget),
            _ => decode_image(&path.join(file), image, budget),
        })
    }

    /// Parses the map_server YAML `text` (`path` names it in errors) and
    /// decodes its images with `image(field, file)` (`field`: `image` or
    /// `doors`, `file`: the name the YAML gives).
    fn parse_yaml(
        path: &Path,
        text: &str,
        image: impl Fn(&'static str, &str) -> Result<Grey>,
    ) -> Result<Floorplan> {
        let y: MapYaml = serde_yaml::from_str(text).map_err(|e| Error::MapField {
            path: path.to_path_buf(),
            field: "(document)",
            message: format!("not a map_server YAML: {e}"),
        })?;
        let field = |field: &'static str, message: String| Error::MapField {
            path: path.to_path_buf(),
            field,
            message,
        };
        let image_name = y.image.ok_or_else(|| field("image", "missing".into()))?;
        let resolution = yaml_number(
            path,
            "resolution",
            y.resolution
                .as_ref()
                .ok_or_else(|| field("resolution", "missing".into()))?,
        )?;
        check_resolution(resolution).map_err(|m| field("resolution", m))?;
        let origin_v = y.origin.ok_or_else(|| field("origin", "missing".into()))?;
        if origin_v.len() != 3 {
            return Err(field(
                "origin",
                format!("expected [x, y, yaw], found {} values", origin_v.len()),
            ));
        }
        let mut o = [0.0; 3];
        for (k, v) in origin_v.iter().enumerate() {
            o[k] = yaml_number(path, "origin", v)?;
            if !o[k].is_finite() {
                return Err(field("origin", "values must be finite".into()));
            }
        }
        let negate = match &y.negate {
            None => false,
            Some(serde_yaml::Value::Bool(b)) => *b,
            Some(v) => match v.as_i64() {
                Some(0) => false,
                Some(1) => true,
                _ => return Err(field("negate", "expected 0 or 1".into())),
            },
        };
        let occ = match &y.occupied_thresh {
            Some(v) => yaml_number(path, "occupied_thresh", v)?,
            None => 0.65,
        };
        let free = match &y.free_thresh {
            Some(v) => yaml_number(path, "free_thresh", v)?,
            None => 0.196,
        };
        if !(0.0..=1.0).contains(&occ) {
            return Err(field("occupied_thresh", format!("{occ} is outside [0, 1]")));
        }
        if !(0.0..=1.0).contains(&free) {
            return Err(field("free_thresh", format!("{free} is outside [0, 1]")));
        }
        if free > occ {
            return Err(field(
                "free_thresh",
                format!("{free} is above occupied_thresh {occ}"),
            ));
        }
        let mode = match y.mode.as_deref() {
            None | Some("trinary") => MapMode::Trinary,
            Some("scale") => MapMode::Scale,
            Some("raw") => MapMode::Raw,
            Some(m) => {
                return Err(field(
                    "mode",
                    format!("`{m}` is not one of trinary, scale, raw"),
                ))
            }
        };
        let door_value = match &y.door_value {
            None => None,
            Some(v) => match v.as_u64() {
                Some(d) if d <= 255 => Some(d as u8),
                _ => {
                    return Err(field(
                        "door_value",
                        "expected a grey value 0 ..= 255".into(),
                    ))
                }
            },
        };
        let georeference = match &y.georeference {
            None => None,
            Some(v) => {
                let g: Georeference = serde_yaml::from_value(v.clone()).map_err(|e| {
                    field(
                        "georeference",
                        format!("expected {{latitude, longitude, bearing_deg}} in degrees: {e}"),
                    )
                })?;
                g.check().map_err(|m| field("georeference", m))?;
                Some(g)
            }
        };
        let level = match &y.level {
            None => None,
            Some(serde_yaml::Value::String(s)) => Some(s.clone()),
            Some(serde_yaml::Value::Number(n)) => Some(n.to_string()),
            Some(_) => return Err(field("level", "expected the level's id (text)".into())),
        };
        let img = image("image", &image_name)?;
        let mut door_mask: Option<Vec<bool>> =
            door_value.map(|d| img.px.iter().map(|&(v, a)| a != 0 && v == d).collect());
        if let Some(doors) = &y.doors {
            let dimg = image("doors", doors)?;
            if (dimg.width, dimg.height) != (img.width, img.height) {
                return Err(field(
                    "doors",
                    format!(
                        "{} is {} x {}, the floorplan image {} x {}",
                        doors, dimg.width, dimg.height, img.width, img.height
                    ),
                ));
            }
            let m = door_mask.get_or_insert_with(|| vec![false; img.px.len()]);
            for (k, &(v, a)) in dimg.px.iter().enumerate() {
                m[k] |= a != 0 && v >= 128;
            }
        }
        let plan = Floorplan::classified(
            path,
            &img,
            resolution,
            Pose2::new(o[0], o[1], o[2]),
            |v, a| {
                if a == 0 {
                    return Cell::Unknown;
                }
                match mode {
                    MapMode::Raw => {
                        let pct = v as f64;
                        if pct > 100.0 {
                            Cell::Unknown
                        } else if pct >= occ * 100.0 {
                            Cell::Occupied
                        } else if pct <= free * 100.0 {
                            Cell::Free
                        } else {
                            Cell::Unknown
                        }
                    }
                    MapMode::Trinary | MapMode::Scale => {
                        let p = if negate {
                            v as f64 / 255.0
                        } else {
                            (255.0 - v as f64) / 255.0
                        };
                        if p > occ {
                            Cell::Occupied
                        } else if p < free {
                            Cell::Free
                        } else {
                            Cell::Unknown
                        }
                    }
                }
            },
        );
        let mut plan = match door_mask {
            Some(m) => plan.with_door_mask(&m)?,
            None => plan,
        };
        plan.georeference = georeference;
        plan.level = level;
        Ok(plan)
    }

    /// Loads a bare occupancy PNG as the reference implementation reads it:
    /// 255 is free, any darker value is occupied (fully transparent pixels are
    /// unknown); `resolution` metres per pixel; origin at (0, 0, 0).
    pub fn from_png(
        path: impl AsRef<Path>,
        resolution: f64,
        budget: &MemoryBudget,
    ) -> Result<Floorplan> {
        let path = path.as_ref();
        check_resolution(resolution)
            .map_err(|m| Error::invalid("resolution", format!("{}: {m}", path.display())))?;
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let img = decode_image(path, &bytes, budget)?;
        Ok(Floorplan::classified(
            path,
            &img,
            resolution,
            Pose2::default(),
            |v, a| {
                if a == 0 {
                    Cell::Unknown
                } else if v == 255 {
                    Cell::Free
                } else {
                    Cell::Occupied
                }
            },
        ))
    }

    /// A floorplan from a decoded image, each pixel's (value, alpha) classified by `f`.
    fn classified(
        path: &Path,
        img: &Grey,
        resolution: f64,
        origin: Pose2,
        f: impl Fn(u8, u8) -> Cell,
    ) -> Floorplan {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Floorplan {
            name,
            width: img.width,
            height: img.height,
            resolution,
            origin,
            cells: img.px.iter().map(|&(v, a)| f(v, a)).collect(),
            door_ids: Vec::new(),
            doors: 0,
            georeference: None,
            level: None,
        }
    }

    /// The file name it was loaded from (or the name given to [`Floorplan::from_cells`]).
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Cells per row (image width).
    pub fn width(&self) -> usize {
        self.width
    }
    /// Rows (image height).
    pub fn height(&self) -> usize {
        self.height
    }
    /// Metres per cell.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }
    /// World pose of the lower-left corner of the lower-left cell (map_server `origin`).
    pub fn origin(&self) -> Pose2 {
        self.origin
    }
    /// Width in metres.
    pub fn width_m(&self) -> f64 {
        self.width as f64 * self.resolution
    }
    /// Height in metres.
    pub fn height_m(&self) -> f64 {
        self.height as f64 * self.resolution
    }
    /// All cells, image row order (row 0 at the top), `width` per row.
    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }
    /// The cell at image row `row` (0 = top) and column `col`.
    #[inline]
    pub fn cell(&self, row: usize, col: usize) -> Cell {
        self.cells[row * self.width + col]
    }
    /// Fraction of cells that are free.
    pub fn free_fraction(&self) -> f64 {
        self.cells.iter().filter(|c| **c == Cell::Free).count() as f64 / self.cells.len() as f64
    }

    /// The world position (metres) of the centre of the cell at image row `row`
    /// and column `col`.
    pub fn cell_center(&self, row: usize, col: usize) -> (f64, f64) {
        let lx = (col as f64 + 0.5) * self.resolution;
        let ly = (self.height as f64 - row as f64 - 0.5) * self.resolution;
        self.local_to_world(lx, ly)
    }

    /// The image (row, col) of the cell holding world point (x, y) in metres, or
    /// `None` outside the map.
    pub fn world_to_cell(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let (lx, ly) = self.world_to_local(x, y);
        let col = (lx / self.resolution).floor();
        let row_up = (ly / self.resolution).floor();
        if col < 0.0 || row_up < 0.0 || col >= self.width as f64 || row_up >= self.height as f64 {
            return None;
        }
        Some((self.height - 1 - row_up as usize, col as usize))
    }

    /// Map-local coordinates (metres from the lower-left corner, along the image
    /// axes) to world coordinates.
    pub fn local_to_world(&self, lx: f64, ly: f64) -> (f64, f64) {
        let (s, c) = self.origin.yaw.sin_cos();
        (
            self.origin.x + c * lx - s * ly,
            self.origin.y + s * lx + c * ly,
        )
    }

    /// World coordinates to map-local coordinates (inverse of [`Self::local_to_world`]).
    pub fn world_to_local(&self, x: f64, y: f64) -> (f64, f64) {
        let (s, c) = self.origin.yaw.sin_cos();
        let dx = x - self.origin.x;
        let dy = y - self.origin.y;
        (c * dx + s * dy, -s * dx + c * dy)
    }

    /// Writes the floorplan as a map_server pair: `<stem>.png` (free 255,
    /// occupied 0, unknown 205) and `<stem>.yaml` (trinary, the usual
    /// thresholds) in `dir`, which is created; with a door layer also
    /// `<stem>_doors.png` (door cells 255, others 0), named by the YAML's
    /// `doors` key. Returns the YAML's path.
    pub fn save_map_server(&self, dir: impl AsRef<Path>, stem: &str) -> Result<PathBuf> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let png = dir.join(format!("{stem}.png"));
        let img = image::GrayImage::from_fn(self.width as u32, self.height as u32, |x, y| {
            image::Luma([match self.cell(y as usize, x as usize) {
                Cell::Free => 255,
                Cell::Occupied => 0,
                Cell::Unknown => 205,
            }])
        });
        img.save(&png)
            .map_err(|e| Error::io(&png, std::io::Error::other(e)))?;
        let yaml = dir.join(format!("{stem}.yaml"));
        let o = self.origin;
        let text = format!(
            "image: {stem}.png\nresolution: {}\norigin: [{}, {}, {}]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n",
            self.resolution, o.x, o.y, o.yaw
        );
        let text = if self.has_doors() {
            let dpng = dir.join(format!("{stem}_doors.png"));
            let w = self.width;
            let dimg = image::GrayImage::from_fn(self.width as u32, self.height as u32, |x, y| {
                image::Luma([if self.door_ids[y as usize * w + x as usize] > 0 {
                    255
                } else {
                    0
                }])
            });
            dimg.save(&dpng)
                .map_err(|e| Error::io(&dpng, std::io::Error::other(e)))?;
            format!("{text}doors: {stem}_doors.png\n")
        } else {
            text
        };
        let text = match &self.georeference {
            Some(g) => format!(
                "{text}georeference: {{latitude: {}, longitude: {}, bearing_deg: {}}}\n",
                g.latitude, g.longitude, g.bearing_deg
            ),
            None => text,
        };
        let text = match &self.level {
            Some(l) => format!(
                "{text}level: {}\n",
                serde_json::to_string(l).unwrap_or_default()
            ),
            None => text,
        };
        std::fs::write(&yaml, text).map_err(|e| Error::io(&yaml, e))?;
        Ok(yaml)
    }

    /// A checksum of the cells, size, resolution and door layer: DESDF caches
    /// record it to detect that they belong to another map.
    pub fn checksum(&self) -> u32 {
        let mut h = crc32fast::Hasher::new();
        h.update(&(self.width as u64).to_le_bytes());
        h.update(&(self.height as u64).to_le_bytes());
        h.update(&self.resolution.to_le_bytes());
        let bytes: Vec<u8> = self.cells.iter().map(|c| *c as u8).collect();
        h.update(&bytes);
        // Maps without doors keep the checksum they always had.
        if self.has_doors() {
            h.update(b"doors");
            let d: Vec<u8> = self.door_ids.iter().map(|id| (*id > 0) as u8).collect();
            h.update(&d);
        }
        h.finalize()
    }
}

fn check_resolution(r: f64) -> std::result::Result<(), String> {
    if !r.is_finite() || r <= 0.0 {
        return Err(format!(
            "{r} is not a positive, finite number of metres per pixel"
        ));
    }
    if !(1e-4..=10.0).contains(&r) {
        return Err(format!(
            "{r} m per pixel is outside the supported 0.0001 .. 10"
        ));
    }
    Ok(())
}

struct Grey {
    width: usize,
    height: usize,
    /// (value, alpha) per pixel.
    px: Vec<(u8, u8)>,
}

/// Decodes the image `bytes` (`path` names it in errors) within `budget`.
fn decode_image(path: &Path, bytes: &[u8], budget: &MemoryBudget) -> Result<Grey> {
    let p: PathBuf = path.to_path_buf();
    let bad = |m: String| Error::MapImage {
        path: p.clone(),
        message: m,
    };
    let open = || {
        image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| Error::io(path, e))
    };
    let reader = open()?;
    if reader.format().is_none() {
        return Err(bad("not an image (expected PNG or JPEG bytes)".into()));
    }
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| bad(format!("cannot read the image header: {e}")))?;
    let cells = w as u64 * h as u64;
    if cells == 0 {
        return Err(bad(format!("the image is empty ({w} x {h})")));
    }
    // Decoding needs up to 8 bytes a pixel (RGBA16); the DESDF and filter come after.
    // DESDF cells at the assumed cell size (the resolution is not known
    // yet: one map cell of 0.1 m, the finest the defaults use).
    let per = (budget.desdf_cell_m / 0.1).max(1.0);
    let desdf_cells = (cells as f64 / (per * per)).ceil() as u64;
    let needed = cells * 8 + budget.bytes_for(cells, desdf_cells, budget.orientations);
    budget.check(
        || format!("the floorplan {} ({w} x {h} cells)", path.display()),
        needed,
    )?;
    let mut reader = open()?;
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(budget.max_bytes);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| bad(format!("cannot decode: {e}")))?;
    let has_alpha = img.color().has_alpha();
    let px: Vec<(u8, u8)> = if has_alpha {
        img.to_luma_alpha8()
            .pixels()
            .map(|p| (p.0[0], p.0[1]))
            .collect()
    } else {
        img.to_luma8().pixels().map(|p| (p.0[0], 255)).collect()
    };
    Ok(Grey {
        width: w as usize,
        height: h as usize,
        px,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_png(dir: &Path, name: &str, w: u32, h: u32, f: impl Fn(u32, u32) -> u8) -> PathBuf {
        let img = image::GrayImage::from_fn(w, h, |x, y| image::Luma([f(x, y)]));
        let p = dir.join(name);
        img.save(&p).unwrap();
        p
    }

    #[test]
    fn yaml_trinary_and_world_frame() {
        let dir = tempfile::tempdir().unwrap();
        // 4 x 3 image: top row black (occupied), middle grey (unknown), bottom white.
        write_png(dir.path(), "m.png", 4, 3, |_, y| {
            [0u8, 128, 255][y as usize]
        });
        std::fs::write(
            dir.path().join("m.yaml"),
            "image: m.png\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        )
        .unwrap();
        let m = Floorplan::from_yaml(dir.path().join("m.yaml"), &MemoryBudget::default()).unwrap();
        assert_eq!((m.width(), m.height()), (4, 3));
        assert_eq!(m.cell(0, 0), Cell::Occupied);
        assert_eq!(m.cell(1, 2), Cell::Unknown);
        assert_eq!(m.cell(2, 3), Cell::Free);
        // The bottom-left cell's centre is half a cell from the origin.
        assert_eq!(m.cell_center(2, 0), (1.25, 2.25));
        assert_eq!(m.world_to_cell(1.25, 2.25), Some((2, 0)));
        assert_eq!(m.world_to_cell(0.9, 2.25), None);
    }

    /// A crop keeps every cell where it was in the world (rotated origin
    /// included), with its doors renumbered and the ones outside dropped.
    #[test]
    fn a_crop_keeps_the_world_frame_and_its_doors() {
        let (w, h) = (12, 9);
        let cells: Vec<Cell> = (0..w * h)
            .map(|k| match k % 7 {
                0 => Cell::Occupied,
                3 => Cell::Unknown,
                _ => Cell::Free,
            })
            .collect();
        // Doors: one at columns 1..3 of row 1 (outside the crop), one at
        // row 4 columns 5..7 (inside), one at row 7 column 9 (inside).
        let mut mask = vec![false; w * h];
        for (r, c) in [(1, 1), (1, 2), (4, 5), (4, 6), (7, 9)] {
            mask[r * w + c] = true;
        }
        let m = Floorplan::from_cells("m", w, h, 0.25, Pose2::new(3.0, -2.0, 0.4), cells)
            .unwrap()
            .with_door_mask(&mask)
            .unwrap()
            .with_level("L1");
        assert_eq!(m.door_count(), 3);
        let c = m.crop(3, 4, 5, 20).unwrap();
        assert_eq!((c.width(), c.height()), (8, 5));
        assert_eq!(c.door_count(), 2);
        assert_eq!(c.level(), Some("L1"));
        for r in 0..c.height() {
            for k in 0..c.width() {
                let (x, y) = c.cell_center(r, k);
                let (x0, y0) = m.cell_center(r + 3, k + 4);
                assert!((x - x0).abs() < 1e-9 && (y - y0).abs() < 1e-9, "({r}, {k})");
                assert_eq!(m.world_to_cell(x, y), Some((r + 3, k + 4)));
                assert_eq!(c.cell(r, k), m.cell(r + 3, k + 4));
                assert_eq!(c.door_at(r, k).is_some(), m.door_at(r + 3, k + 4).is_some());
            }
        }
        assert_eq!(c.door_at(1, 1), Some(0));
        assert_eq!(c.door_at(4, 5), Some(1));
        assert!(m.crop(9, 0, 3, 3).is_none() && m.crop(0, 12, 3, 3).is_none());
    }

    #[test]
    fn yaml_errors_name_the_field() {
        let dir = tempfile::tempdir().unwrap();
        write_png(dir.path(), "m.png", 2, 2, |_, _| 255);
        let cases = [
            ("image: m.png\norigin: [0,0,0]\n", "resolution"),
            (
                "image: m.png\nresolution: -1\norigin: [0,0,0]\n",
                "resolution",
            ),
            (
                "image: m.png\nresolution: .nan\norigin: [0,0,0]\n",
                "resolution",
            ),
            ("image: m.png\nresolution: 0.1\norigin: [0,0]\n", "origin"),
            (
                "image: m.png\nresolution: 0.1\norigin: [0,0,0]\noccupied_thresh: 1.5\n",
                "occupied_thresh",
            ),
            (
                "image: m.png\nresolution: 0.1\norigin: [0,0,0]\nfree_thresh: 0.9\n",
                "free_thresh",
            ),
            (
                "image: m.png\nresolution: 0.1\norigin: [0,0,0]\nmode: fancy\n",
                "mode",
            ),
            ("resolution: 0.1\norigin: [0,0,0]\n", "image"),
        ];
        for (text, field) in cases {
            std::fs::write(dir.path().join("bad.yaml"), text).unwrap();
            let e = Floorplan::from_yaml(dir.path().join("bad.yaml"), &MemoryBudget::default())
                .unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.contains(field) && msg.contains("bad.yaml"),
                "{text:?} gave {msg}"
            );
        }
    }

    #[test]
    fn missing_and_corrupt_images() {
        let dir = tempfile::tempdir().unwrap();
        let e = Floorplan::from_png(dir.path().join("nope.png"), 0.1, &MemoryBudget::default())
            .unwrap_err();
        assert!(matches!(e, Error::Io { .. }), "{e}");
        std::fs::write(dir.path().join("junk.png"), b"this is not a png at all").unwrap();
        let e = Floorplan::from_png(dir.path().join("junk.png"), 0.1, &MemoryBudget::default())
            .unwrap_err();
        assert!(e.to_string().contains("junk.png"), "{e}");
        // A PNG signature with a truncated body.
        let p = write_png(dir.path(), "t.png", 64, 64, |x, _| x as u8);
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let e = Floorplan::from_png(&p, 0.1, &MemoryBudget::default()).unwrap_err();
        assert!(e.to_string().contains("t.png"), "{e}");
    }

    #[test]
    fn memory_budget_refuses_before_decoding() {
        let dir = tempfile::tempdir().unwrap();
        let p = write_png(dir.path(), "big.png", 2000, 1000, |_, _| 255);
        let tight = MemoryBudget {
            max_bytes: 10_000_000,
            ..Default::default()
        };
        let e = Floorplan::from_png(&p, 0.1, &tight).unwrap_err();
        match e {
            Error::MemoryBudget {
                needed_mb,
                budget_mb,
                ..
            } => {
                assert!(needed_mb > 400.0 && (budget_mb - 10.0).abs() < 1e-9)
            }
            other => panic!("{other}"),
        }
    }

    #[test]
    fn png_reference_semantics() {
        let dir = tempfile::tempdir().unwrap();
        let p = write_png(dir.path(), "r.png", 3, 1, |x, _| {
            [255u8, 254, 0][x as usize]
        });
        let m = Floorplan::from_png(&p, 0.1, &MemoryBudget::default()).unwrap();
        assert_eq!(m.cells(), &[Cell::Free, Cell::Occupied, Cell::Occupied]);
        assert!(Floorplan::from_png(&p, 0.0, &MemoryBudget::default()).is_err());
    }
}
