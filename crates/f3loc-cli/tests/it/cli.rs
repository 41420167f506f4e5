//! The `f3loc` binary on real files.

use std::process::Command;

use f3loc_testkit::{self as common, root};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_f3loc"))
}

#[test]
fn desdf_reference_npy_matches_the_golden_array() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tiny.npy");
    let st = bin()
        .args([
            "desdf",
            "tests/golden/tiny_map.png",
            "--resolution",
            "0.1",
            "--convention",
            "reference",
            "--out",
        ])
        .arg(&out)
        .current_dir(root())
        .status()
        .unwrap();
    assert!(st.success());
    let (shape, got) = common::read_npy(&out);
    let (gshape, want) = common::read_npy(&root().join("tests/golden/tiny_desdf_raw.npy"));
    assert_eq!(shape, gshape);
    let ok = got
        .iter()
        .zip(&want)
        .filter(|(a, b)| (**a - b.min(10.0)).abs() <= 0.1)
        .count();
    assert!(ok as f64 / want.len() as f64 >= 0.995);
}

#[test]
fn desdf_cache_from_yaml_loads_back() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("small.f3desdf");
    let st = bin()
        .args(["desdf", "tests/maps/small.yaml", "--out"])
        .arg(&out)
        .current_dir(root())
        .status()
        .unwrap();
    assert!(st.success());
    let d = f3loc::Desdf::load_cache(&out, &f3loc::MemoryBudget::default()).unwrap();
    assert_eq!(
        (
            d.geometry().rows,
            d.geometry().cols,
            d.geometry().orientations
        ),
        (155, 184, 36)
    );
    let map = f3loc::Floorplan::from_yaml(
        root().join("tests/maps/small.yaml"),
        &f3loc::MemoryBudget::default(),
    )
    .unwrap();
    d.check_matches(&map, &f3loc::DesdfParams::default())
        .unwrap();
}

#[test]
fn bench_json_has_the_contract_fields() {
    let out = bin()
        .args([
            "bench",
            "--map",
            "tests/maps/small.yaml",
            "--json",
            "--desdf-runs",
            "1",
            "--step-runs",
            "2",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut whats = Vec::new();
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(v["map"], "small.yaml");
        assert!(v["threads"].as_u64().unwrap() >= 1);
        assert!(v["median_ms"].as_f64().unwrap() > 0.0);
        assert!(v["peak_mb"].is_number() || v["peak_mb"].is_null());
        whats.push(v["what"].as_str().unwrap().to_string());
    }
    for w in ["desdf", "desdf_cached", "step", "step_converged"] {
        assert!(whats.iter().any(|x| x == w), "{w} missing from {whats:?}");
    }
}

/// On a floor too large for one dense belief (a generated 180 × 160 m
/// building) `f3loc bench` measures the coarse-to-fine localizer: the first
/// and a cached open, a spread and a converged step, with peak memory.
#[test]
fn bench_on_a_large_floor_measures_coarse_to_fine() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, _, err) = f3loc(&[
        "sim-map",
        "--seed",
        "3",
        "--size",
        "180x160",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let map = dir.path().join("map.yaml");
    let (ok, out, err) = f3loc(&[
        "bench",
        "--map",
        map.to_str().unwrap(),
        "--json",
        "--desdf-runs",
        "1",
        "--step-runs",
        "2",
    ]);
    assert!(ok, "{err}");
    let mut whats = Vec::new();
    for line in out.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert!(v["median_ms"].as_f64().unwrap() > 0.0, "{v}");
        whats.push(v["what"].as_str().unwrap().to_string());
    }
    for w in ["open", "open_cached", "step", "step_converged"] {
        assert!(whats.iter().any(|x| x == w), "{w} missing from {whats:?}");
    }
}

