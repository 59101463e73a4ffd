//! How late the readings show the valve commands, measured: beyond `observer_lag_s` (a valve
//! and a sensor), a remote DAQ's link adds its own delay, and a starved or congested link adds
//! far more than any fixed figure allows for. The air balance must count the commands over the
//! span a reading can show, or a vent the device has not been told of yet looks like an
//! exhaust that does not let air out.
//!
//! For each fresh reading the delay is its age when the loop takes it (`now` less its sample
//! time) and twice the gap since the reading before, less two of the loop's own periods: a
//! link that writes the outputs and then reads the inputs, over and over, delivers a command
//! up to a cycle and a write after it was left, and a reading a read after its sample. A rig
//! in the same process reads fresh every period, so there it is nothing. The figure held is the
//! largest of the last window to the one before (a stall's delay is kept for the balance's
//! longest window after it).

/// A delay longer than this is not a link's but a clock's that is not the loop's.
const MOST_S: f64 = 1.0;

/// The peak of the readings' delay over the recent windows.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ReadingDelay {
    /// The largest delay in this window and in the one before, s.
    this_s: f64,
    before_s: f64,
    /// When this window started (None: not yet).
    since_s: Option<f64>,
}

impl ReadingDelay {
    /// Notes a fresh reading sampled at `sample_s`, taken at `now_s`, `gap_s` after the one
    /// before; `period_s` is the loop's, and `window_s` how long a delay is held.
    pub fn fresh(&mut self, now_s: f64, sample_s: f64, gap_s: f64, period_s: f64, window_s: f64) {
        let since = *self.since_s.get_or_insert(now_s);
        if now_s - since >= window_s {
            self.before_s = self.this_s;
            self.this_s = 0.0;
            self.since_s = Some(now_s);
        }
        let age = (now_s - sample_s).max(0.0);
        // (`max` and `min` pass over a NaN: a reading without a stamp adds no delay.)
        let delay = (age + 2.0 * (gap_s - period_s).max(0.0)).min(MOST_S);
        self.this_s = self.this_s.max(delay);
    }

    /// The delay the balance allows for now, s.
    pub fn held_s(&self) -> f64 {
        self.this_s.max(self.before_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_readings_delay_is_held_for_a_window_and_a_same_process_rig_has_none() {
        let mut d = ReadingDelay::default();
        // Fresh every 2 ms period, taken as sampled: nothing.
        for k in 0..1000 {
            let t = k as f64 * 0.002;
            d.fresh(t, t, 0.002, 0.002, 3.0);
        }
        assert_eq!(d.held_s(), 0.0);
        // A stalled link: the next reading 150 ms after the last, 40 ms old.
        d.fresh(2.15, 2.11, 0.15, 0.002, 3.0);
        let stalled = d.held_s();
        assert!((stalled - (0.04 + 2.0 * 0.148)).abs() < 1e-9, "{stalled}");
        // Held through the next window, gone after it.
        for k in 0..3000 {
            let t = 2.2 + k as f64 * 0.002;
            d.fresh(t, t, 0.002, 0.002, 3.0);
            if t < 5.9 {
                assert_eq!(d.held_s(), stalled, "at {t}");
            }
        }
        assert_eq!(d.held_s(), 0.0);
        // A sample time on another clock is capped, never infinite.
        d.fresh(10.0, -1e9, 0.002, 0.002, 3.0);
        assert_eq!(d.held_s(), MOST_S);
        d.fresh(10.1, f64::NAN, f64::NAN, 0.002, 3.0);
        assert_eq!(d.held_s(), MOST_S);
    }
}
