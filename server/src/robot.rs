//! The composition root: picks a backend (the simulator in process, or the real rig over Modbus
//! with an OpenCV camera), and starts the threads around it: the 500 Hz control loop, the
//! camera, the servo, and the recorder. `serve` puts the API in front of it; benchmarks load it.

use crate::camera::CameraHandle;
use crate::capture::CaptureCamera;
use crate::control::identify::CurvesOrigin;
use crate::control::observer::curves::ObserverCurves;
use crate::control::{rt, ControlLoop, LoopHandle, Setpoints};
use crate::record::Recorder;
use crate::servo::service::{ServoContext, ServoHandle};
use crate::servo::session::ArmLimits;
use crate::simulator::Simulated;
use anyhow::{bail, Context};
use softarm_hardware::model::RobotModel;
use softarm_hardware::rig::{Camera, Clock, Gripper, Pneumatics};
use softarm_hardware::sim::SimHandle;
use softarm_modbus::{LinkMonitor, ModbusRig};
use std::io::Write as _;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;

/// Which robot the console drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The simulated robot, in this process.
    Sim,
    /// A DAQ over Modbus TCP or RTU, and a camera through OpenCV (`[rig]` in the config).
    Modbus,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Sim => "sim",
            Backend::Modbus => "modbus",
        }
    }
}

/// The running robot: the rig with its control, camera and servo threads, and the recorder.
#[derive(Debug)]
pub struct Robot {
    pub backend: Backend,
    pub model: RobotModel,
    pub shared: Arc<LoopHandle>,
    pub camera: Arc<CameraHandle>,
    pub servo: Arc<ServoHandle>,
    pub inputs: Option<crate::record::RecorderInputs>,
    /// The one event path: viewers, the recording and the log.
    pub events: crate::events::Events,
    /// The simulated world, with the sim backend.
    pub sim: Option<SimHandle>,
    /// What the simulator's routes reach, with the sim backend.
    pub simulated: Option<Arc<Simulated>>,
    /// The DAQ link's health, with the Modbus backend.
    pub link: Option<LinkMonitor>,
    /// Where the observer's curves came from at start.
    pub curves: CurvesOrigin,
    recorder: Option<Recorder>,
    control_thread: std::thread::JoinHandle<()>,
    camera_thread: std::thread::JoinHandle<()>,
    servo_thread: std::thread::JoinHandle<()>,
}

/// Where to record, if at all.
#[derive(Debug)]
pub struct Recording<'a> {
    pub dir: PathBuf,
    pub viewer: Option<&'a str>,
}

/// The loop, its observer started from `curves` if there are any.
fn with_curves<R: Pneumatics + Gripper>(
    curves: Option<&ObserverCurves>,
    mut control: ControlLoop<R>,
) -> anyhow::Result<ControlLoop<R>> {
    if let Some(c) = curves {
        control
            .start_observer_from(c)
            .map_err(|e| anyhow::anyhow!("control.observer_curves: {e}"))?;
    }
    Ok(control)
}

/// The curves the observer starts from: `control.observer_curves`, else on the sim backend
/// those identified at start (`control.observer_identify_at_start`), else none. A file that
/// cannot be used is an error naming the key; an identification that fails leaves none, and says
/// why.
fn observer_curves(
    config: &crate::config::Config,
    backend: Backend,
    model: &RobotModel,
) -> anyhow::Result<(Option<ObserverCurves>, CurvesOrigin)> {
    if let Some(path) = &config.control.observer_curves {
        let curves = ObserverCurves::read(path)
            .and_then(|c| c.observers(&config.control, model.max_pa()).map(|_| c))
            .map_err(|e| anyhow::anyhow!("control.observer_curves: {e}"))?;
        let origin = CurvesOrigin::Loaded {
            path: path.display().to_string(),
        };
        return Ok((Some(curves), origin));
    }
    let why = match backend {
        Backend::Modbus => {
            "no control.observer_curves (softarm doctor --backend modbus --identify-observer FILE writes them)"
        }
        Backend::Sim if !config.control.observer_identify_at_start => "control.observer_identify_at_start is off",
        Backend::Sim => {
            let dir = crate::config::data_dir(&config.server);
            match crate::simulator::observer_curves_at_start(config, &dir) {
                Ok((curves, origin)) => {
                    tracing::info!("observer curves: {origin:?}");
                    return Ok((Some(curves), origin));
                }
                Err(e) => {
                    tracing::warn!("identifying the observer at start failed: {e}");
                    return Ok((
                        None,
                        CurvesOrigin::Missing {
                            why: format!("identifying them at start failed: {e}"),
                        },
                    ));
                }
            }
        }
    };
    Ok((None, CurvesOrigin::Missing { why: why.to_string() }))
}

