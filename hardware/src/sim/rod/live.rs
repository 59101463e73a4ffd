//! The rod in the running simulator (`sim.body.truth = "rod"`): the rest shape is the rod's,
//! solved again every `sim.body.rod_period_s` of robot time (warm-started, so a solve costs a
//! few residual evaluations), and between solves the arm moves by the arc's three coordinates
//! (bend and length), whose dynamics carry it toward the rod's rest shape.
//!
//! - **The rest.** At each solve, the arc's coordinates of the rod's tip (its rotation as the
//!   bend, its deformed length) are the rod's rest in the arc's terms, `q_rod`. The arc's own
//!   generalised force there, `F(q_rod)`, is what the arc model lacks to be at rest where the
//!   rod is; the body is driven by `F(q) - F(q_rod)`, held until the next solve. So at rest the
//!   body is where the rod is, and it responds to a pressure at once with the arc's stiffness and
//!   the configured first mode (`bending_frequency_hz`, `damping_ratio`).
//! - **The shape.** The rod's tip against the arc of `q_rod` (its droop and the rest of its
//!   rotation) is moved with the arc between solves, as the arc's sag is.

use super::{Rod, RodLoad};
use crate::sim::body::{BodyState, Sag, TipShape, TruthModel};
use nalgebra::{Rotation3, Vector3};

/// A tolerance that moves the tip far less than a pixel: 1e-5 N m is 1e-4 rad of bend.
const LIVE_TOLERANCE_NM: f64 = 1e-5;

#[derive(Debug, Clone)]
pub struct LiveRod {
    rod: Rod,
    period_s: f64,
    /// When and for what payload the rod was last solved.
    solved: Option<(f64, f64)>,
    /// `-F(q_rod)`: added to the arc's generalised force.
    correction: Vector3<f64>,
    /// The rod's rest in the arc's coordinates.
    rest: Option<BodyState>,
    sag: Option<Sag>,
    pub wrinkled: bool,
    pub collapsed: bool,
}

impl LiveRod {
    pub fn new(segments: usize, period_s: f64) -> Self {
        let mut rod = Rod::new(segments);
        rod.tolerance_nm = LIVE_TOLERANCE_NM;
        Self {
            rod,
            period_s,
            solved: None,
            correction: Vector3::zeros(),
            rest: None,
            sag: None,
            wrinkled: false,
            collapsed: false,
        }
    }

    /// The next update solves at once, from the arc's equilibrium (after a jump of the body).
    pub fn forget(&mut self) {
        self.rod.forget();
        self.solved = None;
    }

    /// Solves the rod again when `period_s` has passed since the last solve or the payload has
    /// changed. Unconverged, it keeps the last rest (and starts cold next time).
    pub fn update(
        &mut self,
        truth: &TruthModel,
        time_s: f64,
        pressures_pa: [f64; 4],
        payload_kg: f64,
        friction: [f64; 3],
    ) {
        if let Some((at, payload)) = self.solved {
            if payload == payload_kg && time_s >= at && time_s - at < self.period_s - 1e-12 {
                return;
            }
        }
        self.solved = Some((time_s, payload_kg));
        let spam = crate::rig::spams(&pressures_pa);
        let load = RodLoad {
            spam_pa: spam,
            backbone_pa: pressures_pa[0],
            payload_kg,
            friction,
        };
        if !self.rod.solve(truth, &load) {
            self.rod.forget();
            self.collapsed = true;
            return;
        }
        (self.wrinkled, self.collapsed) = self.rod.wrinkled_collapsed();
        let params = truth.params(pressures_pa[0]);
        let (tip_m, robot_from_tip) = self.rod.tip();
        // The bend (b0, b1) is the rotation vector (-b1, b0, 0); the rod's small twist about its
        // axis stays in the sag's rotation.
        let w = Rotation3::from_matrix_unchecked(robot_from_tip).scaled_axis();
        let rest = BodyState {
            bend: [w[1], -w[0]],
            length_m: params.backbone_rest_length_m * (1.0 + self.rod.axial_strain()),
            bend_rate: [0.0; 2],
            length_rate: 0.0,
            friction,
        };
        self.correction = -truth.force(&params, spam, payload_kg, &rest);
        self.sag = Some(Sag::of(
            &TipShape { tip_m, robot_from_tip },
            &rest,
            time_s,
            pressures_pa[0],
            payload_kg,
        ));
        self.rest = Some(rest);
    }

    /// Whether the last solve, made with this payload, found a section collapsed (or no
    /// equilibrium). A solve with another payload says nothing about this one.
    pub fn collapsed_under(&self, payload_kg: f64) -> bool {
        self.collapsed && self.solved.is_some_and(|(_, payload)| payload == payload_kg)
    }

    /// What the arc's generalised force lacks to rest where the rod does.
    pub fn correction(&self) -> Vector3<f64> {
        self.correction
    }

    /// The rod's rest in the arc's coordinates, from the last solve.
    pub fn rest(&self) -> Option<BodyState> {
        self.rest
    }

    /// The true tip for the arc's state: the rod's, moved with the arc since the solve.
    pub fn shape(&self, state: &BodyState) -> Option<TipShape> {
        self.sag.map(|sag| sag.apply(state))
    }
}
