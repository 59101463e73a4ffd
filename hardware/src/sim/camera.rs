//! The simulated tip camera: an equidistant fisheye (r = f theta, 170 degrees across the width)
//! and a software raycaster that renders the room from the tip's pose.
//!
//! Rays are precomputed per pixel in the camera frame; a frame rotates them into the world and
//! intersects the room's box, the tables and the boxes, all axis-aligned. Surfaces are lit by
//! one lamp (`sim.scene.light_m`), so a flat face shades across its extent.

use super::scene::{Scene, Solid, TipPose};
use nalgebra::{Matrix3, Vector3};

/// The equidistant fisheye model, pixel coordinates u right, v down, origin top-left.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fisheye {
    pub width: u32,
    pub height: u32,
    pub cx: f64,
    pub cy: f64,
    /// Focal length, px per radian off axis.
    pub f: f64,
    /// Largest angle off axis that the lens images, rad.
    pub theta_max: f64,
}

impl Fisheye {
    /// A lens whose `fov` (rad) spans the image width.
    pub fn new(width: u32, height: u32, fov: f64) -> Self {
        let theta_max = 0.5 * fov;
        Self {
            width,
            height,
            cx: 0.5 * f64::from(width),
            cy: 0.5 * f64::from(height),
            f: 0.5 * f64::from(width) / theta_max,
            theta_max,
        }
    }

    /// The pixel of a point in the camera frame (z forward), if the lens sees it.
    pub fn project(&self, p: Vector3<f64>) -> Option<[f64; 2]> {
        let rho = p[0].hypot(p[1]);
        let theta = rho.atan2(p[2]);
        if theta > self.theta_max || !theta.is_finite() {
            return None;
        }
        let r = self.f * theta;
        let (u, v) = if rho > 0.0 {
            (self.cx + r * p[0] / rho, self.cy + r * p[1] / rho)
        } else {
            (self.cx, self.cy)
        };
        (u >= 0.0 && v >= 0.0 && u < f64::from(self.width) && v < f64::from(self.height)).then_some([u, v])
    }

    /// The unit ray in the camera frame through pixel position (u, v), if inside the image circle.
    pub fn ray(&self, u: f64, v: f64) -> Option<Vector3<f64>> {
        let (x, y) = (u - self.cx, v - self.cy);
        let r = x.hypot(y);
        let theta = r / self.f;
        if theta > self.theta_max {
            return None;
        }
        if r == 0.0 {
            return Some(Vector3::new(0.0, 0.0, 1.0));
        }
        let s = theta.sin() / r;
        Some(Vector3::new(s * x, s * y, theta.cos()))
    }

    /// The pixel of a world point seen from a tip pose.
    pub fn project_world(&self, pose: &TipPose, p_world: Vector3<f64>) -> Option<[f64; 2]> {
        self.project(pose.world_from_camera.transpose() * (p_world - pose.position_world))
    }
}

/// Renders frames of a scene through a fisheye.
#[derive(Debug, Clone)]
pub struct Renderer {
    pub lens: Fisheye,
    /// Camera-frame ray per pixel; NaN marks pixels outside the image circle.
    rays: Vec<[f32; 3]>,
}

/// Face identifiers for shading and texturing: axis (0, 1, 2) and side.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Hit {
    Room { axis: usize, positive: bool },
    Solid { index: usize, axis: usize, positive: bool },
}

/// Lambertian shading from the room's lamp (a point light with inverse-square-like falloff)
/// over an ambient floor, and a little atmospheric falloff with the ray's length `t`, which
/// gives distance a cue. `p` is the surface point, its normal along `normal_axis`.
fn shade(color: [u8; 3], normal_axis: usize, positive: bool, p: [f32; 3], lamp: [f32; 3], t: f32) -> [u8; 3] {
    let l = [lamp[0] - p[0], lamp[1] - p[1], lamp[2] - p[2]];
    let r2 = l[0] * l[0] + l[1] * l[1] + l[2] * l[2];
    let toward = if positive { l[normal_axis] } else { -l[normal_axis] };
    let lambert = if r2 > 0.0 && r2.is_finite() {
        (toward / r2.sqrt()).max(0.0)
    } else {
        0.0
    };
    let light = (0.45 + 0.7 * lambert / (1.0 + r2 / 6.25)).min(1.0);
    let fog = 1.0 / (1.0 + 0.04 * t);
    let k = light * (0.75 + 0.25 * fog);
    [
        (f32::from(color[0]) * k) as u8,
        (f32::from(color[1]) * k) as u8,
        (f32::from(color[2]) * k) as u8,
    ]
}

