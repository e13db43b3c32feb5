//! Offscreen rendering of a [`Scene`] (feature `render`): RGB frames from a named [`Camera`], with
//! no window and no display.
//!
//! A [`Renderer`] draws the scene with MuJoCo's own OpenGL renderer on an offscreen EGL context
//! (mujoco-rs's `renderer` feature). libEGL is loaded when the first renderer is built, not when
//! the crate is linked, so building needs no GL; running needs an EGL driver: a GPU's, or Mesa's
//! software rasteriser on a machine without one (Debian / Ubuntu: `apt-get install libegl1
//! libegl-mesa0 libgl1-mesa-dri`). Without one, [`Renderer::new`] fails with
//! [`SimError::Render`] naming those packages.
//!
//! The renderer reads the scene (`&Scene`): it copies the joint coordinates and the cube colours
//! into a MuJoCo data of its own, so rendering never changes a bit of the simulation. The iiwa's
//! magnet face is drawn red ([`MAGNET_ON_RGBA`]) while the magnet is switched on.
//! [`clip`] turns frames into a contact sheet, a PNG and an animated GIF.
//!
//! ```no_run
//! use causarm_sim::render::{Camera, Renderer};
//! use causarm_sim::{Scene, SceneConfig};
//!
//! let mut scene = Scene::new(SceneConfig::iiwa(1))?;
//! scene.reset(7)?;
//! let mut renderer = Renderer::new(&scene, 640, 480)?;
//! let frame = renderer.render(&scene, Camera::Front)?;
//! std::fs::write("front.png", frame.to_png()?).unwrap();
//! # Ok::<(), causarm_sim::SimError>(())
//! ```

pub mod clip;

use crate::{Scene, SimError};
pub use clip::Frame;
use mujoco_rs::mujoco_c::{mjtCamera, mjvGLCamera};
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::{MjRenderer, RendererError};

/// The largest frame side [`Renderer::new`] accepts (pixels).
pub const MAX_SIDE_PX: u32 = 4096;

const HEADLIGHT_AMBIENT: f32 = 0.35;
const HEADLIGHT_DIFFUSE: f32 = 0.5;
/// The shadow map's side (MuJoCo's default 4096 costs a software rasteriser much time).
const SHADOW_MAP_PX: i32 = 1024;

/// The iiwa's magnet face, and its colour while the magnet is switched on (so a clip shows
/// when it is).
const MAGNET_FACE_GEOM: &str = "iiwa_magnet_face";
/// Bright red.
pub const MAGNET_ON_RGBA: [f32; 4] = [1.0, 0.1, 0.1, 1.0];

/// The fixed set of viewpoints. The world frame: the robot's base at the origin, the table top at
/// z = 0, the cubes' area in front of the robot at y ~ 0.45..0.7 m.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Camera {
    /// From in front of the robot (+y), looking back at it over the cubes, 20 deg from above.
    Front,
    /// From the robot's right (+x), looking along -x, 20 deg from above.
    Side,
    /// Straight down onto the table; +x to the right of the image, +y up.
    Top,
}

impl Camera {
    /// Every camera, in documentation order.
    pub const ALL: [Camera; 3] = [Camera::Front, Camera::Side, Camera::Top];

    /// The camera's name: `front`, `side` or `top`.
    pub fn name(self) -> &'static str {
        match self {
            Camera::Front => "front",
            Camera::Side => "side",
            Camera::Top => "top",
        }
    }

    /// The camera named `name` (see [`Camera::name`]); another name is an error listing them.
    pub fn from_name(name: &str) -> Result<Self, SimError> {
        Self::ALL
            .into_iter()
            .find(|c| c.name() == name)
            .ok_or_else(|| SimError::Render { reason: format!("unknown camera `{name}` (known: front, side, top)") })
    }

    /// The free camera's pose: the point looked at (m), the distance to it (m), azimuth and
    /// elevation (deg, MuJoCo's convention: the view direction is
    /// `(cos el cos az, cos el sin az, sin el)`).
    pub fn pose(self) -> ([f64; 3], f64, f64, f64) {
        match self {
            Camera::Front => ([0.0, 0.25, 0.5], 2.6, -90.0, -20.0),
            Camera::Side => ([0.0, 0.25, 0.5], 2.6, 180.0, -20.0),
            Camera::Top => ([0.0, 0.3, 0.0], 2.2, 90.0, -90.0),
        }
    }

    fn mjv(self) -> MjvCamera {
        let (lookat, distance, azimuth, elevation) = self.pose();
        MjvCamera {
            type_: mjtCamera::mjCAMERA_FREE as i32,
            fixedcamid: -1,
            trackbodyid: -1,
            lookat,
            distance,
            azimuth,
            elevation,
            orthographic: 0,
        }
    }
}