#[test]
fn errors_name_the_file_and_exit_non_zero() {
    let out = bin()
        .args(["desdf", "no/such/map.yaml", "--out", "x.npy"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no/such/map.yaml"));
    let out = bin()
        .args(["desdf", "tests/golden/tiny_map.png", "--out", "x.npy"])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("resolution"));
    let out = bin()
        .args([
            "desdf",
            "tests/maps/small.yaml",
            "--convention",
            "sideways",
            "--out",
            "x.npy",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(!out.status.success());
}

#[test]
fn sim_map_is_deterministic_and_loads() {
    let dir = tempfile::tempdir().unwrap();
    for sub in ["a", "b"] {
        let st = bin()
            .args(["sim-map", "--seed", "42", "--size", "24x18", "--out"])
            .arg(dir.path().join(sub))
            .status()
            .unwrap();
        assert!(st.success());
    }
    let a = std::fs::read(dir.path().join("a/map.png")).unwrap();
    let b = std::fs::read(dir.path().join("b/map.png")).unwrap();
    assert_eq!(a, b);
    let map = f3loc::Floorplan::from_yaml(
        dir.path().join("a/map.yaml"),
        &f3loc::MemoryBudget::default(),
    )
    .unwrap();
    assert_eq!((map.width(), map.height()), (240, 180));
    assert_eq!(f3loc_sim::layout::free_components(&map), 1);
    let doors: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("a/doors.json")).unwrap()).unwrap();
    assert!(!doors.as_array().unwrap().is_empty());
}

/// Runs the binary in the repository's root; (status ok, stdout, stderr).
fn f3loc(args: &[&str]) -> (bool, String, String) {
    let out = bin()
        .args(args)
        .env(
            "ORT_DYLIB_PATH",
            root().join("target/onnxruntime/libonnxruntime.so"),
        )
        .current_dir(root())
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

/// The JSON object keys of one line, in order, duplicates kept (serde_json
/// keeps the last of a duplicate key, hiding the bug this test is about).
fn top_level_keys(line: &str) -> Vec<String> {
    let mut keys = Vec::new();
    let (mut depth, mut in_str, mut esc, mut start) = (0i32, false, false, None);
    let b = line.as_bytes();
    for (i, &ch) in b.iter().enumerate() {
        if in_str {
            if esc {
                esc = false;
            } else if ch == b'\\' {
                esc = true;
            } else if ch == b'"' {
                in_str = false;
                if depth == 1 {
                    if let Some(s) = start.take() {
                        // A key when a colon follows.
                        if b[i + 1..].iter().find(|c| !c.is_ascii_whitespace()) == Some(&b':') {
                            keys.push(line[s..i].to_string());
                        }
                    }
                }
            }
            continue;
        }
        match ch {
            b'"' => {
                in_str = true;
                start = Some(i + 1);
            }
            b'{' | b'[' => depth += 1,
            b'}' | b']' => depth -= 1,
            _ => {}
        }
    }
    keys
}

#[test]
fn replay_json_frames_have_each_key_once_and_modes_by_mass() {
    let (ok, out, err) = f3loc(&["replay", "tests/data/demo_small", "--mono-only", "--json"]);
    assert!(ok, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    let (frames, summary) = lines.split_at(lines.len() - 1);
    assert_eq!(frames.len(), 200);
    let mut localizing = 0;
    for line in frames {
        let keys = top_level_keys(line);
        let mut sorted = keys.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), keys.len(), "a key twice in {line}");
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let masses: Vec<f64> = v["modes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| m["probability"].as_f64().unwrap())
            .collect();
        assert!(
            masses.windows(2).all(|w| w[0] >= w[1]),
            "modes out of order: {masses:?}"
        );
        assert!(v["argmax_pose"]["x"].is_number());
        // An observed keyframe carries what the network saw; other frames do not.
        let obs = &v["observation"];
        assert_eq!(obs.is_object(), v["keyframe"] == true, "{line}");
        if obs.is_object() {
            assert_eq!(obs["frame"], v["frame"]);
            let depths = obs["depths_m"].as_array().unwrap();
            assert_eq!(
                depths.len(),
                obs["column_angles_rad"].as_array().unwrap().len()
            );
            assert!(depths.iter().all(|d| d.as_f64().unwrap() > 0.0), "{obs}");
            let rays = obs["rays_m"].as_array().unwrap();
            assert_eq!(rays.len(), 11);
            assert_eq!(obs["ray_angles_rad"].as_array().unwrap().len(), 11);
        }
        if v["state"] == "localizing" {
            localizing += 1;
            assert!(v["mode_count"].as_u64().unwrap() >= 1, "{line}");
        }
    }
    assert!(localizing > 0, "the demo localizes before it tracks");
    let s: serde_json::Value = serde_json::from_str(summary[0]).unwrap();
    assert_eq!(s["success_last_frame_1m"], true, "{s}");
    assert!(s["heading_error_last_frame_deg"].as_f64().unwrap() < 30.0);
}

#[test]
fn replay_takes_the_ray_oracle_and_eval_takes_a_map() {
    let (ok, out, err) = f3loc(&[
        "replay",
        "tests/data/sim_small_seed7",
        "--oracle-rays",
        "--json",
    ]);
    assert!(ok, "{err}");
    let s: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    assert_eq!(s["success_1m"], true, "{s}");
    // No network ran.
    assert_eq!(s["stages_ms"]["inference_ms"], 0.0, "{s}");
    // eval with the recording's own floorplan named explicitly: the same
    // result; with a floorplan that does not exist: an error naming it.
    let map = "tests/data/sim_small_seed7/map/map.yaml";
    let (ok, out, err) = f3loc(&[
        "eval",
        "tests/data/sim_small_seed7",
        "--oracle-rays",
        "--map",
        map,
        "--json",
    ]);
    assert!(ok, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    let per: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    assert_eq!(per["rmse_last10_m"], s["rmse_last10_m"], "{per}");
    assert_eq!(per["success_last_frame_1m"], true, "{per}");
    let agg: serde_json::Value = serde_json::from_str(lines[lines.len() - 1]).unwrap();
    assert_eq!(agg["recordings"], 1);
    let (ok, _, err) = f3loc(&[
        "eval",
        "tests/data/sim_small_seed7",
        "--oracle-rays",
        "--map",
        "no/such/plan.yaml",
    ]);
    assert!(!ok);
    assert!(err.contains("no/such/plan.yaml"), "{err}");
}

#[test]
fn default_config_round_trips_and_partial_nested_settings_keep_the_defaults() {
    let (ok, out, err) = f3loc(&["default-config"]);
    assert!(ok, "{err}");
    let defaults = f3loc::LocalizerConfig::default();
    assert_eq!(f3loc::LocalizerConfig::from_json(&out).unwrap(), defaults);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["filter"]["lambda"], f3loc::localizer::DEFAULT_LAMBDA);
    // `filter` without `modes` or anything else: λ changes, the rest is the
    // localizer's default (not FilterConfig::default()'s λ = 40).
    let c = f3loc::LocalizerConfig::from_json(r#"{"filter": {"estimate": {"modes": 3}}}"#).unwrap();
    assert_eq!(c.filter.estimate.modes, 3);
    assert_eq!(c.filter.lambda, f3loc::localizer::DEFAULT_LAMBDA);
    assert_eq!(c.filter.transition, defaults.filter.transition);
    let c = f3loc::LocalizerConfig::from_json(
        r#"{"filter": {"lambda": 6, "doors": {"kind": "prior", "p_closed": 0.3}}, "keyframes": {"max_interval_s": 0.5}}"#,
    )
    .unwrap();
    assert_eq!(c.filter.lambda, 6.0);
    assert_eq!(c.filter.doors, f3loc::DoorModel::Prior { p_closed: 0.3 });
    assert_eq!(c.keyframes.max_interval_s, 0.5);
    assert_eq!(
        c.keyframes.min_distance_m,
        defaults.keyframes.min_distance_m
    );
    // Another variant replaces the default's whole.
    let c =
        f3loc::LocalizerConfig::from_json(r#"{"filter": {"doors": {"kind": "open"}}}"#).unwrap();
    assert_eq!(c.filter.doors, f3loc::DoorModel::Open);
    // A typo is refused, naming the setting; so is a value of the wrong type.
    let e = f3loc::LocalizerConfig::from_json(r#"{"filter": {"lamda": 6}}"#).unwrap_err();
    match &e {
        f3loc::Error::InvalidArgument { name, message } => {
            assert_eq!(*name, "config");
            assert!(message.contains("filter.lamda"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    let e = f3loc::LocalizerConfig::from_json(r#"{"filter": {"lambda": "six"}}"#).unwrap_err();
    assert!(
        matches!(e, f3loc::Error::InvalidArgument { name: "config", .. }),
        "{e}"
    );
    // Through the CLI: the file's path and the setting.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, r#"{"keyframes": {"every_s": 1}}"#).unwrap();
    let (ok, _, err) = f3loc(&[
        "replay",
        "tests/data/sim_small_seed7",
        "--oracle-rays",
        "--config",
        bad.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(
        err.contains("bad.json") && err.contains("keyframes.every_s"),
        "{err}"
    );
}

#[test]
fn observe_gives_the_columns_and_a_picture_and_names_bad_arguments() {
    let dir = tempfile::tempdir().unwrap();
    let pic = dir.path().join("seen.png");
    let rec = f3loc::recording::Recording::open(root().join("tests/data/demo_small")).unwrap();
    let k = rec.header().camera;
    let frame = rec.frames().unwrap().next().unwrap().unwrap();
    let image = root().join("tests/data/demo_small").join(&frame.image);
    let g = format!(
        "{},{},{}",
        frame.gravity[0], frame.gravity[1], frame.gravity[2]
    );
    let (fx, cx, cy) = (k.fx.to_string(), k.cx.to_string(), k.cy.to_string());
    let args = [
        "observe",
        image.to_str().unwrap(),
        "--fx",
        &fx,
        "--cx",
        &cx,
        "--cy",
        &cy,
        "--gravity",
        &g,
        "--out",
        pic.to_str().unwrap(),
    ];
    let (ok, out, err) = f3loc(&args);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let depths: Vec<f64> = v["depths_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d.as_f64().unwrap())
        .collect();
    assert_eq!(depths.len(), 40);
    // The first frame of the demo: the same depths the localizer saw on it.
    let (ok, replayed, err) = f3loc(&["replay", "tests/data/demo_small", "--mono-only", "--json"]);
    assert!(ok, "{err}");
    let first: serde_json::Value = serde_json::from_str(replayed.lines().next().unwrap()).unwrap();
    for (a, b) in depths
        .iter()
        .zip(first["observation"]["depths_m"].as_array().unwrap())
    {
        assert!((a - b.as_f64().unwrap()).abs() < 1e-3, "{a} against {b}");
    }
    let png = f3loc::recording::RgbImage::decode(&std::fs::read(&pic).unwrap()).unwrap();
    assert!(png.width >= 160 && png.height >= 120);
    // A wrong intrinsic, gravity or image is refused by name.
    let (ok, _, err) = f3loc(&["observe", args[1], "--fx=-5"]);
    assert!(!ok && err.contains("camera"), "{err}");
    let (ok, _, err) = f3loc(&["observe", args[1], "--fx", "300", "--gravity", "0,0,9.8"]);
    assert!(!ok && err.contains("imu_gravity"), "{err}");
    let (ok, _, err) = f3loc(&["observe", "Cargo.toml", "--fx", "300"]);
    assert!(!ok && err.contains("cannot decode"), "{err}");
}

/// `f3loc import-imdf` on the test venue, from its directory and its zip:
/// the report names both levels, and a simulated walk on each imported level
/// localizes with the plan's own rays (the import's walls, doors and free
/// space agree with what the simulator walks through).
#[test]
fn import_imdf_writes_levels_a_simulated_walk_localizes_on() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("venue");
    let outs = out.to_str().unwrap();
    let (ok, report, err) = f3loc(&["import-imdf", "tests/data/imdf/two_levels", "--out", outs]);
    assert!(ok, "{err}");
    let r: serde_json::Value = serde_json::from_str(report.trim()).unwrap();
    assert_eq!(r["levels"].as_array().unwrap().len(), 2, "{r}");
    assert_eq!(r["skipped"]["fixture"], 1, "{r}");
    let zipped = dir.path().join("zipped");
    let (ok, rz, err) = f3loc(&[
        "import-imdf",
        "tests/data/imdf/two_levels.zip",
        "--out",
        zipped.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let rz: serde_json::Value = serde_json::from_str(rz.trim()).unwrap();
    assert_eq!(rz["levels"], r["levels"]);
    // One 300-frame walk per level (the offices repeat: shorter walks stay
    // ambiguous between them), seeds fixed.
    for (level, seed) in [(0, "2"), (1, "1")] {
        let map = out.join(format!("level_{level}.yaml"));
        let rec = dir.path().join(format!("walk{level}"));
        let (ok, _, err) = f3loc(&[
            "sim",
            "--map",
            map.to_str().unwrap(),
            "--seed",
            seed,
            "--frames",
            "300",
            "--out",
            rec.to_str().unwrap(),
        ]);
        assert!(ok, "{err}");
        let (ok, out, err) = f3loc(&["eval", rec.to_str().unwrap(), "--oracle-rays", "--json"]);
        assert!(ok, "{err}");
        let per: serde_json::Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
        assert_eq!(per["success_1m"], true, "level {level}: {per}");
    }
    let (ok, _, err) = f3loc(&["import-imdf", "tests/data/imdf/nowhere", "--out", outs]);
    assert!(!ok && err.contains("nowhere"), "{err}");
}

/// A simulated walk through the test venue's two levels (`f3loc sim
/// --venue`: up the stairs or the elevator and back) evaluates with the
/// right-level fraction; with the plans' own rays the level is right on
/// nearly every frame from the first fix on, starting without a level hint,
/// and so it is from the walk's simulated depth sensor (`--depth-width`),
/// alone (`--sensor-depth`) and with the photographs (`--with-depth`).
#[test]
fn a_walk_through_a_venue_keeps_the_right_level() {
    let dir = tempfile::tempdir().unwrap();
    let venue = dir.path().join("venue");
    let (ok, _, err) = f3loc(&[
        "import-imdf",
        "tests/data/imdf/two_levels",
        "--out",
        venue.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let rec = dir.path().join("walk");
    let (ok, _, err) = f3loc(&[
        "sim",
        "--venue",
        venue.join("venue.yaml").to_str().unwrap(),
        "--seed",
        "40001",
        "--frames",
        "900",
        "--fps",
        "10",
        "--image-size",
        "160x120",
        "--wander-s",
        "10",
        "--depth-width",
        "128",
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(err.contains(" -> "), "the walk changed no level: {err}");
    for depth in ["--sensor-depth", "--with-depth"] {
        let (ok, out, err) = f3loc(&["eval", rec.to_str().unwrap(), depth, "--json"]);
        assert!(ok, "{depth}: {err}");
        let per: serde_json::Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
        assert_eq!(per["success_1m"], true, "{depth}: {per}");
        assert!(
            per["right_level_fraction"].as_f64().unwrap() >= 0.98,
            "{depth}: {per}"
        );
    }
    let (ok, out, err) = f3loc(&["eval", rec.to_str().unwrap(), "--oracle-rays", "--json"]);
    assert!(ok, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    let per: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    let agg: serde_json::Value = serde_json::from_str(lines[lines.len() - 1]).unwrap();
    assert_eq!(per["success_1m"], true, "{per}");
    assert!(
        per["right_level_fraction"].as_f64().unwrap() >= 0.98,
        "{per}"
    );
    assert_eq!(agg["venue_walks_fixed"], 1, "{agg}");
    assert_eq!(
        agg["right_level_fraction"], per["right_level_fraction"],
        "{agg}"
    );
    // One plan's single-frame evaluation refuses a walk through levels.
    let (ok, _, err) = f3loc(&[
        "eval",
        rec.to_str().unwrap(),
        "--single-frame",
        "--oracle-rays",
    ]);
    assert!(!ok && err.contains("venue"), "{err}");
}

/// `f3loc sim --look random` renders the same walk and labels as the classic
/// look with other pixels, records the look, and an unknown look is refused
/// by name.
#[test]
fn sim_looks_change_the_pixels_not_the_walk() {
    let dir = tempfile::tempdir().unwrap();
    let run = |look: &str| {
        let rec = dir.path().join(look);
        let (ok, _, err) = f3loc(&[
            "sim",
            "--map",
            "tests/maps/small.yaml",
            "--seed",
            "5",
            "--frames",
            "3",
            "--image-size",
            "160x120",
            "--look",
            look,
            "--out",
            rec.to_str().unwrap(),
        ]);
        (ok, err, rec)
    };
    let (ok, err, classic) = run("classic");
    assert!(ok, "{err}");
    let (ok, err, random) = run("random");
    assert!(ok, "{err}");
    let read = |p: &std::path::Path, f: &str| std::fs::read_to_string(p.join(f)).unwrap();
    assert_eq!(
        read(&classic, "frames.jsonl"),
        read(&random, "frames.jsonl")
    );
    assert!(!read(&classic, "session.json").contains("\"look\""));
    assert!(read(&random, "session.json").contains("\"look\": \"random\""));
    let first: serde_json::Value =
        serde_json::from_str(read(&classic, "frames.jsonl").lines().next().unwrap()).unwrap();
    let image = first["image"].as_str().unwrap();
    assert_ne!(
        std::fs::read(classic.join(image)).unwrap(),
        std::fs::read(random.join(image)).unwrap()
    );
    let (ok, err, _) = run("sunny");
    assert!(!ok && err.contains("--look"), "{err}");
}

/// The real office excerpt (`tests/data/hololens_office`: 44 HoloLens
/// photographs of the office's far end, their poses and the office's plan
/// from the capture's depth)
/// through `f3loc eval`: with the plan's own rays the filter follows the real
/// walk on the derived plan; with the shipped model every frame is read
/// (the model does not localize there yet: docs/real-photos.md).
#[test]
fn a_real_office_walk_evaluates_and_localizes_with_true_rays() {
    let rec = "tests/data/hololens_office";
    let (ok, out, err) = f3loc(&["eval", rec, "--oracle-rays", "--json"]);
    assert!(ok, "{err}");
    let per: serde_json::Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
    assert_eq!(per["success_1m"], true, "{per}");
    assert!(per["rmse_last10_m"].as_f64().unwrap() < 0.3, "{per}");
    let (ok, out, err) = f3loc(&["eval", rec, "--json"]);
    assert!(ok, "{err}");
    let per: serde_json::Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
    assert_eq!(per["frames"], 44, "{per}");
    assert_eq!(per["keyframes"], 36, "{per}");
    // Mono alone by default: nothing fused, nothing of the multi-view path run.
    assert_eq!(per["fused_keyframes"], 0, "{per}");
    assert_eq!(per["stages_ms"]["multi_view_ms"], 0.0, "{per}");
    assert!(per["rmse_last10_m"].as_f64().unwrap().is_finite(), "{per}");
}

/// `f3loc sim --depth-width` writes a depth sensor's images beside the same
/// walk and photographs, and `eval --sensor-depth` localizes from them with no
/// network (a single depth frame sees all 11 rays of the fan); replay's JSON
/// carries each depth keyframe's rays; a recording without depth images is
/// refused by name.
#[test]
fn a_simulated_depth_sensor_localizes_through_eval_sensor_depth() {
    let dir = tempfile::tempdir().unwrap();
    let sim = |name: &str, depth: bool| {
        let rec = dir.path().join(name);
        let mut args = vec![
            "sim",
            "--map",
            "tests/maps/small.yaml",
            "--seed",
            "7",
            "--frames",
            "40",
            "--fps",
            "10",
            "--roll-pitch",
            "2",
            "--image-size",
            "160x120",
            "--out",
        ];
        let path = rec.to_str().unwrap().to_string();
        args.push(&path);
        if depth {
            args.extend(["--depth-width", "128"]);
        }
        let (ok, _, err) = f3loc(&args);
        assert!(ok, "{err}");
        rec
    };
    let with = sim("with", true);
    let without = sim("without", false);
    let read = |p: &std::path::Path| std::fs::read_to_string(p.join("frames.jsonl")).unwrap();
    let plain: Vec<String> = read(&with)
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            assert!(v["depth"].as_str().unwrap().starts_with("depth/"), "{v}");
            v.as_object_mut().unwrap().remove("depth");
            v.to_string()
        })
        .collect();
    let other: Vec<String> = read(&without)
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .unwrap()
                .to_string()
        })
        .collect();
    assert_eq!(plain, other, "the depth sensor changed the walk");
    let (ok, out, err) = f3loc(&["eval", with.to_str().unwrap(), "--sensor-depth", "--json"]);
    assert!(ok, "{err}");
    let per: serde_json::Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
    assert_eq!(per["success_05m"], true, "{per}");
    assert!(per["rmse_last10_m"].as_f64().unwrap() < 0.15, "{per}");
    let (ok, out, err) = f3loc(&["replay", with.to_str().unwrap(), "--sensor-depth", "--json"]);
    assert!(ok, "{err}");
    let first: serde_json::Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
    let obs = &first["observation"];
    assert_eq!(obs["rays_used"], 11, "{obs}");
    assert_eq!(obs["depths_m"].as_array().unwrap().len(), 0, "{obs}");
    let (ok, _, err) = f3loc(&["eval", without.to_str().unwrap(), "--sensor-depth"]);
    assert!(!ok && err.contains("depth"), "{err}");
    // With the photographs: the network runs, the sensor's rays are taken
    // where it sees a wall.
    let (ok, out, err) = f3loc(&["eval", with.to_str().unwrap(), "--with-depth", "--json"]);
    assert!(ok, "{err}");
    let per: serde_json::Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
    assert_eq!(per["success_05m"], true, "{per}");
    assert!(per["rmse_last10_m"].as_f64().unwrap() < 0.15, "{per}");
    assert!(
        per["stages_ms"]["inference_ms"].as_f64().unwrap() > 0.0,
        "{per}"
    );
    let (ok, out, err) = f3loc(&["replay", with.to_str().unwrap(), "--with-depth", "--json"]);
    assert!(ok, "{err}");
    let first: serde_json::Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
    let obs = &first["observation"];
    assert!(!obs["depths_m"].as_array().unwrap().is_empty(), "{obs}");
    let sensor = obs["depth_rays_m"].as_array().unwrap();
    assert_eq!(sensor.len(), 11, "{obs}");
    assert!(
        sensor.iter().filter(|r| r.is_number()).count() >= 5,
        "{obs}"
    );
    let (ok, _, err) = f3loc(&["eval", without.to_str().unwrap(), "--with-depth"]);
    assert!(!ok && err.contains("--with-depth"), "{err}");
}

/// The real office excerpt's HoloLens depth images (`tests/data/hololens_office/depth`,
/// every 2nd pixel: 270 × 180) through `eval --sensor-depth`: every keyframe
/// is converted, some see walls (the far end's walls are mostly beyond the
/// sensor's returns: no fix there, docs/real-photos.md).
#[test]
fn the_real_office_depth_images_evaluate_through_sensor_depth() {
    let (ok, out, err) = f3loc(&[
        "eval",
        "tests/data/hololens_office",
        "--sensor-depth",
        "--json",
    ]);
    assert!(ok, "{err}");
    let per: serde_json::Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
    assert_eq!(per["frames"], 44, "{per}");
    assert_eq!(per["keyframes"], 36, "{per}");
    assert!(
        per["stages_ms"]["align_ms"].as_f64().unwrap() > 0.0,
        "{per}"
    );
    assert_eq!(per["stages_ms"]["inference_ms"], 0.0, "{per}");
}
