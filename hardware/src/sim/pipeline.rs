//! What happens to a rendered image between the scene and the console, as in a real camera:
//! the sensor integrates over one frame period (motion blur: the image smeared along its motion
//! over the exposure), adds noise, and the frame arrives `transfer_s` after the exposure ends,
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
    in_flight: VecDeque<InFlight>,
    rng: u64,
}

impl Pipeline {
    pub fn new(cfg: &CameraConfig) -> Self {
        Self {
            period_s: 1.0 / cfg.fps,
            transfer_s: cfg.transfer_s,
            blur: cfg.motion_blur,
            noise_std: cfg.noise_std,
            in_flight: VecDeque::new(),
            rng: 0x9E37_79B9_7F4A_7C15,
        }
    }

    /// The exposure that ends at `end_s`, whose last instant the renderer shows in `rendered`
    /// with `objects` there, sent on its way. `motion_px` is how far the image moved over the
    /// exposure (what was at p at its start is at p + motion_px at its end): with blur on, the
    /// frame is the image averaged along that path, and it and its objects are stamped at
    /// mid-exposure.
    pub fn expose(
        &mut self,
        end_s: f64,
        rendered: &[u8],
        mut objects: Vec<ObjectInfo>,
        motion_px: [f64; 2],
        width: u32,
    ) {
        let mut rgb = rendered.to_vec();
        if self.blur {
            smear(rendered, &mut rgb, width as usize, motion_px);
            for o in &mut objects {
                if let Some(p) = o.pixel.as_mut() {
                    p[0] -= 0.5 * motion_px[0];
                    p[1] -= 0.5 * motion_px[1];
                }
            }
        }
        self.add_noise(&mut rgb);
        let time_s = if self.blur { end_s - 0.5 * self.period_s } else { end_s };
        self.in_flight.push_back(InFlight {
            ready_s: end_s + self.transfer_s,
            time_s,
            rgb,
            objects,
        });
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

/// `out` = `image` averaged along `motion` back from each pixel: the exposure's start sees at
/// p what its end sees at p + motion. Up to nine samples along the path, nearest pixel each,
/// clamped at the borders.
fn smear(image: &[u8], out: &mut [u8], width: usize, motion: [f64; 2]) {
    let length = motion[0].hypot(motion[1]);
    if width == 0 || length < 0.5 || !length.is_finite() {
        return;
    }
    let height = image.len() / (3 * width);
    let n = (length.ceil() as usize + 1).clamp(2, 9);
    let offsets: Vec<(isize, isize)> = (0..n)
        .map(|k| {
            let f = k as f64 / (n - 1) as f64;
            ((motion[0] * f).round() as isize, (motion[1] * f).round() as isize)
        })
        .collect();
    let (w, h) = (width as isize, height as isize);
    for y in 0..h {
        for x in 0..w {
            let mut sum = [0u32; 3];
            for (dx, dy) in &offsets {
                let (sx, sy) = ((x + dx).clamp(0, w - 1), (y + dy).clamp(0, h - 1));
                let i = 3 * (sy * w + sx) as usize;
                for c in 0..3 {
                    sum[c] += u32::from(image[i + c]);
                }
            }
            let o = 3 * (y * w + x) as usize;
            for c in 0..3 {
                out[o + c] = ((sum[c] + n as u32 / 2) / n as u32) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(noise_std: f64) -> CameraConfig {
        CameraConfig {
            width: 4,
            height: 4,
            fps: 30.0,
            fov_rad: 2.0,
            transfer_s: 0.015,
            motion_blur: true,
            noise_std,
        }
    }

    #[test]
    fn a_frame_arrives_after_its_transfer_stamped_at_mid_exposure_and_blurred() {
        let mut p = Pipeline::new(&cfg(0.0));
        p.expose(1.0, &[0; 48], Vec::new(), [0.0; 2], 4);
        assert!(p.arrived(1.0).is_none());
        let first = p.arrived(1.015).unwrap();
        assert_eq!(first.time_s, 1.0 - 0.5 / 30.0);
        // One bright column, at x = 1 at the exposure's end, that moved 2 px left over it:
        // smeared over where it has been (x = 3, 2, 1), its object at mid-exposure.
        let mut image = vec![0u8; 48];
        for y in 0..4 {
            for c in 0..3 {
                image[3 * (4 * y + 1) + c] = 210;
            }
        }
        let objects = vec![ObjectInfo {
            name: "mark".into(),
            kind: "target",
            position_m: [0.0; 3],
            pixel: Some([1.5, 2.0]),
        }];
        p.expose(1.1, &image, objects, [-2.0, 0.0], 4);
        let second = p.arrived(1.2).unwrap();
        let row: Vec<u8> = (0..4).map(|x| second.rgb[3 * (4 + x)]).collect();
        assert_eq!(row, vec![0, 70, 70, 70], "spread along the path");
        assert_eq!(second.objects[0].pixel, Some([2.5, 2.0]));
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
