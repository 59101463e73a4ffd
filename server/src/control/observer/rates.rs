//! What the observer knows of a chamber's fill and vent rates around a pressure, from its
//! learned bins: each side of the air balance's rates, erring toward its own side.

use super::*;

/// Above what is known of a vent's curve, the least air takes this many times the rate below,
/// once that rate is from a film tube unfolded (past `RIGID_OVER_UNFOLDING` times
/// `fill_check_from_pa`, where the supply check takes a tube to be unfolded). A vent grows with
/// pressure, from an unfolded tube slowly (as the root of the pressure: by less than twice over
/// a chamber's range), in the unfolding range fourfold within a kPa: there, nothing below
/// bounds it.
const BEYOND: f64 = 2.0;
const RIGID_OVER_UNFOLDING: f64 = 2.0;
/// How each side of the balance leans on the learned rates (the least air: fill, vent; the most:
/// fill, vent), then past the unfolding range, where the curves are learned closer. There the
/// least leans less: a regulator holding a chamber high flickers both valves, and a vent counted
/// twice hid a sensor drifting low while the loop filled the chamber past its limit.
const FILL_LEAST: f64 = 0.5;
const VENT_LEAST: f64 = 2.0;
const FILL_LEAST_RIGID: f64 = 0.8;
const VENT_LEAST_RIGID: f64 = 1.25;
const FILL_MOST: f64 = 3.0;
const VENT_MOST: f64 = 0.25;
const FILL_MOST_RIGID: f64 = 1.5;
const VENT_MOST_RIGID: f64 = 0.5;

impl ChamberObserver {
    /// A valve's rate at full opening in bin `k`, Pa/s, once learned.
    pub(super) fn bin_rate(&self, cfg: &ControlConfig, k: usize, valve: Valve) -> Option<f64> {
        let need = cfg.observer_learn_pa.min(LEARN_WIDTHS * self.layout(cfg).width(k));
        let b = &self.bins[k];
        if valve == Valve::Inlet {
            b.fill.rate(need)
        } else {
            b.vent.rate(need)
        }
    }

    /// What is known of a valve's rate at full opening around pressure `p`: interpolated
    /// between the learned bins on either side (if both are near), and the nearest learned bin
    /// below and above (however far), with their indices.
    fn known(&self, cfg: &ControlConfig, p: f64, valve: Valve) -> Option<Known> {
        let bins = self.layout(cfg);
        let k = bins.index(p)?;
        let rate = |j: usize| self.bin_rate(cfg, j, valve);
        let split = if p >= bins.centre(k) { k + 1 } else { k };
        let below = (0..split).rev().find_map(|j| rate(j).map(|r| (j, bins.centre(j), r)));
        let above = (split..BINS).find_map(|j| rate(j).map(|r| (j, bins.centre(j), r)));
        let near = |j: usize| j.abs_diff(k) <= MAX_GAP;
        let between = match (below, above) {
            (Some((j0, x0, r0)), Some((j1, x1, r1))) if near(j0) && near(j1) => Some(lerp(x0, r0, x1, r1, p)),
            _ => None,
        };
        Some(Known {
            k,
            between,
            below: below.map(|(j, _, r)| (j, r)),
            above: above.map(|(j, _, r)| (j, r)),
        })
    }

