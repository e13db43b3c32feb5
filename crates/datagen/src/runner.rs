//! The runner: episodes in parallel with rayon, written shard by shard, resumable.

use crate::validate::Fields;
use crate::{EpisodeStats, Routine};
use causarm_dataset::{DatasetMeta, DatasetWriter, Episode, ShardInfo, ShardPlan, ShardWriter};
use causarm_layout::atomic::write_atomic;
use causarm_layout::seed::{SeedStream, derive_seed};
use causarm_sim::{Scene, SimError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fs;
use std::path::{Path, PathBuf};

/// How much data to make.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Episodes to run (unstable ones are dropped, so fewer may be written).
    pub episodes: u64,
    /// Episodes per Parquet shard.
    pub episodes_per_shard: u64,
    /// The run seed; episode i uses [`episode_seed`]`(seed, i)`.
    pub seed: u64,
}

impl RunConfig {
    /// Checks every field; the error names the first bad one (`run.episodes`, ...).
    pub fn validate(&self) -> Result<(), DatagenError> {
        let f = Fields::new("run");
        f.at_least_one("episodes", self.episodes)?;
        f.at_least_one("episodes_per_shard", self.episodes_per_shard)
    }
}

/// Errors of a data-generation run.
#[derive(Debug, thiserror::Error)]
pub enum DatagenError {
    /// A routine or run config field is out of range; nothing was run.
    #[error("invalid config: {field}: {reason}")]
    Config {
        /// The field, as `routine.field` (e.g. `magnet_play.manoeuvre_steps`, `run.episodes`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An episode could not go on (the simulation went unstable, or the policy gave up); it is
    /// dropped and counted, never written.
    #[error("episode {episode}: {reason}")]
    Episode {
        /// The episode's index in the run.
        episode: u64,
        /// Why it ended.
        reason: String,
    },
    /// The scene could not be built.
    #[error("cannot build the scene: {0}")]
    Scene(#[from] SimError),
    /// The dataset could not be written.
    #[error(transparent)]
    Dataset(#[from] causarm_dataset::DatasetError),
    /// A summary file could not be written or read.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// Every episode of a shard was unstable: something is wrong with the scene, not with luck.
    #[error("all {0} episodes of shard {1} were unstable; the scene or routine is broken")]
    AllUnstable(u64, u64),
}

/// What a run made, written as `summary.json` beside the data.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Episodes run.
    pub episodes: u64,
    /// Episodes written.
    pub episodes_written: u64,
    /// Episodes dropped because the simulation went unstable.
    pub episodes_dropped: u64,
    /// Recorded transitions (steps) written.
    pub steps: u64,
    /// Counts of the routine.
    pub stats: EpisodeStats,
    /// Share of pick attempts that held the cube.
    pub pick_success_rate: Option<f64>,
    /// Share of written episodes whose placement succeeded (pick-and-place).
    pub place_success_rate: Option<f64>,
}

/// One shard's share of the summary (kept on disk so a resumed run still sums everything).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct ShardSummary {
    episodes: u64,
    episodes_written: u64,
    episodes_dropped: u64,
    steps: u64,
    stats: EpisodeStats,
}

/// The seed of episode `index` of a run: [`derive_seed`] of the episode stream (SplitMix64 of the
/// pair), so neighbouring episodes get unrelated streams and no thread count or order changes them.
pub fn episode_seed(run_seed: u64, index: u64) -> u64 {
    derive_seed(run_seed, SeedStream::Episode, index)
}

/// Scenes kept for reuse across rayon tasks: building one compiles its MJCF (milliseconds), while
/// a reset is microseconds and restores the full state, so a reused scene gives the same bytes.
#[derive(Debug)]
pub struct ScenePool {
    config: causarm_sim::SceneConfig,
    idle: std::sync::Mutex<Vec<Scene>>,
}

impl ScenePool {
    /// An empty pool for scenes of `config`, checked by building the first one now.
    pub fn new(config: causarm_sim::SceneConfig) -> Result<Self, SimError> {
        let first = Scene::new(config.clone())?;
        Ok(ScenePool { config, idle: std::sync::Mutex::new(vec![first]) })
    }

