//! Determinism, resumption, transition consistency and routine quality.

use causarm_datagen::{
    MagnetPlay, MotorBabbling, PickAndPlace, Routine, RunConfig, generate, generate_shard, merge_shards, run_episode,
    shard_count,
};
use causarm_dataset::Dataset;
use causarm_sim::Scene;
use std::fs;
use std::path::{Path, PathBuf};

/// A temporary folder (removed on drop) and a path `name` in it that does not exist yet.
fn tmp(name: &str) -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::Builder::new().prefix("causarm-datagen-").tempdir().unwrap();
    let dir = tmp.path().join(name);
    (tmp, dir)
}

fn shard_bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<_> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "parquet" || e == "json"))
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), fs::read(&p).unwrap()))
        .collect();
    files.sort();
    files
}

fn small_babbling() -> MotorBabbling {
    MotorBabbling { steps_per_episode: 40, ..MotorBabbling::default() }
}

#[test]
fn one_or_two_threads_give_identical_bytes() {
    let routine = MagnetPlay { steps_per_episode: 60, ..MagnetPlay::default() };
    let run = RunConfig { episodes: 4, episodes_per_shard: 2, seed: 5 };
    let mut outputs = Vec::new();
    for threads in [1, 2] {
        let (_tmp, dir) = tmp(&format!("threads{threads}"));
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| generate(&routine, &dir, &run, &|_| {})).unwrap();
        outputs.push(shard_bytes(&dir));
    }
    assert!(
        outputs[0].len() >= 3,
        "expected two shards and a manifest: {:?}",
        outputs[0].iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    assert_eq!(outputs[0], outputs[1]);
}

/// Every file under `dir`, by relative path.
fn all_bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<_> = shard_bytes(dir);
    files.extend(shard_bytes(&dir.join("stats")).into_iter().map(|(n, b)| (format!("stats/{n}"), b)));
    files.sort();
    files
}

#[test]
fn shards_made_apart_and_merged_are_the_bytes_of_one_run() {
    let routine = small_babbling();
    let run = RunConfig { episodes: 5, episodes_per_shard: 2, seed: 9 };
    let (_whole, whole) = tmp("whole");
    generate(&routine, &whole, &run, &|_| {}).unwrap();
    let (_apart, apart) = tmp("apart");
    assert_eq!(shard_count(&run).unwrap(), 3);
    let e = merge_shards(&routine, &apart, &run).unwrap_err().to_string();
    assert!(e.contains("shard 0 has not been made"), "{e}");
    for shard in [2, 0, 1] {
        generate_shard(&routine, &apart, &run, shard, &|_| {}).unwrap();
    }
    assert!(!apart.join("manifest.json").exists(), "a shard job must not touch the manifest");
    let e = generate_shard(&routine, &apart, &run, 3, &|_| {}).unwrap_err().to_string();
    assert!(e.contains("shard") && e.contains("3 shards"), "{e}");
    merge_shards(&routine, &apart, &run).unwrap();
    assert_eq!(all_bytes(&whole), all_bytes(&apart));

    // A shard changed after it was made is refused by the merge, which then writes nothing.
    let (_damaged, damaged) = tmp("damaged");
    for shard in 0..3 {
        generate_shard(&routine, &damaged, &run, shard, &|_| {}).unwrap();
    }
    let shard = damaged.join("shard-00001.parquet");
    let mut bytes = fs::read(&shard).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0xFF;
    fs::write(&shard, bytes).unwrap();
    let e = merge_shards(&routine, &damaged, &run).unwrap_err().to_string();
    assert!(e.contains("shard-00001.parquet") && e.contains("SHA-256"), "{e}");
    assert!(!damaged.join("manifest.json").exists() && !damaged.join("summary.json").exists());
}

