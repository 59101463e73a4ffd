//! The arm's bending as the camera sees it: a second-order body behind a pure delay. It is
//! identified from the image's response to the calibration's pressure steps (nothing about the
//! robot's mechanics is configured), and the servo's predictor runs it forward.
//!
//! Each step is recorded as two time series on the loop's clock: the chamber's progress
//! through its step (0 at the start, 1 at the target), read when each frame arrives, and the
//! image's progress along the step's final shift in that frame. The model says the image shows
//! `x(t - delay)`, where `x'' = w^2 (u - x) - 2 zeta w x'`. The delay is everything between a
//! pressure reading and the frame that shows its effect: exposure, transfer, and the time the
//! frame waits for the servo. It is measured, not fitted: each frame's arrival less its capture
//! timestamp (a fitted delay trades off against the frequency, since a second-order body's
//! first motion is slow too). Frequency and damping are fitted with the delay held.

use serde::Serialize;

/// The identified body.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct BodyModel {
    /// Natural frequency of the bending at the calibration pose, Hz.
    pub frequency_hz: f64,
    /// Damping ratio.
    pub damping: f64,
    /// From a pressure reading to the frame that shows it, s.
    pub delay_s: f64,
    /// The fit's root-mean-square misfit, as a fraction of the step.
    pub fit_rms: f64,
    /// How many frames the fit used.
    pub frames: usize,
}

/// One calibration step as recorded.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepRecord {
    /// (time s, the chamber's progress through the step).
    pub input: Vec<(f64, f64)>,
    /// (time s, the image's shift from the rest frame, px).
    pub shift_px: Vec<(f64, [f64; 2])>,
    /// Per frame: its arrival less its capture timestamp, s.
    pub latency_s: Vec<f64>,
}

/// A fit worse than this (rms, fraction of the step) is no model of the body.
pub const MAX_FIT_RMS: f64 = 0.2;
/// A step the image moved less than this (px) says nothing about the body.
const MIN_STEP_PX: f64 = 3.0;
/// The search's bounds.
const FREQUENCY_HZ: (f64, f64) = (0.2, 10.0);
const DAMPING: (f64, f64) = (0.02, 2.0);
/// The simulation's time step, s.
const H: f64 = 0.001;

/// A step normalised for the fit: the input's progress, and the image's progress along the
/// final shift.
struct Normalised {
    input: Vec<(f64, f64)>,
    output: Vec<(f64, f64)>,
}

fn normalise(step: &StepRecord) -> Option<Normalised> {
    let n = step.shift_px.len();
    if n < 8 || step.input.len() < 2 {
        return None;
    }
    // The final shift: the mean of the last three frames.
    let tail = &step.shift_px[n - 3..];
    let f = [
        tail.iter().map(|s| s.1[0]).sum::<f64>() / 3.0,
        tail.iter().map(|s| s.1[1]).sum::<f64>() / 3.0,
    ];
    let f2 = f[0] * f[0] + f[1] * f[1];
    if f2.sqrt() < MIN_STEP_PX {
        return None;
    }
    let output = step
        .shift_px
        .iter()
        .map(|(t, s)| (*t, (s[0] * f[0] + s[1] * f[1]) / f2))
        .collect();
    Some(Normalised {
        input: step.input.clone(),
        output,
    })
}

/// The input at `t`, linear between samples and held beyond them.
fn input_at(input: &[(f64, f64)], t: f64, from: &mut usize) -> f64 {
    while *from + 1 < input.len() && input[*from + 1].0 <= t {
        *from += 1;
    }
    let (t0, u0) = input[*from];
    match input.get(*from + 1) {
        Some(&(t1, u1)) if t > t0 && t1 > t0 => u0 + (u1 - u0) * ((t - t0) / (t1 - t0)).min(1.0),
        _ => u0,
    }
}

/// The body's response to `step.input`, at the output's times.
fn response(w: f64, zeta: f64, delay_s: f64, step: &Normalised, out: &mut Vec<f64>) {
    out.clear();
    let t0 = step.input[0].0;
    let (mut x, mut v, mut t, mut from) = (0.0, 0.0, t0, 0);
    for &(tq, _) in &step.output {
        let until = tq - delay_s;
        while t + H <= until {
            let u = input_at(&step.input, t, &mut from);
            v += (w * w * (u - x) - 2.0 * zeta * w * v) * H;
            x += v * H;
            t += H;
        }
        out.push(if until <= t0 { 0.0 } else { x });
    }
}

/// Sum of squared misfits and the count of frames, over every step.
fn misfit(p: [f64; 3], steps: &[Normalised], scratch: &mut Vec<f64>) -> (f64, usize) {
    let w = 2.0 * std::f64::consts::PI * p[0];
    let (mut sum, mut n) = (0.0, 0);
    for s in steps {
        response(w, p[1], p[2], s, scratch);
        for (y, (_, measured)) in scratch.iter().zip(&s.output) {
            sum += (y - measured).powi(2);
            n += 1;
        }
    }
    (sum, n)
}

