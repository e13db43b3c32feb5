//! Configs that never panic: thousands of randomised and edge-case edits of each experiment's
//! config (the README invites users to edit them) are each either refused with an error that names
//! the field at fault, or accepted and then run, shrunk to smoke size, without a panic or a hang.

use causarm::{Experiment, ExperimentConfig, ExperimentPlan, Preset, Stage, no_progress, run};
use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::panic::AssertUnwindSafe;
use std::time::Duration;

/// Configs tried per experiment (three experiments: 10,200 in all).
const PER_EXPERIMENT: usize = 3400;
/// Accepted configs run end to end (shrunk) per experiment; the rest are only validated.
const RUNS_PER_EXPERIMENT: usize = 10;

/// Every leaf of a TOML tree with its dotted path (array elements as `key.0`).
fn leaves(v: &toml::Value, path: &str, out: &mut Vec<String>) {
    match v {
        toml::Value::Table(t) => {
            for (k, child) in t {
                let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                leaves(child, &p, out);
            }
        }
        toml::Value::Array(a) if !a.is_empty() => {
            out.push(path.to_owned());
            for (i, child) in a.iter().enumerate() {
                leaves(child, &format!("{path}.{i}"), out);
            }
        }
        _ => out.push(path.to_owned()),
    }
}

fn get_mut<'a>(v: &'a mut toml::Value, path: &str) -> Option<&'a mut toml::Value> {
    let mut cur = v;
    for part in path.split('.') {
        cur = match cur {
            toml::Value::Table(t) => t.get_mut(part)?,
            toml::Value::Array(a) => a.get_mut(part.parse::<usize>().ok()?)?,
            _ => return None,
        };
    }
    Some(cur)
}

/// An edge value for a leaf that holds `old`.
fn edge(old: &toml::Value, rng: &mut ChaCha8Rng) -> toml::Value {
    use toml::Value::*;
    let ints = [0i64, 1, -1, 2, 3, 7, 1_000_000_000_000, i64::MAX, i64::MIN];
    let floats = [0.0, -0.0, -1.0, 0.5, 1.0, 1.5, 2.0, 1e300, 1e-300, f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
    let strings = ["", "bogus", "tanh", "relu", "adam", "adamw", "cosine", "constant", "quick", "thesis"];
    match (old, rng.random_range(0..10)) {
        // Now and then a value of another type.
        (_, 0) => [Integer(-3), Float(f64::NAN), Boolean(true), String("x".into()), Array(vec![])]
            .choose(rng)
            .unwrap()
            .clone(),
        (Integer(i), 1) => Integer(i.saturating_mul(rng.random_range(-3..50))),
        (Integer(_), _) => Integer(*ints.choose(rng).unwrap()),
        (Float(f), 1) => Float(f * rng.random_range(-3.0..50.0)),
        (Float(_), _) => Float(*floats.choose(rng).unwrap()),
        (Boolean(b), _) => Boolean(!b),
        (String(_), _) => String((*strings.choose(rng).unwrap()).into()),
        (Array(a), 1) => Array(a.iter().rev().cloned().collect()),
        (Array(a), 2) => Array(a.iter().chain(a).cloned().collect()),
        (Array(_), _) => Array(vec![]),
        (other, _) => other.clone(),
    }
}

/// One to three edits of `base`; returns the edited tree and the keys it touched.
fn mutate(base: &toml::Value, rng: &mut ChaCha8Rng) -> (toml::Value, Vec<String>) {
    let mut v = base.clone();
    let mut touched = Vec::new();
    for _ in 0..rng.random_range(1..=3) {
        let mut paths = Vec::new();
        leaves(&v, "", &mut paths);
        let Some(path) = paths.choose(rng).cloned() else { break };
        let (parent, key) = path.rsplit_once('.').map_or(("", path.as_str()), |(p, k)| (p, k));
        match rng.random_range(0..12) {
            0 => {
                // Remove the key (a missing field, or a default).
                if let Some(toml::Value::Table(t)) =
                    if parent.is_empty() { Some(&mut v) } else { get_mut(&mut v, parent) }
                {
                    t.remove(key);
                }
            }
            1 => {
                if let Some(toml::Value::Table(t)) =
                    if parent.is_empty() { Some(&mut v) } else { get_mut(&mut v, parent) }
                {
                    t.insert("unexpected_key".into(), toml::Value::Integer(1));
                }
                touched.push("unexpected_key".into());
                continue;
            }
            _ => {
                let leaf = get_mut(&mut v, &path).expect("a listed leaf");
                *leaf = edge(leaf, rng);
            }
        }
        touched.push(path);
    }
    (v, touched)
}

/// Whether a refusal names a field it was given: the last key of one of the edited paths (an
/// array element counts as its array's key), or the table holding it (serde reports a wrong value
/// inside a tagged table, such as `schedule = { kind = "cosine", ... }`, at the table, and a rule
/// across a table's fields, such as cubes that cannot fit the table, names the table).
fn names_a_field(message: &str, touched: &[String]) -> bool {
    touched.iter().any(|path| {
        let keys: Vec<&str> = path.split('.').filter(|seg| seg.parse::<usize>().is_err()).collect();
        let last = keys.last().copied().unwrap_or(path);
        let parent = keys.len().checked_sub(2).map(|i| keys[i]);
        message.contains(last) || parent.is_some_and(|p| message.contains(p))
    })
}

/// The config shrunk to a size that runs in well under a second per stage.
fn shrink(config: &mut toml::Value) {
    let cap = |v: &mut toml::Value, path: &str, max: i64| {
        if let Some(toml::Value::Integer(i)) = get_mut(v, path) {
            *i = (*i).min(max);
        }
    };
    cap(config, "datagen.episodes", 2);
    cap(config, "datagen.episodes_per_shard", 2);
    cap(config, "routine.steps_per_episode", 30);
    cap(config, "models.mental_trajectories", 3);
    cap(config, "models.mental_horizon", 3);
    for t in ["fm_train", "im_adam_train", "im_adamw_train", "base_train", "pre_train"] {
        cap(config, &format!("models.{t}.epochs"), 1);
    }
}

/// Runs `f` on a thread of its own; a panic or more than `limit` fails the test with `what`.
fn bounded<T: Send + 'static>(what: String, limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(std::panic::catch_unwind(AssertUnwindSafe(f)));
    });
    match rx.recv_timeout(limit) {
        Ok(Ok(v)) => v,
        Ok(Err(_)) => panic!("panicked on {what}"),
        Err(_) => panic!("no answer within {limit:?} (a hang?) on {what}"),
    }
}

