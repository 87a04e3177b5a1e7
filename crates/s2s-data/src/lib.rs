//! seed2scale's data layer: the in-memory [`Episode`], LeRobotDataset v3.0 on disk, video
//! encoding, statistics and the paper's trajectory-quality metrics.
//!
//! Owns everything about how demonstrations are stored. Must not know about MuJoCo or burn: it
//! sees frames, states, actions and the outcome the simulator recorded.

pub mod check;
pub mod episode;
mod error;
mod fsutil;
pub mod journal;
pub mod lerobot;
pub mod merge;
pub mod metrics;
pub mod rng;
pub mod stats;
mod table;
pub mod video;

pub use episode::{Episode, Frame, GRASP_CLOSING_M, Image, InitialState, LIFTED_M, OBJECT_POSITION, Origin, Outcome, Provenance, TCP_POSITION};
pub use error::DataError;
pub use fsutil::{read_regular_file, read_regular_text};
pub use lerobot::{DatasetFeatures, ENVIRONMENT_STATE, EpisodeMeta, LeRobotDataset, OBSERVATION_ENVIRONMENT_STATE, WorldStateKey};
pub use metrics::{DatasetMetrics, GraspMetrics, PULL_MIN_DISTANCE_M, Pull, Tracking, TrajectoryMetrics};
pub use rng::Rng;