/// Fits the body to the recorded steps, with the measured delay: a coarse grid over frequency
/// and damping, then a pattern search from its best point. None when fewer than two steps moved the image enough,
/// or when the best fit misses by more than [`MAX_FIT_RMS`].
pub fn identify(steps: &[StepRecord]) -> Option<BodyModel> {
    let mut latency: Vec<f64> = steps
        .iter()
        .flat_map(|s| s.latency_s.iter().copied())
        .filter(|l| l.is_finite() && *l >= 0.0)
        .collect();
    latency.sort_by(f64::total_cmp);
    let delay_s = latency.get(latency.len() / 2).copied().unwrap_or(0.0);
    let steps: Vec<Normalised> = steps.iter().filter_map(normalise).collect();
    if steps.len() < 2 {
        return None;
    }
    let mut scratch = Vec::new();
    let mut cost = |p: [f64; 3]| misfit(p, &steps, &mut scratch).0;
    let mut best = ([1.0, 0.5, delay_s], f64::INFINITY);
    for i in 0..24 {
        let f = FREQUENCY_HZ.0 * (FREQUENCY_HZ.1 / FREQUENCY_HZ.0).powf(f64::from(i) / 23.0);
        for j in 0..14 {
            let zeta = DAMPING.0 * (DAMPING.1 / DAMPING.0).powf(f64::from(j) / 13.0);
            let c = cost([f, zeta, delay_s]);
            if c < best.1 {
                best = ([f, zeta, delay_s], c);
            }
        }
    }
    // Pattern search in frequency and damping, by relative steps.
    let mut step = 0.15;
    while step > 1e-3 {
        let mut improved = false;
        for axis in 0..2 {
            for sign in [-1.0, 1.0] {
                let mut p = best.0;
                p[axis] *= 1.0 + sign * step;
                p[0] = p[0].clamp(FREQUENCY_HZ.0, FREQUENCY_HZ.1);
                p[1] = p[1].clamp(DAMPING.0, DAMPING.1);
                let c = cost(p);
                if c < best.1 {
                    best = (p, c);
                    improved = true;
                }
            }
        }
        if !improved {
            step *= 0.5;
        }
    }
    let (sum, frames) = misfit(best.0, &steps, &mut Vec::new());
    let fit_rms = (sum / frames.max(1) as f64).sqrt();
    (fit_rms <= MAX_FIT_RMS).then_some(BodyModel {
        frequency_hz: best.0[0],
        damping: best.0[1],
        delay_s: best.0[2],
        fit_rms,
        frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A recorded step from a known body: the chamber fills over 0.3 s, the image shows it
    /// through the body and the delay, sampled at 30 frames/s, with a little noise.
    fn recorded(f_hz: f64, zeta: f64, delay_s: f64, direction: [f64; 2], seed: u64) -> StepRecord {
        let w = 2.0 * std::f64::consts::PI * f_hz;
        let fill = |t: f64| (t / 0.3).clamp(0.0, 1.0);
        let mut state = seed;
        let mut noise = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f64 / f64::from(1u32 << 31) - 0.5) * 0.4
        };
        let (mut x, mut v, mut t) = (0.0, 0.0, 0.0);
        let mut record = StepRecord::default();
        let mut shown = std::collections::VecDeque::new();
        for k in 0..75 {
            let tq = f64::from(k) / 30.0;
            while t < tq {
                v += (w * w * (fill(t) - x) - 2.0 * zeta * w * v) * 1e-4;
                x += v * 1e-4;
                t += 1e-4;
                shown.push_back((t, x));
            }
            while shown.len() > 1 && shown[1].0 <= tq - delay_s {
                shown.pop_front();
            }
            let seen = if tq - delay_s <= 0.0 { 0.0 } else { shown[0].1 };
            record.input.push((tq, fill(tq)));
            record
                .shift_px
                .push((tq, [direction[0] * seen + noise(), direction[1] * seen + noise()]));
            record.latency_s.push(delay_s);
        }
        record
    }

    #[test]
    fn recovers_a_known_body_and_its_delay() {
        for (f, zeta, delay) in [(1.6, 0.35, 0.05), (1.0, 0.6, 0.0), (2.4, 0.2, 0.1)] {
            let steps = [
                recorded(f, zeta, delay, [30.0, -10.0], 1),
                recorded(f, zeta, delay, [-5.0, 25.0], 2),
                recorded(f, zeta, delay, [-20.0, -15.0], 3),
            ];
            let body = identify(&steps).unwrap();
            assert!((body.frequency_hz / f - 1.0).abs() < 0.1, "{f} Hz: {body:?}");
            assert!((body.damping - zeta).abs() < 0.1, "damping {zeta}: {body:?}");
            assert!((body.delay_s - delay).abs() < 0.02, "delay {delay}: {body:?}");
            assert!(body.fit_rms < 0.05, "{body:?}");
        }
    }

    #[test]
    fn steps_that_barely_move_the_image_identify_nothing() {
        let steps = [
            recorded(1.6, 0.35, 0.05, [1.0, 0.5], 1),
            recorded(1.6, 0.35, 0.05, [0.5, 1.0], 2),
        ];
        assert_eq!(identify(&steps), None);
    }
}
