//! `softarm calibrate camera` on synthetic views: a checkerboard seen by a known pinhole camera
//! (f = 400 px, principal point (330, 235)) from eight poses, rendered with a homography.
#![allow(clippy::unwrap_used)]

use opencv::core::{Mat, Scalar, Size, Vector, CV_64F, CV_8UC1};
use opencv::prelude::*;
use opencv::{calib3d, imgcodecs, imgproc};
use std::process::Command;

const F: f64 = 400.0;
const CX: f64 = 330.0;
const CY: f64 = 235.0;
/// Board pixels per square, and squares (10 x 7: 9 x 6 inner corners).
const PX: i32 = 40;
const SQUARE_M: f64 = 0.02;

fn board() -> Mat {
    let (w, h) = (12 * PX, 9 * PX);
    let mut m = Mat::new_rows_cols_with_default(h, w, CV_8UC1, Scalar::all(255.0)).unwrap();
    for r in 0..7 {
        for c in 0..10 {
            if (r + c) % 2 == 0 {
                let rect = opencv::core::Rect::new(PX + c * PX, PX + r * PX, PX, PX);
                imgproc::rectangle(&mut m, rect, Scalar::all(0.0), -1, imgproc::LINE_8, 0).unwrap();
            }
        }
    }
    m
}

/// The view of the board from rotation (rx, ry, rz) and translation t (m), through the pinhole K.
fn view(board: &Mat, r: [f64; 3], t: [f64; 3]) -> Mat {
    let mut rvec = Mat::new_rows_cols_with_default(3, 1, CV_64F, Scalar::all(0.0)).unwrap();
    for (i, v) in r.iter().enumerate() {
        *rvec.at_mut::<f64>(i as i32).unwrap() = *v;
    }
    let mut rot = Mat::default();
    calib3d::rodrigues(&rvec, &mut rot, &mut Mat::default()).unwrap();
    let g = |r: i32, c: i32| *rot.at_2d::<f64>(r, c).unwrap();
    // Board pixel (x, y) is the point ((x - PX) m, (y - PX) m, 0) with m metres per pixel,
    // so that the first inner corner is the origin.
    let m = SQUARE_M / f64::from(PX);
    let cols = [
        [g(0, 0) * m, g(1, 0) * m, g(2, 0) * m],
        [g(0, 1) * m, g(1, 1) * m, g(2, 1) * m],
    ];
    let off = f64::from(2 * PX);
    let tt = [
        t[0] - off * (cols[0][0] + cols[1][0]),
        t[1] - off * (cols[0][1] + cols[1][1]),
        t[2] - off * (cols[0][2] + cols[1][2]),
    ];
    let k = [[F, 0.0, CX], [0.0, F, CY], [0.0, 0.0, 1.0]];
    let mut h = Mat::new_rows_cols_with_default(3, 3, CV_64F, Scalar::all(0.0)).unwrap();
    for row in 0..3 {
        for (col, v) in [cols[0], cols[1], tt].iter().enumerate() {
            *h.at_2d_mut::<f64>(row, col as i32).unwrap() = (0..3).map(|j| k[row as usize][j] * v[j]).sum();
        }
    }
    let mut out = Mat::default();
    imgproc::warp_perspective(
        board,
        &mut out,
        &h,
        Size::new(640, 480),
        imgproc::INTER_LINEAR,
        opencv::core::BORDER_CONSTANT,
        Scalar::all(128.0),
    )
    .unwrap();
    out
}

#[test]
fn fisheye_intrinsics_come_out_of_checkerboard_views_and_bad_input_is_refused() {
    let dir = std::env::temp_dir().join(format!("softarm-calib-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let b = board();
    let poses = [
        ([0.0, 0.0, 0.0], [-0.08, -0.05, 0.35]),
        ([0.3, 0.0, 0.0], [-0.09, -0.04, 0.33]),
        ([-0.3, 0.1, 0.0], [-0.07, -0.06, 0.36]),
        ([0.0, 0.35, 0.1], [-0.10, -0.05, 0.34]),
        ([0.0, -0.35, -0.1], [-0.06, -0.05, 0.32]),
        ([0.25, 0.25, 0.2], [-0.09, -0.07, 0.38]),
        ([-0.2, -0.25, 0.3], [-0.05, -0.03, 0.35]),
        ([0.1, -0.1, -0.3], [-0.12, -0.02, 0.40]),
    ];
    for (i, (r, t)) in poses.iter().enumerate() {
        imgcodecs::imwrite(dir.join(format!("view{i}.png")), &view(&b, *r, *t), &Vector::new()).unwrap();
    }
    let overlay = dir.join("camera.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_softarm"))
        .args([
            "calibrate",
            "camera",
            "--images",
            dir.to_str().unwrap(),
            "--board",
            "9x6",
            "--square-m",
            "0.02",
            "--json",
            "--write",
            overlay.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let f = &r["fisheye"];
    let get = |k: &str| f[k].as_f64().unwrap();
    assert_eq!(r["views_used"], 8, "{r}");
    assert!(r["rms_px"].as_f64().unwrap() < 0.5, "{r}");
    // A pinhole seen through the equidistant model: the same focal length at the centre.
    assert!(
        (get("fx") - F).abs() / F < 0.05 && (get("fy") - F).abs() / F < 0.05,
        "{r}"
    );
    assert!((get("cx") - CX).abs() < 5.0 && (get("cy") - CY).abs() < 5.0, "{r}");
    let text = std::fs::read_to_string(&overlay).unwrap();
    assert!(
        text.contains("[rig.camera]") && text.contains("fisheye = { fx = "),
        "{text}"
    );

    // Too few views, a bad board, a missing directory: one line, non-zero.
    for args in [
        vec![
            "calibrate",
            "camera",
            "--images",
            "/nonexistent",
            "--board",
            "9x6",
            "--square-m",
            "0.02",
        ],
        vec![
            "calibrate",
            "camera",
            "--images",
            dir.to_str().unwrap(),
            "--board",
            "9by6",
            "--square-m",
            "0.02",
        ],
        vec![
            "calibrate",
            "camera",
            "--images",
            dir.to_str().unwrap(),
            "--board",
            "7x5",
            "--square-m",
            "0.02",
        ],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_softarm"))
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.trim().lines().count() <= 3,
            "{args:?}: {err}"
        );
    }
}
