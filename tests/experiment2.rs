//! Experiment 2 end to end (smoke preset): files, FM against no-change, heat map shape and labels;
//! a recorded state restored exactly; DeepSHAP efficiency on the trained FM; bad inputs refused.

use causarm::config::ExperimentConfig;
use causarm::intervention::{
    Intervention, capture_steps, draw_interventions, interventional_map, resimulate, resimulate_all,
};
use causarm::{Experiment, ExperimentPlan, Preset, Stage, run};
use causarm_dataset::Dataset;
use causarm_models::{ForwardModel, default_device};
use tempfile::TempDir;

/// A new, empty directory under the system temp dir, named after `name`; removed on drop.
fn out(name: &str) -> TempDir {
    tempfile::Builder::new().prefix(&format!("causarm-e2-{name}-")).tempdir().unwrap()
}

#[test]
fn smoke_experiment_2_end_to_end() {
    let tmp = out("smoke");
    let root = tmp.path();
    let plan = ExperimentPlan::new(Experiment::Two, Preset::Smoke, 0, Stage::All, root).unwrap();
    let t = std::time::Instant::now();
    run(&plan, &causarm::no_progress).unwrap();
    eprintln!("smoke experiment 2: {:.1} s", t.elapsed().as_secs_f64());
    let d = &plan.dir;
    for f in [
        "report.md",
        "metrics.json",
        "models/fm.ckpt",
        "models/shap_deep.npy",
        "models/shap_deep.labels.json",
        "models/shap_kernel.npy",
        "figures/shap_heat_map.png",
        "figures/shap_heat_map.svg",
        "figures/shap_actions.svg",
        "figures/shap_dependence_thesis.png",
        "figures/shap_dependence_a_mgt.svg",
        "figures/kernel_actions.png",
        "figures/interventions.svg",
        "figures/interventions_actions.png",
        "figures/relations.png",
        "figures/relations.svg",
        "relations.json",
        "models/reduced_layout.json",
    ] {
        assert!(d.join(f).exists(), "{f} missing");
    }
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("metrics.json")).unwrap()).unwrap();
    let v = |k: &str| m["metrics"][k]["value"].as_f64().unwrap_or_else(|| panic!("{k} missing"));
    let data = Dataset::open(d.join("data")).unwrap().transitions().unwrap();
    for (group, _) in data.layout.state_groups() {
        let suffix = match group.unit.as_str() {
            "m" => "_m",
            "rad" => "_rad",
            _ => "",
        };
        let (fm, base) =
            (v(&format!("fm.{}.mae{suffix}", group.name)), v(&format!("baseline.no_change.{}.mae", group.name)));
        // Colour never changes: no-change is exact there, and the FM must be as close as makes no
        // odds. Every other head, the cube's rotation included (a released cube tumbles, which
        // s(t) cannot predict; see ForwardModel's docs), must beat predicting no change.
        if base == 0.0 {
            assert!(fm < 1e-3, "{}: FM {fm} on a constant head", group.name);
        } else {
            assert!(fm < base, "{}: FM {fm} does not beat no-change {base}", group.name);
        }
    }
    assert!(m["metrics"]["im.magnet.mae"]["thesis"].as_f64().is_some());
    assert!(m["checks"]["check.restore_exact.sim"]["holds"].as_bool().unwrap(), "a restored state drifted");
    assert_eq!(m["checks"]["check.colour_control_moves_nothing.sim"]["holds"], true);
    // a_mgt where the magnet switches: the smoke data have switches, and undoing one moves the cube.
    for method in ["deep", "kernel", "sim"] {
        let share = m["checks"][format!("check.amgt_oz_strong_on_switch.{method}")]["value"].as_f64().unwrap();
        assert!(share > 0.0 && share.is_finite(), "{method}: {share}");
    }
    assert!(v("shap.deep.efficiency_gap") < 1e-6);
    // The reduction drops at least the thesis's unrelated features, and its models are smaller.
    assert!(v("reduced.fm.params") < v("fm.params") && v("reduced.im.params") < v("im.params"));
    let reduced =
        causarm_layout::Layout::from_json(&std::fs::read_to_string(d.join("models/reduced_layout.json")).unwrap())
            .unwrap();
    assert!(reduced.group(causarm_layout::groups::OBJECT_COLOUR).is_none());
    assert!(!reduced.state_columns().contains(&"theta_6") && !reduced.action_columns().contains(&"a_6"));
    let relations: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("relations.json")).unwrap()).unwrap();
    assert_eq!(relations["edges"].as_array().unwrap().len(), 31 * 23);
    let edge = &relations["edges"][30 * 23 + 22];
    assert_eq!((edge["input"].as_str(), edge["output"].as_str()), (Some("a_mgt"), Some("mgt_next")));
    assert!(["none", "weak", "strong"].contains(&edge["sim"]["verdict"].as_str().unwrap()));
    // The heat map: 31 inputs x 23 outputs, labelled by column.
    let labels: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("models/shap_deep.labels.json")).unwrap()).unwrap();
    let (ni, no) = (labels["inputs"].as_array().unwrap().len(), labels["outputs"].as_array().unwrap().len());
    assert_eq!((ni, no), (31, 23));
    assert_eq!(labels["inputs"][30], "a_mgt");
    assert_eq!(labels["outputs"][0], "obj_x_next");
    let npy = std::fs::read(d.join("models/shap_deep.npy")).unwrap();
    let rows = labels["shape"][0].as_u64().unwrap() as usize;
    assert_eq!(npy.len() % 64, (rows * ni * no * 8) % 64);
    assert!(String::from_utf8_lossy(&npy[..128]).contains(&format!("'shape': ({rows}, {ni}, {no})")));
    let svg = std::fs::read_to_string(d.join("figures/shap_heat_map.svg")).unwrap();
    assert!(svg.contains("a_mgt") && svg.contains("obj_z_next") && svg.contains("mean |SHAP value|"));
    let report = std::fs::read_to_string(d.join("report.md")).unwrap();
    assert!(report.contains("FM object_position MAE") && report.contains("8.900e-3"), "{report}");
    // Every stage is saved: a rerun redoes nothing and writes the same report.
    let explain = std::fs::read(d.join("models/explain.json")).unwrap();
    run(&plan, &causarm::no_progress).unwrap();
    assert_eq!(std::fs::read(d.join("models/explain.json")).unwrap(), explain);
    assert_eq!(std::fs::read_to_string(d.join("report.md")).unwrap(), report);

    // DeepSHAP of the trained FM adds up to its predictions (efficiency), through the library.
    let fm = ForwardModel::load_for(d.join("models/fm.ckpt"), &data.layout, &default_device()).unwrap();
    let x = causarm::experiment2::inputs(&data, &[0, 5, 9]).unwrap();
    let bg = causarm::experiment2::background(&data, &(10..60).collect::<Vec<_>>(), 40, 1).unwrap();
    let phi = causarm::shap::deep_shap(&fm.export_dense_chain(), &x, &bg).unwrap();
    assert!(phi.efficiency_gap() < 1e-9, "{}", phi.efficiency_gap());

    // Bad input is a clear error: a background larger than the data, a row out of range, a
    // checkpoint of another layout.
    let err = format!("{:#}", causarm::experiment2::background(&data, &[0, 1, 2], 10, 0).unwrap_err());
    assert!(err.contains("background of 10 rows") && err.contains("only 3"), "{err}");
    let err = format!("{:#}", causarm::experiment2::inputs(&data, &[data.len()]).unwrap_err());
    assert!(err.contains("out of range"), "{err}");
    let other = causarm_layout::Layout::experiment_1();
    let err = format!("{}", ForwardModel::load_for(d.join("models/fm.ckpt"), &other, &default_device()).unwrap_err());
    assert!(err.to_lowercase().contains("layout"), "{err}");
    // A checkpoint of another layout in the run is refused by name, not retrained over.
    let e1 = ExperimentPlan::new(Experiment::One, Preset::Smoke, 0, Stage::All, &root.join("e1")).unwrap();
    run(&e1, &causarm::no_progress).unwrap();
    std::fs::remove_file(d.join("models/fm_cv.json")).unwrap();
    std::fs::copy(e1.dir.join("models/fm.ckpt"), d.join("models/fm.ckpt")).unwrap();
    let err = format!("{:#}", run(&plan, &causarm::no_progress).unwrap_err());
    assert!(err.contains("fm.ckpt") && err.contains("delete"), "{err}");
}

