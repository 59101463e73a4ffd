//! The observer's curves as data: what an identification run (`softarm doctor --backend modbus
//! --identify-observer FILE`, see [`crate::control::identify`]) learned of each chamber, written
//! to a file and loaded at start (`control.observer_curves`), so that the observer judges the
//! first move of a session as it would judge the hundredth. It goes on learning in use.
//!
//! A bin is kept as the least-squares sums behind its rate (not the rate alone): what is learned
//! in use adds to them, weighted as it would have been had the run been part of the session.

use super::{Bin, Bins, ChamberObserver, Rate, BINS};
use crate::control::ControlConfig;
use serde::{Deserialize, Serialize};
use softarm_hardware::rig::Chamber;

/// The file `doctor --identify-observer` writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObserverCurves {
    /// Always [`FORMAT`].
    pub format: String,
    pub backbone: Curves,
    pub spam1: Curves,
    pub spam2: Curves,
    pub spam3: Curves,
    /// How often each sensor's fresh reading repeated the one before, at rest in the run
    /// (backbone, sPAM 1-3): the stuck rule starts from it (see `control::noise`), unless
    /// `control.sensor_repeat_rate` says otherwise. Absent from files written before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_repeat_rate: Option<[f64; 4]>,
}

/// The curves file's `format`.
pub const FORMAT: &str = "softarm observer curves 1";

/// Why a curves file could not be read or written, or its curves cannot start an observer.
#[derive(Debug, thiserror::Error)]
pub enum CurvesFileError {
    #[error("cannot read {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("{path}: {source}")]
    Parse { path: String, source: serde_json::Error },
    #[error("{path}: format is {found:?}, not {FORMAT:?}")]
    Format { path: String, found: String },
    #[error("cannot write {path}: {source}")]
    Write { path: String, source: std::io::Error },
    #[error("cannot encode the curves: {0}")]
    Encode(serde_json::Error),
    #[error("{path}: sensor_repeat_rate must be four chances within 0..=1 (found {found:?})")]
    RepeatRate { path: String, found: [f64; 4] },
    /// A chamber's curves that no observer can start from.
    #[error("{chamber}: {reason}")]
    Curve { chamber: &'static str, reason: CurveError },
}

impl ObserverCurves {
    pub fn chambers(&self) -> [&Curves; 4] {
        [&self.backbone, &self.spam1, &self.spam2, &self.spam3]
    }

    /// Reads and checks a file written by an identification run.
    pub fn read(path: &std::path::Path) -> Result<Self, CurvesFileError> {
        let name = || path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| CurvesFileError::Read { path: name(), source })?;
        let curves: Self =
            serde_json::from_str(&text).map_err(|source| CurvesFileError::Parse { path: name(), source })?;
        if curves.format != FORMAT {
            return Err(CurvesFileError::Format {
                path: name(),
                found: curves.format,
            });
        }
        if let Some(rates) = curves.sensor_repeat_rate {
            if !rates.iter().all(|r| (0.0..=1.0).contains(r)) {
                return Err(CurvesFileError::RepeatRate {
                    path: name(),
                    found: rates,
                });
            }
        }
        Ok(curves)
    }

    /// Writes them to `path` (JSON, as `read` reads them).
    pub fn write(&self, path: &std::path::Path) -> Result<(), CurvesFileError> {
        let json = serde_json::to_string_pretty(self).map_err(CurvesFileError::Encode)?;
        crate::durable::replace(path, (json + "\n").as_bytes()).map_err(|source| CurvesFileError::Write {
            path: path.display().to_string(),
            source,
        })
    }

    /// The observers that start from these curves, for chambers of these limits.
    pub fn observers(&self, cfg: &ControlConfig, limits_pa: [f64; 4]) -> Result<[ChamberObserver; 4], CurvesFileError> {
        let mut out = limits_pa.map(ChamberObserver::new);
        for (c, (o, curves)) in Chamber::ALL.iter().zip(out.iter_mut().zip(self.chambers())) {
            *o = ChamberObserver::with_curves(limits_pa[c.index()], cfg, curves).map_err(|reason| {
                CurvesFileError::Curve {
                    chamber: c.name(),
                    reason,
                }
            })?;
        }
        Ok(out)
    }
}

/// One valve's curve in one bin: `sum (u dt)^2`, `sum (u dt) dp`, how far the valve moved the
/// chamber there (Pa) and from how many stretches.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RateSums {
    pub uu: f64,
    pub du: f64,
    pub moved_pa: f64,
    pub chunks: u32,
}

