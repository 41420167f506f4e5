//! The full observation model (mono + multi-view + fusion) with the shipped
//! models: when the multi-view path runs, that it gives better depth than the
//! mono model alone on recorded walks, and how it handles history, turning in
//! place and reset. Needs ONNX Runtime (`tools/fetch-onnxruntime.sh`).

use std::path::{Path, PathBuf};

use f3loc::gravity::{AlignedImage, Aligner, Tilt};
use f3loc::recording::Recording;
use f3loc::*;

use f3loc_testkit::{push_recorded, recorded_frames, root};

fn models() -> PathBuf {
    root().join("models")
}

fn observer(full: bool) -> Observer {
    observer_with(full, MultiViewPolicy::default())
}

fn observer_with(full: bool, policy: MultiViewPolicy) -> Observer {
    let m = models();
    let (mv, fu) = (m.join("mv.json"), m.join("fusion.json"));
    Observer::load(
        &m.join("mono.json"),
        full.then_some(mv.as_path()),
        full.then_some(fu.as_path()),
        &model::RuntimeOptions::default(),
        policy,
    )
    .unwrap()
}

/// A recording's keyframes (as the localizer picks them: 0.25 m, 15° or 1 s
/// of ground-truth motion): time, motion since the previous keyframe, the
/// image aligned into the models' camera, and the depth labels (metres).
fn keyframes(rec_dir: &str) -> Vec<(f64, Motion2, AlignedImage, Vec<f32>)> {
    let rec = Recording::open(root().join(rec_dir)).unwrap();
    let camera = rec.header().camera;
    let m = observer(false).manifest().clone();
    let aligner = Aligner::new(m.intrinsics(), m.normalisation()).unwrap();
    let mut out = Vec::new();
    let mut last: Option<(Pose2, f64)> = None;
    for f in rec.frames().unwrap() {
        let f = f.unwrap();
        let truth = f.truth.unwrap();
        let motion = last.map(|(p, _)| p.motion_to(&truth));
        if let (Some(mo), Some((_, t0))) = (motion, last) {
            if mo.distance() < 0.25 && mo.yaw.abs() < 15f64.to_radians() && f.t - t0 < 1.0 {
                continue;
            }
        }
        let img = rec.load_image(&f).unwrap();
        let tilt = Tilt::from_gravity(f.gravity).unwrap();
        let mut aligned = AlignedImage::default();
        aligner
            .align(&img.view().unwrap(), &camera, &tilt, &mut aligned)
            .unwrap();
        let labels = f.labels.as_ref().unwrap()["depth40"]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| l.as_f64().unwrap().clamp(m.depth.min, m.depth.max) as f32)
            .collect();
        out.push((
            f.t,
            motion.unwrap_or(Motion2::new(0.0, 0.0, 0.0)),
            aligned,
            labels,
        ));
        last = Some((truth, f.t));
    }
    out
}

fn mean_abs(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() as f64)
        .sum::<f64>()
        / a.len() as f64
}

/// Depth error of an observer at each keyframe, and whether it was fused.
fn observer_errors(
    obs: &mut Observer,
    keys: &[(f64, Motion2, AlignedImage, Vec<f32>)],
) -> Vec<(f64, bool)> {
    let mut depth = vec![0.0f32; obs.manifest().columns];
    let mut out = Vec::new();
    for (t, motion, aligned, labels) in keys {
        let o = obs.observe(*t, motion, aligned, &mut depth).unwrap();
        obs.commit(*t, motion, true);
        out.push((mean_abs(&depth, labels), o.fused));
    }
    out
}

/// Mean depth error of an observer over the keyframes, and the fraction fused.
fn observer_error(
    obs: &mut Observer,
    keys: &[(f64, Motion2, AlignedImage, Vec<f32>)],
) -> (f64, f64) {
    let e = observer_errors(obs, keys);
    let n = e.len() as f64;
    (
        e.iter().map(|x| x.0).sum::<f64>() / n,
        e.iter().filter(|x| x.1).count() as f64 / n,
    )
}

/// Mean depth error of the multi-view model alone over the keyframes that have
/// three predecessors, with the poses the odometry gives, or those poses
/// negated (a frame-convention bug: the sources put ahead instead of behind,
/// left instead of right).
fn multi_view_error(keys: &[(f64, Motion2, AlignedImage, Vec<f32>)], negated: bool) -> f64 {
    let mut mv =
        model::MultiViewModel::load(models().join("mv.json"), &Default::default()).unwrap();
    let m = mv.manifest().clone();
    let mut feats = Vec::new();
    let mut poses = vec![Pose2::new(0.0, 0.0, 0.0)];
    for (i, (_, motion, aligned, _)) in keys.iter().enumerate() {
        let mut f = vec![0.0f32; mv.feature_len()];
        mv.encode(aligned, &mut f).unwrap();
        feats.push(f);
        if i > 0 {
            let p = poses[i - 1].compose(motion);
            poses.push(p);
        }
    }
    let (mut depth, mut prob) = (
        vec![0.0f32; m.columns],
        vec![0.0f32; m.columns * m.depth.count],
    );
    let (mut err, mut n) = (0.0, 0);
    for i in 3..keys.len() {
        let rel: Vec<Motion2> = (1..=3)
            .map(|k| {
                let r = poses[i].motion_to(&poses[i - k]);
                if negated {
                    Motion2::new(-r.forward, -r.left, -r.yaw)
                } else {
                    r
                }
            })
            .collect();
        let src: Vec<&[f32]> = (1..=3).map(|k| &feats[i - k][..]).collect();
        mv.run(&feats[i], &src, &rel, &mut depth, &mut prob)
            .unwrap();
        err += mean_abs(&depth, &keys[i].3);
        n += 1;
    }
    err / n as f64
}

