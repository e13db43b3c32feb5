//! Scene snapshots: restore, rerun, and the same bits; JSON round trips; refusals.

mod common;
use causarm_sim::{Command, JointTarget, MagnetSwitch, Observation, Scene, SceneConfig, SceneState, SimError};
use common::{Lcg, hold, move_line};

/// Every number of an observation, as bits (`to_bits`, so -0.0 and 0.0 differ).
fn observation_bits(o: &Observation) -> Vec<u64> {
    let mut v = vec![o.time_s];
    v.extend(&o.joints);
    v.extend(o.effector_position_m);
    v.extend(o.effector_rotation_rad);
    v.push(if o.magnet_on { 1.0 } else { 0.0 });
    v.push(o.held_cube.map_or(-1.0, |c| c as f64));
    for c in &o.cubes {
        v.extend(c.position_m);
        v.extend(c.rotation_rad);
        v.extend(c.quat);
        v.extend(c.colour);
    }
    v.iter().map(|x| x.to_bits()).collect()
}

/// Every number of a snapshot (qpos, qvel, warm start, ctrl, welds, ...), as bits.
fn state_bits(s: &SceneState) -> Vec<u64> {
    let mut v = vec![s.time_s];
    for part in [&s.qpos, &s.qvel, &s.act, &s.history, &s.qacc_warmstart, &s.ctrl, &s.qfrc_applied, &s.userdata] {
        v.extend(part);
    }
    v.extend(s.xfrc_applied.concat());
    v.extend(s.mocap_pos.concat());
    v.extend(s.mocap_quat.concat());
    v.extend(s.eq_data.concat());
    v.extend(s.cube_colours.concat());
    v.extend(s.eq_active.iter().map(|&a| if a { 1.0 } else { 0.0 }));
    v.push(if s.magnet_on { 1.0 } else { 0.0 });
    v.push(s.held_cube.map_or(-1.0, |c| c as f64));
    v.push(s.warnings_since_reset as f64);
    v.iter().map(|x| x.to_bits()).collect()
}

/// What a run of commands did: each step's achieved action, observation and full state, in bits.
fn run(scene: &mut Scene, commands: &[(Vec<f64>, MagnetSwitch)]) -> Vec<Vec<u64>> {
    commands
        .iter()
        .map(|(q, magnet)| {
            let out = scene.step(&Command { joints: JointTarget::Absolute(q), magnet: *magnet }).unwrap();
            let mut bits = observation_bits(&out.observation);
            bits.extend(out.achieved.iter().chain(&out.commanded).map(|x| x.to_bits()));
            bits.extend(scene.qpos().iter().map(|x| x.to_bits()));
            bits.extend(state_bits(&scene.snapshot()));
            bits
        })
        .collect()
}

/// Snapshot now, run `commands`, restore, run them again: the same bits; likewise in a fresh scene
/// and through JSON.
fn assert_restores_bit_for_bit(scene: &mut Scene, commands: &[(Vec<f64>, MagnetSwitch)]) {
    let state = scene.snapshot();
    let observed = observation_bits(&scene.observe());
    let first = run(scene, commands);

    scene.restore(&state).unwrap();
    assert_eq!(observation_bits(&scene.observe()), observed, "restore did not give the snapshot's observation");
    assert_eq!(state_bits(&scene.snapshot()), state_bits(&state));
    assert_eq!(run(scene, commands), first, "the rerun after a restore differs");

    let json = serde_json::to_string(&state).unwrap();
    let back: SceneState = serde_json::from_str(&json).unwrap();
    assert_eq!(state_bits(&back), state_bits(&state), "JSON changed a value");
    let mut fresh = Scene::new(scene.config().clone()).unwrap();
    fresh.restore(&back).unwrap();
    assert_eq!(observation_bits(&fresh.observe()), observed);
    assert_eq!(run(&mut fresh, commands), first, "a fresh scene restored from JSON runs differently");
}

#[test]
fn the_panda_continues_bit_for_bit_after_a_restore() {
    let mut scene = Scene::new(SceneConfig::panda()).unwrap();
    scene.reset(3).unwrap();
    let limits = scene.joint_limits().to_vec();
    let mut rng = Lcg(11);
    let mut draw =
        || -> (Vec<f64>, MagnetSwitch) { (limits.iter().map(|r| rng.range(r[0], r[1])).collect(), MagnetSwitch::Keep) };
    // Babble to step t = 20, moving fast, so velocities, contacts and the warm start are not zero.
    let warm: Vec<_> = (0..20).map(|_| draw()).collect();
    run(&mut scene, &warm);
    let commands: Vec<_> = (0..10).map(|_| draw()).collect();
    assert_restores_bit_for_bit(&mut scene, &commands);

    // Straight after a reset as well.
    scene.reset(4).unwrap();
    assert_restores_bit_for_bit(&mut scene, &commands);
}

