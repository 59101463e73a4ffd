//! `[sim]`: the simulated robot's physics parameters and its room, as TOML.

use crate::config::{non_negative, positive, ConfigError};
use serde::Deserialize;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Seeds the sensor noise; a lockstep run is deterministic for a given seed.
    pub seed: u64,
    /// Physics integration step, s.
    pub physics_step_s: f64,
    pub pneumatics: PneumaticsConfig,
    pub body: BodyConfig,
    pub camera: CameraConfig,
    pub scene: SceneConfig,
}

/// Valves (ISO 6358), chambers (ideal gas) and sensors (MPX5100DP).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PneumaticsConfig {
    /// Regulated supply, gauge Pa.
    pub supply_pressure_pa: f64,
    pub atmosphere_pa: f64,
    pub temperature_k: f64,
    /// ISO 6358 sonic conductance C of one valve fully open, m^3/(s Pa).
    pub valve_sonic_conductance: f64,
    /// ISO 6358 critical pressure ratio b.
    pub valve_critical_ratio: f64,
    /// First-order lag of the valve spool, s.
    pub valve_time_constant_s: f64,
    /// Inflated volume of each chamber, m^3, in chamber order (backbone, sPAM 1-3).
    pub chamber_volume_m3: [f64; 4],
    /// Tubing and fittings: the volume left when a chamber is flat, m^3.
    pub dead_volume_m3: f64,
    /// A flat film tube fills most of its volume below this gauge pressure, Pa.
    pub inflation_pressure_pa: f64,
    /// MPX5100DP supply voltage, V.
    pub sensor_supply_v: f64,
    /// Sensor output noise, expressed in Pa (1 sigma).
    pub sensor_noise_pa: f64,
    pub adc_bits: u32,
    pub adc_full_scale_v: f64,
}

/// The "truth" body: what the paper's model does not know.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyConfig {
    /// First bending mode at nominal backbone pressure, Hz.
    pub bending_frequency_hz: f64,
    /// Axial mode, Hz.
    pub axial_frequency_hz: f64,
    pub damping_ratio: f64,
    /// sPAM friction: tension rises this fraction while stretching and falls while returning (Fig. 8c).
    pub hysteresis: f64,
    /// Dahl's friction length: how much sPAM length change takes the friction 63 % of the way
    /// to its new direction's value, m.
    #[serde(default = "default_friction_length_m")]
    pub friction_length_m: f64,
    /// Mounting errors of the sPAMs' angles, rad.
    pub spam_angle_errors_rad: [f64; 3],
    /// Manufacturing spread of the sPAMs' stiffness, as factors.
    pub spam_stiffness_scale: [f64; 3],
    /// The true backbone bending stiffness against the configured law, as a factor.
    pub bending_stiffness_scale: f64,
    /// The arm's own mass (film tubes, o-rings), spread along the backbone, kg.
    #[serde(default = "default_arm_mass_kg")]
    pub arm_mass_kg: f64,
    /// What the tip carries always: the camera, the cup and its fitting, kg.
    #[serde(default = "default_tip_mass_kg")]
    pub tip_mass_kg: f64,
    /// The truth body's shape under gravity: this many segments of constant curvature each
    /// (with `truth = "arc"`).
    #[serde(default = "default_sag_segments")]
    pub sag_segments: usize,
    /// Where the body's rest shape comes from: "arc" (the arc's coordinates with gravity's sag)
    /// or "rod" (the rod of `sim/rod`: tendons, gravity on the deformed shape, sections that
    /// wrinkle; the arc's coordinates carry the dynamics toward it).
    #[serde(default)]
    pub truth: BodyTruth,
    /// The rod's segments (with `truth = "rod"`).
    #[serde(default = "default_rod_segments")]
    pub rod_segments: usize,
    /// How often the rod's rest shape is solved again, s of robot time (with `truth = "rod"`).
    #[serde(default = "default_rod_period_s")]
    pub rod_period_s: f64,
}

/// The truth body's rest shape: `sim.body.truth`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BodyTruth {
    #[default]
    Arc,
    Rod,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    /// Full field of view across the image width, rad (170 degrees for the paper's camera).
    pub fov_rad: f64,
    /// From the end of a frame's exposure (one frame period long) to its delivery, s.
    #[serde(default = "default_transfer_s")]
    pub transfer_s: f64,
    /// Blur each frame over its exposure (one frame period): the image smeared along its
    /// motion, and the frame stamped at mid-exposure. Off: a frame shows its exposure's end.
    #[serde(default = "default_motion_blur")]
    pub motion_blur: bool,
    /// Sensor noise, standard deviation in grey levels (0-255) per channel.
    #[serde(default = "default_noise_std")]
    pub noise_std: f64,
}