    /// The rates each side of the balance takes at pressure `p`, erring toward its own side.
    /// A vent is ever faster with pressure, so a learned bin above `p` (however far) bounds its
    /// rate from above, and one below from below; so does a fill up to a few kPa, while a film
    /// tube unfolds (above that it slows, but by less than a fifth over a chamber's range: there
    /// a learned bin below, however far, bounds it from above).
    /// Where nothing bounds a rate, a fill adds air and a vent lets it out: 0 for the least
    /// air's fill and the most air's vent, and None (not bounded) for the others. On top, each
    /// side leans by a factor (`FILL_LEAST` and the others): what is learned in the steep
    /// unfolding range, from a lagging valve and a noisy sensor, may be off by that much.
    pub(super) fn rates(&self, cfg: &ControlConfig, p: f64) -> Rates {
        let (Some(fill), Some(vent)) = (self.known(cfg, p, Valve::Inlet), self.known(cfg, p, Valve::Exhaust)) else {
            return Rates {
                fill_least: 0.0,
                fill_most: None,
                vent_least: None,
                vent_most: 0.0,
                fill: 0.0,
                vent: 0.0,
            };
        };
        let r = |x: Option<(usize, f64)>| x.map(|(_, r)| r);
        let k = fill.k;
        // A fill's most: the learned bin next to `p` (no farther bin bounds it from above).
        // Past the unfolding range a fill slows toward the supply: a bin below bounds it too.
        let (bins, unfolded_pa) = (self.layout(cfg), RIGID_OVER_UNFOLDING * cfg.fill_check_from_pa);
        let unfolded = |x: Option<(usize, f64)>| x.filter(|&(j, _)| bins.centre(j) >= unfolded_pa);
        let (fill_least, vent_least, fill_most, vent_most) = if p >= unfolded_pa {
            (FILL_LEAST_RIGID, VENT_LEAST_RIGID, FILL_MOST_RIGID, VENT_MOST_RIGID)
        } else {
            (FILL_LEAST, VENT_LEAST, FILL_MOST, VENT_MOST)
        };
        let next = fill
            .above
            .filter(|&(j, _)| j <= k + 1)
            .or(fill.below.filter(|&(j, _)| j + 1 >= k))
            .or(unfolded(fill.below));
        Rates {
            fill_least: fill_least
                * fill
                    .between
                    .or(r(fill.below))
                    .or(self.below_first(cfg, p, fill.above))
                    .unwrap_or(0.0),
            fill_most: fill.between.or(r(next)).map(|f| fill_most * f),
            vent_least: vent
                .between
                .or(r(vent.above))
                .or(r(unfolded(vent.below)).map(|v| BEYOND * v))
                .map(|v| vent_least * v),
            vent_most: vent_most * vent.between.or(r(vent.below)).unwrap_or(0.0),
            fill: fill.between.or(r(fill.below)).or(r(fill.above)).unwrap_or(0.0),
            vent: vent.between.or(r(vent.below)).or(r(vent.above)).unwrap_or(0.0),
        }
    }

    /// A fill's rate below the lowest bin learned (`above`, within `MAX_GAP` bins), for the
    /// least air: the rate there, scaled down as the square of the way from the floor (where a
    /// film tube is flat) to it. A film tube's fill rises ever faster as it unfolds.
    fn below_first(&self, cfg: &ControlConfig, p: f64, above: Option<(usize, f64)>) -> Option<f64> {
        let bins = self.layout(cfg);
        let (j, r) = above?;
        let k = bins.index(p)?;
        let (floor, x) = (cfg.observer_floor_pa, bins.centre(j));
        (j <= k + MAX_GAP && x > floor).then(|| r * ((p - floor) / (x - floor)).clamp(0.0, 1.0).powi(2))
    }
}

/// What is known of one valve's rate around a pressure, in bin `k`.
struct Known {
    k: usize,
    between: Option<f64>,
    below: Option<(usize, f64)>,
    above: Option<(usize, f64)>,
}

/// The rates, at full opening, Pa/s, that the balance takes at one pressure: each side's,
/// and the best known (0: unknown).
pub(super) struct Rates {
    pub(super) fill_least: f64,
    pub(super) fill_most: Option<f64>,
    pub(super) vent_least: Option<f64>,
    pub(super) vent_most: f64,
    pub(super) fill: f64,
    pub(super) vent: f64,
}

/// The straight line through `(x0, y0)` and `(x1, y1)` at `x`, held at its ends.
pub(super) fn lerp(x0: f64, y0: f64, x1: f64, y1: f64, x: f64) -> f64 {
    if x1 == x0 {
        return y0;
    }
    y0 + (y1 - y0) * ((x - x0) / (x1 - x0)).clamp(0.0, 1.0)
}
