#!/usr/bin/env python3
"""Converts DeepVideoMVS's real HoloLens sample sequence (github
ardaduz/deep-video-mvs, MIT, `sample-data/hololens-dataset/000`: 373 frames of
an office, 540 x 360 colour, uint16 depth in millimetres, camera-to-world poses,
K of the undistorted images) into f3loc real-photo checks:

    python tools/realdata/hololens.py --src DIR/000 --out DATA/real/hololens

writes into --out
* `plan/hololens.yaml` + `.png`: a map_server floorplan (0.05 m) derived from the
  fused depth: walls = points in a height band above the furniture and below the
  ceiling, less any piece of them the camera's path passes through (a door
  header, a hanging fixture), free = cells seen as floor, unknown elsewhere;
* `hololens.npz`: the column-depth check set (images (N,120,160,3) uint8 in the
  level model camera, masks, depth40 (N,40) z-depth to the first wall, NaN where
  the ray reaches unknown space or 15 m first, cam_height (N,), names), resampled
  from the photo shrunk with a Lanczos filter first (no aliasing);
  `hololens_sdk.npz`: the same resampled bilinearly from the full photo, as the
  SDK's Aligner does on the recording;
* `rec/`: a recording in the SDK's format (the original photos as PNG, their
  intrinsics, the HoloLens depth images beside them (`depth/`, uint16 mm, the
  photos' camera), gravity from the pose, the pose as VIO, truth on the plan, labels
  depth40 / rays as the plan's DESDF sees them, unknown blocking) with the plan
  in rec/map/;
* `overlays/`: a few frames with the label's floor line (green) and ceiling line
  (cyan) drawn over the model image.

Conventions, verified on the data at every run (printed): poses are
world_from_camera with OpenCV camera axes (re-projecting frame i's depth into
frame j agrees to about a centimetre only that way); world +y is up (the floor
plane's normal, fitted to the fused depth, is printed); metres.
"""
import argparse
import glob
import json
import os
import sys

import numpy as np
from PIL import Image
from scipy import ndimage

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common as C  # noqa: E402

RES = 0.05


def load(src):
    poses = np.loadtxt(os.path.join(src, "poses.txt")).reshape(-1, 4, 4)
    k = np.loadtxt(os.path.join(src, "K.txt")).reshape(3, 3)
    names = sorted(os.path.basename(p) for p in glob.glob(os.path.join(src, "images", "*.png")))
    assert len(names) == len(poses), (len(names), len(poses))
    return poses, k, names


def depth_m(src, name):
    return np.asarray(Image.open(os.path.join(src, "depth", name))).astype(np.float64) / 1000.0


def backproject(d, k, stride):
    h, w = d.shape
    v, u = np.mgrid[0:h:stride, 0:w:stride]
    z = d[::stride, ::stride]
    m = z > 0
    return np.stack([(u[m] - k[0, 2]) / k[0, 0] * z[m], (v[m] - k[1, 2]) / k[1, 1] * z[m], z[m]], 1)


def check_pose_convention(src, poses, k, names, pairs=((0, 10), (100, 115), (200, 230), (300, 320))):
    """Median |depth_j - reprojected depth_i| for the two readings of poses.txt."""
    out = {}
    for mode in ("camera_to_world", "world_to_camera"):
        errs = []
        for i, j in pairs:
            ti = poses[i] if mode == "camera_to_world" else np.linalg.inv(poses[i])
            tj = poses[j] if mode == "camera_to_world" else np.linalg.inv(poses[j])
            pc = backproject(depth_m(src, names[i]), k, 2)
            pw = pc @ ti[:3, :3].T + ti[:3, 3]
            tinv = np.linalg.inv(tj)
            pj = pw @ tinv[:3, :3].T + tinv[:3, 3]
            pj = pj[pj[:, 2] > 0.1]
            u = np.rint(k[0, 0] * pj[:, 0] / pj[:, 2] + k[0, 2]).astype(int)
            v = np.rint(k[1, 1] * pj[:, 1] / pj[:, 2] + k[1, 2]).astype(int)
            dj = depth_m(src, names[j])
            ok = (u >= 0) & (v >= 0) & (u < dj.shape[1]) & (v < dj.shape[0])
            dd = dj[v[ok], u[ok]]
            g = dd > 0
            errs.append(float(np.median(np.abs(dd[g] - pj[ok][g, 2]))) if g.sum() > 100 else float("nan"))
        out[mode] = errs
    return out