/// Runs the control loop on its own OS thread, with real-time scheduling where permitted.
fn spawn_control<R: Pneumatics + Gripper + Send + 'static>(
    control: ControlLoop<R>,
    priority: i32,
    lock: bool,
) -> anyhow::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("control".into())
        .spawn(move || {
            let report = rt::setup_current_thread(priority, lock);
            tracing::info!("{}", report.describe());
            control.run();
        })
        .context("cannot start the control thread")
}

fn spawn_camera<C: Camera + Send + 'static>(
    camera: C,
    beside_grab: impl FnMut(&C, bool) + Send + 'static,
    shared: Arc<CameraHandle>,
    inputs: Option<crate::record::RecorderInputs>,
) -> anyhow::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new()
        .name("camera".into())
        .spawn(move || crate::camera::run(camera, beside_grab, &shared, inputs))
        .context("cannot start the camera thread")
}

impl Robot {
    /// Starts the robot on `backend`. `calibration` skips the calibration at start. With the
    /// Modbus backend the rig is reached, and its outputs made safe, before anything else
    /// starts: an unreachable or refusing device is an error, and nothing is left running.
    pub fn start(
        config: &crate::config::Config,
        backend: Backend,
        recording: Option<Recording<'_>>,
        calibration: Option<crate::servo::calibrate::Calibration>,
    ) -> anyhow::Result<Self> {
        let model = RobotModel::new(&config.robot)?;
        let params = model.params_at(model.nominal_backbone_pa())?;
        let clock = Arc::new(rt::MonotonicClock::new());
        let shared = LoopHandle::new(config.control.sample_queue);
        let (priority, lock) = (config.control.realtime_priority, config.control.lock_memory);
        // The observer's identified curves, checked before the rig is touched.
        let (curves, curves_origin) = observer_curves(config, backend, &model)?;

        // The rig first: with real hardware, its safe outputs come before anything else.
        enum Rig {
            Sim(SimHandle),
            Modbus(ModbusRig, CaptureCamera),
        }
        let rig = match backend {
            Backend::Sim => Rig::Sim(SimHandle::new(&model, &config.sim, clock.clone())),
            Backend::Modbus => {
                let Some(rig) = &config.rig else {
                    bail!("rig: --backend modbus needs a [rig] table in the config (see config/hardware.toml)");
                };
                let modbus = ModbusRig::start(rig.map(), clock.clone() as Arc<dyn Clock>)?;
                let camera = CaptureCamera::start(rig.camera.clone(), clock.clone() as Arc<dyn Clock>)?;
                Rig::Modbus(modbus, camera)
            }
        };

        if config.server.inflate_backbone_at_start {
            shared.setpoints.set(Setpoints {
                backbone_pa: model.nominal_backbone_pa(),
                spam_pa: [0.0; 3],
            });
        }
        let (recorder, inputs) = match recording {
            Some(r) => {
                let retention = crate::record::Retention {
                    keep_bytes: (config.server.recordings_keep_gb * 1e9) as u64,
                    min_free_bytes: (config.server.recordings_min_free_mb * 1e6) as u64,
                };
                let video = crate::record::video::VideoSettings {
                    codec: config.server.recording_video,
                    kbps: config.server.recording_video_kbps,
                };
                let options = crate::record::RecordOptions {
                    retention,
                    video,
                    sync: true,
                };
                let (rec, inputs) = Recorder::start(
                    &r.dir,
                    r.viewer,
                    shared.clone(),
                    params.spam_offset_m,
                    params.spam_angles_rad,
                    options,
                )?;
                let _ = writeln!(std::io::stdout(), "recording to {}", rec.path.display());
                (Some(rec), Some(inputs))
            }
            None => {
                shared.stop_recording();
                (None, None)
            }
        };

        let clock_dyn = clock.clone() as Arc<dyn Clock>;
        let (control_thread, camera_thread, camera_shared, sim, simulated, link, principal_px) = match rig {
            Rig::Sim(sim) => {
                let control = with_curves(
                    curves.as_ref(),
                    ControlLoop::for_model(sim.clone(), clock_dyn, config.control.clone(), shared.clone(), &model)?,
                )?;
                let control_thread = spawn_control(control, priority, lock)?;
                let camera = sim.camera();
                let (width, height) = camera.size();
                let camera_shared = CameraHandle::new(width, height, clock.as_ref());
                let simulated = Simulated::new(sim.clone());
                let side = simulated.clone();
                let camera_thread = spawn_camera(
                    camera,
                    move |camera, grabbed| side.beside_grab(camera, grabbed),
                    camera_shared.clone(),
                    inputs.clone(),
                )?;
                (
                    control_thread,
                    camera_thread,
                    camera_shared,
                    Some(sim),
                    Some(simulated),
                    None,
                    None,
                )
            }
            Rig::Modbus(modbus, camera) => {
                let rig_cfg = config.rig.as_ref().context("rig: missing")?;
                let link = modbus.monitor();
                let control = with_curves(
                    curves.as_ref(),
                    ControlLoop::for_model(modbus, clock_dyn, config.control.clone(), shared.clone(), &model)?,
                )?
                .with_link_limits(rig_cfg.link_limits());
                let control_thread = spawn_control(control, priority, lock)?;
                let (width, height) = camera.size();
                let camera_shared = CameraHandle::new(width, height, clock.as_ref());
                let principal = rig_cfg.camera.principal_point_px();
                let camera_thread = spawn_camera(camera, |_, _| {}, camera_shared.clone(), inputs.clone())?;
                (
                    control_thread,
                    camera_thread,
                    camera_shared,
                    None,
                    None,
                    Some(link),
                    Some(principal),
                )
            }
        };

        let servo = ServoHandle::new();
        let events = crate::events::Events::new(tokio::sync::broadcast::channel(64).0, inputs.clone(), shared.clone());
        let servo_thread = crate::servo::service::spawn(ServoContext {
            servo: servo.clone(),
            control: shared.clone(),
            camera: camera_shared.clone(),
            cfg: config.servo.clone(),
            kind: config.servo.tracker,
            arm: ArmLimits {
                max_spam_pa: model.max_spam_pa(),
                deadband_pa: config.control.deadband_pa,
                pressure_loop: crate::servo::plan::PressureLoop::of(&config.control),
                // The paper's model at the nominal backbone pressure, to schedule J with the pressures.
                model: model.params_at(model.nominal_backbone_pa()).ok(),
                principal_px,
            },
            recorder: inputs.clone(),
            events: Some(events.clone()),
            calibrate_at_start: config.servo.calibrate_at_start && calibration.is_none(),
            calibration,
        })?;
        Ok(Self {
            backend,
            model,
            shared,
            camera: camera_shared,
            servo,
            inputs,
            events,
            sim,
            simulated,
            link,
            curves: curves_origin,
            recorder,
            control_thread,
            camera_thread,
            servo_thread,
        })
    }

    /// Stops in order: the servo, the loop (it vents on its way out, and a real rig writes its
    /// safe outputs), the camera, and last the recorder, which flushes the file.
    pub fn stop(self) -> anyhow::Result<()> {
        self.servo.stop.store(true, Ordering::Release);
        let _ = self.servo_thread.join();
        self.shared.request_stop();
        let loop_ok = self.control_thread.join().is_ok();
        self.camera.stop.store(true, Ordering::Release);
        let _ = self.camera_thread.join();
        if let Some(r) = self.recorder {
            r.finish()?;
        }
        if !loop_ok {
            bail!("the control thread panicked (the chambers were vented)");
        }
        Ok(())
    }
}
