//! The link: one I/O thread owns the Modbus connection and polls it as fast as it answers. The
//! control loop never waits on it: it reads the newest snapshot (with its time) and leaves its
//! newest commands in a cell, through [`ModbusRig`].

use crate::codec::{self, Block};
use crate::map::{Channel, Parity, RigMap, Table, Transport};
use softarm_hardware::rig::{Chamber, Clock, Gripper, Pneumatics, PressureReading, RigError, ValveCommand};
use softarm_hardware::seqlock::SeqLock;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio_modbus::client::Context;
use tokio_modbus::prelude::*;

mod transact;
use transact::{connect, read, write, TxError};

/// The newest readings from the device.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    pub pressures: [PressureReading; 4],
    /// The vacuum sensor, kPa, where the map has one.
    pub vacuum_kpa: Option<f64>,
}

/// What the console wants on the outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outputs {
    pub valves: [ValveCommand; 4],
    pub supply_open: bool,
    pub vacuum: bool,
}

impl Outputs {
    /// Inlets closed, exhausts open, the supply closed, the vacuum off.
    pub const SAFE: Outputs = Outputs {
        valves: [ValveCommand::VENT; 4],
        supply_open: false,
        vacuum: false,
    };
}

/// The link's health and speed, for diagnostics and `softarm bench modbus`.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct LinkStatus {
    pub connected: bool,
    /// Complete poll cycles (read the sensors, write the valves) per second, recently.
    pub io_hz: f64,
    pub round_trip_ms_p50: f64,
    pub round_trip_ms_p99: f64,
    pub transactions: u64,
    pub errors: u64,
    pub last_error: Option<String>,
}

/// Shared between the I/O thread, the rig handle and the diagnostics.
#[derive(Debug)]
struct LinkShared {
    snapshot: SeqLock<Option<Snapshot>>,
    outputs: SeqLock<Outputs>,
    stop: AtomicBool,
    connected: AtomicBool,
    transactions: AtomicU64,
    errors: AtomicU64,
    timing: Mutex<Timing>,
    last_error: Mutex<Option<String>>,
}

/// Recent round trips and cycle ends.
#[derive(Debug, Default)]
struct Timing {
    round_trips_ms: VecDeque<f64>,
    cycle_ends: VecDeque<Instant>,
}

const TIMING_WINDOW: usize = 2048;

impl LinkShared {
    fn error(&self, message: String) {
        self.errors.fetch_add(1, Ordering::Relaxed);
        let mut last = self
            .last_error
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if last.as_deref() != Some(message.as_str()) {
            tracing::warn!("modbus: {message}");
        }
        *last = Some(message);
    }

    fn round_trip(&self, ms: f64) {
        self.transactions.fetch_add(1, Ordering::Relaxed);
        let mut t = self.timing.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if t.round_trips_ms.len() == TIMING_WINDOW {
            t.round_trips_ms.pop_front();
        }
        t.round_trips_ms.push_back(ms);
    }

    fn cycle_done(&self) {
        let mut t = self.timing.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if t.cycle_ends.len() == 256 {
            t.cycle_ends.pop_front();
        }
        t.cycle_ends.push_back(Instant::now());
    }

    fn status(&self) -> LinkStatus {
        let t = self.timing.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let mut rt: Vec<f64> = t.round_trips_ms.iter().copied().collect();
        rt.sort_by(f64::total_cmp);
        let pct = |q: f64| {
            if rt.is_empty() {
                0.0
            } else {
                rt[((rt.len() - 1) as f64 * q).round() as usize]
            }
        };
        // The rate over the recent cycles, and zero once they stop coming.
        let io_hz = match (t.cycle_ends.front(), t.cycle_ends.back()) {
            (Some(a), Some(b)) if t.cycle_ends.len() > 1 && b.elapsed() < Duration::from_millis(500) => {
                (t.cycle_ends.len() - 1) as f64 / b.duration_since(*a).as_secs_f64().max(1e-9)
            }
            _ => 0.0,
        };
        LinkStatus {
            connected: self.connected.load(Ordering::Relaxed),
            io_hz,
            round_trip_ms_p50: pct(0.5),
            round_trip_ms_p99: pct(0.99),
            transactions: self.transactions.load(Ordering::Relaxed),
            errors: self.errors.load(Ordering::Relaxed),
            last_error: self
                .last_error
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .clone(),
        }
    }
}

/// A start-up failure: one line, naming the config key at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {reason}")]
pub struct LinkError {
    pub key: String,
    pub reason: String,
}

/// Reads the link's health from anywhere (cheap to clone).
#[derive(Debug, Clone)]
pub struct LinkMonitor(Arc<LinkShared>);

