#!/usr/bin/env python3
"""Converts one real TUM RGB-D sequence, `rgbd_dataset_freiburg1_rpy` (a Kinect
held at a desk and turned in place about roll, pitch and yaw; 640 x 480 colour,
uint16 depth in 1/5000 m registered to the colour camera, 100 Hz motion-capture
ground truth), into f3loc real-photo checks:

    python tools/realdata/tum.py --src DIR/data --out DATA/real/tum_rpy

The images, depth and ground truth are TUM RGB-D's, CC BY 4.0: J. Sturm,
N. Engelhard, F. Endres, W. Burgard, D. Cremers, "A Benchmark for the
Evaluation of RGB-D SLAM Systems", IROS 2012 (the copy read is the unmodified
`data/` of github jmstark/gpu_odometry @ aec7c853676c7d809d9fd89e728c3f54b725a63e,
whose headers name `rgbd_dataset_freiburg1_rpy.bag`).

writes into --out what tools/realdata/hololens.py writes (see its docstring):
* `plan/tum_rpy.yaml` + `.png`: a map_server floorplan (0.05 m) derived from the
  fused depth: walls = points in a height band above the furniture and below the
  ceiling, free = cells seen as floor or crossed by a depth ray (seen through:
  no floor-to-ceiling wall there), unknown elsewhere;
* `tum_rpy.npz` (Lanczos-shrunk photo, then bilinear) and `tum_rpy_sdk.npz`
  (bilinear from the full photo, as the SDK's Aligner): images (N,120,160,3) in
  the level model camera, masks, depth40 (N,40) z-depth to the first wall, NaN
  where the ray reaches unknown space or 15 m first, cam_height (N,), names;
* `rec/`: a recording in the SDK's format (the undistorted photos as PNG, their
  intrinsics, gravity from the pose, the pose as VIO, truth on the plan, labels)
  with the plan in rec/map/;
* `overlays/`: a few frames with the label's floor line (green) and ceiling
  line (cyan) over the model image and over the photo;
* `report.json`: every check's figures.

Calibration: TUM's fr1 colour intrinsics (fx 517.3, fy 516.5, cx 318.6,
cy 255.3, k1 0.2624, k2 -0.9531, p1 -0.0054, p2 0.0026, k3 1.1633). The colour
images are undistorted (bilinear) into a pinhole camera with TUM's cx, cy and
the focal lengths scaled up just enough that every pixel comes from inside the
photo; the depth images, registered by the sensor to the raw colour image, are
resampled through the same map (nearest neighbour, z unchanged). Depth beyond
--max-depth (4.5 m: Kinect depth is unreliable further) is not used, so walls
further than that are unknown on the plan.

Conventions, verified on the data at every run (printed): the ground truth is
world_from_camera (camera-to-world) of the colour camera's optical centre with
OpenCV axes (re-projecting frame i's depth into frame j agrees to about a
centimetre only that way); the motion-capture world's +z is up (the floor
plane's normal fitted to the fused depth, and the accelerometer, which matches
the poses' gravity only for world up = +-z); metres. The converter turns the
world into hololens.py's y-up frame (x, y, z) -> (x, z, -y), so that the plan's
x, y are the motion-capture world's x, y.

One viewpoint only: the camera centre stays within about 5 cm (rms) at 1.38-1.57 m
above the floor, its optical axis 2-74 deg (median 34) below level, over 126
deg of heading: the set is 672 views from one place, not a walk, and a desk
hides the wall bases in nearly all of them. Walls come out 3.4 m (a 2.8 m
high cupboard / shelf wall) and 3.9 m away; the ceiling, 2.9 m, is seen only
as a strip 3.8-5 m away above that wall.
"""
import argparse
import json
import os
import sys

import numpy as np
from PIL import Image
from scipy import ndimage
from scipy.spatial.transform import Rotation, Slerp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common as C  # noqa: E402
import hololens as HL  # noqa: E402  (level_on_floor, peak, backproject, floor_line_check)