    /// Runs `f` with a scene from the pool (built if none is idle), then returns it to the pool.
    pub fn with<R>(&self, f: impl FnOnce(&mut Scene) -> R) -> R {
        let taken = self.idle.lock().expect("pool lock").pop();
        let mut scene =
            taken.unwrap_or_else(|| Scene::new(self.config.clone()).expect("the config built a scene before"));
        let r = f(&mut scene);
        self.idle.lock().expect("pool lock").push(scene);
        r
    }
}

/// One recorded episode with its counts.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// The data (Algorithm 4.1: s(0), then a(t) and s(t+1) for each step).
    pub episode: Episode,
    /// The routine's counts.
    pub stats: EpisodeStats,
}

/// Runs episode `index` of a run with `seed` on `scene`. An unstable simulation, or a policy that
/// gives up ([`Policy::failure`](crate::Policy::failure)), is a [`DatagenError::Episode`].
pub fn run_episode(routine: &dyn Routine, scene: &mut Scene, index: u64, seed: u64) -> Result<Recorded, DatagenError> {
    replay_episode(routine, scene, index, seed, &mut |_, _, _| true)
}

/// Runs episode `index` of a run with `seed` as [`run_episode`] does, calling `visit(t, scene,
/// action)` just before step `t` is simulated, with the scene in the state `s(t)` was observed
/// in and the action the policy chose: a caller can [`Scene::snapshot`] there and re-simulate the
/// step (an intervention) from the very state the data recorded. `visit` returning `false` ends
/// the replay before that step (the recorded episode is then cut short). The steps are the same,
/// bit for bit, as those [`run_episode`] and [`generate`] record.
pub fn replay_episode(
    routine: &dyn Routine,
    scene: &mut Scene,
    index: u64,
    seed: u64,
    visit: &mut dyn FnMut(usize, &Scene, &crate::Action) -> bool,
) -> Result<Recorded, DatagenError> {
    let failed = |reason: String| DatagenError::Episode { episode: index, reason };
    let sim = |e: SimError| failed(e.to_string());
    let layout = routine.layout();
    let episode_seed = episode_seed(seed, index);
    let mut obs = scene.reset(episode_seed).map_err(sim)?;
    // The policy's stream is separate from the scene's, so changing one never shifts the other.
    let mut policy = routine.policy(ChaCha8Rng::seed_from_u64(episode_seed ^ 0x05EE_D0FA_11CE));
    let mut states = obs.state(&layout).map_err(sim)?;
    let mut actions = Vec::new();
    let mut commands = Vec::new();
    let has_magnet = layout.action_group(causarm_layout::groups::MAGNET).is_some();
    for t in 0..routine.max_steps() {
        let Some(action) = policy.act(scene, &obs) else { break };
        if !visit(t, scene, &action) {
            break;
        }
        let out = scene.step(&action.command()).map_err(sim)?;
        actions.extend_from_slice(&out.achieved);
        if has_magnet {
            actions.push(out.magnet_switch);
        }
        commands.extend_from_slice(&out.commanded);
        states.extend(out.observation.state(&layout).map_err(sim)?);
        policy.observe_step(&out.observation);
        obs = out.observation;
    }
    if let Some(reason) = policy.failure() {
        return Err(failed(format!("the {} policy gave up: {reason}", routine.name())));
    }
    let stats = policy.stats();
    Ok(Recorded { episode: Episode { id: index, states, actions, commands }, stats })
}

