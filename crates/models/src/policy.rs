//! Goal-conditioned policies `a(t) = pi(s(t), g)`: behaviour cloning of the demonstrations,
//! the baseline that robot-learning users compare planners against (beyond the thesis).
//!
//! The goal `g` is a vector of named *goal features* that the caller builds (the planning crate
//! builds them from a partial goal: which cube, where to); the policy reads `[s(t), g]` and
//! gives the layout's actions, trained on the same dense network and loss as the inverse model.

use crate::checkpoint::ModelKind;
use crate::config::{ImConfig, TrainConfig};
use crate::error::{ModelError, Result};
use crate::model::{Model, ModelSpec, check_matrix, hcat};
use crate::regressor::{DenseSpec, Regressor, RegressorSpec};
use crate::trainer::TrainReport;
use burn::tensor::Device;
use causarm_dataset::Matrix;
use causarm_layout::Layout;
use serde::{Deserialize, Serialize};

/// A trained goal-conditioned policy. Accessors, checkpoints and exports are those of every
/// [`Model`].
pub type Policy = Model<PolicySpec>;

/// What a policy's rows are: the layout's actions, or servo commands in their place.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyOutput {
    /// The layout's actions `a(t)` (the achieved joint change), which an executor maps to
    /// servo commands.
    #[default]
    Actions,
    /// The layout's actions with the joint changes replaced by the servo command offsets
    /// `target(t) - theta(t)` (the layout's command columns), sent to the servos as they are.
    Commands,
    /// The layout's actions with the joint changes replaced by the effector's displacement
    /// (`ef_dx`, `ef_dy`, `ef_dz`, m, world frame), which inverse kinematics turns into servo
    /// targets, as an operational-space controller does.
    Effector,
}

/// The output columns of [`PolicyOutput::Effector`] in the joints' place.
pub const EFFECTOR_OUTPUTS: [&str; 3] = ["ef_dx", "ef_dy", "ef_dz"];

impl PolicyOutput {
    /// The names of the output columns in `layout`: its action columns, the joint group's
    /// replaced by the command columns for [`PolicyOutput::Commands`]. A layout whose command
    /// group does not match its joint actions cannot have command outputs.
    pub fn columns(self, layout: &Layout) -> Result<Vec<String>> {
        let mut columns: Vec<String> = layout.action_columns().into_iter().map(str::to_owned).collect();
        if self == PolicyOutput::Actions {
            return Ok(columns);
        }
        let joints = layout.action_range(causarm_layout::groups::JOINTS).ok_or_else(|| {
            crate::error::invalid("output", "command and effector outputs need a joints action group")
        })?;
        match self {
            PolicyOutput::Actions => {}
            PolicyOutput::Effector => {
                columns.splice(joints, EFFECTOR_OUTPUTS.iter().map(|&c| c.to_owned()));
            }
            PolicyOutput::Commands => {
                let commands = layout.command_columns();
                if commands.len() != joints.len() {
                    return Err(crate::error::invalid(
                        "output",
                        format!("{} command columns for {} joint actions", commands.len(), joints.len()),
                    ));
                }
                columns.splice(joints, commands.into_iter().map(str::to_owned));
            }
        }
        Ok(columns)
    }
}

/// What a policy is: the goal features it reads and its architecture (a checkpoint's `config`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicySpec {
    /// The names of the goal features, in the order of the goal rows.
    pub goal_columns: Vec<String>,
    /// What its rows are (actions when absent, as in checkpoints that predate the choice).
    #[serde(default)]
    pub output: PolicyOutput,
    /// The network (the inverse model's kind of dense network).
    pub config: ImConfig,
}

impl ModelSpec for PolicySpec {
    const KIND: ModelKind = ModelKind::Policy;
}