#[test]
fn a_killed_run_resumes_to_the_same_bytes() {
    let routine = small_babbling();
    let run = RunConfig { episodes: 6, episodes_per_shard: 2, seed: 3 };
    let (_full, full) = tmp("full");
    generate(&routine, &full, &run, &|_| {}).unwrap();

    // "Kill" a run after its first shard: run a shorter plan's worth by hand, then leave debris.
    let (_resumed, resumed) = tmp("resumed");
    generate(&routine, &resumed, &run, &|_| {}).unwrap();
    let manifest = resumed.join("manifest.json");
    let mut m: serde_json::Value = serde_json::from_str(&fs::read_to_string(&manifest).unwrap()).unwrap();
    let last = m["shards"].as_array_mut().unwrap().pop().unwrap();
    fs::write(&manifest, serde_json::to_string_pretty(&m).unwrap()).unwrap();
    fs::remove_file(resumed.join(last["file"].as_str().unwrap())).unwrap();
    fs::write(resumed.join("shard-00002.parquet.tmp"), b"half a shard").unwrap();

    let seen = std::sync::Mutex::new(Vec::new());
    generate(&routine, &resumed, &run, &|n| seen.lock().unwrap().push(n)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(seen.lock().unwrap().first(), Some(&4), "resume did not skip the complete shards");
    assert!(!resumed.join("shard-00002.parquet.tmp").exists());
    let (a, b) = (shard_bytes(&full), shard_bytes(&resumed));
    assert_eq!(a.iter().map(|f| &f.0).collect::<Vec<_>>(), b.iter().map(|f| &f.0).collect::<Vec<_>>());
    for (x, y) in a.iter().zip(&b) {
        if x.0.ends_with(".parquet") {
            assert_eq!(x.1, y.1, "{} differs after resuming", x.0);
        }
    }
}

#[test]
fn rows_chain_into_transitions_and_actions_are_joint_changes() {
    let (_tmp, dir) = tmp("chain");
    let routine = small_babbling();
    let summary =
        generate(&routine, &dir, &RunConfig { episodes: 3, episodes_per_shard: 3, seed: 1 }, &|_| {}).unwrap();
    assert_eq!(summary.steps, 3 * 40);
    let layout = routine.layout();
    let (sd, ad) = (layout.state_dim(), layout.action_dim());
    let joints = layout.state_range("joints").unwrap();
    let ds = Dataset::open(&dir).unwrap();
    let mut episodes = 0;
    for ep in ds.episodes() {
        let ep = ep.unwrap();
        let rows = ep.states.len() / sd;
        assert_eq!(rows, 41);
        for t in 0..rows - 1 {
            for (k, j) in joints.clone().enumerate() {
                let change = ep.states[(t + 1) * sd + j] - ep.states[t * sd + j];
                assert_eq!(ep.actions[t * ad + k], change, "episode {} step {t} joint {k}", ep.id);
            }
        }
        episodes += 1;
    }
    assert_eq!(episodes, 3);
    // The transitions view pairs row t with row t + 1 of the same episode only.
    let tr = ds.transitions().unwrap();
    assert_eq!(tr.len(), 120);
}

#[test]
fn magnet_play_picks_reliably_and_the_cube_moves_with_the_magnet() {
    let routine = MagnetPlay { steps_per_episode: 250, ..MagnetPlay::default() };
    let layout = routine.layout();
    let sd = layout.state_dim();
    let (mgt, obj, ef) = (
        layout.state_range("magnet").unwrap().start,
        layout.state_range("object_position").unwrap(),
        layout.state_range("effector_position").unwrap(),
    );
    let mut scene = Scene::new(routine.scene_config()).unwrap();
    let (mut attempts, mut successes, mut checked) = (0, 0, 0);
    for i in 0..4 {
        let rec = run_episode(&routine, &mut scene, i, 11).unwrap();
        attempts += rec.stats.pick_attempts;
        successes += rec.stats.pick_successes;
        let s = &rec.episode.states;
        let rows = s.len() / sd;
        // While the magnet holds the cube (mgt = 1 on two consecutive rows with the cube lifted),
        // the cube's displacement equals the effector's within the weld's compliance.
        for t in 0..rows - 1 {
            let lifted = s[t * sd + obj.start + 2] > 0.06 && s[(t + 1) * sd + obj.start + 2] > 0.06;
            if s[t * sd + mgt] == 1.0 && s[(t + 1) * sd + mgt] == 1.0 && lifted {
                let d = |r: &std::ops::Range<usize>, k: usize| s[(t + 1) * sd + r.start + k] - s[t * sd + r.start + k];
                let (dc, de) = ([d(&obj, 0), d(&obj, 1), d(&obj, 2)], [d(&ef, 0), d(&ef, 1), d(&ef, 2)]);
                let moved = (de[0].powi(2) + de[1].powi(2) + de[2].powi(2)).sqrt();
                let gap = ((dc[0] - de[0]).powi(2) + (dc[1] - de[1]).powi(2) + (dc[2] - de[2]).powi(2)).sqrt();
                // Rotation of the magnet moves the hanging cube a little more than the face.
                assert!(gap < 0.01 + 0.3 * moved, "episode {i} step {t}: cube moved {dc:?}, effector {de:?}");
                checked += 1;
            }
        }
    }
    assert!(checked > 50, "too few held steps checked: {checked}");
    let rate = successes as f64 / attempts as f64;
    assert!(attempts >= 8 && rate >= 0.9, "{successes}/{attempts} picks held");
}

#[test]
fn pick_and_place_places_the_cube_within_two_centimetres() {
    let routine = PickAndPlace::default();
    let mut scene = Scene::new(routine.scene_config()).unwrap();
    let n = 20;
    let mut placed = 0;
    for i in 0..n {
        let rec = run_episode(&routine, &mut scene, i, 2).unwrap();
        placed += rec.stats.place_successes;
        let steps = rec.episode.actions.len() / routine.layout().action_dim();
        assert!(steps <= routine.max_steps, "episode {i}: {steps} steps");
    }
    assert!(placed as f64 >= 0.95 * n as f64, "{placed}/{n} placements within 2 cm");
}