RES = 0.05
NAME = "tum_rpy"
K_RAW = np.array([[517.3, 0, 318.6], [0, 516.5, 255.3], [0, 0, 1.0]])
DIST = (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)  # k1 k2 p1 p2 k3
DEPTH_SCALE = 5000.0
# The motion-capture world (z up) into hololens.py's frame (y up): (x, y, z) -> (x, z, -y).
A_YUP = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])


def read_list(path):
    return [line.split() for line in open(path) if line.strip() and not line.startswith("#")]


def associate(src, tol=0.02):
    """Colour frames with their nearest depth frame (each depth frame used once)
    and ground truth bracketing the colour timestamp, all within tol seconds.
    Returns [(t_rgb, rgb_file, t_depth, depth_file)], the ground truth array and
    figures."""
    rgb, dep = read_list(os.path.join(src, "rgb.txt")), read_list(os.path.join(src, "depth.txt"))
    gt = np.loadtxt(os.path.join(src, "groundtruth.txt"))
    tr, td, tg = np.array([float(r[0]) for r in rgb]), np.array([float(r[0]) for r in dep]), gt[:, 0]
    best = {}
    for i, t in enumerate(tr):
        j = int(np.argmin(np.abs(td - t)))
        d = abs(td[j] - t)
        if d < tol and (j not in best or d < best[j][1]):
            best[j] = (i, d)
    frames, no_gt = [], 0
    for j, (i, _) in sorted(best.items(), key=lambda kv: kv[1][0]):
        ok = True
        for t in (tr[i], td[j]):
            k = int(np.searchsorted(tg, t))
            ok &= 0 < k < len(tg) and t - tg[k - 1] <= tol and tg[k] - t <= tol
        if ok:
            frames.append((tr[i], rgb[i][1], td[j], dep[j][1]))
        else:
            no_gt += 1
    dt = np.array([abs(f[0] - f[2]) for f in frames])
    stats = {"rgb": len(rgb), "depth": len(dep), "groundtruth": len(gt), "associated": len(frames),
             "dropped_no_groundtruth_within_tol": no_gt, "rgb_depth_dt_median_s": float(np.median(dt)),
             "rgb_depth_dt_max_s": float(dt.max())}
    return frames, gt, stats


def pose_at(gt, t):
    """world_from_camera 4x4 at time t: slerp / linear between the two bracketing
    ground-truth samples (the camera turns at a median 67 deg/s)."""
    tg = gt[:, 0]
    k = int(np.searchsorted(tg, t))
    rot = Slerp(tg[k - 1:k + 1], Rotation.from_quat(gt[k - 1:k + 1, 4:8]))([t]).as_matrix()[0]
    a = (t - tg[k - 1]) / (tg[k] - tg[k - 1])
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, (1 - a) * gt[k - 1, 1:4] + a * gt[k, 1:4]
    return out


