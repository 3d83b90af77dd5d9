//! Geometry of the support: the polygon from contacts or soles, how the feet share the
//! weight, the trunk's tilt.

use aplomb_balance::SupportPolygon;
use aplomb_hal::{Contact, ContactSet};
use aplomb_model::{lever_share, BodyId, Data};
use nalgebra::{Matrix3, Rotation3, Unit, Vector2, Vector3};

use crate::controller::Sole;

/// Fills `polygon` with the support of this tick: the measured contacts when there is a
/// sensor (a foot-sensor board's contact, in its sole's foot frame, placed at the measured
/// pose of that foot; a sole index beyond `soles` is left out), otherwise the soles in
/// support at their measured pose. No contacts measured is no support (a lifted or falling
/// robot), not a reason to trust the soles.
pub(crate) fn build_polygon(
    polygon: &mut SupportPolygon,
    data: &Data,
    soles: &[Sole],
    in_support: &[usize],
    contacts: Option<&ContactSet>,
) {
    polygon.clear();
    match contacts {
        Some(contacts) => {
            for c in contacts.as_slice() {
                let p = Vector3::from(c.position);
                match c.sole.map(|s| soles.get(s as usize)) {
                    Some(Some(sole)) => {
                        polygon.add_point(&(data.body_rotation[sole.body] * p + data.body_position[sole.body]))
                    }
                    Some(None) => {}
                    None => polygon.add_point(&p),
                }
            }
        }
        None => {
            for &s in in_support {
                let sole = &soles[s];
                let (r, p) = (data.body_rotation[sole.body], data.body_position[sole.body]);
                for v in &sole.vertices {
                    polygon.add_point(&(r * v + p));
                }
            }
        }
    }
    polygon.build();
}

/// How much of the weight the held foot `held` carries, and where (world frame), with the
/// tree rooted at `root`: when measured contacts load only one of the two feet, that foot
/// carries it all (a contact in a sole's frame belongs to that sole's foot, one in the world
/// frame to the foot with the nearer sole corner; with forces measured, a contact must carry
/// some); otherwise the lever rule on the CoM between the centres of the root and held soles,
/// each foot's centre of pressure moved off its sole's centre by the CoM's offset from the
/// line between them, so that the two supports hold the CoM without internal moments.
///
/// The contacts say whether the held foot is loaded, not how much: in a closed chain of
/// compliant servos the sag compensation itself sets how the weight is shared (the posture it
/// commands is consistent with any split, and the floor then carries the split it was
/// computed for), so a split read back from the feet's forces is the last command's echo — it
/// stays where it is and drifts, and one far from the lever rule puts the root foot's centre
/// of pressure past its edge and rolls the foot. Needs the estimate's kinematics and CoM.
pub(crate) fn held_share(
    data: &Data,
    soles: &[Sole],
    root: BodyId,
    held: BodyId,
    contacts: Option<&ContactSet>,
) -> (f64, Vector3<f64>) {
    let sole_of = |body: BodyId| soles.iter().find(|s| s.body == body).filter(|s| !s.vertices.is_empty());
    let centre = |body: BodyId| {
        let (r, p) = (data.body_rotation[body], data.body_position[body]);
        match sole_of(body) {
            Some(s) => r * (s.vertices.iter().sum::<Vector3<f64>>() / s.vertices.len() as f64) + p,
            None => p,
        }
    };
    let (held_centre, root_centre) = (centre(held), centre(root));
    if let Some(contacts) = contacts {
        // top-view distance of a world point to a foot's sole corners (its origin without a sole)
        let distance = |body: BodyId, p: &Vector3<f64>| {
            let (r, t) = (data.body_rotation[body], data.body_position[body]);
            match sole_of(body) {
                Some(s) => s.vertices.iter().map(|v| (r * v + t - p).xy().norm()).fold(f64::INFINITY, f64::min),
                None => (t - p).xy().norm(),
            }
        };
        let on_held = |c: &Contact| match c.sole.and_then(|s| soles.get(s as usize)) {
            Some(sole) => sole.body == held,
            None => {
                let p = Vector3::from(c.position);
                distance(held, &p) < distance(root, &p)
            }
        };
        // with forces measured, a contact that carries nothing does not load its foot
        let forces = contacts.as_slice().iter().any(|c| c.normal_force > 0.0);
        let (mut held_loaded, mut root_loaded) = (false, false);
        for c in contacts.as_slice().iter().filter(|c| c.normal_force > 0.0 || !forces) {
            if on_held(c) {
                held_loaded = true;
            } else {
                root_loaded = true;
            }
        }
        match (held_loaded, root_loaded) {
            (false, true) => return (0.0, held_centre),
            (true, false) => return (1.0, Vector3::new(data.com.x, data.com.y, held_centre.z)),
            _ => {}
        }
    }
    let share = lever_share(&data.com, &root_centre, &held_centre);
    // the CoM's horizontal offset from the point of the line the share puts it at
    let on_line = root_centre + share * (held_centre - root_centre);
    let offset = Vector3::new(data.com.x - on_line.x, data.com.y - on_line.y, 0.0);
    (share, held_centre + offset)
}

