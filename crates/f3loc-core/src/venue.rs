//! Venues: a building's levels, each a [`Floorplan`] in one shared world
//! frame placed on Earth ([`Georeference`]), with the connectors (stairs,
//! elevators, escalators, ramps) that join them; imported from IMDF (Apple's
//! Indoor Mapping Data Format, GeoJSON features in WGS84) and stored as
//! `venue.yaml` beside one map_server floorplan per level.
//!
//! Frames: every level's world frame is the same local tangent plane at the
//! venue's reference point (x east, y north, metres), so a point keeps its
//! x, y from level to level; each level's map_server `origin` is the lower-left
//! corner of its own raster in that frame.
//!
//! How IMDF becomes occupancy (per level, [`ImdfOptions`]):
//! - outside the level's outline (its `level` polygon, else its units):
//!   unknown;
//! - inside it: occupied, then walkable units free, then non-walkable units
//!   (`structure`, `column`, `shaft`, `opentobelow`, wall materials, …)
//!   occupied again;
//! - walls: the outline of every enclosed unit (rooms, offices, restrooms,
//!   stairs, elevators, …; not the open ones such as `walkway`), and the
//!   level's own outline, drawn `wall_thickness_m` thick;
//! - `opening` features cut their segment out of those walls; one with a
//!   `door` becomes a door of the door layer ([`Floorplan::with_door_mask`]);
//! - units of category `stairs`, `elevator`, `escalator` and `ramp` are the
//!   level's [`Connector`]s.
//!
//! Features of other types (fixtures, amenities, anchors, occupants, …) are
//! skipped with a log line, never fatal. A malformed unit or opening is
//! skipped with a warning and listed in [`ImportReport::problems`] (with
//! [`ImdfOptions::strict`]: an error); a broken archive (not JSON, no level,
//! a level without its ordinal) is an [`Error::Venue`]. Every message names
//! the file, the feature's id and what is wrong.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::floorplan::{Cell, Floorplan, MemoryBudget};
use crate::geo::Georeference;
use crate::geometry::Pose2;

/// How an IMDF archive is turned into floorplans.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImdfOptions {
    /// Metres per cell of the floorplans (default 0.1, the DESDF's grid).
    pub resolution_m: f64,
    /// Thickness of the walls drawn along unit outlines, metres (default
    /// 0.2; never thinner than a cell's diagonal, so no ray slips through).
    pub wall_thickness_m: f64,
    /// Unknown margin around each level, metres (default 1).
    pub margin_m: f64,
    /// A malformed unit or opening (a bad geometry or position, an unknown
    /// level) fails the import; false (the default): it is skipped with a
    /// warning and listed in [`ImportReport::problems`].
    pub strict: bool,
}

impl Default for ImdfOptions {
    fn default() -> Self {
        ImdfOptions {
            resolution_m: 0.1,
            wall_thickness_m: 0.2,
            margin_m: 1.0,
            strict: false,
        }
    }
}

/// What joins a level to the ones above and below it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConnectorKind {
    /// Stairs.
    Stairs,
    /// An elevator.
    Elevator,
    /// An escalator.
    Escalator,
    /// A ramp.
    Ramp,
}

impl ConnectorKind {
    fn of_category(c: &str) -> Option<ConnectorKind> {
        match c {
            "stairs" => Some(ConnectorKind::Stairs),
            "elevator" => Some(ConnectorKind::Elevator),
            "escalator" => Some(ConnectorKind::Escalator),
            "ramp" => Some(ConnectorKind::Ramp),
            _ => None,
        }
    }
}

/// A connector on a level: where the camera may change level.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Connector {
    /// The IMDF unit's id.
    pub id: String,
    /// What it is.
    pub category: ConnectorKind,
    /// Its name, when the IMDF gives one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Its centre (the unit's display point, else its outline's centroid),
    /// world frame, metres.
    pub x: f64,
    /// See `x`.
    pub y: f64,
    /// Its outline (exterior ring), world frame, metres.
    pub outline: Vec<[f64; 2]>,
}

impl Connector {
    /// Whether the world point (`x`, `y`, metres) is within `slack_m` of the
    /// connector's outline (inside it, or at most that far outside).
    pub fn contains(&self, x: f64, y: f64, slack_m: f64) -> bool {
        let ring: Vec<(f64, f64)> = self.outline.iter().map(|p| (p[0], p[1])).collect();
        point_in_rings(x, y, std::slice::from_ref(&ring)) || ring_distance(x, y, &ring) <= slack_m
    }
}

/// One level of a venue.
#[derive(Debug, Clone)]
pub struct Level {
    /// The IMDF level's id.
    pub id: String,
    /// Its name (the IMDF label, English when there is one), else its id.
    pub name: String,
    /// Its IMDF ordinal: 0 the ground floor, 1 the one above, −1 below.
    pub ordinal: i32,
    /// Its occupancy, door layer and georeference.
    pub floorplan: Floorplan,
    /// Its connectors to other levels.
    pub connectors: Vec<Connector>,
}