impl LinkMonitor {
    /// Health and speed; sorts the recent round trips, so not for every state message.
    pub fn status(&self) -> LinkStatus {
        self.0.status()
    }

    /// The last error alone, cheaply.
    pub fn last_error(&self) -> Option<String> {
        self.0
            .last_error
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }
}

/// The rig over Modbus: the control loop's [`Pneumatics`] and [`Gripper`]. Dropping it stops
/// the I/O thread, which writes the safe outputs on its way out.
#[derive(Debug)]
pub struct ModbusRig {
    shared: Arc<LinkShared>,
    thread: Option<std::thread::JoinHandle<()>>,
    holding_below_kpa: f64,
}

impl ModbusRig {
    /// Connects, arms the device's watchdog, writes the safe outputs, and only then returns;
    /// the I/O thread then polls on its own. Fails (with the key named) when the device cannot
    /// be reached or refuses the safe outputs: the rig is never half started.
    pub fn start(map: RigMap, clock: Arc<dyn Clock>) -> Result<Self, LinkError> {
        map.validate().map_err(|e| LinkError {
            key: e.key,
            reason: e.reason,
        })?;
        let shared = Arc::new(LinkShared {
            snapshot: SeqLock::new(None),
            outputs: SeqLock::new(Outputs::SAFE),
            stop: AtomicBool::new(false),
            connected: AtomicBool::new(false),
            transactions: AtomicU64::new(0),
            errors: AtomicU64::new(0),
            timing: Mutex::new(Timing::default()),
            last_error: Mutex::new(None),
        });
        let holding_below_kpa = map.gripper.as_ref().map_or(-20.0, |g| g.holding_below_kpa);
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("modbus-io".into())
                .spawn(move || io_thread(map, clock, shared, ready_tx))
                .map_err(|e| LinkError {
                    key: "rig.modbus".into(),
                    reason: format!("cannot start the I/O thread: {e}"),
                })?
        };
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(Self {
                shared,
                thread: Some(thread),
                holding_below_kpa,
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(_) => {
                let _ = thread.join();
                Err(LinkError {
                    key: "rig.modbus".into(),
                    reason: "the I/O thread died while starting".into(),
                })
            }
        }
    }

    pub fn monitor(&self) -> LinkMonitor {
        LinkMonitor(self.shared.clone())
    }

    /// The newest snapshot, if any reading ever arrived.
    pub fn snapshot(&self) -> Option<Snapshot> {
        self.shared.snapshot.load()
    }

    fn set(&self, f: impl Fn(&mut Outputs)) {
        let mut o = self.shared.outputs.load();
        f(&mut o);
        self.shared.outputs.store(o);
    }
}

