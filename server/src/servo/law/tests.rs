//! The law on linear plants, frame by frame.
use super::*;

fn cfg() -> ServoConfig {
    ServoConfig {
        law: super::super::LawKind::Ibvs,
        gain_at_zero: 0.6,
        gain_at_infinity: 0.3,
        gain_slope: 0.01,
        max_step_pa: 2000.0,
        lead_pa: 1e9,
        min_pressure_pa: 0.0,
        settle_fraction: 0.05,
        settle_frames: 5,
        settle_floor_px: 1.0,
        broyden_rate: 0.3,
        broyden_min_step_pa: 100.0,
        pressure_filter: 0.5,
        calibration_step_pa: 3000.0,
        calibration_settle_s: 2.0,
        default_box_px: 40,
        calibrate_at_start: false,
        tracker: crate::vision::tracker::TrackerKind::Template,
        model_jacobian: false,
        motion_gate_px_s: 0.0,
    }
}

#[test]
fn converges_on_a_linear_plant_and_keeps_the_smallest_pressure_at_zero() {
    // Three sPAMs at 120 degrees, 0.02 px/Pa.
    let j = Matrix2x3::new(0.02, -0.01, -0.01, 0.0, 0.0173, -0.0173);
    let mut law = ServoLaw::new(
        ImageJacobian {
            px_per_pa: j,
            at_pa: [0.0; 3],
        },
        [320.0, 240.0],
        [0.0; 3],
        25_000.0,
    );
    let start = Vector2::new(400.0, 180.0);
    let mut state = ServoState::Tracking;
    for _ in 0..60 {
        let s = start + j * Vector3::from(law.pressures_pa());
        state = law.step(&cfg(), Some([s[0], s[1]]), None).state;
    }
    let s = start + j * Vector3::from(law.pressures_pa());
    assert!((s - Vector2::new(320.0, 240.0)).norm() < 1.0);
    assert_eq!(state, ServoState::Settled);
    assert!(law.pressures_pa().contains(&0.0) && law.pressures_pa().iter().all(|p| *p >= 0.0));
    assert!(law.step(&cfg(), None, None).state == ServoState::Lost);
}

#[test]
fn broyden_corrects_a_wrong_jacobian() {
    let truth = Matrix2x3::new(0.02, -0.01, -0.01, 0.0, 0.0173, -0.0173);
    let wrong = truth * 1.6;
    let mut law = ServoLaw::new(
        ImageJacobian {
            px_per_pa: wrong,
            at_pa: [0.0; 3],
        },
        [320.0, 240.0],
        [0.0; 3],
        25_000.0,
    );
    let start = Vector2::new(420.0, 300.0);
    for _ in 0..80 {
        let s = start + truth * Vector3::from(law.pressures_pa());
        let p = law.pressures_pa();
        law.step(&cfg(), Some([s[0], s[1]]), Some(p));
    }
    let s = start + truth * Vector3::from(law.pressures_pa());
    assert!((s - Vector2::new(320.0, 240.0)).norm() < 1.0);
    assert!(law.broyden_updates > 0);
}

#[test]
fn the_gain_backs_off_when_a_delay_makes_the_loop_overshoot() {
    // Full gain on a plant whose image answers three frames late: z^4 - z^3 + 1 has roots
    // outside the unit circle, so a fixed gain of 1 oscillates ever wider.
    let c = ServoConfig {
        gain_at_zero: 1.0,
        gain_at_infinity: 1.0,
        max_step_pa: 1e9,
        broyden_rate: 0.0,
        ..cfg()
    };
    let j = Matrix2x3::new(0.02, -0.01, -0.01, 0.0, 0.0173, -0.0173);
    let mut law = ServoLaw::new(
        ImageJacobian {
            px_per_pa: j,
            at_pa: [5000.0; 3],
        },
        [320.0, 240.0],
        [5000.0; 3],
        25_000.0,
    );
    let start = Vector2::new(380.0, 200.0);
    let mut applied = std::collections::VecDeque::from(vec![Vector3::from([5000.0; 3]); 3]);
    let mut last = f64::INFINITY;
    for _ in 0..400 {
        let p = applied.pop_front().unwrap();
        let s = start + j * p;
        last = (s - Vector2::new(320.0, 240.0)).norm();
        law.step(&c, Some([s[0], s[1]]), None);
        applied.push_back(Vector3::from(law.pressures_pa()));
    }
    assert!(last < 0.5, "it converged: {last} px left");
    assert!(law.gain_scale < 1.0 && law.gain_scale >= MIN_GAIN_SCALE);
}