/// A venue: its levels in one world frame on Earth.
#[derive(Debug, Clone)]
pub struct Venue {
    /// The venue's name.
    pub name: String,
    /// Where the shared world frame lies on Earth (also in every level's
    /// floorplan).
    pub georeference: Georeference,
    /// The levels, by ordinal (lowest first).
    pub levels: Vec<Level>,
}

/// What an import did not use, for the log and the command's report.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ImportReport {
    /// Features skipped, by IMDF feature type (types f3loc does not use, and
    /// used features without a geometry).
    pub skipped: BTreeMap<String, usize>,
    /// Openings which lie on no wall (between two open units).
    pub openings_unused: usize,
    /// Malformed units and openings skipped (without `strict`): the file,
    /// the feature's id and what is wrong, one line each.
    pub problems: Vec<String>,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct VenueYaml {
    name: String,
    georeference: Georeference,
    levels: Vec<LevelYaml>,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct LevelYaml {
    id: String,
    name: String,
    ordinal: i32,
    floorplan: String,
    #[serde(default)]
    connectors: Vec<Connector>,
}

impl Venue {
    /// Imports the IMDF archive at `path`: a directory of `*.geojson` files
    /// or the `.zip` archive. See the module documentation for how features
    /// become floorplans.
    pub fn from_imdf(
        path: impl AsRef<Path>,
        options: &ImdfOptions,
        budget: &MemoryBudget,
    ) -> Result<(Venue, ImportReport)> {
        let files = read_archive(path.as_ref())?;
        import(&files, options, budget)
    }

    /// Loads a venue written by [`Venue::save`] (or by hand): `venue.yaml`
    /// and the floorplans it names, relative to it.
    pub fn load(path: impl AsRef<Path>, budget: &MemoryBudget) -> Result<Venue> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let bad = |feature: Option<String>, message: String| Error::Venue {
            path: path.to_path_buf(),
            feature,
            message,
        };
        let y: VenueYaml = serde_yaml::from_str(&text)
            .map_err(|e| bad(None, format!("not a venue description: {e}")))?;
        y.georeference
            .check()
            .map_err(|m| bad(None, format!("georeference: {m}")))?;
        if y.levels.is_empty() {
            return Err(bad(None, "no levels".into()));
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut levels = Vec::new();
        for l in y.levels {
            let floorplan = Floorplan::from_yaml(dir.join(&l.floorplan), budget)?;
            if floorplan.georeference() != Some(&y.georeference) {
                return Err(bad(
                    Some(l.id.clone()),
                    format!("{} does not carry the venue's georeference", l.floorplan),
                ));
            }
            levels.push(Level {
                id: l.id,
                name: l.name,
                ordinal: l.ordinal,
                floorplan,
                connectors: l.connectors,
            });
        }
        levels.sort_by_key(|l| l.ordinal);
        Ok(Venue {
            name: y.name,
            georeference: y.georeference,
            levels,
        })
    }

    /// Writes the venue into `dir` (created): one map_server floorplan per
    /// level (`<stem>.yaml`, `.png` and, with doors, `_doors.png`; the stem
    /// from the ordinal, e.g. `level_0`, `level_-1`) and `venue.yaml`.
    /// Returns the path of `venue.yaml`.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<PathBuf> {
        let dir = dir.as_ref();
        let mut levels = Vec::new();
        for (l, stem) in self.levels.iter().zip(self.level_stems()) {
            let yaml = l.floorplan.save_map_server(dir, &stem)?;
            levels.push(LevelYaml {
                id: l.id.clone(),
                name: l.name.clone(),
                ordinal: l.ordinal,
                floorplan: yaml
                    .file_name()
                    .map(|f| f.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                connectors: l.connectors.clone(),
            });
        }
        let out = dir.join("venue.yaml");
        let text = serde_yaml::to_string(&VenueYaml {
            name: self.name.clone(),
            georeference: self.georeference,
            levels,
        })
        .map_err(|e| Error::io(&out, std::io::Error::other(e)))?;
        std::fs::write(&out, text).map_err(|e| Error::io(&out, e))?;
        Ok(out)
    }

    /// The file stem [`Venue::save`] gives each level's floorplan, in the
    /// order of `levels`: `level_<ordinal>`, and `level_<ordinal>_<n>` for
    /// further levels of the same ordinal (several buildings).
    pub fn level_stems(&self) -> Vec<String> {
        let mut seen: HashMap<i32, usize> = HashMap::new();
        self.levels
            .iter()
            .map(|l| {
                let n = seen.entry(l.ordinal).or_default();
                let stem = if *n == 0 {
                    format!("level_{}", l.ordinal)
                } else {
                    format!("level_{}_{}", l.ordinal, n)
                };
                *n += 1;
                stem
            })
            .collect()
    }

    /// The level with the IMDF id `id`.
    pub fn level(&self, id: &str) -> Option<&Level> {
        self.levels.iter().find(|l| l.id == id)
    }
}

// ---------------------------------------------------------------------------
// Reading the archive.

/// The archive's GeoJSON files: (name, text).
fn read_archive(path: &Path) -> Result<Vec<(PathBuf, String)>> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::new();
    if meta.is_dir() {
        let entries = std::fs::read_dir(path).map_err(|e| Error::io(path, e))?;
        let mut names: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "geojson"))
            .collect();
        names.sort();
        for p in names {
            let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
            out.push((p, text));
        }
    } else {
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let mut zip = zip::ZipArchive::new(file).map_err(|e| Error::Venue {
            path: path.to_path_buf(),
            feature: None,
            message: format!("not a directory of .geojson files nor a zip archive: {e}"),
        })?;
        for i in 0..zip.len() {
            let mut f = zip.by_index(i).map_err(|e| Error::Venue {
                path: path.to_path_buf(),
                feature: None,
                message: format!("entry {i}: {e}"),
            })?;
            let name = f
                .name()
                .map_err(|e| Error::Venue {
                    path: path.to_path_buf(),
                    feature: None,
                    message: format!("entry {i}: {e}"),
                })?
                .to_string();
            if !name.ends_with(".geojson") || name.contains("__MACOSX") {
                continue;
            }
            let shown = path.join(&name);
            let mut text = String::new();
            f.read_to_string(&mut text)
                .map_err(|e| Error::io(&shown, e))?;
            out.push((shown, text));
        }
        out.sort_by(|a, b| a.0.cmp(&b.0));
    }
    if out.is_empty() {
        return Err(Error::Venue {
            path: path.to_path_buf(),
            feature: None,
            message: "no .geojson file in it".into(),
        });
    }
    Ok(out)
}

