//! Offscreen rendering of a task's cameras.
//!
//! [`Cameras`] builds MuJoCo's scene for each camera (`mjv_updateScene`), draws it
//! (`mjr_render`) and reads the pixels back (`mjr_readPixels`), flipped into top-down rows. It
//! owns its scene and rendering context (the GL context comes from mujoco-rs's `MjRenderer`),
//! so that [`Cameras::enable_profiling`] can time each stage apart: with Mesa's llvmpipe,
//! `mjr_render` runs the vertex work and the rasterisation waits for the read-back, so a
//! `glFinish` between them separates the two. Where the time goes, and why the built-in scenes
//! ask for coarser tessellation (`<quality numslices numstacks numquads>`), is in BENCHMARKS.md.

use std::mem::ManuallyDrop;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mujoco_rs::mujoco_c::mjr_finish;
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use s2s_data::Image;

use crate::SimError;
use crate::env::SimModel;

/// Makes Mesa's llvmpipe rasterise on the thread that reads the pixels (`LP_NUM_THREADS=0`)
/// unless the user set `LP_NUM_THREADS`. By default llvmpipe hands each frame to rasteriser
/// threads of its own, one per core; our environment threads already keep the cores busy, and
/// the hand-over costs more than a 96x96 frame's rasterisation (BENCHMARKS.md: the pool made
/// 437 steps/s with one rasteriser thread per context, 565 with none). Call it first in
/// `main`, before any thread exists: it sets an environment variable.
pub fn rasterise_on_the_calling_thread() {
    if std::env::var_os("LP_NUM_THREADS").is_none() {
        // SAFETY: called at the start of `main`, before other threads exist (documented).
        unsafe { std::env::set_var("LP_NUM_THREADS", "0") };
    }
}

/// Where the time of [`Cameras::render`] went, summed over `steps` calls (see
/// [`Cameras::enable_profiling`]). `draw` is `mjr_render` up to the point the driver has
/// queued the work; `finish` is `glFinish` (the rasterisation llvmpipe defers); `read` is
/// `glReadPixels` of finished pixels; `copy` is splitting and flipping into images.
#[derive(Clone, Copy, Debug, Default)]
pub struct RenderTimes {
    pub steps: u64,
    pub frames: u64,
    pub make_current: Duration,
    pub update_scene: Duration,
    pub draw: Duration,
    pub finish: Duration,
    pub read: Duration,
    pub copy: Duration,
}

impl RenderTimes {
    pub fn total(&self) -> Duration {
        self.make_current + self.update_scene + self.draw + self.finish + self.read + self.copy
    }
}

/// Held while a GL context and MuJoCo's resources in it are created or destroyed. Each
/// [`crate::EnvPool`] worker thread builds its own renderer at the same moment as the others;
/// Mesa's EGL set-up and tear-down on one display from several threads at once crashed once in
/// `swrast_dri.so` (a segfault at the start of an evaluation's pool). Drawing takes it too
/// (see [`serialise_draws`]).
static GL_SETUP: Mutex<()> = Mutex::new(());

/// Every frame is drawn under [`GL_SETUP`] too, unless `S2S_PARALLEL_RENDER=1` is set (read
/// once). The segfault in `swrast_dri.so` (always the same function) was still seen after the
/// set-up lock, after a warm-up frame drawn under it, and after a renderer's first 64 frames
/// were (three times, in test binaries and once in `s2s run`; docs/EXPERIMENTS.md has the dates). It is
/// rare (about one `.ci/run` in two) and Mesa 22.3's symbols are not at hand, so no single GL
/// call can be blamed; with every GL call of every renderer behind one lock, no two threads are
/// ever inside Mesa at once, which rules out every race between contexts. The price is that
/// frames are drawn one at a time across the pool (physics still runs in parallel); see
/// BENCHMARKS.md, "The env pool". On a hardware GPU driver, or a Mesa known to be safe,
/// `S2S_PARALLEL_RENDER=1` draws in parallel again.
fn serialise_draws() -> bool {
    static PARALLEL: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    !*PARALLEL.get_or_init(|| std::env::var("S2S_PARALLEL_RENDER").is_ok_and(|value| value == "1"))
}

fn gl_setup_lock() -> std::sync::MutexGuard<'static, ()> {
    // The lock guards no data, so a panic while it was held leaves nothing to repair.
    GL_SETUP.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A renderer's GL objects. Fields drop in order: the scene and MuJoCo's GL resources go
/// before the GL context.
struct Gl {
    scene: MjvScene,
    context: MjrContext,
    /// Owns the EGL context and its surface (and draws nothing itself).
    renderer: MjRenderer,
}

/// An offscreen renderer drawing the task's cameras. Not `Send`: create one per thread.
pub struct Cameras {
    /// Dropped under [`GL_SETUP`] (see `Drop`).
    gl: ManuallyDrop<Gl>,
    model: Arc<MjModel>,
    option: MjvOption,
    perturb: MjvPerturb,
    cameras: Vec<MjvCamera>,
    width: u32,
    height: u32,
    pixels: Vec<u8>,
    profile: Option<RenderTimes>,
}