#[test]
fn a_recorded_state_restored_reproduces_the_recorded_next_state_bit_for_bit() {
    let tmp = out("restore");
    let root = tmp.path();
    let plan = ExperimentPlan::new(Experiment::Two, Preset::Smoke, 3, Stage::Datagen, root).unwrap();
    run(&plan, &causarm::no_progress).unwrap();
    let ExperimentConfig::Two(config) = &plan.config else { unreachable!() };
    let data = Dataset::open(plan.dir.join("data")).unwrap().transitions().unwrap();
    let rows: Vec<usize> = (0..data.len()).step_by(data.len() / 6).collect();
    let wanted: Vec<(u64, usize)> = rows.iter().map(|&i| (data.episode[i], data.step[i] as usize)).collect();
    let steps = capture_steps(&config.routine, config.seed, &wanted).unwrap();
    // Restored in a fresh scene, each step gives the recorded s(t+1) exactly; recolouring the
    // cube changes only the colour.
    let mut scene = causarm_sim::Scene::new(causarm_datagen::Routine::scene_config(&config.routine)).unwrap();
    let colour = data.layout.state_range(causarm_layout::groups::OBJECT_COLOUR).unwrap();
    for (&i, step) in rows.iter().zip(&steps) {
        let (base, changed) =
            resimulate(&mut scene, step, &data.layout, &[Intervention::Colour { shift: 0.5 }]).unwrap();
        let recorded = data.next_states.row(i);
        for (c, (b, r)) in base.iter().zip(recorded).enumerate() {
            assert_eq!((*b as f32).to_bits(), r.to_bits(), "row {i} column {c}: {b} vs {r}");
        }
        for c in 0..base.len() {
            assert_eq!(changed[0][c] == base[c], !colour.contains(&c), "column {c}");
        }
    }
    // a_6 locked: experiment 2's scene locks joint 6 (the thesis never used it), so shifting its
    // target by any amount re-simulates to the very same s(t+1) and the interventional map's a_6
    // row is exactly zero, while every other joint moves something. The same interventions on the
    // unlocked scene do turn joint 6: the zero comes from the lock, not from the interventions.
    assert_eq!(config.routine.scene.locked_joints, vec![6]);
    let train: Vec<usize> = (0..data.len()).collect();
    let (labels, mut lists) = draw_interventions(&data, &train, &steps, 7).unwrap();
    assert_eq!(labels[6], "a_6");
    for list in &mut lists {
        list[6] = Intervention::Joint { joint: 6, delta_rad: 0.5 };
    }
    let no = data.layout.state_dim();
    let resimulated = resimulate_all(&config.routine, &steps, &lists).unwrap();
    let map = interventional_map(&data.layout, &resimulated);
    assert!(map[6 * no..7 * no].iter().all(|v| *v == 0.0), "a_6 row: {:?}", &map[6 * no..7 * no]);
    assert!((0..6).all(|j| map[j * no..(j + 1) * no].iter().any(|v| *v > 0.0)), "a joint moved nothing");
    let mut free = config.routine.clone();
    free.scene.locked_joints.clear();
    let unlocked: Vec<_> = steps
        .iter()
        .map(|s| {
            let mut state = s.state.clone();
            state.config.locked_joints.clear();
            causarm::intervention::CapturedStep { state, ..s.clone() }
        })
        .collect();
    let map = interventional_map(&data.layout, &resimulate_all(&free, &unlocked, &lists).unwrap());
    let theta6 = data.layout.state_columns().iter().position(|c| *c == "theta_6").unwrap();
    assert!(map[6 * no + theta6] > 0.01, "joint 6 unlocked did not turn: {}", map[6 * no + theta6]);

    // A step past an episode's end is refused by name.
    let last = *data.step.iter().max().unwrap() as usize;
    let err = format!("{:#}", capture_steps(&config.routine, config.seed, &[(0, last + 10)]).unwrap_err());
    assert!(err.contains("no step"), "{err}");
}

