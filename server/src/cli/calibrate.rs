//! `softarm calibrate camera`: the tip camera's fisheye intrinsics (`cv::fisheye::calibrate`)
//! from checkerboard views, written as an overlay config for `[rig.camera]`.

use crate::capture::FisheyeIntrinsics;
use anyhow::{bail, Context};
use clap::{Args, Subcommand};
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgcodecs, imgproc};
use std::path::{Path, PathBuf};

#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
    /// Fisheye intrinsics from checkerboard images (save views with GET /api/camera.jpg).
    Camera(CameraArgs),
}

#[derive(Debug, Args)]
pub struct CameraArgs {
    /// A directory of checkerboard views (.png, .jpg).
    #[arg(long, value_name = "DIR")]
    pub images: PathBuf,
    /// Inner corners of the board, COLSxROWS (a board of 10 x 7 squares has 9x6).
    #[arg(long, value_name = "COLSxROWS", value_parser = parse_board)]
    pub board: (i32, i32),
    /// The side of one square, m.
    #[arg(long, value_name = "M", value_parser = super::parse_finite)]
    pub square_m: f64,
    /// Write the intrinsics as an overlay config ([rig.camera] fisheye = ...).
    #[arg(long, value_name = "FILE.toml")]
    pub write: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

fn parse_board(text: &str) -> Result<(i32, i32), String> {
    let (c, r) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("{text:?} is not COLSxROWS, like 9x6"))?;
    let parse = |s: &str| {
        s.trim()
            .parse::<i32>()
            .ok()
            .filter(|n| (2..=100).contains(n))
            .ok_or_else(|| format!("{s:?} is not a corner count in 2..=100"))
    };
    Ok((parse(c)?, parse(r)?))
}

pub fn run(command: CalibrateCommand) -> anyhow::Result<()> {
    match command {
        CalibrateCommand::Camera(args) => camera(&args),
    }
}

/// The result, with the fit's quality.
#[derive(Debug, serde::Serialize)]
pub struct CameraCalibration {
    pub fisheye: FisheyeIntrinsics,
    pub rms_px: f64,
    pub views_used: usize,
    pub views_rejected: Vec<String>,
    pub width: i32,
    pub height: i32,
}

fn image_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("--images {}: cannot read the directory", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|x| x.to_str())
                .is_some_and(|x| matches!(x.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .collect();
    files.sort();
    Ok(files)
}

fn camera(args: &CameraArgs) -> anyhow::Result<()> {
    if !(args.square_m > 0.0 && args.square_m < 1.0) {
        bail!("--square-m must lie in (0, 1) m (got {})", args.square_m);
    }
    let files = image_files(&args.images)?;
    if files.len() < 5 {
        bail!(
            "--images {}: {} views; calibration needs at least 5 of the board at different angles",
            args.images.display(),
            files.len()
        );
    }
    let (cols, rows) = args.board;
    let pattern = Size::new(cols, rows);
    let board: Vector<Point3f> = (0..rows)
        .flat_map(|r| {
            (0..cols).map(move |c| Point3f::new(c as f32 * args.square_m as f32, r as f32 * args.square_m as f32, 0.0))
        })
        .collect();
    let (mut object_points, mut image_points) = (Vector::<Vector<Point3f>>::new(), Vector::<Vector<Point2f>>::new());
    let (mut rejected, mut size) = (Vec::new(), None::<Size>);
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        30,
        1e-3,
    )?;
    for f in &files {
        let gray = imgcodecs::imread(f, imgcodecs::IMREAD_GRAYSCALE)?;
        if gray.empty() {
            rejected.push(format!("{}: not an image", f.display()));
            continue;
        }
        let s = gray.size()?;
        if size.is_some_and(|z| z != s) {
            rejected.push(format!(
                "{}: {}x{}, unlike the first view",
                f.display(),
                s.width,
                s.height
            ));
            continue;
        }
        size = Some(s);
        let mut corners = Vector::<Point2f>::new();
        let found = calib3d::find_chessboard_corners(
            &gray,
            pattern,
            &mut corners,
            calib3d::CALIB_CB_ADAPTIVE_THRESH + calib3d::CALIB_CB_NORMALIZE_IMAGE,
        )?;
        if !found {
            rejected.push(format!("{}: no {cols}x{rows} board found", f.display()));
            continue;
        }
        imgproc::corner_sub_pix(&gray, &mut corners, Size::new(5, 5), Size::new(-1, -1), criteria)?;
        object_points.push(board.clone());
        image_points.push(corners);
    }
    let Some(size) = size else {
        bail!("--images {}: no readable image", args.images.display())
    };
    if object_points.len() < 5 {
        bail!(
            "the board was found in only {} views (need 5): {}",
            object_points.len(),
            rejected.join("; ")
        );
    }
    let mut k = Mat::default();
    let mut d = Mat::default();
    let (mut rvecs, mut tvecs) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let flags = calib3d::Fisheye_CALIB_RECOMPUTE_EXTRINSIC
        + calib3d::Fisheye_CALIB_FIX_SKEW
        + calib3d::Fisheye_CALIB_CHECK_COND;
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        100,
        1e-9,
    )?;
    let rms = calib3d::calibrate(
        &object_points,
        &image_points,
        size,
        &mut k,
        &mut d,
        &mut rvecs,
        &mut tvecs,
        flags,
        criteria,
    )
    .context("cv::fisheye::calibrate failed (views too alike, or the board too small in the image)")?;
    let at = |m: &Mat, r: i32, c: i32| -> anyhow::Result<f64> { Ok(*m.at_2d::<f64>(r, c)?) };
    let dist: Vec<f64> = (0..4).map(|i| d.at::<f64>(i).copied()).collect::<Result<_, _>>()?;
    let result = CameraCalibration {
        fisheye: FisheyeIntrinsics {
            fx: at(&k, 0, 0)?,
            fy: at(&k, 1, 1)?,
            cx: at(&k, 0, 2)?,
            cy: at(&k, 1, 2)?,
            k: [dist[0], dist[1], dist[2], dist[3]],
        },
        rms_px: rms,
        views_used: object_points.len(),
        views_rejected: rejected,
        width: size.width,
        height: size.height,
    };
    if let Some(path) = &args.write {
        let f = &result.fisheye;
        let text = format!(
            "# Fisheye intrinsics from `softarm calibrate camera` ({} views, RMS {:.3} px, {}x{}).\n[rig.camera]\nfisheye = {{ fx = {:.4}, fy = {:.4}, cx = {:.4}, cy = {:.4}, k = [{:.6}, {:.6}, {:.6}, {:.6}] }}\n",
            result.views_used, rms, size.width, size.height, f.fx, f.fy, f.cx, f.cy, f.k[0], f.k[1], f.k[2], f.k[3]
        );
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&result)?);
    } else {
        let f = &result.fisheye;
        println!("fisheye intrinsics from {} views ({} rejected): fx {:.2} fy {:.2} px, principal point ({:.2}, {:.2}) px, k = [{:.4}, {:.4}, {:.4}, {:.4}]; RMS reprojection error {:.3} px", result.views_used, result.views_rejected.len(), f.fx, f.fy, f.cx, f.cy, f.k[0], f.k[1], f.k[2], f.k[3], rms);
        if let Some(p) = &args.write {
            println!("written to {} (layer it with --config)", p.display());
        }
    }
    Ok(())
}