/// One chamber's curves, and the layout they were learned on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Curves {
    /// `control.observer_floor_pa` and the chamber's limit when they were learned, Pa: the bins
    /// span from the one to past the other, so curves learned on another layout do not fit.
    pub floor_pa: f64,
    pub limit_pa: f64,
    /// Each bin's fill and vent, `BINS` of each, from the floor up.
    pub fill: Vec<RateSums>,
    pub vent: Vec<RateSums>,
}

/// Why curves cannot start an observer: learned on another layout, or not sums at all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CurveError {
    #[error("learned with observer_floor_pa {learned} Pa; the config has {config} Pa: identify again")]
    Floor { learned: f64, config: f64 },
    #[error("learned for a limit of {learned} Pa; the config has {config} Pa: identify again")]
    Limit { learned: f64, config: f64 },
    #[error("fill and vent must have {BINS} bins each (found {fill} and {vent})")]
    Bins { fill: usize, vent: usize },
    #[error("a bin's sums must be finite, with uu and moved_pa >= 0 (found {0:?})")]
    Sums(RateSums),
}

impl From<Rate> for RateSums {
    fn from(r: Rate) -> Self {
        Self {
            uu: r.uu,
            du: r.du,
            moved_pa: r.moved_pa,
            chunks: r.chunks,
        }
    }
}

impl RateSums {
    fn rate(&self) -> Result<Rate, CurveError> {
        if !(self.uu.is_finite()
            && self.du.is_finite()
            && self.moved_pa.is_finite()
            && self.uu >= 0.0
            && self.moved_pa >= 0.0)
        {
            return Err(CurveError::Sums(*self));
        }
        Ok(Rate {
            uu: self.uu,
            du: self.du,
            moved_pa: self.moved_pa,
            chunks: self.chunks,
        })
    }
}

impl ChamberObserver {
    /// Puts what was learned lately into the curves at once (at the end of an identification
    /// run, where no fault can have been its doing).
    pub fn settle(&mut self) {
        self.chunk = None;
        for ((bin, aging), fresh) in self.bins.iter_mut().zip(&self.aging).zip(&self.fresh) {
            for other in [aging, fresh] {
                bin.fill.merge(&other.fill);
                bin.vent.merge(&other.vent);
            }
        }
        self.aging = [Bin::default(); BINS];
        self.fresh = [Bin::default(); BINS];
        self.fresh_s = 0.0;
    }

    /// The curves learned so far (what is still provisional is left out).
    pub fn curves(&self, cfg: &ControlConfig) -> Curves {
        let Bins { floor_pa, .. } = self.layout(cfg);
        Curves {
            floor_pa,
            limit_pa: self.limit_pa,
            fill: self.bins.iter().map(|b| b.fill.into()).collect(),
            vent: self.bins.iter().map(|b| b.vent.into()).collect(),
        }
    }

    /// An observer that starts from `curves`, if they were learned on this layout.
    pub fn with_curves(limit_pa: f64, cfg: &ControlConfig, curves: &Curves) -> Result<Self, CurveError> {
        let same = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
        if !same(curves.floor_pa, cfg.observer_floor_pa) {
            return Err(CurveError::Floor {
                learned: curves.floor_pa,
                config: cfg.observer_floor_pa,
            });
        }
        if !same(curves.limit_pa, limit_pa) {
            return Err(CurveError::Limit {
                learned: curves.limit_pa,
                config: limit_pa,
            });
        }
        if curves.fill.len() != BINS || curves.vent.len() != BINS {
            return Err(CurveError::Bins {
                fill: curves.fill.len(),
                vent: curves.vent.len(),
            });
        }
        let mut o = Self::new(limit_pa);
        for (bin, (fill, vent)) in o.bins.iter_mut().zip(curves.fill.iter().zip(&curves.vent)) {
            *bin = Bin {
                fill: fill.rate()?,
                vent: vent.rate()?,
            };
        }
        Ok(o)
    }

    /// How many bins lie from the floor up to the one holding `p`.
    pub fn bins_to(&self, cfg: &ControlConfig, p: f64) -> usize {
        self.layout(cfg)
            .index(p)
            .map_or(if p < cfg.observer_floor_pa { 0 } else { BINS }, |k| k + 1)
    }

    /// How many bins of each curve are in use (their rate is learned): fill, vent.
    pub fn learned_bins(&self, cfg: &ControlConfig) -> (usize, usize) {
        let m = self.model(cfg);
        (m.fill.iter().flatten().count(), m.vent.iter().flatten().count())
    }
}