fn default_light_m() -> [f64; 3] {
    [1.0, 0.0, 2.4]
}

fn default_seal_distance_m() -> f64 {
    0.004
}

fn default_seal_angle_rad() -> f64 {
    15f64.to_radians()
}

fn default_vacuum_time_s() -> f64 {
    0.3
}

fn default_contact_stiffness() -> f64 {
    300.0
}

fn default_arm_mass_kg() -> f64 {
    0.010
}

fn default_tip_mass_kg() -> f64 {
    0.006
}

fn default_sag_segments() -> usize {
    8
}

fn default_rod_segments() -> usize {
    8
}

fn default_rod_period_s() -> f64 {
    0.02
}

fn default_friction_length_m() -> f64 {
    0.001
}

fn default_motion_blur() -> bool {
    true
}

fn default_transfer_s() -> f64 {
    0.015
}

fn default_noise_std() -> f64 {
    2.0
}

/// The room: world frame z up, robot base mounted on the wall x = 0 pointing along +x, with
/// sPAM 1 (psi = 0) pulling the tip down.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// Where the backbone starts, world m.
    pub base_position_m: [f64; 3],
    /// Room extent: [x_min, x_max, y_min, y_max, height], m.
    pub room_m: [f64; 5],
    /// Size of the floor's checker squares, m.
    pub floor_tile_m: f64,
    /// How far the vacuum cup sticks out of the tip's centre along its axis, m. The tip camera
    /// looks along the same axis, so a feature at the image centre and this far away is where
    /// the cup seals.
    pub gripper_reach_m: f64,
    /// The cup seals on a face it is within this distance of, m...
    #[serde(default = "default_seal_distance_m")]
    pub gripper_seal_distance_m: f64,
    /// ... with its axis within this angle of the face's normal, rad.
    #[serde(default = "default_seal_angle_rad")]
    pub gripper_seal_angle_rad: f64,
    /// Time constant of the vacuum's build-up in a sealed cup, s. The cup holds (its vacuum
    /// switch closes) at half the full vacuum.
    #[serde(default = "default_vacuum_time_s")]
    pub gripper_vacuum_time_s: f64,
    /// The room's lamp, a point light, world m.
    #[serde(default = "default_light_m")]
    pub light_m: [f64; 3],
    /// Stiffness of the contact between the cup, or a carried box, and a solid, N/m.
    #[serde(default = "default_contact_stiffness")]
    pub contact_stiffness_n_per_m: f64,
    #[serde(default)]
    pub tables: Vec<TableConfig>,
    #[serde(default)]
    pub boxes: Vec<BoxConfig>,
    #[serde(default)]
    pub targets: Vec<TargetConfig>,
    #[serde(default)]
    pub markers: Vec<MarkerConfig>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableConfig {
    pub name: String,
    /// Centre of the top face, m.
    pub top_center_m: [f64; 3],
    /// Extent in x and y, m.
    pub size_m: [f64; 2],
    pub color: [u8; 3],
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxConfig {
    pub name: String,
    /// Centre of the bottom face, m (it drops onto whatever is below).
    pub position_m: [f64; 3],
    pub size_m: [f64; 3],
    pub mass_kg: f64,
    /// The top face (a coloured lid: the feature to servo onto).
    pub color: [u8; 3],
    /// The four sides (default: the lid's colour).
    #[serde(default)]
    pub side_color: Option<[u8; 3]>,
}

/// A coloured disc painted on a wall, for pointing at.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetConfig {
    pub name: String,
    /// Centre, m; it must lie on a wall.
    pub position_m: [f64; 3],
    pub radius_m: f64,
    pub color: [u8; 3],
}

/// A coloured square painted on a table top or the floor: where to place a box.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerConfig {
    pub name: String,
    pub position_m: [f64; 3],
    pub size_m: f64,
    pub color: [u8; 3],
}

