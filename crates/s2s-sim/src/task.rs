//! Task specifications (`task.toml`) and the built-in tasks.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::SimError;

/// The salt of the held-out (reporting) starts' stream ([`Task::held_out_starts`]). It was
/// re-keyed once, when the earlier stream had been read in choosing settings: no decision has
/// seen this one.
pub const HELD_OUT_STREAM: u64 = 0x5EA1_ED02;
/// The salt of the validation starts' stream ([`Task::validation_starts`]).
pub const VALIDATION_STREAM: u64 = 0x7A11_D001;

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
        [[self.x_min_m, self.y_min_m], [self.x_max_m, self.y_min_m], [self.x_min_m, self.y_max_m], [self.x_max_m, self.y_max_m]]
    }

    /// Maps a point of the unit square onto the area.
    pub fn lerp(&self, unit_x: f64, unit_y: f64) -> [f64; 2] {
        [self.x_min_m + unit_x * (self.x_max_m - self.x_min_m), self.y_min_m + unit_y * (self.y_max_m - self.y_min_m)]
    }
}

/// The success predicate: what a person would call the task done, the same for every task. An
/// episode succeeds at the first step where the object is
/// - **placed**: within `xy_radius_m` of the target in xy and `dz_min_m < dz < dz_max_m` above it
///   (RealMirror's protocol);
/// - **released**: no part of the robot touches it and the gripper is open at least
///   `min_gripper_opening_m` (wider than any object it can hold);
/// - **at rest**: slower than `max_linear_speed_m_per_s` and `max_angular_speed_rad_per_s` for the
///   last `stable_secs`;
/// - and, when `upright_body` is named, that body stands upright (tilt below 20 degrees).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct SuccessSpec {
    #[serde(default = "default_xy_radius")]
    pub xy_radius_m: f64,
    #[serde(default)]
    pub dz_min_m: f64,
    #[serde(default = "default_dz_max")]
    pub dz_max_m: f64,
    /// How long the object must have been at rest at the end (s, > 0).
    #[serde(default = "default_stable_secs")]
    pub stable_secs: f64,
    #[serde(default = "default_linear_speed")]
    pub max_linear_speed_m_per_s: f64,
    #[serde(default = "default_angular_speed")]
    pub max_angular_speed_rad_per_s: f64,
    /// A body (e.g. the base can) that must stay upright (tilt below 20 degrees).
    #[serde(default)]
    pub upright_body: Option<String>,
    /// The gripper's opening (m) above which it counts as open (released).
    #[serde(default = "default_min_gripper_opening")]
    pub min_gripper_opening_m: f64,
}

