//! The hardware traits the control loop drives: pneumatics, gripper, camera and clock.
//!
//! They are synchronous and owned by the thread that uses them; every backend (the simulator,
//! the Modbus DAQ, a test double) implements them, and nothing here knows about any backend.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// The four pressurised chambers, in the order every `[_; 4]` array uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Chamber {
    Backbone = 0,
    Spam1 = 1,
    Spam2 = 2,
    Spam3 = 3,
}

impl Chamber {
    pub const ALL: [Chamber; 4] = [Chamber::Backbone, Chamber::Spam1, Chamber::Spam2, Chamber::Spam3];

    pub fn index(self) -> usize {
        self as usize
    }

    /// The name used in entity paths and messages: backbone, spam1, spam2, spam3.
    pub fn name(self) -> &'static str {
        ["backbone", "spam1", "spam2", "spam3"][self.index()]
    }

    pub fn from_index(i: usize) -> Option<Chamber> {
        Self::ALL.get(i).copied()
    }
}

/// The sPAMs' entries of a per-chamber array (the backbone's first, as [`Chamber::ALL`]).
pub fn spams<T: Copy>(chambers: &[T; 4]) -> [T; 3] {
    [chambers[1], chambers[2], chambers[3]]
}

/// The sPAMs' measured pressures as the models take them, Pa: a vacuum reads as none, and a
/// reading that is not a number (a failed sensor) as none too.
pub fn measured_spams(pressures_pa: &[f64; 4]) -> [f64; 3] {
    spams(pressures_pa).map(|p| if p.is_finite() { p.max(0.0) } else { 0.0 })
}

/// One pressure sensor reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureReading {
    /// Gauge pressure, Pa. Meaningful only when `valid`.
    pub pressure_pa: f64,
    /// When it was sampled, on the rig's clock, s.
    pub time_s: f64,
    /// False when the sensor's signal is outside its output range (open wire, short, rail).
    pub valid: bool,
}

/// The command for one chamber's proportional valve pair, each opening in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ValveCommand {
    /// Inlet from the supply.
    pub inlet: f64,
    /// Exhaust to atmosphere.
    pub exhaust: f64,
}

impl ValveCommand {
    /// Inlet shut, exhaust fully open: the safe state of a chamber.
    pub const VENT: ValveCommand = ValveCommand {
        inlet: 0.0,
        exhaust: 1.0,
    };
    /// Both shut: the chamber holds its air.
    pub const HOLD: ValveCommand = ValveCommand {
        inlet: 0.0,
        exhaust: 0.0,
    };

    /// The command with both openings clamped to [0, 1] (NaN counts as shut).
    pub fn clamped(self) -> ValveCommand {
        let c = |v: f64| if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
        ValveCommand {
            inlet: c(self.inlet),
            exhaust: c(self.exhaust),
        }
    }
}

/// A failure at the rig boundary, as real hardware reports one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigError {
    #[error("the I/O device does not answer: {0}")]
    Disconnected(String),
    #[error("the camera delivered no frame within {timeout_s} s")]
    CameraTimeout { timeout_s: f64 },
    #[error("{0}")]
    Other(String),
}

/// Four pressure sensors and four proportional valve pairs.
pub trait Pneumatics {
    /// Samples the four chambers, in [`Chamber`] order.
    fn read_pressures(&mut self) -> Result<[PressureReading; 4], RigError>;
    /// Sets the four chambers' valves, in [`Chamber`] order.
    fn write_valves(&mut self, commands: &[ValveCommand; 4]) -> Result<(), RigError>;
    /// Shut every inlet and open every exhaust. Called on stop, panic and drop paths, so it
    /// must not fail silently: a backend that cannot vent returns the error.
    fn vent_all(&mut self) -> Result<(), RigError> {
        self.write_valves(&[ValveCommand::VENT; 4])
    }
    /// Opens or closes the master supply valve upstream of every inlet. A rig without one
    /// accepts the call and does nothing (its supply is always open).
    fn set_supply(&mut self, open: bool) -> Result<(), RigError> {
        let _ = open;
        Ok(())
    }
}

