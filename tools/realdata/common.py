"""Shared pieces of the real-photo converters (hololens.py, tum.py, panorama.py) and of
depth_check.py: the model camera, gravity alignment as the SDK does it, ray
casting on a map_server floorplan, the check-set npz, overlays, and a writer of
the SDK's recording format (docs/recording-format.md).

Conventions (the SDK's: gravity.rs in the core crate, docs/model-format.md):
* camera frames are OpenCV's: x right, y down, z forward; pixel centres at
  integer coordinates;
* the model camera is level (gravity along +y), 160 x 120, fx = fy = 60,
  cx = 80, cy = 60; column i of the 40 covers pixels [4i, 4i + 4), its centre
  ray passes through u = 4i + 1.5;
* model pixel u shows the source pixel K_src R_cg K_model^-1 u, R_cg rotating
  the level ("gravity") frame into the source camera; a pixel is observed when
  the source point lies inside the source image (SDK: -0.5 <= s < size - 0.5);
* floorplan world frame (map_server): x right, y up the image; headings
  counter-clockwise from +x.
"""
import json
import math
import os

import numpy as np
from PIL import Image, ImageDraw

W, H = 160, 120
FX = FY = 60.0
CX, CY = 80.0, 60.0
COLUMNS = 40
MAX_DEPTH = 15.0
K_MODEL = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1.0]])

FREE, WALL, UNKNOWN = 255, 0, 205


def column_angles():
    """Angle of each column's centre ray to the optical axis, radians, positive
    to the right (clockwise seen from above)."""
    u = 4 * np.arange(COLUMNS) + 1.5
    return np.arctan((u - CX) / FX)


def level_frame(r_wc, up=(0.0, 1.0, 0.0)):
    """R_cg for a camera with world_from_camera rotation r_wc (OpenCV axes) in a
    world whose up vector is `up`: the level frame has y along gravity (-up) and
    z along the optical axis projected on the horizontal plane (the SDK's gravity
    frame: same heading, roll and pitch removed). Returns (R_cg, R_wg)."""
    up = np.asarray(up, float)
    y = -up / np.linalg.norm(up)
    f = r_wc[:, 2]
    z = f - np.dot(f, y) * y
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    r_wg = np.stack([x, y, z], 1)
    return r_wc.T @ r_wg, r_wg


def tilt_of_gravity(g):
    """(roll, pitch) as the SDK's Tilt::from_gravity (camera-frame gravity)."""
    g = np.asarray(g, float)
    return math.atan2(g[0], g[1]), math.asin(np.clip(g[2] / np.linalg.norm(g), -1, 1))


def bilinear(img, sx, sy):
    """Bilinear samples of img (h, w, c) float at float coordinates, edges
    replicated (the SDK's `bilinear`)."""
    h, w = img.shape[:2]
    sx = np.clip(sx, 0, w - 1)
    sy = np.clip(sy, 0, h - 1)
    x0 = np.floor(sx).astype(int)
    y0 = np.floor(sy).astype(int)
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    fx = (sx - x0)[..., None]
    fy = (sy - y0)[..., None]
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bot = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return top * (1 - fy) + bot * fy


def align(img, k_src, r_cg):
    """Resamples img (h, w, 3 uint8) taken with intrinsics k_src (3x3) into the
    level model camera, as the SDK's Aligner: (image uint8 (120,160,3), mask
    uint8 (120,160)). Unobserved pixels are black."""
    h, w = img.shape[:2]
    hm = k_src @ r_cg @ np.linalg.inv(K_MODEL)
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    p = np.stack([u, v, np.ones_like(u)], -1) @ hm.T
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        sx, sy = p[..., 0] / z, p[..., 1] / z
    ok = (z > 1e-9) & (sx >= -0.5) & (sy >= -0.5) & (sx < w - 0.5) & (sy < h - 0.5)
    out = bilinear(img.astype(np.float32), np.where(ok, sx, 0), np.where(ok, sy, 0))
    out = np.where(ok[..., None], np.clip(np.rint(out), 0, 255), 0).astype(np.uint8)
    return out, ok.astype(np.uint8)


