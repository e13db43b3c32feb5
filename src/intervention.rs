//! The simulator as ground truth: recorded states restored exactly, one input changed, one step
//! re-simulated (experiment 2, beyond the thesis).
//!
//! A recorded transition `(episode, t)` is found again by replaying its episode from its seed
//! ([`causarm_datagen::replay_episode`]: the same bytes as data generation), snapshotting the scene
//! just before step `t` together with the action the policy chose. [`Scene::restore`] puts that
//! state back bit for bit, so the un-intervened step reproduces the recorded `s(t+1)` exactly, and
//! an intervened step differs from it by what the intervention caused, and by nothing else.

use anyhow::{Context, Result, bail, ensure};
use causarm_datagen::{Action, Routine, ScenePool, replay_episode};
use causarm_dataset::Transitions;
use causarm_layout::groups::{JOINTS, MAGNET};
use causarm_layout::{FeatureKind, Layout, feature_error};
use causarm_sim::{MagnetSwitch, Scene, SceneState};
use std::collections::BTreeMap;

/// The scene just before a recorded step, and the action taken there.
#[derive(Debug, Clone)]
pub struct CapturedStep {
    /// The episode's index in the run.
    pub episode: u64,
    /// The step `t` (the transition `s(t) -> s(t+1)`).
    pub step: usize,
    /// The whole world state in which `s(t)` was observed.
    pub state: SceneState,
    /// The action the policy chose at `t`.
    pub action: Action,
}

/// Replays the episodes of the `(episode, step)` pairs of a run seeded `run_seed` and captures
/// each pair's scene state and action, in the order asked. Episodes replay side by side.
pub fn capture_steps(routine: &dyn Routine, run_seed: u64, wanted: &[(u64, usize)]) -> Result<Vec<CapturedStep>> {
    routine.validate().context("the routine to replay")?;
    let pool = ScenePool::new(routine.scene_config()).context("building the scene to replay in")?;
    let mut by_episode: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
    for &(e, t) in wanted {
        by_episode.entry(e).or_default().push(t);
    }
    let episodes: Vec<(u64, Vec<usize>)> = by_episode.into_iter().collect();
    let captured = causarm_models::run_jobs(episodes.len(), causarm_models::cpu_threads(), |j| -> Result<_> {
        let (episode, steps) = &episodes[j];
        let last = *steps.iter().max().expect("at least one step per episode");
        let mut found: BTreeMap<usize, (SceneState, Action)> = BTreeMap::new();
        pool.with(|scene| {
            replay_episode(routine, scene, *episode, run_seed, &mut |t, scene, action| {
                if steps.contains(&t) {
                    found.insert(t, (scene.snapshot(), action.clone()));
                }
                t < last
            })
        })
        .with_context(|| format!("replaying episode {episode}"))?;
        Ok((*episode, found))
    })?;
    let mut all: BTreeMap<u64, BTreeMap<usize, (SceneState, Action)>> = captured.into_iter().collect();
    wanted
        .iter()
        .map(|&(episode, step)| {
            let Some((state, action)) = all.get_mut(&episode).and_then(|m| m.get(&step)).cloned() else {
                bail!("episode {episode} has no step {step} (it ended before)")
            };
            Ok(CapturedStep { episode, step, state, action })
        })
        .collect()
}

/// One change to a recorded step before it is re-simulated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Intervention {
    /// The target of joint `joint` moved by `delta_rad`.
    Joint {
        /// Which joint (a_0 ... a_6).
        joint: usize,
        /// The shift of its target (rad).
        delta_rad: f64,
    },
    /// The magnet switch set to this one.
    Magnet(MagnetSwitch),
    /// Every colour channel of cube 0 shifted by `shift` (modulo 1): the control, which no
    /// physics reads.
    Colour {
        /// The shift of each channel.
        shift: f64,
    },
}

/// One re-simulated step: `s(t+1)` unchanged, then under each intervention.
pub type Resimulated = (Vec<f64>, Vec<Vec<f64>>);

/// Re-simulates `step` unchanged and once per intervention on `scene` (of the routine's config):
/// `s(t+1)` of the unchanged step, then of each intervened one, laid out by `layout`.
pub fn resimulate(
    scene: &mut Scene,
    step: &CapturedStep,
    layout: &Layout,
    interventions: &[Intervention],
) -> Result<Resimulated> {
    let mut run = |state: &SceneState, action: &Action| -> Result<Vec<f64>> {
        scene.restore(state).context("restoring a recorded state")?;
        let out = scene.step(&action.command()).context("re-simulating a recorded step")?;
        Ok(out.observation.state(layout)?)
    };
    let base = run(&step.state, &step.action)?;
    let mut changed = Vec::with_capacity(interventions.len());
    for &iv in interventions {
        let (mut state, mut action) = (step.state.clone(), step.action.clone());
        match iv {
            Intervention::Joint { joint, delta_rad } => {
                ensure!(joint < action.joints.len(), "joint {joint} out of range ({} joints)", action.joints.len());
                action.joints[joint] += delta_rad;
            }
            Intervention::Magnet(switch) => action.magnet = switch,
            Intervention::Colour { shift } => {
                let colour = state.cube_colours.first_mut().context("the scene has no cube to recolour")?;
                colour.iter_mut().for_each(|c| *c = (*c + shift).rem_euclid(1.0));
            }
        }
        changed.push(run(&state, &action)?);
    }
    Ok((base, changed))
}

