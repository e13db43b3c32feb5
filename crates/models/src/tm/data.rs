//! Episodes as the trajectory model reads them: the start `s(0)`, the goal `s(T)` (the episode's
//! last recorded state) and the states `s(1..T)` edge-padded to a fixed length `L`.

use crate::error::{ModelError, Result, invalid};
use crate::model::check_layout;
use causarm_dataset::{Matrix, Trajectory, Transitions};
use causarm_layout::Layout;

/// `steps` rows of `width` values: the rows of `states` (row-major), then its last row repeated
/// until there are `steps` (edge padding, the thesis's footnote 5). No rows, a ragged buffer or
/// more rows than `steps` is an error: a trajectory is never cut.
pub fn edge_pad(states: &[f32], width: usize, steps: usize) -> Result<Vec<f32>> {
    if width == 0 || !states.len().is_multiple_of(width) {
        return Err(ModelError::Shape {
            what: "values of the states to pad".into(),
            expected: width,
            got: states.len(),
        });
    }
    let rows = states.len() / width;
    if rows == 0 {
        return Err(ModelError::Empty("no states to pad".into()));
    }
    if rows > steps {
        return Err(invalid("tm.steps", format!("is {steps}, shorter than a trajectory of {rows} steps")));
    }
    let mut out = Vec::with_capacity(steps * width);
    out.extend_from_slice(states);
    let last = &states[(rows - 1) * width..];
    for _ in rows..steps {
        out.extend_from_slice(last);
    }
    Ok(out)
}

/// Episodes made ready for the trajectory model: for episode `i` its start `s(0)`, its goal
/// `s(T)` (the last recorded state), its states `s(1..T)` edge-padded to [`TrajectorySet::steps`]
/// (`L`) rows, and its true length `T`. An episode is the `T + 1` states of one run, `1 <= T <= L`.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectorySet {
    layout: Layout,
    steps: usize,
    episodes: Vec<u64>,
    starts: Vec<f32>,
    goals: Vec<f32>,
    padded: Vec<f32>,
    lengths: Vec<usize>,
}

impl TrajectorySet {
    /// From whole episodes ([`causarm_dataset::Dataset::trajectories`]) of `layout`, padded to
    /// `steps`. An episode of fewer than two states, or of more than `steps + 1`, is an error naming
    /// it.
    pub fn from_trajectories(layout: &Layout, trajectories: &[Trajectory], steps: usize) -> Result<Self> {
        let sd = layout.state_dim();
        let mut set = TrajectorySet::empty(layout.clone(), steps)?;
        for t in trajectories {
            if t.states.cols() != sd {
                return Err(ModelError::Shape {
                    what: format!("state columns of episode {}", t.episode),
                    expected: sd,
                    got: t.states.cols(),
                });
            }
            set.push(t.episode, t.states.as_slice())?;
        }
        Ok(set)
    }

    /// From transitions: each episode's rows in step order (the episodes in order of first
    /// appearance), its states `s(0..T-1)` then the last row's next state `s(T)`. A step missing
    /// inside an episode is an error naming the episode.
    pub fn from_transitions(data: &Transitions, steps: usize) -> Result<Self> {
        let sd = data.layout.state_dim();
        let mut order: Vec<u64> = Vec::new();
        let mut rows: std::collections::HashMap<u64, Vec<usize>> = std::collections::HashMap::new();
        for (r, &e) in data.episode.iter().enumerate() {
            rows.entry(e).or_insert_with(|| {
                order.push(e);
                Vec::new()
            });
            rows.get_mut(&e).expect("just inserted").push(r);
        }
        let mut set = TrajectorySet::empty(data.layout.clone(), steps)?;
        for e in order {
            let mut idx = rows.remove(&e).expect("every listed episode has rows");
            idx.sort_by_key(|&r| data.step[r]);
            let first = data.step[idx[0]];
            if let Some(k) = idx.iter().enumerate().position(|(k, &r)| data.step[r] != first + k as u32) {
                return Err(invalid(
                    "trajectory transitions",
                    format!("episode {e} has no step {} (its transitions are not consecutive)", first + k as u32),
                ));
            }
            let mut states = Vec::with_capacity((idx.len() + 1) * sd);
            for &r in &idx {
                states.extend_from_slice(data.states.row(r));
            }
            states.extend_from_slice(data.next_states.row(*idx.last().expect("at least one row")));
            set.push(e, &states)?;
        }
        Ok(set)
    }