impl SimConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("sim.physics_step_s", self.physics_step_s)?;
        if self.physics_step_s > 0.002 {
            return Err(ConfigError::new(
                "sim.physics_step_s",
                "must be at most 0.002 s for the physics to stay stable",
            ));
        }
        let p = &self.pneumatics;
        positive("sim.pneumatics.supply_pressure_pa", p.supply_pressure_pa)?;
        positive("sim.pneumatics.atmosphere_pa", p.atmosphere_pa)?;
        positive("sim.pneumatics.temperature_k", p.temperature_k)?;
        positive("sim.pneumatics.valve_sonic_conductance", p.valve_sonic_conductance)?;
        if !(p.valve_critical_ratio > 0.0 && p.valve_critical_ratio < 1.0) {
            return Err(ConfigError::new(
                "sim.pneumatics.valve_critical_ratio",
                "must lie in (0, 1)",
            ));
        }
        positive("sim.pneumatics.valve_time_constant_s", p.valve_time_constant_s)?;
        for (i, v) in p.chamber_volume_m3.iter().enumerate() {
            positive(&format!("sim.pneumatics.chamber_volume_m3[{i}]"), *v)?;
        }
        positive("sim.pneumatics.dead_volume_m3", p.dead_volume_m3)?;
        positive("sim.pneumatics.inflation_pressure_pa", p.inflation_pressure_pa)?;
        positive("sim.pneumatics.sensor_supply_v", p.sensor_supply_v)?;
        non_negative("sim.pneumatics.sensor_noise_pa", p.sensor_noise_pa)?;
        if !(4..=24).contains(&p.adc_bits) {
            return Err(ConfigError::new("sim.pneumatics.adc_bits", "must be within 4..=24"));
        }
        positive("sim.pneumatics.adc_full_scale_v", p.adc_full_scale_v)?;
        let b = &self.body;
        positive("sim.body.bending_frequency_hz", b.bending_frequency_hz)?;
        positive("sim.body.axial_frequency_hz", b.axial_frequency_hz)?;
        positive("sim.body.damping_ratio", b.damping_ratio)?;
        if !(b.hysteresis.is_finite() && (0.0..0.5).contains(&b.hysteresis)) {
            return Err(ConfigError::new("sim.body.hysteresis", "must lie in [0, 0.5)"));
        }
        for (i, s) in b.spam_stiffness_scale.iter().enumerate() {
            positive(&format!("sim.body.spam_stiffness_scale[{i}]"), *s)?;
        }
        for (i, a) in b.spam_angle_errors_rad.iter().enumerate() {
            if !(a.is_finite() && a.abs() < 0.5) {
                return Err(ConfigError::new(
                    format!("sim.body.spam_angle_errors_rad[{i}]"),
                    "must be finite and under 0.5 rad",
                ));
            }
        }
        positive("sim.body.bending_stiffness_scale", b.bending_stiffness_scale)?;
        positive("sim.body.friction_length_m", b.friction_length_m)?;
        non_negative("sim.body.arm_mass_kg", b.arm_mass_kg)?;
        non_negative("sim.body.tip_mass_kg", b.tip_mass_kg)?;
        if !(1..=64).contains(&b.sag_segments) {
            return Err(ConfigError::new("sim.body.sag_segments", "must be within 1..=64"));
        }
        if !(2..=64).contains(&b.rod_segments) {
            return Err(ConfigError::new("sim.body.rod_segments", "must be within 2..=64"));
        }
        if !(b.rod_period_s.is_finite() && b.rod_period_s > 0.0 && b.rod_period_s <= 0.1) {
            return Err(ConfigError::new("sim.body.rod_period_s", "must lie in (0, 0.1] s"));
        }
        let c = &self.camera;
        if !(16..=4096).contains(&c.width) || !(16..=4096).contains(&c.height) {
            return Err(
                ConfigError::new("sim.camera.width", "width and height must be within 16..=4096")
                    .and("sim.camera.height"),
            );
        }
        positive("sim.camera.fps", c.fps)?;
        if !(c.fov_rad > 0.1 && c.fov_rad < std::f64::consts::TAU * 0.5 * 1.2) {
            return Err(ConfigError::new("sim.camera.fov_rad", "must lie in (0.1, 1.2 pi)"));
        }
        if !(c.transfer_s.is_finite() && (0.0..=1.0).contains(&c.transfer_s)) {
            return Err(ConfigError::new("sim.camera.transfer_s", "must lie within 0..=1 s"));
        }
        if !(c.noise_std.is_finite() && (0.0..=64.0).contains(&c.noise_std)) {
            return Err(ConfigError::new(
                "sim.camera.noise_std",
                "must lie within 0..=64 grey levels",
            ));
        }
        let s = &self.scene;
        let [x0, x1, y0, y1, h] = s.room_m;
        if !(x0 < x1 && y0 < y1 && h > 0.0) {
            return Err(ConfigError::new(
                "sim.scene.room_m",
                "must be [x_min, x_max, y_min, y_max, height] with min < max",
            ));
        }
        let inside = |p: [f64; 3]| p[0] > x0 && p[0] < x1 && p[1] > y0 && p[1] < y1 && p[2] > 0.0 && p[2] < h;
        let b = s.base_position_m;
        let on_or_inside = b[0] >= x0 && b[0] <= x1 && b[1] >= y0 && b[1] <= y1 && b[2] >= 0.0 && b[2] <= h;
        if !on_or_inside {
            return Err(
                ConfigError::new("sim.scene.base_position_m", "must lie inside the room").and("sim.scene.room_m"),
            );
        }
        positive("sim.scene.floor_tile_m", s.floor_tile_m)?;
        if !inside(s.light_m) {
            return Err(ConfigError::new("sim.scene.light_m", "must lie inside the room").and("sim.scene.room_m"));
        }
        if !(s.gripper_reach_m.is_finite() && (0.0..=0.2).contains(&s.gripper_reach_m)) {
            return Err(ConfigError::new(
                "sim.scene.gripper_reach_m",
                "must lie within 0..=0.2 m",
            ));
        }
        if !(s.gripper_seal_distance_m.is_finite() && (0.0..=0.05).contains(&s.gripper_seal_distance_m)) {
            return Err(ConfigError::new(
                "sim.scene.gripper_seal_distance_m",
                "must lie within 0..=0.05 m",
            ));
        }
        if !(s.gripper_seal_angle_rad.is_finite() && (0.0..=1.5).contains(&s.gripper_seal_angle_rad)) {
            return Err(ConfigError::new(
                "sim.scene.gripper_seal_angle_rad",
                "must lie within 0..=1.5 rad",
            ));
        }
        positive("sim.scene.gripper_vacuum_time_s", s.gripper_vacuum_time_s)?;
        if !(s.contact_stiffness_n_per_m.is_finite() && (1.0..=5000.0).contains(&s.contact_stiffness_n_per_m)) {
            return Err(ConfigError::new(
                "sim.scene.contact_stiffness_n_per_m",
                "must lie within 1..=5000 N/m",
            ));
        }
        for (i, b) in s.boxes.iter().enumerate() {
            positive(&format!("sim.scene.boxes[{i}].mass_kg"), b.mass_kg)?;
            if b.size_m.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(ConfigError::new(
                    format!("sim.scene.boxes[{i}].size_m"),
                    "must be positive",
                ));
            }
            if !inside(b.position_m) {
                return Err(
                    ConfigError::new(format!("sim.scene.boxes[{i}].position_m"), "must lie inside the room")
                        .and("sim.scene.room_m"),
                );
            }
        }
        for (i, t) in s.tables.iter().enumerate() {
            if t.size_m.iter().any(|v| !(v.is_finite() && *v > 0.0)) || !inside(t.top_center_m) {
                return Err(ConfigError::new(
                    format!("sim.scene.tables[{i}]"),
                    "needs a positive size and a top inside the room",
                )
                .and("sim.scene.room_m"));
            }
        }
        for (i, t) in s.targets.iter().enumerate() {
            positive(&format!("sim.scene.targets[{i}].radius_m"), t.radius_m)?;
            let p = t.position_m;
            let on_wall = [
                (p[0] - x0).abs(),
                (p[0] - x1).abs(),
                (p[1] - y0).abs(),
                (p[1] - y1).abs(),
            ]
            .iter()
            .any(|d| *d < 1e-6);
            if !on_wall {
                return Err(ConfigError::new(
                    format!("sim.scene.targets[{i}].position_m"),
                    "must lie on a wall (x or y at the room's bound)",
                )
                .and("sim.scene.room_m"));
            }
        }
        for (i, m) in s.markers.iter().enumerate() {
            positive(&format!("sim.scene.markers[{i}].size_m"), m.size_m)?;
        }
        let mut names: Vec<&str> = s
            .boxes
            .iter()
            .map(|b| b.name.as_str())
            .chain(s.targets.iter().map(|t| t.name.as_str()))
            .chain(s.markers.iter().map(|m| m.name.as_str()))
            .chain(s.tables.iter().map(|t| t.name.as_str()))
            .collect();
        if let Some(n) = names.iter().find(|n| **n == "cup") {
            return Err(ConfigError::new(
                "sim.scene",
                format!("object name {n:?} is the gripper's"),
            ));
        }
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(ConfigError::new(
                "sim.scene",
                format!("object name {:?} is used twice", w[0]),
            ));
        }
        Ok(())
    }
}
