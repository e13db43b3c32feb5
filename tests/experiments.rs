//! End to end across crates: each experiment's smoke preset makes a readable, self-describing
//! dataset in its run directory, and a rerun resumes instead of redoing or clobbering it.

use causarm::{Experiment, ExperimentPlan, Preset, Stage, run};
use causarm_dataset::Dataset;
use tempfile::TempDir;

/// A new, empty directory under the system temp dir, named after `name`; removed on drop.
fn out(name: &str) -> TempDir {
    tempfile::Builder::new().prefix(&format!("causarm-e2e-{name}-")).tempdir().unwrap()
}

#[test]
fn smoke_datagen_of_each_experiment_writes_a_checked_dataset() {
    let tmp = out("smoke");
    let root = tmp.path();
    for n in Experiment::ALL {
        let plan = ExperimentPlan::new(n, Preset::Smoke, 4, Stage::Datagen, root).unwrap();
        let summary = run(&plan, &causarm::no_progress).unwrap().data;
        assert!(summary.steps > 0, "{n}: no steps");
        assert!(plan.dir.join("config.toml").exists());
        let ds = Dataset::open(plan.dir.join("data")).unwrap();
        assert!(ds.is_complete());
        assert_eq!(ds.meta().experiment, format!("experiment_{}", n.number()));
        assert_eq!(ds.meta().seed, 4);
        assert_eq!(ds.num_transitions(), summary.steps);
        ds.verify().unwrap();
        // A second run finds everything done and changes nothing.
        let again = run(&plan, &causarm::no_progress).unwrap();
        assert_eq!(again.data, summary);
        assert!(again.headline.is_empty(), "a data-only run has no report to quote");
    }
}

#[test]
fn a_run_directory_with_another_config_is_refused() {
    let tmp = out("clash");
    let root = tmp.path();
    let plan = ExperimentPlan::new(Experiment::One, Preset::Smoke, 0, Stage::Datagen, root).unwrap();
    std::fs::create_dir_all(&plan.dir).unwrap();
    std::fs::write(plan.dir.join("config.toml"), "experiment = 1\nseed = 99\n").unwrap();
    let err = run(&plan, &causarm::no_progress).unwrap_err();
    assert!(format!("{err:#}").contains("another config"), "{err:#}");
    assert!(!plan.dir.join("data").exists(), "nothing may be written next to a foreign config");
    assert!("experiment-4".parse::<Experiment>().is_err());
}

