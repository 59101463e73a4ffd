//! `softarm sim rig`: the simulated robot as a device. A Modbus TCP server with the configured
//! register map (the rig's DAQ), and the tip camera as MJPEG over HTTP at `/video.mjpg` (an IP
//! camera). `softarm serve --backend modbus` pointed at it is the whole console over real
//! protocols, with nothing shared but the sockets.

use crate::vision::jpeg::JpegEncoder;
use anyhow::Context;
use axum::body::{Body, Bytes};
use axum::response::IntoResponse;
use softarm_hardware::model::RobotModel;
use softarm_hardware::rig::{Camera, Chamber, Frame, ValveCommand};
use softarm_hardware::sim::SimHandle;
use softarm_modbus::codec;
use softarm_modbus::map::{Channel, NamedChannel, Table};
use softarm_modbus::RigMap;
use std::collections::HashMap;
use std::future::{self, IntoFuture as _};
use std::io::Write as _;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use tokio_modbus::prelude::*;
use tokio_modbus::server::tcp::{accept_tcp_connection, Server};

/// The DAQ's register file with the simulator behind it.
#[derive(Debug)]
pub struct SimDevice {
    sim: SimHandle,
    map: RigMap,
    channels: Vec<NamedChannel>,
    /// Written output values and configuration registers, by (table, address).
    stored: Mutex<HashMap<(Table, u16), u16>>,
}

/// What a channel is to the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Sensor(Chamber),
    VacuumSensor,
    Output,
}

impl SimDevice {
    pub fn new(sim: SimHandle, map: RigMap) -> Self {
        let channels = map.channels();
        let mut stored = HashMap::new();
        // Configuration registers (the watchdog's) exist and read back what was written.
        for w in map.link.watchdog.iter().flat_map(|w| w.writes.iter()) {
            for a in 0..w.channel().width() {
                stored.insert((w.table, w.address + a), 0);
            }
        }
        for c in channels.iter().filter(|c| c.output) {
            for a in 0..c.channel.width() {
                stored.insert((c.channel.table, c.channel.address + a), 0);
            }
        }
        let device = Self {
            sim,
            map,
            channels,
            stored: Mutex::new(stored),
        };
        device.apply();
        device
    }

    fn role(&self, c: &NamedChannel) -> Role {
        if c.output {
            return Role::Output;
        }
        match Chamber::ALL
            .iter()
            .find(|ch| c.key == format!("rig.sensors.{}", ch.name()))
        {
            Some(ch) => Role::Sensor(*ch),
            None => Role::VacuumSensor,
        }
    }

    fn stored(&self) -> std::sync::MutexGuard<'_, HashMap<(Table, u16), u16>> {
        self.stored.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Reads `count` addresses of `table` from `start`; an address the map does not define is an
    /// IllegalDataAddress, as on a real device.
    pub fn read(&self, table: Table, start: u16, count: u16) -> Result<Vec<u16>, ExceptionCode> {
        if count == 0 || u32::from(start) + u32::from(count) > 65536 {
            return Err(ExceptionCode::IllegalDataAddress);
        }
        let order = self.map.link.word_order;
        let mut live: HashMap<u16, u16> = HashMap::new();
        let wants_inputs = self
            .channels
            .iter()
            .any(|c| !c.output && c.channel.table == table && overlaps(&c.channel, start, count));
        if wants_inputs {
            let (readings, holding) = {
                let mut w = self.sim.lock();
                (w.read_sensors(), w.scene.holding() && w.vacuum)
            };
            let supply_v = self.map.sensors.supply_v;
            for c in self.channels.iter().filter(|c| !c.output && c.channel.table == table) {
                let value = match self.role(c) {
                    Role::Sensor(ch) => {
                        let r = readings[ch.index()];
                        if r.pressure_pa.is_finite() {
                            softarm_hardware::sensor::volts(r.pressure_pa, supply_v)
                        } else {
                            f64::NAN
                        }
                    }
                    Role::VacuumSensor => {
                        if holding {
                            -60.0
                        } else {
                            0.0
                        }
                    }
                    Role::Output => continue,
                };
                for (i, w) in codec::encode(&c.channel, value, order).into_iter().enumerate() {
                    live.insert(c.channel.address + i as u16, w);
                }
            }
        }
        let stored = self.stored();
        (start..=start + (count - 1))
            .map(|a| {
                live.get(&a)
                    .or_else(|| stored.get(&(table, a)))
                    .copied()
                    .ok_or(ExceptionCode::IllegalDataAddress)
            })
            .collect()
    }