/// One GeoJSON feature of the archive, with where it came from.
struct Feature<'a> {
    file: &'a Path,
    id: String,
    kind: String,
    geometry: Option<&'a serde_json::Value>,
    properties: &'a serde_json::Map<String, serde_json::Value>,
}

impl Feature<'_> {
    fn err(&self, message: impl Into<String>) -> Error {
        Error::Venue {
            path: self.file.to_path_buf(),
            feature: Some(self.id.clone()),
            message: message.into(),
        }
    }

    fn prop_str(&self, key: &str) -> Option<&str> {
        self.properties.get(key).and_then(|v| v.as_str())
    }

    /// An IMDF label (`{"en": "Lobby", …}`): English, else any language.
    fn label(&self, key: &str) -> Option<String> {
        let v = self.properties.get(key)?;
        if let Some(s) = v.as_str() {
            return Some(s.to_string());
        }
        let m = v.as_object()?;
        m.get("en")
            .or_else(|| m.values().next())
            .and_then(|v| v.as_str())
            .map(str::to_string)
    }

    /// Its polygons (rings of lon/lat) from a Polygon or MultiPolygon.
    fn polygons(&self) -> Result<Vec<Vec<Vec<[f64; 2]>>>> {
        let g = self
            .geometry
            .ok_or_else(|| self.err("no geometry (a Polygon or MultiPolygon is needed)"))?;
        let t = g.get("type").and_then(|t| t.as_str()).unwrap_or("");
        let c = g
            .get("coordinates")
            .ok_or_else(|| self.err("geometry without coordinates"))?;
        match t {
            "Polygon" => Ok(vec![self.rings(c)?]),
            "MultiPolygon" => c
                .as_array()
                .ok_or_else(|| self.err("MultiPolygon coordinates must be an array"))?
                .iter()
                .map(|p| self.rings(p))
                .collect(),
            other => Err(self.err(format!(
                "geometry of type `{other}`, expected Polygon or MultiPolygon"
            ))),
        }
    }

    fn rings(&self, c: &serde_json::Value) -> Result<Vec<Vec<[f64; 2]>>> {
        let rings = c
            .as_array()
            .ok_or_else(|| self.err("polygon coordinates must be an array of rings"))?;
        if rings.is_empty() {
            return Err(self.err("polygon with no ring"));
        }
        rings
            .iter()
            .map(|r| {
                let pts = self.positions(r)?;
                if pts.len() < 3 {
                    return Err(self.err(format!("ring of {} positions (3 or more)", pts.len())));
                }
                Ok(pts)
            })
            .collect()
    }

    /// A LineString's positions (openings).
    fn line(&self) -> Result<Vec<[f64; 2]>> {
        let g = self
            .geometry
            .ok_or_else(|| self.err("no geometry (a LineString is needed)"))?;
        let t = g.get("type").and_then(|t| t.as_str()).unwrap_or("");
        if t != "LineString" {
            return Err(self.err(format!("geometry of type `{t}`, expected LineString")));
        }
        let pts = self.positions(
            g.get("coordinates")
                .ok_or_else(|| self.err("geometry without coordinates"))?,
        )?;
        if pts.len() < 2 {
            return Err(self.err("LineString of fewer than 2 positions"));
        }
        Ok(pts)
    }

    fn positions(&self, c: &serde_json::Value) -> Result<Vec<[f64; 2]>> {
        let a = c
            .as_array()
            .ok_or_else(|| self.err("positions must be an array"))?;
        a.iter().map(|p| self.position(p)).collect()
    }

    fn position(&self, p: &serde_json::Value) -> Result<[f64; 2]> {
        let v = p
            .as_array()
            .filter(|v| v.len() >= 2)
            .ok_or_else(|| self.err("a position must be [longitude, latitude]"))?;
        let lon = v[0].as_f64();
        let lat = v[1].as_f64();
        match (lon, lat) {
            (Some(lon), Some(lat)) if lon.abs() <= 180.0 && lat.abs() < 90.0 => Ok([lon, lat]),
            _ => Err(self.err(format!(
                "position {p} is not [longitude, latitude] in WGS84 degrees"
            ))),
        }
    }

    /// `display_point` (a GeoJSON Point), when present.
    fn display_point(&self) -> Result<Option<[f64; 2]>> {
        match self.properties.get("display_point") {
            None | Some(serde_json::Value::Null) => Ok(None),
            Some(p) => {
                let c = p
                    .get("coordinates")
                    .ok_or_else(|| self.err("display_point without coordinates"))?;
                self.position(c).map(Some)
            }
        }
    }
}

