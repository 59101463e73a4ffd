//! The fast renderer: the image taken in blocks traced at their corners, each block split in
//! four where its corners disagree, down to blocks of [`LEAF_PX`] traced pixel by pixel.
//!
//! A block whose four corners see the same face, with no corner of any solid (or of the room)
//! seen inside it or next to it, sees only that face. Its pixels skip the search for what they
//! see and intersect that face's plane alone, and the lamp's light, which varies smoothly over
//! a face, is interpolated from the block's corners instead of computed per pixel. Each pixel's
//! colour and paint are exact, so the result differs from [`Renderer::render_reference`] only
//! in the light between corners (well under a grey level) and where a face's sliver, thinner
//! than the block, crosses it between its corners without a corner of its own nearby.

use super::camera::{lit, FrameScene, Hit, Renderer};
use super::scene::{Scene, TipPose};

/// The side of the blocks that [`Renderer::render`] starts from, px.
pub const BLOCK_PX: usize = 8;
/// The side of the smallest block: one whose corners disagree is traced pixel by pixel, px.
pub const LEAF_PX: usize = 2;

/// What one pixel's ray sees, and the lamp's light there; `None` outside the image circle.
type Sample = Option<(Hit, f32)>;

/// One frame's render in progress.
struct Blocks<'a> {
    rays: &'a [[f32; 3]],
    frame: FrameScene<'a>,
    w: usize,
    h: usize,
}

impl Renderer {
    /// Renders `scene` from `pose` into `rgb` (resized to width * height * 3), fast: in blocks
    /// of [`BLOCK_PX`] split where they must be (the module's comment says how), held to
    /// [`Self::render_reference`] by the tests.
    pub fn render(&self, scene: &Scene, pose: &TipPose, rgb: &mut Vec<u8>) {
        let (w, h) = (self.lens.width as usize, self.lens.height as usize);
        rgb.resize(w * h * 3, 0);
        if w == 0 || h == 0 {
            return;
        }
        let b = Blocks {
            rays: &self.rays,
            frame: FrameScene::new(scene, pose),
            w,
            h,
        };
        // Where the lens puts each corner, past the image and its circle too (a corner just
        // outside the image can still poke a face into a block at its edge), held to the
        // image's last pixels.
        let marks: Vec<[f32; 2]> = b
            .frame
            .vertices()
            .iter()
            .filter_map(|v| {
                self.lens
                    .project_unbounded(pose.world_from_camera.transpose() * (v - pose.position_world))
            })
            .map(|[u, v]| [u.clamp(0.0, w as f64 - 0.5) as f32, v.clamp(0.0, h as f64 - 0.5) as f32])
            .collect();
        let (bw, bh) = (w.div_ceil(BLOCK_PX), h.div_ceil(BLOCK_PX));
        let grid: Vec<Sample> = (0..=bh)
            .flat_map(|by| (0..=bw).map(move |bx| (bx, by)))
            .map(|(bx, by)| b.sample(bx * BLOCK_PX, by * BLOCK_PX))
            .collect();
        let mut near = Vec::with_capacity(marks.len());
        for by in 0..bh {
            for bx in 0..bw {
                let (x0, y0) = (bx * BLOCK_PX, by * BLOCK_PX);
                // The marks that can flag this block or a block inside it.
                near.clear();
                near.extend(marks.iter().copied().filter(|&m| beside(m, x0, y0, BLOCK_PX)));
                let at = |dx: usize, dy: usize| grid[(by + dy) * (bw + 1) + bx + dx];
                let corners = [at(0, 0), at(1, 0), at(0, 1), at(1, 1)];
                b.block(rgb, &near, x0, y0, BLOCK_PX, corners);
            }
        }
    }
}

/// Whether the mark `m` lies in the block of side `size` at (x0, y0), or in one of its eight
/// neighbours.
fn beside(m: [f32; 2], x0: usize, y0: usize, size: usize) -> bool {
    let (x0, y0, s) = (x0 as f32, y0 as f32, size as f32);
    m[0] >= x0 - s && m[0] < x0 + 2.0 * s && m[1] >= y0 - s && m[1] < y0 + 2.0 * s
}