/// Generates a run into `dir`: the shards not yet complete are made ([`generate_shard`], episodes
/// in parallel on the current rayon pool), then listed in the manifest ([`merge_shards`]);
/// `progress` is called with the number of episodes finished. Returns the summary of the whole
/// run, also written to `dir/summary.json`. The routine and run configs are validated first: a bad
/// field is a [`DatagenError::Config`] before anything is built or written.
///
/// The same run made shard by shard, by [`generate_shard`] in separate processes or on separate
/// machines, then [`merge_shards`], gives the same bytes.
pub fn generate(
    routine: &dyn Routine,
    dir: &Path,
    run: &RunConfig,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Summary, DatagenError> {
    let plan = Plan::new(routine, run)?;
    // Fails early, on this thread, if the scene cannot be built.
    let pool = ScenePool::new(routine.scene_config())?;
    let pending: Vec<u64> = (0..plan.shards.num_shards()).filter(|&s| !plan.is_done(dir, s)).collect();
    let done: u64 = (0..plan.shards.num_shards())
        .filter(|s| !pending.contains(s))
        .map(|s| plan.shards.episodes(s).count() as u64)
        .sum();
    progress(done);
    let finished = std::sync::atomic::AtomicU64::new(done);
    let tick = || progress(finished.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
    for shard in pending {
        plan.write_shard(routine, &pool, dir, shard, &tick)?;
    }
    plan.merge(routine, dir)
}

/// How many shards [`generate`] cuts this run into (`ceil(episodes / episodes_per_shard)`).
pub fn shard_count(run: &RunConfig) -> Result<u64, DatagenError> {
    run.validate()?;
    Ok(ShardPlan::new(run.episodes, run.episodes_per_shard)?.num_shards())
}

/// Makes shard `shard` of the run alone (for a scheduler that runs shards as separate jobs): its
/// episodes in parallel on the current rayon pool, the Parquet file written atomically, then its
/// record `dir/stats/shard-NNNNN.json` (counts, size and SHA-256), which marks it done. A shard
/// already done is left as it is. Shards of one run may be made at the same time in one
/// directory; [`merge_shards`] lists them in the manifest once all are done.
pub fn generate_shard(
    routine: &dyn Routine,
    dir: &Path,
    run: &RunConfig,
    shard: u64,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<(), DatagenError> {
    let plan = Plan::new(routine, run)?;
    if shard >= plan.shards.num_shards() {
        return Err(DatagenError::Config {
            field: "shard".into(),
            reason: format!("{shard} is past the run's {} shards", plan.shards.num_shards()),
        });
    }
    if plan.is_done(dir, shard) {
        return Ok(());
    }
    let pool = ScenePool::new(routine.scene_config())?;
    let finished = std::sync::atomic::AtomicU64::new(0);
    let tick = || progress(finished.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
    plan.write_shard(routine, &pool, dir, shard, &tick)
}

/// Lists every shard of the run in `dir/manifest.json`, after checking each against its record
/// (size and SHA-256), and writes `dir/summary.json`. A shard not yet made, or changed since, is
/// an error naming it, and nothing is written.
pub fn merge_shards(routine: &dyn Routine, dir: &Path, run: &RunConfig) -> Result<Summary, DatagenError> {
    Plan::new(routine, run)?.merge(routine, dir)
}

/// A run's metadata and shard plan, from validated configs.
struct Plan {
    meta: DatasetMeta,
    shards: ShardPlan,
}

impl Plan {
    fn new(routine: &dyn Routine, run: &RunConfig) -> Result<Self, DatagenError> {
        run.validate()?;
        routine.validate()?;
        let scene_config = routine.scene_config();
        let meta = DatasetMeta {
            experiment: routine.experiment().into(),
            robot: scene_config.robot.name().into(),
            routine: routine.name().into(),
            seed: run.seed,
            config: format!(
                "{{\"run\":{},\"routine\":{}}}",
                serde_json::to_string(run).expect("serialises"),
                routine.config_json()
            ),
            ..DatasetMeta::new(routine.layout())
        };
        Ok(Plan { meta, shards: ShardPlan::new(run.episodes, run.episodes_per_shard)? })
    }

    fn record_path(dir: &Path, shard: u64) -> PathBuf {
        dir.join("stats").join(format!("shard-{shard:05}.json"))
    }

    /// The shard's record, if it has one that parses.
    fn record(dir: &Path, shard: u64) -> Result<Option<ShardRecord>, DatagenError> {
        let path = Self::record_path(dir, shard);
        let text = match fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io(&path, e)),
        };
        serde_json::from_str(&text).map(Some).map_err(|e| DatagenError::Io {
            path: path.clone(),
            reason: format!("not a shard record ({e}); delete it to make the shard again"),
        })
    }

    /// Whether the shard's record exists and its file has the recorded size (the hash is checked
    /// by the merge).
    fn is_done(&self, dir: &Path, shard: u64) -> bool {
        match Self::record(dir, shard) {
            Ok(Some(r)) => fs::metadata(dir.join(&r.shard.file)).is_ok_and(|m| m.len() == r.shard.bytes),
            _ => false,
        }
    }

    fn write_shard(
        &self,
        routine: &dyn Routine,
        pool: &ScenePool,
        dir: &Path,
        shard: u64,
        tick: &(dyn Fn() + Sync),
    ) -> Result<(), DatagenError> {
        let range = self.shards.episodes(shard);
        let seed = self.meta.seed;
        let results: Vec<Result<Recorded, DatagenError>> = range
            .clone()
            .into_par_iter()
            .map(|index| {
                let r = pool.with(|scene| run_episode(routine, scene, index, seed));
                tick();
                r
            })
            .collect();
        let mut summary = ShardSummary { episodes: range.end - range.start, ..ShardSummary::default() };
        let mut written = Vec::new();
        for (index, r) in range.clone().zip(results) {
            match r {
                Ok(rec) => {
                    summary.episodes_written += 1;
                    summary.steps += (rec.episode.states.len() / routine.layout().state_dim()).saturating_sub(1) as u64;
                    summary.stats += rec.stats;
                    written.push(rec.episode);
                }
                Err(e) => {
                    tracing::warn!(episode = index, error = %e, "episode dropped");
                    summary.episodes_dropped += 1;
                }
            }
        }
        if written.is_empty() {
            return Err(DatagenError::AllUnstable(summary.episodes, shard));
        }
        fs::create_dir_all(dir.join("stats")).map_err(|e| io(dir, e))?;
        let mut w = ShardWriter::create(dir, shard, range, &self.meta)?;
        for e in &written {
            w.push(e)?;
        }
        // The file goes first, its record (counts, size, hash) last: a shard without its record
        // is made again, never the reverse.
        let info = w.finish()?;
        write_json(&Self::record_path(dir, shard), &ShardRecord { summary, shard: info })?;
        tracing::debug!(shard, episodes = written.len(), "shard written");
        Ok(())
    }

    fn merge(&self, routine: &dyn Routine, dir: &Path) -> Result<Summary, DatagenError> {
        let mut records = Vec::new();
        for shard in 0..self.shards.num_shards() {
            let record = Self::record(dir, shard)?.ok_or_else(|| DatagenError::Io {
                path: Self::record_path(dir, shard),
                reason: format!("shard {shard} has not been made (no record); make it before the merge"),
            })?;
            record.shard.verify(dir)?;
            records.push(record);
        }
        let mut writer = DatasetWriter::open(dir, self.meta.clone(), self.shards)?;
        let mut total = ShardSummary::default();
        for ShardRecord { summary: s, shard } in records {
            if !writer.manifest().shards.contains(&shard) {
                writer.commit(shard)?;
            }
            total.episodes += s.episodes;
            total.episodes_written += s.episodes_written;
            total.episodes_dropped += s.episodes_dropped;
            total.steps += s.steps;
            total.stats += s.stats;
        }
        let st = total.stats;
        let summary = Summary {
            episodes: total.episodes,
            episodes_written: total.episodes_written,
            episodes_dropped: total.episodes_dropped,
            steps: total.steps,
            stats: st,
            pick_success_rate: (st.pick_attempts > 0).then(|| st.pick_successes as f64 / st.pick_attempts as f64),
            place_success_rate: (st.place_attempts > 0 || routine.name() == "pick_and_place")
                .then(|| st.place_successes as f64 / total.episodes_written.max(1) as f64),
        };
        write_json(&dir.join("summary.json"), &summary)?;
        Ok(summary)
    }
}

/// A shard's record: its share of the summary and its manifest entry.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ShardRecord {
    #[serde(flatten)]
    summary: ShardSummary,
    shard: ShardInfo,
}

fn io(path: &Path, e: std::io::Error) -> DatagenError {
    DatagenError::Io { path: path.to_owned(), reason: e.to_string() }
}

/// Writes JSON atomically ([`write_atomic`]: temporary file, fsync, rename, fsync of the
/// directory), so neither a reader nor a crash ever leaves half a file.
fn write_json(path: &Path, value: &impl Serialize) -> Result<(), DatagenError> {
    let text = serde_json::to_string_pretty(value).expect("serialises");
    write_atomic(path, text).map_err(|e| DatagenError::Io { path: e.path, reason: e.source.to_string() })
}

#[cfg(test)]
mod tests {
    use super::episode_seed;

    /// The seeds all data derives from: the formula datagen shipped with before the shared
    /// `derive_seed`, written out again, must give the same values.
    #[test]
    fn episode_seeds_are_the_shipped_formula() {
        fn shipped(run_seed: u64, index: u64) -> u64 {
            let mut z = run_seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0xD1B5_4A32_D192_ED03);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        for (seed, index) in [(0, 0), (0, 1), (1, 0), (7, 3), (u64::MAX, u64::MAX), (0x4D45_4E54_414C, 4999)] {
            assert_eq!(episode_seed(seed, index), shipped(seed, index), "seed {seed}, episode {index}");
        }
    }
}