#[test]
fn the_reduced_layout_round_trips_through_the_dataset_and_a_checkpoint() {
    use causarm::experiment2::reduce::{project, project_episode, reduced_layout};
    use causarm_dataset::{DatasetMeta, DatasetWriter};
    let tmp = out("reduced");
    let root = tmp.path();
    let plan = ExperimentPlan::new(Experiment::Two, Preset::Smoke, 5, Stage::Datagen, root).unwrap();
    run(&plan, &causarm::no_progress).unwrap();
    let ds = Dataset::open(plan.dir.join("data")).unwrap();
    let full = ds.layout().clone();
    let drop: Vec<String> = ["obj_r", "obj_g", "obj_b", "theta_6", "a_6", "cmd_6"].map(String::from).to_vec();
    let reduced = reduced_layout(&full, &drop).unwrap();
    assert!(reduced.group(causarm_layout::groups::OBJECT_COLOUR).is_none());
    assert_eq!((reduced.state_dim(), reduced.action_dim(), reduced.command_dim()), (19, 7, 6));
    let err = format!("{:#}", reduced_layout(&full, &["theta_9".to_string()]).unwrap_err());
    assert!(err.contains("theta_9"), "{err}");

    // The projected episodes written as a dataset of the reduced layout read back as the
    // projected transitions.
    let meta = DatasetMeta { layout: reduced.clone(), ..ds.meta().clone() };
    let mut writer = DatasetWriter::open(root.join("reduced"), meta, ds.plan()).unwrap();
    let episodes: Vec<_> = ds.episodes().map(|e| project_episode(&e.unwrap(), &full, &reduced).unwrap()).collect();
    for shard in 0..ds.plan().num_shards() {
        writer.write_shard(shard, episodes.iter().filter(|e| ds.plan().shard_of(e.id) == shard)).unwrap();
    }
    let back = Dataset::open(root.join("reduced")).unwrap();
    assert_eq!(back.layout(), &reduced);
    let data = ds.transitions().unwrap();
    let projected = project(&data, &reduced).unwrap();
    assert_eq!(back.transitions().unwrap(), projected);
    assert!(project(&projected, &full).is_err(), "projected onto columns it does not have");

    // A model of the reduced layout trains on it and its checkpoint carries it: loaded for the
    // reduced layout, refused for the full one.
    let few = projected.select(&(0..200).collect::<Vec<_>>());
    let train = causarm_models::TrainConfig { epochs: 1, ..Default::default() };
    let device = default_device();
    let (fm, _) = ForwardModel::train(&few, &causarm_models::FmConfig::default(), &train, &device, &|_, _| ()).unwrap();
    let ckpt = root.join("fm-reduced.ckpt");
    fm.save(&ckpt).unwrap();
    let again = ForwardModel::load_for(&ckpt, &reduced, &device).unwrap();
    assert_eq!(again.predict(&few.states, &few.actions).unwrap(), fm.predict(&few.states, &few.actions).unwrap());
    assert!(ForwardModel::load_for(&ckpt, &full, &device).is_err());
    assert!(fm.evaluate(&data.select(&[0, 1])).is_err(), "the full layout's data refused");
}
