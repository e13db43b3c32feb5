//! Velocity-capped servos (PyBullet's position motor with `maxVelocity`, as the thesis's code
//! used it): the speed cap, convergence, a torque cap, config checks and snapshots.

use causarm_sim::{Command, JointTarget, MagnetSwitch, Scene, SceneConfig, ServoConfig, StepOutcome};

fn capped(config: SceneConfig) -> SceneConfig {
    SceneConfig { servo: Some(ServoConfig::thesis_code()), ..config }
}

fn step_to(scene: &mut Scene, q: &[f64]) -> StepOutcome {
    scene.step(&Command { joints: JointTarget::Absolute(q), magnet: MagnetSwitch::Keep }).unwrap()
}

/// Each arm joint's farther limit from the current pose (the Panda's gripper held where it is).
fn far_targets(scene: &Scene) -> Vec<f64> {
    let q = scene.joints();
    q.iter()
        .zip(scene.joint_limits())
        .enumerate()
        .map(|(j, (&q, r))| {
            if j >= 7 {
                q
            } else if q - r[0] > r[1] - q {
                r[0]
            } else {
                r[1]
            }
        })
        .collect()
}

#[test]
fn a_far_target_moves_each_joint_by_the_cap_times_the_step_from_the_first_step_on() {
    for (config, substeps) in [(SceneConfig::panda(), 10), (SceneConfig::iiwa(0), 10), (SceneConfig::panda(), 4)] {
        let mut scene = Scene::new(SceneConfig { substeps, ..capped(config) }).unwrap();
        let expected = 2.0 * scene.config().step_duration_s();
        let robot = scene.config().robot;
        let home = scene.joints();
        let far = far_targets(&scene);
        // Out toward the limits, then back toward home (0.25 rad away, so still far for two
        // steps): a reversal takes no extra step.
        for (leg, target, steps) in [("out", &far, 3), ("back", &home, 2)] {
            for k in 0..steps {
                let before = scene.joints();
                let out = step_to(&mut scene, target);
                for (j, ((a, t), q)) in out.achieved.iter().zip(target).zip(&before).take(7).enumerate() {
                    // The distance moved toward the target.
                    let moved = a * (t - q).signum();
                    assert!(
                        (moved / expected - 1.0).abs() < 0.01,
                        "{robot} ({substeps} substeps), {leg} step {k}, joint {j}: moved {moved} rad, cap x step {expected}"
                    );
                }
            }
        }
    }
}

#[test]
fn a_near_target_is_reached_geometrically_without_overshoot() {
    for config in [SceneConfig::panda(), SceneConfig::iiwa(0)] {
        let mut scene = Scene::new(capped(config)).unwrap();
        let target: Vec<f64> =
            scene.joints().iter().enumerate().map(|(j, q)| if j < 7 { q + 0.02 } else { *q }).collect();
        let mut last = Vec::new();
        for _ in 0..4 {
            last = step_to(&mut scene, &target).observation.joints;
            for j in 0..7 {
                assert!(last[j] <= target[j] + 1e-9, "joint {j} passed its target: {} > {}", last[j], target[j]);
            }
        }
        let err = last.iter().zip(&target).take(7).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-9, "{}: {err} rad off after 4 steps", scene.config().robot);
    }
}

#[test]
fn a_torque_cap_slows_the_start_and_so_do_the_position_servos_without_one() {
    let torque = ServoConfig { max_torque_nm: Some(5.0), ..ServoConfig::thesis_code() };
    let mut weak = Scene::new(SceneConfig { servo: Some(torque), ..SceneConfig::panda() }).unwrap();
    let far = far_targets(&weak);
    let first = step_to(&mut weak, &far);
    let expected = 2.0 * weak.config().step_duration_s();
    assert!(first.achieved[0].abs() < 0.5 * expected, "5 N·m moved joint 0 by {} rad", first.achieved[0]);

    // Without a servo the MJCF's position servos drive the joints, as before: far slower to start.
    let mut plain = Scene::new(SceneConfig::panda()).unwrap();
    let moved = step_to(&mut plain, &far).achieved[0].abs();
    assert!(moved < 0.5 * expected, "the position servo moved joint 0 by {moved} rad in the first step");
}

#[test]
fn bad_servo_fields_are_refused_by_name() {
    let cases = [
        ("servo.max_velocity_rad_s", ServoConfig { max_velocity_rad_s: 0.0, ..ServoConfig::thesis_code() }),
        ("servo.max_velocity_rad_s", ServoConfig { max_velocity_rad_s: f64::NAN, ..ServoConfig::thesis_code() }),
        ("servo.max_torque_nm", ServoConfig { max_torque_nm: Some(-1.0), ..ServoConfig::thesis_code() }),
        ("servo.position_gain", ServoConfig { position_gain: 0.0, ..ServoConfig::thesis_code() }),
        ("servo.position_gain", ServoConfig { position_gain: 1.5, ..ServoConfig::thesis_code() }),
        ("servo.velocity_gain", ServoConfig { velocity_gain: -0.1, ..ServoConfig::thesis_code() }),
    ];
    for (field, servo) in cases {
        let e = Scene::new(SceneConfig { servo: Some(servo.clone()), ..SceneConfig::panda() }).unwrap_err();
        assert!(e.to_string().contains(field), "{servo:?}: {e}");
    }
}

#[test]
fn a_scene_without_servos_serialises_as_before_and_one_with_them_round_trips() {
    let plain = serde_json::to_string(&SceneConfig::panda()).unwrap();
    assert!(!plain.contains("servo"), "{plain}");
    let back: SceneConfig = serde_json::from_str(&plain).unwrap();
    assert_eq!(back, SceneConfig::panda());
    let with = capped(SceneConfig::iiwa(1));
    let text = serde_json::to_string(&with).unwrap();
    assert!(!text.contains("max_torque_nm"), "an absent torque cap is not written: {text}");
    assert_eq!(serde_json::from_str::<SceneConfig>(&text).unwrap(), with);
}

#[test]
fn a_servo_scene_restores_bit_for_bit_and_is_refused_by_a_scene_without_servos() {
    let mut scene = Scene::new(capped(SceneConfig::panda())).unwrap();
    let far = far_targets(&scene);
    step_to(&mut scene, &far);
    let saved = scene.snapshot();
    let target: Vec<f64> = scene.joints().iter().map(|q| q - 0.3).collect();
    let a = step_to(&mut scene, &target);
    let mut other = Scene::new(capped(SceneConfig::panda())).unwrap();
    other.restore(&saved).unwrap();
    let b = step_to(&mut other, &target);
    assert_eq!(a, b);
    let e = Scene::new(SceneConfig::panda()).unwrap().restore(&saved).unwrap_err();
    assert!(e.to_string().contains("config.servo"), "{e}");
}
