//! The shared vocabulary of causarm: how a state and an action are laid out as named feature groups.
//!
//! Every crate speaks of data through a [`Layout`]: the simulator fills it, the dataset writes it as
//! Parquet columns (and stores the layout itself as JSON in the file's metadata), the models give each
//! state group its own output head, and the explainers label their heat maps with its column names.
//! This crate is deliberately tiny (serde only) so that any crate can depend on it.
//!
//! The group names are the thesis's forward-model output heads (`joints`, `effector_position`,
//! `object_rotation`, ...). Column names are plain ASCII with underscores (`theta_0`, `ef_x`,
//! `obj_rx`, `mgt`, `a_0`, `a_mgt`) so that pandas, polars or DuckDB read them as they are.
//!
//! ```
//! use causarm_layout::{Layout, FeatureKind};
//!
//! let layout = Layout::experiment_1();
//! assert_eq!(layout.state_dim(), 11);
//! assert_eq!(layout.group("effector_position").unwrap().columns, ["ef_x", "ef_y", "ef_z"]);
//! assert_eq!(layout.group("joints").unwrap().kind, FeatureKind::Joint);
//! assert_eq!(layout.action_columns(), ["a_0", "a_1", "a_2", "a_3", "a_4", "a_5", "a_6", "a_7"]);
//!
//! // The layout travels as JSON (the Parquet metadata key `causarm.layout`).
//! let back = Layout::from_json(&layout.to_json()).unwrap();
//! assert_eq!(back, layout);
//! ```
#![deny(missing_docs)]

pub mod atomic;
pub mod seed;
pub mod stats;

use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::ops::Range;

/// The names of the feature groups, as the thesis's forward-model heads: use these constants
/// rather than string literals, so that a typo is a compile error, and look groups up with
/// [`Layout::require_state`] / [`Layout::require_action`], which name a missing group.
pub mod groups {
    /// The arm's joint angles (state) or joint changes (action).
    pub const JOINTS: &str = "joints";
    /// The commanded joint change (a command group, not a model input).
    pub const JOINTS_COMMANDED: &str = "joints_commanded";
    /// The effector point's position.
    pub const EFFECTOR_POSITION: &str = "effector_position";
    /// The effector's orientation.
    pub const EFFECTOR_ROTATION: &str = "effector_rotation";
    /// The cube's position (experiment 2).
    pub const OBJECT_POSITION: &str = "object_position";
    /// The cube's orientation (experiment 2).
    pub const OBJECT_ROTATION: &str = "object_rotation";
    /// The cube's colour (experiment 2).
    pub const OBJECT_COLOUR: &str = "object_colour";
    /// The first cube's position (experiment 3).
    pub const OBJECT1_POSITION: &str = "object1_position";
    /// The first cube's orientation (experiment 3).
    pub const OBJECT1_ROTATION: &str = "object1_rotation";
    /// The first cube's colour (a two-cube layout that records colours).
    pub const OBJECT1_COLOUR: &str = "object1_colour";
    /// The second cube's colour (a two-cube layout that records colours).
    pub const OBJECT2_COLOUR: &str = "object2_colour";
    /// The second cube's position (experiment 3).
    pub const OBJECT2_POSITION: &str = "object2_position";
    /// The second cube's orientation (experiment 3).
    pub const OBJECT2_ROTATION: &str = "object2_rotation";
    /// The magnet's state (state) or switch (action).
    pub const MAGNET: &str = "magnet";
}
use groups::*;

/// What a feature measures; decides how errors are computed on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeatureKind {
    /// A Cartesian coordinate, in metres.
    Position,
    /// An orientation angle (XYZ Euler), in radians; differences are wrapped to [-pi, pi].
    Angle,
    /// A joint coordinate: radians for a revolute joint, metres for the gripper's slide.
    Joint,
    /// A colour channel in [0, 1].
    Colour,
    /// A 0/1 flag (the magnet), or a -1/0/+1 switch in an action.
    Flag,
}

impl FeatureKind {
    /// Whether differences of this kind wrap around the circle.
    pub fn is_periodic(self) -> bool {
        matches!(self, FeatureKind::Angle)
    }
}

/// One named group of features: a model output head, or an action part.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Group {
    /// The group's name, e.g. `effector_position`.
    pub name: String,
    /// Its column names, in order, e.g. `["ef_x", "ef_y", "ef_z"]`.
    pub columns: Vec<String>,
    /// What its features measure.
    pub kind: FeatureKind,
    /// The unit of every column: `m`, `rad`, `1` (dimensionless).
    pub unit: String,
}