def distorted_coords(k, w, h):
    """Raw-photo pixel (x, y) shown by each pixel of the pinhole camera k (Brown
    model with TUM's coefficients on K_RAW)."""
    k1, k2, p1, p2, k3 = DIST
    v, u = np.mgrid[0:h, 0:w].astype(float)
    x, y = (u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd * K_RAW[0, 0] + K_RAW[0, 2], yd * K_RAW[1, 1] + K_RAW[1, 2]


def undistortion(w=640, h=480):
    """The pinhole K of the undistorted photos (K_RAW's centre, focal lengths
    scaled by the least s >= 1 for which every pixel maps inside the raw photo)
    and the map."""
    lo, hi = 1.0, 1.5
    for _ in range(40):
        s = 0.5 * (lo + hi)
        k = K_RAW.copy()
        k[0, 0] *= s
        k[1, 1] *= s
        mx, my = distorted_coords(k, w, h)
        inside = (mx >= -0.5).all() and (my >= -0.5).all() and (mx < w - 0.5).all() and (my < h - 0.5).all()
        lo, hi = (lo, s) if inside else (s, hi)
    k = K_RAW.copy()
    k[0, 0] *= hi
    k[1, 1] *= hi
    mx, my = distorted_coords(k, w, h)
    return k, mx, my, hi


def undistort_rgb(img, mx, my):
    return np.clip(np.rint(C.bilinear(img.astype(np.float32), mx, my)), 0, 255).astype(np.uint8)


def undistort_depth(d, mx, my):
    xi, yi = np.rint(mx).astype(int), np.rint(my).astype(int)
    ok = (xi >= 0) & (yi >= 0) & (xi < d.shape[1]) & (yi < d.shape[0])
    out = np.zeros(mx.shape)
    out[ok] = d[yi[ok], xi[ok]]
    return out


def depth_m(src, name, mx, my):
    return undistort_depth(np.asarray(Image.open(os.path.join(src, name))).astype(np.float64) / DEPTH_SCALE, mx, my)


def check_pose_convention(src, frames, gt, k, mx, my, gap=12, n_pairs=8):
    """Median |depth_j - reprojected depth_i| (m) for the two readings of the
    ground truth, pairs `gap` frames apart spread over the sequence."""
    starts = np.linspace(0, len(frames) - gap - 1, n_pairs).astype(int)
    out = {}
    for mode in ("camera_to_world", "world_to_camera"):
        errs = []
        for i in starts:
            j = i + gap
            ti, tj = pose_at(gt, frames[i][2]), pose_at(gt, frames[j][2])
            if mode == "world_to_camera":
                ti, tj = np.linalg.inv(ti), np.linalg.inv(tj)
            pw = HL.backproject(depth_m(src, frames[i][3], mx, my), k, 2) @ ti[:3, :3].T + ti[:3, 3]
            tinv = np.linalg.inv(tj)
            pj = pw @ tinv[:3, :3].T + tinv[:3, 3]
            pj = pj[pj[:, 2] > 0.1]
            u = np.rint(k[0, 0] * pj[:, 0] / pj[:, 2] + k[0, 2]).astype(int)
            v = np.rint(k[1, 1] * pj[:, 1] / pj[:, 2] + k[1, 2]).astype(int)
            dj = depth_m(src, frames[j][3], mx, my)
            ok = (u >= 0) & (v >= 0) & (u < dj.shape[1]) & (v < dj.shape[0])
            dd = dj[v[ok], u[ok]]
            g = dd > 0
            errs.append(float(np.median(np.abs(dd[g] - pj[ok][g, 2]))) if g.sum() > 100 else float("nan"))
        out[mode] = errs
    return out, [[int(i), int(i + gap)] for i in starts]


def check_up_with_accelerometer(src, frames, gt):
    """The accelerometer (specific force, the Kinect's own axes) against each
    candidate world up axis: for each, the signed axis permutation mapping it
    best onto the pose's up in the camera frame and the median angle left (deg).
    Only the true up axis (up to sign) fits all orientations."""
    import itertools

    a = np.loadtxt(os.path.join(src, "accelerometer.txt"))
    acc = np.array([[np.interp(f[0], a[:, 0], a[:, c]) for c in (1, 2, 3)] for f in frames])
    acc /= np.linalg.norm(acc, axis=1, keepdims=True)
    rots = np.array([pose_at(gt, f[0])[:3, :3] for f in frames])
    perms = []
    for p in itertools.permutations(range(3)):
        for s in itertools.product((1, -1), repeat=3):
            m = np.zeros((3, 3))
            m[range(3), p] = s
            perms.append(m)
    out = {}
    for name, axis in (("x", 0), ("y", 1), ("z", 2)):
        up_c = rots[:, axis, :]  # world axis in the camera frame: R_wc^T e
        out[name] = min(float(np.degrees(np.median(np.arccos(np.clip(np.sum((acc @ m.T) * up_c, 1), -1, 1)))))
                        for m in perms)
    return out


def fuse(src, frames, gt, k, mx, my, max_depth, stride=4):
    """Fused depth points (y-up world) and, per frame, the camera centre and
    its points (for carving)."""
    pts, per = [], []
    for f in frames:
        t = pose_at(gt, f[2])
        r, c = A_YUP @ t[:3, :3], A_YUP @ t[:3, 3]
        pc = HL.backproject(depth_m(src, f[3], mx, my), k, stride)
        pc = pc[pc[:, 2] < max_depth]
        pw = (pc @ r.T + c).astype(np.float32)
        pts.append(pw)
        per.append(c)
    return np.concatenate(pts), pts, np.array(per)


def build_plan(pts, per_frame, cams, band_lo, band_hi, min_count=3, wall_rel=0.25, gap_m=0.15, stop_short=0.1,
               min_wall_cells=12, carve_every=2):
    """Top-down occupancy at RES: map x = world x, map y = -world z (levelled,
    floor at y = 0). Walls as hololens.py; free = cells seen as floor, a 0.3 m
    disc around the camera, and the cells every depth ray crosses up to
    stop_short before its end if it ends below band_hi (a wall would have
    stopped it),
    closed, grown by gap_m but never through a wall, kept where the camera
    stood."""
    mx, my = pts[:, 0], -pts[:, 2]
    cx, cy = cams[:, 0], -cams[:, 2]
    margin = 1.0
    x0, y0 = min(mx.min(), cx.min()) - margin, min(my.min(), cy.min()) - margin
    x1, y1 = max(mx.max(), cx.max()) + margin, max(my.max(), cy.max()) + margin
    cols, rows = int(np.ceil((x1 - x0) / RES)), int(np.ceil((y1 - y0) / RES))
    plan = C.Plan(np.full((rows, cols), C.UNKNOWN, np.uint8), RES, (x0, y0))

    def count(x, y):
        r, c = plan.to_cell(x, y)
        g = np.zeros((rows, cols), np.int32)
        np.add.at(g, (r.astype(int), c.astype(int)), 1)
        return g

    band = (pts[:, 1] > band_lo) & (pts[:, 1] < band_hi)
    floor = np.abs(pts[:, 1]) < 0.04
    # Kinect depth at 3-4 m scatters by several centimetres: a cell is wall where the band points are at
    # least wall_rel of the densest cell within 0.15 m, so that the noise in front of a wall does not
    # bring the labels nearer.
    band_count = count(mx[band], my[band])
    wall = (band_count >= min_count) & (band_count >= wall_rel * ndimage.maximum_filter(band_count, size=7))
    disk = ndimage.generate_binary_structure(2, 1)
    wall = ndimage.binary_closing(wall, disk, iterations=2)
    lab, n = ndimage.label(wall, np.ones((3, 3)))
    sizes = ndimage.sum(wall, lab, np.arange(1, n + 1))
    wall = np.isin(lab, 1 + np.flatnonzero(sizes >= min_wall_cells))
    floor_seen = count(mx[floor], my[floor]) >= min_count
    carved = np.zeros((rows, cols), bool)
    steps = np.arange(0.0, 1.0, RES / 2 / 6.0)[None, :]  # fractions of a ray, fine enough for 6 m
    for i in range(0, len(per_frame), carve_every):
        p, c = per_frame[i][::4].astype(np.float64), cams[i]
        p = p[p[:, 1] < band_hi]  # a ray ending below the walls' top would have been stopped by a wall
        d = np.hypot(p[:, 0] - c[0], p[:, 2] - c[2])
        keep = d > stop_short
        p, d = p[keep], d[keep]
        frac = steps * ((d - stop_short) / d)[:, None]
        sx = c[0] + (p[:, 0:1] - c[0]) * frac
        sz = c[2] + (p[:, 2:3] - c[2]) * frac
        r, cc = plan.to_cell(sx.ravel(), -sz.ravel())
        carved[r.astype(int), cc.astype(int)] = True
    walked = np.zeros_like(floor_seen)
    r, c = plan.to_cell(cx, cy)
    walked[r.astype(int), c.astype(int)] = True
    walked = ndimage.binary_dilation(walked, disk, iterations=int(round(0.3 / RES)))
    free = ndimage.binary_closing(floor_seen | walked | carved, disk, iterations=2)
    free = ndimage.binary_fill_holes(free) & ~wall
    free = ndimage.binary_dilation(free, disk, iterations=int(round(gap_m / RES)), mask=~wall)
    lab, n = ndimage.label(free, disk)
    keep = set(lab[r.astype(int), c.astype(int)]) - {0}
    free = np.isin(lab, list(keep))
    plan.cells[free] = C.FREE
    plan.cells[wall] = C.WALL
    stats = {"cells": [rows, cols], "wall_cells": int(wall.sum()), "free_cells": int(free.sum()),
             "floor_seen_cells": int(floor_seen.sum()), "carved_cells": int(carved.sum()),
             "band_points": int(band.sum())}
    return plan, stats


def ceiling_peak(values, lo, hi, bin_=0.02):
    """The height bin above the camera that stands out most over the bins 6-30
    cm below it (a horizontal surface, where walls give a smooth decline):
    (height, count, ratio)."""
    h, e = np.histogram(values, bins=np.arange(lo - 0.3, hi + bin_, bin_))
    best = (0.0, 0, 0.0)
    for i in range(15, len(h)):
        score = h[i] / (h[i - 15:i - 2].mean() + 1.0)
        if score > best[2]:
            best = (0.5 * (e[i] + e[i + 1]), int(h[i]), float(score))
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", required=True, help="the sequence's folder (rgb/, depth/, rgb.txt, depth.txt, groundtruth.txt)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--max-depth", type=float, default=4.5, help="depth further than this is not used (m)")
    ap.add_argument("--band-above-floor", type=float, default=1.9)
    ap.add_argument("--band-below-ceiling", type=float, default=0.15)
    ap.add_argument("--wall-rel", type=float, default=0.25,
                    help="a wall cell holds at least this share of the band points of the densest cell near it")
    ap.add_argument("--overlays", default="auto",
                    help="frame indices, or auto: the frame nearest level in each seventh of the sequence")
    ap.add_argument("--wall-line-heights", default="1.0,2.3",
                    help="heights (m) of further line checks, above the desks (the floor line is nearly always "
                         "behind a desk here)")
    ap.add_argument("--plan-only", action="store_true", help="stop after the checks and the plan")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    frames, gt, assoc = associate(args.src)
    print("association:", json.dumps(assoc))
    report = {"source": "TUM RGB-D rgbd_dataset_freiburg1_rpy (CC BY 4.0; Sturm et al., IROS 2012), as the data/ of "
                        "github jmstark/gpu_odometry @ aec7c853676c7d809d9fd89e728c3f54b725a63e",
              "licence": "CC BY 4.0; attribution: J. Sturm, N. Engelhard, F. Endres, W. Burgard, D. Cremers, "
                         "'A Benchmark for the Evaluation of RGB-D SLAM Systems', IROS 2012",
              "association": assoc, "frames": len(frames)}
    k, umx, umy, s = undistortion()
    print(f"undistorted pinhole: fx {k[0, 0]:.2f} fy {k[1, 1]:.2f} cx {k[0, 2]:.1f} cy {k[1, 2]:.1f} "
          f"(focal x {s:.4f} so that every pixel comes from inside the photo)")
    report["undistorted_K"] = k.tolist()
    report["undistortion"] = ("colour: bilinear into the pinhole undistorted_K (TUM fr1 colour calibration, Brown "
                              "k1 k2 p1 p2 k3); depth (registered to the raw colour image by the sensor): the same "
                              f"map, nearest neighbour, z unchanged, value/{DEPTH_SCALE:g} m, none beyond "
                              f"{args.max_depth:g} m")

    conv, pairs = check_pose_convention(args.src, frames, gt, k, umx, umy)
    print("re-projection median error (m), pairs", pairs, ":", json.dumps(conv))
    assert np.nanmedian(conv["camera_to_world"]) < 0.05 < np.nanmedian(conv["world_to_camera"]), conv
    report["pose_check_pairs"] = pairs
    report["pose_check_median_m"] = {m: [x if np.isfinite(x) else None for x in v] for m, v in conv.items()}
    acc = check_up_with_accelerometer(args.src, frames, gt)
    print("accelerometer vs each world axis as up (median angle, deg, best axis mapping):", json.dumps(acc))
    assert min(acc, key=acc.get) == "z", acc
    report["accelerometer_up_check_deg"] = acc

    pts, per_frame, cams = fuse(args.src, frames, gt, k, umx, umy, args.max_depth)
    pts = pts.astype(np.float64)
    # Level the world exactly on the floor (its normal onto +y), floor at y = 0.
    pts, lev, floor_y, (c, n, rms, cnt) = HL.level_on_floor(pts, cams[:, 1].min(), 1.0)
    tilt = float(np.degrees(np.arccos(n[1])))
    n_mocap = A_YUP.T @ n
    print(f"floor plane: normal (motion-capture frame) {n_mocap.round(5).tolist()} ({tilt:.3f} deg from +z), "
          f"rms {rms*1000:.1f} mm, {cnt} points, {cams[:, 1].mean() - c[1]:.3f} m below the camera")
    assert tilt < 2.0, "motion-capture +z is not up"
    report.update(floor_normal_mocap=n_mocap.tolist(), floor_tilt_deg=tilt, floor_rms_m=rms, floor_points=cnt)
    per_frame = [(p.astype(np.float64) @ lev.T - [0, floor_y, 0]).astype(np.float32) for p in per_frame]
    cams = cams @ lev.T
    cams[:, 1] -= floor_y
    h_tab, n_tab = HL.peak(pts[:, 1], 0.3, cams[:, 1].min() - 0.2)
    print(f"largest horizontal surface between 0.3 m and the camera: {h_tab:.2f} m ({n_tab} points)")
    report["table_height_m"] = h_tab

    r_wc, p_w, cam_h = [], [], []
    for f in frames:
        t = pose_at(gt, f[0])
        r_wc.append(lev @ A_YUP @ t[:3, :3])
        pw = lev @ A_YUP @ t[:3, 3]
        pw[1] -= floor_y
        p_w.append(pw)
    r_wc, p_w = np.array(r_wc), np.array(p_w)
    cam_h = p_w[:, 1].copy()
    ceil0, ccount, cscore = ceiling_peak(pts[:, 1], cam_h.max() + 0.5, cam_h.max() + 3.0)
    print(f"ceiling candidate {ceil0:.3f} m: {ccount} points in its 2 cm bin, {cscore:.1f} x the bins 6-30 cm below")
    assert cscore >= 2.0 and ccount >= 100, "no ceiling seen: no horizontal peak above the camera"
    ceil_sel = pts[np.abs(pts[:, 1] - ceil0) < 0.05]
    ceil_y = float(np.median(ceil_sel[:, 1]))
    _, _, vt = np.linalg.svd(ceil_sel - ceil_sel.mean(0), full_matrices=False)
    ceil_tilt = float(np.degrees(np.arccos(abs(vt[2][1]))))
    d_ceil = np.hypot(ceil_sel[:, 0] - cams[:, 0].mean(), ceil_sel[:, 2] - cams[:, 2].mean())
    ext = (np.ptp(ceil_sel[:, 0]), np.ptp(ceil_sel[:, 2]))
    print(f"camera height above the floor {cam_h.min():.3f}-{cam_h.max():.3f} m (median {np.median(cam_h):.3f}); "
          f"ceiling {ceil_y:.3f} m above the floor ({len(ceil_sel)} points, plane {ceil_tilt:.1f} deg from level, "
          f"{d_ceil.min():.2f}-{d_ceil.max():.2f} m away horizontally, extent {ext[0]:.2f} x {ext[1]:.2f} m)")
    report.update(cam_height_range=[float(cam_h.min()), float(cam_h.max())], cam_height_median=float(np.median(cam_h)),
                  ceiling_height_m=ceil_y, ceiling_points=int(len(ceil_sel)), ceiling_plane_tilt_deg=ceil_tilt,
                  ceiling_seen_at_m=[float(d_ceil.min()), float(d_ceil.max())])
    fwd = r_wc[:, :, 2]
    heading = np.degrees(np.unwrap(np.arctan2(-fwd[:, 2], fwd[:, 0])))
    pitch = np.degrees(np.arcsin(np.clip(fwd[:, 1], -1, 1)))
    spread = float(np.sqrt(np.sum(np.var(p_w[:, [0, 2]], 0))))
    print(f"viewpoint: camera centre spread {spread*100:.1f} cm rms, heading {heading.min():.0f} to "
          f"{heading.max():.0f} deg, optical axis {-pitch.max():.0f} to {-pitch.min():.0f} deg below level")
    report.update(cam_spread_rms_m=spread, heading_range_deg=[float(heading.min()), float(heading.max())],
                  axis_below_level_deg=[float(-pitch.max()), float(-pitch.min())])

    band_lo, band_hi = args.band_above_floor, ceil_y - args.band_below_ceiling
    plan, st = build_plan(pts, per_frame, cams, band_lo, band_hi, wall_rel=args.wall_rel)
    print(f"plan: band {band_lo:.2f}-{band_hi:.2f} m, {json.dumps(st)}")
    report.update(plan=st, band_m=[band_lo, band_hi])
    for d in ("plan", "rec/map", "overlays"):
        os.makedirs(os.path.join(args.out, d), exist_ok=True)
    plan.save(os.path.join(args.out, "plan", NAME + ".yaml"))
    plan.save(os.path.join(args.out, "rec", "map", NAME + ".yaml"))
    if args.plan_only:
        return

    if args.overlays == "auto":
        overlay_idx = {int(c[np.argmax(pitch[c])]) for c in np.array_split(np.arange(len(frames)), 7)}
    else:
        overlay_idx = {int(i) for i in args.overlays.split(",") if i}
    out = C.CaptureWriter(
        args.out, NAME, plan, k, 640, 480, ceil_y, overlay_idx,
        source="TUM RGB-D rgbd_dataset_freiburg1_rpy (CC BY 4.0, Sturm et al., IROS 2012), undistorted, "
               "converted by tools/realdata/tum.py",
        extra={"ceiling_height_m": ceil_y, "licence": "CC BY 4.0", "undistorted": True},
        depth_k=k, depth_size=(640, 480),
    )
    fl_check = {"agree": 0, "nearer": 0, "farther": 0}
    wl_heights = [float(v) for v in args.wall_line_heights.split(",") if v]
    wl_check = {h: {"agree": 0, "nearer": 0, "farther": 0} for h in wl_heights}
    t0 = frames[0][0]
    for i, f in enumerate(frames):
        img = undistort_rgb(np.asarray(Image.open(os.path.join(args.src, f[1])).convert("RGB")), umx, umy)
        dimg = depth_m(args.src, f[3], umx, umy)
        # The recording's depth image: the associated depth frame (within 0.02 s), millimetres.
        depth_mm = np.where(np.isfinite(dimg) & (dimg > 0), np.round(dimg * 1000.0), 0).astype(np.uint16)
        out.frame(f[0] - t0, os.path.basename(f[1]), img, r_wc[i], p_w[i], depth_mm=depth_mm)
        # The floor-line check against this frame's depth image, at the depth's own time (pose and labels).
        td = pose_at(gt, f[2])
        rd = lev @ A_YUP @ td[:3, :3]
        pd = lev @ A_YUP @ td[:3, 3]
        pd[1] -= floor_y
        r_cgd, r_wgd = C.level_frame(rd)
        fd = r_wgd[:, 2]
        strict_d, _ = C.column_depths(plan, pd[0], -pd[2], float(np.arctan2(-fd[2], fd[0])))
        for key, v in HL.floor_line_check(dimg, k, r_cgd, strict_d, pd[1]).items():
            fl_check[key] += v
        # The same on the walls, at heights above the desks (the floor line is nearly always behind one).
        for h in wl_heights:
            for key, v in HL.floor_line_check(dimg, k, r_cgd, strict_d, pd[1] - h).items():
                wl_check[h][key] += v
    report.update(out.close())
    tot = max(1, sum(fl_check.values()))
    print("floor-line check (photo depth at the label's floor line, level z, tol 0.15 m): " +
          ", ".join(f"{k_} {v / tot * 100:.1f} %" for k_, v in fl_check.items()) + f" of {tot} columns")
    report["floor_line_check"] = fl_check
    for h, chk in wl_check.items():
        tot = max(1, sum(chk.values()))
        print(f"wall-line check (the same at {h:.2f} m above the floor): " +
              ", ".join(f"{k_} {v / tot * 100:.1f} %" for k_, v in chk.items()) + f" of {tot} columns")
    report["wall_line_check"] = {f"{h:.2f}": chk for h, chk in wl_check.items()}
    with open(os.path.join(args.out, "report.json"), "w") as fo:
        json.dump(report, fo, indent=2)


if __name__ == "__main__":
    main()
