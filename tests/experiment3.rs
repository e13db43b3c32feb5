//! Experiment 3 end to end (smoke preset): files, Table 5.4 beside the thesis, the FM against
//! no-change, a rerun that redoes nothing.

use causarm::{ExperimentPlan, Preset, Stage, run};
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
    for f in ["report.md", "metrics.json", "models/fm.ckpt", "models/fm.safetensors", "models/im_cv.json"] {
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
    let report = std::fs::read_to_string(d.join("report.md")).unwrap();
    assert!(report.contains("FM object1_position MAE") && report.contains("3.500e-3"), "{report}");
    // Every stage is saved: a rerun redoes nothing and writes the same report.
    let im = std::fs::read(d.join("models/im_cv.json")).unwrap();
    run(&plan, &causarm::no_progress).unwrap();
    assert_eq!(std::fs::read(d.join("models/im_cv.json")).unwrap(), im);
    assert_eq!(std::fs::read_to_string(d.join("report.md")).unwrap(), report);
    std::fs::remove_dir_all(&root).unwrap();
}