impl Blocks<'_> {
    /// What the ray through the pixel (x, y) sees; a pixel past the image's last is its last.
    fn sample(&self, x: usize, y: usize) -> Sample {
        let (x, y) = (x.min(self.w - 1), y.min(self.h - 1));
        let ray = &self.rays[y * self.w + x];
        (!ray[0].is_nan()).then(|| {
            let d = self.frame.direction(ray);
            let (hit, t) = self.frame.trace(d);
            (hit, self.frame.light(hit, self.frame.point(d, t), t))
        })
    }

    /// Renders the block of side `size` at (x0, y0), whose corners (top left, top right,
    /// bottom left, bottom right, each on the next block's first pixel) see `corners`.
    fn block(&self, rgb: &mut [u8], marks: &[[f32; 2]], x0: usize, y0: usize, size: usize, corners: [Sample; 4]) {
        if x0 >= self.w || y0 >= self.h {
            return;
        }
        if let [Some(a), Some(b), Some(c), Some(d)] = corners {
            let one = a.0 == b.0 && a.0 == c.0 && a.0 == d.0;
            if one && !marks.iter().any(|&m| beside(m, x0, y0, size)) {
                self.face(rgb, x0, y0, size, a.0, [a.1, b.1, c.1, d.1]);
                return;
            }
        }
        if size <= LEAF_PX {
            self.traced(rgb, x0, y0, size);
            return;
        }
        let half = size / 2;
        let (xm, ym) = (x0 + half, y0 + half);
        let [c00, c10, c01, c11] = corners;
        let top = self.sample(xm, y0);
        let left = self.sample(x0, ym);
        let mid = self.sample(xm, ym);
        let right = self.sample(x0 + size, ym);
        let bottom = self.sample(xm, y0 + size);
        self.block(rgb, marks, x0, y0, half, [c00, top, left, mid]);
        self.block(rgb, marks, xm, y0, half, [top, c10, mid, right]);
        self.block(rgb, marks, x0, ym, half, [left, mid, c01, bottom]);
        self.block(rgb, marks, xm, ym, half, [mid, right, bottom, c11]);
    }

    /// The block's pixels (those inside the image), each traced and lit as
    /// [`Renderer::render_reference`] does.
    fn traced(&self, rgb: &mut [u8], x0: usize, y0: usize, size: usize) {
        for y in y0..(y0 + size).min(self.h) {
            for x in x0..(x0 + size).min(self.w) {
                let i = y * self.w + x;
                let ray = &self.rays[i];
                let color = if ray[0].is_nan() {
                    [0, 0, 0]
                } else {
                    let d = self.frame.direction(ray);
                    let (hit, t) = self.frame.trace(d);
                    self.frame.pixel(hit, d, t)
                };
                rgb[3 * i..3 * i + 3].copy_from_slice(&color);
            }
        }
    }

    /// The block's pixels, all on `hit`'s face, lit by the light `k` at its corners.
    fn face(&self, rgb: &mut [u8], x0: usize, y0: usize, size: usize, hit: Hit, k: [f32; 4]) {
        let (w, frame) = (self.w, &self.frame);
        let (x1, y1) = ((x0 + size).min(w - 1), (y0 + size).min(self.h - 1));
        let (xs, ys) = (x0..(x0 + size).min(w), y0..(y0 + size).min(self.h));
        // Where each pixel meets the face, its edge first: the pixels map onto the face's
        // plane smoothly and one to one, so the box around the edge's points holds the
        // inside's too. Inside one tile or brick, that box is one colour and the inside needs
        // no points; else every point is taken, and the colours are found a quarter at a
        // time.
        let (nx, ny) = (xs.len(), ys.len());
        let mut points = [[0.0f32; 3]; BLOCK_PX * BLOCK_PX];
        let point = |r: usize, c: usize| {
            let d = frame.direction(&self.rays[(y0 + r) * w + x0 + c]);
            frame.point(d, frame.distance_to(hit, d))
        };
        let (mut lo, mut hi, mut finite) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3], true);
        for r in 0..ny {
            let edge = r == 0 || r == ny - 1;
            let step = if edge { 1 } else { (nx - 1).max(1) };
            for c in (0..nx).step_by(step) {
                let p = point(r, c);
                for a in 0..3 {
                    finite &= p[a].is_finite();
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
                points[r * nx + c] = p;
            }
        }
        let mut colors = [[0u8; 3]; BLOCK_PX * BLOCK_PX];
        match finite.then(|| frame.uniform_color(hit, lo, hi)).flatten() {
            Some(color) => colors[..nx * ny].fill(color),
            None => {
                for r in 1..ny.saturating_sub(1) {
                    for c in 1..nx.saturating_sub(1) {
                        points[r * nx + c] = point(r, c);
                    }
                }
                let paint = Painting {
                    frame,
                    hit,
                    points: &points[..nx * ny],
                    nx,
                    ny,
                };
                paint.quarters(0, 0, size, &mut colors);
            }
        }
        // The light down the block's left and right edges, then across each row.
        let [k00, k10, k01, k11] = k;
        let (sx, sy) = (1.0 / (x1 - x0).max(1) as f32, 1.0 / (y1 - y0).max(1) as f32);
        let mut n = 0;
        for y in ys {
            let fy = (y - y0) as f32 * sy;
            let (left, right) = (k00 + (k01 - k00) * fy, k10 + (k11 - k10) * fy);
            let row = &mut rgb[3 * (y * w + xs.start)..3 * (y * w + xs.end)];
            for (out, x) in row.chunks_exact_mut(3).zip(xs.clone()) {
                let k = left + (right - left) * ((x - x0) as f32 * sx);
                // Byte by byte: a copy of the array through the stack stalls on its store.
                let [r, g, b] = lit(colors[n], k);
                out[0] = r;
                out[1] = g;
                out[2] = b;
                n += 1;
            }
        }
    }
}

