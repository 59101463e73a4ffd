//! The simulated tip camera: an equidistant fisheye (r = f theta, 170 degrees across the width)
//! and a software raycaster that renders the room from the tip's pose.
//!
//! Rays are precomputed per pixel in the camera frame; a frame rotates them into the world and
//! intersects the room's box, the tables and the boxes, all axis-aligned. Surfaces are lit by
//! one lamp (`sim.scene.light_m`), so a flat face shades across its extent.

use super::paint::{floor_cell, Paint};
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

    /// Where [`Self::project`] would put a point in the camera frame, inside the image or not,
    /// if it has a direction (not straight behind the lens).
    pub fn project_unbounded(&self, p: Vector3<f64>) -> Option<[f64; 2]> {
        let rho = p[0].hypot(p[1]);
        let theta = rho.atan2(p[2]);
        if !theta.is_finite() || (rho == 0.0 && p[2] <= 0.0) {
            return None;
        }
        let r = self.f * theta;
        Some(if rho > 0.0 {
            [self.cx + r * p[0] / rho, self.cy + r * p[1] / rho]
        } else {
            [self.cx, self.cy]
        })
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

/// Renders frames of a scene through a fisheye: [`Self::render_reference`] traces every pixel,
/// the ground truth; [`Self::render`] (in `blocks.rs`) is the fast one held to it.
#[derive(Debug, Clone)]
pub struct Renderer {
    pub lens: Fisheye,
    /// Camera-frame ray per pixel; NaN marks pixels outside the image circle.
    pub(super) rays: Vec<[f32; 3]>,
}

/// Face identifiers for shading and texturing: axis (0, 1, 2) and side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Hit {
    Room { axis: usize, positive: bool },
    Solid { index: usize, axis: usize, positive: bool },
}

/// Lambertian lighting from the room's lamp (a point light with inverse-square-like falloff)
/// over an ambient floor, and a little atmospheric falloff with the ray's length `t`, which
/// gives distance a cue: the factor a surface colour is scaled by. `p` is the surface point,
/// its normal along `normal_axis`.
fn light(normal_axis: usize, positive: bool, p: [f32; 3], lamp: [f32; 3], t: f32) -> f32 {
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
    light * (0.75 + 0.25 * fog)
}

/// A surface colour lit by the factor `k` of [`light`].
pub(super) fn lit(color: [u8; 3], k: f32) -> [u8; 3] {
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

    /// Renders `scene` from `pose` into `rgb`, every pixel traced against every surface: the
    /// ground truth that [`Self::render`] is held to.
    pub fn render_reference(&self, scene: &Scene, pose: &TipPose, rgb: &mut Vec<u8>) {
        rgb.resize(self.rays.len() * 3, 0);
        let frame = FrameScene::new(scene, pose);
        for (i, ray) in self.rays.iter().enumerate() {
            let out = &mut rgb[3 * i..3 * i + 3];
            if ray[0].is_nan() {
                out.copy_from_slice(&[0, 0, 0]);
                continue;
            }
            let d = frame.direction(ray);
            let (hit, t) = frame.trace(d);
            out.copy_from_slice(&frame.pixel(hit, d, t));
        }
    }
}

/// One frame's scene as the rays meet it, in f32 and in the world frame.
pub(super) struct FrameScene<'a> {
    scene: &'a Scene,
    r: Matrix3<f32>,
    o: Vector3<f32>,
    lo: [f32; 3],
    hi: [f32; 3],
    solids: Vec<Solid>,
    smin: Vec<[f32; 3]>,
    smax: Vec<[f32; 3]>,
    tile: f32,
    lamp: [f32; 3],
    paint: Paint,
}

impl<'a> FrameScene<'a> {
    pub(super) fn new(scene: &'a Scene, pose: &TipPose) -> Self {
        let cfg = &scene.config;
        let [x0, x1, y0, y1, h] = cfg.room_m.map(|v| v as f32);
        let solids: Vec<Solid> = scene
            .tables
            .iter()
            .copied()
            .chain(scene.boxes.iter().map(|b| b.solid()))
            .collect();
        let f = |v: &Vector3<f64>| [v[0] as f32, v[1] as f32, v[2] as f32];
        Self {
            scene,
            r: pose.world_from_camera.cast(),
            o: pose.position_world.cast(),
            lo: [x0, y0, 0.0],
            hi: [x1, y1, h],
            smin: solids.iter().map(|s| f(&s.min)).collect(),
            smax: solids.iter().map(|s| f(&s.max)).collect(),
            solids,
            tile: cfg.floor_tile_m as f32,
            lamp: cfg.light_m.map(|v| v as f32),
            paint: Paint::new(scene),
        }
    }

    /// The corners of the room and of every solid, m in the world.
    pub(super) fn vertices(&self) -> Vec<Vector3<f64>> {
        let room = Solid {
            min: Vector3::new(f64::from(self.lo[0]), f64::from(self.lo[1]), f64::from(self.lo[2])),
            max: Vector3::new(f64::from(self.hi[0]), f64::from(self.hi[1]), f64::from(self.hi[2])),
            color: [0; 3],
            top_color: [0; 3],
        };
        std::iter::once(&room)
            .chain(&self.solids)
            .flat_map(|s| {
                (0..8).map(move |k| {
                    Vector3::new(
                        if k & 1 == 0 { s.min[0] } else { s.max[0] },
                        if k & 2 == 0 { s.min[1] } else { s.max[1] },
                        if k & 4 == 0 { s.min[2] } else { s.max[2] },
                    )
                })
            })
            .collect()
    }

