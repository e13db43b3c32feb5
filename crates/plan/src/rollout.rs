//! Running a [`Controller`] in the scene, and asking an expert along the way (the data of
//! DAgger-style imitation: the states the learner visits, labelled by the demonstrator).

use crate::command::CommandHistory;
use crate::controller::Controller;
use crate::error::{PlanError, Result};
use crate::execute::{CommandMapping, Executor, Outcome, Start};
use crate::goal::{Goal, ResolvedGoal};
use crate::states::summarise;
use causarm_layout::groups::MAGNET;
use causarm_models::PolicyOutput;
use causarm_sim::Scene;

/// A state a controller acted in, with what an expert would have done there.
#[derive(Debug, Clone, PartialEq)]
pub struct Labelled {
    /// The observed state (a row of the layout's states).
    pub state: Vec<f64>,
    /// The goal, resolved in that state.
    pub goal: ResolvedGoal,
    /// The expert's answer there.
    pub label: Vec<f64>,
}

/// Called before each action with the scene, the state and the goal resolved in it.
type BeforeAct<'a> = dyn FnMut(&Scene, &[f64], &ResolvedGoal) -> Result<()> + 'a;

impl Executor {
    /// How `controller`'s rows become servo targets, by name: the executor's mapping for
    /// actions ([`CommandMapping::name`]), `delta` for commands (sent as they are), `ik` for
    /// effector displacements (the routine's inverse kinematics, [`causarm_datagen::reach`],
    /// from the robot's kinematic model: it never steps the scene).
    pub fn mapping_name_for(&self, controller: &dyn Controller) -> String {
        match controller.output() {
            PolicyOutput::Actions => self.config.mapping.name(),
            PolicyOutput::Commands => CommandMapping::Delta.name(),
            PolicyOutput::Effector => "ik".into(),
        }
    }

    /// The mapping that `controller`'s rows go through once effector rows are commands.
    fn mapping_for(&self, controller: &dyn Controller) -> CommandMapping {
        match controller.output() {
            PolicyOutput::Actions => self.config.mapping,
            PolicyOutput::Commands | PolicyOutput::Effector => CommandMapping::Delta,
        }
    }

    /// An effector row (`[.., ef_dx, ef_dy, ef_dz, ..]` in the joints' place) in `state` as a
    /// command row: the offsets of the joint targets that put the magnet, facing down, at the
    /// effector's position plus the displacement; a row that switches the magnet off holds the
    /// joints where they are (as the routine releases).
    fn effector_commands(&self, scene: &Scene, state: &[f64], row: &[f64]) -> Vec<f64> {
        let j = self.action_joints.start;
        let theta = &state[self.joints.clone()];
        let ef = &state[self.effector.clone()];
        let goal = [0, 1, 2].map(|i| ef[i] + row[j + i]);
        let target = causarm_datagen::reach(scene, theta, goal);
        let mut out = row[..j].to_vec();
        out.extend(target.iter().zip(theta).map(|(t, q)| t - q));
        out.extend_from_slice(&row[j + 3..]);
        if self.magnet_action.is_some_and(|m| out[m] < -self.config.magnet_threshold) {
            out[self.action_joints.clone()].fill(0.0);
        }
        out
    }

    /// Runs `controller` from `start` toward `goal`: each step's action from the observed state
    /// (closed loop by nature; [`ExecConfig::mode`](crate::ExecConfig::mode) is not used), until
    /// the magnet releases a cube (one placement per run, as the routine makes them) or the
    /// budget `max_steps` is spent; then the settle steps and the judgement as for a plan. A
    /// stack's goal follows the lower cube. The outcome has no planned states and no step
    /// errors. A goal the scene cannot reach or naming no cube is an error ([`Goal::check`]).
    /// A controller whose [`Controller::output`] is commands has them sent to the servos as they
    /// are, one of effector displacements has them turned into servo targets by inverse
    /// kinematics; its actions go through the executor's mapping otherwise
    /// ([`Executor::mapping_name_for`]).
    pub fn execute_controller(
        &self,
        scene: &mut Scene,
        start: Start<'_>,
        goal: &Goal,
        controller: &dyn Controller,
    ) -> Result<Outcome> {
        self.run_controller(scene, start, goal, controller, &mut |_| {}, &mut |_, _, _| Ok(()))
    }

    /// [`Executor::execute_controller`], calling `observe` with the scene after the start and
    /// after every step (the settle steps included), e.g. to draw it.
    pub fn execute_controller_observed(
        &self,
        scene: &mut Scene,
        start: Start<'_>,
        goal: &Goal,
        controller: &dyn Controller,
        observe: &mut dyn FnMut(&Scene),
    ) -> Result<Outcome> {
        self.run_controller(scene, start, goal, controller, observe, &mut |_, _, _| Ok(()))
    }

    /// [`Executor::execute_controller`], asking `expert` at every state the controller acts in
    /// (given the scene as it is then and the goal resolved in it) what it would do there. The
    /// run follows the controller; the expert's answers come back beside the outcome, one per
    /// action taken, in order.
    pub fn execute_controller_labelled(
        &self,
        scene: &mut Scene,
        start: Start<'_>,
        goal: &Goal,
        controller: &dyn Controller,
        expert: &mut dyn FnMut(&Scene, &ResolvedGoal) -> Result<Vec<f64>>,
    ) -> Result<(Outcome, Vec<Labelled>)> {
        let mut labelled = Vec::new();
        let outcome = self.run_controller(scene, start, goal, controller, &mut |_| {}, &mut |scene, state, goal| {
            let label = expert(scene, goal)?;
            labelled.push(Labelled { state: state.to_vec(), goal: *goal, label });
            Ok(())
        })?;
        Ok((outcome, labelled))
    }

    fn run_controller(
        &self,
        scene: &mut Scene,
        start: Start<'_>,
        goal: &Goal,
        controller: &dyn Controller,
        observe: &mut dyn FnMut(&Scene),
        before_act: &mut BeforeAct<'_>,
    ) -> Result<Outcome> {
        if controller.layout() != &self.layout {
            return Err(PlanError::LayoutMismatch {
                expected: summarise(&self.layout),
                found: format!("{} (the controller's)", summarise(controller.layout())),
            });
        }
        let obs = self.start(scene, start)?;
        let size = scene.config().cube_size_m;
        let mut state = obs.state(&self.layout)?;
        goal.check(&self.layout, &state, scene.config())?;
        let task = goal.task(&self.layout, &state, size)?;
        let magnet = self.layout.state_range(MAGNET).map(|r| r.start);
        let mut out = Outcome::begin(task, state.clone(), 0);
        let mut history = CommandHistory::at_rest(self.action_joints.len());
        let mapping = self.mapping_for(controller);
        let mut t = 0;
        observe(scene);
        while t < self.config.max_steps {
            let resolved = goal.resolve(&self.layout, &state, size)?;
            before_act(scene, &state, &resolved)?;
            let mut action = controller.act(&state, &resolved)?;
            if controller.output() == PolicyOutput::Effector {
                action = self.effector_commands(scene, &state, &action);
            }
            let Some(step) = self.step(scene, mapping, &action, &mut history, &mut out, t)? else { break };
            let was_on = magnet.is_some_and(|m| state[m] >= 0.5);
            observe(scene);
            state = step.observation.state(&self.layout)?;
            out.executed.extend_from_slice(&state);
            t += 1;
            if was_on && magnet.is_some_and(|m| state[m] < 0.5) {
                break;
            }
        }
        out.steps = t;
        self.finish(scene, &mut out, state, observe)?;
        Ok(out)
    }
}
