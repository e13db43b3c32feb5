//! Servo tracking, the magnet, resets, determinism and bad input.

mod common;
use causarm_sim::rotation::{mat_from_quat, mat_t_mul_vec};
use causarm_sim::{Command, JointTarget, MagnetSwitch, Scene, SceneConfig, SimError};
use common::{Lcg, hold, move_line};

fn step_abs(scene: &mut Scene, q: &[f64]) -> causarm_sim::StepOutcome {
    scene.step(&Command { joints: JointTarget::Absolute(q), magnet: MagnetSwitch::Keep }).unwrap()
}

#[test]
fn a_commanded_configuration_is_reached_and_held_under_gravity() {
    for config in [SceneConfig::panda(), SceneConfig::iiwa(0)] {
        let mut scene = Scene::new(config).unwrap();
        let limits = scene.joint_limits().to_vec();
        let mut rng = Lcg(7);
        for _ in 0..3 {
            let home = scene.joints();
            // A target well inside the limits, within 0.6 rad of the current pose per joint.
            // Drawn until the effector stays well above the table, so no contact stops the arm.
            let q = loop {
                let q: Vec<f64> = home
                    .iter()
                    .zip(&limits)
                    .map(|(h, r)| {
                        (h + rng.range(-0.6, 0.6)).clamp(r[0] + 0.05 * (r[1] - r[0]), r[1] - 0.05 * (r[1] - r[0]))
                    })
                    .collect();
                if scene.effector_position(&q)[2] > 0.45 {
                    break q;
                }
            };
            let mut out = step_abs(&mut scene, &q);
            for _ in 0..100 {
                out = step_abs(&mut scene, &q);
            }
            let err = out.observation.joints.iter().zip(&q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-3, "{:?}: joint error {err} rad after 4 s", scene.config().robot);
            let held = out.observation.joints.clone();
            for _ in 0..24 {
                out = step_abs(&mut scene, &q);
            }
            let drift = out.observation.joints.iter().zip(&held).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(drift < 1e-4, "{:?}: drifted {drift} rad in 1 s of holding", scene.config().robot);
            assert!(out.achieved.iter().all(|a| a.abs() < 1e-4), "still moving: {:?}", out.achieved);
        }
    }
}

#[test]
fn the_achieved_action_is_the_joint_change_and_the_command_is_recorded() {
    let mut scene = Scene::new(SceneConfig::iiwa(1)).unwrap();
    let before = scene.reset(3).unwrap();
    let delta = [0.1, -0.05, 0.02, 0.08, 0.0, -0.1, 0.0];
    let out = scene.step(&Command { joints: JointTarget::Delta(&delta), magnet: MagnetSwitch::Keep }).unwrap();
    for (j, d) in delta.iter().enumerate() {
        let change = out.observation.joints[j] - before.joints[j];
        assert_eq!(out.achieved[j], change);
        assert!((out.commanded[j] - d).abs() < 1e-12);
    }
    assert_eq!(out.magnet_switch, 0.0);
}

/// The cube's centre in the magnet-face frame.
fn cube_in_effector_frame(obs: &causarm_sim::Observation) -> [f64; 3] {
    let ef = obs.effector_position_m;
    let c = obs.cubes[0].position_m;
    let e = obs.effector_rotation_rad;
    let q = causarm_sim::rotation::quat_from_euler_xyz(e);
    mat_t_mul_vec(&mat_from_quat(q), [c[0] - ef[0], c[1] - ef[1], c[2] - ef[2]])
}

