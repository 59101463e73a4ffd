//! `softarm sim ...`: the simulated robot from the command line.

use super::{parse_finite, parse_floats};
use anyhow::bail;
use clap::{Args, Subcommand};
use softarm_hardware::model::RobotModel;
use softarm_hardware::rig::{Camera, Clock, Frame, VirtualClock};
use softarm_hardware::sim::body::TruthModel;
use softarm_hardware::sim::camera::Fisheye;
use softarm_hardware::sim::config::BodyTruth;
use softarm_hardware::sim::rod::{self, Rod, RodLoad};
use softarm_hardware::sim::SimHandle;
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Render the tip camera's view with the arm at rest at these pressures.
    Snapshot(SnapshotArgs),
    /// The simulated robot as a device: a Modbus TCP server with the `[rig]` register map (that
    /// of config/hardware.toml unless --config gives one) and the tip camera as MJPEG over HTTP.
    Rig(RigArgs),
    /// The true body's rest shape at these pressures and load, as `sim.body.truth` makes it:
    /// the rod (#31) or the sagging arc. For comparing with another solver.
    Statics(StaticsArgs),
}

#[derive(Debug, Args)]
pub struct StaticsArgs {
    /// sPAM gauge pressures P1,P2,P3 in Pa.
    #[arg(long, value_name = "P1,P2,P3", allow_hyphen_values = true, value_parser = parse_floats::<3>)]
    pub pressures: [f64; 3],
    /// Backbone gauge pressure, Pa (default: nominal).
    #[arg(long, value_name = "P", allow_hyphen_values = true, value_parser = parse_finite)]
    pub backbone: Option<f64>,
    /// A payload at the tip, kg, besides what the tip always carries.
    #[arg(long, value_name = "M", default_value_t = 0.0, allow_hyphen_values = true, value_parser = parse_finite)]
    pub load_kg: f64,
    /// The rod's segments of constant curvature (with `sim.body.truth = "rod"`; the arc's are
    /// `sim.body.sag_segments`).
    #[arg(long, value_name = "N", default_value_t = softarm_hardware::sim::rod::DEFAULT_SEGMENTS)]
    pub segments: usize,
    /// Print JSON rather than a line.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct RigArgs {
    /// ADDRESS:PORT for the Modbus TCP server (port 0: any free port; the line printed at start
    /// names it).
    #[arg(long, value_name = "ADDR:PORT", default_value = "127.0.0.1:5020")]
    pub modbus: std::net::SocketAddr,
    /// ADDRESS:PORT for the camera's MJPEG stream at /video.mjpg.
    #[arg(long, value_name = "ADDR:PORT", default_value = "127.0.0.1:8081")]
    pub camera_http: std::net::SocketAddr,
}

#[derive(Debug, Args)]
pub struct SnapshotArgs {
    /// sPAM gauge pressures P1,P2,P3 in Pa.
    #[arg(long, value_name = "P1,P2,P3", allow_hyphen_values = true, value_parser = parse_floats::<3>)]
    pub pressures: [f64; 3],
    /// Backbone gauge pressure, Pa (default: nominal).
    #[arg(long, value_name = "P", allow_hyphen_values = true, value_parser = parse_finite)]
    pub backbone: Option<f64>,
    /// The PNG file to write.
    #[arg(long, value_name = "FILE.png")]
    pub out: PathBuf,
    /// Also print, as JSON, the tip's pose, its vacuum cup and every object's pixel in this view
    /// (for laying out a scene).
    #[arg(long)]
    pub json: bool,
}

pub fn run(config_files: &[PathBuf], command: SimCommand) -> anyhow::Result<()> {
    match command {
        SimCommand::Snapshot(args) => snapshot(config_files, &args),
        SimCommand::Statics(args) => statics(config_files, &args),
        SimCommand::Rig(args) => {
            let mut config = crate::config::load(config_files)?;
            if config.rig.is_none() {
                config.rig = crate::config::hardware_profile()?.rig;
            }
            crate::simulator::device::run(&config, args.modbus, args.camera_http)
        }
    }
}

