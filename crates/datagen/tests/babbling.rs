//! Motor babbling as the thesis's code did it (uniform targets, velocity-capped servos) beside
//! the thesis's text's (normal targets), for the Panda and the iiwa.

use causarm_datagen::{
    IIWA14_MIN_RAD, MotorBabbling, PANDA_MAX_RAD, PANDA_MIN_RAD, Routine, TargetDistribution, run_episode,
};
use causarm_sim::{Robot, Scene, SceneConfig, ServoConfig};
use rand::SeedableRng;

#[test]
fn the_uniform_ranges_are_the_robots_joint_limits() {
    for (robot, lo, hi) in [
        (Robot::Panda, PANDA_MIN_RAD.to_vec(), PANDA_MAX_RAD.to_vec()),
        (Robot::Iiwa14, IIWA14_MIN_RAD.to_vec(), IIWA14_MIN_RAD.map(|v| -v).to_vec()),
    ] {
        let scene = Scene::new(MotorBabbling::thesis_code(robot).scene_config()).unwrap();
        for (j, r) in scene.joint_limits().iter().take(7).enumerate() {
            assert!((r[0] - lo[j]).abs() < 1e-9 && (r[1] - hi[j]).abs() < 1e-9, "{robot} joint {j}: {r:?}");
        }
    }
}

#[test]
fn the_thesis_codes_babbling_steps_each_joint_by_about_the_cap_for_both_robots() {
    for (robot, state_dim, action_dim) in [(Robot::Panda, 11, 8), (Robot::Iiwa14, 10, 7)] {
        let routine = MotorBabbling { steps_per_episode: 300, ..MotorBabbling::thesis_code(robot) };
        routine.validate().unwrap();
        let layout = routine.layout();
        assert_eq!((layout.state_dim(), layout.action_dim()), (state_dim, action_dim), "{robot}");
        let mut scene = Scene::new(routine.scene_config()).unwrap();
        let recorded = run_episode(&routine, &mut scene, 0, 3).unwrap().episode;
        let cap = 2.0 * routine.scene.step_duration_s();
        let arm: Vec<f64> =
            recorded.actions.chunks(action_dim).flat_map(|a| a[..7].iter().map(|v| v.abs() / cap)).collect();
        assert_eq!(arm.len(), 300 * 7);
        let over = arm.iter().copied().fold(0.0, f64::max);
        assert!(over < 1.01, "{robot}: a joint moved {over} x the cap in a step");
        let at_cap = arm.iter().filter(|&&r| r > 0.99).count() as f64 / arm.len() as f64;
        assert!(at_cap > 0.85, "{robot}: only {at_cap} of the joint steps at the cap");
    }
}

#[test]
fn uniform_targets_spread_over_the_range_and_normal_ones_gather_in_the_middle() {
    let mut scene = Scene::new(SceneConfig::panda()).unwrap();
    let obs = scene.observe();
    let variance = |routine: &MotorBabbling, scene: &mut Scene| {
        let mut policy = routine.policy(rand_chacha::ChaCha8Rng::seed_from_u64(9));
        let draws: Vec<f64> = (0..4000).map(|_| policy.act(scene, &obs).unwrap().joints[0]).collect();
        assert!(draws.iter().all(|q| q.abs() <= routine.max_rad[0]));
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        draws.iter().map(|q| (q - mean).powi(2)).sum::<f64>() / draws.len() as f64
    };
    let uniform = MotorBabbling { distribution: TargetDistribution::Uniform, ..MotorBabbling::default() };
    let width = uniform.max_rad[0] - uniform.min_rad[0];
    let v = variance(&uniform, &mut scene);
    assert!((v / (width * width / 12.0) - 1.0).abs() < 0.06, "uniform variance {v}");
    // sigma = half of the half-range: a quarter of the width, a little less after clipping.
    let v = variance(&MotorBabbling::default(), &mut scene);
    assert!(v < width * width / 16.0 && v > 0.8 * width * width / 16.0, "normal variance {v}");
}

#[test]
fn the_default_babbling_writes_no_new_key_and_the_thesis_codes_round_trips() {
    let plain = MotorBabbling::default().config_json();
    assert!(!plain.contains("distribution") && !plain.contains("servo"), "{plain}");
    for robot in [Robot::Panda, Robot::Iiwa14] {
        let routine = MotorBabbling::thesis_code(robot);
        let back: MotorBabbling = serde_json::from_str(&routine.config_json()).unwrap();
        assert_eq!(back, routine);
    }
}

#[test]
fn bad_babbling_configs_are_refused_by_field() {
    let bad_servo = ServoConfig { max_velocity_rad_s: -2.0, ..ServoConfig::thesis_code() };
    let mut routine = MotorBabbling::thesis_code(Robot::Panda);
    routine.scene.servo = Some(bad_servo);
    let e = routine.validate().unwrap_err().to_string();
    assert!(e.contains("motor_babbling.scene.servo.max_velocity_rad_s"), "{e}");
    // The iiwa has seven joints: Table 5.1's eight bounds are the Panda's.
    let iiwa = MotorBabbling { scene: SceneConfig::iiwa(0), ..MotorBabbling::default() };
    let e = iiwa.validate().unwrap_err().to_string();
    assert!(e.contains("motor_babbling.scene.robot"), "{e}");
    let short = MotorBabbling { min_rad: vec![0.0; 7], ..MotorBabbling::default() };
    let e = short.validate().unwrap_err().to_string();
    assert!(e.contains("motor_babbling.min_rad"), "{e}");
}
