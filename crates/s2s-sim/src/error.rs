use std::path::PathBuf;

/// Everything that can go wrong in the simulation layer, with what a user needs to fix it.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("unknown task '{name}': not a built-in task ({known}) nor a path to a task.toml")]
    UnknownTask { name: String, known: String },
    #[error("malformed task spec {path}: {message}")]
    BadTaskSpec { path: PathBuf, message: String },
    #[error("cannot load MuJoCo scene {path}: {message}")]
    BadScene { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(
        "image size {width}x{height} is not supported: sides must be even, at least 16 and within the scene's offscreen buffer \
         {max_width}x{max_height} (<visual><global offwidth/offheight>)"
    )]
    BadImageSize { width: u32, height: u32, max_width: u32, max_height: u32 },
    #[error(
        "headless rendering failed ({0}); EGL with Mesa is needed: run scripts/setup.sh \
         (installs libegl1 libegl-mesa0 libgl1-mesa-dri)"
    )]
    Renderer(String),
    #[error("the controller failed: {0}")]
    Controller(String),
    #[error("bad action: {0}")]
    BadAction(String),
    #[error("bad simulator state: {0}")]
    BadState(String),
    #[error("an environment thread stopped unexpectedly ({0}); this is a bug in seed2scale, please report it")]
    WorkerStopped(String),
    #[error("an environment process failed: {0}")]
    Process(String),
}
