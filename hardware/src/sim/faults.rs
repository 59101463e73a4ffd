//! Faults the simulator can inject, each showing at the trait boundary as it would on real
//! hardware: a valve that ignores its command, a sensor that lies, a leak, a camera that stops.

use crate::rig::Chamber;

/// Which valve of a chamber's pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Valve {
    Inlet,
    Exhaust,
}

/// One injected fault. The JSON form is tagged by `kind`, for `POST /api/sim/faults`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Fault {
    /// The valve stays at `opening` (1 = stuck open, 0 = stuck closed) whatever it is told.
    ValveStuck {
        chamber: Chamber,
        valve: Valve,
        opening: f64,
    },
    /// The sensor keeps reporting the value it had when the fault began.
    SensorStuck { chamber: Chamber },
    /// The sensor reads `offset_pa` too high (negative: too low).
    SensorOffset { chamber: Chamber, offset_pa: f64 },
    /// The sensor's zero drifts: it reads ever more too high, by `rate_pa_per_s` (negative: ever
    /// lower), from the moment of injection.
    SensorDrift { chamber: Chamber, rate_pa_per_s: f64 },
    /// The sensor's output sits at a rail: an open wire (`high` false) or a short to supply.
    SensorOutOfRange { chamber: Chamber, high: bool },
    /// The driver hands back NaN, as a broken conversion would.
    SensorNan { chamber: Chamber },
    /// A hole to atmosphere with this fraction of one valve's full conductance.
    Leak { chamber: Chamber, fraction: f64 },
    /// Frames keep arriving, with new timestamps, but the image never changes. (The bodiless
    /// kinds are empty struct variants, so that serde refuses unknown fields on them too.)
    CameraFreeze {},
    /// No frames arrive at all.
    CameraDropout {},
    /// The compressed-air supply fails (a compressor trips, a hose comes off): the line behind
    /// the supply valve falls to atmosphere, so an open inlet lets its chamber out.
    SupplyFail {},
}

/// A fault's number outside the range the simulator accepts for it.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{key} must lie in {range} (got {got})")]
pub struct FaultOutOfRange {
    /// The fault's field.
    pub key: &'static str,
    pub range: &'static str,
    pub got: f64,
}

impl Fault {
    /// Checks the fault's numbers.
    pub fn validate(&self) -> Result<(), FaultOutOfRange> {
        let out = |key, range, got| Err(FaultOutOfRange { key, range, got });
        match *self {
            Fault::ValveStuck { opening, .. } if !(0.0..=1.0).contains(&opening) => out("opening", "[0, 1]", opening),
            Fault::SensorOffset { offset_pa, .. } if !(offset_pa.is_finite() && offset_pa.abs() <= 1e6) => {
                out("offset_pa", "[-1e6, 1e6]", offset_pa)
            }
            Fault::SensorDrift { rate_pa_per_s, .. } if !(rate_pa_per_s.is_finite() && rate_pa_per_s.abs() <= 1e5) => {
                out("rate_pa_per_s", "[-1e5, 1e5]", rate_pa_per_s)
            }
            Fault::Leak { fraction, .. } if !(fraction > 0.0 && fraction <= 10.0) => {
                out("fraction", "(0, 10]", fraction)
            }
            _ => Ok(()),
        }
    }
}

/// The faults in force, by what they touch.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ActiveFaults {
    pub list: Vec<Fault>,
}

impl ActiveFaults {
    pub fn sensor(&self, chamber: Chamber) -> impl Iterator<Item = &Fault> {
        self.list.iter().filter(move |f| {
            matches!(f,
                Fault::SensorStuck { chamber: c } | Fault::SensorOffset { chamber: c, .. } | Fault::SensorDrift { chamber: c, .. } |
                Fault::SensorOutOfRange { chamber: c, .. } | Fault::SensorNan { chamber: c } if *c == chamber)
        })
    }

    pub fn camera_frozen(&self) -> bool {
        self.list.contains(&Fault::CameraFreeze {})
    }

    pub fn camera_dropped(&self) -> bool {
        self.list.contains(&Fault::CameraDropout {})
    }

    pub fn supply_failed(&self) -> bool {
        self.list.contains(&Fault::SupplyFail {})
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_round_trip_as_tagged_json() {
        let f = Fault::ValveStuck {
            chamber: Chamber::Spam2,
            valve: Valve::Inlet,
            opening: 1.0,
        };
        let text = serde_json::to_string(&f).unwrap();
        assert_eq!(
            text,
            r#"{"kind":"valve_stuck","chamber":"spam2","valve":"inlet","opening":1.0}"#
        );
        assert_eq!(serde_json::from_str::<Fault>(&text).unwrap(), f);
        assert!(serde_json::from_str::<Fault>(r#"{"kind":"camera_freeze"}"#).is_ok());
        assert!(serde_json::from_str::<Fault>(r#"{"kind":"supply_fail","chamber":"spam1"}"#).is_err());
        assert!(serde_json::from_str::<Fault>(r#"{"kind":"leak","chamber":"spam9","fraction":0.1}"#).is_err());
        assert!(Fault::Leak {
            chamber: Chamber::Backbone,
            fraction: -1.0
        }
        .validate()
        .is_err());
    }
}
