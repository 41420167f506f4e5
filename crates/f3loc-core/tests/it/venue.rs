//! IMDF import on the test venue (tests/data/imdf/two_levels, written by
//! tools/make_imdf_fixture.py): levels, walls, doors, connectors, the place
//! on Earth, the saved venue, and the errors of a broken archive.

use std::path::{Path, PathBuf};

use f3loc_core::*;
use f3loc_testkit::root;

fn fixture() -> PathBuf {
    root().join("tests/data/imdf/two_levels")
}

fn import(p: &Path) -> (Venue, ImportReport) {
    Venue::from_imdf(p, &ImdfOptions::default(), &MemoryBudget::default()).unwrap()
}

fn features(file: &str) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(fixture().join(file)).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["features"].as_array().unwrap().clone()
}

fn inside(x: f64, y: f64, ring: &[(f64, f64)]) -> bool {
    let mut c = false;
    for i in 0..ring.len() {
        let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
        if (a.1 <= y) != (b.1 <= y) && x < a.0 + (y - a.1) / (b.1 - a.1) * (b.0 - a.0) {
            c = !c;
        }
    }
    c
}

#[test]
fn the_directory_and_the_zip_import_to_the_same_levels() {
    let (a, report) = import(&fixture());
    let (b, _) = import(&root().join("tests/data/imdf/two_levels.zip"));
    assert_eq!(a.name, "f3loc test office");
    assert_eq!(a.levels.len(), 2);
    assert_eq!(
        a.levels.iter().map(|l| l.ordinal).collect::<Vec<_>>(),
        vec![0, 1]
    );
    assert_eq!(a.levels[0].name, "Floor G");
    for (la, lb) in a.levels.iter().zip(&b.levels) {
        assert_eq!(la.floorplan.checksum(), lb.floorplan.checksum());
        assert_eq!(la.floorplan.georeference(), Some(&a.georeference));
        assert_eq!(la.floorplan.level(), Some(la.id.as_str()));
    }
    // The features f3loc does not use are counted, not fatal.
    for kind in ["fixture", "amenity", "anchor"] {
        assert_eq!(report.skipped.get(kind), Some(&1), "{report:?}");
    }
    assert_eq!(report.openings_unused, 0);
    assert!(report.problems.is_empty(), "{report:?}");
}

#[test]
fn doors_and_connectors_come_from_openings_and_units() {
    let (v, _) = import(&fixture());
    let openings = features("opening.geojson");
    for l in &v.levels {
        let with_door = openings
            .iter()
            .filter(|o| o["properties"]["level_id"] == l.id.as_str())
            .filter(|o| !o["properties"]["door"].is_null())
            .count();
        assert_eq!(l.floorplan.door_count(), with_door, "level {}", l.name);
        let mut kinds: Vec<_> = l.connectors.iter().map(|c| c.category).collect();
        kinds.sort_by_key(|k| *k as u8);
        assert_eq!(kinds, vec![ConnectorKind::Stairs, ConnectorKind::Elevator]);
        for c in &l.connectors {
            assert!(c.contains(c.x, c.y, 0.0), "{c:?}");
        }
    }
}

/// Every unit's display point lands in its own unit, and on a free cell for
/// walkable units, an occupied one for structure and columns.
#[test]
fn display_points_land_in_their_own_units() {
    let (v, _) = import(&fixture());
    let g = v.georeference;
    let units = features("unit.geojson");
    assert!(units.len() > 20);
    for u in &units {
        let p = &u["properties"];
        let level = v.level(p["level_id"].as_str().unwrap()).unwrap();
        let dp = p["display_point"]["coordinates"].as_array().unwrap();
        let (x, y) = g.from_wgs84(dp[1].as_f64().unwrap(), dp[0].as_f64().unwrap());
        let ring: Vec<(f64, f64)> = u["geometry"]["coordinates"][0]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| g.from_wgs84(c[1].as_f64().unwrap(), c[0].as_f64().unwrap()))
            .collect();
        assert!(inside(x, y, &ring), "{}: display point outside", u["id"]);
        let fp = &level.floorplan;
        let (r, c) = fp.world_to_cell(x, y).unwrap();
        let want = match p["category"].as_str().unwrap() {
            "structure" | "column" => Cell::Occupied,
            _ => Cell::Free,
        };
        assert_eq!(fp.cell(r, c), want, "{} ({})", u["id"], p["category"]);
    }
}

