//! The `softarm` command line end to end: the contract's JSON keys, plots, and one-line errors.
#![allow(clippy::unwrap_used)]

#[path = "../support/mod.rs"]
mod support;

use serde_json::Value;
use std::path::PathBuf;
use std::process::{Command, Output};

fn softarm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .unwrap()
}

fn json(args: &[&str]) -> Value {
    let out = softarm(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{args:?}: {e}: {}", String::from_utf8_lossy(&out.stdout)))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("softarm-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

const SPAM: [&str; 8] = [
    "model",
    "spam",
    "--width",
    "0.038",
    "--oring-radius",
    "0.00223",
    "--spacing",
    "0.035",
];

#[test]
fn spam_prints_the_contract_keys() {
    let v = json(&[&SPAM[..], &["--json"]].concat());
    for key in [
        "d_tube_m",
        "ppam_eps_max",
        "bulge_diameter_m",
        "ppam_valid",
        "optimal_spacing_m",
        "optimal_eps_max",
        "eps_max",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    assert!(
        v.get("tension_n").is_none(),
        "tension only with --pressure and --contraction"
    );
    assert!((f(&v["d_tube_m"]) - 2.0 * 0.038 / std::f64::consts::PI).abs() < 1e-15);
    assert_eq!(v["ppam_valid"], Value::Bool(false));
    assert!(f(&v["eps_max"]) < f(&v["optimal_eps_max"]));

    let t = json(&[&SPAM[..], &["--pressure", "10000", "--contraction", "0.1", "--json"]].concat());
    assert!(f(&t["tension_n"]) > 0.0);
    let slack = json(&[&SPAM[..], &["--pressure", "10000", "--contraction", "0.5", "--json"]].concat());
    assert_eq!(f(&slack["tension_n"]), 0.0);
    let human = softarm(&SPAM);
    assert!(human.status.success() && String::from_utf8_lossy(&human.stdout).contains("optimal spacing"));
}

#[test]
fn spam_plot_writes_fig_6_as_png_and_svg() {
    let dir = scratch("fig6");
    let v = json(&[&SPAM[..], &["--json", "--plot", dir.to_str().unwrap()]].concat());
    assert_eq!(v["plots"].as_array().unwrap().len(), 8);
    for panel in ["a", "b", "c", "d"] {
        let png = std::fs::read(dir.join(format!("fig6{panel}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "fig6{panel}.png");
        let svg = std::fs::read_to_string(dir.join(format!("fig6{panel}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("<polyline"), "fig6{panel}.svg");
    }
}

#[test]
fn fk_ik_and_workspace_follow_the_contract() {
    let fk = json(&["model", "fk", "--pressures", "15000,0,0", "--json"]);
    for key in [
        "spam_offset_m",
        "spam_angles_rad",
        "spam_stiffness_n_per_m_pa",
        "spam_rest_length_m",
        "backbone_axial_stiffness_n_per_m",
        "backbone_rest_length_m",
        "backbone_bending_stiffness_nm_per_rad",
    ] {
        assert!(fk["params"].get(key).is_some(), "params.{key}");
    }
    for key in ["theta_rad", "phi_rad", "length_m"] {
        assert!(fk["arc"].get(key).is_some(), "arc.{key}");
    }
    assert_eq!(fk["spam_lengths_m"].as_array().unwrap().len(), 3);
    assert_eq!(fk["tension_n"].as_array().unwrap().len(), 3);
    let tip: Vec<f64> = fk["tip_m"].as_array().unwrap().iter().map(f).collect();
    assert!(
        tip[0] > 0.05 && tip[1].abs() < 1e-12,
        "sPAM 1 at psi = 0 bends toward +x: {tip:?}"
    );

    // ik back to the same tip, at the same backbone pressure, returns the same pressures.
    let target = format!("{},{},{}", tip[0], tip[1], tip[2]);
    let ik = json(&["model", "ik", "--tip", &target, "--backbone", "10000", "--json"]);
    assert!(f(&ik["residual_m"]) < 1e-6);
    let p: Vec<f64> = ik["pressures_pa"].as_array().unwrap().iter().map(f).collect();
    assert!((p[0] - 15000.0).abs() < 1.0 && p[1] == 0.0 && p[2] == 0.0, "{p:?}");
    // Negative coordinates are values, not flags: sPAMs 2 and 3 together bend toward -x.
    let back = json(&["model", "fk", "--pressures", "0,6000,6000", "--json"]);
    let t: Vec<f64> = back["tip_m"].as_array().unwrap().iter().map(f).collect();
    assert!(t[0] < -0.05, "{t:?}");
    let mirrored = json(&["model", "ik", "--tip", &format!("{},{},{}", t[0], t[1], t[2]), "--json"]);
    assert!(
        f(&mirrored["residual_m"]) < 1e-6 && f(&mirrored["pressures_pa"][0]) == 0.0,
        "{mirrored}"
    );
    let bend = json(&["model", "ik", "--bend", "0.5,2.0944", "--json"]);
    assert!((f(&bend["arc"]["theta_rad"]) - 0.5).abs() < 1e-9);
    assert!(f(&bend["pressures_pa"][1]) > 0.0);

    let dir = scratch("workspace");
    let plot = dir.join("fig10.png");
    let ws = json(&[
        "model",
        "workspace",
        "--samples",
        "200",
        "--json",
        "--plot",
        plot.to_str().unwrap(),
    ]);
    assert_eq!(ws["samples"], 200);
    assert!(f(&ws["max_bend_rad"]) > 0.5);
    assert!(f(&ws["tip_min_m"][0]) < 0.0 && f(&ws["tip_max_m"][0]) > 0.0);
    assert_eq!(&std::fs::read(&plot).unwrap()[..4], b"\x89PNG");
    // The same seed gives the same set.
    assert_eq!(
        ws["tip_min_m"],
        json(&["model", "workspace", "--samples", "200", "--json"])["tip_min_m"]
    );
}

#[test]
fn identify_fits_a_csv() {
    let dir = scratch("identify");
    let csv = dir.join("data.csv");
    // Samples from a robot whose sPAM 2 is 1.3 times stiffer than the configured one.
    let mut text = String::from("p1,p2,p3,x,y,z,backbone\n");
    for i in 0..30 {
        let p = [
            (i * 7919 % 20000) as f64,
            (i * 104_729 % 20000) as f64,
            (i * 1299 % 20000) as f64,
        ];
        let fk = json(&[
            "model",
            "fk",
            "--pressures",
            &format!("{},{},{}", p[0], p[1] * 1.3, p[2]),
            "--json",
        ]);
        let t: Vec<f64> = fk["tip_m"].as_array().unwrap().iter().map(f).collect();
        text.push_str(&format!(
            "{},{},{},{},{},{},10000\n",
            p[0], p[1], p[2], t[0], t[1], t[2]
        ));
    }
    std::fs::write(&csv, text).unwrap();
    let written = dir.join("identified.toml");
    let v = json(&[
        "model",
        "identify",
        "--data",
        csv.to_str().unwrap(),
        "--json",
        "--write-config",
        written.to_str().unwrap(),
    ]);
    assert_eq!(v["samples"], 30);
    assert!(f(&v["mean_error_m"]) < 1e-4, "{v}");
    let k: Vec<f64> = v["params"]["spam_stiffness_n_per_m_pa"]
        .as_array()
        .unwrap()
        .iter()
        .map(f)
        .collect();
    assert!((k[1] / k[0] - 1.3).abs() < 0.01, "{k:?}");
    assert!(v["max_error_m"].is_number());
    // The written overlay is the fit: with it, fk predicts the stiffer robot's tips.
    let tip = |extra: &[&str], p: &str| -> Vec<f64> {
        let mut args = vec!["model", "fk", "--pressures", p, "--json"];
        args.extend_from_slice(extra);
        json(&args)["tip_m"].as_array().unwrap().iter().map(f).collect()
    };
    let truth = tip(&[], "0,13000,0");
    let before = tip(&[], "0,10000,0");
    let after = tip(&["--config", written.to_str().unwrap()], "0,10000,0");
    let gap = |a: &[f64], b: &[f64]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt();
    assert!(
        gap(&after, &truth) < 1e-3 && gap(&before, &truth) > 5e-3,
        "before {before:?}, after {after:?}, truth {truth:?}"
    );
}

/// Each bad input: non-zero exit, nothing on stdout, exactly one line on stderr.
#[test]
fn bad_arguments_give_one_line_and_a_non_zero_exit() {
    let dir = scratch("bad");
    let bad_header = dir.join("header.csv");
    std::fs::write(&bad_header, "a,b,c\n1,2,3\n").unwrap();
    let bad_number = dir.join("number.csv");
    std::fs::write(&bad_number, "p1,p2,p3,x,y,z\n1,2,3,0.1,0.2,oops\n").unwrap();
    let two_backbones = dir.join("backbones.csv");
    std::fs::write(
        &two_backbones,
        "p1,p2,p3,x,y,z,backbone\n1,2,3,0,0,0.4,100\n1,2,3,0,0,0.4,9000\n",
    )
    .unwrap();
    let bad_config = dir.join("bad.toml");
    std::fs::write(&bad_config, "[robot.spam]\nmax_presure_pa = 1\n").unwrap();
    let cases: Vec<Vec<&str>> = vec![
        vec![
            "model",
            "spam",
            "--width",
            "-1",
            "--oring-radius",
            "0.002",
            "--spacing",
            "0.03",
        ],
        vec![
            "model",
            "spam",
            "--width",
            "abc",
            "--oring-radius",
            "0.002",
            "--spacing",
            "0.03",
        ],
        vec![
            "model",
            "spam",
            "--width",
            "0.01",
            "--oring-radius",
            "0.005",
            "--spacing",
            "0.03",
        ],
        vec!["model", "spam", "--width", "0.038", "--oring-radius", "0.002"],
        vec![
            "model",
            "spam",
            "--width",
            "0.038",
            "--oring-radius",
            "0.002",
            "--spacing",
            "0.03",
            "--pressure",
            "1000",
        ],
        vec![
            "model",
            "spam",
            "--width",
            "0.038",
            "--oring-radius",
            "0.002",
            "--spacing",
            "0.03",
            "--pressure",
            "1000",
            "--contraction",
            "1.5",
        ],
        vec![
            "model",
            "spam",
            "--width",
            "nan",
            "--oring-radius",
            "0.002",
            "--spacing",
            "0.03",
        ],
        vec!["model", "fk", "--pressures", "1,2"],
        vec!["model", "fk", "--pressures", "1,2,x"],
        vec!["model", "fk", "--pressures", "-5,0,0"],
        vec!["model", "fk", "--pressures", "0,0,0", "--backbone", "1e9"],
        vec!["model", "fk"],
        vec!["model", "ik"],
        vec!["model", "ik", "--tip", "0,0,0"],
        vec!["model", "ik", "--tip", "0,0,0.3", "--bend", "1,0"],
        vec!["model", "ik", "--bend", "-1,0"],
        vec!["model", "identify", "--data", "/nonexistent/data.csv"],
        vec!["model", "identify", "--data", bad_header.to_str().unwrap()],
        vec!["model", "identify", "--data", bad_number.to_str().unwrap()],
        vec!["model", "identify", "--data", two_backbones.to_str().unwrap()],
        vec!["model", "workspace", "--samples", "0"],
        vec!["model", "workspace", "--max-pressure", "-1"],
        vec!["model", "workspace", "--backbone", "-1"],
        vec!["--config", "/nonexistent.toml", "model", "fk", "--pressures", "0,0,0"],
        vec![
            "--config",
            bad_config.to_str().unwrap(),
            "model",
            "fk",
            "--pressures",
            "0,0,0",
        ],
        vec!["serve", "--bind", "nowhere"],
        vec!["serve", "--backend", "modbus", "--bind", "127.0.0.1:0"],
        vec!["serve", "--record", "x", "--no-record"],
        vec!["bench", "fk", "--samples", "0"],
        vec!["bench", "loop", "--seconds", "0"],
        vec!["bench", "track", "--frames", "0"],
        vec!["bench", "sim", "--seconds", "-3"],
        vec!["serve", "--no-record", "--viewer", "spawn"],
        vec!["sim", "snapshot", "--pressures", "1e9,0,0", "--out", "/tmp/never.png"],
        vec!["sim", "snapshot", "--pressures", "0,0,0"],
        vec![
            "sim",
            "snapshot",
            "--pressures",
            "0,0,0",
            "--backbone",
            "-1",
            "--out",
            "/tmp/never.png",
        ],
        vec!["model", "teleport"],
        vec![],
    ];
    for args in cases {
        let out = softarm(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(
            out.stdout.is_empty(),
            "{args:?} printed to stdout: {}",
            String::from_utf8_lossy(&out.stdout)
        );
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: not one line: {stderr}");
        assert!(stderr.starts_with("softarm: "), "{args:?}: {stderr}");
    }
    // The bad config error names the file and the key.
    let out = softarm(&[
        "--config",
        bad_config.to_str().unwrap(),
        "model",
        "fk",
        "--pressures",
        "0,0,0",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("bad.toml") && stderr.contains("robot.spam.max_presure_pa"),
        "{stderr}"
    );
}

#[test]
fn help_and_version_succeed() {
    assert!(softarm(&["--help"]).status.success());
    assert!(softarm(&["--version"]).status.success());
    assert!(softarm(&["model", "fk", "--help"]).status.success());
}

#[test]
fn sim_snapshot_writes_the_tip_view() {
    let dir = scratch("snapshot");
    let png = dir.join("view.png");
    let out = softarm(&[
        "sim",
        "snapshot",
        "--pressures",
        "12000,0,0",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    // 640 x 480 in the IHDR chunk.
    assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 640);
    assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), 480);
}

/// `softarm bench video`: the H.264 recording is several times smaller than the JPEG one,
/// every frame comes back out of the file through FFmpeg at a quality near the JPEGs', the
/// keyframes are where the viewer needs them to seek, and rerun verifies both files. (Here, not
/// beside the real-time recording tests of `serve.rs`: it keeps a core busy.)
#[test]
fn the_recorded_video_is_h264_that_ffmpeg_decodes_whole() {
    let dir = std::env::temp_dir().join(format!("softarm-video-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args(["bench", "video", "--seconds", "4.5", "--json", "--keep"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let frames = r["frames"].as_u64().unwrap();
    assert!(frames >= 120, "{r}");
    // Every frame is a sample, but those the rate control skipped (a few at most).
    let (samples, skipped) = (
        r["samples_in_file"].as_u64().unwrap(),
        r["h264"]["skipped"].as_u64().unwrap(),
    );
    assert_eq!(samples + skipped, frames, "{r}");
    assert!(skipped * 10 <= frames, "{skipped} of {frames} frames skipped: {r}");
    assert_eq!(
        r["frames_decoded"].as_u64(),
        Some(samples),
        "FFmpeg decodes every sample: {r}"
    );
    // A keyframe (IDR) every 2 s at least: at 0, 2 and 4 s.
    assert!(r["keyframes_in_file"].as_u64().unwrap() >= 3, "{r}");
    assert!(r["size_ratio"].as_f64().unwrap() >= 5.0, "{r}");
    let (jpeg, h264) = (
        r["jpeg"]["psnr_db"].as_f64().unwrap(),
        r["h264"]["psnr_db"].as_f64().unwrap(),
    );
    assert!(
        h264 >= 30.0 && h264 >= jpeg - 8.0,
        "PSNR {h264:.1} dB against the JPEGs' {jpeg:.1}: {r}"
    );
    for codec in ["jpeg", "h264"] {
        let file = r[codec]["file"].as_str().unwrap();
        let verify = Command::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv/bin/rerun"))
            .args(["rrd", "verify", file])
            .env("RERUN_ANALYTICS", "false")
            .output()
            .unwrap();
        assert!(
            verify.status.success(),
            "rrd verify {file}: {}",
            String::from_utf8_lossy(&verify.stderr)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn doctor_identifies_the_observer_and_serve_starts_from_its_curves_or_names_what_is_wrong() {
    let dir = scratch("curves");
    let curves = dir.join("curves.json");
    let out = softarm(&["doctor", "--identify-observer", curves.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("ok    observer curves (simulated robot): written to")),
        "{stdout}"
    );
    let text = std::fs::read_to_string(&curves).unwrap();
    let v: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["format"], "softarm observer curves 1");
    for c in ["backbone", "spam1", "spam2", "spam3"] {
        assert_eq!(v[c]["fill"].as_array().unwrap().len(), 32, "{c}");
        assert_eq!(v[c]["vent"].as_array().unwrap().len(), 32, "{c}");
    }
    // Each sensor's noise at rest, measured at the run's end: how often a reading repeats.
    let rates = v["sensor_repeat_rate"].as_array().unwrap();
    assert_eq!(rates.len(), 4, "{rates:?}");
    assert!(
        rates.iter().all(|r| r.as_f64().is_some_and(|r| r > 0.0 && r < 0.5)),
        "{rates:?}"
    );
    assert!(stdout.contains("frozen after this many identical readings"), "{stdout}");
    let overlay = |name: &str, body: &str| {
        let path = dir.join(name);
        std::fs::write(&path, body).unwrap();
        path.to_str().unwrap().to_string()
    };

    // The console starts from them: the diagnostics show the curves before anything has moved
    // far enough to teach a bin.
    let good = overlay(
        "good.toml",
        &format!("[control]\nobserver_curves = \"{}\"\n", curves.display()),
    );
    let console = support::Console::with_args(&["--no-record", "--config", &good], "curves-token-012");
    // (The loop publishes what the observer knows with its statistics, once a second.)
    let diagnostics = || {
        let (status, body) = support::request(&console.addr, "GET", "/api/diagnostics", Some("curves-token-012"), None);
        assert_eq!(status, 200, "{body}");
        serde_json::from_str::<Value>(&body).unwrap()
    };
    let t = std::time::Instant::now();
    let mut d = diagnostics();
    while d["observer"]["spam3"]["fill"].as_array().is_none_or(Vec::is_empty) && t.elapsed().as_secs() < 10 {
        std::thread::sleep(std::time::Duration::from_millis(200));
        d = diagnostics();
    }
    for c in ["backbone", "spam1", "spam2", "spam3"] {
        // The stuck rule starts from the measured noise, not learning.
        assert_eq!(d["observer"][c]["stuck_rule"], "on", "{c}: {}", d["observer"][c]);
        let learned = |k: &str| {
            d["observer"][c][k]
                .as_array()
                .unwrap()
                .iter()
                .filter(|r| !r.is_null())
                .count()
        };
        assert!(
            learned("fill") >= 20 && learned("vent") >= 20,
            "{c}: {}",
            d["observer"][c]
        );
    }
    drop(console);

    // A file that is missing, of another kind, learned on another layout, or with a bin that
    // cannot be: one line naming the key, a non-zero exit, nothing started.
    let other = dir.join("other.json");
    std::fs::write(&other, "{\"format\": \"something else\"}").unwrap();
    let mut broken: Value = v.clone();
    broken["spam2"]["vent"][5]["uu"] = Value::from(-1.0);
    let broken_path = dir.join("broken.json");
    std::fs::write(&broken_path, broken.to_string()).unwrap();
    let mut chance: Value = v.clone();
    chance["sensor_repeat_rate"][2] = Value::from(1.5);
    let chance_path = dir.join("chance.json");
    std::fs::write(&chance_path, chance.to_string()).unwrap();
    let cases = [
        overlay(
            "missing.toml",
            "[control]\nobserver_curves = \"/nonexistent/curves.json\"\n",
        ),
        overlay(
            "other.toml",
            &format!("[control]\nobserver_curves = \"{}\"\n", other.display()),
        ),
        overlay(
            "floor.toml",
            &format!(
                "[control]\nobserver_floor_pa = 1200.0\nobserver_curves = \"{}\"\n",
                curves.display()
            ),
        ),
        overlay(
            "limit.toml",
            &format!(
                "[robot.spam]\nmax_pressure_pa = 20000.0\n[control]\nobserver_curves = \"{}\"\n",
                curves.display()
            ),
        ),
        overlay(
            "broken.toml",
            &format!("[control]\nobserver_curves = \"{}\"\n", broken_path.display()),
        ),
        overlay(
            "chance.toml",
            &format!("[control]\nobserver_curves = \"{}\"\n", chance_path.display()),
        ),
    ];
    for config in &cases {
        let out = Command::new(env!("CARGO_BIN_EXE_softarm"))
            .args(["--config", config, "serve", "--no-record", "--bind", "127.0.0.1:0"])
            .env("RUST_LOG", "off")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{config}: started");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{config}: not one line: {stderr}");
        assert!(
            stderr.starts_with("softarm: control.observer_curves: "),
            "{config}: {stderr}"
        );
    }
}

mod ablate;
mod curves;
mod reproduce;
mod viewers;