/// The vacuum gripper at the tip.
pub trait Gripper {
    fn set_vacuum(&mut self, on: bool) -> Result<(), RigError>;
    /// Whether the vacuum is holding something, where the gripper can tell (a vacuum switch).
    fn holding(&self) -> Option<bool>;
}

/// One camera frame: tightly packed 8-bit RGB, row-major, top row first.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Increases by one for each new image the camera delivers.
    pub seq: u64,
    /// Capture time on the rig's clock, s.
    pub time_s: f64,
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// The tip camera.
pub trait Camera {
    fn size(&self) -> (u32, u32);
    /// Nominal frame rate, Hz.
    fn fps(&self) -> f64;
    /// Fills `frame` with the newest image if there is one newer than `frame.seq`; returns
    /// whether it did. Reuses `frame`'s buffer.
    fn grab(&mut self, frame: &mut Frame) -> Result<bool, RigError>;
}

/// The longest wait anything in softarm takes, s (a year). A setting or an argument past it, or
/// infinite, waits this long.
pub const LONGEST_WAIT_S: f64 = 3.2e7;

/// `seconds` as a [`std::time::Duration`], for any f64: `Duration::from_secs_f64` panics on a
/// negative, NaN or huge value, and adding a huge one to an `Instant` panics too. NaN and
/// negatives are no wait; anything past [`LONGEST_WAIT_S`] is that.
pub fn wait(seconds: f64) -> std::time::Duration {
    let s = if seconds.is_nan() {
        0.0
    } else {
        seconds.clamp(0.0, LONGEST_WAIT_S)
    };
    std::time::Duration::from_secs_f64(s)
}

/// Time for the control loop: the wall clock, or a virtual one that tests advance.
pub trait Clock: Send + Sync {
    /// Seconds since the clock's start.
    fn now_s(&self) -> f64;
    /// Blocks until `deadline_s` (a real clock) or jumps to it (a virtual clock).
    fn sleep_until(&self, deadline_s: f64);
    /// Whether time can pass while the caller is not looking: a process on a busy machine is
    /// stalled now and then, and the wall clock runs on meanwhile. A virtual clock moves only
    /// when told, so its caller never stalls.
    fn can_stall(&self) -> bool {
        true
    }
}

/// The monotonic wall clock.
#[derive(Debug, Clone)]
pub struct RealClock {
    start: std::time::Instant,
}

impl RealClock {
    pub fn new() -> Self {
        Self {
            start: std::time::Instant::now(),
        }
    }
}

impl Default for RealClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for RealClock {
    fn now_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn sleep_until(&self, deadline_s: f64) {
        let now = self.now_s();
        if deadline_s > now {
            std::thread::sleep(wait(deadline_s - now));
        }
    }
}

/// A clock that only moves when told: `sleep_until` jumps to the deadline at once. Shared by
/// every part of a lockstep run (clone the Arc), so the robot and the loop agree on time.
#[derive(Debug, Default)]
pub struct VirtualClock {
    /// Nanoseconds, so that the clock is exact and lock-free.
    nanos: AtomicU64,
}

impl VirtualClock {
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    /// Moves the clock forward by `dt_s` (never backward).
    pub fn advance(&self, dt_s: f64) {
        let dt = (dt_s.max(0.0) * 1e9).round() as u64;
        self.nanos.fetch_add(dt, Ordering::SeqCst);
    }
}

impl Clock for VirtualClock {
    fn now_s(&self) -> f64 {
        self.nanos.load(Ordering::SeqCst) as f64 * 1e-9
    }

    fn sleep_until(&self, deadline_s: f64) {
        let target = (deadline_s.max(0.0) * 1e9).round() as u64;
        self.nanos.fetch_max(target, Ordering::SeqCst);
    }