/// The backbone pressure (nominal unless given), after checking it and the sPAMs' against the
/// robot's limits.
fn checked_pressures(model: &RobotModel, backbone: Option<f64>, spam: &[f64; 3]) -> anyhow::Result<f64> {
    let backbone = backbone.unwrap_or(model.nominal_backbone_pa());
    if !(0.0..=model.max_backbone_pa()).contains(&backbone) {
        bail!(
            "--backbone must lie within 0..={} Pa (got {backbone})",
            model.max_backbone_pa()
        );
    }
    if let Some(p) = spam.iter().find(|p| !(0.0..=model.max_spam_pa()).contains(*p)) {
        bail!(
            "sPAM pressures must lie within 0..={} Pa (got {p})",
            model.max_spam_pa()
        );
    }
    Ok(backbone)
}

fn statics(config_files: &[PathBuf], args: &StaticsArgs) -> anyhow::Result<()> {
    let config = crate::config::load(config_files)?;
    let model = RobotModel::new(&config.robot)?;
    let backbone = checked_pressures(&model, args.backbone, &args.pressures)?;
    if args.load_kg < 0.0 {
        bail!("--load-kg must be at least 0 (got {})", args.load_kg);
    }
    if !(2..=256).contains(&args.segments) {
        bail!("--segments must lie within 2..=256 (got {})", args.segments);
    }
    let truth = TruthModel::new(&model, &config.sim.body);
    if config.sim.body.truth == BodyTruth::Arc {
        return arc_statics(&truth, args, backbone);
    }
    let mut rod = Rod::new(args.segments);
    let load = RodLoad {
        spam_pa: args.pressures,
        backbone_pa: backbone,
        payload_kg: args.load_kg,
        friction: [0.0; 3],
    };
    rod.solve(&truth, &load);
    let rest = rod.statics(&truth, backbone);
    let tip = rest.tip_m();
    if args.json {
        let v = |p: &nalgebra::Vector3<f64>| [p[0], p[1], p[2]];
        let (film_ei, wall_ei) = rod::bending_stiffness(&truth, backbone);
        let params = truth.params(backbone);
        let (_, tip_frame) = rest.frames[rest.frames.len() - 1];
        let out = serde_json::json!({
            "frame": "robot base: z along the straight arm, x down (gravity along +x)",
            "truth": "rod",
            "pressures_pa": args.pressures,
            "backbone_pa": backbone,
            "load_kg": args.load_kg,
            "tip_m": v(&tip),
            "tip_axis": v(&tip_frame.column(2).into_owned()),
            "shape_m": rest.frames.iter().map(|(p, _)| v(p)).collect::<Vec<_>>(),
            "tension_n": rest.tensions_n,
            "spam_length_m": rest.spam_lengths_m,
            "moment_nm": rest.moments_nm,
            "curvature_per_m": rest.curvatures_per_m(),
            "wrinkling_moment_nm": rest.wrinkling_nm,
            "wrinkled": rest.wrinkled(),
            "collapsed": rest.collapsed(),
            "converged": rest.converged,
            "rod": {
                "segments": args.segments,
                "rest_length_m": params.backbone_rest_length_m,
                "bending_stiffness_nm2": film_ei + wall_ei,
                "film_bending_stiffness_nm2": film_ei,
                "axial_stiffness_n": rod::axial_stiffness_n(&truth, backbone),
                "radius_m": 0.5 * model.config.backbone.diameter_m,
                "spam_offset_m": params.spam_offset_m,
                "spam_angles_rad": params.spam_angles_rad,
                "arm_mass_kg": truth.body.arm_mass_kg,
                "tip_mass_kg": truth.body.tip_mass_kg,
            },
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        let state = if rest.collapsed() {
            "collapsed"
        } else if rest.wrinkled() {
            "wrinkled"
        } else {
            "taut"
        };
        println!(
            "tip at ({:.4}, {:.4}, {:.4}) m (robot base, x down); tensions {:.2}, {:.2}, {:.2} N; {state}",
            tip[0], tip[1], tip[2], rest.tensions_n[0], rest.tensions_n[1], rest.tensions_n[2]
        );
    }
    Ok(())
}

/// `sim statics` on the arc truth (`sim.body.truth = "arc"`): its equilibrium, one arc's
/// coordinates, and the shape that gravity's varying moment bends out of it. The arc models no
/// wrinkling: `wrinkled` and `collapsed` are null, not false.
fn arc_statics(truth: &TruthModel, args: &StaticsArgs, backbone: f64) -> anyhow::Result<()> {
    let params = truth.params(backbone);
    let state = truth.equilibrium(args.pressures, backbone, args.load_kg);
    let residual_n = truth.force(&params, args.pressures, args.load_kg, &state).norm();
    let frames = truth.shape_frames(&params, &state, args.load_kg);
    let tensions = truth.tensions(&params, args.pressures, state.bend, state.length_m, [0.0; 3]);
    let v = |p: &nalgebra::Vector3<f64>| [p[0], p[1], p[2]];
    let (tip, robot_from_tip) = frames[frames.len() - 1];
    if args.json {
        let out = serde_json::json!({
            "frame": "robot base: z along the straight arm, x down (gravity along +x)",
            "truth": "arc",
            "pressures_pa": args.pressures,
            "backbone_pa": backbone,
            "load_kg": args.load_kg,
            "tip_m": v(&tip),
            "tip_axis": v(&robot_from_tip.column(2).into_owned()),
            "shape_m": frames.iter().map(|(p, _)| v(p)).collect::<Vec<_>>(),
            "tension_n": tensions,
            "spam_length_m": params.spam_lengths(state.bend, state.length_m),
            "bend": state.bend,
            "length_m": state.length_m,
            "wrinkled": serde_json::Value::Null,
            "collapsed": serde_json::Value::Null,
            "converged": residual_n < 1e-6,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "tip at ({:.4}, {:.4}, {:.4}) m (robot base, x down); tensions {:.2}, {:.2}, {:.2} N; the arc truth (no wrinkling modelled)",
            tip[0], tip[1], tip[2], tensions[0], tensions[1], tensions[2]
        );
    }
    Ok(())
}

fn snapshot(config_files: &[PathBuf], args: &SnapshotArgs) -> anyhow::Result<()> {
    let config = crate::config::load(config_files)?;
    let model = RobotModel::new(&config.robot)?;
    let backbone = checked_pressures(&model, args.backbone, &args.pressures)?;
    let clock = VirtualClock::new();
    let sim = SimHandle::new(&model, &config.sim, clock.clone());
    let [p1, p2, p3] = args.pressures;
    let (pose, reach) = {
        let mut world = sim.lock();
        world.set_static([backbone, p1, p2, p3]);
        (world.tip_pose(), world.scene.config.gripper_reach_m)
    };
    let mut camera = sim.camera();
    let mut frame = Frame::default();
    // The exposure at 0 arrives after the camera's transfer time.
    while !camera.grab(&mut frame)? {
        if clock.now_s() > 1.0 {
            bail!("the simulated camera delivered no frame");
        }
        clock.advance(0.001);
    }
    crate::lab::plot::write_png(&args.out, frame.width, frame.height, &frame.rgb)?;
    let tip = pose.position_world;
    if args.json {
        let c = &config.sim.camera;
        let objects = sim.objects(&Fisheye::new(c.width, c.height, c.fov_rad));
        let v = |p: nalgebra::Vector3<f64>| [p[0], p[1], p[2]];
        let out = serde_json::json!({
            "png": args.out.display().to_string(),
            "tip_m": v(tip),
            "axis": v(pose.axis_world()),
            "cup_m": v(pose.cup_world(reach)),
            "objects": objects,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "wrote {} ({}x{}); tip at ({:.3}, {:.3}, {:.3}) m in the room",
            args.out.display(),
            frame.width,
            frame.height,
            tip[0],
            tip[1],
            tip[2]
        );
    }
    Ok(())
}
