//! Real photographs through the SDK's observation path: the excerpt of a real
//! office captured with a HoloLens (`tests/data/hololens_office`, 44 frames
//! of its far end, 540 × 360, fx ≈ 496 px, the camera pitched down about 22°; MIT, see its
//! README.md) aligned with each frame's recorded gravity and read by the
//! shipped mono model, against the depth the capture's own depth maps give.
//!
//! The figures asserted are the shipped model's, with a margin: they guard the
//! real-photo path (a foreign camera's intrinsics, a real device's tilt,
//! JPEG frames) and the model's real-photo accuracy against regressions. A
//! model that reads these photographs better lowers them (the shipped
//! model: 582 columns, 0.95 m, correlation 0.70; taken as level 1.79 m,
//! 0.36); re-measure with
//! `cargo test --release -p f3loc --test it real_photos:: -- --nocapture`.

use std::sync::OnceLock;

use f3loc::gravity::{Aligner, Tilt};
use f3loc::recording::Recording;
use f3loc::*;

use f3loc_testkit::root;

const EXCERPT: &str = "tests/data/hololens_office";

/// Per frame: predicted and labelled column depths (m; NaN where the capture
/// gives no label) and each column's observed share, aligned with `gravity`
/// (the recorded one, or what `gravity_of` makes of it).
fn read(gravity_of: impl Fn([f64; 3]) -> [f64; 3]) -> Read {
    let rec = Recording::open(root().join(EXCERPT)).unwrap();
    let camera = rec.header().camera;
    let m = root().join("models");
    let mut obs = Observer::load(
        &m.join("mono.json"),
        None,
        None,
        &model::RuntimeOptions::default(),
        MultiViewPolicy::default(),
    )
    .unwrap();
    let manifest = obs.manifest().clone();
    let cols = manifest.columns;
    let aligner = Aligner::new(manifest.intrinsics(), manifest.normalisation()).unwrap();
    let mut aligned = gravity::AlignedImage::default();
    let mut depth = vec![0.0f32; cols];
    let mut out = Vec::new();
    for (i, f) in rec.frames().unwrap().enumerate() {
        let f = f.unwrap();
        let img = rec.load_image(&f).unwrap();
        let tilt = Tilt::from_gravity(gravity_of(f.gravity)).unwrap();
        aligner
            .align(&img.view().unwrap(), &camera, &tilt, &mut aligned)
            .unwrap();
        // Frames 0.8 s apart: each is its own keyframe, mono alone.
        let still = Motion2::new(0.0, 0.0, 0.0);
        obs.observe(i as f64, &still, &aligned, &mut depth).unwrap();
        obs.commit(i as f64, &still, true);
        let labels: Vec<f32> = f.labels.as_ref().unwrap()["depth40_walls"]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| l.as_f64().map_or(f32::NAN, |v| v as f32))
            .collect();
        let (w, h) = (aligned.width, aligned.height);
        let per = w / cols;
        let seen = (0..cols)
            .map(|c| {
                let s: f32 = (0..h)
                    .flat_map(|y| (c * per..(c + 1) * per).map(move |x| y * w + x))
                    .map(|p| aligned.mask[p])
                    .sum();
                s as f64 / (h * per) as f64
            })
            .collect();
        out.push((depth.clone(), labels, seen));
    }
    out
}

type Read = Vec<(Vec<f32>, Vec<f32>, Vec<f64>)>;

/// The excerpt read with its recorded gravity (once for the tests).
fn recorded() -> &'static Read {
    static READ: OnceLock<Read> = OnceLock::new();
    READ.get_or_init(|| read(|g| g))
}

/// Mean absolute error (m) and Pearson correlation of `frames`' depths over
/// the labelled columns that `seen` (a read of the same frames) observed at
/// least 20 %, and their count.
fn score(frames: &Read, seen: &Read) -> (f64, f64, usize) {
    let pairs: Vec<(f64, f64)> = frames
        .iter()
        .zip(seen)
        .flat_map(|((p, l, _), (_, _, s))| {
            (0..p.len())
                .filter(|&c| l[c].is_finite() && s[c] >= 0.2)
                .map(|c| (p[c] as f64, l[c] as f64))
        })
        .collect();
    let n = pairs.len() as f64;
    let mae = pairs.iter().map(|(p, l)| (p - l).abs()).sum::<f64>() / n;
    let (mp, ml) = (
        pairs.iter().map(|x| x.0).sum::<f64>() / n,
        pairs.iter().map(|x| x.1).sum::<f64>() / n,
    );
    let cov: f64 = pairs.iter().map(|(p, l)| (p - mp) * (l - ml)).sum();
    let vp: f64 = pairs.iter().map(|(p, _)| (p - mp).powi(2)).sum();
    let vl: f64 = pairs.iter().map(|(_, l)| (l - ml).powi(2)).sum();
    (mae, cov / (vp * vl).sqrt(), pairs.len())
}

