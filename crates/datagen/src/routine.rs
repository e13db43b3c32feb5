//! The routine (policy) interface and what an episode records.

use crate::DatagenError;
use causarm_layout::Layout;
use causarm_sim::{Command, JointTarget, MagnetSwitch, Observation, Scene, SceneConfig};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One action of a policy: servo targets and a magnet switch.
#[derive(Debug, Clone, PartialEq)]
pub struct Action {
    /// Absolute targets, or `delta` true for a change from the current configuration.
    pub joints: Vec<f64>,
    /// Whether `joints` is a change rather than an absolute target.
    pub delta: bool,
    /// The magnet switch.
    pub magnet: MagnetSwitch,
    /// The point the magnet is sent to (m, world frame), for a routine that moves it by inverse
    /// kinematics; not part of the command.
    pub waypoint_m: Option<[f64; 3]>,
}

impl Action {
    /// Absolute joint targets, magnet unchanged.
    pub fn absolute(joints: Vec<f64>) -> Self {
        Action { joints, delta: false, magnet: MagnetSwitch::Keep, waypoint_m: None }
    }

    /// The same action, noted as sending the magnet to `waypoint_m`.
    pub fn toward(self, waypoint_m: [f64; 3]) -> Self {
        Action { waypoint_m: Some(waypoint_m), ..self }
    }

    /// The same action with a magnet switch.
    pub fn with_magnet(self, magnet: MagnetSwitch) -> Self {
        Action { magnet, ..self }
    }

    /// The simulator command for this action.
    pub fn command(&self) -> Command<'_> {
        let joints = if self.delta { JointTarget::Delta(&self.joints) } else { JointTarget::Absolute(&self.joints) };
        Command { joints, magnet: self.magnet }
    }
}

/// Counts an episode keeps for the run summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// Approaches to a cube that were started with the magnet on.
    pub pick_attempts: u64,
    /// Those that ended with the cube held.
    pub pick_successes: u64,
    /// Placements tried (pick-and-place).
    pub place_attempts: u64,
    /// Placements whose cube came to rest within tolerance of its target.
    pub place_successes: u64,
    /// Episodes that ended because a cube fell off the table.
    pub cube_fell: u64,
}

impl std::ops::AddAssign for EpisodeStats {
    fn add_assign(&mut self, o: Self) {
        self.pick_attempts += o.pick_attempts;
        self.pick_successes += o.pick_successes;
        self.place_attempts += o.place_attempts;
        self.place_successes += o.place_successes;
        self.cube_fell += o.cube_fell;
    }
}

/// A closed-loop policy for one episode: it sees each observation and answers with the next
/// action, or `None` when its episode is over. It may query the scene's kinematics (IK) but must
/// not step it.
pub trait Policy {
    /// The next action after `observation`, or `None` to end the episode.
    fn act(&mut self, scene: &mut Scene, observation: &Observation) -> Option<Action>;

    /// Called with each step's result, so a policy can count what happened.
    fn observe_step(&mut self, _observation: &Observation) {}

    /// What happened in the episode so far.
    fn stats(&self) -> EpisodeStats;

    /// Why the policy ended its episode because it could not go on (not a normal end), if it
    /// did: the runner then drops the episode with this reason instead of writing it.
    fn failure(&self) -> Option<String> {
        None
    }
}

/// A routine: how to build the scene, what the data looks like, and a fresh policy per episode.
pub trait Routine: Send + Sync {
    /// Short name recorded in the dataset metadata (`motor_babbling`, `magnet_play`, ...).
    fn name(&self) -> &'static str;

    /// The experiment whose data this routine makes (`experiment_1`, ...).
    fn experiment(&self) -> &'static str;

    /// The scene the routine acts in.
    fn scene_config(&self) -> SceneConfig;

    /// The layout of the recorded state and action.
    fn layout(&self) -> Layout;

    /// The most steps one episode may take.
    fn max_steps(&self) -> usize;

    /// The routine's own config as JSON, for the dataset metadata.
    fn config_json(&self) -> String;

    /// Checks every field of the routine's config, its scene included; the error names the
    /// first bad one as `routine.field`. [`generate`](crate::generate) calls it first; a caller
    /// of [`run_episode`](crate::run_episode) or [`Routine::policy`] must call it itself, since a
    /// policy of an invalid config may panic.
    fn validate(&self) -> Result<(), DatagenError>;

    /// A policy for one episode, drawing its randomness from `rng`.
    fn policy(&self, rng: ChaCha8Rng) -> Box<dyn Policy>;
}
