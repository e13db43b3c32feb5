//! Checked blocks streamed as transitions (a block's last row carried into the next) and as
//! whole episodes.

use super::RowBlock;
use crate::error::Result;
use crate::views::{Episode, Transitions};
use causarm_layout::Layout;
use std::collections::VecDeque;

/// The last row of the previous block, whose transition (if it has an action) ends in the next.
#[derive(Debug)]
pub(super) struct Carry {
    state: Vec<f64>,
    action: Vec<f64>,
    episode: u64,
    step: u32,
    has_action: bool,
}

/// Calls `f(s, a, next, episode, step)` for each transition that ends in `block`, and keeps the
/// block's last row in `carry`. Checked blocks guarantee a row with an action is followed by the
/// same episode's next step.
pub(super) fn for_each_transition(
    carry: &mut Option<Carry>,
    block: &RowBlock,
    sd: usize,
    ad: usize,
    mut f: impl FnMut(&[f64], &[f64], &[f64], u64, u32),
) {
    let n = block.len();
    if n == 0 {
        return;
    }
    if let Some(c) = carry.as_ref()
        && c.has_action
    {
        f(&c.state, &c.action, &block.states[..sd], c.episode, c.step);
    }
    for j in 1..n {
        if block.has_action[j - 1] {
            let i = j - 1;
            f(
                &block.states[i * sd..j * sd],
                &block.actions[i * ad..j * ad],
                &block.states[j * sd..(j + 1) * sd],
                block.episode[i],
                block.step[i],
            );
        }
    }
    let l = n - 1;
    *carry = Some(Carry {
        state: block.states[l * sd..n * sd].to_vec(),
        action: block.actions[l * ad..n * ad].to_vec(),
        episode: block.episode[l],
        step: block.step[l],
        has_action: block.has_action[l],
    });
}

pub(super) fn collect_transitions(
    layout: Layout,
    capacity: usize,
    batches: impl Iterator<Item = Result<Transitions>>,
) -> Result<Transitions> {
    let mut all = Transitions::with_capacity(layout, capacity);
    for b in batches {
        all.append(&b?);
    }
    Ok(all)
}

/// Transitions streamed one [`Transitions`] per block: see
/// [`Dataset::transition_batches`](super::Dataset::transition_batches).
#[derive(Debug)]
pub struct TransitionBatches<B> {
    layout: Layout,
    blocks: B,
    carry: Option<Carry>,
}

impl<B> TransitionBatches<B> {
    pub(super) fn new(layout: Layout, blocks: B) -> Self {
        TransitionBatches { layout, blocks, carry: None }
    }
}

impl<B: Iterator<Item = Result<RowBlock>>> Iterator for TransitionBatches<B> {
    type Item = Result<Transitions>;

    fn next(&mut self) -> Option<Self::Item> {
        let block = match self.blocks.next()? {
            Ok(b) => b,
            Err(e) => return Some(Err(e)),
        };
        let (sd, ad) = (self.layout.state_dim(), self.layout.action_dim());
        let mut t = Transitions::with_capacity(self.layout.clone(), block.len());
        for_each_transition(&mut self.carry, &block, sd, ad, |s, a, next, episode, step| {
            t.states.push_f64_row(s);
            t.actions.push_f64_row(a);
            t.next_states.push_f64_row(next);
            t.episode.push(episode);
            t.step.push(step);
        });
        Some(Ok(t))
    }
}

/// Episodes streamed one at a time: see [`Dataset::episodes`](super::Dataset::episodes).
#[derive(Debug)]
pub struct Episodes<B> {
    dims: (usize, usize, usize),
    blocks: B,
    current: Option<Episode>,
    ready: VecDeque<Episode>,
    done: bool,
}

impl<B> Episodes<B> {
    pub(super) fn new(layout: Layout, blocks: B) -> Self {
        let dims = (layout.state_dim(), layout.action_dim(), layout.command_dim());
        Episodes { dims, blocks, current: None, ready: VecDeque::new(), done: false }
    }
}

impl<B: Iterator<Item = Result<RowBlock>>> Iterator for Episodes<B> {
    type Item = Result<Episode>;

    fn next(&mut self) -> Option<Self::Item> {
        let (sd, ad, cd) = self.dims;
        loop {
            if let Some(e) = self.ready.pop_front() {
                return Some(Ok(e));
            }
            if self.done {
                return None;
            }
            match self.blocks.next() {
                None => {
                    self.done = true;
                    self.ready.extend(self.current.take());
                }
                Some(Err(e)) => {
                    self.done = true;
                    self.current = None;
                    return Some(Err(e));
                }
                Some(Ok(b)) => {
                    for i in 0..b.len() {
                        if self.current.as_ref().is_none_or(|c| c.id != b.episode[i]) {
                            self.ready.extend(self.current.take());
                            self.current = Some(Episode {
                                id: b.episode[i],
                                states: Vec::new(),
                                actions: Vec::new(),
                                commands: Vec::new(),
                            });
                        }
                        let e = self.current.as_mut().expect("set above");
                        e.states.extend_from_slice(&b.states[i * sd..(i + 1) * sd]);
                        if b.has_action[i] {
                            e.actions.extend_from_slice(&b.actions[i * ad..(i + 1) * ad]);
                            e.commands.extend_from_slice(&b.commands[i * cd..(i + 1) * cd]);
                        }
                    }
                }
            }
        }
    }
}
