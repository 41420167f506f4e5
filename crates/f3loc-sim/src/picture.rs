//! Pictures for people: the posterior over the floorplan, and a trajectory
//! (estimate against ground truth), as RGB images in the floorplan's pixel
//! grid (image row 0 at the top), scaled up by a whole factor.

use f3loc::floorplan::{Cell, Floorplan};
use f3loc::geometry::Pose2;
use f3loc::grid::GridGeometry;

/// An RGB picture, 8 bits per channel.
pub type Picture = image::RgbImage;

fn base(map: &Floorplan, scale: u32) -> Picture {
    let (w, h) = (map.width() as u32, map.height() as u32);
    image::RgbImage::from_fn(w * scale, h * scale, |x, y| {
        match map.cell((y / scale) as usize, (x / scale) as usize) {
            Cell::Free => image::Rgb([245, 245, 245]),
            Cell::Occupied => image::Rgb([40, 40, 40]),
            Cell::Unknown => image::Rgb([160, 160, 170]),
        }
    })
}

/// The floorplan with a heat map of `posterior` (per grid cell, (row, col)
/// order of `g`, any non-negative scale: the marginal over headings) and the
/// estimate `pose` (a white-ringed dot with a heading tick), if given.
pub fn posterior(
    map: &Floorplan,
    g: &GridGeometry,
    posterior: &[f32],
    pose: Option<&Pose2>,
    scale: u32,
) -> Picture {
    let mut img = base(map, scale);
    let max = posterior.iter().cloned().fold(0f32, f32::max).max(1e-30);
    for row in 0..map.height() {
        for col in 0..map.width() {
            let (x, y) = map.cell_center(row, col);
            let gp = g.world_to_grid(&Pose2::new(x, y, 0.0));
            let (r, c) = (gp.row.round(), gp.col.round());
            if r < 0.0 || c < 0.0 || r as usize >= g.rows || c as usize >= g.cols {
                continue;
            }
            let v = (posterior[r as usize * g.cols + c as usize] / max).sqrt();
            if v < 0.02 {
                continue;
            }
            let heat = image::Rgb([255, (255.0 * (1.0 - v)) as u8, 0]);
            for dy in 0..scale {
                for dx in 0..scale {
                    let p = img.get_pixel_mut(col as u32 * scale + dx, row as u32 * scale + dy);
                    *p = blend(*p, heat, 0.3 + 0.7 * v);
                }
            }
        }
    }
    if let Some(p) = pose {
        marker(&mut img, map, p, scale, image::Rgb([0, 90, 255]));
    }
    img
}

/// The floorplan with the ground truth (green) and the estimate (red) drawn
/// as paths, each a sequence of world poses; the last estimate gets a marker.
pub fn trajectory(map: &Floorplan, truth: &[Pose2], estimate: &[Pose2], scale: u32) -> Picture {
    let mut img = base(map, scale);
    path(&mut img, map, truth, scale, image::Rgb([0, 170, 60]));
    path(&mut img, map, estimate, scale, image::Rgb([220, 30, 30]));
    if let Some(p) = estimate.last() {
        marker(&mut img, map, p, scale, image::Rgb([220, 30, 30]));
    }
    img
}

fn blend(a: image::Rgb<u8>, b: image::Rgb<u8>, t: f32) -> image::Rgb<u8> {
    image::Rgb(std::array::from_fn(|i| {
        (a.0[i] as f32 * (1.0 - t) + b.0[i] as f32 * t) as u8
    }))
}

fn to_px(map: &Floorplan, p: &Pose2, scale: u32) -> Option<(i64, i64)> {
    let (row, col) = map.world_to_cell(p.x, p.y)?;
    let s = scale as i64;
    Some((col as i64 * s + s / 2, row as i64 * s + s / 2))
}

fn dot(img: &mut Picture, x: i64, y: i64, r: i64, c: image::Rgb<u8>) {
    for dy in -r..=r {
        for dx in -r..=r {
            if dx * dx + dy * dy <= r * r {
                let (px, py) = (x + dx, y + dy);
                if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                    img.put_pixel(px as u32, py as u32, c);
                }
            }
        }
    }
}

