//! The fast renderer against the reference raycaster, the ground truth: the same frames of a
//! move (the arm swinging and ringing down, so standing and moving poses both), through the
//! camera's whole pipeline with its noise off, frame by frame.
#![allow(clippy::unwrap_used)]

mod common;

use softarm_hardware::rig::{Camera, Clock, Frame, Pneumatics, ValveCommand, VirtualClock};
use softarm_hardware::sim::SimHandle;

/// The frames of an open-loop move: sPAM 1 then sPAM 2 filled at full opening for 0.3 s, each
/// followed by a ring-down, as `softarm bench sim` records.
fn frames(reference: bool) -> Vec<Frame> {
    let mut config = common::default_sim();
    config.camera.noise_std = 0.0;
    let clock = VirtualClock::new();
    let model = common::model();
    let mut sim = SimHandle::new(&model, &config, clock.clone());
    sim.lock().set_static([model.nominal_backbone_pa(), 0.0, 0.0, 0.0]);
    let mut camera = sim.camera();
    camera.reference = reference;
    let mut out = Vec::new();
    let mut frame = Frame::default();
    while clock.now_s() < 2.4 {
        clock.advance(0.002);
        let t = clock.now_s() % 1.2;
        let mut commands = [ValveCommand::HOLD; 4];
        if t < 0.3 {
            let chamber = if clock.now_s() < 1.2 { 1 } else { 2 };
            commands[chamber] = ValveCommand {
                inlet: 1.0,
                exhaust: 0.0,
            };
        }
        sim.write_valves(&commands).unwrap();
        if camera.grab(&mut frame).unwrap() {
            out.push(frame.clone());
        }
    }
    out
}

#[test]
fn the_fast_renderer_matches_the_reference_raycaster_on_every_frame_of_a_move() {
    let (fast, truth) = (frames(false), frames(true));
    assert_eq!(fast.len(), truth.len());
    assert!(fast.len() >= 60, "{} frames", fast.len());
    let mut worst = (f64::INFINITY, 0.0f64);
    for (k, (a, b)) in fast.iter().zip(&truth).enumerate() {
        assert_eq!(a.time_s, b.time_s);
        let n = a.rgb.len() as f64;
        let (mut sq, mut abs) = (0.0, 0.0);
        for (&x, &y) in a.rgb.iter().zip(&b.rgb) {
            let d = f64::from(x) - f64::from(y);
            sq += d * d;
            abs += d.abs();
        }
        let (mse, mad) = (sq / n, abs / n);
        let psnr = if mse == 0.0 {
            f64::INFINITY
        } else {
            10.0 * (255.0 * 255.0 / mse).log10()
        };
        assert!(
            psnr >= 30.0 && mad < 3.0,
            "frame {k} at {:.3} s: PSNR {psnr:.1} dB, mean |difference| {mad:.2}",
            a.time_s
        );
        worst = (worst.0.min(psnr), worst.1.max(mad));
    }
    eprintln!(
        "worst frame: PSNR {:.1} dB, mean |difference| {:.3} grey levels",
        worst.0, worst.1
    );
}