#[test]
fn multi_view_depth_follows_the_geometry_and_the_fusion_never_costs_accuracy() {
    for rec in ["tests/data/demo_small", "tests/data/sim_small_seed7"] {
        let keys = keyframes(rec);
        let (mono, _) = observer_error(&mut observer(false), &keys);
        let (full, fused) = observer_error(&mut observer(true), &keys);
        let mv = multi_view_error(&keys, false);
        let negated = multi_view_error(&keys, true);
        eprintln!(
            "{rec}: {} keyframes, mean depth error mono {mono:.3} m, fused {full:.3} m ({:.0} % fused), \
             multi-view alone {mv:.3} m, with negated poses {negated:.3} m",
            keys.len(),
            fused * 100.0
        );
        assert!(fused > 0.5, "{rec}: only {fused:.2} of the keyframes fused");
        // The plane sweep uses the poses: the right ones beat wrong ones clearly.
        assert!(
            mv < 0.8 * negated,
            "{rec}: multi-view {mv:.3} m vs negated poses {negated:.3} m"
        );
        // Without the fusion (and with a policy that lets it run on every
        // keyframe with three predecessors), the observer gives the
        // multi-view depth itself.
        let anywhere = MultiViewPolicy {
            fuse: false,
            min_baseline_m: 0.0,
            max_baseline_m: 1e3,
            max_age_s: 1e9,
        };
        let alone = observer_errors(&mut observer_with(true, anywhere), &keys);
        assert!(alone[..3].iter().all(|e| !e.1) && alone[3..].iter().all(|e| e.1));
        let alone = alone[3..].iter().map(|e| e.0).sum::<f64>() / (alone.len() - 3) as f64;
        assert!((alone - mv).abs() < 1e-9, "{alone} vs {mv}");
        // The fusion falls back on mono where the multi-view depth is worse.
        assert!(
            full <= mono * 1.05,
            "{rec}: fused {full:.3} m vs mono {mono:.3} m"
        );
    }
}

/// The multi-view encoder runs only for keyframes that fuse: nothing on the
/// first ones (no sources yet) nor while the camera turns in place (no
/// baseline), and once per image when it does (the sources' features are
/// kept), so a walk costs one encoder run per keyframe at most after the
/// first fusion.
#[test]
fn the_encoder_runs_only_where_the_multi_view_path_fuses() {
    let keys = keyframes("tests/data/demo_small");
    let mut obs = observer(true);
    let mut depth = vec![0.0f32; obs.manifest().columns];
    let mut runs = Vec::new();
    for (t, motion, aligned, _) in &keys {
        let o = obs.observe(*t, motion, aligned, &mut depth).unwrap();
        obs.commit(*t, motion, true);
        runs.push((o.fused, o.encoder_runs));
    }
    let first = runs.iter().position(|r| r.0).expect("never fused");
    assert!(runs[..first].iter().all(|r| r.1 == 0), "{runs:?}");
    // The first fusion encodes its three sources and itself.
    assert_eq!(runs[first].1, 4, "{runs:?}");
    for r in &runs[first + 1..] {
        assert!(if r.0 { r.1 >= 1 } else { r.1 == 0 }, "{runs:?}");
    }
    let total: usize = runs.iter().map(|r| r.1).sum();
    assert!(
        total <= keys.len(),
        "{total} encoder runs for {} keyframes",
        keys.len()
    );
    // Turning in place on the last image: no encoder run once the walked
    // keyframes are no longer all the sources.
    let (mut t, _, aligned, _) = keys.last().unwrap().clone();
    let turn = Motion2::new(0.0, 0.0, 20f64.to_radians());
    let mut turned = Vec::new();
    for _ in 0..8 {
        t += 0.5;
        let o = obs.observe(t, &turn, &aligned, &mut depth).unwrap();
        obs.commit(t, &turn, true);
        turned.push((o.fused, o.encoder_runs));
    }
    assert!(turned[3..].iter().all(|r| *r == (false, 0)), "{turned:?}");
}