impl Group {
    /// A group with columns `{prefix}{i}` for i in 0..n.
    pub fn indexed(name: &str, prefix: &str, n: usize, kind: FeatureKind, unit: &str) -> Self {
        Group {
            name: name.to_owned(),
            columns: (0..n).map(|i| format!("{prefix}{i}")).collect(),
            kind,
            unit: unit.to_owned(),
        }
    }

    /// A group with columns `{prefix}{suffix}` for each suffix.
    pub fn suffixed(name: &str, prefix: &str, suffixes: &[&str], kind: FeatureKind, unit: &str) -> Self {
        Group {
            name: name.to_owned(),
            columns: suffixes.iter().map(|s| format!("{prefix}{s}")).collect(),
            kind,
            unit: unit.to_owned(),
        }
    }

    /// Number of columns.
    pub fn len(&self) -> usize {
        self.columns.len()
    }

    /// Whether the group has no columns (never true of a validated layout).
    pub fn is_empty(&self) -> bool {
        self.columns.is_empty()
    }
}

/// A layout problem, naming the group or column at fault.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum LayoutError {
    /// Two groups (state, action or command) share a name.
    #[error("group name `{0}` is used twice")]
    DuplicateGroup(String),
    /// Two columns share a name.
    #[error("column name `{0}` is used twice")]
    DuplicateColumn(String),
    /// A column name is not plain ASCII `[a-z0-9_]`, starting with a letter.
    #[error("column name `{0}` must be lower-case ASCII letters, digits and underscores, starting with a letter")]
    BadColumnName(String),
    /// A group has no columns.
    #[error("group `{0}` has no columns")]
    EmptyGroup(String),
    /// The layout has no state group.
    #[error("a layout needs at least one state group")]
    NoState,
    /// The JSON did not parse as a layout.
    #[error("layout JSON is malformed: {0}")]
    Json(String),
    /// A group that was asked for is not in the layout.
    #[error("the layout has no {part} group `{name}` (it has: {present})")]
    MissingGroup {
        /// `state` or `action`.
        part: &'static str,
        /// The group asked for.
        name: String,
        /// The groups it has, comma-separated.
        present: String,
    },
}

/// The full layout of one experiment's data: state groups (the model heads), action groups (what
/// the models take as a(t)), and command groups (recorded for reference, e.g. the commanded joint
/// change, which differs from the achieved one).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layout {
    /// State groups, in column order.
    pub state: Vec<Group>,
    /// Action groups, in column order.
    pub action: Vec<Group>,
    /// Command groups, in column order (not model inputs).
    #[serde(default)]
    pub command: Vec<Group>,
}

/// Names of the magnet-related state and action columns.
pub const MAGNET_STATE_COLUMN: &str = "mgt";
/// Name of the magnet switch action column.
pub const MAGNET_ACTION_COLUMN: &str = "a_mgt";

fn joints(n: usize) -> Group {
    Group::indexed(JOINTS, "theta_", n, FeatureKind::Joint, "rad")
}
fn position(name: &str, prefix: &str) -> Group {
    Group::suffixed(name, prefix, &["x", "y", "z"], FeatureKind::Position, "m")
}
fn rotation(name: &str, prefix: &str) -> Group {
    Group::suffixed(name, prefix, &["rx", "ry", "rz"], FeatureKind::Angle, "rad")
}
/// The magnet group: one flag column (`mgt` in the state, `a_mgt` in the action).
fn magnet(column: &str) -> Group {
    Group { name: MAGNET.into(), columns: vec![column.into()], kind: FeatureKind::Flag, unit: "1".into() }
}
fn joint_action(n: usize) -> Group {
    Group::indexed(JOINTS, "a_", n, FeatureKind::Joint, "rad")
}
fn joint_command(n: usize) -> Group {
    Group::indexed(JOINTS_COMMANDED, "cmd_", n, FeatureKind::Joint, "rad")
}

/// The state groups of the iiwa with its magnet, after the objects' groups (experiments 2 and 3).
fn magnet_arm_state() -> [Group; 4] {
    [joints(7), position(EFFECTOR_POSITION, "ef_"), rotation(EFFECTOR_ROTATION, "ef_"), magnet(MAGNET_STATE_COLUMN)]
}

/// The actions and commands of the iiwa with its magnet (experiments 2 and 3); no state.
fn magnet_arm_actions() -> Layout {
    Layout {
        state: vec![],
        action: vec![joint_action(7), magnet(MAGNET_ACTION_COLUMN)],
        command: vec![joint_command(7)],
    }
}

impl Layout {
    /// Experiment 1 (kinematics, Franka Panda, motor babbling): `joints` (seven arm joints and the
    /// gripper, 8) and `effector_position` (3); actions a_0..a_7.
    pub fn experiment_1() -> Self {
        Layout {
            state: vec![joints(8), position(EFFECTOR_POSITION, "ef_")],
            action: vec![joint_action(8)],
            command: vec![joint_command(8)],
        }
    }