    /// Writes words (or bits, as 0/1) from `start`; only outputs and configuration registers
    /// are writable. The outputs then drive the simulated valves, supply and vacuum.
    pub fn write(&self, table: Table, start: u16, words: &[u16]) -> Result<(), ExceptionCode> {
        {
            let mut stored = self.stored();
            if words.is_empty()
                || (0..words.len())
                    .any(|i| u16::try_from(usize::from(start) + i).map_or(true, |a| !stored.contains_key(&(table, a))))
            {
                return Err(ExceptionCode::IllegalDataAddress);
            }
            for (i, w) in words.iter().enumerate() {
                stored.insert((table, start + i as u16), *w);
            }
        }
        self.apply();
        Ok(())
    }

    fn output_value(&self, c: &Channel, stored: &HashMap<(Table, u16), u16>) -> f64 {
        let words: Vec<u16> = (0..c.width())
            .map(|i| stored.get(&(c.table, c.address + i)).copied().unwrap_or(0))
            .collect();
        codec::decode(c, &words, self.map.link.word_order)
    }

    /// Drives the simulated rig from the output registers.
    fn apply(&self) {
        let stored = self.stored().clone();
        let valves: [ValveCommand; 4] = std::array::from_fn(|i| {
            let (inlet, exhaust) = self.map.valves.pair(Chamber::ALL[i]);
            ValveCommand {
                inlet: inlet.opening(self.output_value(&inlet.channel(), &stored)),
                exhaust: exhaust.opening(self.output_value(&exhaust.channel(), &stored)),
            }
        });
        let supply = self.map.supply.map(|s| self.output_value(&s.valve, &stored) >= 0.5);
        let vacuum = self.map.gripper.map(|g| self.output_value(&g.vacuum, &stored) >= 0.5);
        let mut w = self.sim.lock();
        w.set_valves(&valves);
        if let Some(open) = supply {
            w.set_supply(open);
        }
        if let Some(on) = vacuum {
            w.set_vacuum(on);
        }
    }
}

fn overlaps(c: &Channel, start: u16, count: u16) -> bool {
    let (a0, a1) = (u32::from(c.address), u32::from(c.address) + u32::from(c.width()));
    let (b0, b1) = (u32::from(start), u32::from(start) + u32::from(count));
    a0 < b1 && b0 < a1
}

/// One client connection's view of the device.
#[derive(Debug, Clone)]
struct Service(Arc<SimDevice>);

impl tokio_modbus::server::Service for Service {
    type Request = SlaveRequest<'static>;
    type Response = Response;
    type Exception = ExceptionCode;
    type Future = future::Ready<Result<Response, ExceptionCode>>;