fn default_xy_radius() -> f64 {
    0.07
}
fn default_dz_max() -> f64 {
    0.2
}
fn default_stable_secs() -> f64 {
    0.5
}
fn default_linear_speed() -> f64 {
    0.05
}
fn default_angular_speed() -> f64 {
    0.5
}
fn default_min_gripper_opening() -> f64 {
    0.065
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

/// Longest episode a task may ask for, in simulated seconds (10 minutes).
pub const MAX_EPISODE_SECS: f64 = 600.0;
/// Fastest control rate a task may ask for.
pub const MAX_CONTROL_HZ: u32 = 240;
/// How far from the arm's base (in the table plane) an object may start: the Panda reaches
/// about 0.85 m, and it grasps from above.
pub const MAX_REACH_M: f64 = 0.8;
pub const MIN_REACH_M: f64 = 0.15;

impl TaskSpec {
    /// Rejects values no episode could use, naming the key (a task.toml may come from anyone).
    pub fn validate(&self) -> Result<(), String> {
        let finite = |name: &str, v: f64| if v.is_finite() { Ok(()) } else { Err(format!("{name} must be a finite number, got {v}")) };
        if self.name.trim().is_empty() || self.instruction.trim().is_empty() {
            return Err("name and instruction must not be empty".into());
        }
        if self.name.len() > 100 || self.instruction.len() > 1000 {
            return Err("name (100) or instruction (1000 characters) is too long".into());
        }
        check_task_name(&self.name)?;
        if self.scene.is_absolute() || self.scene.components().any(|c| !matches!(c, std::path::Component::Normal(_))) {
            return Err(format!("scene '{}' must be a relative path inside the task's directory", self.scene.display()));
        }
        if !(1..=MAX_CONTROL_HZ).contains(&self.control_hz) {
            return Err(format!("control-hz must be 1-{MAX_CONTROL_HZ}, got {}", self.control_hz));
        }
        if self.max_steps == 0 || f64::from(self.max_steps) / f64::from(self.control_hz) > MAX_EPISODE_SECS {
            return Err(format!(
                "max-steps must be positive and at most {MAX_EPISODE_SECS} s of control ({} steps at {} Hz), got {}",
                (MAX_EPISODE_SECS * f64::from(self.control_hz)) as u64,
                self.control_hz,
                self.max_steps
            ));
        }
        let area = &self.start_area;
        for (name, v) in [
            ("start-area.x-min-m", area.x_min_m),
            ("start-area.x-max-m", area.x_max_m),
            ("start-area.y-min-m", area.y_min_m),
            ("start-area.y-max-m", area.y_max_m),
            ("start-area.rest-z-m", area.rest_z_m),
        ] {
            finite(name, v)?;
        }
        if !(area.x_max_m > area.x_min_m && area.y_max_m > area.y_min_m) {
            return Err("start-area must have x-max-m > x-min-m and y-max-m > y-min-m".into());
        }
        if !(0.0..=0.5).contains(&area.rest_z_m) {
            return Err(format!("start-area.rest-z-m must be within 0-0.5 m, got {}", area.rest_z_m));
        }
        let s = &self.success;
        for (name, v) in [
            ("success.xy-radius-m", s.xy_radius_m),
            ("success.dz-min-m", s.dz_min_m),
            ("success.dz-max-m", s.dz_max_m),
            ("success.stable-secs", s.stable_secs),
            ("success.max-linear-speed-m-per-s", s.max_linear_speed_m_per_s),
            ("success.max-angular-speed-rad-per-s", s.max_angular_speed_rad_per_s),
            ("success.min-gripper-opening-m", s.min_gripper_opening_m),
        ] {
            finite(name, v)?;
        }
        if !(s.xy_radius_m > 0.0 && s.xy_radius_m <= 1.0) {
            return Err(format!("success.xy-radius-m must be within (0, 1] m, got {}", s.xy_radius_m));
        }
        if s.dz_min_m >= s.dz_max_m {
            return Err(format!("success.dz-min-m ({}) must be below dz-max-m ({})", s.dz_min_m, s.dz_max_m));
        }
        if !(s.stable_secs > 0.0 && s.stable_secs <= MAX_EPISODE_SECS) || s.max_linear_speed_m_per_s <= 0.0 || s.max_angular_speed_rad_per_s <= 0.0 {
            return Err("success.stable-secs must be within (0, 600] s (the object must be at rest at the end) and the speed limits positive".into());
        }
        if !(s.min_gripper_opening_m > 0.0 && s.min_gripper_opening_m <= crate::env::GRIPPER_MAX_OPENING_M) {
            return Err(format!(
                "success.min-gripper-opening-m must be within (0, {}] m (the gripper's full opening), got {}",
                crate::env::GRIPPER_MAX_OPENING_M,
                s.min_gripper_opening_m
            ));
        }
        if !(1..=100).contains(&self.grid.nx) || !(1..=100).contains(&self.grid.ny) {
            return Err(format!("grid nx and ny must be 1-100, got {} and {}", self.grid.nx, self.grid.ny));
        }
        let e = &self.expert;
        for (name, v) in [
            ("expert.grasp-height-m", e.grasp_height_m),
            ("expert.release-height-m", e.release_height_m),
            ("expert.lift-height-m", e.lift_height_m),
            ("expert.tremor-m", e.tremor_m),
        ] {
            finite(name, v)?;
        }
        if !(0.0..=1.0).contains(&e.grasp_height_m) || !(0.0..=1.0).contains(&e.release_height_m) || !(0.0..=1.0).contains(&e.lift_height_m) {
            return Err("expert heights must be within 0-1 m".into());
        }
        if !(0.0..=0.05).contains(&e.tremor_m) {
            return Err(format!("expert.tremor-m must be within 0-0.05 m, got {}", e.tremor_m));
        }
        Ok(())
    }
}

/// A task's name is an identifier, and commands name files and directories after it: it must
/// start with a letter or digit and hold only ASCII letters, digits, `-`, `_` and `.`, so that it
/// is never a path (`/`, `..`) or a hidden name.
pub fn check_task_name(name: &str) -> Result<(), String> {
    let mut chars = name.chars();
    let first_ok = chars.next().is_some_and(|c| c.is_ascii_alphanumeric());
    if !first_ok || !name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')) || name.len() > 100 {
        return Err(format!(
            "name {:?} must be 1-100 ASCII letters, digits, '-', '_' or '.', starting with a letter or digit (it names files)",
            name.chars().take(100).collect::<String>()
        ));
    }
    Ok(())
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
            return Err(SimError::UnknownTask { name: name_or_path.to_string(), known: BUILTIN_TASKS.join(", ") });
        }
        let text = s2s_data::read_regular_text(&path, 1 << 20)
            .map_err(|error| SimError::BadTaskSpec { path: path.clone(), message: format!("cannot read it: {error}") })?;
        let spec = parse_spec(&text, &path)?;
        Ok(Task { spec, source: TaskSource::File(path) })
    }

    /// A built-in task by name only, never a path: for names read from a file someone else made
    /// (a dataset's episodes), which must not lead the reader to a `task.toml` on this machine.
    pub fn builtin(name: &str) -> Result<Task, SimError> {
        if BUILTIN_TASKS.contains(&name) {
            Task::load(name)
        } else {
            Err(SimError::UnknownTask { name: name.to_string(), known: BUILTIN_TASKS.join(", ") })
        }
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

    /// The held-out (reporting) set: `n` starts uniform in the start area from the task's own
    /// seeded stream (derived from its name alone), which no rollout, training or choice of
    /// settings uses. Its figures are only ever reported; decisions read the grid (the
    /// development set) or [`Task::validation_starts`].
    pub fn held_out_starts(&self, n: usize) -> Vec<[f64; 2]> {
        self.stream_starts(HELD_OUT_STREAM, n)
    }

    /// The validation set: `n` starts uniform in the start area from a second seeded stream of
    /// the task's own, for decisions that need more starts than the grid has.
    pub fn validation_starts(&self, n: usize) -> Vec<[f64; 2]> {
        self.stream_starts(VALIDATION_STREAM, n)
    }

    fn stream_starts(&self, salt: u64, n: usize) -> Vec<[f64; 2]> {
        // FNV-1a of the name: the same stream on every machine and version.
        let name_hash = self.spec.name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
        let mut rng = crate::Rng::new(crate::Rng::derive(&[salt, name_hash]));
        (0..n).map(|_| self.spec.start_area.lerp(rng.uniform(), rng.uniform())).collect()
    }

    /// Loads the task's MuJoCo model.
    pub fn load_model(&self) -> Result<mujoco_rs::prelude::MjModel, SimError> {
        match &self.source {
            TaskSource::File(path) => {
                let dir = path.parent().unwrap_or(Path::new("."));
                // No directory on the way to the scene may be a link out of the task's directory.
                let mut below = dir.to_path_buf();
                for part in self.spec.scene.parent().into_iter().flat_map(Path::components) {
                    below.push(part);
                    if std::fs::symlink_metadata(&below).is_ok_and(|m| m.file_type().is_symlink()) {
                        return Err(SimError::BadScene {
                            path: dir.join(&self.spec.scene),
                            message: format!("{} is a symbolic link; the scene must lie in the task's own directory", below.display()),
                        });
                    }
                }
                load_model_file(&dir.join(&self.spec.scene))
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
    let spec: TaskSpec =
        toml::from_str(text).map_err(|error| SimError::BadTaskSpec { path: path.to_path_buf(), message: one_line_toml(&error, text) })?;
    spec.validate().map_err(|message| SimError::BadTaskSpec { path: path.to_path_buf(), message })?;
    Ok(spec)
}

/// A TOML error as one line: its message and the line it is on, without the quoted snippet.
pub fn one_line_toml(error: &toml::de::Error, text: &str) -> String {
    let message = error.message().lines().next().unwrap_or("").trim().to_string();
    match error.span() {
        Some(span) => format!("line {}: {message}", text.as_bytes()[..span.start.min(text.len())].iter().filter(|&&b| b == b'\n').count() + 1),
        None => message,
    }
}

fn builtin_text(path: &str) -> Option<&'static str> {
    BUILTIN_FILES.iter().find(|file| file.path == path).map(|file| file.text)
}

/// Largest scene file loaded: the built-in ones are a few kB; a tabletop scene of a few thousand
/// geoms is well under this.
pub const MAX_SCENE_BYTES: u64 = 4 << 20;
/// Most bodies, or geoms, a scene may hold: MuJoCo's compiler takes minutes on a million.
pub const MAX_SCENE_ELEMENTS: usize = 20_000;

fn load_model_file(scene: &Path) -> Result<mujoco_rs::prelude::MjModel, SimError> {
    let bad = |message: String| SimError::BadScene { path: scene.to_path_buf(), message };
    match std::fs::symlink_metadata(scene) {
        Err(_) => return Err(bad("file not found".into())),
        Ok(meta) if meta.file_type().is_symlink() => {
            return Err(bad("a symbolic link; the scene must be a file of the task's own directory".into()));
        }
        Ok(meta) if !meta.is_file() => return Err(bad("not a regular file".into())),
        Ok(_) => {}
    }
    // Counted before MuJoCo sees it: its compiler would spend minutes, with no output, on a huge one.
    let text = s2s_data::read_regular_text(scene, MAX_SCENE_BYTES).map_err(|error| bad(format!("cannot read it: {error}")))?;
    for element in ["<body", "<geom"] {
        let count = text.matches(element).count();
        if count > MAX_SCENE_ELEMENTS {
            return Err(bad(format!("{count} {element}> elements, more than the {MAX_SCENE_ELEMENTS} a scene may hold")));
        }
    }
    check_finite_attributes(&text).map_err(bad)?;
    let model = mujoco_rs::prelude::MjModel::from_xml(scene).map_err(|error| bad(error.to_string()))?;
    let (nbody, ngeom) = (model.ffi().nbody as usize, model.ffi().ngeom as usize);
    if nbody > MAX_SCENE_ELEMENTS || ngeom > MAX_SCENE_ELEMENTS {
        return Err(bad(format!("{nbody} bodies and {ngeom} geoms (with its includes), more than the {MAX_SCENE_ELEMENTS} a scene may hold")));
    }
    check_finite_model(&model).map_err(bad)?;
    Ok(model)
}

/// Refuses a numeric attribute holding `nan` or `inf` (`mass="nan"`): MuJoCo's compiler takes
/// some of them and simulates something else than the file says.
fn check_finite_attributes(text: &str) -> Result<(), String> {
    let mut rest = text;
    while let Some(at) = rest.find('=') {
        let (before, after) = rest.split_at(at);
        let after = &after[1..];
        let Some(quote) = after.chars().next().filter(|c| *c == '"' || *c == '\'') else {
            rest = after;
            continue;
        };
        let Some(end) = after[1..].find(quote) else { break };
        let value = &after[1..1 + end];
        let tokens: Vec<&str> = value.split_whitespace().collect();
        let numbers: Vec<f64> = tokens.iter().filter_map(|t| t.parse::<f64>().ok()).collect();
        if !tokens.is_empty() && numbers.len() == tokens.len() && numbers.iter().any(|v| !v.is_finite()) {
            let name = before.rsplit(|c: char| c.is_whitespace() || c == '<').next().unwrap_or("");
            return Err(format!("attribute {name}=\"{}\" is not a finite number", value.chars().take(60).collect::<String>()));
        }
        rest = &after[1 + end + 1..];
    }
    Ok(())
}

/// MuJoCo's compiler takes `mass="nan"` and the like; no simulation can use them.
fn check_finite_model(model: &mujoco_rs::prelude::MjModel) -> Result<(), String> {
    let flat3 = |rows: &[[f64; 3]]| rows.iter().flatten().copied().collect::<Vec<f64>>();
    let flat4 = |rows: &[[f64; 4]]| rows.iter().flatten().copied().collect::<Vec<f64>>();
    let flat2 = |rows: &[[f64; 2]]| rows.iter().flatten().copied().collect::<Vec<f64>>();
    let arrays: [(&str, Vec<f64>); 13] = [
        ("body mass", model.body_mass().to_vec()),
        ("body inertia", flat3(model.body_inertia())),
        ("body position", flat3(model.body_pos())),
        ("body orientation", flat4(model.body_quat())),
        ("geom size", flat3(model.geom_size())),
        ("geom position", flat3(model.geom_pos())),
        ("geom orientation", flat4(model.geom_quat())),
        ("geom friction", flat3(model.geom_friction())),
        ("joint range", flat2(model.jnt_range())),
        ("joint stiffness", model.jnt_stiffness().to_vec()),
        ("dof damping", model.dof_damping().to_vec()),
        ("dof armature", model.dof_armature().to_vec()),
        ("default pose (qpos0)", model.qpos0().to_vec()),
    ];
    for (name, values) in arrays {
        if let Some(value) = values.iter().find(|v| !v.is_finite()) {
            return Err(format!("its {name} holds {value}, not a finite number"));
        }
    }
    Ok(())
}

/// A temporary directory holding the embedded assets, removed on drop. Its name is random and
/// it is created exclusively, readable by its owner only, so nothing another user planted under
/// `$TMPDIR` (a directory or a link of a predictable name) is followed or written through.
struct BuiltinDir {
    _dir: tempfile::TempDir,
    path: PathBuf,
}

impl BuiltinDir {
    fn create() -> Result<Self, SimError> {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::Builder::new()
            .prefix("s2s-assets-")
            .permissions(std::fs::Permissions::from_mode(0o700))
            .tempdir()
            .map_err(|source| SimError::Io { path: std::env::temp_dir(), source })?;
        let path = dir.path().to_path_buf();
        for file in BUILTIN_FILES {
            let target = path.join(file.path);
            let io = |source| SimError::Io { path: target.clone(), source };
            std::fs::create_dir_all(target.parent().expect("asset paths have parents")).map_err(io)?;
            use std::io::Write;
            std::fs::OpenOptions::new().write(true).create_new(true).open(&target).and_then(|mut f| f.write_all(file.text.as_bytes())).map_err(io)?;
        }
        Ok(Self { _dir: dir, path })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_name_from_a_file_loads_only_a_built_in_task_never_a_path() {
        assert_eq!(Task::builtin("cylinder-to-box").unwrap().name(), "cylinder-to-box");
        let dir = std::env::temp_dir().join(format!("s2s-builtin-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("task.toml"), "not a task").unwrap();
        for name in ["/etc/passwd", dir.to_str().unwrap(), "../cylinder-to-box"] {
            let error = Task::builtin(name).unwrap_err();
            assert!(matches!(error, SimError::UnknownTask { .. }), "{name}: {error}");
        }
        // Task::load takes the path (a user's own scene), and finds the file malformed.
        assert!(Task::load(dir.to_str().unwrap()).is_err_and(|e| !matches!(e, SimError::UnknownTask { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A task directory holding the built-in cylinder-to-box task.toml with `edit` applied and a
    /// scene of `scene` (relative includes point at the repository's assets).
    fn task_dir(edit: impl Fn(String) -> String, scene: &str) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        let spec = builtin_text("tasks/cylinder-to-box/task.toml").unwrap().to_string();
        std::fs::write(dir.path().join("task.toml"), edit(spec)).unwrap();
        std::fs::write(dir.path().join("scene.xml"), scene).unwrap();
        dir
    }

    #[test]
    fn a_task_name_that_is_a_path_or_hidden_is_refused_naming_the_key() {
        for name in ["/abs/path/victim_ds", "../..", "..", ".", ".hidden", "a/b", "a\\b", "x y", "", "café"] {
            let dir = task_dir(|spec| spec.replace("name = \"cylinder-to-box\"", &format!("name = \"{name}\"")), "<mujoco/>");
            let error = Task::load(dir.path().to_str().unwrap()).unwrap_err().to_string();
            assert!(error.contains("name"), "{name:?}: {error}");
        }
        for name in ["my-task", "task_2", "v1.2"] {
            assert!(check_task_name(name).is_ok(), "{name}");
        }
    }

    #[test]
    fn the_built_in_assets_go_to_a_fresh_private_directory_not_a_predictable_name() {
        use std::os::unix::fs::PermissionsExt;
        let dir = BuiltinDir::create().unwrap();
        let name = dir.path.file_name().unwrap().to_str().unwrap().to_string();
        assert!(!name.contains(&format!("-{}-", std::process::id())), "{name} is predictable");
        assert_eq!(std::fs::metadata(&dir.path).unwrap().permissions().mode() & 0o777, 0o700);
        let path = dir.path.clone();
        drop(dir);
        assert!(!path.exists());
        // And the scene loads from there.
        Task::load("cylinder-to-box").unwrap().load_model().unwrap();
    }

    #[test]
    fn a_huge_scene_a_nan_mass_and_a_linked_scene_are_refused_before_or_after_loading() {
        let include = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/tasks/cylinder-to-box/scene.xml");
        let keep = |spec: String| spec;
        // 30,000 geoms: refused at once, before MuJoCo's compiler spends minutes on them.
        let geoms = "<geom type=\"sphere\" size=\"0.01\"/>".repeat(MAX_SCENE_ELEMENTS + 10_000);
        let dir = task_dir(keep, &format!("<mujoco><worldbody><body>{geoms}</body></worldbody></mujoco>"));
        let started = std::time::Instant::now();
        let error = Task::load(dir.path().to_str().unwrap()).unwrap().load_model().unwrap_err().to_string();
        assert!(error.contains("geom") && error.contains("20000"), "{error}");
        assert!(started.elapsed().as_secs() < 10);
        // A scene larger than the bound is not read at all.
        let dir = task_dir(keep, &" ".repeat(MAX_SCENE_BYTES as usize + 1));
        let error = Task::load(dir.path().to_str().unwrap()).unwrap().load_model().unwrap_err().to_string();
        assert!(error.contains("larger than"), "{error}");
        // mass="nan": MuJoCo compiles it; the scene is refused.
        let dir =
            task_dir(keep, "<mujoco><worldbody><body><freejoint/><geom type=\"box\" size=\"0.1 0.1 0.1\" mass=\"nan\"/></body></worldbody></mujoco>");
        let error = Task::load(dir.path().to_str().unwrap()).unwrap().load_model().unwrap_err().to_string();
        assert!(error.contains("not a finite number"), "{error}");
        // scene.xml as a link to a file outside the task's directory.
        let dir = task_dir(keep, "");
        std::fs::remove_file(dir.path().join("scene.xml")).unwrap();
        std::os::unix::fs::symlink(include, dir.path().join("scene.xml")).unwrap();
        let error = Task::load(dir.path().to_str().unwrap()).unwrap().load_model().unwrap_err().to_string();
        assert!(error.contains("symbolic link"), "{error}");
    }
}
