//! seed2scale's simulation layer: MuJoCo tabletop tasks, the 7-DoF arm, task specs, success
//! predicates, evaluation grids, scripted experts, cameras and the parallel environment pool.
//!
//! Owns everything physical. Must not know about learning or datasets on disk: it produces
//! in-memory [`s2s_data::Episode`]s and consumes actions.

pub mod env;
mod error;
pub mod expert;
pub mod explore;
pub mod ik;
pub mod pool;
mod process;
pub mod render;
pub mod robot;
pub mod rollout;
pub mod task;
mod wire;

pub use env::{ACTION_DIM, CAMERAS, Cameras, ENVIRONMENT_STATE_NAMES, Env, InitialState, Observation, STATE_DIM, SimModel};
pub use error::SimError;
pub use expert::GraspOffset;
pub use explore::{ExploreSettings, ExploringController};
pub use pool::{EnvPool, Isolation, PoolConfig};
pub use process::{serve_env_worker_if_asked, this_program};
pub use render::RenderTimes;
pub use rollout::{BatchController, EpisodeRequest, ExpertController, for_each_episode, run_episodes};
pub use s2s_data::Rng;
pub use task::{BUILTIN_TASKS, Task, TaskSpec};
