//! The simulated room: textured floor and walls, targets painted on the walls, tables, boxes
//! that the gripper can carry, and place markers; and the poses that tie the robot into it.
//!
//! World frame: z up. The robot's base is on the wall x = x_min, its backbone pointing along
//! world +x when straight, with robot x (sPAM 1's side) pointing down and robot y along world y.

use super::config::{SceneConfig, TargetConfig};
pub use crate::model::kinematics::robot_from_tip;
use crate::model::kinematics::tip_from_arc;
use nalgebra::{Matrix3, Vector3};

/// World from robot-base rotation: columns are the robot's axes in world coordinates.
pub fn world_from_robot() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0)
}

/// Tip camera axes in the tip frame: image x right = -tip y, image y down = tip x (down when
/// straight), optical axis = tip z.
pub fn tip_from_camera() -> Matrix3<f64> {
    Matrix3::new(0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
}

/// Where the tip and its camera are in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipPose {
    pub position_world: Vector3<f64>,
    pub world_from_tip: Matrix3<f64>,
    pub world_from_camera: Matrix3<f64>,
}

impl TipPose {
    /// On one constant-curvature arc (the paper's model of the shape).
    pub fn new(base_world: [f64; 3], bend: [f64; 2], length_m: f64) -> Self {
        Self::from_robot(
            base_world,
            Vector3::from(tip_from_arc(bend, length_m)),
            robot_from_tip(bend),
        )
    }

    /// From the tip's position and frame in the robot's base frame (any shape).
    pub fn from_robot(base_world: [f64; 3], tip_m: Vector3<f64>, robot_from_tip: Matrix3<f64>) -> Self {
        let wr = world_from_robot();
        let position_world = Vector3::from(base_world) + wr * tip_m;
        let world_from_tip = wr * robot_from_tip;
        Self {
            position_world,
            world_from_tip,
            world_from_camera: world_from_tip * tip_from_camera(),
        }
    }

    /// The tip's axis (where the camera looks), a unit vector in the world.
    pub fn axis_world(&self) -> Vector3<f64> {
        self.world_from_tip.column(2).into_owned()
    }

    /// The vacuum cup's face: `reach` m out of the tip's centre along its axis.
    pub fn cup_world(&self, reach: f64) -> Vector3<f64> {
        self.position_world + reach * self.axis_world()
    }
}

/// An axis-aligned solid: min and max corners, and flat colours for its sides and its top.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solid {
    pub min: Vector3<f64>,
    pub max: Vector3<f64>,
    pub color: [u8; 3],
    pub top_color: [u8; 3],
}

/// A box the gripper can carry.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneBox {
    pub name: String,
    /// Centre of the bottom face.
    pub position: Vector3<f64>,
    pub size: Vector3<f64>,
    pub mass_kg: f64,
    /// The top face's colour (its lid, what the camera and `/api/features` find).
    pub color: [u8; 3],
    pub side_color: [u8; 3],
    /// Downward speed while falling, m/s.
    pub fall_speed: f64,
    /// Offset of the box's bottom centre from the vacuum cup, world frame, while carried.
    pub carried_offset: Option<Vector3<f64>>,
}

impl SceneBox {
    pub fn solid(&self) -> Solid {
        let half = Vector3::new(0.5 * self.size[0], 0.5 * self.size[1], 0.0);
        Solid {
            min: self.position - half,
            max: self.position + half + Vector3::new(0.0, 0.0, self.size[2]),
            color: self.side_color,
            top_color: self.color,
        }
    }

    pub fn top_center(&self) -> Vector3<f64> {
        self.position + Vector3::new(0.0, 0.0, self.size[2])
    }
}

/// The whole room, mutable only in its boxes.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub config: SceneConfig,
    pub tables: Vec<Solid>,
    pub boxes: Vec<SceneBox>,
    /// The vacuum in the cup, as a fraction of the full vacuum (0: atmosphere).
    pub vacuum_level: f64,
}

/// What the gripper did in one step, for the event log.
#[derive(Debug, Clone, PartialEq)]
pub enum GripEvent {
    Picked(String),
}

/// Where a point is pressed into a solid: the depth (m) and the outward normal of the face it
/// is nearest to.
fn penetration(s: &Solid, p: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
    if (0..3).any(|k| p[k] <= s.min[k] || p[k] >= s.max[k]) {
        return None;
    }
    let mut best = (f64::INFINITY, Vector3::zeros());
    for k in 0..3 {
        for (depth, sign) in [(s.max[k] - p[k], 1.0), (p[k] - s.min[k], -1.0)] {
            if depth < best.0 {
                let mut n = Vector3::zeros();
                n[k] = sign;
                best = (depth, n);
            }
        }
    }
    Some(best)
}

/// An object as `GET /api/sim/objects` reports it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ObjectInfo {
    pub name: String,
    pub kind: &'static str,
    pub position_m: [f64; 3],
    pub pixel: Option<[f64; 2]>,
}