impl Renderer {
    pub fn new(lens: Fisheye) -> Self {
        let mut rays = Vec::with_capacity((lens.width * lens.height) as usize);
        for v in 0..lens.height {
            for u in 0..lens.width {
                let ray = lens.ray(f64::from(u) + 0.5, f64::from(v) + 0.5);
                rays.push(ray.map_or([f32::NAN; 3], |r| [r[0] as f32, r[1] as f32, r[2] as f32]));
            }
        }
        Self { lens, rays }
    }

    /// Renders `scene` from `pose` into `rgb` (resized to width * height * 3).
    pub fn render(&self, scene: &Scene, pose: &TipPose, rgb: &mut Vec<u8>) {
        let n = self.rays.len();
        rgb.resize(n * 3, 0);
        let r: Matrix3<f32> = pose.world_from_camera.cast();
        let o: Vector3<f32> = pose.position_world.cast();
        let cfg = &scene.config;
        let [x0, x1, y0, y1, h] = cfg.room_m.map(|v| v as f32);
        let lo = [x0, y0, 0.0];
        let hi = [x1, y1, h];
        let solids: Vec<Solid> = scene
            .tables
            .iter()
            .copied()
            .chain(scene.boxes.iter().map(|b| b.solid()))
            .collect();
        let smin: Vec<[f32; 3]> = solids
            .iter()
            .map(|s| [s.min[0] as f32, s.min[1] as f32, s.min[2] as f32])
            .collect();
        let smax: Vec<[f32; 3]> = solids
            .iter()
            .map(|s| [s.max[0] as f32, s.max[1] as f32, s.max[2] as f32])
            .collect();
        let tile = cfg.floor_tile_m as f32;
        let lamp = cfg.light_m.map(|v| v as f32);
        let paint = Paint::new(scene);
        for (i, ray) in self.rays.iter().enumerate() {
            let out = &mut rgb[3 * i..3 * i + 3];
            if ray[0].is_nan() {
                out.copy_from_slice(&[0, 0, 0]);
                continue;
            }
            let d = [
                r[(0, 0)] * ray[0] + r[(0, 1)] * ray[1] + r[(0, 2)] * ray[2],
                r[(1, 0)] * ray[0] + r[(1, 1)] * ray[1] + r[(1, 2)] * ray[2],
                r[(2, 0)] * ray[0] + r[(2, 1)] * ray[1] + r[(2, 2)] * ray[2],
            ];
            let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
            // Leave the room through exactly one face.
            let mut t_best = f32::INFINITY;
            let mut hit = Hit::Room {
                axis: 2,
                positive: false,
            };
            for a in 0..3 {
                let (t, positive) = if d[a] > 0.0 {
                    ((hi[a] - o[a]) * inv[a], true)
                } else {
                    ((lo[a] - o[a]) * inv[a], false)
                };
                if t < t_best {
                    t_best = t;
                    // The face's inward normal points against the ray.
                    hit = Hit::Room {
                        axis: a,
                        positive: !positive,
                    };
                }
            }
            for (k, (mn, mx)) in smin.iter().zip(&smax).enumerate() {
                let mut t_near = 0.0f32;
                let mut t_far = t_best;
                let mut axis = 0;
                let mut ok = true;
                for a in 0..3 {
                    let t1 = (mn[a] - o[a]) * inv[a];
                    let t2 = (mx[a] - o[a]) * inv[a];
                    let (ta, tb) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
                    if ta > t_near {
                        t_near = ta;
                        axis = a;
                    }
                    t_far = t_far.min(tb);
                    if t_near > t_far {
                        ok = false;
                        break;
                    }
                }
                if ok && t_near > 0.0 && t_near < t_best {
                    t_best = t_near;
                    hit = Hit::Solid {
                        index: k,
                        axis,
                        positive: d[axis] < 0.0,
                    };
                }
            }
            let p = [o[0] + t_best * d[0], o[1] + t_best * d[1], o[2] + t_best * d[2]];
            let color = match hit {
                Hit::Room {
                    axis: 2,
                    positive: true,
                } => {
                    // Floor: a checkerboard, with place markers painted on it.
                    paint.marker(p).unwrap_or_else(|| {
                        // In float: a grazing ray can land at a huge or non-finite point.
                        let parity = ((p[0] / tile).floor() + (p[1] / tile).floor()).rem_euclid(2.0);
                        if parity < 0.5 {
                            [150, 150, 145]
                        } else {
                            [95, 95, 100]
                        }
                    })
                }
                Hit::Room {
                    axis: 2,
                    positive: false,
                } => [210, 210, 215],
                Hit::Room { axis, .. } => paint.wall(axis, p),
                Hit::Solid { index, axis, positive } => {
                    let on_top = axis == 2 && positive;
                    if on_top && index < scene.tables.len() {
                        paint.marker(p).unwrap_or(solids[index].color)
                    } else if on_top {
                        solids[index].top_color
                    } else {
                        solids[index].color
                    }
                }
            };
            let (axis, positive) = match hit {
                Hit::Room { axis, positive } | Hit::Solid { axis, positive, .. } => (axis, positive),
            };
            out.copy_from_slice(&shade(color, axis, positive, p, lamp, t_best));
        }
    }
}