#[test]
fn edited_configs_are_refused_by_field_or_run_never_panic_or_hang() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("runs");
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let (mut tried, mut refused, mut ran) = (0usize, 0usize, 0usize);
    for n in Experiment::ALL {
        let base: toml::Value = toml::from_str(&ExperimentConfig::new(n, Preset::Smoke, 0).unwrap().to_toml()).unwrap();
        let mut runs = 0;
        for i in 0..PER_EXPERIMENT {
            let (edited, touched) = mutate(&base, &mut rng);
            let text = toml::to_string(&edited).expect("an edited tree prints");
            tried += 1;
            let parse_text = text.clone();
            let parsed = std::panic::catch_unwind(move || ExperimentConfig::from_toml(n, &parse_text))
                .unwrap_or_else(|_| panic!("from_toml panicked on\n{text}"));
            match parsed {
                Err(e) => {
                    refused += 1;
                    let msg = format!("{e:#}");
                    assert!(names_a_field(&msg, &touched), "refusal names no field: {msg}\nedits {touched:?}\n{text}");
                }
                Ok(_) if runs < RUNS_PER_EXPERIMENT => {
                    runs += 1;
                    ran += 1;
                    let mut small = edited.clone();
                    shrink(&mut small);
                    let small_text = toml::to_string(&small).unwrap();
                    let file = out.join(format!("e{}-{i}.toml", n.number()));
                    std::fs::create_dir_all(&out).unwrap();
                    std::fs::write(&file, &small_text).unwrap();
                    let out2 = out.clone();
                    let result = bounded(format!("{n}:\n{small_text}"), Duration::from_secs(120), move || {
                        let plan = ExperimentPlan::from_config_file(n, &file, Stage::All, &out2)?;
                        run(&plan, &no_progress).map(|_| ())
                    });
                    // A shrunk config may still fail at run time (e.g. too little data for the
                    // folds): then with an error, never a panic.
                    if let Err(e) = result {
                        let msg = format!("{e:#}");
                        assert!(!msg.is_empty());
                    }
                }
                Ok(_) => {}
            }
        }
    }
    eprintln!("{tried} configs: {refused} refused by field, {} accepted, {ran} of those run", tried - refused);
    assert!(tried >= 10_000, "{tried} configs");
    assert!(
        refused > tried / 10 && refused < tried,
        "{refused} of {tried} refused: the edits are too tame or too wild"
    );
    assert!(ran >= 3, "only {ran} accepted configs ran");
}
