//! The whole robot in lockstep on the virtual clock: the control loop, the simulator and its
//! camera, cycle by cycle in one thread. Tests and `softarm bench servo` drive the servo on it.

use crate::config::Config;
use crate::control::{ControlLoop, LoopHandle, Setpoints, Source};
use crate::servo::calibrate::{Calibration, CalibrationRig};
use crate::servo::session::{ArmLimits, FrameOutcome, KnownRobot, ServoSession};
use crate::servo::ServoState;
use crate::vision::tracker::TrackerKind;
use crate::vision::ImagePoint;
use softarm_hardware::model::RobotModel;
use softarm_hardware::rig::{Camera, Clock, Frame, VirtualClock};
use softarm_hardware::sim::{SimCamera, SimHandle};
use std::sync::Arc;

#[derive(Debug)]
pub struct LockstepRobot {
    pub config: Config,
    pub model: RobotModel,
    pub control: ControlLoop<SimHandle>,
    pub sim: SimHandle,
    pub clock: Arc<VirtualClock>,
    pub shared: Arc<LoopHandle>,
    pub camera: SimCamera,
    pub frame: Frame,
}

/// How a servo run ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoRun {
    pub outcome: ServoState,
    /// From the start to the outcome (for `Settled`, the verdict: its confirmation frames
    /// included), s.
    pub elapsed_s: f64,
    /// From the start to the frame the error entered the settling band and stayed until the
    /// outcome (None: it was not in the band at the end), s.
    pub in_band_s: Option<f64>,
    pub error_px: [f64; 2],
    pub frames: u32,
}

impl LockstepRobot {
    pub fn new(config: &Config) -> anyhow::Result<Self> {
        Self::with_queue(config, 64)
    }

    /// The robot with room for `queue` loop samples (nothing drains them but [`Self::cycle`]).
    pub fn with_queue(config: &Config, queue: usize) -> anyhow::Result<Self> {
        let model = RobotModel::new(&config.robot)?;
        let clock = VirtualClock::new();
        let sim = SimHandle::new(&model, &config.sim, clock.clone());
        let shared = LoopHandle::new(queue);
        let control = ControlLoop::for_model(
            sim.clone(),
            clock.clone() as Arc<dyn Clock>,
            config.control.clone(),
            shared.clone(),
            &model,
        )?;
        let camera = sim.camera();
        let mut control = control;
        // The observer's identified curves, as the console starts from them.
        if let Some(path) = &config.control.observer_curves {
            let curves = crate::control::observer::curves::ObserverCurves::read(path)
                .map_err(|e| anyhow::anyhow!("control.observer_curves: {e}"))?;
            control
                .start_observer_from(&curves)
                .map_err(|e| anyhow::anyhow!("control.observer_curves: {e}"))?;
        }
        let mut robot = Self {
            config: config.clone(),
            model,
            control,
            sim,
            clock,
            shared,
            camera,
            frame: Frame::default(),
        };
        // The first exposure arrives after its transfer.
        robot.next_frame();
        Ok(robot)
    }

    /// Starts the pneumatic observer from curves identified on a simulated robot of the same
    /// config, as `softarm doctor --identify-observer` does on a rig (it sees the readings only).
    pub fn identify_observer(&mut self) -> anyhow::Result<()> {
        let id = crate::simulator::identify_observer(&self.config)?;
        self.control.start_observer_from(&id.curves)?;
        Ok(())
    }

    /// [`Self::identify_observer`] where the sim backend would at start
    /// (`control.observer_identify_at_start`, and no `control.observer_curves`): the console as
    /// it ships, whose planning law plans with the curves.
    pub fn identify_observer_as_at_start(&mut self) -> anyhow::Result<()> {
        let control = &self.config.control;
        if control.observer_identify_at_start && control.observer_curves.is_none() {
            self.identify_observer()?;
        }
        Ok(())
    }

    /// One control period; true when the camera delivered a new frame.
    pub fn cycle(&mut self) -> bool {
        self.cycle_blind();
        matches!(self.camera.grab(&mut self.frame), Ok(true))
    }

    /// One control period without the camera (nothing is rendered).
    pub fn cycle_blind(&mut self) {
        self.clock.advance(self.config.control.period_s());
        self.shared.beat();
        self.control.process();
        let _ = self.shared.samples.pop();
    }

