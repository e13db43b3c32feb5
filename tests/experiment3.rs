//! Experiment 3 end to end (smoke preset): files, Tables 5.4-5.6 beside the thesis, the FM
//! against no-change, the executor's ceiling (recorded states, exact actions) at 100 %, every
//! planner's success, a rerun that redoes nothing; a trajectory model of another length, layout
//! or kind refused, and a plan of another layout refused.

use causarm::experiment3::TmPlanner;
use causarm::{ExperimentPlan, Preset, Stage, run};
use causarm_models::TrajectoryModel;
use causarm_plan::{ExecConfig, Executor, Start};
use std::path::PathBuf;

fn out(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("causarm-e3-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn smoke_experiment_3_end_to_end() {
    let root = out("smoke");
    let plan = ExperimentPlan::new(3, Preset::Smoke, 0, Stage::All, &root).unwrap();
    let t = std::time::Instant::now();
    run(&plan, &causarm::no_progress).unwrap();
    eprintln!("smoke experiment 3: {:.1} s", t.elapsed().as_secs_f64());
    let d = &plan.dir;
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
        "figures/aided_loss_curves.svg",
        "figures/success_by_length.png",
    ] {
        assert!(d.join(f).exists(), "{f} missing");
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
    assert_eq!(m["metrics"]["im.joints.mae_rad"]["thesis"].as_f64(), Some(0.0018));
    assert_eq!(m["metrics"]["im.magnet.mae"]["thesis"].as_f64(), Some(3.15e-5));
    // Table 5.5 beside the thesis, per variant; the best head beside the thesis's best.
    assert_eq!(m["metrics"]["tm.v1.loss_physical_mean"]["thesis"].as_f64(), Some(0.0135));
    assert_eq!(m["metrics"]["tm.v5.loss_physical_sum"]["thesis"].as_f64(), Some(0.0170));
    assert!(v("tm.v1.loss") > 0.0 && v("tm.v5.effector_position.mae_m") > 0.0);
    assert_eq!(m["metrics"]["tm.best.joints.mae_rad"]["thesis"].as_f64(), Some(0.0075));
    // The executor is right before the models are: the recorded states with exact actions place
    // every executed cube; every planner and mode has a success rate.
    assert_eq!(v("plan.recorded_oracle.closed.success"), 1.0);
    for key in ["plan.tm_v1.open.success", "plan.tm_v5.replan.success", "plan.straight_line.closed.success"] {
        assert!((0.0..=1.0).contains(&v(key)), "{key}");
    }
    // The robot-like rows: the learned servo-command model explains the servos' lead better than
    // targets at theta + a; the look-ahead mapping is the upper bound; the policy ran on every
    // executed test episode and on the fresh goals, and its planning time was measured.
    assert!(v("command.mae_rad") < 0.5 * v("command.delta_mae_rad"));
    assert_eq!(v("plan.recorded_oracle_track.closed.success"), 1.0);
    for key in ["plan.policy.closed.success", "plan.policy_fresh.closed.success"] {
        assert!(v(key).is_finite(), "{key}");
    }
    assert!(v("plan.policy.closed.plan_ms_per_step") > 0.0 && v("policy.train_wall_s") > 0.0);
    let plans: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("models/plans.json")).unwrap()).unwrap();
    let runs = plans["runs"].as_array().unwrap();
    let run_of = |name: &str| runs.iter().find(|r| r["planner"] == name).unwrap_or_else(|| panic!("{name} ran"));
    assert_eq!(run_of("policy_fresh")["episodes"].as_array().unwrap().len(), 2);
    assert_eq!(run_of("policy")["mapping"], "learned");
    assert_eq!(run_of("recorded_oracle_track")["mapping"], "track_6");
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
    std::fs::remove_dir_all(&root).unwrap();
}
