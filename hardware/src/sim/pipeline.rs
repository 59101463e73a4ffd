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
    in_flight: VecDeque<InFlight>,
    /// The noise's generators: independent xorshift32 streams, stepped together.
    rng: [u32; NOISE_LANES],
    /// The noise's draws ([`noise_table`]); empty without noise.
    noise: Vec<i16>,
}

/// How many streams draw the noise table.
const NOISE_LANES: usize = 16;

impl Pipeline {
    pub fn new(cfg: &CameraConfig) -> Self {
        // Distinct, nonzero seeds: the golden ratio's multiples, odd.
        let mut rng = std::array::from_fn(|l| 0x9E37_79B9u32.wrapping_mul(2 * l as u32 + 1) | 1);
        Self {
            period_s: 1.0 / cfg.fps,
            transfer_s: cfg.transfer_s,
            blur: cfg.motion_blur,
            noise: noise_table(cfg.noise_std, &mut rng),
            in_flight: VecDeque::new(),
            rng,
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

    /// Roughly Gaussian noise (the sum of four uniforms), `noise_std` grey levels, added to
    /// every channel: runs of [`NOISE_RUN`] channels each take the next run of a table of
    /// such draws ([`noise_table`]) from a point drawn anew for every run of every frame, so
    /// that a channel costs a saturating add. (A pixel's noise is then a fresh draw of the
    /// same spread in every frame; what it shares with its neighbours is their order in the
    /// table, not their values.)
    fn add_noise(&mut self, rgb: &mut [u8]) {
        if self.noise.is_empty() {
            return;
        }
        let starts = (self.noise.len() - NOISE_RUN) as u32;
        for chunk in rgb.chunks_mut(NOISE_RUN) {
            let x = &mut self.rng[0];
            *x ^= *x << 13;
            *x ^= *x >> 17;
            *x ^= *x << 5;
            let from = (*x % starts) as usize;
            for (px, &n) in chunk.iter_mut().zip(&self.noise[from..from + NOISE_RUN]) {
                *px = i16::from(*px).wrapping_add(n).clamp(0, 255) as u8;
            }
        }
    }
}

/// How many channels take one run of the noise table, and how long the table is.
const NOISE_RUN: usize = 1024;
const NOISE_TABLE: usize = 1 << 17;

/// [`NOISE_TABLE`] draws of roughly Gaussian noise of `std` grey levels, rounded: each the four
/// bytes of one 32-bit xorshift draw summed (a standard deviation of 147.8 around 510), scaled
/// in 16.16 fixed point. Empty when `std` is not positive.
fn noise_table(std: f64, rng: &mut [u32; NOISE_LANES]) -> Vec<i16> {
    if std.is_nan() || std <= 0.0 {
        return Vec::new();
    }
    // std is at most 64 (the config's bound): 510 times this fits an i32.
    let scale = (std / 147.8 * 65_536.0).round() as i32;
    let mut table = Vec::with_capacity(NOISE_TABLE);
    while table.len() < NOISE_TABLE {
        for v in rng.iter_mut() {
            *v ^= *v << 13;
            *v ^= *v >> 17;
            *v ^= *v << 5;
            let sum = (*v & 0xff) + (*v >> 8 & 0xff) + (*v >> 16 & 0xff) + (*v >> 24);
            table.push((((sum as i32 - 510) * scale + 32_768) >> 16) as i16);
        }
    }
    table
}

/// `out` = `image` averaged along `motion` back from each pixel: the exposure's start sees at
/// p what its end sees at p + motion. Up to nine samples along the path, nearest pixel each,
/// clamped at the borders. Summed a row at a time, one sample offset after another.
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
    let stride = 3 * width;
    // (sum + n / 2) / n for sums up to 9 * 255, as a multiply and a shift: exact there, since
    // the reciprocal's error moves a quotient by under 0.04 and its fraction is at most 8/9.
    let (half, reciprocal) = (n as u32 / 2, 65_536u32.div_ceil(n as u32));
    // Nine samples of 255 fit a u16: twice the lanes of a u32 per instruction.
    let mut sum = vec![0u16; stride];
    for y in 0..h {
        sum.fill(0);
        for &(dx, dy) in &offsets {
            let sy = (y + dy).clamp(0, h - 1) as usize;
            let row = &image[sy * stride..(sy + 1) * stride];
            // The pixels whose source x + dx lies in the image, and those clamped to an edge.
            let (x0, x1) = ((-dx).clamp(0, w) as usize, (w - dx).clamp(0, w) as usize);
            let edge = |x: usize| 3 * (x as isize + dx).clamp(0, w - 1) as usize;
            for x in (0..x0).chain(x1.max(x0)..width) {
                let s = edge(x);
                for c in 0..3 {
                    sum[3 * x + c] = sum[3 * x + c].wrapping_add(u16::from(row[s + c]));
                }
            }
            if x1 > x0 {
                let from = (3 * x0 as isize + 3 * dx) as usize;
                let src = &row[from..from + 3 * (x1 - x0)];
                for (acc, &v) in sum[3 * x0..3 * x1].iter_mut().zip(src) {
                    // At most nine samples of 255: no wrap (and no overflow check in the loop).
                    *acc = acc.wrapping_add(u16::from(v));
                }
            }
        }
        let dst = &mut out[y as usize * stride..(y as usize + 1) * stride];
        for (o, &acc) in dst.iter_mut().zip(&sum) {
            *o = (u32::from(acc).wrapping_add(half).wrapping_mul(reciprocal) >> 16) as u8;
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

    /// The smear as first written, pixel by pixel: what the row-wise one must equal.
    fn smear_by_pixel(image: &[u8], out: &mut [u8], width: usize, motion: [f64; 2]) {
        let length = motion[0].hypot(motion[1]);
        if length < 0.5 {
            return;
        }
        let height = image.len() / (3 * width);
        let n = (length.ceil() as usize + 1).clamp(2, 9);
        let (w, h) = (width as isize, height as isize);
        for y in 0..h {
            for x in 0..w {
                let mut sum = [0u32; 3];
                for k in 0..n {
                    let f = k as f64 / (n - 1) as f64;
                    let (dx, dy) = ((motion[0] * f).round() as isize, (motion[1] * f).round() as isize);
                    let (sx, sy) = ((x + dx).clamp(0, w - 1), (y + dy).clamp(0, h - 1));
                    for c in 0..3 {
                        sum[c] += u32::from(image[3 * (sy * w + sx) as usize + c]);
                    }
                }
                for c in 0..3 {
                    out[3 * (y * w + x) as usize + c] = ((sum[c] + n as u32 / 2) / n as u32) as u8;
                }
            }
        }
    }

    #[test]
    fn the_row_wise_smear_is_the_pixel_by_pixel_one() {
        let (w, h) = (37, 23);
        let image: Vec<u8> = (0..w * h * 3).map(|i| ((i * 7919 + i / 5 * 31) % 256) as u8).collect();
        for motion in [
            [0.0, 0.0],
            [0.6, 0.0],
            [-2.0, 0.0],
            [3.3, -1.2],
            [-7.9, 6.4],
            [40.0, 0.5],
            [0.0, -30.0],
        ] {
            let (mut fast, mut slow) = (image.clone(), image.clone());
            smear(&image, &mut fast, w, motion);
            smear_by_pixel(&image, &mut slow, w, motion);
            assert_eq!(fast, slow, "{motion:?}");
        }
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

    #[test]
    fn each_frame_draws_its_own_noise() {
        let mut p = Pipeline::new(&cfg(3.0));
        let (mut a, mut b) = (vec![128u8; 300_000], vec![128u8; 300_000]);
        p.add_noise(&mut a);
        p.add_noise(&mut b);
        let d = |v: u8| f64::from(v) - 128.0;
        let (ab, aa, bb) = a.iter().zip(&b).fold((0.0, 0.0, 0.0), |(ab, aa, bb), (&x, &y)| {
            (ab + d(x) * d(y), aa + d(x) * d(x), bb + d(y) * d(y))
        });
        let correlation = ab / (aa * bb).sqrt();
        assert!(correlation.abs() < 0.02, "{correlation}");
        // Neighbours along the image are independent too.
        let next = a.windows(2).map(|w| d(w[0]) * d(w[1])).sum::<f64>() / aa;
        assert!(next.abs() < 0.02, "{next}");
    }
}