    fn call(&self, req: Self::Request) -> Self::Future {
        let d = &self.0;
        let bits = |v: Vec<u16>| v.into_iter().map(|w| w != 0).collect::<Vec<bool>>();
        let res = match req.request {
            Request::ReadInputRegisters(a, n) => d.read(Table::Input, a, n).map(Response::ReadInputRegisters),
            Request::ReadHoldingRegisters(a, n) => d.read(Table::Holding, a, n).map(Response::ReadHoldingRegisters),
            Request::ReadCoils(a, n) => d.read(Table::Coil, a, n).map(|v| Response::ReadCoils(bits(v))),
            Request::ReadDiscreteInputs(a, n) => d
                .read(Table::Discrete, a, n)
                .map(|v| Response::ReadDiscreteInputs(bits(v))),
            Request::WriteSingleRegister(a, w) => d
                .write(Table::Holding, a, &[w])
                .map(|()| Response::WriteSingleRegister(a, w)),
            Request::WriteMultipleRegisters(a, words) => d
                .write(Table::Holding, a, &words)
                .map(|()| Response::WriteMultipleRegisters(a, words.len() as u16)),
            Request::WriteSingleCoil(a, on) => d
                .write(Table::Coil, a, &[u16::from(on)])
                .map(|()| Response::WriteSingleCoil(a, on)),
            Request::WriteMultipleCoils(a, coils) => {
                let words: Vec<u16> = coils.iter().map(|b| u16::from(*b)).collect();
                d.write(Table::Coil, a, &words)
                    .map(|()| Response::WriteMultipleCoils(a, coils.len() as u16))
            }
            _ => Err(ExceptionCode::IllegalFunction),
        };
        future::ready(res)
    }
}

/// Serves the device over Modbus TCP until the listener fails.
pub async fn serve_modbus(listener: tokio::net::TcpListener, device: Arc<SimDevice>) -> anyhow::Result<()> {
    let server = Server::new(listener);
    let new_service = move |_addr| Ok(Some(Service(device.clone())));
    let on_connected = |stream, addr| {
        let new_service = new_service.clone();
        async move { accept_tcp_connection(stream, addr, new_service) }
    };
    let on_error = |e| tracing::warn!("sim rig modbus: {e}");
    server
        .serve(&on_connected, on_error)
        .await
        .context("the Modbus server failed")?;
    Ok(())
}

const BOUNDARY: &str = "softarmframe";

/// The tip camera's newest JPEG, for the MJPEG stream.
type Latest = tokio::sync::watch::Receiver<Option<Bytes>>;

/// What the HTTP side serves: the stream, and the world's objects (the simulator's ground truth,
/// for a test to check what the console judged from the camera; no console reads it).
#[derive(Debug, Clone)]
struct Http {
    latest: Latest,
    sim: SimHandle,
    lens: softarm_hardware::sim::camera::Fisheye,
}

async fn objects(axum::extract::State(http): axum::extract::State<Http>) -> axum::Json<serde_json::Value> {
    let objects = tokio::task::spawn_blocking(move || http.sim.objects(&http.lens))
        .await
        .unwrap_or_default();
    axum::Json(serde_json::to_value(objects).unwrap_or_default())
}

async fn video(axum::extract::State(Http { latest, .. }): axum::extract::State<Http>) -> impl IntoResponse {
    let stream = futures_util::stream::unfold(latest, |mut rx| async move {
        rx.changed().await.ok()?;
        let jpeg = rx.borrow_and_update().clone()?;
        let mut part = format!(
            "--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\n\r\n",
            jpeg.len()
        )
        .into_bytes();
        part.extend_from_slice(&jpeg);
        part.extend_from_slice(b"\r\n");
        Some((Ok::<_, std::convert::Infallible>(Bytes::from(part)), rx))
    });
    (
        [
            (
                axum::http::header::CONTENT_TYPE,
                format!("multipart/x-mixed-replace; boundary={BOUNDARY}"),
            ),
            (axum::http::header::CACHE_CONTROL, "no-cache".to_string()),
        ],
        Body::from_stream(stream),
    )
}

