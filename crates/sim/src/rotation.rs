//! Rotation conventions: quaternions are MuJoCo's `[w, x, y, z]`; Euler angles are the thesis's
//! `[rx, ry, rz]`, extrinsic X-Y-Z (R = Rz(rz) * Ry(ry) * Rx(rx)), PyBullet's convention.

/// Euler `[rx, ry, rz]` (rad) of a unit quaternion `[w, x, y, z]`.
pub fn euler_xyz_from_quat(q: [f64; 4]) -> [f64; 3] {
    euler_xyz_from_mat(&mat_from_quat(q))
}

/// Euler `[rx, ry, rz]` (rad) of a row-major rotation matrix.
pub fn euler_xyz_from_mat(r: &[f64; 9]) -> [f64; 3] {
    // R = Rz Ry Rx  =>  R[2][0] = -sin(ry), R[2][1] = cos(ry) sin(rx), R[2][2] = cos(ry) cos(rx),
    // R[1][0] = sin(rz) cos(ry), R[0][0] = cos(rz) cos(ry).
    let ry = (-r[6]).clamp(-1.0, 1.0).asin();
    let rx = r[7].atan2(r[8]);
    let rz = r[3].atan2(r[0]);
    [rx, ry, rz]
}

/// Row-major rotation matrix of a unit quaternion `[w, x, y, z]`.
pub fn mat_from_quat(q: [f64; 4]) -> [f64; 9] {
    let [w, x, y, z] = q;
    [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    ]
}

/// Quaternion `[w, x, y, z]` of extrinsic X-Y-Z Euler angles.
pub fn quat_from_euler_xyz(e: [f64; 3]) -> [f64; 4] {
    let (sx, cx) = (e[0] * 0.5).sin_cos();
    let (sy, cy) = (e[1] * 0.5).sin_cos();
    let (sz, cz) = (e[2] * 0.5).sin_cos();
    // q = qz * qy * qx
    [cz * cy * cx + sz * sy * sx, cz * cy * sx - sz * sy * cx, cz * sy * cx + sz * cy * sx, sz * cy * cx - cz * sy * sx]
}

/// Hamilton product `a * b`.
pub fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Conjugate (the inverse of a unit quaternion).
pub fn quat_conj(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

/// `R^T v` for a row-major rotation matrix: a world vector expressed in the body frame.
pub fn mat_t_mul_vec(r: &[f64; 9], v: [f64; 3]) -> [f64; 3] {
    [
        r[0] * v[0] + r[3] * v[1] + r[6] * v[2],
        r[1] * v[0] + r[4] * v[1] + r[7] * v[2],
        r[2] * v[0] + r[5] * v[1] + r[8] * v[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_round_trips_through_quaternions() {
        for i in 0..500 {
            let t = i as f64;
            let e = [(t * 0.37).sin() * 3.0, (t * 0.11).cos() * 1.5, (t * 0.23).sin() * 3.1];
            let back = euler_xyz_from_quat(quat_from_euler_xyz(e));
            for k in 0..3 {
                assert!((back[k] - e[k]).abs() < 1e-9, "{e:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn composition_matches_matrices() {
        let a = quat_from_euler_xyz([0.3, -0.2, 1.1]);
        let b = quat_from_euler_xyz([-1.0, 0.5, 0.1]);
        let (ma, mb, mab) = (mat_from_quat(a), mat_from_quat(b), mat_from_quat(quat_mul(a, b)));
        for i in 0..3 {
            for j in 0..3 {
                let prod: f64 = (0..3).map(|k| ma[3 * i + k] * mb[3 * k + j]).sum();
                assert!((prod - mab[3 * i + j]).abs() < 1e-12);
            }
        }
    }
}