fn parse_features<'a>(files: &'a [(PathBuf, serde_json::Value)]) -> Result<Vec<Feature<'a>>> {
    let mut out = Vec::new();
    for (path, doc) in files {
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let bad = |m: String| Error::Venue {
            path: path.clone(),
            feature: None,
            message: m,
        };
        // manifest.json is not GeoJSON; the archive's other files are
        // FeatureCollections.
        let Some(features) = doc.get("features") else {
            if doc.get("type").and_then(|t| t.as_str()) == Some("Feature") {
                return Err(bad("a single Feature; expected a FeatureCollection".into()));
            }
            return Err(bad("not a GeoJSON FeatureCollection (no `features`)".into()));
        };
        let features = features
            .as_array()
            .ok_or_else(|| bad("`features` must be an array".into()))?;
        for (k, f) in features.iter().enumerate() {
            let id = f
                .get("id")
                .map(|v| {
                    v.as_str()
                        .map(str::to_string)
                        .unwrap_or_else(|| v.to_string())
                })
                .unwrap_or_else(|| format!("#{k}"));
            let kind = f
                .get("feature_type")
                .and_then(|t| t.as_str())
                .map(str::to_string)
                .unwrap_or_else(|| stem.clone());
            static EMPTY: std::sync::OnceLock<serde_json::Map<String, serde_json::Value>> =
                std::sync::OnceLock::new();
            let properties = match f.get("properties") {
                Some(serde_json::Value::Object(m)) => m,
                None | Some(serde_json::Value::Null) => EMPTY.get_or_init(Default::default),
                Some(_) => {
                    return Err(Error::Venue {
                        path: path.clone(),
                        feature: Some(id),
                        message: "`properties` must be an object".into(),
                    })
                }
            };
            let geometry = f.get("geometry").filter(|g| !g.is_null());
            out.push(Feature {
                file: path,
                id,
                kind,
                geometry,
                properties,
            });
        }
    }
    Ok(out)
}

// ---------------------------------------------------------------------------
// The import.

/// Unit categories that are not walkable (occupied).
const BLOCKED: &[&str] = &[
    "structure",
    "column",
    "shaft",
    "opentobelow",
    "brick",
    "concrete",
    "drywall",
    "glass",
    "wood",
    "vegetation",
];

/// Unit categories without walls of their own (open areas).
const OPEN: &[&str] = &[
    "walkway",
    "unenclosedarea",
    "movingwalkway",
    "footbridge",
    "platform",
    "fieldofplay",
    "parking",
    "road",
    "terrace",
    "ramp",
    "escalator",
    "steps",
];

type Ring = Vec<(f64, f64)>;

/// An opening on a level: its segments (world frame) and whether it has a door.
struct Opening<'a> {
    feature: &'a Feature<'a>,
    line: Ring,
    door: bool,
}

struct UnitGeom {
    polys: Vec<Vec<Ring>>,
    category: String,
    /// Its display point, world frame.
    display: Option<(f64, f64)>,
}

