#!/usr/bin/env python3
"""Writes the IMDF test venue tests/data/imdf/two_levels/ (and its .zip): an
office building of 30 x 14 m on two levels, drawn for f3loc's tests (no
real venue's data): a corridor split into two walkway units, offices,
a restroom, a conference room, a lobby open to the corridor, a column
(structure), stairs and an elevator on both levels, openings with doors and
one without, and features f3loc skips (a fixture, an amenity, an anchor).
Coordinates are WGS84 around 47.3769 N, 8.5417 E; ids are fixed (uuid5 of
their names), so the output is the same on every run.

    python3 tools/make_imdf_fixture.py [OUT_DIR]
"""
import json
import math
import os
import sys
import uuid
import zipfile

LAT0, LON0 = 47.3769, 8.5417
NS = uuid.UUID("6f3a1c00-0000-4000-8000-000000000000")
M_PER_DEG_LAT = 111_132.954 - 559.822 * math.cos(2 * math.radians(LAT0))
M_PER_DEG_LON = 111_412.84 * math.cos(math.radians(LAT0))


def fid(name):
    return str(uuid.uuid5(NS, name))


def ll(x, y):
    """Metres east / north of the building's south-west corner -> [lon, lat]."""
    return [round(LON0 + x / M_PER_DEG_LON, 9), round(LAT0 + y / M_PER_DEG_LAT, 9)]


def rect(x0, y0, x1, y1):
    return {"type": "Polygon", "coordinates": [[ll(x0, y0), ll(x1, y0), ll(x1, y1), ll(x0, y1), ll(x0, y0)]]}


def point(x, y):
    return {"type": "Point", "coordinates": ll(x, y)}


def feature(kind, key, geometry, **props):
    return {"id": fid(key), "type": "Feature", "feature_type": kind, "geometry": geometry, "properties": props}


def collection(features):
    return {"type": "FeatureCollection", "features": features}


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..", "tests", "data", "imdf", "two_levels")
    os.makedirs(out, exist_ok=True)
    files = {}
    files["manifest.json"] = {"version": "1.0.0", "created": "2026-12-18T00:00:00Z", "language": "en", "generated_by": "f3loc tools/make_imdf_fixture.py"}
    files["venue.geojson"] = collection([feature("venue", "venue", rect(0, 0, 30, 14), category="businesscampus",
                                                 name={"en": "f3loc test office"}, display_point=point(15, 7), address_id=None)])
    files["building.geojson"] = collection([feature("building", "building", None, name={"en": "Main"}, category="unspecified", display_point=point(15, 7))])
    files["footprint.geojson"] = collection([feature("footprint", "footprint", rect(0, 0, 30, 14), category="ground", building_ids=[fid("building")])])
    levels, units, openings = [], [], []
    for ordinal, short in [(0, "G"), (1, "1")]:
        lid = fid(f"level{ordinal}")
        levels.append(feature("level", f"level{ordinal}", rect(0, 0, 30, 14), category="unspecified", outdoor=False, ordinal=ordinal,
                              name={"en": f"Floor {short}"}, short_name={"en": short}, building_ids=[fid("building")], display_point=point(15, 7)))

        def unit(name, cat, x0, y0, x1, y1):
            units.append(feature("unit", f"{name}@{ordinal}", rect(x0, y0, x1, y1), category=cat, level_id=lid,
                                 name={"en": name}, display_point=point((x0 + x1) / 2, (y0 + y1) / 2)))

        def door(name, x0, y0, x1, y1, leaf=True):
            openings.append({"id": fid(f"{name}@{ordinal}"), "type": "Feature", "feature_type": "opening",
                             "geometry": {"type": "LineString", "coordinates": [ll(x0, y0), ll(x1, y1)]},
                             "properties": {"category": "pedestrian", "level_id": lid,
                                            "door": {"type": "hinged", "automatic": False, "material": "wood"} if leaf else None}})

        unit("corridor west", "walkway", 0, 6, 15, 8)
        unit("corridor east", "walkway", 15, 6, 30, 8)
        unit("stairs", "stairs", 24, 0, 27, 6)
        unit("elevator", "elevator", 27, 0, 30, 3)
        unit("shaft", "structure", 27, 3, 30, 6)
        door("stairs door", 25, 6, 26, 6)
        if ordinal == 0:
            for k, (x0, x1) in enumerate([(0, 6), (6, 12), (12, 18)]):
                unit(f"office {k + 1}", "office", x0, 0, x1, 6)
                door(f"office {k + 1} door", x0 + 2, 6, x0 + 3, 6)
            unit("restroom", "restroom", 18, 0, 24, 6)
            door("restroom door", 20.5, 6, 21.5, 6)
            unit("conference", "conferenceroom", 0, 8, 10, 14)
            door("conference door", 4, 8, 5, 8)
            unit("open office", "office", 10, 8, 20, 14)
            unit("column", "column", 17, 12, 18, 13)
            door("open office door", 12, 8, 13, 8)
            unit("lobby", "lobby", 20, 8, 30, 14)
            door("lobby opening", 22, 8, 28, 8, leaf=False)
        else:
            unit("meeting", "conferenceroom", 0, 0, 12, 6)
            door("meeting door", 5, 6, 6, 6)
            unit("kitchen", "kitchen", 12, 0, 24, 6)
            door("kitchen door", 17, 6, 18, 6)
            unit("open plan", "office", 0, 8, 30, 14)
            door("open plan west door", 6, 8, 7, 8)
            door("open plan east door", 23, 8, 24, 8, leaf=False)
        # The elevator car opens into the stairwell (its west wall, x = 27).
        door("elevator door", 27, 1, 27, 2)
    files["level.geojson"] = collection(levels)
    files["unit.geojson"] = collection(units)
    files["opening.geojson"] = collection(openings)
    # Features f3loc does not use: skipped with a log line.
    files["fixture.geojson"] = collection([feature("fixture", "desk", rect(1, 1, 2, 2), category="furniture", level_id=fid("level0"))])
    files["amenity.geojson"] = collection([feature("amenity", "toilets", point(21, 3), category="restroom", unit_ids=[fid("restroom@0")])])
    files["anchor.geojson"] = collection([feature("anchor", "anchor", point(3, 3), unit_id=fid("office 1@0"), address_id=None)])
    for name, doc in files.items():
        with open(os.path.join(out, name), "w") as f:
            json.dump(doc, f, indent=1, sort_keys=True)
            f.write("\n")
    with zipfile.ZipFile(out.rstrip("/") + ".zip", "w", zipfile.ZIP_DEFLATED) as z:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, date_time=(2026, 12, 18, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with open(os.path.join(out, name), "rb") as f:
                z.writestr(info, f.read())
    print(f"wrote {out} and {out.rstrip('/')}.zip")


if __name__ == "__main__":
    main()