/// The points where a block's pixels meet one face, row by row, to be painted.
struct Painting<'a, 'f> {
    frame: &'a FrameScene<'f>,
    hit: Hit,
    points: &'a [[f32; 3]],
    nx: usize,
    ny: usize,
}

impl Painting<'_, '_> {
    /// Paints the pixels of the square of `side` at column `c0`, row `r0` into `colors`: one
    /// colour for all when the box around their points is sure to be one, else each quarter
    /// in turn, down to squares of two, painted pixel by pixel.
    fn colors(&self, c0: usize, r0: usize, side: usize, colors: &mut [[u8; 3]]) {
        let (c1, r1) = ((c0 + side).min(self.nx), (r0 + side).min(self.ny));
        if c0 >= c1 || r0 >= r1 {
            return;
        }
        let at = |r: usize, c: usize| r * self.nx + c;
        // Four pixels cost about what the test for one colour would.
        if side <= 2 {
            for r in r0..r1 {
                for c in c0..c1 {
                    colors[at(r, c)] = self.frame.color(self.hit, self.points[at(r, c)]);
                }
            }
            return;
        }
        let (mut lo, mut hi, mut finite) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3], true);
        for r in r0..r1 {
            for p in &self.points[at(r, c0)..at(r, c1)] {
                for a in 0..3 {
                    finite &= p[a].is_finite();
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
            }
        }
        if let Some(color) = finite.then(|| self.frame.uniform_color(self.hit, lo, hi)).flatten() {
            for r in r0..r1 {
                colors[at(r, c0)..at(r, c1)].fill(color);
            }
            return;
        }
        self.quarters(c0, r0, side, colors);
    }

    /// Paints each quarter of the square of `side` at column `c0`, row `r0` ([`Self::colors`]).
    fn quarters(&self, c0: usize, r0: usize, side: usize, colors: &mut [[u8; 3]]) {
        let half = side.div_ceil(2);
        for (dc, dr) in [(0, 0), (half, 0), (0, half), (half, half)] {
            self.colors(c0 + dc, r0 + dr, half, colors);
        }
    }
}