fn import(
    files: &[(PathBuf, String)],
    options: &ImdfOptions,
    budget: &MemoryBudget,
) -> Result<(Venue, ImportReport)> {
    if !(options.resolution_m > 0.0 && options.resolution_m.is_finite()) {
        return Err(Error::invalid(
            "resolution",
            format!("{} m must be positive", options.resolution_m),
        ));
    }
    if !(options.wall_thickness_m >= 0.0 && options.margin_m >= 0.0) {
        return Err(Error::invalid(
            "wall_thickness_m/margin_m",
            "must not be negative",
        ));
    }
    let mut docs = Vec::new();
    for (p, text) in files {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| Error::Venue {
            path: p.clone(),
            feature: None,
            message: format!("not JSON: {e}"),
        })?;
        docs.push((p.clone(), v));
    }
    let features = parse_features(&docs)?;
    let mut report = ImportReport::default();
    let by_kind = |k: &'static str| features.iter().filter(move |f| f.kind == k);

    // The venue's name and reference point.
    let venue = by_kind("venue").next();
    let name = venue
        .and_then(|v| v.label("name"))
        .unwrap_or_else(|| "venue".to_string());
    let levels_f: Vec<&Feature> = by_kind("level").collect();
    if levels_f.is_empty() {
        return Err(Error::Venue {
            path: files[0].0.parent().unwrap_or(Path::new("")).to_path_buf(),
            feature: None,
            message: "no level feature (level.geojson)".into(),
        });
    }
    let reference = match venue.map(|v| v.display_point()).transpose()?.flatten() {
        Some(p) => p,
        None => {
            // The centre of every level's outline.
            let mut lo = [f64::INFINITY; 2];
            let mut hi = [f64::NEG_INFINITY; 2];
            for l in &levels_f {
                if l.geometry.is_none() {
                    continue;
                }
                for poly in l.polygons()? {
                    for p in poly.iter().flatten() {
                        for k in 0..2 {
                            lo[k] = lo[k].min(p[k]);
                            hi[k] = hi[k].max(p[k]);
                        }
                    }
                }
            }
            if !lo[0].is_finite() {
                return Err(levels_f[0].err("no level has a geometry to place the venue"));
            }
            [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0]
        }
    };
    let georeference = Georeference {
        latitude: reference[1],
        longitude: reference[0],
        bearing_deg: 90.0,
    };
    let project = |p: &[f64; 2]| georeference.from_wgs84(p[1], p[0]);
    let project_rings = |poly: &Vec<Vec<[f64; 2]>>| -> Vec<Ring> {
        poly.iter()
            .map(|r| r.iter().map(project).collect())
            .collect()
    };

    // Units and openings by level.
    let mut units: HashMap<&str, Vec<(&Feature, UnitGeom)>> = HashMap::new();
    let mut openings: HashMap<&str, Vec<Opening>> = HashMap::new();
    let level_ids: HashMap<&str, &Feature> = levels_f.iter().map(|l| (l.id.as_str(), *l)).collect();
    for f in &features {
        // The level a unit or opening is on (its `level_id`), as the key
        // the maps below use.
        let level_of = |f: &Feature| -> Result<&str> {
            let lid = f
                .prop_str("level_id")
                .ok_or_else(|| f.err(format!("{} without `level_id`", f.kind)))?;
            match level_ids.get_key_value(lid) {
                Some((&lid, _)) => Ok(lid),
                None => Err(f.err(format!("`level_id` {lid} names no level"))),
            }
        };
        // A malformed unit or opening: an error with `strict`, else skipped
        // with a warning and listed in the report.
        let outcome: Result<()> = (|| {
            match f.kind.as_str() {
                "unit" => {
                    let lid = level_of(f)?;
                    if f.geometry.is_none() {
                        *report
                            .skipped
                            .entry("unit (no geometry)".into())
                            .or_default() += 1;
                        return Ok(());
                    }
                    let polys = f.polygons()?.iter().map(project_rings).collect();
                    let category = f.prop_str("category").unwrap_or("unspecified").to_string();
                    let display = f.display_point()?.map(|p| project(&p));
                    units.entry(lid).or_default().push((
                        f,
                        UnitGeom {
                            polys,
                            category,
                            display,
                        },
                    ));
                }
                "opening" => {
                    let lid = level_of(f)?;
                    if f.geometry.is_none() {
                        *report
                            .skipped
                            .entry("opening (no geometry)".into())
                            .or_default() += 1;
                        return Ok(());
                    }
                    let line: Vec<(f64, f64)> = f.line()?.iter().map(project).collect();
                    let door = f.properties.get("door").is_some_and(|d| !d.is_null());
                    openings.entry(lid).or_default().push(Opening {
                        feature: f,
                        line,
                        door,
                    });
                }
                "venue" | "level" | "building" | "footprint" => {}
                other => *report.skipped.entry(other.to_string()).or_default() += 1,
            }
            Ok(())
        })();
        if let Err(e) = outcome {
            if options.strict {
                return Err(e);
            }
            log::warn!("IMDF: {e}; the feature is skipped");
            report.problems.push(e.to_string());
        }
    }
    for (kind, n) in &report.skipped {
        log::info!("IMDF: skipped {n} feature(s) of type {kind} (not used by f3loc)");
    }

    let mut levels = Vec::new();
    for lf in &levels_f {
        let ordinal = lf
            .properties
            .get("ordinal")
            .and_then(|o| o.as_i64())
            .ok_or_else(|| lf.err("level without an integer `ordinal`"))?;
        let ordinal = i32::try_from(ordinal).map_err(|_| lf.err("ordinal out of range"))?;
        let outline: Vec<Vec<Ring>> = match lf.geometry {
            Some(_) => lf.polygons()?.iter().map(project_rings).collect(),
            None => Vec::new(),
        };
        let lunits = units.remove(lf.id.as_str()).unwrap_or_default();
        let lopen = openings.remove(lf.id.as_str()).unwrap_or_default();
        let floorplan =
            rasterise_level(lf, &outline, &lunits, &lopen, options, budget, &mut report)?
                .with_georeference(georeference)?
                .with_level(lf.id.clone());
        let mut connectors = Vec::new();
        for (uf, g) in &lunits {
            let Some(kind) = ConnectorKind::of_category(&g.category) else {
                continue;
            };
            let ring = g.polys[0][0].clone();
            let (x, y) = g.display.unwrap_or_else(|| centroid(&ring));
            connectors.push(Connector {
                id: uf.id.clone(),
                category: kind,
                name: uf.label("name"),
                x,
                y,
                outline: ring.iter().map(|p| [p.0, p.1]).collect(),
            });
        }
        levels.push(Level {
            id: lf.id.clone(),
            name: lf
                .label("name")
                .or_else(|| lf.label("short_name"))
                .unwrap_or_else(|| lf.id.clone()),
            ordinal,
            floorplan,
            connectors,
        });
    }
    levels.sort_by_key(|l| l.ordinal);
    Ok((
        Venue {
            name,
            georeference,
            levels,
        },
        report,
    ))
}

