//! A floorplan's place on Earth: WGS84 latitude and longitude of its world
//! frame's origin and the bearing of its +x axis, and the exact conversion
//! between the plan's metres and WGS84 degrees through the local tangent
//! plane (east, north, up) at that origin.
//!
//! The conversion goes through Earth-centred coordinates on the WGS84
//! ellipsoid (height 0 at the origin, the plan lying in the tangent plane),
//! so it is exact to well under a millimetre across any building: a point
//! 1 km from the origin lies about 8 cm below the ellipsoid's surface, which
//! the inverse accounts for. Heights are not part of a floorplan; levels are
//! (see [`crate::venue`]).

/// WGS84's semi-major axis, metres.
const A: f64 = 6_378_137.0;
/// WGS84's flattening.
const F: f64 = 1.0 / 298.257_223_563;
/// First eccentricity squared.
const E2: f64 = F * (2.0 - F);

/// Where a floorplan's world frame lies on Earth: the WGS84 latitude and
/// longitude (degrees) of its origin (world x = 0, y = 0, the point
/// map_server's `origin` is relative to) and the bearing of its +x axis
/// (degrees clockwise from true north: 90 when +x points east). +y is +x
/// turned 90° counter-clockwise seen from above, as everywhere in f3loc.
/// In a map_server YAML: `georeference: {latitude: …, longitude: …,
/// bearing_deg: …}` (a key map_server itself ignores).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Georeference {
    /// Latitude of the world origin, degrees north (WGS84), in [−90, 90].
    pub latitude: f64,
    /// Longitude of the world origin, degrees east (WGS84), in [−180, 180].
    pub longitude: f64,
    /// Bearing of the world's +x axis, degrees clockwise from true north.
    pub bearing_deg: f64,
}

/// A point on Earth: WGS84 latitude and longitude, degrees.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LatLon {
    /// Degrees north.
    pub latitude: f64,
    /// Degrees east.
    pub longitude: f64,
}

impl Georeference {
    /// Checks the ranges (latitudes within ±90° exclusive of the poles, where
    /// east and north are undefined; longitudes within ±180°; a finite
    /// bearing); the message says what is wrong.
    pub fn check(&self) -> Result<(), String> {
        if !(self.latitude.is_finite() && self.latitude.abs() < 90.0) {
            return Err(format!(
                "latitude {} must be in (-90, 90) degrees",
                self.latitude
            ));
        }
        if !(self.longitude.is_finite() && self.longitude.abs() <= 180.0) {
            return Err(format!(
                "longitude {} must be in [-180, 180] degrees",
                self.longitude
            ));
        }
        if !self.bearing_deg.is_finite() {
            return Err("bearing_deg must be finite".into());
        }
        Ok(())
    }

    /// The plan's world point (`x`, `y`, metres) in WGS84 degrees.
    pub fn to_wgs84(&self, x: f64, y: f64) -> LatLon {
        let (e, n) = self.world_to_enu(x, y);
        let t = Tangent::at(self.latitude, self.longitude);
        let p = t.enu_to_ecef(e, n, 0.0);
        let (lat, lon, _h) = ecef_to_geodetic(p);
        LatLon {
            latitude: lat.to_degrees(),
            longitude: wrap_deg(lon.to_degrees()),
        }
    }

    /// A WGS84 point (degrees) in the plan's world frame (`x`, `y`, metres):
    /// where the ellipsoid's normal through the point meets the tangent plane
    /// at the origin (every point of that normal has the same latitude and
    /// longitude), the exact inverse of [`Georeference::to_wgs84`].
    pub fn from_wgs84(&self, latitude: f64, longitude: f64) -> (f64, f64) {
        let t = Tangent::at(self.latitude, self.longitude);
        let (lat, lon) = (latitude.to_radians(), longitude.to_radians());
        let p = geodetic_to_ecef(lat, lon, 0.0);
        let (sl, cl) = lat.sin_cos();
        let (so, co) = lon.sin_cos();
        let normal = [cl * co, cl * so, sl];
        let (e, n, u) = t.ecef_to_enu(p);
        let up = &t.r[2];
        let along = normal[0] * up[0] + normal[1] * up[1] + normal[2] * up[2];
        let s = -u / along;
        let r = &t.r;
        let step =
            |row: &[f64; 3]| s * (row[0] * normal[0] + row[1] * normal[1] + row[2] * normal[2]);
        self.enu_to_world(e + step(&r[0]), n + step(&r[1]))
    }

    /// World (x, y) to east, north in the tangent plane, metres.
    pub fn world_to_enu(&self, x: f64, y: f64) -> (f64, f64) {
        let (s, c) = self.bearing_deg.to_radians().sin_cos();
        // +x = (sin b, cos b) in (east, north); +y = (−cos b, sin b).
        (x * s - y * c, x * c + y * s)
    }

    /// East, north in the tangent plane to world (x, y), metres.
    pub fn enu_to_world(&self, e: f64, n: f64) -> (f64, f64) {
        let (s, c) = self.bearing_deg.to_radians().sin_cos();
        (e * s + n * c, -e * c + n * s)
    }

    /// A heading in the world frame (radians, counter-clockwise from +x) as a
    /// compass bearing (degrees clockwise from true north, in [0, 360)).
    pub fn bearing_of_heading(&self, yaw_rad: f64) -> f64 {
        (self.bearing_deg - yaw_rad.to_degrees()).rem_euclid(360.0)
    }
}