impl Drop for ModbusRig {
    fn drop(&mut self) {
        self.shared.outputs.store(Outputs::SAFE);
        self.shared.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Pneumatics for ModbusRig {
    /// The newest readings, stamped with when they were taken: the loop judges their age.
    fn read_pressures(&mut self) -> Result<[PressureReading; 4], RigError> {
        match self.shared.snapshot.load() {
            Some(s) => Ok(s.pressures),
            None => Err(RigError::Disconnected("no reading from the DAQ yet".into())),
        }
    }

    fn write_valves(&mut self, commands: &[ValveCommand; 4]) -> Result<(), RigError> {
        let c = commands.map(ValveCommand::clamped);
        self.set(|o| o.valves = c);
        Ok(())
    }

    fn set_supply(&mut self, open: bool) -> Result<(), RigError> {
        self.set(|o| o.supply_open = open);
        Ok(())
    }
}

impl Gripper for ModbusRig {
    fn set_vacuum(&mut self, on: bool) -> Result<(), RigError> {
        self.set(|o| o.vacuum = on);
        Ok(())
    }

    fn holding(&self) -> Option<bool> {
        let threshold = self.holding_below_kpa;
        self.shared
            .snapshot
            .load()
            .and_then(|s| s.vacuum_kpa)
            .map(|kpa| kpa <= threshold)
    }
}

/// The plan of the I/O cycle, made once from the map.
#[derive(Debug)]
struct Plan {
    map: RigMap,
    /// Sensor channels (backbone, spam1..3, then the vacuum sensor if any).
    inputs: Vec<Channel>,
    input_blocks: Vec<Block>,
    /// Blocks of the valve channels, whose members index (chamber, inlet/exhaust) order: 2 i is
    /// the inlet, 2 i + 1 the exhaust.
    valve_blocks: Vec<Block>,
    timeout: Duration,
}

impl Plan {
    fn new(map: RigMap) -> Self {
        let mut inputs: Vec<Channel> = Chamber::ALL.iter().map(|c| *map.sensors.channel(*c)).collect();
        if let Some(v) = map.gripper.as_ref().and_then(|g| g.vacuum_sensor) {
            inputs.push(v);
        }
        let valves: Vec<Channel> = Chamber::ALL
            .iter()
            .flat_map(|c| {
                let (i, e) = map.valves.pair(*c);
                [i.channel(), e.channel()]
            })
            .collect();
        Self {
            input_blocks: codec::plan(&inputs),
            valve_blocks: codec::plan(&valves),
            inputs,
            timeout: Duration::from_millis(map.link.timeout_ms),
            map,
        }
    }

    /// The raw words of every valve channel for these outputs.
    fn valve_words(&self, outputs: &Outputs) -> Vec<Vec<u16>> {
        let order = self.map.link.word_order;
        Chamber::ALL
            .iter()
            .flat_map(|c| {
                let (i, e) = self.map.valves.pair(*c);
                let cmd = outputs.valves[c.index()];
                [
                    codec::encode(&i.channel(), i.volts(cmd.inlet), order),
                    codec::encode(&e.channel(), e.volts(cmd.exhaust), order),
                ]
            })
            .collect()
    }
}

/// The I/O state between cycles: what was last written to the binary outputs, and when.
#[derive(Debug, Default)]
struct Written {
    supply: Option<bool>,
    vacuum: Option<bool>,
    at: Option<Instant>,
}

/// Writes every output, in one transaction per block of adjacent valve registers; the binary
/// outputs when they change (and every half second, in case the device lost them).
async fn write_outputs(
    ctx: &mut Context,
    plan: &Plan,
    outputs: &Outputs,
    written: &mut Written,
    shared: &LinkShared,
) -> Result<(), TxError> {
    let words = plan.valve_words(outputs);
    for block in &plan.valve_blocks {
        let data: Vec<u16> = block.members.iter().flat_map(|&m| words[m].iter().copied()).collect();
        write(ctx, block.table, block.start, &data, plan, shared).await?;
    }
    let refresh = written.at.is_none_or(|t| t.elapsed() > Duration::from_millis(500));
    let order = plan.map.link.word_order;
    if let Some(s) = &plan.map.supply {
        if refresh || written.supply != Some(outputs.supply_open) {
            let w = codec::encode(&s.valve, f64::from(u8::from(outputs.supply_open)), order);
            write(ctx, s.valve.table, s.valve.address, &w, plan, shared).await?;
            written.supply = Some(outputs.supply_open);
        }
    }
    if let Some(g) = &plan.map.gripper {
        if refresh || written.vacuum != Some(outputs.vacuum) {
            let w = codec::encode(&g.vacuum, f64::from(u8::from(outputs.vacuum)), order);
            write(ctx, g.vacuum.table, g.vacuum.address, &w, plan, shared).await?;
            written.vacuum = Some(outputs.vacuum);
        }
    }
    if refresh {
        written.at = Some(Instant::now());
    }
    Ok(())
}

/// Reads every sensor; returns the snapshot, stamped on the loop's clock.
async fn read_inputs(
    ctx: &mut Context,
    plan: &Plan,
    clock: &dyn Clock,
    shared: &LinkShared,
) -> Result<Snapshot, TxError> {
    let order = plan.map.link.word_order;
    let mut values = vec![f64::NAN; plan.inputs.len()];
    // Stamped halfway through the exchange: the device sampled somewhere between the request
    // and its answer, and a late answer alone must not look like a later sample.
    let asked_s = clock.now_s();
    for block in &plan.input_blocks {
        let words = read(ctx, block, plan, shared).await?;
        let mut at = 0usize;
        for &m in &block.members {
            let c = &plan.inputs[m];
            let w = usize::from(c.width());
            values[m] = codec::decode(c, &words[at..at + w], order);
            at += w;
        }
    }
    let time_s = 0.5 * (asked_s + clock.now_s());
    let supply_v = plan.map.sensors.supply_v;
    let pressures = std::array::from_fn(|i| {
        let volts = values[i];
        PressureReading {
            pressure_pa: softarm_hardware::sensor::pascals(volts, supply_v),
            valid: softarm_hardware::sensor::valid(volts, supply_v),
            time_s,
        }
    });
    Ok(Snapshot {
        pressures,
        vacuum_kpa: values.get(4).copied(),
    })
}

async fn configure(ctx: &mut Context, plan: &Plan, shared: &LinkShared) -> Result<(), TxError> {
    if let Some(w) = &plan.map.link.watchdog {
        for write_cfg in &w.writes {
            let c = write_cfg.channel();
            let words = codec::encode(&c, write_cfg.value, plan.map.link.word_order);
            write(ctx, c.table, c.address, &words, plan, shared).await?;
        }
    }
    Ok(())
}

/// How many times the start tries the device before it fails for a late answer.
const START_TRIES: usize = 5;

fn io_thread(
    map: RigMap,
    clock: Arc<dyn Clock>,
    shared: Arc<LinkShared>,
    ready: std::sync::mpsc::Sender<Result<(), LinkError>>,
) {
    let runtime = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
        Ok(r) => r,
        Err(e) => {
            let _ = ready.send(Err(LinkError {
                key: "rig.modbus".into(),
                reason: format!("cannot start the I/O runtime: {e}"),
            }));
            return;
        }
    };
    let plan = Plan::new(map);
    runtime.block_on(async move {
        let key = match plan.map.link.transport {
            Transport::Tcp => "rig.modbus.address",
            Transport::Rtu => "rig.modbus.device",
        };
        // Before anything else: the device's watchdog, then the safe outputs, then a first
        // reading. A device that answers one of them late (a busy host, a lost packet) is tried
        // again on a fresh connection, up to START_TRIES times; one that cannot be reached, or
        // refuses (an exception), fails the start at once.
        let mut written;
        let mut tries = 0;
        let ctx = loop {
            tries += 1;
            let mut ctx = match connect(&plan.map).await {
                Ok(c) => c,
                Err(e) => {
                    let _ = ready.send(Err(LinkError {
                        key: key.into(),
                        reason: e.to_string(),
                    }));
                    return;
                }
            };
            written = Written::default();
            let started = async {
                configure(&mut ctx, &plan, &shared)
                    .await
                    .map_err(|e| ("rig.modbus.watchdog", String::new(), e))?;
                write_outputs(&mut ctx, &plan, &Outputs::SAFE, &mut written, &shared)
                    .await
                    .map_err(|e| ("rig.valves", "cannot write the safe outputs: ".to_string(), e))?;
                read_inputs(&mut ctx, &plan, clock.as_ref(), &shared)
                    .await
                    .map_err(|e| ("rig.sensors", "cannot read the sensors: ".to_string(), e))
            }
            .await;
            let (step, prefix, e) = match started {
                Ok(s) => {
                    shared.snapshot.store(Some(s));
                    break ctx;
                }
                Err(failed) => failed,
            };
            let (late, reason) = match e {
                TxError::Link(r) => (true, r),
                TxError::Exception(r) => (false, r),
            };
            if late && tries < START_TRIES {
                tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                continue;
            }
            if step == "rig.sensors" {
                let _ = write_outputs(&mut ctx, &plan, &Outputs::SAFE, &mut written, &shared).await;
            }
            let _ = ready.send(Err(LinkError {
                key: step.into(),
                reason: format!("{prefix}{reason}"),
            }));
            return;
        };
        shared.connected.store(true, Ordering::Relaxed);
        let _ = ready.send(Ok(()));
        let mut link = Some(ctx);
        // After a lost link, the first thing written is the safe outputs.
        let mut needs_safe = false;
        while !shared.stop.load(Ordering::Acquire) {
            let Some(ctx) = link.as_mut() else {
                match connect(&plan.map).await {
                    Ok(c) => {
                        link = Some(c);
                        needs_safe = true;
                        written = Written::default();
                    }
                    Err(e) => {
                        shared.error(e.to_string());
                        tokio::time::sleep(Duration::from_millis(100)).await;
                    }
                }
                continue;
            };
            let result = async {
                if needs_safe {
                    write_outputs(ctx, &plan, &Outputs::SAFE, &mut written, &shared).await?;
                    needs_safe = false;
                }
                let snapshot = read_inputs(ctx, &plan, clock.as_ref(), &shared).await?;
                shared.snapshot.store(Some(snapshot));
                let outputs = shared.outputs.load();
                write_outputs(ctx, &plan, &outputs, &mut written, &shared).await
            }
            .await;
            match result {
                Ok(()) => {
                    shared.connected.store(true, Ordering::Relaxed);
                    shared.cycle_done();
                    // Let other tasks of a slow device breathe; a fast one is polled back to back.
                    tokio::task::yield_now().await;
                }
                Err(TxError::Link(e)) => {
                    shared.error(e);
                    shared.connected.store(false, Ordering::Relaxed);
                    link = None;
                    needs_safe = true;
                }
                Err(TxError::Exception(e)) => {
                    shared.error(e);
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
            }
        }
        // On the way out: the safe outputs, if the device still listens.
        if let Some(mut ctx) = link {
            let _ = write_outputs(&mut ctx, &plan, &Outputs::SAFE, &mut Written::default(), &shared).await;
            let _ = ctx.disconnect().await;
        }
    });
}
