//! A stuck sensor told from a live one by its own noise: how often a reading repeats the one
//! before, learned while the sensor works, says how long a run of repeats a live sensor makes.

/// How many fresh readings the repeat rate is learned over (an exponential window): 10 s at
/// 500 Hz.
pub const WINDOW: f64 = 5000.0;
/// Fresh readings at rest before the rate is trusted: 2 s at 500 Hz.
pub const LEARN: u32 = 1000;
/// The chance, for a live sensor, of a run as long as the one that is called stuck.
pub const FALSE_ALARM: f64 = 1e-12;
/// A run must also last this long, s, by the readings' own stamps: a DAQ, or a rig's process,
/// that stalls for a moment on a loaded machine is polled for its last values meanwhile.
pub const MIN_RUN_S: f64 = 0.1;
/// A sensor whose readings repeat more often than this (a quiet sensor on a coarse converter,
/// or a DAQ that samples slower than the loop reads) is too quiet to judge by its noise.
pub const MAX_REPEAT: f64 = 0.5;

/// Where a sensor's stuck rule stands: still learning its noise, off (the sensor repeats itself
/// more than [`MAX_REPEAT`] of the time: quieter than its converter's step, or noise-free), or
/// calling a run of this many identical fresh readings frozen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum StuckRule {
    #[default]
    Learning,
    Off,
    After(u32),
}

impl StuckRule {
    /// As the diagnostics say it: `learning`, `on` or `off`.
    pub fn name(&self) -> &'static str {
        match self {
            StuckRule::Learning => "learning",
            StuckRule::Off => "off",
            StuckRule::After(_) => "on",
        }
    }

    /// With the rule on, the run it calls frozen.
    pub fn repeats(&self) -> Option<u32> {
        match self {
            StuckRule::After(k) => Some(*k),
            _ => None,
        }
    }
}

/// One sensor's runs of identical fresh readings, and how often a run goes on.
#[derive(Debug, Clone, Copy, Default)]
pub struct SensorRuns {
    last: Option<f64>,
    /// Identical fresh readings in a row, up to the newest, and the stamp of the first.
    run: u32,
    run_since_s: f64,
    /// Over the window: readings that followed a repeat, and those that repeated again.
    followed_repeat: f64,
    repeated_again: f64,
    seen: u32,
    /// The newest reading's stamp.
    last_s: f64,
}

impl SensorRuns {
    /// A fresh reading, sampled at `time_s`. `learn`: the sensor is taken as live (its valves
    /// shut, no stuck fault), so the reading teaches the repeat rate.
    pub fn observe(&mut self, value: f64, time_s: f64, learn: bool) {
        let repeat = self.last == Some(value);
        if learn {
            let keep = 1.0 - 1.0 / WINDOW;
            if self.run > 0 {
                self.followed_repeat = self.followed_repeat * keep + 1.0;
                self.repeated_again = self.repeated_again * keep + f64::from(u8::from(repeat));
            }
            self.seen = self.seen.saturating_add(1);
        }
        if repeat {
            self.run = self.run.saturating_add(1);
        } else {
            self.run = 0;
            self.run_since_s = time_s;
        }
        self.last = Some(value);
        self.last_s = time_s;
    }

    /// Whether the run up to the newest reading is longer than a live sensor makes (see
    /// [`Self::stuck_after`]) and has lasted [`MIN_RUN_S`].
    pub fn stuck(&self) -> bool {
        self.stuck_after()
            .is_some_and(|k| self.run >= k && self.last_s - self.run_since_s >= MIN_RUN_S)
    }

    /// The run of repeats that a live sensor makes with a chance below [`FALSE_ALARM`]: a run
    /// goes on with the learned chance p, so n repeats in a row have p^n. None until learned,
    /// or for a sensor too quiet to judge so.
    pub fn stuck_after(&self) -> Option<u32> {
        self.rule().repeats()
    }

