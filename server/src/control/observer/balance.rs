//! The pneumatic observer's air balance: over sliding windows, the change in a chamber's
//! reading against the change its valve commands explain.
//!
//! Each reading adds the change the valves made since the last one, twice: as the least the
//! chamber can have gained (from rates that err low for a fill and high for a vent) and as the
//! most (the other way). The totals are kept in blocks of `BLOCK_S`; at the end of each block,
//! every window from a quarter of a second to `observer_window_s` compares the smoothed
//! reading's change over the window with what the commands explain over the same span, give or
//! take `lag` blocks (a valve, a sensor and the smoothing take up to that long to show a
//! command).
//! A reading below the least is less air than the valves explain (a leak, or a sensor drifting
//! low while the loop inflates the chamber); above the most, more (an exhaust that does not
//! let out, or a sensor drifting high). Short windows see a fast fault soon; long ones see a
//! slow one that short ones would lose in the tolerance.

use super::ControlConfig;

/// The balance is kept in blocks of this long, s.
pub const BLOCK_S: f64 = 0.01;
/// Blocks kept: the longest window and the lag, at most.
const BLOCKS: usize = 360;
/// The windows judged, s (those up to `observer_window_s`).
const WINDOWS_S: [f64; 5] = [0.25, 0.5, 1.0, 2.0, 3.0];

/// One reading's change, as the valves explain it, Pa: what the inlet let in, and what the
/// exhaust let out (each at least 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// For the least the chamber can have gained (None: a valve was open where what it does is
    /// not bounded, so no window across this reading is judged on this side).
    pub least_pa: Option<(f64, f64)>,
    /// For the most it can have gained.
    pub most_pa: Option<(f64, f64)>,
    /// The air moved, by the best-known rates, in and out added: it scales the tolerance.
    pub gross_pa: f64,
}

/// The running totals at the end of a block, and the smoothed reading then.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Mark {
    least_in_pa: f64,
    least_out_pa: f64,
    most_in_pa: f64,
    most_out_pa: f64,
    gross_pa: f64,
    unbounded_least: u32,
    unbounded_most: u32,
    reading_pa: f64,
}

impl Mark {
    const ZERO: Mark = Mark {
        least_in_pa: 0.0,
        least_out_pa: 0.0,
        most_in_pa: 0.0,
        most_out_pa: 0.0,
        gross_pa: 0.0,
        unbounded_least: 0,
        unbounded_most: 0,
        reading_pa: 0.0,
    };
}

/// How the chamber stands against its valves, over the window where it strays furthest.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Judgement {
    /// The reading less the bound it strays from (negative: below the least), Pa.
    pub residual_pa: f64,
    pub tolerance_pa: f64,
    /// How far past its tolerance (1: at it) the reading strays, on its worse side.
    pub ratio: f64,
    /// How far the least stands above the reading, in the window where it stands furthest
    /// (0: nowhere above), Pa: the chamber holds at least that much more than it reads.
    pub unread_pa: f64,
    /// Whether some window has the reading below the least, or above the most, past the
    /// tolerance.
    pub low: bool,
    pub high: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Balance {
    totals: Mark,
    block_s: f64,
    marks: [Mark; BLOCKS],
    len: usize,
    at: usize,
}

impl Balance {
    pub const EMPTY: Balance = Balance {
        totals: Mark::ZERO,
        block_s: 0.0,
        marks: [Mark::ZERO; BLOCKS],
        len: 0,
        at: 0,
    };

    /// Starts again (after a gap, a fault, or a pressure the observer does not judge).
    pub fn clear(&mut self) {
        *self = Self::EMPTY;
    }

    /// Whether nothing has been added since the balance started.
    pub fn is_empty(&self) -> bool {
        self.len == 0 && self.block_s == 0.0
    }

    /// The lag, in blocks, of a command's showing in the smoothed reading.
    pub fn lag_blocks(lag_s: f64) -> usize {
        ((lag_s / BLOCK_S).ceil() as usize).min(BLOCKS / 4)
    }

    /// Whether the shortest window can be judged yet.
    pub fn judging(&self, lag: usize) -> bool {
        self.len > blocks(WINDOWS_S[0]) + lag
    }

    /// Adds a reading's step, over `span_s`, and the smoothed reading after it. At the end of a
    /// block, returns the judgement.
    pub fn add(
        &mut self,
        cfg: &ControlConfig,
        step: Step,
        span_s: f64,
        reading_pa: f64,
        lag: usize,
    ) -> Option<Judgement> {
        let t = &mut self.totals;
        match step.least_pa {
            Some((i, o)) => (t.least_in_pa, t.least_out_pa) = (t.least_in_pa + i, t.least_out_pa + o),
            None => t.unbounded_least += 1,
        }
        match step.most_pa {
            Some((i, o)) => (t.most_in_pa, t.most_out_pa) = (t.most_in_pa + i, t.most_out_pa + o),
            None => t.unbounded_most += 1,
        }
        t.gross_pa += step.gross_pa;
        t.reading_pa = reading_pa;
        self.block_s += span_s;
        if self.block_s < BLOCK_S {
            return None;
        }
        self.block_s = 0.0;
        self.at = (self.at + 1) % BLOCKS;
        self.marks[self.at] = self.totals;
        self.len = (self.len + 1).min(BLOCKS);
        Some(self.judge(cfg, lag))
    }

    /// The mark `n` blocks back (0: the newest).
    fn back(&self, n: usize) -> &Mark {
        &self.marks[(self.at + BLOCKS - n) % BLOCKS]
    }

    fn judge(&self, cfg: &ControlConfig, lag: usize) -> Judgement {
        let mut worst = Judgement::default();
        let mut first = true;
        for w in WINDOWS_S
            .into_iter()
            .filter(|&w| w <= cfg.observer_window_s.max(WINDOWS_S[0]))
        {
            let m = blocks(w);
            if self.len <= m + lag || m <= lag {
                break;
            }
            // The reading's change over the window shows the commands of a span that ends, and
            // starts, somewhere within `lag` blocks before the window's ends. The least air
            // counts what came in over the shortest such span and what went out over the
            // longest; the most, the other way.
            let (now, then) = (self.back(0), self.back(m));
            let (late, early) = (self.back(lag), self.back(m + lag));
            let measured = now.reading_pa - then.reading_pa;
            let tolerance = cfg.observer_tolerance_pa + cfg.observer_tolerance_rel * (now.gross_pa - early.gross_pa);
            let least = (late.least_in_pa - then.least_in_pa) - (now.least_out_pa - early.least_out_pa);
            let most = (now.most_in_pa - early.most_in_pa) - (late.most_out_pa - then.most_out_pa);
            // How far the reading is below the least, and above the most (negative: within).
            let below = (now.unbounded_least == early.unbounded_least).then_some(least - measured);
            worst.unread_pa = worst.unread_pa.max(below.unwrap_or(0.0));
            let above = (now.unbounded_most == early.unbounded_most).then_some(measured - most);
            for (excess, sign) in [(below, -1.0), (above, 1.0)] {
                let Some(excess) = excess else { continue };
                let ratio = excess / tolerance;
                if first || ratio > worst.ratio {
                    first = false;
                    worst.ratio = ratio;
                    worst.residual_pa = sign * excess;
                    worst.tolerance_pa = tolerance;
                }
                if ratio > 1.0 {
                    if sign < 0.0 {
                        worst.low = true;
                    } else {
                        worst.high = true;
                    }
                }
            }
        }
        worst
    }
}

fn blocks(window_s: f64) -> usize {
    (window_s / BLOCK_S).round() as usize
}