#[test]
fn the_magnet_holds_a_cube_through_a_move_and_a_tilt_and_drops_it() {
    let config = SceneConfig::iiwa(1);
    let h = config.cube_size_m / 2.0;
    let mut scene = Scene::new(config).unwrap();
    let start = scene.reset(11).unwrap();
    let cube = start.cubes[0].position_m;
    let down = Some([0.0, 0.0, -1.0]);

    // 0.1 m above the cube's top, magnet on: out of reach, nothing attaches.
    let above = [cube[0], cube[1], cube[2] + h + 0.1];
    move_line(&mut scene, above, down, 30, MagnetSwitch::Keep);
    let obs = hold(&mut scene, 10, MagnetSwitch::On);
    assert!(obs.magnet_on);
    assert_eq!(obs.held_cube, None, "attached from 0.1 m");
    hold(&mut scene, 1, MagnetSwitch::Off);

    // Down to contact with the magnet off, then on: attaches at once.
    let contact = [cube[0], cube[1], cube[2] + h + 0.001];
    let obs = move_line(&mut scene, contact, down, 20, MagnetSwitch::Keep);
    assert_eq!(obs.held_cube, None);
    let obs = hold(&mut scene, 3, MagnetSwitch::On);
    assert_eq!(obs.held_cube, Some(0), "did not attach at contact");
    let rel0 = cube_in_effector_frame(&obs);

    // Up 0.4 m: the cube follows within 1 mm of where it was held.
    let up = [contact[0], contact[1], contact[2] + 0.4];
    let mut worst = 0.0f64;
    let zero = [0.0; 7];
    for k in 1..=40 {
        let target = [0, 1, 2].map(|i| contact[i] + k as f64 / 40.0 * (up[i] - contact[i]));
        let obs = move_line(&mut scene, target, down, 1, MagnetSwitch::Keep);
        let rel = cube_in_effector_frame(&obs);
        worst = worst.max((0..3).map(|i| (rel[i] - rel0[i]).abs()).fold(0.0, f64::max));
    }
    let lifted = scene.observe();
    assert!(lifted.cubes[0].position_m[2] > cube[2] + 0.35, "cube not lifted: {:?}", lifted.cubes[0].position_m);

    // Tilt the magnet by 90 degrees (joint 6), slowly: the cube still follows.
    for _ in 0..30 {
        let mut delta = zero;
        delta[5] = -std::f64::consts::FRAC_PI_2 / 30.0;
        let obs = scene.step(&Command { joints: JointTarget::Delta(&delta), magnet: MagnetSwitch::Keep }).unwrap();
        let rel = cube_in_effector_frame(&obs.observation);
        worst = worst.max((0..3).map(|i| (rel[i] - rel0[i]).abs()).fold(0.0, f64::max));
    }
    let obs = hold(&mut scene, 10, MagnetSwitch::Keep);
    let rel = cube_in_effector_frame(&obs);
    worst = worst.max((0..3).map(|i| (rel[i] - rel0[i]).abs()).fold(0.0, f64::max));
    assert!(worst < 1e-3, "cube moved {worst} m relative to the magnet");

    // Release: it falls and comes to rest on the table, on a face.
    let obs = hold(&mut scene, 1, MagnetSwitch::Off);
    assert_eq!(obs.held_cube, None);
    assert!(!obs.magnet_on);
    let before = scene.observe().cubes[0].position_m;
    let obs = hold(&mut scene, 80, MagnetSwitch::Keep);
    let rest = obs.cubes[0].position_m;
    assert!((rest[2] - h).abs() < 2e-3, "cube not resting on the table: {rest:?} (from {before:?})");
    let later = hold(&mut scene, 5, MagnetSwitch::Keep).cubes[0].position_m;
    assert!((0..3).all(|i| (later[i] - rest[i]).abs() < 1e-4), "cube still moving: {rest:?} -> {later:?}");
}

