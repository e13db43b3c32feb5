//! Forward kinematics of both robot models against an independent DH implementation (no MuJoCo).

mod common;
use causarm_sim::{Robot, Scene, SceneConfig};
use common::Lcg;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

type M4 = [[f64; 4]; 4];

fn mul(a: &M4, b: &M4) -> M4 {
    let mut c = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            c[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}
fn rot_x(t: f64) -> M4 {
    let (s, c) = t.sin_cos();
    [[1.0, 0.0, 0.0, 0.0], [0.0, c, -s, 0.0], [0.0, s, c, 0.0], [0.0, 0.0, 0.0, 1.0]]
}
fn rot_z(t: f64) -> M4 {
    let (s, c) = t.sin_cos();
    [[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
}
fn trans(x: f64, y: f64, z: f64) -> M4 {
    [[1.0, 0.0, 0.0, x], [0.0, 1.0, 0.0, y], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]]
}

/// Franka's modified DH (a_{i-1}, d_i, alpha_{i-1}); TCP = flange (d = 0.107), hand rotated -pi/4
/// about z, then 0.1034 m along the hand z.
fn panda_tcp(q: &[f64]) -> M4 {
    let dh = [
        (0.0, 0.333, 0.0),
        (0.0, 0.0, -FRAC_PI_2),
        (0.0, 0.316, FRAC_PI_2),
        (0.0825, 0.0, FRAC_PI_2),
        (-0.0825, 0.384, -FRAC_PI_2),
        (0.0, 0.0, FRAC_PI_2),
        (0.088, 0.0, FRAC_PI_2),
    ];
    let mut t = trans(0.0, 0.0, 0.0);
    for (i, &(a, d, alpha)) in dh.iter().enumerate() {
        t = mul(&t, &mul(&mul(&rot_x(alpha), &trans(a, 0.0, 0.0)), &mul(&rot_z(q[i]), &trans(0.0, 0.0, d))));
    }
    let t = mul(&t, &trans(0.0, 0.0, 0.107));
    let t = mul(&t, &rot_z(-FRAC_PI_4));
    mul(&t, &trans(0.0, 0.0, 0.1034))
}

/// The iiwa's standard DH (d_i, a_i, alpha_i); the flange is frame 7, the magnet face 0.04 m
/// beyond it along the flange z.
fn iiwa_magnet_face(q: &[f64]) -> M4 {
    let dh = [
        (0.36, 0.0, -FRAC_PI_2),
        (0.0, 0.0, FRAC_PI_2),
        (0.42, 0.0, FRAC_PI_2),
        (0.0, 0.0, -FRAC_PI_2),
        (0.40, 0.0, -FRAC_PI_2),
        (0.0, 0.0, FRAC_PI_2),
        (0.126, 0.0, 0.0),
    ];
    let mut t = trans(0.0, 0.0, 0.0);
    for (i, &(d, a, alpha)) in dh.iter().enumerate() {
        t = mul(&t, &mul(&mul(&rot_z(q[i]), &trans(0.0, 0.0, d)), &mul(&trans(a, 0.0, 0.0), &rot_x(alpha))));
    }
    mul(&t, &trans(0.0, 0.0, 0.04))
}

fn check(robot: Robot, dh: fn(&[f64]) -> M4) {
    let config = if robot == Robot::Panda { SceneConfig::panda() } else { SceneConfig::iiwa(0) };
    let mut scene = Scene::new(config).unwrap();
    let limits = scene.joint_limits().to_vec();
    let mut rng = Lcg(42);
    let (mut worst_pos, mut worst_rot) = (0.0f64, 0.0f64);
    for _ in 0..250 {
        let q: Vec<f64> = limits.iter().map(|r| rng.range(r[0], r[1])).collect();
        let (pos, rot) = scene.effector_pose(&q);
        let t = dh(&q);
        for i in 0..3 {
            worst_pos = worst_pos.max((pos[i] - t[i][3]).abs());
            for j in 0..3 {
                worst_rot = worst_rot.max((rot[3 * i + j] - t[i][j]).abs());
            }
        }
    }
    assert!(worst_pos < 1e-6, "{robot}: effector position error {worst_pos:e} m");
    assert!(worst_rot < 1e-6, "{robot}: effector orientation error {worst_rot:e}");
}

#[test]
fn panda_fk_matches_modified_dh() {
    check(Robot::Panda, panda_tcp);
}

#[test]
fn iiwa_fk_matches_standard_dh() {
    check(Robot::Iiwa14, iiwa_magnet_face);
}

#[test]
fn zero_configuration_is_where_the_datasheets_put_it() {
    let mut panda = Scene::new(SceneConfig::panda()).unwrap();
    let p = panda.effector_position(&[0.0; 8]);
    for (a, b) in p.iter().zip([0.088, 0.0, 0.8226]) {
        assert!((a - b).abs() < 1e-9, "Panda TCP at q = 0: {p:?}");
    }
    let mut iiwa = Scene::new(SceneConfig::iiwa(0)).unwrap();
    let p = iiwa.effector_position(&[0.0; 7]);
    for (a, b) in p.iter().zip([0.0, 0.0, 1.306 + 0.04]) {
        assert!((a - b).abs() < 1e-9, "iiwa magnet face at q = 0: {p:?}");
    }
}

#[test]
fn jacobian_matches_finite_differences() {
    let mut scene = Scene::new(SceneConfig::iiwa(0)).unwrap();
    let q = [0.3, 0.5, -0.2, -1.1, 0.4, 0.9, 0.1];
    let (jp, _) = scene.effector_jacobian(&q);
    let eps = 1e-6;
    for j in 0..7 {
        let mut a = q;
        let mut b = q;
        a[j] += eps;
        b[j] -= eps;
        let (pa, pb) = (scene.effector_position(&a), scene.effector_position(&b));
        for r in 0..3 {
            let fd = (pa[r] - pb[r]) / (2.0 * eps);
            assert!((fd - jp[r * 7 + j]).abs() < 1e-6, "J[{r}][{j}] = {} vs {fd}", jp[r * 7 + j]);
        }
    }
}

#[test]
fn ik_reaches_a_reachable_target_facing_down() {
    use causarm_sim::{IkOptions, IkTarget};
    let mut scene = Scene::new(SceneConfig::iiwa(0)).unwrap();
    let start = scene.joints();
    let target = IkTarget { position_m: [0.2, 0.55, 0.15], z_axis: Some([0.0, 0.0, -1.0]) };
    let sol = scene.solve_ik(&start, &target, &IkOptions { locked: vec![6], ..IkOptions::default() });
    assert!(sol.converged, "{sol:?}");
    assert_eq!(sol.joints[6], start[6], "a locked joint must not move");
    let p = scene.effector_position(&sol.joints);
    assert!((0..3).all(|i| (p[i] - target.position_m[i]).abs() < 2e-4), "{p:?}");
}

/// The closed-form chain the IK uses against MuJoCo's own kinematics (`effector_pose`,
/// `effector_jacobian`) at random configurations within the limits, both robots.
#[test]
fn closed_form_chain_matches_mujoco() {
    for config in [SceneConfig::panda(), SceneConfig::iiwa(0)] {
        let robot = config.robot;
        let mut scene = Scene::new(config).unwrap();
        let limits = scene.joint_limits().to_vec();
        let n = limits.len();
        let mut rng = Lcg(7);
        let mut columns = vec![[0.0; 6]; n];
        let (mut worst_pose, mut worst_jac) = (0.0f64, 0.0f64);
        for _ in 0..300 {
            let q: Vec<f64> = limits.iter().map(|r| rng.range(r[0], r[1])).collect();
            let (pos, rot) = scene.effector_pose(&q);
            let (jp, jr) = scene.effector_jacobian(&q);
            let (cpos, crot) = scene.chain().pose_and_jacobian(&q, &mut columns);
            assert_eq!(scene.chain().pose(&q), (cpos, crot));
            assert_eq!(scene.chain().position(&q), cpos);
            for i in 0..3 {
                worst_pose = worst_pose.max((pos[i] - cpos[i]).abs());
            }
            for i in 0..9 {
                worst_pose = worst_pose.max((rot[i] - crot[i]).abs());
            }
            for r in 0..3 {
                for (c, col) in columns.iter().enumerate() {
                    worst_jac = worst_jac.max((jp[r * n + c] - col[r]).abs()).max((jr[r * n + c] - col[3 + r]).abs());
                }
            }
        }
        assert!(worst_pose < 1e-10, "{robot}: chain pose differs from MuJoCo's by {worst_pose:e}");
        assert!(worst_jac < 1e-10, "{robot}: chain Jacobian differs from MuJoCo's by {worst_jac:e}");
        eprintln!("{robot}: chain vs MuJoCo, worst pose {worst_pose:e}, worst Jacobian {worst_jac:e}");
    }
}

/// The chain on an arm with what the two robots lack: joints off the body origin, tilted axes,
/// `ref` offsets (qpos0 != 0), a slide joint, two joints on one body and a hinge outside `joints`.
#[test]
fn closed_form_chain_matches_mujoco_on_an_unusual_arm() {
    let mut bodies = String::new();
    let axes = ["0 0 1", "0 1 0", "1 0 0", "0 0 1", "0.3 -0.5 0.8", "1 1 0", "0 0.6 0.8"];
    for i in 1..=7 {
        let kind = if i == 4 { r#"type="slide" range="-0.1 0.2""# } else { r#"range="-2 2""# };
        let reference = if i % 2 == 0 { r#" ref="0.3""# } else { "" };
        bodies.push_str(&format!(
            r#"<body name="l{i}" pos="0.02 -0.01 0.12" quat="0.9 0.1 -0.2 0.3"><inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/><joint name="joint{i}" {kind} axis="{}" pos="0.01 0.03 -0.02"{reference}/>"#,
            axes[i - 1]
        ));
        if i == 3 {
            bodies.push_str(r#"<joint name="extra" axis="0 1 0" pos="0 0.05 0" ref="0.4"/>"#);
        }
    }
    bodies.push_str(r#"<body name="magnet" pos="0 0.01 0.05" quat="0.7 0 0.7 0"><inertial pos="0 0 0" mass="0.1" diaginertia="0.001 0.001 0.001"/><site name="ef" pos="0.01 0.02 0.04" quat="0.8 0.2 0 0.3"/></body>"#);
    bodies.push_str(&"</body>".repeat(7));
    let actuators: String = (1..=7).map(|i| format!(r#"<position name="act{i}" joint="joint{i}" kp="10"/>"#)).collect();
    let mjcf = format!(
        r#"<mujoco><worldbody><body name="base" pos="0.1 0 0.05" quat="0.96 0 0 0.28">{bodies}</body></worldbody><actuator>{actuators}</actuator></mujoco>"#
    );
    let mut scene = Scene::with_robot_mjcf(SceneConfig::iiwa(0), &mjcf).unwrap();
    let limits = scene.joint_limits().to_vec();
    let mut rng = Lcg(3);
    let mut columns = vec![[0.0; 6]; 7];
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let q: Vec<f64> = limits.iter().map(|r| rng.range(r[0], r[1])).collect();
        let (pos, rot) = scene.effector_pose(&q);
        let (jp, jr) = scene.effector_jacobian(&q);
        let (cpos, crot) = scene.chain().pose_and_jacobian(&q, &mut columns);
        worst = (0..3)
            .map(|i| (pos[i] - cpos[i]).abs())
            .chain((0..9).map(|i| (rot[i] - crot[i]).abs()))
            .fold(worst, f64::max);
        for r in 0..3 {
            for (c, col) in columns.iter().enumerate() {
                worst = worst.max((jp[r * 7 + c] - col[r]).abs()).max((jr[r * 7 + c] - col[3 + r]).abs());
            }
        }
    }
    assert!(worst < 1e-10, "chain differs from MuJoCo by {worst:e}");
    eprintln!("unusual arm: chain vs MuJoCo, worst {worst:e}");
}