    /// The world direction of a camera-frame ray.
    pub(super) fn direction(&self, ray: &[f32; 3]) -> [f32; 3] {
        let r = &self.r;
        [
            r[(0, 0)] * ray[0] + r[(0, 1)] * ray[1] + r[(0, 2)] * ray[2],
            r[(1, 0)] * ray[0] + r[(1, 1)] * ray[1] + r[(1, 2)] * ray[2],
            r[(2, 0)] * ray[0] + r[(2, 1)] * ray[1] + r[(2, 2)] * ray[2],
        ]
    }

    /// What the ray along `d` sees first, and how far along it: the room's face it leaves
    /// through, or the nearest solid in front of it.
    pub(super) fn trace(&self, d: [f32; 3]) -> (Hit, f32) {
        let (o, lo, hi) = (&self.o, &self.lo, &self.hi);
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
        for (k, (mn, mx)) in self.smin.iter().zip(&self.smax).enumerate() {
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
        (hit, t_best)
    }

    /// How far along `d` the plane of `hit`'s face lies, computed as [`Self::trace`] does.
    pub(super) fn distance_to(&self, hit: Hit, d: [f32; 3]) -> f32 {
        let (axis, plane) = match hit {
            // A room face whose inward normal is positive is its low side.
            Hit::Room { axis, positive } => (axis, if positive { self.lo[axis] } else { self.hi[axis] }),
            // A solid's face that faces positive is its high side.
            Hit::Solid { index, axis, positive } => (
                axis,
                if positive {
                    self.smax[index][axis]
                } else {
                    self.smin[index][axis]
                },
            ),
        };
        (plane - self.o[axis]) * (1.0 / d[axis])
    }

    /// The point `t` along `d` from the camera.
    pub(super) fn point(&self, d: [f32; 3], t: f32) -> [f32; 3] {
        let o = &self.o;
        [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]]
    }

    /// The shaded colour of `hit`, `t` along `d`.
    pub(super) fn pixel(&self, hit: Hit, d: [f32; 3], t: f32) -> [u8; 3] {
        let p = self.point(d, t);
        lit(self.color(hit, p), self.light(hit, p, t))
    }

    /// The lamp's light on `hit` at `p`, `t` from the camera ([`light`]).
    pub(super) fn light(&self, hit: Hit, p: [f32; 3], t: f32) -> f32 {
        let (axis, positive) = match hit {
            Hit::Room { axis, positive } | Hit::Solid { axis, positive, .. } => (axis, positive),
        };
        light(axis, positive, p, self.lamp, t)
    }

    /// What kind of surface `hit` is, for its paint.
    fn face(&self, hit: Hit) -> Face {
        match hit {
            Hit::Room {
                axis: 2,
                positive: true,
            } => Face::Floor,
            Hit::Room {
                axis: 2,
                positive: false,
            } => Face::Ceiling,
            Hit::Room { axis, positive } => Face::Wall { axis, positive },
            Hit::Solid {
                index,
                axis: 2,
                positive: true,
            } if index < self.scene.tables.len() => Face::TableTop(index),
            Hit::Solid {
                index,
                axis: 2,
                positive: true,
            } => Face::Plain(self.solids[index].top_color),
            Hit::Solid { index, .. } => Face::Plain(self.solids[index].color),
        }
    }

    /// The surface colour of `hit` at `p`, unlit: its paint, pattern and markers.
    pub(super) fn color(&self, hit: Hit, p: [f32; 3]) -> [u8; 3] {
        let paint = &self.paint;
        match self.face(hit) {
            // Floor: a checkerboard, with place markers painted on it.
            Face::Floor => paint.marker(p).unwrap_or_else(|| {
                // A grazing ray can land at a huge or non-finite point: floor_cell saturates.
                let parity = floor_cell(p[0] / self.tile).wrapping_add(floor_cell(p[1] / self.tile)) & 1;
                if parity == 0 {
                    [150, 150, 145]
                } else {
                    [95, 95, 100]
                }
            }),
            Face::Ceiling => [210, 210, 215],
            Face::Wall { axis, positive } => paint.wall(axis, positive, p),
            Face::TableTop(index) => paint.marker(p).unwrap_or(self.solids[index].color),
            Face::Plain(color) => color,
        }
    }

    /// The one colour that [`Self::color`] gives every point of `hit`'s face within the box
    /// `lo`..`hi`, if it is sure to be one: the box is inside one floor tile or one brick, off
    /// every marker and target. `None` says only that it may not be.
    pub(super) fn uniform_color(&self, hit: Hit, lo: [f32; 3], hi: [f32; 3]) -> Option<[u8; 3]> {
        let paint = &self.paint;
        match self.face(hit) {
            Face::Floor => {
                if paint.marker_may_touch(lo, hi) {
                    return None;
                }
                // floor_cell and the division are monotonic: one cell at both ends is one
                // cell between them.
                let cell = |v: f32| floor_cell(v / self.tile);
                if cell(lo[0]) != cell(hi[0]) || cell(lo[1]) != cell(hi[1]) {
                    return None;
                }
                Some(self.color(hit, lo))
            }
            Face::Ceiling => Some([210, 210, 215]),
            Face::Wall { axis, positive } => paint.wall_uniform(axis, positive, lo, hi),
            Face::TableTop(index) => (!paint.marker_may_touch(lo, hi)).then_some(self.solids[index].color),
            Face::Plain(color) => Some(color),
        }
    }
}

/// A surface as its paint sees it.
#[derive(Debug, Clone, Copy)]
enum Face {
    /// The room's floor: tiles and place markers.
    Floor,
    Ceiling,
    /// A wall across `axis`, on its low side when its inward normal is `positive`: bricks
    /// and targets.
    Wall {
        axis: usize,
        positive: bool,
    },
    /// A table's top (the solid's index): its colour and place markers.
    TableTop(usize),
    /// One colour all over: a box's top, any solid's side.
    Plain([u8; 3]),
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
