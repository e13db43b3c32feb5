//! Goals a user gives: one cube to a place on the table, or onto the other cube. A goal is
//! partial: it names the cube and where it goes, and leaves the arm's final pose free.

use crate::error::{PlanError, Result};
use crate::judge::{Task, cube_positions};
use causarm_layout::Layout;
use causarm_layout::groups::EFFECTOR_POSITION;
use causarm_sim::SceneConfig;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Where the goal puts its cube.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    /// Resting on the table with its centre at `(x, y)` (m, world frame).
    At {
        /// x of the centre (m).
        x_m: f64,
        /// y of the centre (m).
        y_m: f64,
    },
    /// Resting on top of cube `cube` (0-based), wherever that cube is.
    On {
        /// The lower cube (0-based).
        cube: usize,
    },
}

/// A partial goal: cube `cube` (0-based: `obj1` is 0) to `target`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Goal {
    /// The cube to move (0-based).
    pub cube: usize,
    /// Where it goes.
    pub target: Target,
}

/// A goal made concrete in a given world: the cube and the centre it must reach (for a stack,
/// one cube above the lower cube's current centre).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResolvedGoal {
    /// The cube to move (0-based).
    pub cube: usize,
    /// Its goal centre (m).
    pub position_m: [f64; 3],
    /// Whether the goal is a stack.
    pub stacking: bool,
}

impl fmt::Display for Goal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.target {
            Target::At { x_m, y_m } => write!(f, "obj{} at {x_m:.3},{y_m:.3}", self.cube + 1),
            Target::On { cube } => write!(f, "obj{} on obj{}", self.cube + 1, cube + 1),
        }
    }
}

fn cube_name(word: &str, cubes: usize) -> Result<usize> {
    let n = word
        .strip_prefix("obj")
        .and_then(|d| d.parse::<usize>().ok())
        .filter(|&n| (1..=cubes).contains(&n))
        .ok_or_else(|| {
            PlanError::Goal(format!(
                "`{word}` names no cube: the scene has {cubes}, named {}",
                (1..=cubes).map(|i| format!("obj{i}")).collect::<Vec<_>>().join(", ")
            ))
        })?;
    Ok(n - 1)
}

impl Goal {
    /// Parses `"obj1 on obj2"` or `"obj1 at 0.55,-0.10"` (metres, world frame) for a scene of
    /// `cubes` cubes. A goal naming no cube of the scene, a cube on itself, or anything else is
    /// an error that says what was expected.
    pub fn parse(text: &str, cubes: usize) -> Result<Goal> {
        let words: Vec<&str> = text.split_whitespace().collect();
        let usage =
            || PlanError::Goal(format!("`{text}` is not a goal: write `obj1 on obj2` or `obj1 at X,Y` (metres)"));
        let [cube, verb, rest @ ..] = words.as_slice() else { return Err(usage()) };
        let cube = cube_name(cube, cubes)?;
        let target = match *verb {
            "on" => {
                let [other] = rest else { return Err(usage()) };
                let other = cube_name(other, cubes)?;
                if other == cube {
                    return Err(PlanError::Goal(format!("`{text}` puts a cube on itself")));
                }
                Target::On { cube: other }
            }
            "at" => {
                let xy: String = rest.concat();
                let parts: Vec<&str> = xy.split(',').collect();
                let [x, y] = parts.as_slice() else { return Err(usage()) };
                let num = |s: &str| s.trim().parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(usage);
                Target::At { x_m: num(x)?, y_m: num(y)? }
            }
            _ => return Err(usage()),
        };
        Ok(Goal { cube, target })
    }

    /// The goal that a recorded episode reached: the cube that moved most between `start` and
    /// `goal` (states of `layout`), to the other cube's top if it ends there, else to its final
    /// `(x, y)` on the table.
    pub fn from_states(layout: &Layout, start: &[f64], goal: &[f64], cube_size_m: f64) -> Result<Goal> {
        let task = Task::from_states(layout, start, goal, cube_size_m)?;
        let target = if task.stacking {
            Target::On { cube: 1 - task.moved_cube }
        } else {
            Target::At { x_m: task.goal_m[0], y_m: task.goal_m[1] }
        };
        Ok(Goal { cube: task.moved_cube, target })
    }

