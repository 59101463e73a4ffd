//! `softarm bench servo --ablate`: proof that the planning law uses what the console identified.
//! The same lockstep moves from a vented arm (the four wall targets, sPAMs at 0 for 3 s, then the
//! click) run under `servo.law = "plan"` with everything identified, then with one identified
//! input at a time replaced by a nominal one, as a console that had not identified it would
//! have to assume:
//! - the valves' curves: every sPAM filling and venting at a flat 20 kPa/s (a catalogue figure);
//! - the body model: 2 Hz and damping 0.7, the identified delay kept;
//! - the delay: none (the identified body otherwise);
//! - J's schedule: the calibrated J everywhere (no model of how it changes with the pressures).
//!
//! Each variant's median settling time is reported against the identified one's, measured in
//! the same run.

use super::lockstep::LockstepRobot;
use super::settles::Settles;
use crate::control::Source;
use crate::servo::calibrate::{calibrate, Calibration, CalibrationRig};
use crate::servo::plan::ValveCurves;
use crate::servo::session::KnownRobot;
use serde::Serialize;

/// The nominal valve: a flat rate, Pa/s.
const NOMINAL_RATE_PA_S: f64 = 20_000.0;
/// The nominal body.
const NOMINAL_HZ: f64 = 2.0;
const NOMINAL_DAMPING: f64 = 0.7;

/// One variant's moves.
#[derive(Debug, Serialize)]
pub struct Variant {
    pub replaced: &'static str,
    pub from_vented: Settles,
    /// Its median settling time over the identified one's (above 1: slower without it).
    pub slow_down: Option<f64>,
}

/// What `--ablate` reports.
#[derive(Debug, Serialize)]
pub struct AblationReport {
    pub variants: Vec<Variant>,
}

impl super::Report for AblationReport {
    fn text(&self) -> String {
        let mut out = String::from(
            "the planning law in lockstep from a vented arm, each identified input replaced by a nominal one:\n",
        );
        for v in &self.variants {
            let ratio = v.slow_down.map_or("-".into(), |r| format!("{r:.2}x"));
            out.push_str(&format!("  {:<34} {} ({ratio})\n", v.replaced, v.from_vented.text()));
        }
        out
    }
}

/// The robot's identification, and what a variant replaces of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Replace {
    Nothing,
    Curves,
    Body,
    Delay,
    Schedule,
}

impl Replace {
    fn name(self) -> &'static str {
        match self {
            Replace::Nothing => "nothing (all identified)",
            Replace::Curves => "valve curves (flat 20 kPa/s)",
            Replace::Body => "body model (2 Hz, damping 0.7)",
            Replace::Delay => "image delay (none)",
            Replace::Schedule => "J schedule (calibrated J everywhere)",
        }
    }
}

/// Runs the ablation on the config's robot.
pub fn run(config: &crate::config::Config, json: bool) -> anyhow::Result<()> {
    let mut config = config.clone();
    config.servo.law = crate::servo::LawKind::Plan;
    let mut lock = LockstepRobot::new(&config)?;
    lock.identify_observer()?;
    lock.set(lock.model.nominal_backbone_pa(), [0.0; 3], Source::Manual);
    lock.wait_s(7.0);
    let identified = calibrate(&mut lock, &config.servo)?;
    if identified.body.is_none() {
        anyhow::bail!("calibration identified no body model: the planning law cannot plan");
    }
    let mut variants: Vec<Variant> = Vec::new();
    for replace in [
        Replace::Nothing,
        Replace::Curves,
        Replace::Body,
        Replace::Delay,
        Replace::Schedule,
    ] {
        let (calibration, robot) = ablated(&lock, identified, replace);
        let from_vented = from_vented(&mut lock, calibration, &robot)?;
        let base = variants.first().and_then(|v| v.from_vented.median_settled_s);
        let slow_down = from_vented
            .median_settled_s
            .zip(base.or(from_vented.median_settled_s))
            .map(|(a, b)| a / b.max(1e-9));
        variants.push(Variant {
            replaced: replace.name(),
            from_vented,
            slow_down,
        });
    }
    super::emit(&AblationReport { variants }, json)
}

/// The calibration and what the session knows, with `replace` nominal.
fn ablated(lock: &LockstepRobot, identified: Calibration, replace: Replace) -> (Calibration, KnownRobot) {
    let mut calibration = identified;
    let mut robot = lock.known_robot();
    match replace {
        Replace::Nothing => {}
        Replace::Curves => {
            let flat = ValveCurves {
                fill: vec![(1000.0, NOMINAL_RATE_PA_S)],
                vent: vec![(1000.0, NOMINAL_RATE_PA_S)],
            };
            robot.valves = Some([flat.clone(), flat.clone(), flat]);
        }
        Replace::Body => {
            if let Some(b) = calibration.body.as_mut() {
                b.frequency_hz = NOMINAL_HZ;
                b.damping = NOMINAL_DAMPING;
            }
        }
        Replace::Delay => {
            if let Some(b) = calibration.body.as_mut() {
                b.delay_s = 0.0;
            }
        }
        Replace::Schedule => robot.arm.model = None,
    }
    (calibration, robot)
}

/// The four wall targets from a vented arm, as `bench servo` runs them.
fn from_vented(lock: &mut LockstepRobot, calibration: Calibration, robot: &KnownRobot) -> anyhow::Result<Settles> {
    let mut out = Settles::default();
    for name in super::settles::WALL_TARGETS {
        let Some([u, v]) = super::settles::vent_and_find(lock, name) else {
            continue;
        };
        let mut session = lock.session_as(calibration, u, v, lock.config.servo.tracker, robot.clone())?;
        let (settled, verdict) = super::settles::time_move(lock, &mut session)?;
        out.push(settled, verdict);
    }
    Ok(out)
}