    /// Experiment 2 (magnet play, KUKA iiwa, one cube).
    pub fn experiment_2() -> Self {
        Layout {
            state: vec![
                position(OBJECT_POSITION, "obj_"),
                rotation(OBJECT_ROTATION, "obj_"),
                Group::suffixed(OBJECT_COLOUR, "obj_", &["r", "g", "b"], FeatureKind::Colour, "1"),
            ]
            .into_iter()
            .chain(magnet_arm_state())
            .collect(),
            ..magnet_arm_actions()
        }
    }

    /// Experiment 3 (pick-and-place and stacking, KUKA iiwa, two cubes).
    pub fn experiment_3() -> Self {
        Layout {
            state: vec![
                position(OBJECT1_POSITION, "obj1_"),
                rotation(OBJECT1_ROTATION, "obj1_"),
                position(OBJECT2_POSITION, "obj2_"),
                rotation(OBJECT2_ROTATION, "obj2_"),
            ]
            .into_iter()
            .chain(magnet_arm_state())
            .collect(),
            ..magnet_arm_actions()
        }
    }

    /// Checks names: unique groups within each part, unique columns overall, plain ASCII names.
    pub fn validate(&self) -> Result<(), LayoutError> {
        if self.state.is_empty() {
            return Err(LayoutError::NoState);
        }
        let mut columns = BTreeSet::new();
        for part in [&self.state, &self.action, &self.command] {
            let mut names = BTreeSet::new();
            for g in part {
                if !names.insert(g.name.as_str()) {
                    return Err(LayoutError::DuplicateGroup(g.name.clone()));
                }
                if g.columns.is_empty() {
                    return Err(LayoutError::EmptyGroup(g.name.clone()));
                }
                for c in &g.columns {
                    if !is_plain_name(c) {
                        return Err(LayoutError::BadColumnName(c.clone()));
                    }
                    if !columns.insert(c.as_str()) {
                        return Err(LayoutError::DuplicateColumn(c.clone()));
                    }
                }
            }
        }
        Ok(())
    }

    /// Total number of state features.
    pub fn state_dim(&self) -> usize {
        self.state.iter().map(Group::len).sum()
    }

    /// Total number of action features.
    pub fn action_dim(&self) -> usize {
        self.action.iter().map(Group::len).sum()
    }

    /// Total number of command features.
    pub fn command_dim(&self) -> usize {
        self.command.iter().map(Group::len).sum()
    }

    /// The state group of that name.
    pub fn group(&self, name: &str) -> Option<&Group> {
        self.state.iter().find(|g| g.name == name)
    }

    /// The action group of that name.
    pub fn action_group(&self, name: &str) -> Option<&Group> {
        self.action.iter().find(|g| g.name == name)
    }

    /// The index range of a state group within the flat state vector.
    pub fn state_range(&self, name: &str) -> Option<Range<usize>> {
        ranges(&self.state).find(|(g, _)| g.name == name).map(|(_, r)| r)
    }

    /// The index range of an action group within the flat action vector.
    pub fn action_range(&self, name: &str) -> Option<Range<usize>> {
        ranges(&self.action).find(|(g, _)| g.name == name).map(|(_, r)| r)
    }

    /// The state group of that name with its index range, or an error naming it and the groups
    /// the layout has.
    pub fn require_state(&self, name: &str) -> Result<(&Group, Range<usize>), LayoutError> {
        find(&self.state, name, "state")
    }

    /// The action group of that name with its index range, or an error naming it.
    pub fn require_action(&self, name: &str) -> Result<(&Group, Range<usize>), LayoutError> {
        find(&self.action, name, "action")
    }

    /// Each state group with its index range in the flat state vector.
    pub fn state_groups(&self) -> impl Iterator<Item = (&Group, Range<usize>)> {
        ranges(&self.state)
    }

    /// All state column names, in order.
    pub fn state_columns(&self) -> Vec<&str> {
        self.state.iter().flat_map(|g| g.columns.iter().map(String::as_str)).collect()
    }

    /// All action column names, in order.
    pub fn action_columns(&self) -> Vec<&str> {
        self.action.iter().flat_map(|g| g.columns.iter().map(String::as_str)).collect()
    }

    /// All command column names, in order.
    pub fn command_columns(&self) -> Vec<&str> {
        self.command.iter().flat_map(|g| g.columns.iter().map(String::as_str)).collect()
    }

    /// The kind of each state feature, in order.
    pub fn state_kinds(&self) -> Vec<FeatureKind> {
        self.state.iter().flat_map(|g| std::iter::repeat_n(g.kind, g.len())).collect()
    }