#[test]
fn resets_are_random_across_seeds_identical_for_one_and_never_overlap() {
    let config = SceneConfig::iiwa(2);
    let min_dist = config.cube_size_m * std::f64::consts::SQRT_2;
    let mut scene = Scene::new(config).unwrap();
    let a = scene.reset(5).unwrap();
    let b = scene.reset(6).unwrap();
    let a2 = scene.reset(5).unwrap();
    assert_eq!(a, a2, "same seed, different state");
    assert_ne!(a.cubes[0].position_m, b.cubes[0].position_m);
    assert_ne!(a.cubes[0].colour, b.cubes[0].colour);
    for seed in 0..200 {
        let obs = scene.reset(seed).unwrap();
        let (p, q) = (obs.cubes[0].position_m, obs.cubes[1].position_m);
        assert!((p[0] - q[0]).hypot(p[1] - q[1]) >= min_dist, "seed {seed}: cubes overlap");
        for c in &obs.cubes {
            assert!(c.colour.iter().all(|v| (0.0..=1.0).contains(v)));
            assert!(c.rotation_rad[0].abs() < 1e-9 && c.rotation_rad[1].abs() < 1e-9, "cube not flat");
        }
    }
}

#[test]
fn same_seed_and_commands_give_bit_identical_observations() {
    let run = || {
        let mut scene = Scene::new(SceneConfig::iiwa(1)).unwrap();
        scene.reset(9).unwrap();
        let mut rng = Lcg(3);
        let mut trace = Vec::new();
        for _ in 0..30 {
            let d: Vec<f64> = (0..7).map(|_| rng.range(-0.1, 0.1)).collect();
            let out = scene.step(&Command { joints: JointTarget::Delta(&d), magnet: MagnetSwitch::On }).unwrap();
            trace.push(out.observation);
        }
        trace
    };
    assert_eq!(run(), run());
}

#[test]
fn bad_input_is_a_typed_error_that_names_the_problem() {
    let msg = |e: SimError| e.to_string();

    let e = Scene::with_robot_mjcf(SceneConfig::panda(), "<mujoco><worldbody><body></mujoco>").unwrap_err();
    assert!(matches!(e, SimError::Mjcf(_)), "{e}");
    let e = Scene::with_robot_mjcf(SceneConfig::panda(), "<mujoco><worldbody/></mujoco>").unwrap_err();
    assert!(msg(e).contains("joint1"));
    let e = Scene::with_robot_mjcf(SceneConfig::panda(), "not xml at all").unwrap_err();
    assert!(msg(e).contains("</mujoco>"));

    let e = "ur5".parse::<causarm_sim::Robot>().unwrap_err();
    assert!(msg(e).contains("ur5"));

    let e = Scene::new(SceneConfig { substeps: 0, ..SceneConfig::panda() }).unwrap_err();
    assert!(msg(e).contains("substeps"));

    let e = Scene::new(SceneConfig { cubes: 3, ..SceneConfig::iiwa(0) }).unwrap_err();
    assert!(msg(e).contains("cubes"));

    let e = Scene::new(SceneConfig { locked_joints: vec![7], ..SceneConfig::iiwa(0) }).unwrap_err();
    let m = msg(e);
    assert!(m.contains("locked_joints") && m.contains("joint 7 does not exist"), "{m}");
    let e = Scene::new(SceneConfig { locked_joints: vec![6, 6], ..SceneConfig::iiwa(0) }).unwrap_err();
    assert!(msg(e).contains("listed twice"));

    let tiny = SceneConfig { cube_area_x_m: [0.3, 0.32], cube_area_y_m: [0.5, 0.52], ..SceneConfig::iiwa(2) };
    let e = Scene::new(tiny).unwrap_err();
    assert!(matches!(e, SimError::CubesDoNotFit { cubes: 2, .. }), "{e}");

    let mut scene = Scene::new(SceneConfig::iiwa(0)).unwrap();
    let e = scene.step(&Command { joints: JointTarget::Delta(&[0.0; 3]), magnet: MagnetSwitch::Keep }).unwrap_err();
    assert!(msg(e).contains("3 joint values"));
    let e = scene
        .step(&Command {
            joints: JointTarget::Delta(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]),
            magnet: MagnetSwitch::Keep,
        })
        .unwrap_err();
    assert!(msg(e).contains("not finite"));
}

