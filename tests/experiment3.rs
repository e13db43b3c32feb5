//! Experiment 3 end to end (smoke preset): files, Tables 5.4-5.6 beside the thesis, the FM
//! against no-change, the executor's ceiling (recorded states, exact actions) at 100 %, every
//! planner's success, a rerun that redoes nothing; a trajectory model of another length, layout
//! or kind refused, and a plan of another layout refused.

use causarm::experiment3::TmPlanner;
use causarm::{Experiment, ExperimentPlan, Preset, Stage, run};
use causarm_models::TrajectoryModel;
use causarm_plan::{ExecConfig, Executor, Start};
use tempfile::TempDir;

/// A new, empty directory under the system temp dir, named after `name`; removed on drop.
fn out(name: &str) -> TempDir {
    tempfile::Builder::new().prefix(&format!("causarm-e3-{name}-")).tempdir().unwrap()
}

#[test]
fn smoke_experiment_3_end_to_end() {
    let tmp = out("smoke");
    let root = tmp.path();
    let plan = ExperimentPlan::new(Experiment::Three, Preset::Smoke, 0, Stage::All, root).unwrap();
    let t = std::time::Instant::now();
    run(&plan, &causarm::no_progress).unwrap();
    eprintln!("smoke experiment 3: {:.1} s", t.elapsed().as_secs_f64());
    let d = &plan.dir;
    // Every file of the run is one its job graph declares, and every declared one is there.
    assert_eq!(causarm::graph(&plan.config).unwrap().audit(d), Vec::<String>::new());
    for f in [
        "report.md",
        "metrics.json",
        "models/fm.ckpt",
        "models/fm.safetensors",
        "models/im_cv.json",
        "models/tm.json",
        "models/plans.json",
        "models/jobs/tm-v1.ckpt",
        "models/jobs/tm-v5.safetensors",
        "models/jobs/tm-v1-aided-0.5.ckpt",
        "models/jobs/policy.ckpt",
        "models/jobs/command_model.json",
        "figures/tm_loss_curves.png",
        "figures/tm_loss_curves.svg",
        "figures/tm_test_curves.png",
        "figures/aided_loss_curves.svg",
        "figures/success_by_length.png",
    ] {
        assert!(d.join(f).exists(), "{f} missing");
    }
    // Each trajectory model watched the test split after every epoch: its last watched loss is the
    // record's test loss of the same weights on the same episodes (in the targets' space of
    // changes from s(0), where the record's is in that of states: they part only where a wrapped
    // angle's change crosses +-pi, a few per cent on the quick data).
    for name in ["v1", "v5", "v1-aided-0.5"] {
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join(format!("models/jobs/tm-{name}.json"))).unwrap())
                .unwrap();
        let (train, watched) =
            (r["report"]["epoch_losses"].as_array().unwrap(), r["report"]["watched_losses"].as_array());
        let watched = watched.unwrap_or_else(|| panic!("tm-{name}: no watched losses"));
        assert_eq!(watched.len(), train.len(), "tm-{name}: one watched loss per epoch");
        let (last, test) = (watched.last().unwrap().as_f64().unwrap(), r["test"]["padded"]["loss"].as_f64().unwrap());
        assert!((last - test).abs() <= 0.1 * test, "tm-{name}: last watched loss {last}, test loss {test}");
    }
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("metrics.json")).unwrap()).unwrap();
    let v = |k: &str| m["metrics"][k]["value"].as_f64().unwrap_or_else(|| panic!("{k} missing"));
    // Table 5.4: every head beside the thesis's figure; the arm's heads beat no-change.
    for (key, head) in [
        ("fm.object1_position.mae_m", "object1_position"),
        ("fm.object2_rotation.mae_rad", "object2_rotation"),
        ("fm.effector_position.mae_m", "effector_position"),
        ("fm.joints.mae_rad", "joints"),
        ("fm.magnet.mae", "magnet"),
    ] {
        assert!(m["metrics"][key]["thesis"].as_f64().is_some(), "{key} has no thesis figure");
        assert!(v(key).is_finite() && v(&format!("baseline.no_change.{head}.mae")) >= 0.0);
    }
    for head in ["effector_position", "joints"] {
        let suffix = if head == "joints" { "rad" } else { "m" };
        let (fm, base) = (v(&format!("fm.{head}.mae_{suffix}")), v(&format!("baseline.no_change.{head}.mae")));
        assert!(fm < base, "{head}: FM {fm} does not beat no-change {base}");
    }
    // Each row quotes the thesis's figure of its own quantity: the reference file's value under the
    // matching key (Table 5.4's IM, Table 5.5 per variant, Table 5.6's best head), never a number
    // the file does not hold.
    let thesis = |k: &str| m["metrics"][k]["thesis"].as_f64();
    let reference: toml::Table = causarm::thesis::THESIS_RESULTS.parse().unwrap();
    for (key, thesis_key) in [
        ("im.joints.mae_rad", "experiment_3.im_mae_joints_rad"),
        ("im.magnet.mae", "experiment_3.im_mae_magnet"),
        ("fm.object2_rotation.mae_rad", "experiment_3.fm_mae_object2_rotation_rad"),
        ("tm.best.joints.mae_rad", "experiment_3.tm_best_head_mae.joints_rad"),
    ] {
        let want = causarm::thesis::Thesis::get().figure(thesis_key).ok();
        assert!(want.is_some() && thesis(key) == want, "{key}: {:?}, {thesis_key} = {want:?}", thesis(key));
    }
    let variants = reference["experiment_3"]["tm_variants"].as_array().unwrap();
    for id in [1, 5] {
        let want = variants.iter().find(|t| t["id"].as_integer() == Some(id)).and_then(|t| t["loss"].as_float());
        for what in ["loss_physical_mean", "loss_physical_sum"] {
            let key = format!("tm.v{id}.{what}");
            assert!(want.is_some() && thesis(&key) == want, "{key}: {:?}, variant {id}: {want:?}", thesis(&key));
        }
    }
    fn numbers(v: &toml::Value, out: &mut Vec<f64>) {
        match v {
            toml::Value::Float(f) => out.push(*f),
            toml::Value::Integer(i) => out.push(*i as f64),
            toml::Value::Array(a) => a.iter().for_each(|v| numbers(v, out)),
            toml::Value::Table(t) => t.values().for_each(|v| numbers(v, out)),
            _ => {}
        }
    }
    let mut known = Vec::new();
    numbers(&toml::Value::Table(reference), &mut known);
    for (key, row) in m["metrics"].as_object().unwrap() {
        if let Some(t) = row["thesis"].as_f64() {
            assert!(known.contains(&t), "{key}: thesis figure {t} is not in docs/thesis-results.toml");
        }
    }
    assert!(v("tm.v1.loss") > 0.0 && v("tm.v5.effector_position.mae_m") > 0.0);
    // The executor is right before the models are: the recorded states with exact actions place
    // every executed cube. Every planner and mode ran, and its success rate is the share of its
    // recorded episodes that succeeded.
    assert_eq!(v("plan.recorded_oracle.closed.success"), 1.0);
    let plans: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("models/plans.json")).unwrap()).unwrap();
    let runs = plans["runs"].as_array().unwrap();
    let name = |p: &serde_json::Value| match p["tm"].as_str() {
        Some(tm) => format!("tm_{tm}"),
        None => p.as_str().unwrap().to_owned(),
    };
    let ran: Vec<String> =
        runs.iter().map(|r| format!("{}.{}", name(&r["planner"]), r["mode"].as_str().unwrap())).collect();
    for job in ["tm_v1.open", "tm_v5.replan", "straight_line.closed", "policy.closed", "policy_fresh.closed"] {
        assert!(ran.iter().any(|r| r == job), "{job} did not run: {ran:?}");
    }
    for (r, job) in runs.iter().zip(&ran) {
        let episodes = r["episodes"].as_array().unwrap();
        let successes = episodes.iter().filter(|e| e["success"] == true).count();
        assert!(!episodes.is_empty(), "{job}: no episodes");
        assert_eq!(v(&format!("plan.{job}.success")), successes as f64 / episodes.len() as f64, "{job}");
    }
    // The robot-like rows: the learned servo-command model explains the servos' lead better than
    // targets at theta + a; the look-ahead mapping is the upper bound; the policy ran on every
    // executed test episode and on the fresh goals, and its planning time was measured.
    assert!(v("command.mae_rad") < 0.5 * v("command.delta_mae_rad"));
    assert_eq!(v("plan.recorded_oracle_track.closed.success"), 1.0);
    assert!(v("plan.policy.closed.plan_ms_per_step") > 0.0 && v("policy.train_wall_s") > 0.0);
    let run_of = |name: &str| runs.iter().find(|r| r["planner"] == name).unwrap_or_else(|| panic!("{name} ran"));
    assert_eq!(run_of("policy_fresh")["episodes"].as_array().unwrap().len(), 2);
    // The policy moves the magnet by inverse kinematics; the plans go through the learned model.
    assert_eq!(run_of("policy")["mapping"], "ik");
    assert_eq!(run_of("recorded")["mapping"], "learned");
    assert_eq!(run_of("recorded_oracle_track")["mapping"], "track_6");
    // The DAgger round's rollouts are reported as the policy's record has them.
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("models/jobs/policy.json")).unwrap()).unwrap();
    let round = &record["rounds"][0];
    let share = round["successes"].as_f64().unwrap() / round["rollouts"].as_f64().unwrap();
    assert_eq!(v("policy.dagger1.train_success"), share);
    assert!(round["labelled"].as_u64().unwrap() > 0 && d.join("models/jobs/policy-r0.ckpt").exists());
    // A user's goal runs from a fresh start; a goal naming no cube or out of reach is refused.
    let run_dir = causarm::RunDir::new(d.clone());
    let ask =
        |goal: &str| causarm::goal::run_goal(&run_dir, &causarm::goal::GoalRequest { goal: goal.into(), start: 1 });
    let done = ask("obj1 on obj2").unwrap();
    assert_eq!(done.goal, "obj1 on obj2");
    assert!(done.outcome.steps >= 1 && d.join("plans/plan-obj1-on-obj2-start1.json").exists());
    assert!(ask("obj3 on obj1").unwrap_err().to_string().contains("names no cube"));
    assert!(format!("{:#}", ask("obj1 at 2.0,0.5").unwrap_err()).contains("out of reach"));
    assert!(v("padding.v1.tail_norm").is_finite() && v("padding.data_joint_norm_rad") > 0.0);
    for key in
        ["aided.elementwise.n8.loss", "aided.aided.n8.aided_loss", "aided.aided.n4.success", "aided.aided.n4.epoch_s"]
    {
        assert!(v(key).is_finite(), "{key}");
    }
    let report = std::fs::read_to_string(d.join("report.md")).unwrap();
    assert!(report.contains("Tables 5.5 and 5.6") && report.contains("Eq. 4.10") && report.contains("L_TM^(II)"));
    assert!(report.contains("FM object1_position MAE") && report.contains("3.500e-3"), "{report}");
    // Every stage is saved: a rerun redoes nothing and writes the same report.
    let im = std::fs::read(d.join("models/im_cv.json")).unwrap();
    run(&plan, &causarm::no_progress).unwrap();
    assert_eq!(std::fs::read(d.join("models/im_cv.json")).unwrap(), im);
    assert_eq!(std::fs::read_to_string(d.join("report.md")).unwrap(), report);

    // A plan whose checkpoint, length or layout does not match is a clear error.
    let device = causarm_models::default_device();
    let layout = causarm_layout::Layout::experiment_3();
    let ckpt = d.join("models/jobs/tm-v1.ckpt");
    let err = TrajectoryModel::load_for(&ckpt, &layout, 41, &device).unwrap_err().to_string();
    assert!(err.contains("41") && err.contains("40"), "{err}");
    let err = TrajectoryModel::load_for(&ckpt, &causarm_layout::Layout::experiment_2(), 40, &device).unwrap_err();
    assert!(err.to_string().to_lowercase().contains("layout"), "{err}");
    let err = TrajectoryModel::load_for(d.join("models/fm.ckpt"), &layout, 40, &device).unwrap_err();
    assert!(err.to_string().contains("fm.ckpt") || err.to_string().to_lowercase().contains("trajectory"), "{err}");
    let tm = TrajectoryModel::load_for(&ckpt, &layout, 40, &device).unwrap();
    let planner = TmPlanner::new(&tm);
    let config = ExecConfig { mapping: causarm_plan::CommandMapping::Scaled { gain: 2.0 }, ..ExecConfig::default() };
    let exec = Executor::new(causarm_layout::Layout::experiment_2(), config).unwrap();
    let routine = causarm_datagen::MagnetPlay::default();
    let mut scene = causarm_sim::Scene::new(causarm_datagen::Routine::scene_config(&routine)).unwrap();
    let goal = vec![0.0; causarm_layout::Layout::experiment_2().state_dim()];
    let oracle = causarm_plan::OracleActions::new(causarm_layout::Layout::experiment_2()).unwrap();
    let err = exec.execute(&mut scene, Start::Seed(0), &goal, &planner, &oracle).unwrap_err().to_string();
    assert!(err.contains("planner"), "{err}");
    let short = causarm_plan::PlanRequest { start: &[0.0; 3], goal: &[0.0; 3], step: 0, remaining: 40 };
    assert!(causarm_plan::Planner::plan(&planner, &short).is_err());
}