/// The painted detail of a frame (targets, markers), converted once per frame.
struct Paint {
    /// Centre, squared radius, squared ring radius, colour.
    targets: Vec<([f32; 3], f32, f32, [u8; 3])>,
    /// Centre, half size, colour.
    markers: Vec<([f32; 3], f32, [u8; 3])>,
}

impl Paint {
    fn new(scene: &Scene) -> Self {
        let f = |p: [f64; 3]| [p[0] as f32, p[1] as f32, p[2] as f32];
        Self {
            targets: scene
                .config
                .targets
                .iter()
                .map(|t| {
                    let r = t.radius_m as f32;
                    (f(t.position_m), r * r, 1.5625 * r * r, t.color)
                })
                .collect(),
            markers: scene
                .config
                .markers
                .iter()
                .map(|m| (f(m.position_m), 0.5 * m.size_m as f32, m.color))
                .collect(),
        }
    }

    /// A place marker's colour if `p` (on a horizontal surface) lies on one. Its centre is a
    /// white square a quarter of its size, so that a tracker has an edge to hold on to.
    fn marker(&self, p: [f32; 3]) -> Option<[u8; 3]> {
        self.markers.iter().find_map(|(c, half, color)| {
            let (dx, dy) = ((p[0] - c[0]).abs(), (p[1] - c[1]).abs());
            if (p[2] - c[2]).abs() >= 0.01 || dx >= *half || dy >= *half {
                return None;
            }
            Some(if dx < 0.25 * half && dy < 0.25 * half {
                [240, 240, 240]
            } else {
                *color
            })
        })
    }

    /// Walls: a brick-like pattern (texture for the tracker and phase correlation), with targets
    /// ringed in white.
    fn wall(&self, axis: usize, p: [f32; 3]) -> [u8; 3] {
        for (c, r2, ring2, color) in &self.targets {
            if (p[axis] - c[axis]).abs() < 1e-3 {
                let d2 = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
                if d2 < *r2 {
                    return *color;
                }
                if d2 < *ring2 {
                    return [240, 240, 240];
                }
            }
        }
        let along = if axis == 0 { p[1] } else { p[0] };
        let rows = p[2] / 0.15;
        let row = rows.floor();
        let offset = if row.rem_euclid(2.0) < 0.5 { 0.0 } else { 0.15 };
        let cols = (along + offset) / 0.3;
        let col = cols.floor();
        if rows - row < 0.06 || cols - col < 0.03 {
            return [120, 110, 100];
        }
        // Slight per-brick variation.
        let v = (col * 31.0 + row * 17.0).rem_euclid(7.0) as u8 * 4;
        [178 + v, 150 + v / 2, 120]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_and_ray_are_inverse_and_equidistant() {
        let lens = Fisheye::new(640, 480, 170f64.to_radians());
        for (u, v) in [(320.0, 240.0), (10.0, 240.0), (500.0, 100.0), (320.0, 470.0)] {
            let ray = lens.ray(u, v).unwrap();
            let px = lens.project(ray * 3.0).unwrap();
            assert!((px[0] - u).abs() < 1e-9 && (px[1] - v).abs() < 1e-9);
        }
        // Just under 85 degrees off axis lands at the image's right edge.
        let a = 84.9f64.to_radians();
        let edge = lens.project(Vector3::new(a.sin(), 0.0, a.cos())).unwrap();
        assert!((edge[0] - (320.0 + 320.0 * 84.9 / 85.0)).abs() < 1e-9);
        assert!(lens.project(Vector3::new(0.0, 0.0, -1.0)).is_none());
        assert!(lens.ray(0.0, 0.0).is_none(), "the corners are outside the image circle");
    }
}