/// Renders the tip camera at its rate and publishes each frame's JPEG until `stop`.
fn camera_thread(sim: SimHandle, tx: tokio::sync::watch::Sender<Option<Bytes>>, stop: Arc<AtomicBool>) {
    let mut camera = sim.camera();
    let mut frame = Frame::default();
    let mut encoder = JpegEncoder::new(85);
    while !stop.load(Ordering::Acquire) {
        if let Ok(true) = camera.grab(&mut frame) {
            if let Ok(jpeg) = encoder.encode(&frame) {
                tx.send_replace(Some(Bytes::from(jpeg)));
            }
            // What the simulated world did (a seal, a buckled backbone and its dropped load),
            // on stderr: the sim rig has no events route, and nothing else drains them.
            let events = sim.lock().take_events();
            for e in events {
                tracing::warn!("sim rig: at {:.3} s: {}", e.time_s, e.message);
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(3));
    }
}

/// A running sim rig: its Modbus server and camera stream, on a runtime of their own. Dropping
/// it stops both.
#[derive(Debug)]
pub struct SimRig {
    pub modbus: SocketAddr,
    /// `http://ADDR:PORT/video.mjpg`
    pub camera_url: String,
    runtime: Option<tokio::runtime::Runtime>,
    stop: Arc<AtomicBool>,
    camera: Option<std::thread::JoinHandle<()>>,
}

impl SimRig {
    /// Listens on `modbus` and `camera_http` (port 0: any free port).
    pub fn start(config: &crate::config::Config, modbus: SocketAddr, camera_http: SocketAddr) -> anyhow::Result<Self> {
        let rig = config
            .rig
            .as_ref()
            .context("rig: the sim rig needs a [rig] register map")?;
        let map = rig.map();
        map.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
        let model = RobotModel::new(&config.robot)?;
        let clock = Arc::new(crate::control::rt::MonotonicClock::new());
        let sim = SimHandle::new(&model, &config.sim, clock);
        let device = Arc::new(SimDevice::new(sim.clone(), map));
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .context("cannot start the async runtime")?;
        let modbus_listener = runtime
            .block_on(tokio::net::TcpListener::bind(modbus))
            .with_context(|| format!("--modbus {modbus}: cannot listen"))?;
        let http_listener = runtime
            .block_on(tokio::net::TcpListener::bind(camera_http))
            .with_context(|| format!("--camera-http {camera_http}: cannot listen"))?;
        let (m, h) = (modbus_listener.local_addr()?, http_listener.local_addr()?);
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = tokio::sync::watch::channel(None);
        let camera = {
            let (sim, stop) = (sim.clone(), stop.clone());
            std::thread::Builder::new()
                .name("sim-camera".into())
                .spawn(move || camera_thread(sim, tx, stop))?
        };
        let c = &config.sim.camera;
        let http = Http {
            latest: rx,
            sim,
            lens: softarm_hardware::sim::camera::Fisheye::new(c.width, c.height, c.fov_rad),
        };
        let app = axum::Router::new()
            .route("/video.mjpg", axum::routing::get(video))
            .route("/objects", axum::routing::get(objects))
            .with_state(http);
        runtime.spawn(async move {
            if let Err(e) = serve_modbus(modbus_listener, device).await {
                tracing::error!("sim rig: {e}");
            }
        });
        runtime.spawn(async move {
            if let Err(e) = axum::serve(http_listener, app).into_future().await {
                tracing::error!("sim rig camera: {e}");
            }
        });
        Ok(Self {
            modbus: m,
            camera_url: format!("http://{h}/video.mjpg"),
            runtime: Some(runtime),
            stop,
            camera: Some(camera),
        })
    }
}

impl Drop for SimRig {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(c) = self.camera.take() {
            let _ = c.join();
        }
        if let Some(r) = self.runtime.take() {
            r.shutdown_timeout(std::time::Duration::from_secs(1));
        }
    }
}

/// Runs the simulated rig until SIGINT or SIGTERM.
pub fn run(config: &crate::config::Config, modbus: SocketAddr, camera_http: SocketAddr) -> anyhow::Result<()> {
    let rig = SimRig::start(config, modbus, camera_http)?;
    let mut out = std::io::stdout();
    let _ = writeln!(
        out,
        "softarm sim rig: modbus tcp {}, camera {}",
        rig.modbus, rig.camera_url
    );
    let _ = out.flush();
    let signals = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    signals.block_on(crate::api::shutdown_signal());
    drop(rig);
    Ok(())
}
