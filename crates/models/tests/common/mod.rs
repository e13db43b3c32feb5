//! A known linear world for the models' tests: two joints `theta`, an effector `ef = A theta + c`,
//! and actions that move the joints, `theta(t+1) = theta(t) + a(t)`.
#![allow(dead_code)]

use causarm_dataset::{Matrix, Trajectory, Transitions};
use causarm_layout::{FeatureKind, Group, Layout};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const A: [[f32; 2]; 2] = [[0.3, -0.2], [0.1, 0.4]];
pub const C: [f32; 2] = [0.1, -0.05];

pub fn layout() -> Layout {
    Layout {
        state: vec![
            Group::indexed("joints", "theta_", 2, FeatureKind::Joint, "rad"),
            Group::suffixed("effector_position", "ef_", &["x", "y"], FeatureKind::Position, "m"),
        ],
        action: vec![Group::indexed("joints", "a_", 2, FeatureKind::Joint, "rad")],
        command: vec![],
    }
}

/// The same world under other names: a model of one must refuse the other.
pub fn other_layout() -> Layout {
    let mut l = layout();
    l.state[1].name = "object_position".into();
    l
}

fn state(theta: [f32; 2]) -> [f32; 4] {
    let ef = [A[0][0] * theta[0] + A[0][1] * theta[1] + C[0], A[1][0] * theta[0] + A[1][1] * theta[1] + C[1]];
    [theta[0], theta[1], ef[0], ef[1]]
}

/// `episodes` random walks of `steps` actions each.
pub fn trajectories(episodes: usize, steps: usize, seed: u64) -> Vec<Trajectory> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..episodes)
        .map(|e| {
            let mut theta = [rng.random_range(-1.0..1.0f32), rng.random_range(-1.0..1.0f32)];
            let mut states = state(theta).to_vec();
            let mut actions = Vec::new();
            for _ in 0..steps {
                // Pull back toward the origin so that walks stay in [-1.5, 1.5].
                let a = [
                    rng.random_range(-0.1..0.1f32) - 0.05 * theta[0],
                    rng.random_range(-0.1..0.1f32) - 0.05 * theta[1],
                ];
                theta = [theta[0] + a[0], theta[1] + a[1]];
                actions.extend_from_slice(&a);
                states.extend_from_slice(&state(theta));
            }
            Trajectory {
                episode: e as u64,
                states: Matrix::new(steps + 1, 4, states).unwrap(),
                actions: Matrix::new(steps, 2, actions).unwrap(),
            }
        })
        .collect()
}

/// The transitions of [`trajectories`].
pub fn transitions(episodes: usize, steps: usize, seed: u64) -> Transitions {
    to_transitions(&trajectories(episodes, steps, seed), layout())
}

pub fn to_transitions(trajs: &[Trajectory], layout: Layout) -> Transitions {
    let (mut s, mut a, mut n, mut ep, mut st) = (vec![], vec![], vec![], vec![], vec![]);
    for t in trajs {
        for k in 0..t.actions.rows() {
            s.extend_from_slice(t.states.row(k));
            a.extend_from_slice(t.actions.row(k));
            n.extend_from_slice(t.states.row(k + 1));
            ep.push(t.episode);
            st.push(k as u32);
        }
    }
    let rows = ep.len();
    Transitions {
        layout,
        states: Matrix::new(rows, 4, s).unwrap(),
        actions: Matrix::new(rows, 2, a).unwrap(),
        next_states: Matrix::new(rows, 4, n).unwrap(),
        episode: ep,
        step: st,
    }
}

/// A new, empty directory under the system temp dir, named after `name`; removed on drop.
pub fn tmp_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("causarm-models-{name}-")).tempdir().unwrap()
}

/// Flips the low bit of the two bytes in the middle of the file at `path` (inside a checkpoint's
/// weights, where the file still decodes: damage in place, as a bad disk or a stray write does)
/// and returns the file's path as its errors print it.
pub fn flip_two_bytes_in_the_middle(path: &std::path::Path) -> String {
    let mut bytes = std::fs::read(path).unwrap();
    let header_end = 16 + u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    let mid = bytes.len() / 2;
    assert!(mid > header_end, "the middle of {} lies in its header: use a larger model", path.display());
    bytes[mid] ^= 1;
    bytes[mid + 1] ^= 1;
    std::fs::write(path, bytes).unwrap();
    path.display().to_string()
}