impl Cameras {
    /// Renders `CAMERAS` at `width` x `height` (at most the scene's offscreen buffer, 640x480
    /// in the built-in scenes).
    pub fn new(sim: &SimModel, width: u32, height: u32) -> Result<Cameras, SimError> {
        sim.check_image_size(width, height)?;
        let renderer_error = |error| SimError::Renderer(format!("{error:?}"));
        let guard = gl_setup_lock();
        // The builder leaves its context current on this thread, which `MjrContext::new` needs.
        let renderer = MjRenderer::builder().width(width).height(height).rgb(true).depth(false).build(&sim.model).map_err(renderer_error)?;
        // SAFETY: `renderer`'s context is current on this thread (just built) and is made
        // current again before every call that uses `context`; `renderer` outlives `context`
        // (field order of `Gl`).
        let mut context = unsafe { MjrContext::new(&sim.model) };
        context.offscreen();
        let scene = MjvScene::new(&sim.model, sim.model.ffi().ngeom as usize + 16);
        let cameras: Vec<MjvCamera> = sim.camera_ids.iter().map(|&id| MjvCamera::new_fixed(id)).collect();
        // Sites are the task code's markers (the target, the tool centre point), not scenery.
        let option = MjvOption { sitegroup: [0; 6], ..MjvOption::default() };
        let mut cameras = Cameras {
            gl: ManuallyDrop::new(Gl { scene, context, renderer }),
            model: Arc::clone(&sim.model),
            option,
            perturb: MjvPerturb::default(),
            cameras,
            width,
            height,
            pixels: vec![0; width as usize * height as usize * 3],
            profile: None,
        };
        // One frame of the model's initial state, still under the lock: llvmpipe compiles its
        // shaders at a context's first draw, and two threads compiling at once is the likeliest
        // cause of the rare segfault in `swrast_dri.so` (and once in libLLVM) seen at the start
        // of a pool's first episodes, after the set-up itself was already serialised.
        let mut data = MjData::new(Arc::clone(&sim.model));
        data.forward();
        let warm_up = cameras.draw(&mut data);
        // Unlocked before `cameras` can drop (its `Drop` takes the lock).
        drop(guard);
        warm_up?;
        Ok(cameras)
    }

    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// From now on, time each stage of [`Cameras::render`] (adding a `glFinish` between
    /// drawing and reading, which changes no pixel), and reset the sums.
    pub fn enable_profiling(&mut self) {
        self.profile = Some(RenderTimes::default());
    }

    /// The stage times summed since [`Cameras::enable_profiling`].
    pub fn profile(&self) -> Option<RenderTimes> {
        self.profile
    }

    /// Makes this renderer's GL context current (another renderer on this thread may have
    /// taken it). mujoco-rs exposes no bare `make_current`; re-uploading the model's
    /// heightfields makes the context current and, with no heightfields, does nothing else.
    fn make_current(&self) -> Result<(), SimError> {
        if self.model.ffi().nhfield == 0 {
            self.gl.renderer.update_hfields_from(&self.model).map_err(|error| SimError::Renderer(format!("{error:?}")))
        } else {
            // A scene with heightfields would upload them on every frame: refuse instead.
            Err(SimError::Renderer("scenes with heightfields are not supported by the renderer".into()))
        }
    }

    pub(crate) fn render(&mut self, data: &mut MjData<Arc<MjModel>>) -> Result<Vec<Image>, SimError> {
        if !serialise_draws() {
            return self.draw(data);
        }
        let _guard = gl_setup_lock();
        self.draw(data)
    }

    /// Draws and reads back every camera (callers hold [`GL_SETUP`] where needed).
    fn draw(&mut self, data: &mut MjData<Arc<MjModel>>) -> Result<Vec<Image>, SimError> {
        let mut clock = Clock::new(self.profile.is_some());
        self.make_current()?;
        clock.lap(|t| &mut t.make_current, &mut self.profile);
        let viewport = MjrRectangle::new(0, 0, self.width as i32, self.height as i32);
        let mut images = Vec::with_capacity(self.cameras.len());
        let gl = &mut *self.gl;
        for camera in &mut self.cameras {
            gl.scene.update(data, &self.option, &self.perturb, camera);
            clock.lap(|t| &mut t.update_scene, &mut self.profile);
            gl.scene.render(&viewport, &gl.context);
            clock.lap(|t| &mut t.draw, &mut self.profile);
            if self.profile.is_some() {
                // SAFETY: this renderer's context is current (made so above).
                unsafe { mjr_finish() };
                clock.lap(|t| &mut t.finish, &mut self.profile);
            }
            gl.context
                .read_pixels(Some(&mut self.pixels), None, &viewport)
                .map_err(|error| SimError::Renderer(format!("reading pixels: {error:?}")))?;
            clock.lap(|t| &mut t.read, &mut self.profile);
            // OpenGL reads rows bottom-up.
            let row = self.width as usize * 3;
            let mut rgb = Vec::with_capacity(self.pixels.len());
            for line in self.pixels.rchunks_exact(row) {
                rgb.extend_from_slice(line);
            }
            images.push(Image::new(self.width, self.height, rgb));
            clock.lap(|t| &mut t.copy, &mut self.profile);
        }
        if let Some(profile) = &mut self.profile {
            profile.steps += 1;
            profile.frames += images.len() as u64;
        }
        Ok(images)
    }
}

impl Drop for Cameras {
    fn drop(&mut self) {
        let _guard = gl_setup_lock();
        // MuJoCo frees its GL resources in the context, which must be current (this makes it
        // so, whatever the scene; `make_current` refuses heightfield scenes).
        let _ = self.gl.renderer.update_hfields_from(&self.model);
        // SAFETY: `gl` is dropped exactly once, here, and not used after.
        unsafe { ManuallyDrop::drop(&mut self.gl) };
    }
}

/// Laps of a stopwatch, added to a [`RenderTimes`] field when profiling (else free).
struct Clock(Option<Instant>);

impl Clock {
    fn new(enabled: bool) -> Clock {
        Clock(enabled.then(Instant::now))
    }

    fn lap(&mut self, field: impl Fn(&mut RenderTimes) -> &mut Duration, profile: &mut Option<RenderTimes>) {
        if let (Some(started), Some(profile)) = (&mut self.0, profile) {
            let now = Instant::now();
            *field(profile) += now - *started;
            *started = now;
        }
    }
}