#[test]
fn an_exploding_simulation_is_reported_not_returned() {
    // A servo far too stiff for the time step, with no torque limit, makes the integration diverge.
    let unstable = causarm_sim::Robot::Iiwa14.mjcf().replacen(
        r#"kp="3000" kv="200" ctrlrange="-2.96706 2.96706" forcerange="-320 320""#,
        r#"kp="3e9" kv="0" ctrlrange="-2.96706 2.96706" forcelimited="false""#,
        1,
    );
    assert_ne!(unstable, causarm_sim::Robot::Iiwa14.mjcf(), "fixture did not change the gain");
    let mut scene = Scene::with_robot_mjcf(SceneConfig::iiwa(0), &unstable).unwrap();
    let q = [2.0, 0.5, 0.0, -1.4, 0.0, 1.2, 0.0];
    let mut result = Ok(());
    for _ in 0..50 {
        if let Err(e) = scene.step(&Command { joints: JointTarget::Absolute(&q), magnet: MagnetSwitch::Keep }) {
            result = Err(e);
            break;
        }
    }
    assert!(matches!(result, Err(SimError::Unstable { .. })), "{result:?}");
}

#[test]
fn the_table_top_spans_the_area_the_config_checks_cubes_against() {
    use mujoco_rs::prelude::MjtObjBase;
    let scene = Scene::new(SceneConfig::iiwa(0)).unwrap();
    let model = scene.model();
    let table = model.name_to_id(MjtObjBase::mjOBJ_GEOM, "table").unwrap();
    let (size, pos) = (model.geom_size()[table], model.geom_pos()[table]);
    assert_eq!([pos[0] - size[0], pos[0] + size[0]], causarm_sim::TABLE_X_M);
    assert_eq!([pos[1] - size[1], pos[1] + size[1]], causarm_sim::TABLE_Y_M);
    assert_eq!(pos[2] + size[2], 0.0, "the table top is not at z = 0");

    let off = SceneConfig { cube_area_x_m: [0.5, 1.2], ..SceneConfig::iiwa(1) };
    let e = off.validate().unwrap_err();
    assert!(e.to_string().contains("cube_area_x_m") && e.to_string().contains("off the table"), "{e}");
}

#[test]
fn a_locked_joint_holds_its_start_angle_and_a_command_to_it_changes_nothing() {
    let config = SceneConfig { locked_joints: vec![6], ..SceneConfig::iiwa(1) };
    let (mut locked, mut free) = (Scene::new(config.clone()).unwrap(), Scene::new(SceneConfig::iiwa(1)).unwrap());
    let start = config.start_joints();
    let (mut a, mut b) = (start.clone(), start.clone());
    a[1] += 0.2;
    b[1] += 0.2;
    b[6] += 0.8; // the same command, but joint 6 asked to turn
    let run = |scene: &mut Scene, q: &[f64]| {
        scene.reset(4).unwrap();
        (0..15).map(|_| step_abs(scene, q).observation).collect::<Vec<_>>()
    };
    // On the locked scene the command to joint 6 is ignored: the two runs agree bit for bit.
    let (ra, rb) = (run(&mut locked, &a), run(&mut locked, &b));
    for (x, y) in ra.iter().zip(&rb) {
        assert_eq!(format!("{x:?}"), format!("{y:?}"));
    }
    assert!(ra.iter().all(|o| o.joints[6] == start[6]), "joint 6 left its start angle");
    assert!((ra.last().unwrap().joints[1] - a[1]).abs() < 0.05, "joint 1 did not follow its command");
    // On the free scene the same command turns joint 6.
    let (fa, fb) = (run(&mut free, &a), run(&mut free, &b));
    assert!((fb.last().unwrap().joints[6] - fa.last().unwrap().joints[6]).abs() > 0.3);
    // A snapshot of the locked scene does not restore into the free one.
    let e = free.restore(&locked.snapshot()).unwrap_err();
    assert!(e.to_string().contains("locked_joints"), "{e}");
}