def prefiltered(img, k_src, target_fx=2 * FX):
    """The image shrunk (Lanczos) so that its focal length is about target_fx,
    and its intrinsics (pixel centres at integers): bilinear resampling from it
    into the model camera does not alias. Returns (img, K)."""
    h, w = img.shape[:2]
    s = target_fx / k_src[0, 0]
    if s >= 1:
        return img, k_src
    nw, nh = max(1, round(w * s)), max(1, round(h * s))
    sx, sy = nw / w, nh / h
    small = np.asarray(Image.fromarray(img).resize((nw, nh), Image.LANCZOS))
    k = k_src.copy().astype(float)
    k[0, 0] *= sx
    k[1, 1] *= sy
    k[0, 2] = (k_src[0, 2] + 0.5) * sx - 0.5
    k[1, 2] = (k_src[1, 2] + 0.5) * sy - 0.5
    return small, k


class Plan:
    """A map_server floorplan (trinary PNG: 0 wall, 255 free, 205 unknown) with
    its resolution and origin (world pose of the lower-left pixel's corner)."""

    def __init__(self, cells, resolution, origin):
        self.cells = cells  # (rows, cols) uint8
        self.res = float(resolution)
        self.origin = (float(origin[0]), float(origin[1]))

    @staticmethod
    def load(yaml_path):
        meta = {}
        with open(yaml_path) as f:
            for line in f:
                if ":" in line:
                    k, v = line.split(":", 1)
                    meta[k.strip()] = v.strip()
        img = np.asarray(Image.open(os.path.join(os.path.dirname(yaml_path), meta["image"])).convert("L"))
        origin = [float(x) for x in meta["origin"].strip("[]").split(",")]
        return Plan(img.copy(), float(meta["resolution"]), origin)

    def save(self, yaml_path):
        base = os.path.splitext(os.path.basename(yaml_path))[0]
        Image.fromarray(self.cells).save(os.path.join(os.path.dirname(yaml_path), base + ".png"))
        with open(yaml_path, "w") as f:
            f.write(
                f"image: {base}.png\nresolution: {self.res}\norigin: [{self.origin[0]:.4f}, {self.origin[1]:.4f}, 0.0]\n"
                "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n"
            )

    def to_cell(self, x, y):
        """(row, col) floats of world (x, y); integer parts index the array."""
        rows = self.cells.shape[0]
        return rows - (np.asarray(y) - self.origin[1]) / self.res, (np.asarray(x) - self.origin[0]) / self.res

    def cast(self, x, y, angles, max_range=MAX_DEPTH, step=None):
        """Distance from (x, y) along each world heading in `angles` (radians,
        counter-clockwise from +x) to the first cell that is not free, and what
        that cell is (WALL, UNKNOWN, or FREE when max_range or the map's edge was
        reached first). March in steps of res/10."""
        step = step or self.res / 10
        angles = np.atleast_1d(angles)
        t = np.arange(1, int(max_range / step) + 1) * step
        px = x + np.cos(angles)[:, None] * t
        py = y + np.sin(angles)[:, None] * t
        r, c = self.to_cell(px, py)
        r, c = np.floor(r).astype(int), np.floor(c).astype(int)
        inside = (r >= 0) & (c >= 0) & (r < self.cells.shape[0]) & (c < self.cells.shape[1])
        v = np.full(r.shape, UNKNOWN, np.uint8)
        v[inside] = self.cells[r[inside], c[inside]]
        hit = v != FREE
        first = np.where(hit.any(1), hit.argmax(1), -1)
        dist = np.where(first >= 0, t[np.maximum(first, 0)] - step / 2, max_range)
        what = np.where(first >= 0, v[np.arange(len(angles)), np.maximum(first, 0)], FREE)
        return dist, what