fn rasterise_level(
    lf: &Feature,
    outline: &[Vec<Ring>],
    units: &[(&Feature, UnitGeom)],
    openings: &[Opening],
    o: &ImdfOptions,
    budget: &MemoryBudget,
    report: &mut ImportReport,
) -> Result<Floorplan> {
    // The level's extent: its outline, else its units.
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let mut grow = |rings: &[Ring]| {
        for p in rings.iter().flatten() {
            lo[0] = lo[0].min(p.0);
            lo[1] = lo[1].min(p.1);
            hi[0] = hi[0].max(p.0);
            hi[1] = hi[1].max(p.1);
        }
    };
    outline.iter().for_each(|p| grow(p));
    units
        .iter()
        .for_each(|(_, g)| g.polys.iter().for_each(|p| grow(p)));
    if !lo[0].is_finite() {
        return Err(lf.err("the level has no geometry and no unit"));
    }
    let res = o.resolution_m;
    let x0 = ((lo[0] - o.margin_m) / res).floor() * res;
    let y0 = ((lo[1] - o.margin_m) / res).floor() * res;
    let w = (((hi[0] + o.margin_m) - x0) / res).ceil() as usize;
    let h = (((hi[1] + o.margin_m) - y0) / res).ceil() as usize;
    // The raster, its door mask and the door ids: 6 bytes a cell (the
    // localizer checks its own needs when it opens the level).
    budget.check(
        || format!("the raster of level {} ({w} x {h} cells)", lf.id),
        (w as u64) * (h as u64) * 6,
    )?;
    let mut grid = Raster {
        w,
        h,
        x0,
        y0,
        res,
        cells: vec![Cell::Unknown; w * h],
    };
    let half = (o.wall_thickness_m / 2.0).max(0.71 * res);
    let walkable_units = units
        .iter()
        .filter(|(_, g)| !BLOCKED.contains(&g.category.as_str()))
        .count();
    let inside: Vec<&Vec<Ring>> = if outline.is_empty() {
        units.iter().flat_map(|(_, g)| g.polys.iter()).collect()
    } else {
        outline.iter().collect()
    };
    if walkable_units == 0 {
        log::info!(
            "{}: level {} has no walkable unit: its outline is taken as free",
            lf.file.display(),
            lf.id
        );
        for p in &inside {
            grid.fill(p, Cell::Free);
        }
    } else {
        for p in &inside {
            grid.fill(p, Cell::Occupied);
        }
        for (_, g) in units {
            if !BLOCKED.contains(&g.category.as_str()) {
                g.polys.iter().for_each(|p| grid.fill(p, Cell::Free));
            }
        }
        for (_, g) in units {
            if BLOCKED.contains(&g.category.as_str()) {
                g.polys.iter().for_each(|p| grid.fill(p, Cell::Occupied));
            }
        }
    }
    // Walls: enclosed units' outlines and the level's own.
    for (_, g) in units {
        if !OPEN.contains(&g.category.as_str()) {
            for ring in g.polys.iter().flatten() {
                grid.stroke(ring, half, Cell::Occupied);
            }
        }
    }
    for ring in outline.iter().flatten() {
        grid.stroke(ring, half, Cell::Occupied);
    }
    // Openings cut the walls; doors go to the door layer.
    let mut doors = vec![false; w * h];
    let cut = half + 0.5 * res;
    for Opening {
        feature: f,
        line,
        door,
    } in openings
    {
        let mut hit = 0usize;
        for s in line.windows(2) {
            grid.each_near_segment(s[0], s[1], cut, |k, cells| {
                if cells[k] == Cell::Occupied {
                    hit += 1;
                    // The leaf's footprint: the wall it fills when shut.
                    if *door {
                        doors[k] = true;
                    }
                }
                cells[k] = Cell::Free;
            });
        }
        if hit == 0 {
            log::info!("{}: opening {} lies on no wall", f.file.display(), f.id);
            report.openings_unused += 1;
        }
    }
    let plan = Floorplan::from_cells(
        format!("level {}", lf.id),
        w,
        h,
        res,
        Pose2::new(x0, y0, 0.0),
        grid.cells,
    )?;
    plan.with_door_mask(&doors)
}