#[test]
fn saved_venues_load_back_with_their_place_on_earth() {
    let (v, _) = import(&fixture());
    let dir = tempfile::tempdir().unwrap();
    let yaml = v.save(dir.path()).unwrap();
    let back = Venue::load(&yaml, &MemoryBudget::default()).unwrap();
    assert_eq!(back.name, v.name);
    assert_eq!(back.georeference, v.georeference);
    for (a, b) in v.levels.iter().zip(&back.levels) {
        assert_eq!(a.id, b.id);
        assert_eq!(a.floorplan.checksum(), b.floorplan.checksum());
        assert_eq!(a.floorplan.door_count(), b.floorplan.door_count());
        assert_eq!(a.connectors, b.connectors);
        // Map -> WGS84 -> map within a millimetre at the plan's corners.
        let fp = &b.floorplan;
        for (x, y) in [(0.0, 0.0), (fp.width_m(), fp.height_m())] {
            let (wx, wy) = fp.local_to_world(x, y);
            let ll = fp.to_wgs84(wx, wy).unwrap();
            let (bx, by) = v.georeference.from_wgs84(ll.latitude, ll.longitude);
            assert!((bx - wx).hypot(by - wy) < 1e-3);
        }
    }
}

/// A broken archive names the file, the feature and what is wrong: a
/// malformed unit fails a strict import, and is skipped and listed otherwise.
#[test]
fn bad_input_archives_name_the_file_and_the_feature() {
    let dir = tempfile::tempdir().unwrap();
    let copy = |name: &str, f: &dyn Fn(&mut serde_json::Value)| {
        let d = dir.path().join(name);
        std::fs::create_dir_all(&d).unwrap();
        for e in std::fs::read_dir(fixture()).unwrap() {
            let p = e.unwrap().path();
            std::fs::copy(&p, d.join(p.file_name().unwrap())).unwrap();
        }
        let unit = d.join("unit.geojson");
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&unit).unwrap()).unwrap();
        f(&mut v);
        std::fs::write(&unit, v.to_string()).unwrap();
        d
    };
    let strict = ImdfOptions {
        strict: true,
        ..Default::default()
    };
    let err = |d: &Path| Venue::from_imdf(d, &strict, &MemoryBudget::default()).unwrap_err();
    // Without `strict`: the import goes on without the unit, and says why.
    let lenient = |d: &Path, id: &str| {
        let (v, report) =
            Venue::from_imdf(d, &ImdfOptions::default(), &MemoryBudget::default()).unwrap();
        assert_eq!(v.levels.len(), 2);
        assert_eq!(report.problems.len(), 1, "{report:?}");
        assert!(report.problems[0].contains(id), "{report:?}");
    };
    let first_id = features("unit.geojson")[0]["id"]
        .as_str()
        .unwrap()
        .to_string();
    let d = copy("bad_level", &|v| {
        v["features"][0]["properties"]["level_id"] = "nowhere".into()
    });
    let e = err(&d).to_string();
    assert!(
        e.contains("unit.geojson") && e.contains(&first_id) && e.contains("nowhere"),
        "{e}"
    );
    let d = copy("bad_position", &|v| {
        v["features"][0]["geometry"]["coordinates"][0][1] = serde_json::json!(["east", 47.0])
    });
    let e = err(&d).to_string();
    assert!(
        e.contains(&first_id) && e.contains("longitude, latitude"),
        "{e}"
    );
    let d = copy("bad_geometry", &|v| {
        v["features"][0]["geometry"]["type"] = "Point".into()
    });
    let e = err(&d).to_string();
    assert!(e.contains(&first_id) && e.contains("Polygon"), "{e}");
    lenient(&d, &first_id);
    std::fs::write(dir.path().join("bad_level/unit.geojson"), "{ not json").unwrap();
    let e = err(&dir.path().join("bad_level")).to_string();
    assert!(e.contains("unit.geojson") && e.contains("not JSON"), "{e}");
    let e = err(&dir.path().join("missing")).to_string();
    assert!(e.contains("missing"), "{e}");
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    assert!(err(&empty).to_string().contains("no .geojson"));
}