#[test]
fn smoke_experiment_1_writes_report_metrics_and_figure_and_its_fm_beats_no_change() {
    let tmp = out("exp1");
    let root = tmp.path();
    let plan = ExperimentPlan::new(Experiment::One, Preset::Smoke, 0, Stage::All, root).unwrap();
    let outcome = run(&plan, &causarm::no_progress).unwrap();
    // Every file of the run is one its job graph declares, and every declared one is there.
    assert_eq!(causarm::graph(&plan.config).unwrap().audit(&plan.dir), Vec::<String>::new());
    for f in [
        "report.md",
        "metrics.json",
        "figures/mental_simulation.png",
        "figures/mental_simulation.svg",
        "models/fm.ckpt",
    ] {
        assert!(plan.dir.join(f).exists(), "{f} missing");
    }
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(plan.dir.join("metrics.json")).unwrap()).unwrap();
    let v = |k: &str| m["metrics"][k]["value"].as_f64().unwrap_or_else(|| panic!("{k} missing"));
    // The figures are pinned bit for bit (seed 0, smoke preset): a refactor must not move them. A
    // change that is meant to move them (another model, another data distribution) updates
    // `tests/data/experiment1-smoke-seed0-metrics.json` and says by how much in its note.
    let pinned: serde_json::Value =
        serde_json::from_str(include_str!("data/experiment1-smoke-seed0-metrics.json")).unwrap();
    let pinned = pinned.as_object().unwrap();
    let ours = m["metrics"].as_object().unwrap();
    let keys =
        |m: &serde_json::Map<String, serde_json::Value>| m.keys().cloned().collect::<std::collections::BTreeSet<_>>();
    assert_eq!(keys(ours), keys(pinned), "metric keys changed");
    if !kernels_of_the_pin() {
        eprintln!(
            "smoke_experiment_1_writes_report_metrics_and_figure_and_its_fm_beats_no_change: SKIPPED the bit-for-bit comparison with the pinned figures (recorded \
             on x86-64; this is {}, whose Burn kernels may round otherwise)",
            std::env::consts::ARCH
        );
    }
    for (key, want) in pinned.iter().filter(|_| kernels_of_the_pin()) {
        for field in ["value", "std"] {
            let (a, b) = (ours[key][field].as_f64(), want[field].as_f64());
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "{key}.{field}: {a:?}, pinned {b:?}");
        }
    }
    for head in ["effector_position", "joints"] {
        let fm = v(&format!("fm.{head}.mae_{}", if head == "joints" { "rad" } else { "m" }));
        let base = v(&format!("baseline.no_change.{head}.mae"));
        assert!(fm < base, "{head}: FM {fm} does not beat no-change {base}");
    }
    assert!(m["metrics"]["mental.effector_position.e10"]["value"].as_f64().is_some());
    // The closing lines quote the report's own figures: the FM's and the IMs' test errors.
    let quoted: Vec<&causarm::report::Row> = outcome.headline.iter().flat_map(|h| &h.figures).collect();
    for key in ["fm.effector_position.mae_m", "fm.joints.mae_rad", "im.monolithic_adam.mae_rad"] {
        let row = quoted.iter().find(|r| r.key == key).unwrap_or_else(|| panic!("{key} is not in the headline"));
        assert_eq!((row.ours, row.thesis), (v(key), m["metrics"][key]["thesis"].as_f64()), "{key}");
    }
    let report = std::fs::read_to_string(plan.dir.join("report.md")).unwrap();
    assert!(report.contains("FM effector position MAE") && report.contains("2.000e-3"), "{report}");
    // Seeing ef(t+1) narrows down a(t): the floors are ordered, and below the spread of a(t).
    let (state_only, with_effector) =
        (v("im.floor.given_state.mae_rad"), v("im.floor.given_state_and_effector.mae_rad"));
    assert!(0.0 < with_effector && with_effector < state_only, "{with_effector} vs {state_only}");
    assert!(state_only < v("baseline.no_change.joints.mae"));
    // The stages are saved: a rerun redoes nothing and rewrites the same report.
    let fm_cv = std::fs::read(plan.dir.join("models/fm_cv.json")).unwrap();
    run(&plan, &causarm::no_progress).unwrap();
    assert_eq!(std::fs::read(plan.dir.join("models/fm_cv.json")).unwrap(), fm_cv);
    assert_eq!(std::fs::read_to_string(plan.dir.join("report.md")).unwrap(), report);
    // An interrupted stage resumes job by job: with the stage's result gone and one job's model
    // lost, a rerun trains only that one again and finds the same figures.
    let models = plan.dir.join("models");
    let json = |f: &str| serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(models.join(f)).unwrap());
    let before = json("im_cv.json").unwrap();
    let kept = models.join("jobs/im-monolithic_adam-fold0.ckpt");
    let kept_bytes = std::fs::read(&kept).unwrap();
    std::fs::remove_file(models.join("im_cv.json")).unwrap();
    std::fs::remove_file(models.join("jobs/im-base-fold2.ckpt")).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(20));
    let kept_time = std::fs::metadata(&kept).unwrap().modified().unwrap();
    run(&plan, &causarm::no_progress).unwrap();
    let after = json("im_cv.json").unwrap();
    for key in ["monolithic_adam", "monolithic_adamw", "pre_network", "assembly"] {
        assert_eq!(before[key], after[key], "{key} changed on resume");
    }
    assert_eq!(std::fs::metadata(&kept).unwrap().modified().unwrap(), kept_time, "a finished job was redone");
    assert_eq!(std::fs::read(&kept).unwrap(), kept_bytes);
    assert!(models.join("jobs/im-base-fold2.ckpt").exists());
}

#[test]
fn a_config_file_runs_in_a_directory_named_after_it_and_bad_ones_are_refused() {
    let tmp = out("config");
    let root = tmp.path();
    let preset = ExperimentPlan::new(Experiment::Two, Preset::Smoke, 7, Stage::Datagen, root).unwrap();
    let file = root.join("tiny.toml");
    let mut config = preset.config.clone();
    config.datagen_mut().episodes = 1;
    std::fs::write(&file, toml::to_string_pretty(&config).unwrap()).unwrap();
    let plan = ExperimentPlan::from_config_file(Experiment::Two, &file, Stage::Datagen, root).unwrap();
    assert_eq!(plan.config, config);
    assert_eq!(plan.dir, root.join("experiment-2").join("tiny"));
    let summary = run(&plan, &causarm::no_progress).unwrap().data;
    assert_eq!(summary.episodes_written, 1);

    let refused = |text: &str, expect: &str| {
        std::fs::write(&file, text).unwrap();
        let err = format!(
            "{:#}",
            ExperimentPlan::from_config_file(Experiment::Two, &file, Stage::Datagen, root).unwrap_err()
        );
        assert!(err.contains("tiny.toml") && err.contains(expect), "{expect}: {err}");
    };
    let good = toml::to_string_pretty(&config).unwrap();
    refused(&good.replace("experiment = 2", "experiment = 3"), "experiment 3");
    refused(&good.replace("episodes = 1\n", "episodes = 0\n"), "at least 1");
    refused(&format!("bogus = 1\n{good}"), "unknown field");
    refused("experiment = [", "not a valid experiment config");
    assert!(
        ExperimentPlan::from_config_file(Experiment::Two, &root.join("missing.toml"), Stage::Datagen, root).is_err()
    );
}

/// Whether this CPU rounds as the one the pinned figures were recorded on (x86-64 with AVX-512):
/// any x86-64, since the models' dense kernel rounds alike with and without AVX-512 (fused
/// multiply-adds in one order); on another architecture Burn's kernels may round otherwise.
fn kernels_of_the_pin() -> bool {
    cfg!(target_arch = "x86_64")
}
