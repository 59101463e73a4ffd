//! The simulator's routes' bodies (`/api/sim/...`). The API names no simulator type: the
//! simulator's side of the server (`crate::simulator`) fills these in.

use serde::Serialize;
use utoipa::ToSchema;

/// `POST /api/tracker`: the reading, as recorded under `tracker/tip`.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct TrackerReading {
    pub time_s: f64,
    pub position_m: [f64; 3],
}

/// `DELETE /api/sim/faults`: every injected fault cleared (always `true`).
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct SimCleared {
    pub cleared: bool,
}

/// `POST /api/sim/scene/reset`: the scene's objects are back (always `true`).
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct SceneReset {
    pub reset: bool,
}

/// `GET /api/sim/objects`: one of the scene's objects as of the last frame, and where the
/// camera sees it.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct SimObject {
    pub name: String,
    /// `box`, `target`, `marker`, `table`, or `gripper` (the vacuum cup).
    pub kind: String,
    /// Its centre in the robot frame, m.
    pub position_m: [f64; 3],
    /// Where the camera sees its centre, px (`null`: out of view).
    pub pixel: Option<[f64; 2]>,
}

/// `GET /api/sim/truth`'s chamber pressures, Pa (gauge).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, ToSchema)]
pub struct TruePressures {
    pub backbone: f64,
    pub spam: [f64; 3],
}

/// `GET /api/sim/truth`: what no sensor can lie about.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, ToSchema)]
pub struct SimTruth {
    /// The simulator's clock, s.
    pub time_s: f64,
    pub pressure_pa: TruePressures,
    /// Whether the supply line holds pressure (a `supply_fail` fault closes it).
    pub supply_open: bool,
    /// The true tip in the robot frame, m.
    pub tip_m: [f64; 3],
}

/// `POST /api/sim/faults`: the fault as the simulator understood it, `{"kind": ..., ...}` with
/// its fields (the request's, defaults filled in).
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct FaultInjected {
    #[schema(value_type = Object)]
    pub injected: serde_json::Map<String, serde_json::Value>,
}