impl Scene {
    pub fn new(config: &SceneConfig) -> Self {
        let tables = config
            .tables
            .iter()
            .map(|t| {
                let c = Vector3::from(t.top_center_m);
                Solid {
                    min: Vector3::new(c[0] - 0.5 * t.size_m[0], c[1] - 0.5 * t.size_m[1], 0.0),
                    max: Vector3::new(c[0] + 0.5 * t.size_m[0], c[1] + 0.5 * t.size_m[1], c[2]),
                    color: t.color,
                    top_color: t.color,
                }
            })
            .collect();
        let mut scene = Self {
            config: config.clone(),
            tables,
            boxes: Vec::new(),
            vacuum_level: 0.0,
        };
        scene.boxes = config
            .boxes
            .iter()
            .map(|b| SceneBox {
                name: b.name.clone(),
                position: Vector3::from(b.position_m),
                size: Vector3::from(b.size_m),
                mass_kg: b.mass_kg,
                color: b.color,
                side_color: b.side_color.unwrap_or(b.color),
                fall_speed: 0.0,
                carried_offset: None,
            })
            .collect();
        // Settle every box onto its support.
        for i in 0..scene.boxes.len() {
            let z = scene.support_height(i);
            scene.boxes[i].position[2] = z;
        }
        scene
    }

    /// The height of the highest surface under box `i`'s centre (tables, other boxes, floor).
    /// A box released partly inside a surface (the cup pressed it there) rests on top of it.
    pub fn support_height(&self, i: usize) -> f64 {
        let b = &self.boxes[i];
        let (x, y, z) = (b.position[0], b.position[1], b.position[2] + b.size[2]);
        let under =
            |s: &Solid| x >= s.min[0] && x <= s.max[0] && y >= s.min[1] && y <= s.max[1] && s.max[2] <= z + 1e-9;
        let tables = self.tables.iter().filter(|s| under(s)).map(|s| s.max[2]);
        let boxes = self
            .boxes
            .iter()
            .enumerate()
            .filter(|(j, o)| *j != i && o.carried_offset.is_none())
            .map(|(_, o)| o.solid())
            .filter(|s| under(s))
            .map(|s| s.max[2]);
        tables.chain(boxes).fold(0.0, f64::max)
    }

    pub fn carried_mass_kg(&self) -> f64 {
        self.boxes
            .iter()
            .filter(|b| b.carried_offset.is_some())
            .map(|b| b.mass_kg)
            .sum()
    }

    pub fn holding(&self) -> bool {
        self.boxes.iter().any(|b| b.carried_offset.is_some())
    }

    /// The box whose face the cup seals on: the cup within `gripper_seal_distance_m` of the
    /// face (or pressed into it), over the face, and its axis within `gripper_seal_angle_rad`
    /// of the face's normal. The bottom face sits on its support and cannot be reached.
    pub fn seal_on(&self, tip: &TipPose) -> Option<usize> {
        let c = &self.config;
        let p = tip.cup_world(c.gripper_reach_m);
        let axis = tip.axis_world();
        let cos_max = c.gripper_seal_angle_rad.cos();
        self.boxes.iter().position(|b| {
            if b.carried_offset.is_some() {
                return false;
            }
            let s = b.solid();
            let centre = 0.5 * (s.min + s.max);
            let half = 0.5 * (s.max - s.min);
            // Top, then the four sides: outward normal along axis k with this sign.
            [(2, 1.0), (0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)]
                .iter()
                .any(|&(k, sign)| {
                    let out = sign * (p[k] - centre[k]) - half[k];
                    let over = (0..3).filter(|&j| j != k).all(|j| (p[j] - centre[j]).abs() <= half[j]);
                    let facing = -sign * axis[k] >= cos_max;
                    over && facing && out <= c.gripper_seal_distance_m && out >= -0.5 * half[k]
                })
        })
    }

    /// The vacuum builds in a sealed cup and leaks away from an open one; at half the full
    /// vacuum the cup holds its box, which then moves with it.
    pub fn step_gripper(&mut self, dt: f64, tip: &TipPose, vacuum_on: bool) -> Option<GripEvent> {
        let sealed = if self.holding() { None } else { self.seal_on(tip) };
        let tau = self.config.gripper_vacuum_time_s;
        if vacuum_on && (sealed.is_some() || self.holding()) {
            self.vacuum_level += (1.0 - self.vacuum_level) * (dt / tau).min(1.0);
        } else {
            // An open cup leaks its vacuum at once, on the scale of one step of the pump.
            self.vacuum_level -= self.vacuum_level * (dt / (0.1 * tau)).min(1.0);
        }
        let i = sealed?;
        if self.vacuum_level < 0.5 {
            return None;
        }
        let cup = tip.cup_world(self.config.gripper_reach_m);
        let b = &mut self.boxes[i];
        b.carried_offset = Some(b.position - cup);
        b.fall_speed = 0.0;
        Some(GripEvent::Picked(b.name.clone()))
    }