#[test]
fn the_first_keyframes_and_a_camera_turning_in_place_use_mono() {
    let rec = Recording::open(root().join("tests/data/demo_small")).unwrap();
    let map = rec.floorplan_path().unwrap();
    let mut cfg = LocalizerConfig::default();
    cfg.use_multi_view(models());
    let loc = Localizer::from_map_file(&map, cfg).unwrap();
    let frames = recorded_frames(&rec);
    let mut keyframes = Vec::new();
    for (f, img, d) in &frames[..60] {
        let l = push_recorded(&loc, &rec, f, img, d).unwrap();
        if l.keyframe {
            keyframes.push(l.fused);
        }
    }
    // Three sources are needed: the first three keyframes are mono.
    assert_eq!(&keyframes[..3], &[false, false, false]);
    assert!(keyframes.iter().filter(|&&f| f).count() * 2 > keyframes.len());

    // Turning in place: the sources are all at the same spot, nothing to
    // triangulate, so the observation is mono (after the walked ones age out).
    let (f, img, _) = &frames[60];
    let view = img.view().unwrap();
    let mut t = f.t;
    let mut turned = Vec::new();
    for _ in 0..8 {
        t += 0.5;
        let l = loc
            .push_frame_planar(
                &CameraFrame {
                    timestamp_s: t,
                    image: view,
                    camera: rec.header().camera,
                    gravity: f.gravity,
                },
                &Motion2::new(0.0, 0.0, 20f64.to_radians()),
            )
            .unwrap();
        assert!(l.keyframe);
        turned.push(l.fused);
    }
    assert!(turned[3..].iter().all(|f| !f), "{turned:?}");

    // After a reset the history is gone.
    loc.reset();
    let mut after = Vec::new();
    for (f, img, d) in &frames[100..140] {
        let l = push_recorded(&loc, &rec, f, img, d).unwrap();
        if l.keyframe {
            after.push(l.fused);
        }
    }
    assert_eq!(&after[..3], &[false, false, false]);
    assert!(after.iter().any(|f| *f));
}

#[test]
fn multi_view_is_off_by_default_and_one_setting_away() {
    let rec = Recording::open(root().join("tests/data/demo_small")).unwrap();
    let map = rec.floorplan_path().unwrap();
    let cfg = LocalizerConfig::default();
    assert!(cfg.multi_view.is_none() && cfg.fusion.is_none());
    let loc = Localizer::from_map_file(&map, cfg.clone()).unwrap();
    for (f, img, d) in recorded_frames(&rec).iter().take(30) {
        let l = push_recorded(&loc, &rec, f, img, d).unwrap();
        assert!(!l.fused);
        assert_eq!(
            l.times.multi_view_ms, 0.0,
            "nothing of the multi-view path runs"
        );
    }
    let mut full = cfg.clone();
    full.use_multi_view(models());
    assert_eq!(full.multi_view, Some(models().join("mv.json")));
    assert_eq!(full.fusion, Some(models().join("fusion.json")));
    // Choosing other mono models keeps the multi-view setting.
    full.use_models(models());
    assert_eq!(full.model, models().join("mono.json"));
    assert!(full.multi_view.is_some());
}

#[test]
fn mismatched_model_sets_are_refused_with_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let m = models();
    let rt = model::RuntimeOptions::default();
    let p = MultiViewPolicy::default();
    // A multi-view model without its fusion model, and the reverse.
    // The error `Observer::load` gives for mono + these models.
    let refused = |mv: Option<&Path>, fu: Option<&Path>, policy: MultiViewPolicy| {
        Observer::load(&m.join("mono.json"), mv, fu, &rt, policy)
            .unwrap_err()
            .to_string()
    };
    let (mvj, fuj) = (m.join("mv.json"), m.join("fusion.json"));
    let e = refused(Some(&mvj), None, p);
    assert!(e.contains("fusion"), "{e}");
    let e = refused(None, Some(&fuj), p);
    assert!(e.contains("multi-view"), "{e}");
    // The wrong kind in a slot.
    let e = refused(Some(&fuj), Some(&fuj), p);
    assert!(e.contains("MultiView"), "{e}");
    // A multi-view model for another camera.
    let mut mv: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&mvj).unwrap()).unwrap();
    mv["camera"]["fx"] = serde_json::json!(100.0);
    for f in ["mv.onnx", "mv_encoder.onnx"] {
        std::fs::copy(m.join(f), dir.path().join(f)).unwrap();
    }
    let other = dir.path().join("mv.json");
    std::fs::write(&other, mv.to_string()).unwrap();
    let e = refused(Some(&other), Some(&fuj), p);
    assert!(e.contains("camera"), "{e}");
    // A missing encoder file.
    std::fs::remove_file(dir.path().join("mv_encoder.onnx")).unwrap();
    mv["camera"]["fx"] = serde_json::json!(60.0);
    std::fs::write(&other, mv.to_string()).unwrap();
    let e = refused(Some(&other), Some(&fuj), p);
    assert!(e.contains("mv_encoder.onnx"), "{e}");
    // A policy that makes no sense.
    let bad = MultiViewPolicy {
        min_baseline_m: 2.0,
        max_baseline_m: 1.0,
        ..p
    };
    assert!(Observer::load(&m.join("mono.json"), None, None, &rt, bad).is_err());
}