/// What a policy learns from: `s(t)`, the goal features of its episode and `a(t)`, row by row.
#[derive(Debug, Clone, Copy)]
pub struct PolicyData<'a> {
    /// The layout of the states and actions.
    pub layout: &'a Layout,
    /// `n x state_dim`.
    pub states: &'a Matrix,
    /// `n x goal_columns.len()`.
    pub goals: &'a Matrix,
    /// The goal features' names.
    pub goal_columns: &'a [String],
    /// What `actions` holds.
    pub output: PolicyOutput,
    /// `n x` the output's columns ([`PolicyOutput::columns`]).
    pub actions: &'a Matrix,
}

impl Model<PolicySpec> {
    /// Trains a policy on `data`. `progress` is called after each epoch.
    pub fn train(
        data: PolicyData<'_>,
        config: &ImConfig,
        train: &TrainConfig,
        device: &Device,
        progress: &dyn Fn(usize, f64),
    ) -> Result<(Policy, TrainReport)> {
        config.validate()?;
        let layout = data.layout.clone();
        let (sd, gd) = (layout.state_dim(), data.goal_columns.len());
        if gd == 0 {
            return Err(crate::error::invalid("goal columns", "a policy needs at least one goal feature"));
        }
        check_matrix("states", data.states, sd)?;
        check_matrix("goals", data.goals, gd)?;
        let outputs = data.output.columns(&layout)?;
        let n_out = outputs.len();
        check_matrix("actions", data.actions, n_out)?;
        for (what, m) in [("goal", data.goals), ("action", data.actions)] {
            if m.rows() != data.states.rows() {
                return Err(ModelError::Shape {
                    what: format!("{what} rows"),
                    expected: data.states.rows(),
                    got: m.rows(),
                });
            }
        }
        let mut inputs: Vec<String> = layout.state_columns().into_iter().map(str::to_owned).collect();
        inputs.extend(data.goal_columns.iter().map(|c| format!("goal_{c}")));
        let spec = RegressorSpec {
            head_sizes: vec![n_out],
            input_columns: inputs,
            output_columns: outputs,
            skip: vec![None; n_out],
            periodic: match data.output {
                PolicyOutput::Effector => vec![false; n_out],
                _ => layout.action.iter().flat_map(|g| std::iter::repeat_n(g.kind.is_periodic(), g.len())).collect(),
            },
            network: DenseSpec {
                trunk: config.hidden.clone(),
                head_hidden: vec![],
                activation: config.activation,
                linear_skip: config.linear_skip,
            },
            std_floor: config.std_floor,
        };
        let x = hcat(data.states.as_slice(), sd, data.goals.as_slice(), gd);
        let (reg, report) = Regressor::fit(spec, &x, data.actions.as_slice(), train, device, progress)?;
        let spec = PolicySpec { goal_columns: data.goal_columns.to_vec(), output: data.output, config: config.clone() };
        Ok((Model { spec, layout, train: Some(train.clone()), reg }, report))
    }

    /// The goal features' names.
    pub fn goal_columns(&self) -> &[String] {
        &self.spec.goal_columns
    }

    /// What its rows are.
    pub fn output(&self) -> PolicyOutput {
        self.spec.output
    }