    /// The force (world, N) the solids press back on the cup with: the cup itself pressed into
    /// a table or a free box, and a carried box pressed into whatever is under it (the floor,
    /// a table, another box). A penalty contact: `contact_stiffness_n_per_m` times the depth.
    pub fn contact_force(&self, tip: &TipPose) -> Vector3<f64> {
        let k = self.config.contact_stiffness_n_per_m;
        let cup = tip.cup_world(self.config.gripper_reach_m);
        // Allocation-free: this runs in every physics step.
        let free = || {
            self.tables.iter().copied().chain(
                self.boxes
                    .iter()
                    .filter(|b| b.carried_offset.is_none())
                    .map(SceneBox::solid),
            )
        };
        let mut f = Vector3::zeros();
        for s in free() {
            if let Some((depth, n)) = penetration(&s, &cup) {
                f += k * depth * n;
            }
        }
        if cup[2] < 0.0 {
            f[2] += -k * cup[2];
        }
        for (b, offset) in self.boxes.iter().filter_map(|b| b.carried_offset.map(|o| (b, o))) {
            // The carried box where the cup holds it, against the surfaces under its footprint.
            let at = cup + offset;
            let (lo, hi) = (
                at - Vector3::new(0.5 * b.size[0], 0.5 * b.size[1], 0.0),
                at + Vector3::new(0.5 * b.size[0], 0.5 * b.size[1], 0.0),
            );
            let mut support: f64 = 0.0;
            for s in free() {
                let overlaps = lo[0] < s.max[0] && hi[0] > s.min[0] && lo[1] < s.max[1] && hi[1] > s.min[1];
                // A surface the box is on or in (not one far below its top).
                if overlaps && s.max[2] < at[2] + b.size[2] {
                    support = support.max(s.max[2]);
                }
            }
            if at[2] < support {
                f[2] += k * (support - at[2]);
            }
        }
        f
    }

    /// Lets go of whatever is held; it then falls to the surface below. Returns its name.
    pub fn release(&mut self) -> Option<String> {
        self.vacuum_level = 0.0;
        let b = self.boxes.iter_mut().find(|b| b.carried_offset.is_some())?;
        b.carried_offset = None;
        Some(b.name.clone())
    }

    /// Moves carried boxes with the cup and lets free ones fall under gravity.
    pub fn step(&mut self, dt: f64, tip: &TipPose) {
        let cup = tip.cup_world(self.config.gripper_reach_m);
        for i in 0..self.boxes.len() {
            if let Some(offset) = self.boxes[i].carried_offset {
                self.boxes[i].position = cup + offset;
                continue;
            }
            let support = self.support_height(i);
            let b = &mut self.boxes[i];
            if b.position[2] > support + 1e-9 {
                b.fall_speed += super::body::G * dt;
                b.position[2] = (b.position[2] - b.fall_speed * dt).max(support);
            } else {
                b.position[2] = support;
                b.fall_speed = 0.0;
            }
        }
    }

    /// Every named object, with its pixel in the camera (if it is in view).
    pub fn objects(&self, project: impl Fn(Vector3<f64>) -> Option<[f64; 2]>) -> Vec<ObjectInfo> {
        let info = |name: &str, kind: &'static str, p: Vector3<f64>| ObjectInfo {
            name: name.to_string(),
            kind,
            position_m: [p[0], p[1], p[2]],
            pixel: project(p),
        };
        let mut out = Vec::new();
        for b in &self.boxes {
            out.push(info(&b.name, "box", b.top_center()));
        }
        for t in &self.config.targets {
            out.push(info(&t.name, "target", Vector3::from(t.position_m)));
        }
        for m in &self.config.markers {
            out.push(info(&m.name, "marker", Vector3::from(m.position_m)));
        }
        for (t, solid) in self.config.tables.iter().zip(&self.tables) {
            let c = 0.5 * (solid.min + solid.max);
            out.push(info(&t.name, "table", Vector3::new(c[0], c[1], solid.max[2])));
        }
        out
    }

    pub fn target(&self, name: &str) -> Option<&TargetConfig> {
        self.config.targets.iter().find(|t| t.name == name)
    }
}
/// The scene's objects and the vacuum cup (kind "gripper"), with their pixels from `pose`.
pub fn objects_seen(scene: &Scene, pose: &TipPose, lens: &super::camera::Fisheye) -> Vec<ObjectInfo> {
    let mut objects = scene.objects(|p| lens.project_world(pose, p));
    let cup = pose.cup_world(scene.config.gripper_reach_m);
    objects.push(ObjectInfo {
        name: "cup".into(),
        kind: "gripper",
        position_m: [cup[0], cup[1], cup[2]],
        pixel: lens.project_world(pose, cup),
    });
    objects
}
