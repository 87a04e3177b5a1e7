//! Task specifications (`task.toml`) and the built-in tasks.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::SimError;

/// A rectangle on the table where the object starts (world frame, metres).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct StartArea {
    pub x_min_m: f64,
    pub x_max_m: f64,
    pub y_min_m: f64,
    pub y_max_m: f64,
    /// Height of the object's centre above the table when it rests there.
    pub rest_z_m: f64,
}

impl StartArea {
    /// The four corners, in the order (x_min, y_min), (x_max, y_min), (x_min, y_max), (x_max, y_max).
    pub fn corners(&self) -> [[f64; 2]; 4] {
        [
            [self.x_min_m, self.y_min_m],
            [self.x_max_m, self.y_min_m],
            [self.x_min_m, self.y_max_m],
            [self.x_max_m, self.y_max_m],
        ]
    }

    /// Maps a point of the unit square onto the area.
    pub fn lerp(&self, unit_x: f64, unit_y: f64) -> [f64; 2] {
        [
            self.x_min_m + unit_x * (self.x_max_m - self.x_min_m),
            self.y_min_m + unit_y * (self.y_max_m - self.y_min_m),
        ]
    }
}

/// The success predicate, after RealMirror's protocol: at the episode's end the object is within
/// `xy_radius_m` of the target in xy and `dz_min_m < dz < dz_max_m` above it.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct SuccessSpec {
    #[serde(default = "default_xy_radius")]
    pub xy_radius_m: f64,
    #[serde(default)]
    pub dz_min_m: f64,
    #[serde(default = "default_dz_max")]
    pub dz_max_m: f64,
    /// When positive, the object must also have stayed slow for this long at the end.
    #[serde(default)]
    pub stable_secs: f64,
    #[serde(default = "default_linear_speed")]
    pub max_linear_speed_m_per_s: f64,
    #[serde(default = "default_angular_speed")]
    pub max_angular_speed_rad_per_s: f64,
    /// A body (e.g. the base can) that must stay upright (tilt below 20 degrees).
    #[serde(default)]
    pub upright_body: Option<String>,
}

fn default_xy_radius() -> f64 {
    0.07
}
fn default_dz_max() -> f64 {
    0.2
}
fn default_linear_speed() -> f64 {
    0.2
}
fn default_angular_speed() -> f64 {
    0.15
}

/// The fixed evaluation grid: `nx * ny` cell centres over the start area.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct GridSpec {
    pub nx: u32,
    pub ny: u32,
}

/// Waypoint heights for the scripted expert (the tool centre point between the fingertips).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct ExpertSpec {
    /// TCP height above the table when closing the gripper.
    pub grasp_height_m: f64,
    /// TCP height above the target site when opening the gripper.
    pub release_height_m: f64,
    /// TCP height while carrying.
    pub lift_height_m: f64,
    /// Standard deviation of the hand tremor added to the path (m).
    #[serde(default = "default_tremor")]
    pub tremor_m: f64,
}

fn default_tremor() -> f64 {
    0.0015
}

/// A task: a scene plus what to do in it and how to tell it was done.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct TaskSpec {
    pub name: String,
    pub instruction: String,
    /// The MJCF scene, relative to the task file. It must contain the robot of
    /// `assets/robot/arm.xml`, a body `object` with a free joint, a site `target`, and the cameras
    /// `front` and `wrist`.
    pub scene: PathBuf,
    pub control_hz: u32,
    pub max_steps: u32,
    pub start_area: StartArea,
    pub success: SuccessSpec,
    pub grid: GridSpec,
    pub expert: ExpertSpec,
}

/// The built-in tasks' files, embedded so the binary works from anywhere.
struct BuiltinFile {
    path: &'static str,
    text: &'static str,
}

macro_rules! asset {
    ($path:literal) => {
        BuiltinFile { path: $path, text: include_str!(concat!("../../../assets/", $path)) }
    };
}

const BUILTIN_FILES: &[BuiltinFile] = &[
    asset!("robot/arm.xml"),
    asset!("tasks/common.xml"),
    asset!("tasks/cylinder-to-box/scene.xml"),
    asset!("tasks/cylinder-to-box/task.toml"),
    asset!("tasks/chip-to-basket/scene.xml"),
    asset!("tasks/chip-to-basket/task.toml"),
    asset!("tasks/can-stacking/scene.xml"),
    asset!("tasks/can-stacking/task.toml"),
];

/// Names of the built-in tasks.
pub const BUILTIN_TASKS: &[&str] = &["cylinder-to-box", "chip-to-basket", "can-stacking"];

