//! Orientation forms shared by the loaders.

use nalgebra::{Matrix3, Quaternion, Rotation3, Unit, UnitQuaternion, Vector3};

/// URDF roll-pitch-yaw: R = Rz(yaw)·Ry(pitch)·Rx(roll).
pub(crate) fn from_rpy(rpy: [f64; 3]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2])
}

/// A quaternion `[w, x, y, z]` (MuJoCo order), normalised; `None` when its norm is ~0 or not finite.
pub(crate) fn from_wxyz(q: [f64; 4]) -> Option<UnitQuaternion<f64>> {
    let quat = Quaternion::new(q[0], q[1], q[2], q[3]);
    let n = quat.norm();
    (n.is_finite() && n > 1e-12).then(|| UnitQuaternion::from_quaternion(quat))
}

/// `[w, x, y, z]` of a unit quaternion.
pub(crate) fn to_wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// Rotation by `angle` (rad) about `axis`; `None` for a zero axis.
pub(crate) fn from_axis_angle(axis: Vector3<f64>, angle: f64) -> Option<UnitQuaternion<f64>> {
    let n = axis.norm();
    (n.is_finite() && n > 1e-12).then(|| UnitQuaternion::from_axis_angle(&Unit::new_unchecked(axis / n), angle))
}

/// MJCF `xyaxes`: the frame's x axis and (orthogonalised) y axis in the parent frame.
pub(crate) fn from_xyaxes(v: [f64; 6]) -> Option<UnitQuaternion<f64>> {
    let x = Vector3::new(v[0], v[1], v[2]);
    let y0 = Vector3::new(v[3], v[4], v[5]);
    let xn = x.try_normalize(1e-12)?;
    let y = (y0 - xn * xn.dot(&y0)).try_normalize(1e-12)?;
    let z = xn.cross(&y);
    let m = Matrix3::from_columns(&[xn, y, z]);
    Some(UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)))
}

/// MJCF `zaxis`: the minimal rotation taking (0, 0, 1) to `z`.
pub(crate) fn from_zaxis(z: [f64; 3]) -> Option<UnitQuaternion<f64>> {
    let zn = Vector3::new(z[0], z[1], z[2]).try_normalize(1e-12)?;
    Some(UnitQuaternion::rotation_between(&Vector3::z(), &zn).unwrap_or_else(|| {
        // opposite: half turn about x
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    }))
}

/// MJCF `euler` with sequence `seq` (3 letters of xyzXYZ: lower case = intrinsic, moving
/// axes; upper case = extrinsic, fixed axes), angles in rad.
pub(crate) fn from_euler_seq(angles: [f64; 3], seq: &str) -> Option<UnitQuaternion<f64>> {
    let bytes = seq.as_bytes();
    if bytes.len() != 3 {
        return None;
    }
    let mut q = UnitQuaternion::identity();
    for (k, &c) in bytes.iter().enumerate() {
        let axis = match c.to_ascii_lowercase() {
            b'x' => Vector3::x_axis(),
            b'y' => Vector3::y_axis(),
            b'z' => Vector3::z_axis(),
            _ => return None,
        };
        let r = UnitQuaternion::from_axis_angle(&axis, angles[k]);
        // intrinsic: post-multiply (rotate about the moving axis); extrinsic: pre-multiply
        q = if c.is_ascii_lowercase() { q * r } else { r * q };
    }
    Some(q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn rpy_is_fixed_axis_x_then_y_then_z() {
        let rpy = [0.3, -0.2, 0.7];
        let by_hand = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.7)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), -0.2)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), 0.3);
        assert!((from_rpy(rpy).to_rotation_matrix().matrix() - by_hand.matrix()).amax() < 1e-12);
        // the same as MJCF extrinsic XYZ and intrinsic zyx
        let a = from_euler_seq(rpy, "XYZ").unwrap();
        let b = from_euler_seq([0.7, -0.2, 0.3], "zyx").unwrap();
        assert!(a.angle_to(&from_rpy(rpy)) < 1e-12);
        assert!(b.angle_to(&from_rpy(rpy)) < 1e-12);
    }

    #[test]
    fn xyaxes_and_zaxis_build_the_frames_they_name() {
        // x → y, y → -x: a quarter turn about z
        let q = from_xyaxes([0.0, 1.0, 0.0, -1.0, 0.0, 0.0]).unwrap();
        assert!(q.angle_to(&UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2)) < 1e-12);
        let z = from_zaxis([1.0, 0.0, 0.0]).unwrap() * Vector3::z();
        assert!((z - Vector3::x()).norm() < 1e-12);
        let flipped = from_zaxis([0.0, 0.0, -2.0]).unwrap() * Vector3::z();
        assert!((flipped + Vector3::z()).norm() < 1e-12);
        assert!(from_wxyz([0.0; 4]).is_none());
    }
}