    /// Where the rule stands now.
    pub fn rule(&self) -> StuckRule {
        if self.seen < LEARN {
            return StuckRule::Learning;
        }
        stuck_after(self.repeat_rate()).map_or(StuckRule::Off, StuckRule::After)
    }

    /// The chance that a run of repeats goes on, as learned so far. (Laplace's rule: a sensor
    /// that has not repeated twice yet is not taken as p = 0.)
    pub fn repeat_rate(&self) -> f64 {
        (self.repeated_again + 1.0) / (self.followed_repeat + 2.0)
    }

    /// Started from a repeat rate measured before (`softarm doctor`'s, at rest: the key
    /// `control.sensor_repeat_rate`), as if [`LEARN`] readings had taught it: judged from the
    /// first reading, and still learning.
    pub fn with_prior(repeat: f64) -> Self {
        let n = f64::from(LEARN);
        Self {
            followed_repeat: n,
            repeated_again: repeat.clamp(0.0, 1.0) * n,
            seen: LEARN,
            ..Self::default()
        }
    }

    /// The run so far.
    pub fn run(&self) -> u32 {
        self.run
    }

    /// Forgets the value (a sensor that read invalid or was reset starts its run again); the
    /// learned rate is kept.
    pub fn restart(&mut self) {
        self.last = None;
        self.run = 0;
    }
}

/// The run of repeats that calls a sensor stuck when a run goes on with chance `repeat` (none:
/// too quiet to judge by its noise).
pub fn stuck_after(repeat: f64) -> Option<u32> {
    if !(repeat > 0.0 && repeat <= MAX_REPEAT) {
        return None;
    }
    Some((FALSE_ALARM.ln() / repeat.ln()).ceil() as u32)
}

/// Fresh readings a noise measurement needs before it gives a repeat rule.
pub const MIN_MEASURED: usize = 50;

/// A sensor's noise, measured from its fresh readings at rest (`softarm doctor`): the spread,
/// the converter's step where one shows, the noise in those steps, and the repeat rule it gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    pub sigma_pa: f64,
    /// The smallest change between two readings, Pa (none if none changed).
    pub step_pa: Option<f64>,
    pub repeat_rate: f64,
    pub stuck_after: Option<u32>,
}