#[test]
fn real_office_photographs_give_depth_that_follows_the_walls() {
    let (mae, corr, n) = score(recorded(), recorded());
    println!("hololens_office, recorded gravity: {n} columns, mean abs error {mae:.3} m, correlation {corr:.3}");
    assert!(n > 540, "{n} labelled, observed columns");
    assert!(mae < 1.1, "mean abs column-depth error {mae:.3} m");
    assert!(corr > 0.6, "correlation with the true depth {corr:.3}");
}

#[test]
fn the_recorded_tilt_is_what_makes_real_photographs_readable() {
    let (mae, corr, _) = score(recorded(), recorded());
    // The same frames taken as level (the camera's 22° downward pitch
    // ignored), scored on the same columns.
    let level = |g: [f64; 3]| [0.0, (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt(), 0.0];
    let (mae_level, corr_level, _) = score(&read(level), recorded());
    println!(
        "recorded gravity: {mae:.3} m, correlation {corr:.3}; taken as level: {mae_level:.3} m, correlation {corr_level:.3}"
    );
    assert!(
        mae_level > mae + 0.2,
        "level {mae_level:.3} m against {mae:.3} m"
    );
    assert!(
        corr_level < corr - 0.1,
        "level {corr_level:.3} against {corr:.3}"
    );
}

/// The excerpt's real depth images (the HoloLens's own, every 2nd pixel: 270
/// × 180, as a phone LiDAR's 256 × 192) through [`DepthScanner`]: the rays it
/// finds against the plan's true rays (the `rays` label). The plan's walls
/// are the capture's fused points 1.9–2.9 m above the floor; the camera
/// looks down 22° and sees furniture, floor and the lower walls, and often
/// no wall at all within the sensor's returns (the far end's 5–9 m walls):
/// the asserted figures guard that what it finds is walls, not that it
/// finds many.
#[test]
fn real_depth_images_give_rays_on_the_walls() {
    let rec = Recording::open(root().join(EXCERPT)).unwrap();
    let stream = rec.header().depth.expect("the excerpt has depth images");
    let fan = LocalizerConfig::default().rays;
    let cfg = DepthRays::default();
    let mut scanner = DepthScanner::new();
    let mut rays = vec![0.0f32; fan.count];
    let (mut errors, mut used, mut frames) = (Vec::new(), 0usize, 0usize);
    for f in rec.frames().unwrap() {
        let f = f.unwrap();
        let depth = rec.load_depth(&f).unwrap().expect("every frame has one");
        let frame = DepthFrame {
            timestamp_s: f.t,
            depth: depth.view().unwrap(),
            camera: stream.camera,
            gravity: f.gravity,
            camera_height_m: None,
        };
        used += scanner.rays(&frame, &fan, &cfg, &mut rays).unwrap();
        let truth = f.true_rays().unwrap();
        errors.extend(
            rays.iter()
                .zip(&truth)
                .filter(|(r, _)| r.is_finite())
                .map(|(r, t)| (r - t).abs()),
        );
        frames += 1;
    }
    errors.sort_by(f32::total_cmp);
    let n = errors.len();
    let median = errors[n / 2];
    let within = errors.iter().filter(|e| **e < 0.25).count() as f64 / n as f64;
    println!(
        "hololens_office depth: {frames} frames, {n} rays found, {used} used, median error {median:.3} m, {:.1} % within 0.25 m",
        within * 100.0
    );
    assert_eq!(frames, 44);
    assert!(n >= 100, "{n} rays found");
    assert!(median < 0.55, "median error {median:.3} m");
    assert!(within > 0.3, "{:.1} % within 0.25 m", within * 100.0);
}