    /// `a(t)` for rows of `s(t)` (`n x state_dim`) and goal features (`n x goal_columns`).
    pub fn predict(&self, states: &Matrix, goals: &Matrix) -> Result<Matrix> {
        let (sd, gd) = (self.layout.state_dim(), self.spec.goal_columns.len());
        check_matrix("states", states, sd)?;
        check_matrix("goals", goals, gd)?;
        if goals.rows() != states.rows() {
            return Err(ModelError::Shape { what: "goal rows".into(), expected: states.rows(), got: goals.rows() });
        }
        let x = hcat(states.as_slice(), sd, goals.as_slice(), gd);
        Ok(Matrix::new(states.rows(), self.reg.outputs(), self.reg.predict(&x))?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use causarm_layout::{FeatureKind, Group};
    use rand::{Rng, SeedableRng};

    /// A point in the plane that moves by its action: the policy must learn to head for the goal.
    fn reach_layout() -> Layout {
        Layout {
            state: vec![Group::suffixed("position", "p_", &["x", "y"], FeatureKind::Position, "m")],
            action: vec![Group::suffixed("step", "a_", &["x", "y"], FeatureKind::Position, "m")],
            command: vec![],
        }
    }

    /// The demonstrator: a step of at most 0.1 m toward the goal.
    fn expert(s: [f32; 2], g: [f32; 2]) -> [f32; 2] {
        let d = [g[0] - s[0], g[1] - s[1]];
        let n = d[0].hypot(d[1]);
        let k = if n > 0.1 { 0.1 / n } else { 1.0 };
        [k * d[0], k * d[1]]
    }

    #[test]
    fn command_outputs_name_the_commands_in_the_joints_place() {
        let layout = Layout::experiment_3();
        let actions = PolicyOutput::Actions.columns(&layout).unwrap();
        let commands = PolicyOutput::Commands.columns(&layout).unwrap();
        assert_eq!(actions, layout.action_columns());
        assert_eq!(commands.len(), actions.len());
        let joints = layout.action_range(causarm_layout::groups::JOINTS).unwrap();
        assert_eq!(commands[joints.clone()], layout.command_columns()[..]);
        assert_eq!(commands[joints.end..], actions[joints.end..], "the magnet column stays");
        let effector = PolicyOutput::Effector.columns(&layout).unwrap();
        assert_eq!(effector.len(), actions.len() - joints.len() + 3);
        assert_eq!(effector[joints.start..joints.start + 3], EFFECTOR_OUTPUTS.map(String::from));
        assert_eq!(effector[joints.start + 3..], actions[joints.end..]);
        // A layout without commands cannot have command outputs.
        assert!(PolicyOutput::Commands.columns(&reach_layout()).is_err());
    }

    #[test]
    fn a_policy_learns_a_toy_reach_task_to_success() {
        let layout = reach_layout();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut point = || [rng.random_range(-1.0f32..1.0), rng.random_range(-1.0f32..1.0)];
        let (mut s, mut g, mut a) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..4000 {
            let (p, q) = (point(), point());
            s.extend(p);
            g.extend(q);
            a.extend(expert(p, q));
        }
        let m = |v: Vec<f32>| Matrix::new(4000, 2, v).unwrap();
        let (s, g, a) = (m(s), m(g), m(a));
        let cols = ["x".to_owned(), "y".to_owned()];
        let data = PolicyData {
            layout: &layout,
            states: &s,
            goals: &g,
            goal_columns: &cols,
            output: PolicyOutput::Actions,
            actions: &a,
        };
        let config = ImConfig { hidden: vec![64, 64], ..ImConfig::default() };
        let train = TrainConfig { epochs: 60, batch_size: 128, ..TrainConfig::inverse_model() };
        let device = crate::default_device();
        let (policy, _) = Policy::train(data, &config, &train, &device, &|_, _| {}).unwrap();
        // Closed loop from fresh starts to fresh goals: every run ends within 3 cm.
        let mut reached = 0;
        for _ in 0..50 {
            let (mut p, q) = (point(), point());
            for _ in 0..40 {
                let out =
                    policy.predict(&Matrix::new(1, 2, p.to_vec()).unwrap(), &Matrix::new(1, 2, q.to_vec()).unwrap());
                let step = out.unwrap();
                p = [p[0] + step.row(0)[0], p[1] + step.row(0)[1]];
            }
            reached += usize::from((p[0] - q[0]).hypot(p[1] - q[1]) < 0.03);
        }
        assert!(reached >= 48, "{reached} of 50 reached their goal");
        // A goal row of the wrong width is refused.
        let e = policy.predict(&Matrix::new(1, 2, vec![0.0; 2]).unwrap(), &Matrix::new(1, 3, vec![0.0; 3]).unwrap());
        assert!(e.is_err());
    }
}