def fuse(src, poses, k, names, stride=2):
    pts = []
    for i, n in enumerate(names):
        pc = backproject(depth_m(src, n), k, stride)
        pts.append((pc @ poses[i, :3, :3].T + poses[i, :3, 3]).astype(np.float32))
    return np.concatenate(pts)


def fit_plane(p, c, n, tol, iters=4):
    for _ in range(iters):
        sel = p[np.abs((p - c) @ n) < tol]
        c = sel.mean(0)
        _, _, vt = np.linalg.svd(sel[:: max(1, len(sel) // 200000)] - c, full_matrices=False)
        n = vt[2] * np.sign(vt[2][1])
    rms = float(np.sqrt(np.mean(((sel - c) @ n) ** 2)))
    return c, n, rms, len(sel)


def rotation_between(a, b):
    """The rotation taking unit vector a onto unit vector b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(np.dot(a, b))
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def peak(values, lo, hi, bin_=0.02):
    h, e = np.histogram(values, bins=np.arange(lo, hi + bin_, bin_))
    i = int(np.argmax(h))
    return 0.5 * (e[i] + e[i + 1]), int(h[i])


def level_on_floor(pts, cam_y_min, gap):
    """The floor of fused points (y roughly up): the largest horizontal peak
    between 3 m and `gap` below the lowest camera, a plane fitted to it. Returns
    the points levelled (the floor normal rotated onto +y) with the floor at
    y = 0, the levelling rotation, the floor's height before the shift, and the
    plane (centre, normal, rms, count) in the unlevelled frame."""
    y0, _ = peak(pts[:, 1], cam_y_min - 3.0, cam_y_min - gap)
    c, n, rms, cnt = fit_plane(pts, np.array([0, y0, 0]), np.array([0, 1.0, 0]), 0.05)
    lev = rotation_between(n, np.array([0, 1.0, 0]))
    pts = pts @ lev.T
    floor_y = float(np.median((pts[np.abs(pts[:, 1] - (lev @ c)[1]) < 0.03])[:, 1]))
    pts[:, 1] -= floor_y
    return pts, lev, floor_y, (c, n, rms, cnt)


def build_plan(pts, cams, floor_y, ceil_y, band_lo, band_hi, min_count=3, gap_m=0.4, min_wall_cells=12,
               walk_clear_m=0.15, walked_piece_max_m=2.0, max_step_m=0.5):
    """Top-down occupancy at RES: map x = world x, map y = -world z. A piece
    of wall (8-connected wall cells) that the camera's path (`cams` in order;
    steps longer than `max_step_m`, tracking jumps, are not walked) passes
    within `walk_clear_m` of is taken for something hanging in the wall band
    (a free-standing door header, a lamp): it is dropped if it spans at most
    `walked_piece_max_m` along either axis. A pillar or a short partition the
    head brushes past within `walk_clear_m` would go too, so keep that
    distance under a person's clearance. A larger piece is kept and reported
    (`wall_pieces_walked_through_kept`): dropping it could take a room's walls
    with it — a door header joined to the walls beside it is such a piece.
    `walk_clear_m` <= 0 drops nothing."""
    mx, my = pts[:, 0], -pts[:, 2]
    cx, cy = cams[:, 0], -cams[:, 2]
    margin = 1.0
    x0, y0 = min(mx.min(), cx.min()) - margin, min(my.min(), cy.min()) - margin
    x1, y1 = max(mx.max(), cx.max()) + margin, max(my.max(), cy.max()) + margin
    cols, rows = int(np.ceil((x1 - x0) / RES)), int(np.ceil((y1 - y0) / RES))
    plan = C.Plan(np.full((rows, cols), C.UNKNOWN, np.uint8), RES, (x0, y0))

    def count(sel):
        r, c = plan.to_cell(mx[sel], my[sel])
        g = np.zeros((rows, cols), np.int32)
        np.add.at(g, (r.astype(int), c.astype(int)), 1)
        return g

    band = (pts[:, 1] > band_lo) & (pts[:, 1] < band_hi)
    floor = np.abs(pts[:, 1] - floor_y) < 0.04
    wall = count(band) >= min_count
    disk = ndimage.generate_binary_structure(2, 1)
    wall = ndimage.binary_closing(wall, disk, iterations=2)
    lab, n = ndimage.label(wall, np.ones((3, 3)))
    sizes = ndimage.sum(wall, lab, np.arange(1, n + 1))
    wall = np.isin(lab, 1 + np.flatnonzero(sizes >= min_wall_cells))
    # The path: every camera position, and every RES / 2 between consecutive
    # ones less than max_step_m apart.
    xy = np.stack([cx, cy], 1)
    seg = np.diff(xy, axis=0)
    length = np.linalg.norm(seg, axis=1)
    n_sub = np.maximum(1, np.ceil(length / (RES / 2)).astype(int))
    path = np.concatenate([xy] + [xy[i] + seg[i] * np.linspace(0, 1, n_sub[i] + 1)[:, None]
                                  for i in range(len(seg)) if length[i] <= max_step_m])
    pr, pc = plan.to_cell(path[:, 0], path[:, 1])
    on_path = np.zeros((rows, cols), bool)
    on_path[pr.astype(int), pc.astype(int)] = True
    walked_through = np.zeros_like(wall)
    kept = []
    if walk_clear_m > 0:
        near_path = ndimage.distance_transform_edt(~on_path) * RES <= walk_clear_m
        lab, n = ndimage.label(wall, np.ones((3, 3)))
        pieces = ndimage.find_objects(lab)
        drop = []
        for p in np.unique(lab[wall & near_path]):
            rs, cs = pieces[p - 1]
            span_m = max(rs.stop - rs.start, cs.stop - cs.start) * RES
            (drop if span_m <= walked_piece_max_m else kept).append(int(p))
        walked_through = np.isin(lab, drop)
        for p in kept:
            print(f"plan: the camera's path passes through a piece of wall {int((lab == p).sum())} cells large, "
                  f"over {walked_piece_max_m} m across: kept", file=sys.stderr)
    wall &= ~walked_through
    floor_seen = count(floor) >= min_count
    # Where the wearer walked is floor too (the camera rarely sees the floor
    # right under it): a 0.3 m disc around every camera position.
    walked = np.zeros_like(floor_seen)
    r, c = plan.to_cell(cx, cy)
    walked[r.astype(int), c.astype(int)] = True
    walked = ndimage.binary_dilation(walked, disk, iterations=int(round(0.3 / RES)))
    free = ndimage.binary_closing(floor_seen | walked, disk, iterations=3)
    free = ndimage.binary_fill_holes(free) & ~wall
    # Cabinets and desks against a wall hide the floor in front of it: grow
    # free space up to gap_m towards walls, never through a wall cell.
    free = ndimage.binary_dilation(free, disk, iterations=int(round(gap_m / RES)), mask=~wall)
    # Keep the free space the cameras stood in.
    lab, n = ndimage.label(free, disk)
    keep = set(lab[r.astype(int), c.astype(int)]) - {0}
    free = np.isin(lab, list(keep))
    plan.cells[free] = C.FREE
    plan.cells[wall] = C.WALL
    stats = {"cells": [rows, cols], "wall_cells": int(wall.sum()), "free_cells": int(free.sum()),
             "floor_seen_cells": int(floor_seen.sum()), "band_points": int(band.sum()),
             "wall_cells_walked_through": int(walked_through.sum()),
             "wall_pieces_walked_through_kept": len(kept)}
    return plan, stats


def floor_line_check(depth, k, r_cg, label, cam_height, tol=0.15):
    """Where the label's floor line (the floor point at the label's z-depth below
    each column's centre) falls inside the photo, the photo's own depth there,
    as a level-frame z-depth: 'agree' within tol, 'nearer' (furniture or an
    unmapped wall in front: the label may be too far) or 'farther' (the photo
    sees past the labelled wall: the label is too near). Returns counts."""
    out = {"agree": 0, "nearer": 0, "farther": 0}
    kinv = np.linalg.inv(k)
    for i in range(C.COLUMNS):
        z = label[i]
        if not np.isfinite(z):
            continue
        u = 4 * i + 1.5
        x, y, ok = C.model_to_source(k, r_cg, np.array([u]), np.array([C.CY + C.FY * cam_height / z]))
        xi, yi = int(np.rint(x[0])), int(np.rint(y[0]))
        if not ok[0] or not (0 <= xi < depth.shape[1] and 0 <= yi < depth.shape[0]) or depth[yi, xi] <= 0:
            continue
        pc = depth[yi, xi] * (kinv @ np.array([x[0], y[0], 1.0]))
        zl = (r_cg.T @ pc)[2]  # the point's depth in the level frame
        key = "agree" if abs(zl - z) <= tol else ("nearer" if zl < z else "farther")
        out[key] += 1
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", required=True, help="sample-data/hololens-dataset/000")
    ap.add_argument("--out", required=True)
    ap.add_argument("--fps", type=float, default=10.0, help="assumed frame rate (no timestamps in the data)")
    ap.add_argument("--band-above-floor", type=float, default=1.9)
    ap.add_argument("--band-below-ceiling", type=float, default=0.15)
    ap.add_argument("--overlays", default="0,60,120,180,240,300,360")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    poses, k, names = load(args.src)
    report = {"source": "github ardaduz/deep-video-mvs sample-data/hololens-dataset/000", "frames": len(names)}

    conv = check_pose_convention(args.src, poses, k, names)
    print("re-projection median error (m), per pair:", json.dumps(conv))
    assert np.nanmedian(conv["camera_to_world"]) < 0.05 < np.nanmedian(conv["world_to_camera"]), conv
    report["pose_check_median_m"] = {m: [x if np.isfinite(x) else None for x in v] for m, v in conv.items()}

    pts = fuse(args.src, poses, k, names).astype(np.float64)
    cams = poses[:, :3, 3]
    # Level the world exactly on the floor (its normal onto +y), floor at y = 0.
    pts, lev, floor_y, (c, n, rms, cnt) = level_on_floor(pts, cams[:, 1].min(), 0.5)
    tilt = float(np.degrees(np.arccos(n[1])))
    print(f"floor plane: normal {n.round(5).tolist()} ({tilt:.3f} deg from world +y), rms {rms*1000:.1f} mm, {cnt} points")
    assert tilt < 2.0, "world +y is not up"
    report.update(floor_normal=n.tolist(), floor_tilt_deg=tilt, floor_rms_m=rms)
    r_wc = np.einsum("ij,njk->nik", lev, poses[:, :3, :3])
    p_w = cams @ lev.T
    p_w[:, 1] -= floor_y
    cam_h = p_w[:, 1].copy()
    ceil0, ccount = peak(pts[:, 1], cam_h.max() + 0.3, cam_h.max() + 3.0)
    ceil_pts = pts[np.abs(pts[:, 1] - ceil0) < 0.05, 1]
    ceil_y = float(np.median(ceil_pts))
    print(f"camera height above the floor {cam_h.min():.3f}-{cam_h.max():.3f} m (median {np.median(cam_h):.3f}); "
          f"ceiling {ceil_y:.3f} m above the floor ({len(ceil_pts)} points)")
    report.update(cam_height_range=[float(cam_h.min()), float(cam_h.max())], ceiling_height_m=ceil_y)

    band_lo, band_hi = args.band_above_floor, ceil_y - args.band_below_ceiling
    plan, st = build_plan(pts, p_w, 0.0, ceil_y, band_lo, band_hi)
    print(f"plan: band {band_lo:.2f}-{band_hi:.2f} m, {json.dumps(st)}")
    report.update(plan=st, band_m=[band_lo, band_hi])
    for d in ("plan", "rec/map", "overlays"):
        os.makedirs(os.path.join(args.out, d), exist_ok=True)
    plan.save(os.path.join(args.out, "plan", "hololens.yaml"))
    plan.save(os.path.join(args.out, "rec", "map", "hololens.yaml"))

    out = C.CaptureWriter(
        args.out, "hololens", plan, k, 540, 360, ceil_y, {int(i) for i in args.overlays.split(",") if i},
        source="HoloLens sample of DeepVideoMVS (github ardaduz/deep-video-mvs, MIT), converted by tools/realdata/hololens.py",
        extra={"fps_assumed": args.fps, "ceiling_height_m": ceil_y},
        depth_k=k, depth_size=(540, 360),
    )
    fl_check = {"agree": 0, "nearer": 0, "farther": 0}
    for i, name in enumerate(names):
        img = np.asarray(Image.open(os.path.join(args.src, "images", name)).convert("RGB"))
        depth_mm = np.asarray(Image.open(os.path.join(args.src, "depth", name)))
        r_cg, strict = out.frame(i / args.fps, name, img, r_wc[i], p_w[i], depth_mm=depth_mm)
        for key, v in floor_line_check(depth_m(args.src, name), k, r_cg, strict, cam_h[i]).items():
            fl_check[key] += v
    report.update(out.close())
    tot = max(1, sum(fl_check.values()))
    print("floor-line check (photo depth at the label's floor line, level z, tol 0.15 m): " +
          ", ".join(f"{k_} {v / tot * 100:.1f} %" for k_, v in fl_check.items()) + f" of {tot} columns")
    report["floor_line_check"] = fl_check
    with open(os.path.join(args.out, "report.json"), "w") as fo:
        json.dump(report, fo, indent=2)


if __name__ == "__main__":
    main()