impl std::fmt::Display for Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Draws a scene's current state into RGB frames of a fixed size. Built once per scene config
/// (it holds an OpenGL context and a copy of the model); cheap per frame. Not `Send`: an OpenGL
/// context belongs to the thread that made it.
pub struct Renderer {
    inner: MjRenderer,
    /// The renderer's own data: the scene's joint coordinates are copied in before each frame.
    data: MjData<Box<MjModel>>,
    width: u32,
    height: u32,
    /// The OpenGL camera of the last frame, for [`Renderer::project`].
    last: Option<GlCamera>,
    /// The magnet's face geom (the iiwa's), drawn in [`MAGNET_ON_RGBA`] while it is on.
    magnet_face: Option<usize>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer").field("width", &self.width).field("height", &self.height).finish_non_exhaustive()
    }
}

impl Renderer {
    /// A renderer of `width` x `height` pixels (each in 1..=[`MAX_SIDE_PX`]) for scenes of
    /// `scene`'s model. Fails with [`SimError::Render`] when no EGL context opens (the error
    /// names the packages to install) or the size is out of range.
    pub fn new(scene: &Scene, width: u32, height: u32) -> Result<Self, SimError> {
        for (name, side) in [("width", width), ("height", height)] {
            if !(1..=MAX_SIDE_PX).contains(&side) {
                return Err(SimError::Render { reason: format!("frame {name} {side} px is not in 1..={MAX_SIDE_PX}") });
            }
        }
        let mut model = scene.model().clone();
        // MuJoCo's offscreen buffer is the model's `offwidth` x `offheight` (640 x 480 unless the
        // MJCF says otherwise): make it as large as the frames.
        let vis = model.vis_mut();
        vis.global.offwidth = vis.global.offwidth.max(width as i32);
        vis.global.offheight = vis.global.offheight.max(height as i32);
        // A brighter headlight than MuJoCo's default (ambient 0.1, diffuse 0.4): the scene's one
        // light shines straight down, and the arm's sides would be near black.
        vis.headlight.ambient = [HEADLIGHT_AMBIENT; 3];
        vis.headlight.diffuse = [HEADLIGHT_DIFFUSE; 3];
        vis.quality.shadowsize = SHADOW_MAP_PX;
        let inner = MjRenderer::builder()
            .width(width)
            .height(height)
            .rgb(true)
            .depth(false)
            .camera(Camera::Front.mjv())
            .build(&model)
            .map_err(|e| SimError::Render { reason: context_failure(&e) })?;
        let magnet_face = model.name_to_id(MjtObjBase::mjOBJ_GEOM, MAGNET_FACE_GEOM);
        Ok(Renderer { inner, data: MjData::new(Box::new(model)), width, height, last: None, magnet_face })
    }

    /// Frame width (px).
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Frame height (px).
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Renders `scene` as it is now from `camera`. The scene must be of the model the renderer
    /// was built for (another config is refused).
    pub fn render(&mut self, scene: &Scene, camera: Camera) -> Result<Frame, SimError> {
        self.copy_state(scene)?;
        self.inner.set_camera(camera.mjv());
        self.inner.sync_data(&mut self.data).map_err(|e| render_error("syncing the scene", &e))?;
        self.inner.render().map_err(|e| render_error("drawing", &e))?;
        self.last = Some(mono_camera(&self.inner.scene().ffi().camera));
        let rgb = self.inner.rgb_flat().ok_or_else(|| SimError::Render { reason: "RGB output is off".into() })?;
        Frame::new(self.width, self.height, rgb.to_vec())
    }