    /// Checks the goal against a scene: its cubes exist, and a table spot lies inside the
    /// area where the scene places cubes (the arm's reachable table; widened by the placement
    /// tolerance, as a placed cube may rest that far beyond its edge), away from the other
    /// cubes' start positions in `state` by the scene's cube clearance.
    pub fn check(&self, layout: &Layout, state: &[f64], scene: &SceneConfig) -> Result<()> {
        let cubes = cube_positions(layout)?;
        let n = cubes.len();
        if self.cube >= n {
            return Err(PlanError::Goal(format!("obj{} names no cube: the scene has {n}", self.cube + 1)));
        }
        match self.target {
            Target::On { cube } if cube >= n || cube == self.cube => {
                Err(PlanError::Goal(format!("obj{} is no other cube of the scene's {n}", cube + 1)))
            }
            Target::On { .. } => Ok(()),
            Target::At { x_m, y_m } => {
                // The area where the scene places cubes, widened by the placement tolerance: a
                // cube placed at its edge may come to rest that far beyond it.
                let m = crate::judge::GOAL_TOLERANCE_M;
                let [x0, x1] = [scene.cube_area_x_m[0] - m, scene.cube_area_x_m[1] + m];
                let [y0, y1] = [scene.cube_area_y_m[0] - m, scene.cube_area_y_m[1] + m];
                if !(x0..=x1).contains(&x_m) || !(y0..=y1).contains(&y_m) {
                    return Err(PlanError::Goal(format!(
                        "({x_m}, {y_m}) is out of reach: table goals must lie in x [{x0}, {x1}] m, y [{y0}, {y1}] m"
                    )));
                }
                let clearance = scene.cube_size_m * std::f64::consts::SQRT_2 + scene.cube_gap_m;
                for (i, r) in cubes.iter().enumerate().filter(|(i, _)| *i != self.cube) {
                    let d = (state[r.start] - x_m).hypot(state[r.start + 1] - y_m);
                    if d < clearance {
                        return Err(PlanError::Goal(format!(
                            "({x_m}, {y_m}) is {d:.3} m from obj{}, closer than the cubes' clearance {clearance:.3} m",
                            i + 1
                        )));
                    }
                }
                Ok(())
            }
        }
    }

    /// The goal in the world of `state` (a state of `layout`): a stack's centre follows the
    /// lower cube.
    pub fn resolve(&self, layout: &Layout, state: &[f64], cube_size_m: f64) -> Result<ResolvedGoal> {
        let cubes = cube_positions(layout)?;
        if self.cube >= cubes.len() {
            return Err(PlanError::Goal(format!("obj{} names no cube of the layout", self.cube + 1)));
        }
        let (position_m, stacking) = match self.target {
            Target::At { x_m, y_m } => ([x_m, y_m, cube_size_m / 2.0], false),
            Target::On { cube } => {
                let r = cubes.get(cube).ok_or_else(|| PlanError::Goal(format!("obj{} names no cube", cube + 1)))?;
                ([state[r.start], state[r.start + 1], state[r.start + 2] + cube_size_m], true)
            }
        };
        Ok(ResolvedGoal { cube: self.cube, position_m, stacking })
    }

    /// A full goal state for planners that read one (`s(T)`, masked): `state` with the cube's
    /// position set to the resolved goal; every other feature is left as in `state` and is not
    /// part of the goal.
    pub fn goal_state(&self, layout: &Layout, state: &[f64], cube_size_m: f64) -> Result<Vec<f64>> {
        let resolved = self.resolve(layout, state, cube_size_m)?;
        let r = cube_positions(layout)?[self.cube].clone();
        let mut goal = state.to_vec();
        goal[r].copy_from_slice(&resolved.position_m);
        Ok(goal)
    }

    /// The task the executor judges from `state`.
    pub fn task(&self, layout: &Layout, state: &[f64], cube_size_m: f64) -> Result<Task> {
        let g = self.resolve(layout, state, cube_size_m)?;
        Ok(Task { moved_cube: g.cube, goal_m: g.position_m, stacking: g.stacking, cube_size_m })
    }
}

/// Table spots drawn for a fresh goal before giving up.
const FREE_SPOT_TRIES: usize = 10_000;

