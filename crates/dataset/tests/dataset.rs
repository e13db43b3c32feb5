//! Write/read round trips, resumption, determinism, the checks on bad files, views and folds.

mod common;

use arrow_array::{ArrayRef, Float32Array, Float64Array, UInt32Array};
use causarm_dataset::*;
use causarm_layout::Layout;
use common::*;
use std::collections::BTreeSet;
use std::sync::Arc;

/// Writes episodes `0..n` with `per_shard` episodes per shard; returns the dataset.
fn write_all(dir: &std::path::Path, layout: &Layout, n: u64, per_shard: u64) -> Dataset {
    let eps = episodes(layout, 0..n);
    let mut w = DatasetWriter::open(dir, meta(layout.clone()), ShardPlan::new(n, per_shard).unwrap()).unwrap();
    for shard in w.pending_shards() {
        let r = w.plan().episodes(shard);
        w.write_shard(shard, &eps[r.start as usize..r.end as usize]).unwrap();
    }
    w.into_dataset().unwrap()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn round_trip_is_bit_exact_with_metadata_and_layout() {
    let tmp = temp_dir("roundtrip");
    let layout = Layout::experiment_2();
    let ds = write_all(tmp.path(), &layout, 7, 3);
    assert_eq!(ds.meta(), &meta(layout.clone()));
    assert_eq!(ds.layout(), &layout);
    assert_eq!(ds.shards().len(), 3);
    assert!(ds.is_complete());
    let expected = episodes(&layout, 0..7);
    assert_eq!(ds.num_episodes(), 7);
    assert_eq!(ds.num_rows(), expected.iter().map(|e| e.rows(23) as u64).sum::<u64>());
    let back: Vec<Episode> = ds.episodes().collect::<Result<_>>().unwrap();
    assert_eq!(back.len(), expected.len());
    for (b, e) in back.iter().zip(&expected) {
        assert_eq!(b.id, e.id);
        assert_eq!(bits(&b.states), bits(&e.states), "episode {}", e.id);
        assert_eq!(bits(&b.actions), bits(&e.actions));
        assert_eq!(bits(&b.commands), bits(&e.commands));
    }
    // Each shard carries the full self-description on its own.
    let r = ShardReader::open(ds.shard_path(&ds.shards()[1])).unwrap();
    assert_eq!(r.meta(), ds.meta());
    assert_eq!(r.layout(), &layout);
    assert_eq!(r.num_rows(), ds.shards()[1].rows);
    ds.verify().unwrap();
}

#[test]
fn same_input_gives_identical_bytes() {
    let layout = Layout::experiment_3();
    let (a, b) = (temp_dir("det-a"), temp_dir("det-b"));
    write_all(a.path(), &layout, 5, 2);
    write_all(b.path(), &layout, 5, 2);
    let (fa, fb) = (dir_bytes(a.path()), dir_bytes(b.path()));
    assert_eq!(
        fa.iter().map(|f| &f.0).collect::<Vec<_>>(),
        ["manifest.json", "shard-00000.parquet", "shard-00001.parquet", "shard-00002.parquet"]
    );
    assert_eq!(fa, fb);

    // Also when a shard spans several batches and row groups (> 8 x 8192 rows).
    let long = episode(&layout, 0, 70_000);
    let write_long = |dir: &std::path::Path| {
        let mut w = DatasetWriter::open(dir, meta(layout.clone()), ShardPlan::new(1, 1).unwrap()).unwrap();
        w.write_shard(0, [&long]).unwrap();
    };
    let (c, d) = (temp_dir("det-c"), temp_dir("det-d"));
    write_long(c.path());
    write_long(d.path());
    assert_eq!(dir_bytes(c.path()), dir_bytes(d.path()));
}

#[test]
fn killed_run_resumes_to_the_same_bytes() {
    let layout = Layout::experiment_1();
    let eps = episodes(&layout, 0..10);
    let plan = ShardPlan::new(10, 2).unwrap();
    let full = temp_dir("resume-full");
    write_all(full.path(), &layout, 10, 2);

    let run = temp_dir("resume-killed");
    {
        let mut w = DatasetWriter::open(run.path(), meta(layout.clone()), plan).unwrap();
        for shard in 0..2 {
            w.write_shard(shard, &eps[shard as usize * 2..shard as usize * 2 + 2]).unwrap();
        }
        // Killed after shard 2's rename but before the manifest listed it ...
        let mut s = w.shard_writer(2).unwrap();
        s.push(&eps[4]).unwrap();
        s.push(&eps[5]).unwrap();
        s.finish().unwrap();
        // ... and in the middle of shard 3 and of a manifest update, which go through the shared
        // atomic-write helper's temporary names.
        let tmp_of = |name: &str| causarm_layout::atomic::tmp_path(&run.path().join(name));
        assert_eq!(tmp_of("shard-00003.parquet"), run.path().join(format!("shard-00003.parquet{TMP_SUFFIX}")));
        assert_eq!(tmp_of(MANIFEST_FILE), run.path().join(format!("{MANIFEST_FILE}{TMP_SUFFIX}")));
        std::fs::write(tmp_of("shard-00003.parquet"), b"PAR1 half a shard").unwrap();
        std::fs::write(tmp_of(MANIFEST_FILE), b"{\"format\":").unwrap();
        std::fs::write(run.path().join("notes.tmp"), b"not ours").unwrap();
    }
    let w = DatasetWriter::open(run.path(), meta(layout.clone()), plan).unwrap();
    assert!(!run.path().join("shard-00003.parquet.tmp").exists(), "stale .tmp removed on open");
    assert!(!run.path().join("manifest.json.tmp").exists());
    assert!(run.path().join("notes.tmp").exists(), "other files are left alone");
    std::fs::remove_file(run.path().join("notes.tmp")).unwrap();
    assert!(w.is_complete(1) && !w.is_complete(2));
    assert_eq!(w.pending_shards(), [2, 3, 4]);
    // A reader meanwhile sees only the complete shards.
    let partial = Dataset::open(run.path()).unwrap();
    assert!(!partial.is_complete());
    assert_eq!(partial.num_episodes(), 4);
    let mut w = w;
    for shard in w.pending_shards() {
        let r = w.plan().episodes(shard);
        w.write_shard(shard, &eps[r.start as usize..r.end as usize]).unwrap();
    }
    assert_eq!(dir_bytes(run.path()), dir_bytes(full.path()));

    // Reopening a finished run has nothing to do; another run's metadata is refused.
    let w = DatasetWriter::open(run.path(), meta(layout.clone()), plan).unwrap();
    assert!(w.pending_shards().is_empty());
    let other = DatasetMeta { seed: 43, ..meta(layout.clone()) };
    let err = DatasetWriter::open(run.path(), other, plan).unwrap_err();
    assert!(err.to_string().contains("other metadata"), "{err}");
    let err = DatasetWriter::open(run.path(), meta(layout), ShardPlan::new(10, 5).unwrap()).unwrap_err();
    assert!(err.to_string().contains("plan"), "{err}");
}

#[test]
fn an_unfinished_shard_writer_leaves_no_file() {
    let tmp = temp_dir("drop");
    let layout = Layout::experiment_1();
    let w = DatasetWriter::open(tmp.path(), meta(layout.clone()), ShardPlan::new(2, 1).unwrap()).unwrap();
    let mut s = w.shard_writer(0).unwrap();
    s.push(&episode(&layout, 0, 4)).unwrap();
    assert!(tmp.path().join("shard-00000.parquet.tmp").exists());
    drop(s);
    assert_eq!(dir_bytes(tmp.path()).len(), 0);
}

#[test]
fn writer_rejects_bad_episodes_naming_the_fault() {
    let tmp = temp_dir("badinput");
    let layout = Layout::experiment_2();
    let w = DatasetWriter::open(tmp.path(), meta(layout.clone()), ShardPlan::new(4, 2).unwrap()).unwrap();
    let mut s = w.shard_writer(1).unwrap();
    let e = episode(&layout, 2, 6);
    let err = s.push(&episode(&layout, 0, 6)).unwrap_err();
    assert!(err.to_string().contains("outside the shard's range 2..4"), "{err}");
    let err = s.push_episode(2, &e.states[..e.states.len() - 1], &e.actions, &e.commands).unwrap_err();
    assert!(err.to_string().contains("not a positive multiple of state_dim 23"), "{err}");
    let err = s.push_episode(2, &e.states, &e.actions[8..], &e.commands).unwrap_err();
    assert!(err.to_string().contains("expected (rows - 1) x action_dim = 5 x 8"), "{err}");
    let mut nan = e.clone();
    nan.states[3 * 23 + 9] = f64::NAN; // theta_0 at step 3
    let err = s.push(&nan).unwrap_err();
    assert!(matches!(err, DatasetError::NonFinite { .. }));
    assert!(err.to_string().contains("column `theta_0`, row 3 (episode 2, step 3): value NaN is not finite"), "{err}");
    s.push(&e).unwrap();
    let err = s.push(&e).unwrap_err();
    assert!(err.to_string().contains("increasing id order"), "{err}");
    let info = s.finish().unwrap();
    assert_eq!((info.episodes, info.rows, info.transitions()), (1, 6, 5));
}

#[test]
fn truncated_and_corrupt_files_are_rejected() {
    let tmp = temp_dir("truncated");
    let layout = Layout::experiment_2();
    let ds = write_all(tmp.path(), &layout, 4, 2);
    let path = ds.shard_path(&ds.shards()[0]);
    let bytes = std::fs::read(&path).unwrap();

    std::fs::write(&path, &bytes[..bytes.len() - 100]).unwrap();
    let err = ShardReader::open(&path).unwrap_err();
    assert!(matches!(err, DatasetError::Corrupt { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("shard-00000.parquet") && msg.contains("truncated or corrupt"), "{msg}");
    let err = Dataset::open(tmp.path()).unwrap_err();
    assert!(matches!(err, DatasetError::ShardChanged { what: "size", .. }), "{err}");

    // Same size, damaged content: the manifest's hash catches it, on opening and in `verify`
    // (tests/verify.rs has the details).
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 2] ^= 0xff;
    std::fs::write(&path, &flipped).unwrap();
    let err = Dataset::open(tmp.path()).unwrap_err();
    assert!(err.to_string().contains("SHA-256"), "{err}");
    let err = Dataset::open_unverified(tmp.path()).unwrap().verify().unwrap_err();
    assert!(err.to_string().contains("SHA-256"), "{err}");

    // Not Parquet at all.
    std::fs::write(&path, b"hello").unwrap();
    let err = ShardReader::open(&path).unwrap_err();
    assert!(err.to_string().contains("truncated or corrupt"), "{err}");
}

/// Writes a hand-made shard from `columns` and returns the error reading it fully.
fn read_error(tag: &str, layout: &Layout, columns: Vec<(String, ArrayRef)>) -> DatasetError {
    let tmp = temp_dir(tag);
    let path = tmp.path().join("bad.parquet");
    write_raw(&path, &meta(layout.clone()), columns);
    let mut r = match ShardReader::open(&path) {
        Ok(r) => r,
        Err(e) => return e,
    };
    r.try_for_each(|b| b.map(|_| ())).unwrap_err()
}

fn replace(columns: &mut [(String, ArrayRef)], name: &str, f: impl FnOnce(&ArrayRef) -> ArrayRef) {
    let c = columns.iter_mut().find(|c| c.0 == name).unwrap();
    c.1 = f(&c.1);
}

fn f64s(a: &ArrayRef) -> Vec<Option<f64>> {
    a.as_any().downcast_ref::<Float64Array>().unwrap().iter().collect()
}

#[test]
fn a_hand_written_valid_file_reads() {
    let layout = Layout::experiment_1();
    let eps = episodes(&layout, 0..3);
    let tmp = temp_dir("handmade");
    let path = tmp.path().join("ok.parquet");
    write_raw(&path, &meta(layout.clone()), raw_columns(&layout, &eps));
    let back: Vec<Episode> = ShardReader::open(&path).unwrap().episodes().collect::<Result<_>>().unwrap();
    assert_eq!(back, eps);
}

#[test]
fn wrong_schemas_are_rejected_naming_the_column() {
    let layout = Layout::experiment_2();
    let eps = episodes(&layout, 0..2);

    let mut cols = raw_columns(&layout, &eps);
    cols.retain(|c| c.0 != "ef_x");
    let err = read_error("missing", &layout, cols);
    assert!(matches!(err, DatasetError::MissingColumn { .. }));
    assert!(err.to_string().contains("column `ef_x` is missing"), "{err}");

    let mut cols = raw_columns(&layout, &eps);
    replace(&mut cols, "theta_0", |a| {
        Arc::new(f64s(a).into_iter().map(|v| v.map(|v| v as f32)).collect::<Float32Array>())
    });
    let err = read_error("wrongtype", &layout, cols);
    assert!(err.to_string().contains("column `theta_0` has type Float32, expected Float64"), "{err}");
    assert_eq!(err.column(), Some("theta_0"));

    let mut cols = raw_columns(&layout, &eps);
    replace(&mut cols, "step", |a| Arc::new(Float64Array::from(vec![0.0; a.len()])));
    let err = read_error("steptype", &layout, cols);
    assert!(err.to_string().contains("column `step` has type Float64, expected UInt32"), "{err}");

    // No causarm metadata: a Parquet file, but not one of ours.
    let tmp = temp_dir("nometa");
    let path = tmp.path().join("plain.parquet");
    let cols = raw_columns(&layout, &eps);
    let schema = Arc::new(arrow_schema::Schema::new(
        cols.iter().map(|(n, a)| arrow_schema::Field::new(n, a.data_type().clone(), true)).collect::<Vec<_>>(),
    ));
    let batch = arrow_array::RecordBatch::try_new(schema.clone(), cols.into_iter().map(|c| c.1).collect()).unwrap();
    let mut w = parquet::arrow::ArrowWriter::try_new(std::fs::File::create(&path).unwrap(), schema, None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
    let err = ShardReader::open(&path).unwrap_err();
    assert!(err.to_string().contains("metadata key `causarm.layout` is missing"), "{err}");
}

#[test]
fn bad_values_and_sequences_are_rejected_naming_column_and_row() {
    let layout = Layout::experiment_2();
    let eps = episodes(&layout, 0..3); // rows 5, 12, 8
    assert_eq!(eps.iter().map(|e| e.rows(23)).collect::<Vec<_>>(), [5, 12, 8]);

    let mut cols = raw_columns(&layout, &eps);
    replace(&mut cols, "obj_x", |a| {
        let mut v = f64s(a);
        v[7] = Some(f64::NAN);
        Arc::new(Float64Array::from(v))
    });
    let err = read_error("nan", &layout, cols);
    assert!(err.to_string().contains("column `obj_x`, row 7 (episode 1, step 2): value NaN is not finite"), "{err}");
    assert_eq!((err.column(), err.row()), (Some("obj_x"), Some(7)));

    let mut cols = raw_columns(&layout, &eps);
    replace(&mut cols, "ef_z", |a| {
        let mut v = f64s(a);
        v[20] = Some(f64::NEG_INFINITY);
        Arc::new(Float64Array::from(v))
    });
    let err = read_error("inf", &layout, cols);
    assert!(err.to_string().contains("column `ef_z`, row 20 (episode 2, step 3): value -inf is not finite"), "{err}");

    let mut cols = raw_columns(&layout, &eps);
    replace(&mut cols, "step", |a| {
        let mut v: Vec<u32> = a.as_any().downcast_ref::<UInt32Array>().unwrap().values().to_vec();
        v[9] = 5; // episode 1 goes 0, 1, 2, 3, 5
        Arc::new(UInt32Array::from(v))
    });
    let err = read_error("step", &layout, cols);
    assert!(err.to_string().contains("column `step`, row 9 (episode 1): step is 5, expected 4"), "{err}");

    let mut cols = raw_columns(&layout, &eps);
    for name in layout.action_columns().into_iter().chain(layout.command_columns()) {
        replace(&mut cols, name, |a| {
            let mut v = f64s(a);
            v[2] = None;
            Arc::new(Float64Array::from(v))
        });
    }
    let err = read_error("nullaction", &layout, cols);
    assert!(matches!(err, DatasetError::NullAction { .. }));
    assert!(
        err.to_string()
            .contains("column `a_0`, row 2 (episode 0, step 2): null action on a row that is not the episode's last"),
        "{err}"
    );

    let mut cols = raw_columns(&layout, &eps);
    replace(&mut cols, "a_mgt", |a| {
        let mut v = f64s(a);
        v[3] = None;
        Arc::new(Float64Array::from(v))
    });
    let err = read_error("partialnull", &layout, cols);
    assert!(
        err.to_string().contains("column `a_mgt`, row 3 (episode 0, step 3): is null where `a_0` is not null"),
        "{err}"
    );

    let mut cols = raw_columns(&layout, &eps);
    for name in layout.action_columns().into_iter().chain(layout.command_columns()) {
        replace(&mut cols, name, |a| {
            let mut v = f64s(a);
            v[16] = Some(0.5); // episode 1's last row
            Arc::new(Float64Array::from(v))
        });
    }
    let err = read_error("lastaction", &layout, cols);
    assert!(err.to_string().contains("row 16 (episode 1, step 11): the episode's last row has an action"), "{err}");

    let cols = raw_columns(&layout, &[eps[1].clone(), eps[0].clone()]); // episodes out of order
    let err = read_error("order", &layout, cols);
    assert!(err.to_string().contains("episode 0 follows episode 1"), "{err}");
}

#[test]
fn transitions_follow_episodes_and_never_cross_them() {
    let tmp = temp_dir("transitions");
    let layout = Layout::experiment_2();
    let ds = write_all(tmp.path(), &layout, 9, 4);
    let t = ds.transitions().unwrap();
    assert_eq!(t.len() as u64, ds.num_transitions());
    assert_eq!(t.len() as u64, ds.num_rows() - 9);
    for i in 0..t.len() - 1 {
        if t.episode[i + 1] == t.episode[i] {
            assert_eq!(t.step[i + 1], t.step[i] + 1);
            assert_eq!(t.states.row(i + 1), t.next_states.row(i), "row {i}");
        } else {
            assert_eq!(t.step[i + 1], 0, "a new episode starts at step 0");
        }
    }
    // Each transition's s(t+1) is the episode's stored state t+1, and a(t) its action t.
    let eps = episodes(&layout, 0..9);
    for i in 0..t.len() {
        let e = &eps[t.episode[i] as usize];
        let s = t.step[i] as usize;
        let next: Vec<f32> = e.states[(s + 1) * 23..(s + 2) * 23].iter().map(|&v| v as f32).collect();
        assert_eq!(t.next_states.row(i), next.as_slice());
        let a: Vec<f32> = e.actions[s * 8..(s + 1) * 8].iter().map(|&v| v as f32).collect();
        assert_eq!(t.actions.row(i), a.as_slice());
    }
    // Group slicing through the layout's ranges.
    let joints = t.next_state_group("joints").unwrap();
    assert_eq!((joints.rows(), joints.cols()), (t.len(), 7));
    assert_eq!(joints.row(3), &t.next_states.row(3)[9..16]);
    assert_eq!(t.action_group("magnet").unwrap().row(0), &t.actions.row(0)[7..8]);
    let missing = t.state_group("efector_position").unwrap_err().to_string();
    assert!(missing.contains("efector_position") && missing.contains("effector_position"), "{missing}");

    // Trajectories: T + 1 states and T actions per episode.
    let trajs = ds.trajectories().unwrap();
    assert_eq!(trajs.len(), 9);
    for (tr, e) in trajs.iter().zip(&eps) {
        assert_eq!(tr.states.rows(), e.rows(23));
        assert_eq!(tr.actions.rows(), e.rows(23) - 1);
    }
}

#[test]
fn streaming_matches_loading_and_spans_blocks() {
    let tmp = temp_dir("stream");
    let layout = Layout::experiment_1();
    // One long babbling episode (spans many 8192-row blocks) in shard 0, short ones after.
    let long = episode(&layout, 0, 20_000);
    let mut w = DatasetWriter::open(tmp.path(), meta(layout.clone()), ShardPlan::new(3, 1).unwrap()).unwrap();
    w.write_shard(0, [&long]).unwrap();
    w.write_shard(1, &[episode(&layout, 1, 3)]).unwrap();
    w.write_shard(2, &[episode(&layout, 2, 1)]).unwrap(); // a single state: no transition
    let ds = w.into_dataset().unwrap();
    let all = ds.transitions().unwrap();
    assert_eq!(all.len(), 19_999 + 2);
    let mut streamed = Transitions::empty(layout.clone());
    let mut batches = 0;
    for b in ds.transition_batches() {
        let b = b.unwrap();
        assert!(b.len() <= 8192);
        streamed.append(&b);
        batches += 1;
    }
    assert!(batches >= 3);
    assert_eq!(streamed, all);
    // Across the block boundary at row 8192.
    assert_eq!(all.next_states.row(8191), all.states.row(8192));
    let blocks: Vec<RowBlock> = ds.blocks().collect::<Result<_>>().unwrap();
    assert_eq!(blocks[1].first_row, 8192);
    let eps: Vec<Episode> = ds.episodes().collect::<Result<_>>().unwrap();
    assert_eq!(eps.len(), 3);
    assert_eq!(bits(&eps[0].states), bits(&long.states));
    assert_eq!((eps[2].rows(11), eps[2].actions.len()), (1, 0));
}

#[test]
fn statistics_are_streaming_welford_with_a_floor() {
    let tmp = temp_dir("stats");
    let layout = Layout::experiment_1();
    let mut eps = episodes(&layout, 0..4);
    for e in &mut eps {
        for row in e.states.chunks_mut(11) {
            row[7] = 0.04; // the gripper never moves
            for v in row.iter_mut() {
                *v = v.clamp(-5.0, 5.0); // keep the naive reference well conditioned
            }
        }
    }
    let mut w = DatasetWriter::open(tmp.path(), meta(layout.clone()), ShardPlan::new(4, 3).unwrap()).unwrap();
    w.write_shard(0, &eps[..3]).unwrap();
    w.write_shard(1, &eps[3..]).unwrap();
    let ds = w.into_dataset().unwrap();
    let stats = ds.stats(DEFAULT_STD_FLOOR).unwrap();
    // Reference: two-pass over s(t) of every transition.
    let mut rows: Vec<&[f64]> = Vec::new();
    for e in &eps {
        let n = e.rows(11);
        rows.extend(e.states.chunks(11).take(n - 1));
    }
    assert_eq!(stats.state.count, rows.len() as u64);
    assert_eq!(stats.state.columns[0], "theta_0");
    for c in 0..11 {
        let mean = rows.iter().map(|r| r[c]).sum::<f64>() / rows.len() as f64;
        let var = rows.iter().map(|r| (r[c] - mean).powi(2)).sum::<f64>() / rows.len() as f64;
        assert!((stats.state.mean[c] - mean).abs() < 1e-12, "column {c}");
        assert!((stats.state.std[c] - var.sqrt().max(DEFAULT_STD_FLOOR)).abs() < 1e-12, "column {c}");
    }
    assert_eq!(stats.state.std[7], DEFAULT_STD_FLOOR);
    assert!((stats.state.mean[7] - 0.04).abs() < 1e-15);
    assert_eq!(stats.delta.std[7], DEFAULT_STD_FLOOR);
    // Normalising then denormalising gives the value back.
    let mut x = vec![0.3f32; 11];
    stats.state.normalise(&mut x);
    stats.state.denormalise(&mut x);
    assert!(x.iter().all(|v| (v - 0.3).abs() < 1e-5));
}

#[test]
fn episode_folds_are_disjoint_covering_and_deterministic() {
    let tmp = temp_dir("folds");
    let layout = Layout::experiment_1();
    let ds = write_all(tmp.path(), &layout, 11, 4);
    let t = ds.transitions().unwrap();
    let folds = t.episode_folds(5, 7).unwrap();
    assert_eq!(folds.len(), 5);
    assert_eq!(folds, t.episode_folds(5, 7).unwrap(), "same seed, same folds");
    assert_ne!(folds, t.episode_folds(5, 8).unwrap(), "another seed, another split");
    let mut tested = BTreeSet::new();
    for f in &folds {
        let test_eps: BTreeSet<u64> = f.test.iter().map(|&i| t.episode[i]).collect();
        let train_eps: BTreeSet<u64> = f.train.iter().map(|&i| t.episode[i]).collect();
        assert!(test_eps.is_disjoint(&train_eps), "no episode in both");
        assert_eq!(f.train.len() + f.test.len(), t.len());
        assert!((2..=3).contains(&test_eps.len()), "11 episodes over 5 folds: 2 or 3 each");
        for &i in &f.test {
            assert!(tested.insert(i), "each transition tested once");
        }
        let sub = t.select(&f.test);
        assert_eq!(sub.len(), f.test.len());
    }
    assert_eq!(tested.len(), t.len());

    let ef = episode_folds(&[5, 3, 3, 9, 1], 2, 1).unwrap();
    let all: BTreeSet<u64> = ef.iter().flat_map(|f| f.test.clone()).collect();
    assert_eq!(all, BTreeSet::from([1, 3, 5, 9]));
    assert!(episode_folds(&[1, 2], 3, 0).is_err());
    assert!(episode_folds(&[1, 2], 1, 0).is_err());
}

#[test]
fn block_folds_split_one_long_episode_into_contiguous_blocks() {
    let tmp = temp_dir("blocks");
    let layout = Layout::experiment_1();
    let mut w = DatasetWriter::open(tmp.path(), meta(layout.clone()), ShardPlan::new(1, 1).unwrap()).unwrap();
    w.write_shard(0, [&episode(&layout, 0, 1001)]).unwrap();
    let t = w.into_dataset().unwrap().transitions().unwrap();
    assert!(t.episode_folds(2, 0).is_err(), "one episode cannot be split by episode");
    let folds = t.block_folds(4, 10).unwrap();
    assert_eq!(folds, t.block_folds(4, 10).unwrap());
    let mut covered = Vec::new();
    for f in &folds {
        assert!(f.test.windows(2).all(|w| w[1] == w[0] + 1), "contiguous");
        let (lo, hi) = (f.test[0], *f.test.last().unwrap());
        assert!(f.train.iter().all(|&i| i + 10 < lo || i > hi + 10), "gap of 10 around the test block");
        covered.extend_from_slice(&f.test);
    }
    assert_eq!(covered, (0..1000).collect::<Vec<_>>(), "blocks in order cover everything once");
    assert_eq!(folds[0].train.len(), 1000 - 250 - 10);
    assert_eq!(folds[1].train.len(), 1000 - 250 - 20);
    let f = block_folds(10, 2, 0).unwrap();
    assert_eq!((f[0].test.clone(), f[0].train.clone()), ((0..5).collect(), (5..10).collect()));
}

#[test]
fn plain_parquet_reader_sees_names_and_layout() {
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let tmp = temp_dir("plain");
    let layout = Layout::experiment_2();
    let ds = write_all(tmp.path(), &layout, 3, 3);
    let file = std::fs::File::open(ds.shard_path(&ds.shards()[0])).unwrap();
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
    let kv = builder.metadata().file_metadata().key_value_metadata().unwrap();
    let json = kv.iter().find(|k| k.key == "causarm.layout").unwrap().value.clone().unwrap();
    assert_eq!(Layout::from_json(&json).unwrap(), layout);
    let names: Vec<String> = builder.schema().fields().iter().map(|f| f.name().clone()).collect();
    let mut expected = vec!["episode".to_owned(), "step".to_owned()];
    expected.extend(
        layout
            .state_columns()
            .iter()
            .chain(&layout.action_columns())
            .chain(&layout.command_columns())
            .map(|s| s.to_string()),
    );
    assert_eq!(names, expected);
    let batch = builder.build().unwrap().next().unwrap().unwrap();
    let a = batch.column_by_name("a_mgt").unwrap();
    assert_eq!(a.null_count(), 3, "one null per episode, on its last row");
}

#[test]
fn writers_and_readers_can_move_to_worker_threads() {
    // The data generator builds shards on rayon workers.
    fn send<T: Send>() {}
    send::<ShardWriter>();
    send::<ShardReader>();
    send::<Dataset>();
    send::<DatasetError>();
}