    fn empty(layout: Layout, steps: usize) -> Result<Self> {
        if steps == 0 {
            return Err(invalid("tm.steps", "must be at least 1"));
        }
        Ok(TrajectorySet {
            layout,
            steps,
            episodes: vec![],
            starts: vec![],
            goals: vec![],
            padded: vec![],
            lengths: vec![],
        })
    }

    /// Appends episode `id` of states `s(0..T)` (row-major).
    fn push(&mut self, id: u64, states: &[f32]) -> Result<()> {
        let sd = self.layout.state_dim();
        let rows = states.len() / sd;
        if rows < 2 {
            return Err(invalid("trajectories", format!("episode {id} has {rows} state(s); a trajectory needs two")));
        }
        if rows - 1 > self.steps {
            return Err(invalid(
                "tm.steps",
                format!(
                    "is {}, but episode {id} has {} steps: raise it (a trajectory is never cut)",
                    self.steps,
                    rows - 1
                ),
            ));
        }
        self.episodes.push(id);
        self.starts.extend_from_slice(&states[..sd]);
        self.goals.extend_from_slice(&states[(rows - 1) * sd..]);
        self.padded.extend(edge_pad(&states[sd..], sd, self.steps)?);
        self.lengths.push(rows - 1);
        Ok(())
    }

    /// The episodes at `indices`, in that order (e.g. a training split).
    pub fn select(&self, indices: &[usize]) -> Result<Self> {
        let (sd, l) = (self.layout.state_dim(), self.steps);
        let mut out = TrajectorySet::empty(self.layout.clone(), l)?;
        for &i in indices {
            if i >= self.len() {
                return Err(ModelError::Shape { what: "trajectory index".into(), expected: self.len(), got: i });
            }
            out.episodes.push(self.episodes[i]);
            out.starts.extend_from_slice(&self.starts[i * sd..(i + 1) * sd]);
            out.goals.extend_from_slice(&self.goals[i * sd..(i + 1) * sd]);
            out.padded.extend_from_slice(&self.padded[i * l * sd..(i + 1) * l * sd]);
            out.lengths.push(self.lengths[i]);
        }
        Ok(out)
    }

    /// The layout of the states.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// `L`: the padded length of every trajectory `s(1..T)`.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.episodes.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }

    /// The episode ids, in order.
    pub fn episodes(&self) -> &[u64] {
        &self.episodes
    }

    /// Each episode's true length `T` (its `s(1..T)` before padding).
    pub fn lengths(&self) -> &[usize] {
        &self.lengths
    }

    /// The starts `s(0)`, `n x state_dim`.
    pub fn starts(&self) -> Matrix {
        Matrix::new(self.len(), self.layout.state_dim(), self.starts.clone()).expect("n x state_dim values")
    }

    /// The goals `s(T)`, `n x state_dim`.
    pub fn goals(&self) -> Matrix {
        Matrix::new(self.len(), self.layout.state_dim(), self.goals.clone()).expect("n x state_dim values")
    }

    /// Episode `i`'s padded states `s(1..T)`, `L x state_dim`.
    pub fn padded(&self, i: usize) -> Matrix {
        let n = self.steps * self.layout.state_dim();
        Matrix::new(self.steps, self.layout.state_dim(), self.padded[i * n..(i + 1) * n].to_vec())
            .expect("L x state_dim values")
    }

    /// Every padded state, `n x L x state_dim` values (episode-major, then step).
    pub(crate) fn padded_values(&self) -> &[f32] {
        &self.padded
    }

    pub(crate) fn start_values(&self) -> &[f32] {
        &self.starts
    }

    pub(crate) fn goal_values(&self) -> &[f32] {
        &self.goals
    }

    /// Refuses a set of another layout or length than a model's, or an empty one.
    pub(crate) fn check(&self, layout: &Layout, steps: usize) -> Result<()> {
        check_layout(layout, &self.layout)?;
        if self.steps != steps {
            return Err(ModelError::Shape {
                what: "trajectory length L (the model's, then the data's)".into(),
                expected: steps,
                got: self.steps,
            });
        }
        if self.is_empty() {
            return Err(ModelError::Empty("no trajectories".into()));
        }
        Ok(())
    }
}
