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

pub fn run(config_files: &[PathBuf], args: ServeArgs) -> anyhow::Result<()> {
    let config = crate::config::load(config_files)?;
    if args.backend == Backend::Modbus {
        bail!("the modbus backend is not built yet; run with --backend sim");
    }
    let addr = match args.bind {
        Some(addr) => addr,
        None => config.server.bind_addr()?,
    };
    let model = RobotModel::new(&config.robot)?;
    let params = model.params_at(model.nominal_backbone_pa())?;
    let clock = Arc::new(rt::MonotonicClock::new());
    let sim = SimHandle::new(&model, &config.sim, clock.clone());
    let shared = Shared::new(config.control.sample_queue);
    if config.server.inflate_backbone_at_start {
        shared.setpoints.store((Setpoints { backbone_pa: model.nominal_backbone_pa(), spam_pa: [0.0; 3] }, Source::Manual));
    }

    let recorder = if args.no_record {
        None
    } else {
        let dir = args.record.clone().unwrap_or_else(|| PathBuf::from("recordings"));
        Some(Recorder::start(&dir, args.viewer.as_deref(), shared.clone(), params.spam_offset_m, params.spam_angles_rad)?)
    };
    let (recorder, inputs) = match recorder {
        Some((r, i)) => {
            let _ = writeln!(std::io::stdout(), "recording to {}", r.path.display());
            (Some(r), Some(i))
        }
        None => (None, None),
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
    let camera_handle = {
        let (shared, inputs, sim) = (camera_shared.clone(), inputs.clone(), sim.clone());
        std::thread::Builder::new().name("camera".into()).spawn(move || crate::camera::run(camera, &sim, &shared, inputs)).context("cannot start the camera thread")?
    };

    let servo = ServoShared::new();
    let servo_handle = crate::servo::service::spawn(ServoContext {
        servo: servo.clone(),
        control: shared.clone(),
        camera: camera_shared.clone(),
        cfg: config.servo.clone(),
        kind: config.servo.tracker,
        max_spam_pa: model.max_spam_pa(),
        deadband_pa: config.control.deadband_pa,
        recorder: inputs.clone(),
        calibrate_at_start: config.servo.calibrate_at_start,
    })?;

    let options = ServeOptions { addr, token: token(config.server.token.as_deref()), web_dir: config.server.web_dir.clone(), backend: "sim" };
    let app = AppState {
        shared: shared.clone(),
        recorder: inputs,
        token: options.token.clone().into(),
        backend: "sim",
        simulated: true,
        max_backbone_pa: model.max_backbone_pa(),
        max_spam_pa: model.max_spam_pa(),
        camera: camera_shared.clone(),
        servo: servo.clone(),
    };
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("cannot start the async runtime")?;
    let served = runtime.block_on(crate::api::serve(options, app));

    // Stop in order: the servo, the loop (it vents on its way out), the camera, and last the
    // recorder, which flushes the file.
    servo.stop.store(true, Ordering::Release);
    let _ = servo_handle.join();
    shared.stop.store(true, Ordering::Release);
    let loop_ok = control_thread.join().is_ok();
    camera_shared.stop.store(true, Ordering::Release);
    let _ = camera_handle.join();
    if let Some(r) = recorder {
        r.finish()?;
    }
    if !loop_ok {
        bail!("the control thread panicked (the chambers were vented)");
    }
    served?;
    let _ = writeln!(std::io::stdout(), "softarm: stopped; chambers vented");
    Ok(())
}