    /// A copy of this robot from its present state, on a clock of its own: the simulated
    /// world, the setpoints and the control loop's state as they are. For what-if runs; its
    /// camera starts without a frame.
    pub fn fork(&self) -> anyhow::Result<Self> {
        let clock = VirtualClock::new();
        clock.advance(self.clock.now_s());
        let sim = self.sim.fork(clock.clone());
        let shared = LoopHandle::new(64);
        shared.setpoints.set(self.shared.setpoints.load().0);
        let control = self
            .control
            .fork_onto(sim.clone(), clock.clone() as Arc<dyn Clock>, shared.clone());
        let camera = sim.camera();
        Ok(Self {
            config: self.config.clone(),
            model: self.model.clone(),
            control,
            sim,
            clock,
            shared,
            camera,
            frame: self.frame.clone(),
        })
    }

    /// Runs until the next camera frame.
    pub fn next_frame(&mut self) {
        for _ in 0..10_000 {
            if self.cycle() {
                return;
            }
        }
    }

    /// Sets the pressures through the arbiter, by hand or as the servo would.
    pub fn set(&self, backbone_pa: f64, spam_pa: [f64; 3], source: Source) {
        let arbiter = &self.shared.setpoints;
        match source {
            Source::Manual => arbiter.set(Setpoints { backbone_pa, spam_pa }),
            Source::Servo => {
                arbiter.backbone(backbone_pa);
                arbiter.write_claimed(arbiter.claim(), spam_pa);
            }
        }
    }

    pub fn clock_now(&self) -> f64 {
        self.clock.now_s()
    }

    /// The measured sPAM pressures.
    pub fn spam_pa(&self) -> [f64; 3] {
        self.shared
            .state
            .load()
            .map_or([0.0; 3], |s| softarm_hardware::rig::spams(&s.pressure_pa))
    }

    /// Where the simulator says an object is in the current frame.
    pub fn pixel_of(&self, name: &str) -> Option<[f64; 2]> {
        self.camera
            .objects
            .iter()
            .find(|o| o.name == name)
            .and_then(|o| o.pixel)
    }

    /// Starts a servo session on the feature at (u, v) of the current frame.
    pub fn session(
        &self,
        calibration: impl Into<Calibration>,
        u: f64,
        v: f64,
        kind: TrackerKind,
    ) -> anyhow::Result<ServoSession> {
        self.session_as(calibration, u, v, kind, self.known_robot())
    }

    /// What a console knows of this robot: its limits, its pressure loop, the paper's model at
    /// the backbone's pressure, and the valves' curves as its observer has them.
    pub fn known_robot(&self) -> KnownRobot {
        KnownRobot {
            arm: ArmLimits {
                max_spam_pa: self.model.max_spam_pa(),
                deadband_pa: self.config.control.deadband_pa,
                pressure_loop: crate::servo::plan::PressureLoop::of(&self.config.control),
                model: self.model.params_at(self.shared.setpoints.load().0.backbone_pa).ok(),
                principal_px: None,
            },
            valves: KnownRobot::valves_from(&self.control.observer_models()),
        }
    }

    /// [`Self::session`] knowing `robot` of the robot (an ablation's nominal inputs).
    pub fn session_as(
        &self,
        calibration: impl Into<Calibration>,
        u: f64,
        v: f64,
        kind: TrackerKind,
        robot: KnownRobot,
    ) -> anyhow::Result<ServoSession> {
        let at = ImagePoint::inside(u, v, self.frame.width, self.frame.height)?;
        Ok(ServoSession::start(
            &self.config.servo,
            kind,
            calibration.into(),
            &self.frame,
            at,
            self.spam_pa(),
            robot,
        )?)
    }

    /// The paper's law ([`crate::servo::law::ServoLaw::paper`]) on the feature at (u, v).
    pub fn paper_session(
        &self,
        jacobian: crate::servo::ImageJacobian,
        u: f64,
        v: f64,
        kind: TrackerKind,
    ) -> anyhow::Result<ServoSession> {
        let robot = KnownRobot {
            arm: ArmLimits {
                max_spam_pa: self.model.max_spam_pa(),
                deadband_pa: self.config.control.deadband_pa,
                pressure_loop: crate::servo::plan::PressureLoop::of(&self.config.control),
                model: None,
                principal_px: None,
            },
            // The paper's law plans nothing.
            valves: None,
        };
        let at = ImagePoint::inside(u, v, self.frame.width, self.frame.height)?;
        Ok(ServoSession::paper_law(
            &self.config.servo,
            kind,
            jacobian,
            &self.frame,
            at,
            self.spam_pa(),
            robot,
        )?)
    }

