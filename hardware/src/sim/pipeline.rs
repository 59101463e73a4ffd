//! What happens to a rendered image between the scene and the console, as in a real camera:
//! the sensor integrates over one frame period (motion blur: the scene at the exposure's start
//! and end, averaged), adds noise, and the frame arrives `transfer_s` after the exposure ends,
//! stamped at mid-exposure.

use super::config::CameraConfig;
use super::scene::ObjectInfo;
use std::collections::VecDeque;

/// A frame exposed but not yet delivered.
#[derive(Debug, Clone)]
pub struct InFlight {
    /// When it arrives, on the simulator's clock, s.
    pub ready_s: f64,
    /// The middle of its exposure, s.
    pub time_s: f64,
    pub rgb: Vec<u8>,
    /// The objects' pixels at mid-exposure.
    pub objects: Vec<ObjectInfo>,
}

/// The exposure, noise and transfer stages.
#[derive(Debug, Clone)]
pub struct Pipeline {
    period_s: f64,
    transfer_s: f64,
    blur: bool,
    noise_std: f64,
    /// The scene as rendered at the previous tick: the start of this exposure.
    previous: Option<(Vec<u8>, Vec<ObjectInfo>)>,
    in_flight: VecDeque<InFlight>,
    rng: u64,
}

impl Pipeline {
    pub fn new(cfg: &CameraConfig) -> Self {
        Self { period_s: 1.0 / cfg.fps, transfer_s: cfg.transfer_s, blur: cfg.motion_blur, noise_std: cfg.noise_std, previous: None, in_flight: VecDeque::new(), rng: 0x9E37_79B9_7F4A_7C15 }
    }

    /// The exposure that ends at `end_s`, whose last instant the renderer shows in `rendered`
    /// with `objects` there; sent on its way.
    pub fn expose(&mut self, end_s: f64, rendered: &[u8], objects: Vec<ObjectInfo>) {
        let mut rgb = rendered.to_vec();
        let mut seen = objects.clone();
        if let Some((start, start_objects)) = self.previous.as_ref().filter(|(p, _)| self.blur && p.len() == rendered.len()) {
            for (out, a) in rgb.iter_mut().zip(start) {
                *out = ((u16::from(*out) + u16::from(*a) + 1) / 2) as u8;
            }
            for (o, s) in seen.iter_mut().zip(start_objects) {
                o.pixel = match (o.pixel, s.pixel) {
                    (Some(a), Some(b)) => Some([0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])]),
                    (a, _) => a,
                };
            }
        }
        self.add_noise(&mut rgb);
        self.previous = Some((rendered.to_vec(), objects));
        let time_s = if self.blur { end_s - 0.5 * self.period_s } else { end_s };
        self.in_flight.push_back(InFlight { ready_s: end_s + self.transfer_s, time_s, rgb, objects: seen });
    }

    /// The next frame that has arrived by `now_s`, if any.
    pub fn arrived(&mut self, now_s: f64) -> Option<InFlight> {
        if self.in_flight.front().is_some_and(|f| f.ready_s <= now_s + 1e-9) {
            self.in_flight.pop_front()
        } else {
            None
        }
    }

    /// Roughly Gaussian noise (the sum of four uniforms), `noise_std` grey levels.
    fn add_noise(&mut self, rgb: &mut [u8]) {
        if self.noise_std <= 0.0 {
            return;
        }
        // Four uniform bytes summed have a standard deviation of 147.8 around 510.
        let scale = (self.noise_std / 147.8) as f32;
        let mut x = self.rng;
        for px in rgb.iter_mut() {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let b = x.to_le_bytes();
            let sum = i32::from(b[0]) + i32::from(b[1]) + i32::from(b[2]) + i32::from(b[3]) - 510;
            *px = (f32::from(*px) + sum as f32 * scale).round().clamp(0.0, 255.0) as u8;
        }
        self.rng = x;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(noise_std: f64) -> CameraConfig {
        CameraConfig { width: 4, height: 4, fps: 30.0, fov_rad: 2.0, transfer_s: 0.015, motion_blur: true, noise_std }
    }

    #[test]
    fn a_frame_arrives_after_its_transfer_stamped_at_mid_exposure_and_blurred() {
        let mut p = Pipeline::new(&cfg(0.0));
        p.expose(1.0, &[0; 48], Vec::new());
        assert!(p.arrived(1.0).is_none());
        let first = p.arrived(1.015).unwrap();
        assert_eq!(first.time_s, 1.0 - 0.5 / 30.0);
        p.expose(1.0 + 1.0 / 30.0, &[200; 48], Vec::new());
        let second = p.arrived(1.1).unwrap();
        assert!(second.rgb.iter().all(|&v| v == 100), "the exposure's start and end, averaged");
    }

    #[test]
    fn noise_has_the_configured_spread() {
        let mut p = Pipeline::new(&cfg(3.0));
        let mut rgb = vec![128u8; 30_000];
        p.add_noise(&mut rgb);
        let n = rgb.len() as f64;
        let mean = rgb.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let std = (rgb.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!((mean - 128.0).abs() < 0.2, "{mean}");
        assert!((std - 3.0).abs() < 0.3, "{std}");
    }
}
