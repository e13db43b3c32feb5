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