impl Noise {
    pub fn measure(readings: &[f64]) -> Self {
        let n = readings.len().max(1) as f64;
        let mean = readings.iter().sum::<f64>() / n;
        let sigma_pa = (readings.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
        let step_pa = readings
            .windows(2)
            .map(|w| (w[1] - w[0]).abs())
            .filter(|d| *d > 0.0)
            .min_by(f64::total_cmp);
        let mut runs = SensorRuns::default();
        for (i, r) in readings.iter().enumerate() {
            runs.observe(*r, i as f64, true);
        }
        // Too few to tell a rate by: not judged.
        let repeat_rate = if readings.len() < MIN_MEASURED {
            1.0
        } else {
            runs.repeat_rate()
        };
        Self {
            sigma_pa,
            step_pa,
            repeat_rate,
            stuck_after: stuck_after(repeat_rate),
        }
    }

    /// The noise in converter steps (none where no step showed).
    pub fn codes(&self) -> Option<f64> {
        self.step_pa.map(|q| self.sigma_pa / q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 12-bit reading of `pa` with Gaussian-ish noise of `sigma_codes` (the sum of 12 uniforms),
    /// 27 Pa a code, from a fixed xorshift seed.
    fn reader(sigma_codes: f64) -> impl FnMut(f64) -> f64 {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        move |pa| {
            let mut sum = 0.0;
            for _ in 0..12 {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                sum += (x >> 11) as f64 / (1u64 << 53) as f64;
            }
            let code = (pa / 27.0 + (sum - 6.0) * sigma_codes).round();
            code * 27.0
        }
    }

    #[test]
    fn a_noisy_sensor_that_stops_changing_is_stuck_once_its_run_has_lasted_a_tenth_of_a_second() {
        let mut read = reader(2.2);
        let mut s = SensorRuns::default();
        let (mut t, mut longest) = (0.0, 0);
        for _ in 0..20 * 500 {
            t += 0.002;
            s.observe(read(5000.0), t, true);
            longest = longest.max(s.run());
            assert!(!s.stuck());
        }
        let k = s.stuck_after().unwrap();
        assert!((8..=40).contains(&k), "{k}");
        assert!(longest < k, "a live run of {longest} against {k}");
        let value = read(5000.0);
        let took = (1..1000)
            .find(|_| {
                t += 0.002;
                s.observe(value, t, false);
                s.stuck()
            })
            .unwrap();
        // k readings come sooner at 500 Hz: it is MIN_RUN_S that calls it (the first stuck
        // reading repeats the one before it only by chance).
        assert!((50..=52).contains(&took), "stuck after {took} readings, k = {k}");
    }

    #[test]
    fn a_sensor_too_quiet_for_its_converter_is_not_judged_by_its_noise() {
        let mut read = reader(0.2);
        let mut s = SensorRuns::default();
        for i in 0..20 * 500 {
            s.observe(read(5000.0), f64::from(i) * 0.002, true);
        }
        assert_eq!(s.stuck_after(), None);
    }

    #[test]
    fn the_noise_measured_at_rest_gives_the_rule_the_loop_learns() {
        let mut read = reader(2.2);
        let readings: Vec<f64> = (0..1000).map(|_| read(5000.0)).collect();
        let noise = Noise::measure(&readings);
        assert_eq!(noise.step_pa, Some(27.0));
        let codes = noise.codes().unwrap();
        assert!((1.8..2.6).contains(&codes), "{codes} codes");
        let mut learned = SensorRuns::default();
        for (i, r) in readings.iter().enumerate() {
            learned.observe(*r, f64::from(i as u32) * 0.002, true);
        }
        assert_eq!(noise.stuck_after, learned.stuck_after());
        // Started from it, the loop judges from the first reading, by the same run.
        let started = SensorRuns::with_prior(noise.repeat_rate);
        let k = started.stuck_after().unwrap();
        assert!(
            k.abs_diff(noise.stuck_after.unwrap()) <= 1,
            "{k} against {:?}",
            noise.stuck_after
        );
        // Under a code, the rule is off.
        let mut quiet = reader(0.2);
        let readings: Vec<f64> = (0..1000).map(|_| quiet(5000.0)).collect();
        assert_eq!(Noise::measure(&readings).stuck_after, None);
        assert_eq!(
            SensorRuns::with_prior(Noise::measure(&readings).repeat_rate).stuck_after(),
            None
        );
    }

    #[test]
    fn the_rule_is_learning_then_on_for_a_noisy_sensor_and_off_for_a_quiet_one() {
        for (sigma, after) in [(2.2, true), (0.2, false)] {
            let mut read = reader(sigma);
            let mut s = SensorRuns::default();
            for i in 0..LEARN {
                assert_eq!(s.rule(), StuckRule::Learning);
                s.observe(read(5000.0), f64::from(i) * 0.002, true);
            }
            match s.rule() {
                StuckRule::After(k) => assert!(after && Some(k) == s.stuck_after(), "{sigma}: {k}"),
                StuckRule::Off => assert!(!after && s.stuck_after().is_none(), "{sigma}"),
                StuckRule::Learning => panic!("{sigma}: still learning after {LEARN} readings"),
            }
        }
    }

    #[test]
    fn nothing_is_judged_before_the_rate_is_learned() {
        let mut read = reader(2.2);
        let mut s = SensorRuns::default();
        for i in 0..LEARN - 1 {
            s.observe(read(5000.0), f64::from(i) * 0.002, true);
        }
        assert_eq!(s.stuck_after(), None);
    }
}
