//! The success judgement: which cube the goal moves, where to, and whether it got there.

use crate::error::{PlanError, Result};
use crate::states::check_state;
use causarm_layout::Layout;
use causarm_layout::groups::{MAGNET, OBJECT_POSITION, OBJECT1_POSITION, OBJECT2_POSITION};
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// The thesis's tolerance: the moved cube must end within 2 cm of its goal position.
pub const GOAL_TOLERANCE_M: f64 = 0.02;

/// The task a goal state sets: the cube whose position differs most between `s(0)` and `s(T)`
/// is the one to move, to its position in `s(T)`; the goal is a stack when, in `s(T)`, that cube
/// rests on the other ([`on_top`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Task {
    /// Index of the cube to move (0: `object1_*`, 1: `object2_*`).
    pub moved_cube: usize,
    /// Its goal centre (m), from `s(T)`.
    pub goal_m: [f64; 3],
    /// Whether the goal puts it on top of the other cube.
    pub stacking: bool,
    /// Cube edge length (m), for the on-top test.
    pub cube_size_m: f64,
}

/// Whether a cube centred at `upper` rests on one centred at `lower`, both of edge `size_m`:
/// its centre above the lower cube's top face (horizontal offset < size / 2) and one cube
/// higher within half a cube (`size / 2 < dz < 3 size / 2`).
pub fn on_top(upper: [f64; 3], lower: [f64; 3], size_m: f64) -> bool {
    let horizontal = (upper[0] - lower[0]).hypot(upper[1] - lower[1]);
    let dz = upper[2] - lower[2];
    horizontal < size_m / 2.0 && dz > size_m / 2.0 && dz < 1.5 * size_m
}

/// The columns of each cube's position in a layout: `object1_position`, `object2_position`, or
/// the one cube's `object_position`.
pub(crate) fn cube_positions(layout: &Layout) -> Result<Vec<Range<usize>>> {
    if let Some(r) = layout.state_range(OBJECT_POSITION) {
        return Ok(vec![r]);
    }
    Ok(vec![layout.require_state(OBJECT1_POSITION)?.1, layout.require_state(OBJECT2_POSITION)?.1])
}

fn position(state: &[f64], r: &Range<usize>) -> [f64; 3] {
    [state[r.start], state[r.start + 1], state[r.start + 2]]
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

impl Task {
    /// The task set by `goal` for a world that starts in `start` (both states of `layout`),
    /// with cubes of edge `cube_size_m`. A goal that moves no cube by more than 1 mm is an error.
    pub fn from_states(layout: &Layout, start: &[f64], goal: &[f64], cube_size_m: f64) -> Result<Self> {
        check_state(layout, "start state", start)?;
        check_state(layout, "goal state", goal)?;
        let cubes = cube_positions(layout)?;
        let moved: Vec<f64> = cubes.iter().map(|r| distance(position(start, r), position(goal, r))).collect();
        let (moved_cube, &shift) =
            moved.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).expect("at least one cube position group");
        if shift < 1e-3 {
            return Err(PlanError::Goal(format!(
                "no cube moves between the start and the goal (largest shift {shift:.2e} m)"
            )));
        }
        let goal_m = position(goal, &cubes[moved_cube]);
        let stacking = cubes.len() == 2 && on_top(goal_m, position(goal, &cubes[1 - moved_cube]), cube_size_m);
        Ok(Task { moved_cube, goal_m, stacking, cube_size_m })
    }

    /// Judges a final state of `layout` (observed after the plan and the settle steps).
    pub fn judge(&self, layout: &Layout, state: &[f64], tolerance_m: f64) -> Result<Judgement> {
        check_state(layout, "final state", state)?;
        let cubes = cube_positions(layout)?;
        let cube = position(state, &cubes[self.moved_cube]);
        let cube_error_m = distance(cube, self.goal_m);
        // A layout without a magnet flag has nothing to release.
        let magnet_released = layout.state_range(MAGNET).is_none_or(|r| state[r.start] < 0.5);
        let on_top =
            self.stacking.then(|| on_top(cube, position(state, &cubes[1 - self.moved_cube]), self.cube_size_m));
        let success = cube_error_m <= tolerance_m && magnet_released && on_top != Some(false);
        Ok(Judgement { success, cube_error_m, magnet_released, on_top })
    }
}

/// The verdict on one final state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Judgement {
    /// Within tolerance, released, and (stacking) on top of the other cube.
    pub success: bool,
    /// Distance of the moved cube's centre from its goal (m).
    pub cube_error_m: f64,
    /// The magnet is switched off (`mgt = 0`).
    pub magnet_released: bool,
    /// For a stack: whether the moved cube rests on the other; `None` otherwise.
    pub on_top: Option<bool>,
}
