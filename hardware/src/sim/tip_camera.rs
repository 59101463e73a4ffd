//! The simulated tip camera's side of the world: frames rendered from the body's pose at each
//! tick of the clock, through the camera's pipeline.

use super::camera::{Fisheye, Renderer};
use super::scene::ObjectInfo;
use super::{pipeline, scene, SimHandle};
use crate::rig::{Camera, Frame, RigError};

/// The simulated tip camera: an exposure ends at each 1/fps tick of the clock, rendered from
/// the body's pose at that moment, and goes through the camera's [`pipeline::Pipeline`] (blur,
/// noise, transfer) before `grab` delivers it.
#[derive(Debug)]
pub struct SimCamera {
    sim: SimHandle,
    pub renderer: Renderer,
    pipeline: pipeline::Pipeline,
    rendered: Vec<u8>,
    /// Render with [`Renderer::render_reference`] (the ground truth, slow) instead.
    pub reference: bool,
    fps: f64,
    last_tick: Option<u64>,
    seq: u64,
    last_frame_s: f64,
    /// The scene's objects with their pixels, as of the last frame (for `GET /api/sim/objects`).
    pub objects: Vec<ObjectInfo>,
}

/// How long a camera may deliver nothing before `grab` reports a timeout, s.
pub const CAMERA_TIMEOUT_S: f64 = 0.5;

impl SimCamera {
    pub(super) fn new(sim: SimHandle) -> Self {
        let c = sim.lock().config.camera.clone();
        let pipeline = pipeline::Pipeline::new(&c);
        Self {
            sim,
            renderer: Renderer::new(Fisheye::new(c.width, c.height, c.fov_rad)),
            pipeline,
            rendered: Vec::new(),
            reference: false,
            fps: c.fps,
            last_tick: None,
            seq: 0,
            last_frame_s: 0.0,
            objects: Vec::new(),
        }
    }
}

impl Camera for SimCamera {
    fn size(&self) -> (u32, u32) {
        (self.renderer.lens.width, self.renderer.lens.height)
    }

    fn fps(&self) -> f64 {
        self.fps
    }

    fn grab(&mut self, frame: &mut Frame) -> Result<bool, RigError> {
        let now = self.sim.clock.now_s();
        let (w, h) = self.size();
        // A hair of tolerance, so that advancing a clock by exactly 1/fps always makes a new tick.
        let tick = (now * self.fps + 1e-6).floor() as u64;
        if self.last_tick != Some(tick) {
            // Copy what the renderer needs and let go of the world before rendering.
            let (scene, pose, start, time, frozen, dropped) = {
                let w = self.sim.lock();
                (
                    w.scene.clone(),
                    w.tip_pose(),
                    w.tip_pose_before(1.0 / self.fps),
                    w.time_s,
                    w.faults.camera_frozen(),
                    w.faults.camera_dropped(),
                )
            };
            if dropped {
                if now - self.last_frame_s > CAMERA_TIMEOUT_S {
                    return Err(RigError::CameraTimeout {
                        timeout_s: CAMERA_TIMEOUT_S,
                    });
                }
                return Ok(false);
            }
            self.last_tick = Some(tick);
            if frozen && frame.rgb.len() == (w * h * 3) as usize {
                // A stuck camera sends its last image again, byte for byte.
                self.seq += 1;
                self.last_frame_s = now;
                frame.seq = self.seq;
                frame.time_s = time;
                return Ok(true);
            }
            let lens = self.renderer.lens;
            if self.reference {
                self.renderer.render_reference(&scene, &pose, &mut self.rendered);
            } else {
                self.renderer.render(&scene, &pose, &mut self.rendered);
            }
            // The image's motion over the exposure: where the point now at the centre was.
            let ahead = pose.position_world + 10.0 * pose.axis_world();
            let motion = lens
                .project_world(&start, ahead)
                .map_or([0.0; 2], |p| [lens.cx - p[0], lens.cy - p[1]]);
            self.pipeline.expose(
                time,
                &self.rendered,
                scene::objects_seen(&scene, &pose, &lens),
                motion,
                w,
            );
        }
        let Some(arrived) = self.pipeline.arrived(now) else {
            return Ok(false);
        };
        self.objects = arrived.objects;
        self.seq += 1;
        self.last_frame_s = now;
        frame.rgb = arrived.rgb;
        frame.seq = self.seq;
        frame.time_s = arrived.time_s;
        frame.width = w;
        frame.height = h;
        Ok(true)
    }
}
