//! `softarm serve`: loads the config, starts the robot (simulated by default), the 500 Hz
//! control thread, the camera thread, the servo thread, the recorder and the HTTP API; on SIGINT
//! or SIGTERM it stops them in order: API, servo, loop (vents), camera, recorder (flushes the file).

use super::{Backend, ServeArgs};
use crate::api::{AppState, ServeOptions};
use crate::camera::CameraShared;
use crate::control::{rt, ControlLoop, Setpoints, Shared, Source};
use crate::servo::service::{ServoContext, ServoShared};
use crate::record::Recorder;
use anyhow::{bail, Context};
use softarm_hardware::model::RobotModel;
use softarm_hardware::rig::{Camera, Clock};
use softarm_hardware::sim::SimHandle;
use std::io::Write as _;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;

/// The API token: SOFTARM_TOKEN, else `server.token`, else a fresh random one.
fn token(configured: Option<&str>) -> String {
    let from_env = std::env::var("SOFTARM_TOKEN").ok().filter(|t| !t.trim().is_empty());
    from_env.or_else(|| configured.filter(|t| !t.trim().is_empty()).map(str::to_string)).unwrap_or_else(|| {
        use rand::Rng;
        let bytes: [u8; 16] = rand::rng().random();
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    })
}

/// The running robot: the simulated rig with its control, camera and servo threads, and the
/// recorder. `serve` puts the API in front of it; `bench servo` and `bench viewers` load it.
#[derive(Debug)]
pub struct Robot {
    pub model: RobotModel,
    pub shared: Arc<Shared>,
    pub camera: Arc<CameraShared>,
    pub servo: Arc<ServoShared>,
    pub inputs: Option<crate::record::RecorderInputs>,
    /// Events for websocket viewers (JSON text).
    pub events: tokio::sync::broadcast::Sender<String>,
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

impl Robot {
    /// Starts the simulated robot. `jacobian` skips the calibration at start.
    pub fn start(config: &crate::config::Config, recording: Option<Recording<'_>>, jacobian: Option<crate::servo::ImageJacobian>) -> anyhow::Result<Self> {
        let model = RobotModel::new(&config.robot)?;
        let params = model.params_at(model.nominal_backbone_pa())?;
        let clock = Arc::new(rt::MonotonicClock::new());
        let sim = SimHandle::new(&model, &config.sim, clock.clone());
        let shared = Shared::new(config.control.sample_queue);
        if config.server.inflate_backbone_at_start {
            shared.setpoints.store((Setpoints { backbone_pa: model.nominal_backbone_pa(), spam_pa: [0.0; 3] }, Source::Manual));
        }
        let (recorder, inputs) = match recording {
            Some(r) => {
                let (rec, inputs) = Recorder::start(&r.dir, r.viewer, shared.clone(), params.spam_offset_m, params.spam_angles_rad)?;
                let _ = writeln!(std::io::stdout(), "recording to {}", rec.path.display());
                (Some(rec), Some(inputs))
            }
            None => {
                shared.recording.store(false, Ordering::Relaxed);
                (None, None)
            }
        };

        let max_pa = [model.max_backbone_pa(), model.max_spam_pa(), model.max_spam_pa(), model.max_spam_pa()];
        let control = ControlLoop::new(sim.clone(), clock.clone() as Arc<dyn Clock>, config.control.clone(), shared.clone(), params, max_pa);
        let (priority, lock) = (config.control.realtime_priority, config.control.lock_memory);
        let control_thread = std::thread::Builder::new()
            .name("control".into())
            .spawn(move || {
                let report = rt::setup_current_thread(priority, lock);
                tracing::info!("{}", report.describe());
                control.run();
            })
            .context("cannot start the control thread")?;

        let camera = sim.camera();
        let (width, height) = camera.size();
        let camera_shared = CameraShared::new(width, height);
        let camera_thread = {
            let (shared, inputs, sim) = (camera_shared.clone(), inputs.clone(), sim.clone());
            std::thread::Builder::new().name("camera".into()).spawn(move || crate::camera::run(camera, &sim, &shared, inputs)).context("cannot start the camera thread")?
        };

        let servo = ServoShared::new();
        let (events, _) = tokio::sync::broadcast::channel(64);
        let servo_thread = crate::servo::service::spawn(ServoContext {
            servo: servo.clone(),
            control: shared.clone(),
            camera: camera_shared.clone(),
            cfg: config.servo.clone(),
            kind: config.servo.tracker,
            max_spam_pa: model.max_spam_pa(),
            deadband_pa: config.control.deadband_pa,
            recorder: inputs.clone(),
            events: Some(events.clone()),
            calibrate_at_start: config.servo.calibrate_at_start && jacobian.is_none(),
            jacobian,
            arm: model.params_at(model.nominal_backbone_pa()).ok(),
        })?;
        Ok(Self { model, shared, camera: camera_shared, servo, inputs, events, recorder, control_thread, camera_thread, servo_thread })
    }

    /// Stops in order: the servo, the loop (it vents on its way out), the camera, and last the
    /// recorder, which flushes the file.
    pub fn stop(self) -> anyhow::Result<()> {
        self.servo.stop.store(true, Ordering::Release);
        let _ = self.servo_thread.join();
        self.shared.stop.store(true, Ordering::Release);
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

pub fn run(config_files: &[PathBuf], args: ServeArgs) -> anyhow::Result<()> {
    let config = crate::config::load(config_files)?;
    if args.backend == Backend::Modbus {
        bail!("the modbus backend is not built yet; run with --backend sim");
    }
    let addr = match args.bind {
        Some(addr) => addr,
        None => config.server.bind_addr()?,
    };
    let recording = (!args.no_record).then(|| Recording { dir: args.record.clone().unwrap_or_else(|| PathBuf::from("recordings")), viewer: args.viewer.as_deref() });
    let robot = Robot::start(&config, recording, None)?;
    let options = ServeOptions { addr, token: token(config.server.token.as_deref()), web_dir: config.server.web_dir.clone(), backend: "sim" };
    let app = AppState {
        shared: robot.shared.clone(),
        recorder: robot.inputs.clone(),
        token: options.token.clone().into(),
        backend: "sim",
        simulated: true,
        max_backbone_pa: robot.model.max_backbone_pa(),
        max_spam_pa: robot.model.max_spam_pa(),
        camera: robot.camera.clone(),
        servo: robot.servo.clone(),
        clients: Arc::default(),
        events: robot.events.clone(),
        video_latency_us: Arc::default(),
        servo_calibration_step_pa: config.servo.calibration_step_pa,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("cannot start the async runtime")?;
    let served = runtime.block_on(crate::api::serve(options, app));
    robot.stop()?;
    served?;
    let _ = writeln!(std::io::stdout(), "softarm: stopped; chambers vented");
    Ok(())
}