    /// Runs `session` frame by frame until settled, lost or `timeout_s`; `on_step` sees each
    /// frame's outcome. The backbone setpoint is left as it is.
    pub fn run_session(
        &mut self,
        session: &mut ServoSession,
        timeout_s: f64,
        mut on_step: impl FnMut(&Self, &FrameOutcome),
    ) -> anyhow::Result<ServoRun> {
        let cfg = self.config.servo.clone();
        let backbone = self.shared.setpoints.load().0.backbone_pa;
        let start = self.clock.now_s();
        let mut frames = 0;
        let mut in_band_since = None;
        loop {
            self.next_frame();
            frames += 1;
            let out = session.on_frame(&cfg, &self.frame, self.spam_pa())?;
            if out.step.state != ServoState::Lost {
                self.set(backbone, out.step.pressures_pa, Source::Servo);
            }
            on_step(self, &out);
            let elapsed = self.clock.now_s() - start;
            in_band_since = if out.step.in_band {
                in_band_since.or(Some(elapsed))
            } else {
                None
            };
            if out.step.state == ServoState::Settled || out.step.state == ServoState::Lost || elapsed >= timeout_s {
                return Ok(ServoRun {
                    outcome: out.step.state,
                    elapsed_s: elapsed,
                    in_band_s: in_band_since,
                    error_px: out.step.error_px,
                    frames,
                });
            }
        }
    }

    /// [`Self::run_session`], then, once settled, `hold_s` more of the servo's frames: the
    /// run's `in_band_s` is when the error entered the band and stayed there through the hold
    /// too (None if it was out of the band at the hold's end).
    pub fn run_session_and_hold(
        &mut self,
        session: &mut ServoSession,
        timeout_s: f64,
        hold_s: f64,
    ) -> anyhow::Result<ServoRun> {
        let mut run = self.run_session(session, timeout_s, |_, _| {})?;
        if run.outcome != ServoState::Settled {
            return Ok(run);
        }
        let cfg = self.config.servo.clone();
        let backbone = self.shared.setpoints.load().0.backbone_pa;
        let start = self.clock.now_s() - run.elapsed_s;
        while self.clock.now_s() - start < run.elapsed_s + hold_s {
            self.next_frame();
            let out = session.on_frame(&cfg, &self.frame, self.spam_pa())?;
            if out.step.state != ServoState::Lost {
                self.set(backbone, out.step.pressures_pa, Source::Servo);
            }
            let t = self.clock.now_s() - start;
            run.in_band_s = if out.step.in_band {
                run.in_band_s.or(Some(t))
            } else {
                None
            };
        }
        Ok(run)
    }

    /// Servos the feature at (u, v) to the image centre until settled, lost or `timeout_s`
    /// (then the outcome is `Tracking`).
    pub fn servo(
        &mut self,
        calibration: impl Into<Calibration>,
        u: f64,
        v: f64,
        kind: TrackerKind,
        timeout_s: f64,
        on_step: impl FnMut(&Self, &FrameOutcome),
    ) -> anyhow::Result<ServoRun> {
        let mut session = self.session(calibration, u, v, kind)?;
        self.run_session(&mut session, timeout_s, on_step)
    }
}

impl CalibrationRig for LockstepRobot {
    fn set_spam_pa(&mut self, pressures: [f64; 3]) {
        let backbone = self.shared.setpoints.load().0.backbone_pa;
        self.set(backbone, pressures, Source::Manual);
    }

    fn measured_spam_pa(&mut self) -> [f64; 3] {
        self.spam_pa()
    }

    fn wait_s(&mut self, seconds: f64) {
        let end = self.clock.now_s() + seconds;
        while self.clock.now_s() < end {
            self.cycle();
        }
    }

    fn now_s(&mut self) -> f64 {
        self.clock.now_s()
    }

    fn frame(&mut self) -> Result<Frame, crate::servo::ServoError> {
        self.next_frame();
        Ok(self.frame.clone())
    }
}