#[test]
fn broyden_learns_the_plant_between_rests_even_when_the_image_lags() {
    // The image answers three frames late. Secants between consecutive frames would see
    // pressure change with no image motion; the secant between two rests is the plant's.
    let c = ServoConfig {
        broyden_rate: 1.0,
        ..cfg()
    };
    let truth = Matrix2x3::new(0.02, -0.01, -0.01, 0.0, 0.0173, -0.0173);
    let start_pa = [2000.0; 3];
    let mut law = ServoLaw::new(
        ImageJacobian {
            px_per_pa: truth * 1.6,
            at_pa: start_pa,
        },
        [320.0, 240.0],
        start_pa,
        25_000.0,
    );
    let start = Vector2::new(380.0, 270.0);
    let mut applied = std::collections::VecDeque::from(vec![Vector3::from(start_pa); 3]);
    for _ in 0..150 {
        let p = applied.pop_front().unwrap();
        let s = start + truth * (p - Vector3::from(start_pa));
        law.step(&c, Some([s[0], s[1]]), Some(p.into()));
        applied.push_back(Vector3::from(law.pressures_pa()));
    }
    assert_eq!(law.broyden_updates, 1, "one update, at the rest after the move");
    let moved = (Vector3::from(law.pressures_pa()) - Vector3::from(start_pa)).normalize();
    let along = (law.jacobian.px_per_pa - truth) * moved;
    assert!(
        along.norm() < 0.05 * (truth * moved).norm(),
        "J along the move is the plant's: off by {along}"
    );
}

#[test]
fn the_motion_gate_holds_the_command_while_the_image_sweeps() {
    // The feature sweeps towards the centre at 10 px a frame with the pressures fixed (the
    // arm still swinging from an earlier push). Ungated, the law keeps pushing on the error;
    // gated at 150 px/s (5 px a frame), the gain is 1 / (1 + 2^2) of that.
    let j = Matrix2x3::new(0.02, -0.01, -0.01, 0.0, 0.0173, -0.0173);
    let push = |gate: f64| {
        let c = ServoConfig {
            motion_gate_px_s: gate,
            max_step_pa: 1e9,
            broyden_rate: 0.0,
            ..cfg()
        };
        let mut law = ServoLaw::new(
            ImageJacobian {
                px_per_pa: j,
                at_pa: [3000.0; 3],
            },
            [320.0, 240.0],
            [3000.0; 3],
            25_000.0,
        );
        law.set_frame_period(1.0 / 30.0);
        let mut moved = 0.0;
        for k in 0..8 {
            let before = Vector3::from(law.pressures_pa());
            let u = 420.0 - 10.0 * f64::from(k);
            law.step(&c, Some([u, 240.0]), Some([3000.0; 3]));
            if k >= 3 {
                moved += (Vector3::from(law.pressures_pa()) - before).norm();
            }
        }
        moved
    };
    let (free, gated) = (push(0.0), push(150.0));
    assert!(
        gated < 0.3 * free,
        "gated the command moved {gated:.0} Pa, ungated {free:.0} Pa"
    );
}

#[test]
fn adaptive_gain_falls_from_zero_to_infinity() {
    let c = cfg();
    assert!((c.gain(0.0) - 0.6).abs() < 1e-12);
    assert!(c.gain(50.0) < c.gain(0.0) && c.gain(1e6) - 0.3 < 1e-9);
}