/// Angle between a body's z axis and the world's vertical, rad.
pub(crate) fn tilt(rotation: &Matrix3<f64>) -> f64 {
    rotation[(2, 2)].clamp(-1.0, 1.0).acos()
}

/// The rotation `rotation` would have with its tilt brought down to `cap` (turned about the
/// horizontal axis that tilts it, yaw kept); `rotation` itself when it tilts less. As a
/// target of an orientation task on the tilt axes it holds the attitude inside the cap and
/// brings it back to the cap from beyond.
pub(crate) fn capped_tilt(rotation: &Matrix3<f64>, cap: f64) -> Matrix3<f64> {
    let z = rotation.column(2).into_owned();
    let excess = tilt(rotation) - cap;
    match z.cross(&Vector3::z()).try_normalize(1e-9) {
        Some(axis) if excess > 0.0 => {
            Rotation3::from_axis_angle(&Unit::new_unchecked(axis), excess).into_inner() * rotation
        }
        _ => *rotation,
    }
}

/// Area centroid of a convex polygon's hull (the vertex mean for a degenerate hull).
pub(crate) fn polygon_centre(hull: &[[f64; 2]]) -> Vector2<f64> {
    let n = hull.len();
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (p, q) = (hull[i], hull[(i + 1) % n]);
        let w = p[0] * q[1] - q[0] * p[1];
        a += w;
        cx += (p[0] + q[0]) * w;
        cy += (p[1] + q[1]) * w;
    }
    if a.abs() > 1e-12 {
        Vector2::new(cx / (3.0 * a), cy / (3.0 * a))
    } else {
        let s = hull.iter().fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
        Vector2::new(s[0] / n as f64, s[1] / n as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_capped_tilt_keeps_the_lean_direction_and_the_heading() {
        let cap = 22f64.to_radians();
        // yawed 40°, then leaning 35° about a horizontal axis at 70° from x
        let axis = Unit::new_normalize(Vector3::new(70f64.to_radians().cos(), 70f64.to_radians().sin(), 0.0));
        let lean = Rotation3::from_axis_angle(&axis, 35f64.to_radians());
        let r = (lean * Rotation3::from_axis_angle(&Vector3::z_axis(), 40f64.to_radians())).into_inner();
        let capped = capped_tilt(&r, cap);
        assert!((tilt(&capped) - cap).abs() < 1e-12, "tilt {}", tilt(&capped).to_degrees());
        // the z axis leans the same way (same azimuth), only less
        let (z0, z1) = (r.column(2), capped.column(2));
        assert!((z0.y.atan2(z0.x) - z1.y.atan2(z1.x)).abs() < 1e-12);
        // undoing the lean leaves the same yaw either way
        let upright = |m: &Matrix3<f64>| capped_tilt(m, 0.0);
        assert!((upright(&r) - upright(&capped)).norm() < 1e-12);
        // inside the cap: unchanged; upright: unchanged
        let small = Rotation3::from_axis_angle(&axis, 10f64.to_radians()).into_inner();
        assert_eq!(capped_tilt(&small, cap), small);
        assert_eq!(capped_tilt(&Matrix3::identity(), 0.0), Matrix3::identity());
    }

    #[test]
    fn the_centre_of_a_polygon_is_its_area_centroid_not_its_vertex_mean() {
        // a quadrilateral whose vertices crowd one end: the vertex mean is (0.75, 0.25)
        let hull = [[0.0, 0.0], [1.0, 0.0], [1.0, 0.5], [1.0, 0.5 + 1e-3]];
        let c = polygon_centre(&[[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]]);
        assert!((c - Vector2::new(1.0, 0.5)).norm() < 1e-12);
        let t = polygon_centre(&hull);
        // a near-triangle: its centroid is at two thirds of the way along x
        assert!((t.x - 2.0 / 3.0).abs() < 1e-3, "{t:?}");
        // degenerate: two points give their midpoint
        let d = polygon_centre(&[[0.0, 0.0], [1.0, 1.0]]);
        assert!((d - Vector2::new(0.5, 0.5)).norm() < 1e-12);
    }
}