/// A level's cells being drawn: image row order (row 0 at the top), cell
/// (r, c)'s centre at x0 + (c + ½)·res, y0 + (h − 1 − r + ½)·res.
struct Raster {
    w: usize,
    h: usize,
    x0: f64,
    y0: f64,
    res: f64,
    cells: Vec<Cell>,
}

impl Raster {
    fn centre(&self, r: usize, c: usize) -> (f64, f64) {
        (
            self.x0 + (c as f64 + 0.5) * self.res,
            self.y0 + ((self.h - 1 - r) as f64 + 0.5) * self.res,
        )
    }

    /// Rows whose centre lies in [ylo, yhi], and columns in [xlo, xhi].
    fn span(&self, xlo: f64, xhi: f64, ylo: f64, yhi: f64) -> Option<(usize, usize, usize, usize)> {
        let c0 = ((xlo - self.x0) / self.res - 0.5).ceil().max(0.0) as usize;
        let c1 = ((xhi - self.x0) / self.res - 0.5).floor();
        let b0 = ((ylo - self.y0) / self.res - 0.5).ceil().max(0.0) as usize;
        let b1 = ((yhi - self.y0) / self.res - 0.5).floor();
        if c1 < 0.0 || b1 < 0.0 {
            return None;
        }
        let c1 = (c1 as usize).min(self.w - 1);
        let b1 = (b1 as usize).min(self.h - 1);
        if c0 > c1 || b0 > b1 {
            return None;
        }
        // Bottom-up rows b0..=b1 are image rows h-1-b1 ..= h-1-b0.
        Some((self.h - 1 - b1, self.h - 1 - b0, c0, c1))
    }

    /// Sets every cell whose centre is inside the polygon (even-odd over its
    /// rings: holes stay as they were).
    fn fill(&mut self, rings: &[Ring], v: Cell) {
        let (mut ylo, mut yhi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in rings.iter().flatten() {
            ylo = ylo.min(p.1);
            yhi = yhi.max(p.1);
        }
        let (xlo, xhi) = (self.x0, self.x0 + self.w as f64 * self.res);
        let Some((r0, r1, _, _)) = self.span(xlo, xhi, ylo, yhi) else {
            return;
        };
        let mut xs = Vec::new();
        for r in r0..=r1 {
            let (_, yc) = self.centre(r, 0);
            xs.clear();
            for ring in rings {
                let n = ring.len();
                for i in 0..n {
                    let (a, b) = (ring[i], ring[(i + 1) % n]);
                    if (a.1 <= yc) != (b.1 <= yc) {
                        xs.push(a.0 + (yc - a.1) / (b.1 - a.1) * (b.0 - a.0));
                    }
                }
            }
            xs.sort_by(|a, b| a.total_cmp(b));
            for pair in xs.chunks_exact(2) {
                let c0 = ((pair[0] - self.x0) / self.res - 0.5).ceil().max(0.0) as usize;
                let c1 = ((pair[1] - self.x0) / self.res - 0.5).floor();
                if c1 < 0.0 {
                    continue;
                }
                let c1 = (c1 as usize).min(self.w - 1);
                for c in c0..=c1 {
                    self.cells[r * self.w + c] = v;
                }
            }
        }
    }

    /// Calls `f(k, cells)` for every cell whose centre is within `d` of the
    /// segment a–b.
    fn each_near_segment(
        &mut self,
        a: (f64, f64),
        b: (f64, f64),
        d: f64,
        mut f: impl FnMut(usize, &mut [Cell]),
    ) {
        let Some((r0, r1, c0, c1)) = self.span(
            a.0.min(b.0) - d,
            a.0.max(b.0) + d,
            a.1.min(b.1) - d,
            a.1.max(b.1) + d,
        ) else {
            return;
        };
        for r in r0..=r1 {
            for c in c0..=c1 {
                let p = self.centre(r, c);
                if segment_distance(p, a, b) <= d {
                    let k = r * self.w + c;
                    f(k, &mut self.cells);
                }
            }
        }
    }

    /// Draws the closed ring's edges `half` thick.
    fn stroke(&mut self, ring: &Ring, half: f64, v: Cell) {
        let n = ring.len();
        for i in 0..n {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            self.each_near_segment(a, b, half, |k, cells| cells[k] = v);
        }
    }
}

fn segment_distance(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p.0 - a.0 - t * dx).hypot(p.1 - a.1 - t * dy)
}