#[test]
fn under_the_planning_law_the_corrections_leave_the_level_alone() {
    // A pick and place's approach: the servo holds a feature while the backbone softens step
    // by step, so the image jumps the same way at each step, faster than the servo settles.
    // This J's null space is not equal pressures (as the calibrated one's is not), so J+ puts
    // some equal pressure in each correction; a level that only the floor and the settle may
    // change took it all. The planning law has handed over (its curves are unknown here, so it
    // planned nothing and "ibvs" has the target from the first frame): the corrections change
    // no chamber's pressure on average while none is at the floor.
    let j = Matrix2x3::new(0.02, -0.01, -0.004, 0.002, 0.0173, -0.0173);
    let c = ServoConfig {
        law: super::super::LawKind::Plan,
        min_pressure_pa: 1500.0,
        broyden_rate: 0.0,
        ..cfg()
    };
    let start = [6000.0, 7000.0, 8000.0];
    let body = BodyModel {
        frequency_hz: 3.0,
        damping: 0.7,
        delay_s: 0.0,
        fit_rms: 0.01,
        frames: 100,
    };
    let loop_ = super::super::plan::PressureLoop {
        kp_per_pa: 1e-3,
        lag_s: 0.03,
    };
    let mut law = ServoLaw::new(
        ImageJacobian {
            px_per_pa: j,
            at_pa: start,
        },
        [320.0, 240.0],
        start,
        25_000.0,
    )
    .with_body(Some(body))
    .with_planner(Default::default(), loop_);
    law.set_frame_period(1.0 / 30.0);
    let origin = Vector2::new(320.0, 240.0) - j * Vector3::from(start);
    let mut error = f64::INFINITY;
    for k in 0..60 {
        // 3 px every 3 frames: the servo follows it, out of its band.
        let sag = Vector2::new(3.0, -1.2) * f64::from(k / 3);
        let p = Vector3::from(law.pressures_pa());
        let s = origin + sag + j * p;
        let step = law.step(&c, Some([s[0], s[1]]), Some(p.into()));
        assert_ne!(step.state, ServoState::Settled, "frame {k}");
        error = step.error_px[0].hypot(step.error_px[1]);
    }
    assert!(law.planner.as_ref().is_some_and(|p| p.handed_over()));
    let p = Vector3::from(law.pressures_pa());
    assert!(p.min() > 1500.0, "a chamber reached the floor: {p:?}");
    assert!(
        (p.mean() - 7000.0).abs() < 5.0,
        "the mean pressure moved {:.0} Pa over the sag ({p:?})",
        p.mean() - 7000.0
    );
    assert!(error < 6.0, "the servo did not follow the sag: {error:.1} px");
}

/// The body model stays finite and comes to its input for any body and any gap between frames:
/// a stiff, overdamped fit (9.8 Hz, damping 2, as identified beside a loaded machine) and frames
/// up to a second apart made the forward step it replaced diverge to NaN.
#[test]
fn the_body_model_is_stable_for_a_stiff_body_and_frames_far_apart() {
    use nalgebra::Vector3;
    let u = Vector3::new(11_000.0, 1600.0, 1500.0);
    for (hz, damping) in [(9.8, 2.0), (10.0, 0.02), (0.2, 0.35), (1.6, 0.35)] {
        for dt in [1.0 / 30.0, 0.1, 0.3, 0.99] {
            let w = 2.0 * std::f64::consts::PI * hz;
            let (mut x, mut v) = (Vector3::new(13_500.0, 1500.0, 1500.0), Vector3::zeros());
            for _ in 0..2000 {
                (x, v) = super::body_step(x, v, u, w, damping, dt);
                assert!(
                    x.iter().chain(v.iter()).all(|e| e.is_finite()),
                    "{hz} Hz, {damping}, {dt} s: {x:?} {v:?}"
                );
            }
            assert!((x - u).norm() < 1.0, "{hz} Hz, {damping}, {dt} s: {x:?}");
        }
    }
    // At the camera's rate, a lightly damped body still swings past its input, as it should.
    let w = 2.0 * std::f64::consts::PI * 1.6;
    let (mut x, mut v) = (Vector3::zeros(), Vector3::zeros());
    let mut most: f64 = 0.0;
    for _ in 0..60 {
        (x, v) = super::body_step(x, v, Vector3::new(1.0, 1.0, 1.0), w, 0.35, 1.0 / 30.0);
        most = most.max(x[0]);
    }
    assert!(most > 1.2, "the swing peaked at {most}");
}