/// Where a task's files live: embedded in the binary or in a directory of the user's.
#[derive(Debug, Clone)]
pub enum TaskSource {
    Builtin(&'static str),
    File(PathBuf),
}

/// A parsed task and where its scene lives.
#[derive(Debug, Clone)]
pub struct Task {
    pub spec: TaskSpec,
    pub source: TaskSource,
}

impl Task {
    /// Resolves `name_or_path`: a built-in task name, or a path to a `task.toml` (or to the
    /// directory holding one).
    pub fn load(name_or_path: &str) -> Result<Task, SimError> {
        if let Some(name) = BUILTIN_TASKS.iter().find(|name| **name == name_or_path) {
            let text = builtin_text(&format!("tasks/{name}/task.toml")).expect("built-in task file");
            let spec = parse_spec(text, Path::new(&format!("<built-in>/tasks/{name}/task.toml")))?;
            return Ok(Task { spec, source: TaskSource::Builtin(name) });
        }
        let mut path = PathBuf::from(name_or_path);
        if path.is_dir() {
            path = path.join("task.toml");
        }
        if !path.is_file() {
            return Err(SimError::UnknownTask {
                name: name_or_path.to_string(),
                known: BUILTIN_TASKS.join(", "),
            });
        }
        let text = std::fs::read_to_string(&path)
            .map_err(|source| SimError::Io { path: path.clone(), source })?;
        let spec = parse_spec(&text, &path)?;
        Ok(Task { spec, source: TaskSource::File(path) })
    }

    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// The evaluation grid's start positions: cell centres, row by row (y outer, x inner).
    pub fn evaluation_grid(&self) -> Vec<[f64; 2]> {
        let GridSpec { nx, ny } = self.spec.grid;
        let mut points = Vec::with_capacity((nx * ny) as usize);
        for iy in 0..ny {
            for ix in 0..nx {
                let unit_x = (f64::from(ix) + 0.5) / f64::from(nx);
                let unit_y = (f64::from(iy) + 0.5) / f64::from(ny);
                points.push(self.spec.start_area.lerp(unit_x, unit_y));
            }
        }
        points
    }

    /// Loads the task's MuJoCo model.
    pub fn load_model(&self) -> Result<mujoco_rs::prelude::MjModel, SimError> {
        match &self.source {
            TaskSource::File(path) => {
                let dir = path.parent().unwrap_or(Path::new("."));
                let scene = dir.join(&self.spec.scene);
                load_model_file(&scene)
            }
            TaskSource::Builtin(name) => {
                // MuJoCo resolves <include> against the file system, so the embedded files are
                // written to a private temporary directory for the duration of the load.
                let dir = BuiltinDir::create()?;
                let scene = dir.path.join("tasks").join(name).join(&self.spec.scene);
                load_model_file(&scene)
            }
        }
    }
}

fn parse_spec(text: &str, path: &Path) -> Result<TaskSpec, SimError> {
    let spec: TaskSpec = toml::from_str(text).map_err(|error| SimError::BadTaskSpec {
        path: path.to_path_buf(),
        message: error.to_string(),
    })?;
    let bad = |message: &str| SimError::BadTaskSpec { path: path.to_path_buf(), message: message.to_string() };
    let area = &spec.start_area;
    if !(area.x_max_m > area.x_min_m && area.y_max_m > area.y_min_m) {
        return Err(bad("start-area must have x-max-m > x-min-m and y-max-m > y-min-m"));
    }
    if spec.control_hz == 0 || spec.max_steps == 0 {
        return Err(bad("control-hz and max-steps must be positive"));
    }
    if spec.grid.nx == 0 || spec.grid.ny == 0 {
        return Err(bad("grid nx and ny must be positive"));
    }
    Ok(spec)
}

fn builtin_text(path: &str) -> Option<&'static str> {
    BUILTIN_FILES.iter().find(|file| file.path == path).map(|file| file.text)
}

fn load_model_file(scene: &Path) -> Result<mujoco_rs::prelude::MjModel, SimError> {
    if !scene.is_file() {
        return Err(SimError::BadScene { path: scene.to_path_buf(), message: "file not found".into() });
    }
    mujoco_rs::prelude::MjModel::from_xml(scene).map_err(|error| SimError::BadScene {
        path: scene.to_path_buf(),
        message: error.to_string(),
    })
}

/// A temporary directory holding the embedded assets; removed on drop.
struct BuiltinDir {
    path: PathBuf,
}

impl BuiltinDir {
    fn create() -> Result<Self, SimError> {
        use std::sync::atomic::{AtomicU64, Ordering};
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let unique = COUNTER.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("s2s-assets-{}-{unique}", std::process::id()));
        for file in BUILTIN_FILES {
            let target = path.join(file.path);
            let io = |source| SimError::Io { path: target.clone(), source };
            std::fs::create_dir_all(target.parent().expect("asset paths have parents")).map_err(io)?;
            std::fs::write(&target, file.text).map_err(io)?;
        }
        Ok(Self { path })
    }
}

impl Drop for BuiltinDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}