fn ring_distance(x: f64, y: f64, ring: &Ring) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| segment_distance((x, y), ring[i], ring[(i + 1) % n]))
        .fold(f64::INFINITY, f64::min)
}

/// Even-odd point-in-polygon over rings.
pub(crate) fn point_in_rings(x: f64, y: f64, rings: &[Ring]) -> bool {
    let mut inside = false;
    for ring in rings {
        let n = ring.len();
        for i in 0..n {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            if (a.1 <= y) != (b.1 <= y) && x < a.0 + (y - a.1) / (b.1 - a.1) * (b.0 - a.0) {
                inside = !inside;
            }
        }
    }
    inside
}

/// The area centroid of a ring (its vertex mean when degenerate).
fn centroid(ring: &Ring) -> (f64, f64) {
    let n = ring.len();
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (p, q) = (ring[i], ring[(i + 1) % n]);
        let cr = p.0 * q.1 - q.0 * p.1;
        a += cr;
        cx += (p.0 + q.0) * cr;
        cy += (p.1 + q.1) * cr;
    }
    if a.abs() < 1e-12 {
        let m = ring.iter().fold((0.0, 0.0), |s, p| (s.0 + p.0, s.1 + p.1));
        return (m.0 / n as f64, m.1 / n as f64);
    }
    (cx / (3.0 * a), cy / (3.0 * a))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fill_covers_cell_centres_inside_and_keeps_holes() {
        let mut g = Raster {
            w: 20,
            h: 20,
            x0: 0.0,
            y0: 0.0,
            res: 0.5,
            cells: vec![Cell::Unknown; 400],
        };
        let outer: Ring = vec![(1.0, 1.0), (9.0, 1.0), (9.0, 9.0), (1.0, 9.0)];
        let hole: Ring = vec![(4.0, 4.0), (6.0, 4.0), (6.0, 6.0), (4.0, 6.0)];
        g.fill(&[outer, hole], Cell::Free);
        let free = g.cells.iter().filter(|c| **c == Cell::Free).count();
        // 16 x 16 centres inside the square, less 4 x 4 in the hole.
        assert_eq!(free, 16 * 16 - 4 * 4);
        assert!(point_in_rings(
            2.0,
            2.0,
            &[vec![(1.0, 1.0), (9.0, 1.0), (9.0, 9.0), (1.0, 9.0)]]
        ));
    }

    #[test]
    fn strokes_block_every_4_connected_path() {
        // A diagonal wall: no 4-connected free path crosses it.
        let mut g = Raster {
            w: 40,
            h: 40,
            x0: 0.0,
            y0: 0.0,
            res: 0.1,
            cells: vec![Cell::Free; 1600],
        };
        g.each_near_segment((0.0, 0.3), (4.0, 3.7), 0.071, |k, c| c[k] = Cell::Occupied);
        // Flood from the top-left corner; the bottom-right must stay unreached.
        let mut seen = vec![false; 1600];
        let mut stack = vec![0usize];
        while let Some(k) = stack.pop() {
            if seen[k] || g.cells[k] != Cell::Free {
                continue;
            }
            seen[k] = true;
            let (r, c) = (k / 40, k % 40);
            if r > 0 {
                stack.push(k - 40);
            }
            if r + 1 < 40 {
                stack.push(k + 40);
            }
            if c > 0 {
                stack.push(k - 1);
            }
            if c + 1 < 40 {
                stack.push(k + 1);
            }
        }
        assert!(!seen[1599], "the diagonal wall leaks");
    }
}