fn wrap_deg(d: f64) -> f64 {
    let w = (d + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 && d > 0.0 {
        180.0
    } else {
        w
    }
}

/// The local east-north-up frame at a point on the ellipsoid.
pub(crate) struct Tangent {
    origin: [f64; 3],
    /// Rows: east, north, up unit vectors in ECEF.
    r: [[f64; 3]; 3],
}

impl Tangent {
    pub(crate) fn at(latitude_deg: f64, longitude_deg: f64) -> Tangent {
        let (lat, lon) = (latitude_deg.to_radians(), longitude_deg.to_radians());
        let (sl, cl) = lat.sin_cos();
        let (so, co) = lon.sin_cos();
        Tangent {
            origin: geodetic_to_ecef(lat, lon, 0.0),
            r: [
                [-so, co, 0.0],
                [-sl * co, -sl * so, cl],
                [cl * co, cl * so, sl],
            ],
        }
    }

    fn enu_to_ecef(&self, e: f64, n: f64, u: f64) -> [f64; 3] {
        let r = &self.r;
        let mut p = self.origin;
        for (k, v) in p.iter_mut().enumerate() {
            *v += r[0][k] * e + r[1][k] * n + r[2][k] * u;
        }
        p
    }

    fn ecef_to_enu(&self, p: [f64; 3]) -> (f64, f64, f64) {
        let d = [
            p[0] - self.origin[0],
            p[1] - self.origin[1],
            p[2] - self.origin[2],
        ];
        let dot = |r: &[f64; 3]| r[0] * d[0] + r[1] * d[1] + r[2] * d[2];
        (dot(&self.r[0]), dot(&self.r[1]), dot(&self.r[2]))
    }
}

/// Geodetic (radians, metres above the ellipsoid) to Earth-centred, metres.
fn geodetic_to_ecef(lat: f64, lon: f64, h: f64) -> [f64; 3] {
    let (sl, cl) = lat.sin_cos();
    let (so, co) = lon.sin_cos();
    let n = A / (1.0 - E2 * sl * sl).sqrt();
    [
        (n + h) * cl * co,
        (n + h) * cl * so,
        (n * (1.0 - E2) + h) * sl,
    ]
}

/// Earth-centred (metres) to geodetic (radians, metres), by fixed-point
/// iteration on the latitude (converges to 1e-15 rad in a few steps near the
/// surface).
fn ecef_to_geodetic(p: [f64; 3]) -> (f64, f64, f64) {
    let lon = p[1].atan2(p[0]);
    let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
    let mut lat = p[2].atan2(r * (1.0 - E2));
    let mut h = 0.0;
    for _ in 0..8 {
        let s = lat.sin();
        let n = A / (1.0 - E2 * s * s).sqrt();
        h = r / lat.cos() - n;
        lat = p[2].atan2(r * (1.0 - E2 * n / (n + h)));
    }
    (lat, lon, h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn bearing_90_puts_x_east_and_y_north() {
        let g = Georeference {
            latitude: 47.0,
            longitude: 8.0,
            bearing_deg: 90.0,
        };
        let (e, n) = g.world_to_enu(10.0, 0.0);
        assert!((e - 10.0).abs() < 1e-12 && n.abs() < 1e-12);
        let (e, n) = g.world_to_enu(0.0, 10.0);
        assert!(e.abs() < 1e-12 && (n - 10.0).abs() < 1e-12);
        // 100 m north is about 0.0009 degrees of latitude at 47 N.
        let p = g.to_wgs84(0.0, 100.0);
        assert!(
            (p.latitude - 47.0 - 100.0 / 111_180.0).abs() < 2e-6,
            "{p:?}"
        );
        assert!((p.longitude - 8.0).abs() < 1e-9);
        assert!((g.bearing_of_heading(0.0) - 90.0).abs() < 1e-12);
        assert!((g.bearing_of_heading(std::f64::consts::FRAC_PI_2)).abs() < 1e-12);
    }

    #[test]
    fn bad_ranges_are_refused() {
        let ok = Georeference {
            latitude: 1.0,
            longitude: 2.0,
            bearing_deg: 3.0,
        };
        assert!(ok.check().is_ok());
        for bad in [
            Georeference {
                latitude: 90.0,
                ..ok
            },
            Georeference {
                longitude: 181.0,
                ..ok
            },
            Georeference {
                bearing_deg: f64::NAN,
                ..ok
            },
        ] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
    }

    proptest! {
        /// Map → WGS84 → map within 1 mm over a 100 000 m² floor and more
        /// (±2 km), anywhere on Earth short of the poles.
        #[test]
        fn map_to_wgs84_and_back_within_a_millimetre(
            lat in -85.0f64..85.0, lon in -180.0f64..180.0, b in 0.0f64..360.0,
            x in -2000.0f64..2000.0, y in -2000.0f64..2000.0,
        ) {
            let g = Georeference { latitude: lat, longitude: lon, bearing_deg: b };
            let p = g.to_wgs84(x, y);
            let (bx, by) = g.from_wgs84(p.latitude, p.longitude);
            prop_assert!((bx - x).hypot(by - y) < 1e-3, "{x} {y} -> {p:?} -> {bx} {by}");
        }
    }
}