    /// Where the world point `point_m` appears in the last frame rendered: `[column, row]` in
    /// pixels from the top-left corner (fractional; pixel centres at +0.5), or `None` when it
    /// lies behind the camera or outside the frame, or nothing was rendered yet.
    pub fn project(&self, point_m: [f64; 3]) -> Option<[f64; 2]> {
        let cam = self.last.as_ref()?;
        let right = cross(cam.forward, cam.up);
        let d = [point_m[0] - cam.pos[0], point_m[1] - cam.pos[1], point_m[2] - cam.pos[2]];
        let depth = dot(d, cam.forward);
        if depth <= cam.near {
            return None;
        }
        // The frustum of mjr_render: [bottom, top] at the near plane vertically, and centred on
        // `center` horizontally with the viewport's aspect ratio.
        let (near, bottom, top) = (cam.near, cam.bottom, cam.top);
        let half_width = 0.5 * f64::from(self.width) / f64::from(self.height) * (top - bottom);
        let x = dot(d, right) * near / depth;
        let y = dot(d, cam.up) * near / depth;
        let u = (x - (cam.center - half_width)) / (2.0 * half_width);
        let v = (y - bottom) / (top - bottom);
        let pixel = [u * f64::from(self.width), (1.0 - v) * f64::from(self.height)];
        let inside =
            (0.0..f64::from(self.width)).contains(&pixel[0]) && (0.0..f64::from(self.height)).contains(&pixel[1]);
        inside.then_some(pixel)
    }

    /// Copies what the picture shows of `scene` into the renderer's data: the generalized
    /// coordinates and the geom colours (the cubes' are drawn per reset).
    fn copy_state(&mut self, scene: &Scene) -> Result<(), SimError> {
        let (qpos, rgba) = (scene.qpos(), scene.model().geom_rgba());
        if qpos.len() != self.data.qpos().len() || rgba.len() != self.data.model().geom_rgba().len() {
            return Err(SimError::Render {
                reason: format!(
                    "the scene has {} coordinates and {} geoms, the renderer was built for {} and {}",
                    qpos.len(),
                    rgba.len(),
                    self.data.qpos().len(),
                    self.data.model().geom_rgba().len()
                ),
            });
        }
        self.data.qpos_mut().copy_from_slice(qpos);
        // SAFETY: only the colours of existing geoms change; no size or address does.
        let colours = unsafe { self.data.model_mut().geom_rgba_mut() };
        colours.copy_from_slice(rgba);
        if let Some(face) = self.magnet_face.filter(|_| scene.observe().magnet_on) {
            colours[face] = MAGNET_ON_RGBA;
        }
        self.data.kinematics();
        Ok(())
    }
}

/// The camera a mono picture is drawn from: MuJoCo's scene holds one per eye (apart by the
/// model's `ipd`) and mjr_render draws from their average, as `mjv_averageCamera` makes it.
#[derive(Debug, Clone, Copy)]
struct GlCamera {
    pos: [f64; 3],
    forward: [f64; 3],
    up: [f64; 3],
    center: f64,
    bottom: f64,
    top: f64,
    near: f64,
}

fn mono_camera(eyes: &[mjvGLCamera; 2]) -> GlCamera {
    let mean3 = |f: fn(&mjvGLCamera) -> [f32; 3]| {
        [0, 1, 2].map(|i| 0.5 * (f64::from(f(&eyes[0])[i]) + f64::from(f(&eyes[1])[i])))
    };
    let mean = |f: fn(&mjvGLCamera) -> f32| 0.5 * (f64::from(f(&eyes[0])) + f64::from(f(&eyes[1])));
    let forward = normalised(mean3(|c| c.forward));
    let up = mean3(|c| c.up);
    // Up made orthogonal to forward, as mjv_averageCamera does.
    let along = dot(up, forward);
    let up = normalised([0, 1, 2].map(|i| up[i] - along * forward[i]));
    GlCamera {
        pos: mean3(|c| c.pos),
        forward,
        up,
        center: mean(|c| c.frustum_center),
        bottom: mean(|c| c.frustum_bottom),
        top: mean(|c| c.frustum_top),
        near: mean(|c| c.frustum_near),
    }
}

fn normalised(v: [f64; 3]) -> [f64; 3] {
    let n = dot(v, v).sqrt();
    v.map(|c| c / n)
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// A renderer error with its whole chain of causes (mujoco-rs's own message is only the kind).
fn chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}

fn render_error(what: &str, e: &RendererError) -> SimError {
    SimError::Render { reason: format!("{what}: {}", chain(e)) }
}

/// The error of a renderer that could not be built, with what to install when no OpenGL context
/// opened.
fn context_failure(e: &RendererError) -> String {
    match e {
        RendererError::GlutinError(_) => format!(
            "no offscreen OpenGL context could be opened through EGL ({}); install an EGL driver: on Debian / \
             Ubuntu `apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri` (Mesa's software rasteriser, no GPU \
             needed), or your GPU's driver",
            chain(e)
        ),
        other => format!("building the renderer: {}", chain(other)),
    }
}
