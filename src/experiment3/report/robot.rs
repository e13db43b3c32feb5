//! The report's section on planning as a robot runs it: one row per planner with its mapping,
//! the policy's making, and the published anchors beside them.

use super::super::Exp3Config;
use super::super::analysis::{best_variant, run_of};
use super::super::planning::{PlanRun, PlannerKind, RunMode};
use super::super::stages::Results;
use super::super::tm::{TmLoss, TmRun};
use causarm_models::PolicyOutput;

/// What a planner is called in the report.
pub(super) fn planner_label(p: &PlannerKind, tm: &[TmRun]) -> String {
    match p {
        PlannerKind::Tm(name) => match tm.iter().find(|r| &r.name == name) {
            Some(r) if r.loss == TmLoss::Aided || r.name.contains('-') => {
                format!("TM #{}, {}, {} episodes", r.variant, r.loss.label(), r.train_episodes)
            }
            Some(r) => format!("TM #{} ({} {}x{})", r.variant, r.config.cell.name(), r.config.layers, r.config.units),
            None => format!("TM {name}"),
        },
        PlannerKind::RecordedOracle => "recorded states, exact actions (executor's ceiling)".into(),
        PlannerKind::Recorded => "recorded states, IM actions".into(),
        PlannerKind::StraightLine => "straight line of L states, IM".into(),
        PlannerKind::OneStep => "IM on [s(0), s(T)] as one step".into(),
        PlannerKind::RecordedOracleTrack => "recorded states, exact actions, Track (looks ahead: upper bound)".into(),
        PlannerKind::Policy => "goal-conditioned policy, recorded goals".into(),
        PlannerKind::PolicyFresh => "goal-conditioned policy, fresh goals".into(),
    }
}

/// How the goal-conditioned policy was made and run, with each DAgger round's rollouts.
pub(super) fn policy_paragraph(results: &Results, config: &Exp3Config) -> String {
    let p = &config.models.policy;
    let gives = match p.output {
        PolicyOutput::Commands => {
            "the servo commands themselves (offsets from the observed joints, sent as they are: mapping `delta`)"
        }
        PolicyOutput::Actions => "joint changes, through the configured mapping",
        PolicyOutput::Effector => {
            "the magnet's displacement, which the routine's own inverse kinematics (the robot's \
                 kinematic model, no simulation) turns into servo targets: mapping `ik`"
        }
    };
    let rounds: Vec<String> = results
        .policy
        .rounds
        .iter()
        .enumerate()
        .map(|(k, r)| format!("round {}: {}/{} placed, {} states labelled", k + 1, r.successes, r.rollouts, r.labelled))
        .collect();
    let dagger = match rounds.is_empty() {
        true => "It is plain behaviour cloning of the training episodes.".to_owned(),
        false => format!(
            "It is behaviour cloning of the training episodes followed by {} DAgger rounds: each runs \
                 the last policy from every training episode's start toward that episode's goal, the \
                 routine labels every state the policy acted in with its own action there, and the next \
                 policy trains on all labels so far ({} rows in the end; each round as many optimiser \
                 steps as the first). The rollouts of each round, on training goals: {}.",
            rounds.len(),
            results.policy.rows,
            rounds.join("; ")
        ),
    };
    format!(
        "The policy reads the observed state and a partial goal (which cube, where to: the arm's final \
             pose is left free) and gives {gives}, until the magnet releases the cube (budget {} steps). \
             {dagger} The fresh goals come from fresh starts (episode indices from 2^40, none recorded), \
             drawn by the routine's own rule ({} goals: a stack with probability {}, else a free table \
             spot).",
        p.max_steps, p.fresh_goals, config.routine.stack_probability
    )
}

/// Published figures of the methods robot-learning users compare against, on their own
/// benchmarks (not ours): (method, task, success, source).
pub(super) const ANCHORS: [(&str, &str, &str, &str); 6] = [
    (
        "Diffusion Policy (state), best / mean of last 10 checkpoints",
        "robomimic Lift",
        "1.00 / 0.98",
        "Chi et al. 2023, Table 1",
    ),
    (
        "Diffusion Policy (state), best / mean of last 10 checkpoints",
        "robomimic Can",
        "1.00 / 0.96",
        "Chi et al. 2023, Table 1",
    ),
    (
        "Diffusion Policy (state), best / mean of last 10 checkpoints",
        "robomimic Square",
        "1.00 / 0.93",
        "Chi et al. 2023, Table 1",
    ),
    ("BC-RNN", "robomimic Lift / Can (proficient human)", "about 1.00", "Mandlekar et al. 2021"),
    ("TD-MPC2, after 1M environment steps", "ManiSkill2 PickCube", "0.93", "Hansen et al. 2024"),
    ("TD-MPC2, after 2M environment steps", "ManiSkill2 StackCube", "0.50", "Hansen et al. 2024"),
];

/// The planners a robot could run (no look-ahead in the simulator), beside the ceilings: one row
/// each with its mapping, success open and closed loop, planning time per step and training time.
pub(super) fn robot_grid(results: &Results) -> Vec<Vec<String>> {
    let tm = &results.tm;
    let mut planners = vec![
        (PlannerKind::RecordedOracleTrack, None),
        (PlannerKind::RecordedOracle, None),
        (PlannerKind::Recorded, Some(results.split.im_report.wall_s)),
        (PlannerKind::Policy, Some(results.policy.total_wall_s())),
        (PlannerKind::PolicyFresh, Some(results.policy.total_wall_s())),
    ];
    if let Some(b) = best_variant(results) {
        planners.push((PlannerKind::Tm(b.name.clone()), Some(b.report.wall_s)));
    }
    planners
        .into_iter()
        .map(|(p, train_s)| {
            let open = run_of(results, &p, RunMode::Open);
            let closed = run_of(results, &p, RunMode::Closed);
            let any = closed.or(open);
            let rate = |r: Option<&PlanRun>| {
                r.map_or("—".into(), |r| format!("{:.2} ({})", r.success_rate(), r.episodes.len()))
            };
            vec![
                planner_label(&p, &tm.variants),
                any.map_or("—".into(), |r| r.mapping.clone()),
                rate(open),
                rate(closed),
                closed.map_or("—".into(), |r| format!("{:.2}", r.plan_ms_per_step())),
                train_s.map_or("—".into(), |s| format!("{s:.0}")),
            ]
        })
        .collect()
}