/// A fresh goal for the world of `state`, drawn from the pick-and-place routine's goal
/// distribution by its own rule: a cube at random; with probability `stack_probability` onto
/// the other cube, else a table spot uniform over the scene's cube area at least the cubes'
/// clearance from both cubes. Deterministic in `seed`.
pub fn sample_goal(
    seed: u64,
    layout: &Layout,
    state: &[f64],
    scene: &SceneConfig,
    stack_probability: f64,
) -> Result<Goal> {
    use rand::{Rng, SeedableRng};
    let cubes = cube_positions(layout)?;
    if cubes.len() != 2 {
        return Err(PlanError::Goal(format!("fresh goals need two cubes; the layout has {}", cubes.len())));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let cube = rng.random_range(0..2usize);
    if rng.random_bool(stack_probability.clamp(0.0, 1.0)) {
        return Ok(Goal { cube, target: Target::On { cube: 1 - cube } });
    }
    let clearance = scene.cube_size_m * std::f64::consts::SQRT_2 + scene.cube_gap_m;
    let xy = |c: usize| [state[cubes[c].start], state[cubes[c].start + 1]];
    let (mine, other) = (xy(cube), xy(1 - cube));
    for _ in 0..FREE_SPOT_TRIES {
        let x = rng.random_range(scene.cube_area_x_m[0]..=scene.cube_area_x_m[1]);
        let y = rng.random_range(scene.cube_area_y_m[0]..=scene.cube_area_y_m[1]);
        let far = |p: [f64; 2]| (p[0] - x).hypot(p[1] - y) >= clearance;
        if far(mine) && far(other) {
            return Ok(Goal { cube, target: Target::At { x_m: x, y_m: y } });
        }
    }
    Err(PlanError::Goal(format!("no free table spot {clearance:.3} m from both cubes in {FREE_SPOT_TRIES} draws")))
}

/// Names of [`goal_features`], in order.
pub const GOAL_FEATURES: [&str; 14] = [
    "cube_1",
    "cube_2",
    "target_x",
    "target_y",
    "target_z",
    "to_target_x",
    "to_target_y",
    "to_target_z",
    "effector_to_cube_x",
    "effector_to_cube_y",
    "effector_to_cube_z",
    "effector_to_target_x",
    "effector_to_target_y",
    "effector_to_target_z",
];

/// The goal as a policy reads it in `state`: which cube (one-hot), its goal centre, the centre
/// relative to the cube now, the effector relative to the cube and to the goal centre.
pub fn goal_features(layout: &Layout, state: &[f64], goal: &ResolvedGoal) -> Result<Vec<f64>> {
    let cubes = cube_positions(layout)?;
    let ef = layout.require_state(EFFECTOR_POSITION)?.1;
    let c = &cubes[goal.cube];
    let p = goal.position_m;
    let mut f = vec![f64::from(u8::from(goal.cube == 0)), f64::from(u8::from(goal.cube == 1))];
    f.extend_from_slice(&p);
    f.extend((0..3).map(|i| p[i] - state[c.start + i]));
    f.extend((0..3).map(|i| state[ef.start + i] - state[c.start + i]));
    f.extend((0..3).map(|i| state[ef.start + i] - p[i]));
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goals_parse_and_bad_ones_say_why() {
        assert_eq!(Goal::parse("obj1 on obj2", 2).unwrap(), Goal { cube: 0, target: Target::On { cube: 1 } });
        assert_eq!(
            Goal::parse("obj2 at 0.55, -0.10", 2).unwrap(),
            Goal { cube: 1, target: Target::At { x_m: 0.55, y_m: -0.10 } }
        );
        let e = Goal::parse("obj3 on obj1", 2).unwrap_err().to_string();
        assert!(e.contains("obj3") && e.contains("names no cube"), "{e}");
        let e = Goal::parse("cube on obj1", 2).unwrap_err().to_string();
        assert!(e.contains("names no cube"), "{e}");
        assert!(Goal::parse("obj1 on obj1", 2).unwrap_err().to_string().contains("itself"));
        assert!(Goal::parse("obj1 at 0.5", 2).unwrap_err().to_string().contains("obj1 at X,Y"));
        assert!(Goal::parse("obj1 at nan,0", 2).is_err());
        assert!(Goal::parse("", 2).is_err());
    }

    #[test]
    fn a_goal_masks_all_but_its_cube_and_refuses_what_is_out_of_reach() {
        let layout = Layout::experiment_3();
        let scene = SceneConfig::iiwa(2);
        let mut state = vec![0.0; layout.state_dim()];
        let o2 = layout.state_range("object2_position").unwrap();
        state[o2.start] = 0.1;
        state[o2.start + 1] = 0.55;
        state[o2.start + 2] = scene.cube_size_m / 2.0;
        let stack = Goal::parse("obj1 on obj2", 2).unwrap();
        let g = stack.resolve(&layout, &state, scene.cube_size_m).unwrap();
        assert_eq!(g.position_m, [0.1, 0.55, 1.5 * scene.cube_size_m]);
        assert!(g.stacking);
        let goal = stack.goal_state(&layout, &state, scene.cube_size_m).unwrap();
        let changed: Vec<usize> = (0..goal.len()).filter(|&i| goal[i] != state[i]).collect();
        let o1 = layout.state_range("object1_position").unwrap();
        assert!(changed.iter().all(|c| o1.contains(c)), "only obj1's position is set: {changed:?}");
        let far = Goal { cube: 0, target: Target::At { x_m: 5.0, y_m: 0.0 } };
        let e = far.check(&layout, &state, &scene).unwrap_err().to_string();
        assert!(e.contains("out of reach"), "{e}");
        let onto = Goal { cube: 0, target: Target::At { x_m: 0.12, y_m: 0.56 } };
        assert!(onto.check(&layout, &state, &scene).unwrap_err().to_string().contains("clearance"));
        let free = Goal { cube: 0, target: Target::At { x_m: -0.2, y_m: 0.6 } };
        free.check(&layout, &state, &scene).unwrap();
        stack.check(&layout, &state, &scene).unwrap();
        let f = goal_features(&layout, &state, &g).unwrap();
        assert_eq!(f.len(), GOAL_FEATURES.len());
        assert_eq!(&f[..2], &[1.0, 0.0]);
    }
}