def column_depths(plan, x, y, yaw, max_range=MAX_DEPTH):
    """Per-column z-depth labels from the plan: (depth40 with NaN where the ray
    reaches unknown space or max_range before a wall, depth40 as the SDK's
    DESDF sees it: unknown blocks, capped at max_range)."""
    a = column_angles()
    d, what = plan.cast(x, y, yaw - a, max_range)
    z = d * np.cos(a)
    strict = np.where(what == WALL, z, np.nan)
    return strict.astype(np.float32), np.minimum(z, max_range).astype(np.float32)


def rays11(plan, x, y, yaw, max_range=MAX_DEPTH):
    """The SDK's 11 rays, left to right (yaw + 50 deg ... yaw - 50 deg), distance
    to the first non-free cell (unknown blocks, as in the DESDF)."""
    ang = yaw + np.radians(10.0 * (5 - np.arange(11)))
    d, _ = plan.cast(x, y, ang, max_range)
    return np.minimum(d, max_range).astype(np.float32)


def save_set(path, images, masks, depth40, cam_height, names, **extra):
    np.savez_compressed(
        path,
        images=np.asarray(images, np.uint8),
        masks=np.asarray(masks, np.uint8),
        depth40=np.asarray(depth40, np.float32),
        cam_height=np.asarray(cam_height, np.float32),
        names=np.asarray(names),
        **extra,
    )


def overlay(img, mask, depth40, cam_height, ceiling_above=None, pred=None, scale=3):
    """The model image enlarged, unobserved pixels tinted, with the floor line
    the label implies (row = cy + fy h / z, green), the ceiling line if the
    ceiling height above the camera is known (cyan), and a prediction's floor
    line (red) if given."""
    im = img.copy()
    im[mask == 0] = (im[mask == 0] * 0.3 + np.array([60, 0, 60]) * 0.7).astype(np.uint8)
    pic = Image.fromarray(im).resize((W * scale, H * scale), Image.NEAREST)
    d = ImageDraw.Draw(pic)

    def line(z, h, colour):
        for i in range(COLUMNS):
            if not np.isfinite(z[i]) or z[i] <= 0:
                continue
            row = CY + FY * h / z[i]
            d.line([(4 * i * scale, row * scale), ((4 * i + 4) * scale - 1, row * scale)], fill=colour, width=2)

    line(depth40, cam_height, (0, 255, 0))
    if ceiling_above is not None:
        line(depth40, -ceiling_above, (0, 255, 255))
    if pred is not None:
        line(pred, cam_height, (255, 0, 0))
    return pic


def model_to_source(k_src, r_cg, u, v):
    """Source pixel (x, y) and validity of model pixels (u, v)."""
    hm = k_src @ r_cg @ np.linalg.inv(K_MODEL)
    p = np.stack([np.asarray(u, float), np.asarray(v, float), np.ones(np.shape(u))], -1) @ hm.T
    ok = p[..., 2] > 1e-9
    return p[..., 0] / p[..., 2], p[..., 1] / p[..., 2], ok


def photo_overlay(img, k_src, r_cg, depth40, cam_height, ceiling_above=None):
    """The label's floor line (green) and ceiling line (cyan) drawn on the
    original photo: for each column the model pixels of the line are mapped
    through the alignment homography into the photo."""
    pic = Image.fromarray(img.copy())
    d = ImageDraw.Draw(pic)
    for h, colour in ((cam_height, (0, 255, 0)), (None if ceiling_above is None else -ceiling_above, (0, 255, 255))):
        if h is None:
            continue
        for i in range(COLUMNS):
            z = depth40[i]
            if not np.isfinite(z) or z <= 0:
                continue
            u = np.linspace(4 * i, 4 * i + 3.999, 8)
            x, y, ok = model_to_source(k_src, r_cg, u, np.full(8, CY + FY * h / z))
            pts = [(a, b) for a, b, o in zip(x, y, ok) if o]
            if len(pts) > 1:
                d.line(pts, fill=colour, width=3)
    return pic


def quat_xyzw(r):
    """Unit quaternion [x, y, z, w] of rotation matrix r."""
    m = r
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