/// Re-simulates every step of `steps` unchanged and under its own interventions
/// (`interventions[j]` for step `j`), side by side ([`resimulate`] on scenes of the routine's
/// config), in the order of `steps`.
pub fn resimulate_all(
    routine: &dyn Routine,
    steps: &[CapturedStep],
    interventions: &[Vec<Intervention>],
) -> Result<Vec<Resimulated>> {
    ensure!(
        steps.len() == interventions.len(),
        "{} steps but {} lists of interventions",
        steps.len(),
        interventions.len()
    );
    let layout = routine.layout();
    let pool = ScenePool::new(routine.scene_config())?;
    causarm_models::run_jobs(steps.len(), causarm_models::cpu_threads(), |j| {
        pool.with(|scene| resimulate(scene, &steps[j], &layout, &interventions[j]))
    })
}

/// The interventional map of re-simulated steps ([`resimulate_all`]): for each intervention (rows)
/// and state column (columns), the mean over the steps of `|s'(t+1) - s(t+1)|` (angles on
/// wrapped differences), `[intervention][column]`.
pub fn interventional_map(layout: &Layout, resimulated: &[Resimulated]) -> Vec<f64> {
    let kinds: Vec<FeatureKind> = layout.state_kinds();
    let no = kinds.len();
    let ni = resimulated.first().map_or(0, |(_, c)| c.len());
    let mut map = vec![0.0; ni * no];
    for (base, changed) in resimulated {
        for (i, next) in changed.iter().enumerate() {
            for o in 0..no {
                map[i * no + o] += feature_error(kinds[o], next[o], base[o]).abs();
            }
        }
    }
    let n = resimulated.len().max(1) as f64;
    map.iter_mut().for_each(|v| *v /= n);
    map
}

/// The interventions of each explained step, as interventional SHAP reads its model: every action
/// set to its value in a training transition drawn at random (a joint target shifted by the
/// difference, the magnet switch replaced), and the colour control (every channel shifted by 0.5).
pub fn draw_interventions(
    data: &Transitions,
    train: &[usize],
    steps: &[CapturedStep],
    seed: u64,
) -> Result<(Vec<String>, Vec<Vec<Intervention>>)> {
    use causarm_layout::seed::{SeedStream, derive_seed};
    ensure!(!train.is_empty(), "there are no training transitions to draw interventions from");
    let (_, joints) = data.layout.require_action(JOINTS)?;
    let (_, magnet) = data.layout.require_action(MAGNET)?;
    let columns = data.layout.action_columns();
    let mut labels: Vec<String> = joints.clone().chain(magnet.clone()).map(|c| columns[c].to_string()).collect();
    labels.push("obj_rgb (control)".into());
    let lists = steps
        .iter()
        .enumerate()
        .map(|(j, step)| {
            let mut list = Vec::new();
            for (k, c) in joints.clone().chain(magnet.clone()).enumerate() {
                let index = (j * labels.len() + k) as u64;
                let pick = derive_seed(seed ^ INTERVENTION_SALT, SeedStream::Episode, index) as usize % train.len();
                let drawn = f64::from(data.actions.row(train[pick])[c]);
                let recorded = f64::from(data.actions.row(step_row(data, step)?)[c]);
                list.push(if k < joints.len() {
                    Intervention::Joint { joint: k, delta_rad: drawn - recorded }
                } else {
                    let switch = match drawn {
                        v if v > 0.5 => MagnetSwitch::On,
                        v if v < -0.5 => MagnetSwitch::Off,
                        _ => MagnetSwitch::Keep,
                    };
                    Intervention::Magnet(switch)
                });
            }
            list.push(Intervention::Colour { shift: 0.5 });
            Ok(list)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((labels, lists))
}

/// Keeps the draws of the interventions apart from every other stream of the run seed.
const INTERVENTION_SALT: u64 = 0x494E_5445_5256;

/// The data row of a captured step.
pub fn step_row(data: &Transitions, step: &CapturedStep) -> Result<usize> {
    (0..data.len())
        .find(|&i| data.episode[i] == step.episode && data.step[i] as usize == step.step)
        .with_context(|| format!("the data have no step {} of episode {}", step.step, step.episode))
}