    fn can_stall(&self) -> bool {
        false
    }
}

/// Test doubles for the traits: scripted sensors, recorded commands.
pub mod doubles {
    use super::*;

    /// Pneumatics whose readings the test sets and whose commands it inspects.
    #[derive(Debug, Clone, Default)]
    pub struct ScriptedPneumatics {
        pub readings: [f64; 4],
        pub valid: [bool; 4],
        pub time_s: f64,
        pub commands: Vec<[ValveCommand; 4]>,
        /// The last supply command, if any.
        pub supply_open: Option<bool>,
        /// When set, every call fails as a disconnected device would.
        pub disconnected: bool,
    }

    impl ScriptedPneumatics {
        pub fn new() -> Self {
            Self {
                valid: [true; 4],
                ..Self::default()
            }
        }

        pub fn last_command(&self) -> Option<[ValveCommand; 4]> {
            self.commands.last().copied()
        }
    }

    impl Pneumatics for ScriptedPneumatics {
        fn read_pressures(&mut self) -> Result<[PressureReading; 4], RigError> {
            if self.disconnected {
                return Err(RigError::Disconnected("scripted".into()));
            }
            Ok(std::array::from_fn(|i| PressureReading {
                pressure_pa: self.readings[i],
                time_s: self.time_s,
                valid: self.valid[i],
            }))
        }

        fn write_valves(&mut self, commands: &[ValveCommand; 4]) -> Result<(), RigError> {
            if self.disconnected {
                return Err(RigError::Disconnected("scripted".into()));
            }
            self.commands.push(*commands);
            Ok(())
        }

        fn set_supply(&mut self, open: bool) -> Result<(), RigError> {
            self.supply_open = Some(open);
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{measured_spams, spams, wait};

    #[test]
    fn the_spams_are_the_last_three_and_a_failed_or_negative_reading_is_none() {
        assert_eq!(
            spams(&["backbone", "spam1", "spam2", "spam3"]),
            ["spam1", "spam2", "spam3"]
        );
        assert_eq!(measured_spams(&[9.0, -3.0, f64::NAN, 1500.0]), [0.0, 0.0, 1500.0]);
        assert_eq!(measured_spams(&[0.0, f64::INFINITY, 2.0, 3.0]), [0.0, 2.0, 3.0]);
    }

    #[test]
    fn a_wait_of_any_f64_is_a_duration_an_instant_can_take() {
        for s in [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            1e308,
            1e19,
            -1.0,
            -0.0,
            5e-324,
            0.25,
        ] {
            let d = wait(s);
            assert!(d.as_secs_f64() <= super::LONGEST_WAIT_S, "{s}");
            let _ = std::time::Instant::now() + d;
        }
        assert_eq!(wait(0.25), std::time::Duration::from_millis(250));
        assert_eq!(wait(f64::NAN), std::time::Duration::ZERO);
    }

    use super::doubles::ScriptedPneumatics;
    use super::*;

    #[test]
    fn virtual_clock_jumps_and_never_goes_back() {
        let clock = VirtualClock::new();
        clock.sleep_until(0.002);
        assert_eq!(clock.now_s(), 0.002);
        clock.sleep_until(0.001);
        assert_eq!(clock.now_s(), 0.002);
        clock.advance(0.5);
        assert!((clock.now_s() - 0.502).abs() < 1e-12);
    }

    #[test]
    fn vent_all_vents_every_chamber_and_commands_clamp() {
        let mut p = ScriptedPneumatics::new();
        p.vent_all().unwrap();
        assert_eq!(p.last_command(), Some([ValveCommand::VENT; 4]));
        let c = ValveCommand {
            inlet: f64::NAN,
            exhaust: 3.0,
        }
        .clamped();
        assert_eq!(
            c,
            ValveCommand {
                inlet: 0.0,
                exhaust: 1.0
            }
        );
        assert_eq!(Chamber::from_index(2).map(Chamber::name), Some("spam2"));
    }
}