class RecordingWriter:
    """Writes docs/recording-format.md version 1."""

    def __init__(self, root, k, width, height, floorplan=None, source="", extra=None, depth_k=None,
                 depth_size=None):
        """depth_k, depth_size (width, height): the intrinsics of a depth
        sensor's images registered to the photos, when each frame has one
        (`write(..., depth_mm=)`: uint16 millimetres, 0 = none)."""
        self.root = root
        os.makedirs(os.path.join(root, "frames"), exist_ok=True)
        head = {
            "schema": "f3loc.recording",
            "version": 1,
            "camera": {"fx": float(k[0, 0]), "fy": float(k[1, 1]), "cx": float(k[0, 2]), "cy": float(k[1, 2]),
                       "width": int(width), "height": int(height)},
        }
        if floorplan:
            head["floorplan"] = floorplan
        head["source"] = source
        if extra:
            head["extra"] = extra
        if depth_k is not None:
            os.makedirs(os.path.join(root, "depth"), exist_ok=True)
            head["depth"] = {"camera": {"fx": float(depth_k[0, 0]), "fy": float(depth_k[1, 1]),
                                        "cx": float(depth_k[0, 2]), "cy": float(depth_k[1, 2]),
                                        "width": int(depth_size[0]), "height": int(depth_size[1])},
                             "scale_m": 0.001}
        with open(os.path.join(root, "session.json"), "w") as f:
            json.dump(head, f, indent=2)
        self.f = open(os.path.join(root, "frames.jsonl"), "w")
        self.n = 0

    def write(self, t, img, gravity, r_wc_cv, p_w, truth=None, labels=None, ext="png", depth_mm=None):
        """r_wc_cv: world_from_camera rotation with OpenCV camera axes in a
        gravity-aligned y-up world; stored as VIO with the OpenGL camera axes."""
        name = f"frames/{self.n:06d}.{ext}"
        Image.fromarray(img).save(os.path.join(self.root, name), quality=95) if ext == "jpg" else \
            Image.fromarray(img).save(os.path.join(self.root, name))
        r_gl = r_wc_cv @ np.diag([1.0, -1.0, -1.0])
        fr = {
            "index": self.n,
            "t": round(float(t), 6),
            "image": name,
            "gravity": [round(float(v), 6) for v in gravity],
            "vio": {"p": [round(float(v), 6) for v in p_w], "q": [round(float(v), 8) for v in quat_xyzw(r_gl)]},
        }
        if truth is not None:
            fr["truth"] = {"x": round(float(truth[0]), 5), "y": round(float(truth[1]), 5), "yaw": round(float(truth[2]), 6)}
        if labels is not None:
            fr["labels"] = labels
        if depth_mm is not None:
            fr["depth"] = f"depth/{self.n:06d}.png"
            Image.fromarray(np.asarray(depth_mm, np.uint16)).save(os.path.join(self.root, fr["depth"]))
        self.f.write(json.dumps(fr) + "\n")
        self.n += 1

    def close(self):
        self.f.close()


