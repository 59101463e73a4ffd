//! The room's paint, as the camera's renderer sees it: the floor's tiles and the place markers
//! on it, the walls' bricks and the targets on them. Each is asked for the colour at a point,
//! or for the one colour of a whole box of points when it is sure there is one (a block of
//! pixels inside one tile or brick).

use super::scene::Scene;

/// Whether the boxes `lo`..`hi` and `c - r`..`c + r` (each axis) may overlap, with a margin
/// for the rounding of the exact tests.
fn may_overlap(lo: [f32; 3], hi: [f32; 3], c: [f32; 3], r: [f32; 3]) -> bool {
    (0..3).all(|a| {
        let margin = 1e-4 + 1e-6 * c[a].abs();
        lo[a] <= c[a] + r[a] + margin && hi[a] >= c[a] - r[a] - margin
    })
}

/// The integer below `x` (saturating, NaN to 0), without a call to libm's `floorf`.
pub(super) fn floor_cell(x: f32) -> i32 {
    let i = x as i32;
    i.saturating_sub(i32::from((i as f32) > x))
}

/// The painted detail of a frame (targets, markers), converted once per frame.
pub(super) struct Paint {
    /// Centre, squared radius, squared ring radius, colour.
    targets: Vec<([f32; 3], f32, f32, [u8; 3])>,
    /// Each target's box (its ring's, with [`may_overlap`]'s margin), low and high corners.
    ring_boxes: Vec<([f32; 3], [f32; 3])>,
    /// For each wall (x low, x high, y low, y high), the targets that can lie on it: a pixel on
    /// a wall looks for its target among these alone.
    on_wall: [Vec<usize>; 4],
    /// Centre, half size, colour.
    markers: Vec<([f32; 3], f32, [u8; 3])>,
}

impl Paint {
    pub(super) fn new(scene: &Scene) -> Self {
        let f = |p: [f64; 3]| [p[0] as f32, p[1] as f32, p[2] as f32];
        let room = scene.config.room_m;
        // Twice the tolerance that `wall` holds a target's plane to, so that none it would
        // paint is left out.
        let on_wall = std::array::from_fn(|k| {
            let (axis, plane) = (k / 2, room[k]);
            (0..scene.config.targets.len())
                .filter(|&i| (scene.config.targets[i].position_m[axis] - plane).abs() < 2e-3)
                .collect()
        });
        let ring_boxes = scene
            .config
            .targets
            .iter()
            .map(|t| {
                let (c, r) = (f(t.position_m), 1.25 * t.radius_m as f32);
                let margin = |a: usize| r + 1e-4 + 1e-6 * c[a].abs();
                (
                    std::array::from_fn(|a| c[a] - margin(a)),
                    std::array::from_fn(|a| c[a] + margin(a)),
                )
            })
            .collect();
        Self {
            on_wall,
            ring_boxes,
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
    pub(super) fn marker(&self, p: [f32; 3]) -> Option<[u8; 3]> {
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

    /// Whether a marker may show anywhere in the box `lo`..`hi` (see [`Self::marker`]).
    pub(super) fn marker_may_touch(&self, lo: [f32; 3], hi: [f32; 3]) -> bool {
        self.markers
            .iter()
            .any(|(c, half, _)| may_overlap(lo, hi, *c, [*half, *half, 0.01]))
    }

    /// What [`Self::wall`] gives every point of the box `lo`..`hi` on that wall, if it is sure
    /// to be one colour: inside one brick, clear of its mortar, and off every target's ring.
    pub(super) fn wall_uniform(&self, axis: usize, positive: bool, lo: [f32; 3], hi: [f32; 3]) -> Option<[u8; 3]> {
        for (b_lo, b_hi) in self.on_wall[2 * axis + usize::from(!positive)]
            .iter()
            .map(|&i| &self.ring_boxes[i])
        {
            if (0..3).all(|a| lo[a] <= b_hi[a] && hi[a] >= b_lo[a]) {
                return None;
            }
        }
        let (along_lo, along_hi) = if axis == 0 { (lo[1], hi[1]) } else { (lo[0], hi[0]) };
        // The brick's row and column are monotonic in height and along the wall, and the
        // distance into the brick is least at the box's low end.
        let (row, rows_lo) = Brick::row(lo[2]);
        if Brick::row(hi[2]).0 != row {
            return None;
        }
        let (col, cols_lo) = Brick::col(along_lo, row);
        if Brick::col(along_hi, row).0 != col || Brick::mortar(row, rows_lo, col, cols_lo) {
            return None;
        }
        Some(Brick::color(col, row))
    }

    /// Walls: a brick-like pattern (texture for the tracker and phase correlation), with targets
    /// ringed in white.
    /// The wall across `axis` (0 or 1), on its low side when its inward normal is `positive`.
    pub(super) fn wall(&self, axis: usize, positive: bool, p: [f32; 3]) -> [u8; 3] {
        for (c, r2, ring2, color) in self.on_wall[2 * axis + usize::from(!positive)]
            .iter()
            .map(|&i| &self.targets[i])
        {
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
        let (row, rows) = Brick::row(p[2]);
        let (col, cols) = Brick::col(along, row);
        if Brick::mortar(row, rows, col, cols) {
            return [120, 110, 100];
        }
        Brick::color(col, row)
    }
}

/// The walls' bricks: 0.15 m high and 0.3 m long, every other row offset by half a brick,
/// with mortar between.
struct Brick;

impl Brick {
    /// The row at height `z`, and the height in rows (multiplied by the reciprocal: no
    /// division).
    fn row(z: f32) -> (i32, f32) {
        let rows = z * (1.0 / 0.15);
        (floor_cell(rows), rows)
    }

    /// The column `along` the wall in `row`, and the distance in columns.
    fn col(along: f32, row: i32) -> (i32, f32) {
        let offset = if row & 1 == 0 { 0.0 } else { 0.15 };
        let cols = (along + offset) * (1.0 / 0.3);
        (floor_cell(cols), cols)
    }

    /// Whether a point so far into its brick is on the mortar.
    fn mortar(row: i32, rows: f32, col: i32, cols: f32) -> bool {
        rows - (row as f32) < 0.06 || cols - (col as f32) < 0.03
    }

    /// A brick's colour, with a slight variation from brick to brick (wrapping only for a
    /// wall kilometres long).
    fn color(col: i32, row: i32) -> [u8; 3] {
        let v = col.wrapping_mul(31).wrapping_add(row.wrapping_mul(17)).rem_euclid(7) as u8 * 4;
        [178 + v, 150 + v / 2, 120]
    }
}