    /// Whether the layout has a magnet (a `magnet` state group).
    pub fn has_magnet(&self) -> bool {
        self.group(MAGNET).is_some()
    }

    /// The layout as compact JSON (the value stored under `causarm.layout`).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a layout always serialises")
    }

    /// Parses and validates a layout from JSON.
    pub fn from_json(json: &str) -> Result<Self, LayoutError> {
        let layout: Layout = serde_json::from_str(json).map_err(|e| LayoutError::Json(e.to_string()))?;
        layout.validate()?;
        Ok(layout)
    }
}

fn find<'a>(groups: &'a [Group], name: &str, part: &'static str) -> Result<(&'a Group, Range<usize>), LayoutError> {
    ranges(groups).find(|(g, _)| g.name == name).ok_or_else(|| LayoutError::MissingGroup {
        part,
        name: name.to_owned(),
        present: groups.iter().map(|g| g.name.as_str()).collect::<Vec<_>>().join(", "),
    })
}

fn ranges(groups: &[Group]) -> impl Iterator<Item = (&Group, Range<usize>)> {
    groups.iter().scan(0, |start, g| {
        let r = *start..*start + g.len();
        *start = r.end;
        Some((g, r))
    })
}

fn is_plain_name(s: &str) -> bool {
    let mut chars = s.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_lowercase())
        && chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
}

/// Wraps an angle (rad) to [-pi, pi].
pub fn wrap_angle(angle_rad: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let w = (angle_rad + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI;
    // rem_euclid can return exactly two_pi - pi = pi for inputs just below an odd multiple of pi.
    if w > std::f64::consts::PI { w - two_pi } else { w }
}

/// The error of a prediction against a target for a feature of this kind: the wrapped difference
/// for angles, the plain difference otherwise.
pub fn feature_error(kind: FeatureKind, predicted: f64, target: f64) -> f64 {
    if kind.is_periodic() { wrap_angle(predicted - target) } else { predicted - target }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_required_group_that_is_missing_is_named() {
        let l = Layout::experiment_1();
        assert_eq!(l.require_state(groups::EFFECTOR_POSITION).unwrap().1, 8..11);
        assert_eq!(l.require_action(groups::JOINTS).unwrap().1, 0..8);
        let e = l.require_state("efector_position").unwrap_err();
        assert_eq!(
            e.to_string(),
            "the layout has no state group `efector_position` (it has: joints, effector_position)"
        );
        assert!(l.require_action(groups::MAGNET).is_err());
    }

    use super::*;

    #[test]
    fn experiment_layouts_are_valid_and_sized_as_the_thesis() {
        for (layout, state, action) in
            [(Layout::experiment_1(), 11, 8), (Layout::experiment_2(), 23, 8), (Layout::experiment_3(), 26, 8)]
        {
            layout.validate().unwrap();
            assert_eq!(layout.state_dim(), state);
            assert_eq!(layout.action_dim(), action);
        }
        // The thesis's experiment-2 FM input is [s(t), a(t)] = 31 features.
        let l2 = Layout::experiment_2();
        assert_eq!(l2.state_dim() + l2.action_dim(), 31);
        assert_eq!(l2.state_range("joints"), Some(9..16));
        assert_eq!(l2.action_range("magnet"), Some(7..8));
    }

    #[test]
    fn validation_names_the_fault() {
        let mut l = Layout::experiment_1();
        l.state[1].columns[0] = "theta_0".into();
        assert_eq!(l.validate(), Err(LayoutError::DuplicateColumn("theta_0".into())));
        let mut l = Layout::experiment_1();
        l.state[1].columns[0] = "ef X".into();
        assert_eq!(l.validate(), Err(LayoutError::BadColumnName("ef X".into())));
        let mut l = Layout::experiment_1();
        l.state[1].name = "joints".into();
        assert_eq!(l.validate(), Err(LayoutError::DuplicateGroup("joints".into())));
        assert!(matches!(Layout::from_json("{\"state\": 3}"), Err(LayoutError::Json(_))));
    }

    #[test]
    fn wrap_angle_stays_in_range_and_preserves_the_angle() {
        use std::f64::consts::PI;
        for i in -2000..2000 {
            let a = i as f64 * 0.0137;
            let w = wrap_angle(a);
            assert!((-PI..=PI).contains(&w), "{a} -> {w}");
            assert!(((a - w) / std::f64::consts::TAU - ((a - w) / std::f64::consts::TAU).round()).abs() < 1e-9);
        }
        assert!((feature_error(FeatureKind::Angle, 3.1, -3.1) - (6.2 - std::f64::consts::TAU)).abs() < 1e-12);
        assert_eq!(feature_error(FeatureKind::Position, 3.1, -3.1), 6.2);
    }
}
