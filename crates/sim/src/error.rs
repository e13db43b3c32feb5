//! The sim crate's one error type.

/// Everything that can go wrong when building or stepping a scene. Each message names the
/// problem: the config field, the MJCF object or the body at fault.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A scene config field is out of range.
    #[error("invalid scene config: {field}: {reason}")]
    Config {
        /// The offending field, e.g. `substeps`.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A robot name that no model exists for.
    #[error("unknown robot `{0}` (known: panda, iiwa14)")]
    UnknownRobot(String),
    /// MuJoCo rejected the MJCF (malformed XML, bad attribute, ...).
    #[error("MuJoCo could not load the MJCF: {0}")]
    Mjcf(String),
    /// The MJCF loaded but lacks an object the scene needs.
    #[error("the MJCF has no {kind} named `{name}`")]
    MissingObject {
        /// Object kind: joint, actuator, body, site, equality.
        kind: &'static str,
        /// The name looked for.
        name: String,
    },
    /// The cubes do not fit in the table area without overlapping.
    #[error(
        "cannot place {cubes} cubes of {size_m} m without overlap in the table area x {x_m:?}, y {y_m:?} (after {tries} tries)"
    )]
    CubesDoNotFit {
        /// Number of cubes asked for.
        cubes: usize,
        /// Cube edge length (m).
        size_m: f64,
        /// Table area x range (m).
        x_m: [f64; 2],
        /// Table area y range (m).
        y_m: [f64; 2],
        /// How many placements were tried.
        tries: usize,
    },
    /// A command of the wrong size.
    #[error("command has {got} joint values, the robot has {expected}")]
    CommandSize {
        /// Joints of the robot.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A command with a NaN or infinite value.
    #[error("command value {index} is not finite ({value})")]
    NonFiniteCommand {
        /// Index of the value.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A [`SceneState`](crate::SceneState) that does not belong to this scene (another robot,
    /// config or MJCF) or is inconsistent; the scene is left as it was.
    #[error("cannot restore the snapshot: {field}: {reason}")]
    Snapshot {
        /// The field of the snapshot at fault, e.g. `config.robot` or `qpos`.
        field: &'static str,
        /// What differs: both values or lengths.
        reason: String,
    },
    /// Rendering failed (feature `render`): no OpenGL context (the message names what to
    /// install), a bad frame size or camera name, or an image that could not be encoded.
    #[error("rendering: {reason}")]
    Render {
        /// What went wrong.
        reason: String,
    },
    /// The physics went unstable; the episode must be dropped.
    #[error("unstable simulation at t = {time_s:.4} s: {reason}")]
    Unstable {
        /// Simulated time when it was detected.
        time_s: f64,
        /// What was seen: NaN, a MuJoCo warning, or the body that left the workspace.
        reason: String,
    },
}
