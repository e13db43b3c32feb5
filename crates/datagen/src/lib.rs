//! Exploration routines that make the arm explore and record what it sees: state, action, next
//! state (Algorithm 4.1 of the thesis).
//!
//! A [`Routine`] builds the scene, names the data layout and hands out one [`Policy`] per
//! episode; a policy is closed-loop: it sees each [`causarm_sim::Observation`] and answers with
//! the next [`Action`]. The three routines of the thesis:
//! - [`MotorBabbling`] (experiment 1): the Panda, a random target configuration every step;
//! - [`MagnetPlay`] (experiment 2): the iiwa approaches the cube with the magnet on, picks it up,
//!   manoeuvres with it for 10-100 steps, releases it, babbles empty-handed for 5-20 steps, and so
//!   on for 500 steps;
//! - [`PickAndPlace`] (experiment 3): pick one of two cubes, put it on a free spot or on the other
//!   cube; one placement per episode.
//!
//! Every config is checked by [`Routine::validate`] / [`RunConfig::validate`], whose
//! [`DatagenError::Config`] names the field (`magnet_play.manoeuvre_steps: the range [100, 10] is
//! empty`); [`generate`] validates before it does anything else.
//!
//! [`generate`] runs episodes in parallel with rayon and writes them as a
//! [`causarm_dataset`] directory, shard by shard, resumably. Episode `i` draws everything from
//! [`episode_seed`]`(seed, i)`, so the thread count never changes a byte of output.
//!
//! ```no_run
//! use causarm_datagen::{generate, MotorBabbling, RunConfig};
//!
//! let routine = MotorBabbling { steps_per_episode: 200, ..MotorBabbling::default() };
//! let run = RunConfig { episodes: 4, episodes_per_shard: 2, seed: 1 };
//! let summary = generate(&routine, "runs/babbling".as_ref(), &run, &|_done| {})?;
//! assert_eq!(summary.steps, 800);
//! # Ok::<(), causarm_datagen::DatagenError>(())
//! ```
#![deny(missing_docs)]

mod babbling;
mod magnet_play;
mod motion;
mod pick_place;
mod routine;
mod runner;
mod validate;

pub use babbling::{
    IIWA14_MIN_RAD, MotorBabbling, PANDA_MAX_RAD, PANDA_MIN_RAD, TABLE_5_1_MAX_RAD, TABLE_5_1_MIN_RAD,
    TargetDistribution,
};
pub use magnet_play::MagnetPlay;
pub use motion::reach;
pub use pick_place::{ExpertStep, PickAndPlace, PlacementExpert};
pub use routine::{Action, EpisodeStats, Policy, Routine};
pub use runner::{
    DatagenError, Recorded, RunConfig, ScenePool, Summary, episode_seed, generate, generate_shard, merge_shards,
    replay_episode, run_episode, shard_count,
};