#[test]
fn the_iiwa_continues_bit_for_bit_with_a_cube_held_by_the_magnet() {
    let config = SceneConfig::iiwa(1);
    let h = config.cube_size_m / 2.0;
    let mut scene = Scene::new(config).unwrap();
    let cube = scene.reset(11).unwrap().cubes[0].position_m;
    let down = Some([0.0, 0.0, -1.0]);
    move_line(&mut scene, [cube[0], cube[1], cube[2] + h + 0.1], down, 30, MagnetSwitch::Keep);
    let contact = [cube[0], cube[1], cube[2] + h + 0.001];
    move_line(&mut scene, contact, down, 20, MagnetSwitch::Keep);
    let obs = hold(&mut scene, 3, MagnetSwitch::On);
    assert_eq!(obs.held_cube, Some(0), "fixture: the magnet did not pick the cube");

    // Lift and swing with the cube, then release it in the last steps: the weld's relative pose,
    // the magnet state and the falling cube all carry over.
    let mut q = scene.joints();
    let mut commands = Vec::new();
    for k in 0..10 {
        q[1] -= 0.03;
        q[0] += 0.02;
        commands.push((q.clone(), if k == 7 { MagnetSwitch::Off } else { MagnetSwitch::Keep }));
    }
    let state = scene.snapshot();
    assert_eq!(state.held_cube, Some(0));
    assert!(state.magnet_on && state.eq_active.iter().any(|&a| a));
    assert_restores_bit_for_bit(&mut scene, &commands);

    // The magnet on but nothing held yet: the attach happens after the restore.
    scene.reset(11).unwrap();
    move_line(&mut scene, [cube[0], cube[1], cube[2] + h + 0.03], down, 30, MagnetSwitch::On);
    assert_eq!(scene.observe().held_cube, None);
    let descend: Vec<_> = (0..10)
        .map(|k| {
            let z = cube[2] + h + 0.03 - 0.004 * f64::from(k + 1);
            let target = causarm_sim::IkTarget { position_m: [cube[0], cube[1], z], z_axis: down };
            let opts = causarm_sim::IkOptions { locked: vec![6], ..Default::default() };
            (scene.solve_ik(&scene.joints(), &target, &opts).joints, MagnetSwitch::Keep)
        })
        .collect();
    let mut probe = Scene::new(scene.config().clone()).unwrap();
    probe.restore(&scene.snapshot()).unwrap();
    run(&mut probe, &descend);
    assert_eq!(probe.observe().held_cube, Some(0), "fixture: the descent did not reach the cube");
    assert_restores_bit_for_bit(&mut scene, &descend);
}

fn snapshot_error(scene: &mut Scene, state: &SceneState) -> (&'static str, String) {
    let before = observation_bits(&scene.observe());
    let e = scene.restore(state).unwrap_err();
    assert_eq!(observation_bits(&scene.observe()), before, "a refused restore changed the scene");
    match e {
        SimError::Snapshot { field, .. } => (field, e.to_string()),
        other => panic!("not a snapshot error: {other}"),
    }
}

#[test]
fn a_snapshot_of_another_scene_is_refused_by_name() {
    let panda = Scene::new(SceneConfig::panda()).unwrap().snapshot();
    let mut iiwa = Scene::new(SceneConfig::iiwa(1)).unwrap();
    let (field, msg) = snapshot_error(&mut iiwa, &panda);
    assert_eq!(field, "config.robot", "{msg}");
    assert!(msg.contains("Panda") && msg.contains("Iiwa14"), "{msg}");

    let two = Scene::new(SceneConfig::iiwa(2)).unwrap().snapshot();
    let (field, msg) = snapshot_error(&mut iiwa, &two);
    assert_eq!(field, "config.cubes", "{msg}");

    let slower = Scene::new(SceneConfig { substeps: 5, ..SceneConfig::iiwa(1) }).unwrap().snapshot();
    assert_eq!(snapshot_error(&mut iiwa, &slower).0, "config.substeps");

    let good = iiwa.snapshot();
    let mut short = good.clone();
    short.qpos.pop();
    let (field, msg) = snapshot_error(&mut iiwa, &short);
    assert_eq!(field, "qpos");
    assert!(msg.contains(&format!("{} values", good.qpos.len() - 1)) && msg.contains(&good.qpos.len().to_string()));

    let mut nan = good.clone();
    nan.qvel[2] = f64::NAN;
    assert_eq!(snapshot_error(&mut iiwa, &nan).0, "qvel");

    let mut held = good.clone();
    held.held_cube = Some(0);
    assert_eq!(snapshot_error(&mut iiwa, &held).0, "held_cube", "held with the magnet off");
    held.held_cube = Some(3);
    held.magnet_on = true;
    assert_eq!(snapshot_error(&mut iiwa, &held).0, "held_cube");

    let mut magnet = panda.clone();
    magnet.magnet_on = true;
    let mut p = Scene::new(SceneConfig::panda()).unwrap();
    assert_eq!(snapshot_error(&mut p, &magnet).0, "magnet_on");

    let mut unknown: serde_json::Value = serde_json::to_value(&good).unwrap();
    unknown["rng"] = 7.into();
    assert!(serde_json::from_value::<SceneState>(unknown).is_err(), "an unknown field was accepted");
}