class CaptureWriter:
    """What the converters of depth captures with poses (hololens.py, tum.py)
    write from a plan and each frame's photo and pose, into `out`:

    * `NAME.npz` (photo shrunk by `prefiltered`, then aligned) and
      `NAME_sdk.npz` (aligned from the full photo, as the SDK's Aligner):
      images, masks, depth40 (z-depth to the first wall cell, NaN where the
      ray reaches unknown space or 15 m first), cam_height, names,
      depth40_blocking (the SDK's DESDF view), ceiling_height;
    * `rec/`: a recording (RecordingWriter) with labels depth40 (blocking),
      rays, roll, pitch, cam_height, depth40_walls (null where NaN);
    * `overlays/`: for the frame indices in `overlay_idx`, the label's floor
      (green) and ceiling (cyan) lines over the model image and the photo.

    `r_wc` is the OpenCV camera's orientation in the levelled y-up world, `p_w`
    its centre (floor at y = 0); the plan's x, y are world x and -z."""

    def __init__(self, out, name, plan, k, width, height, ceiling_height, overlay_idx=(), source="", extra=None,
                 depth_k=None, depth_size=None):
        for d in ("rec/map", "overlays"):
            os.makedirs(os.path.join(out, d), exist_ok=True)
        self.out, self.name, self.plan, self.k = out, name, plan, k
        self.ceil = float(ceiling_height)
        self.overlay_idx = set(overlay_idx)
        self.rec = RecordingWriter(os.path.join(out, "rec"), k, width, height, floorplan=f"map/{name}.yaml",
                                   source=source, extra=extra, depth_k=depth_k, depth_size=depth_size)
        self.sets = {name: ([], []), name + "_sdk": ([], [])}
        self.strict, self.block, self.cam_h, self.names = [], [], [], []

    def frame(self, t, name, img, r_wc, p_w, depth_mm=None):
        """One photo (uint8 RGB, the camera k) at time t (s), with the depth
        sensor's image (uint16 mm) when the writer has a depth stream: its
        labels, both sets' images, the recording's frame and any overlay. Returns the level
        rotation r_cg and the frame's depth40 (NaN where unlabelled)."""
        i = len(self.names)
        r_cg, r_wg = level_frame(r_wc)
        g = r_wc.T @ np.array([0, -9.81, 0])  # gravity in the OpenCV camera frame
        f = r_wg[:, 2]
        x, y, yaw = p_w[0], -p_w[2], float(np.arctan2(-f[2], f[0]))
        strict, block = column_depths(self.plan, x, y, yaw)
        rays = rays11(self.plan, x, y, yaw)
        small, ks = prefiltered(img, self.k)
        for key, (im, kk) in ((self.name, (small, ks)), (self.name + "_sdk", (img, self.k))):
            a, m = align(im, kk, r_cg)
            self.sets[key][0].append(a)
            self.sets[key][1].append(m)
        h = float(p_w[1])
        self.strict.append(strict)
        self.block.append(block)
        self.cam_h.append(h)
        self.names.append(name)
        roll, pitch = tilt_of_gravity(g)
        self.rec.write(t, img, g, r_wc, p_w, truth=(x, y, yaw),
                       labels={"depth40": [round(float(v), 4) for v in block],
                               "rays": [round(float(v), 4) for v in rays],
                               "roll": roll, "pitch": pitch, "cam_height": h,
                               "depth40_walls": [None if not np.isfinite(v) else round(float(v), 4) for v in strict]},
                       depth_mm=depth_mm)
        if i in self.overlay_idx:
            stem = os.path.join(self.out, "overlays", f"{i:04d}_{os.path.splitext(name)[0]}")
            overlay(self.sets[self.name][0][-1], self.sets[self.name][1][-1], strict, h,
                    self.ceil - h).save(stem + ".png")
            photo_overlay(img, self.k, r_cg, strict, h, self.ceil - h).save(stem + "_photo.png")
        return r_cg, strict

    def close(self):
        """Closes the recording, writes both sets; returns the labels' figures
        (for report.json) and prints them."""
        self.rec.close()
        strict = np.stack(self.strict)
        for key, (ims, ms) in self.sets.items():
            save_set(os.path.join(self.out, key + ".npz"), ims, ms, strict, self.cam_h, self.names,
                     depth40_blocking=np.stack(self.block), ceiling_height=np.float32(self.ceil))
        valid = np.isfinite(strict)
        seen = float(np.mean(self.sets[self.name][1]))
        stats = {"valid_columns": float(valid.mean()), "labelled_columns": int(valid.sum()),
                 "frames_with_labels": int(valid.any(1).sum()), "observed_fraction": seen,
                 "median_label_m": float(np.nanmedian(strict)) if valid.any() else None,
                 "label_range_m": [float(np.nanmin(strict)), float(np.nanmax(strict))] if valid.any() else None}
        median = "-" if stats["median_label_m"] is None else f"{stats['median_label_m']:.2f} m"
        print(f"labels: {valid.mean() * 100:.1f} % of columns valid ({valid.sum()} in {valid.any(1).sum()} of "
              f"{len(strict)} frames), median {median}; observed pixels {seen * 100:.1f} %")
        return stats