fn line(img: &mut Picture, a: (i64, i64), b: (i64, i64), r: i64, c: image::Rgb<u8>) {
    let n = (b.0 - a.0).abs().max((b.1 - a.1).abs()).max(1);
    for i in 0..=n {
        let x = a.0 + (b.0 - a.0) * i / n;
        let y = a.1 + (b.1 - a.1) * i / n;
        dot(img, x, y, r, c);
    }
}

fn path(img: &mut Picture, map: &Floorplan, poses: &[Pose2], scale: u32, c: image::Rgb<u8>) {
    let r = (scale as i64 / 3).max(1);
    let mut prev = None;
    for p in poses {
        let q = to_px(map, p, scale);
        if let (Some(a), Some(b)) = (prev, q) {
            line(img, a, b, r, c);
        }
        prev = q;
    }
}

fn marker(img: &mut Picture, map: &Floorplan, p: &Pose2, scale: u32, c: image::Rgb<u8>) {
    let Some((x, y)) = to_px(map, p, scale) else {
        return;
    };
    let s = scale as i64;
    dot(img, x, y, 2 * s, image::Rgb([255, 255, 255]));
    dot(img, x, y, 2 * s - 2, c);
    // Heading: image y runs down, world y up.
    let len = 5.0 * s as f64;
    let tip = (
        x + (p.yaw.cos() * len) as i64,
        y - (p.yaw.sin() * len) as i64,
    );
    line(img, (x, y), tip, (s / 3).max(1), c);
}

/// What the network saw: `aligned` (the image in the model's level camera
/// `model`, [`f3loc::ImageObserver::aligned_rgb`]) scaled up by `scale`, with
/// the floor line the predicted column depths `seen` imply for a camera
/// `camera_height_m` above the floor (red: where the floor would meet each
/// column's wall, `v = cy + fy · h / depth`; marked at the bottom edge where
/// it falls below the image) and each ray's column (ticks at the top: blue
/// where the filter took the ray, grey where it did not: the camera did not
/// see its column and no depth image gave it).
pub fn floor_line(
    aligned: &f3loc::recording::RgbImage,
    model: &f3loc::Intrinsics,
    seen: &f3loc::KeyframeColumns,
    camera_height_m: f64,
    scale: u32,
) -> Picture {
    let (w, h) = (aligned.width, aligned.height);
    let mut img = image::RgbImage::from_fn(w * scale, h * scale, |x, y| {
        let i = 3 * ((y / scale) * w + x / scale) as usize;
        image::Rgb([aligned.data[i], aligned.data[i + 1], aligned.data[i + 2]])
    });
    let s = scale as f64;
    let row_of = |depth: f32| {
        let v = model.cy + model.fy * camera_height_m / (depth as f64).max(1e-3);
        ((v + 0.5) * s) as i64
    };
    let col_of = |angle: f32| ((model.cx + model.fx * (angle as f64).tan() + 0.5) * s) as i64;
    let bottom = (h * scale) as i64 - 1;
    let red = image::Rgb([255, 40, 40]);
    let n = seen.depths_m.len();
    let cols = w as f64 * s / n.max(1) as f64;
    let mut prev = None;
    for (c, &d) in seen.depths_m.iter().enumerate() {
        let y = row_of(d).min(bottom);
        let (x0, x1) = ((c as f64 * cols) as i64, ((c + 1) as f64 * cols) as i64 - 1);
        if let Some(p) = prev {
            line(&mut img, p, (x0, y), 1, red);
        }
        line(&mut img, (x0, y), (x1, y), 1, red);
        prev = Some((x1, y));
    }
    // The rays the filter took blue, the others grey.
    for (k, &a) in seen.ray_angles_rad.iter().enumerate() {
        let x = col_of(a);
        let colour = if seen.filter_ray(k).is_finite() {
            [40, 120, 255]
        } else {
            [150, 150, 150]
        };
        line(
            &mut img,
            (x, 0),
            (x, 3 * scale as i64),
            1,
            image::Rgb(colour),
        );
    }
    img
}
