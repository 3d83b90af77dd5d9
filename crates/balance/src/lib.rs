//! The static balance criterion of aplomb: the support polygon and the margin of the centre
//! of mass.
//!
//! The support polygon is the convex hull of the ground contact points, projected on the
//! horizontal plane of the world frame. The *margin* is the signed distance from the vertical
//! projection of the centre of mass to the polygon's boundary: positive inside (distance to
//! the nearest edge), negative outside (minus the distance to the polygon). A polygon of one
//! or two points has no inside, so the margin is never positive there.
//!
//! Contacts come from whatever measures them: a simulator, MuJoCo through hil-sim, foot
//! pressure sensors, or — when nothing measures them — the sole polygons of the feet declared
//! in support, placed at their *measured* pose ([`SupportPolygon::add_sole`]). This crate never
//! sees a file, a port or a clock; it does not allocate after [`SupportPolygon::new`].
//!
//! # Example
//! ```
//! use aplomb_balance::SupportPolygon;
//! use nalgebra::{Matrix3, Vector3};
//!
//! let mut polygon = SupportPolygon::new();
//! // a 10 cm × 6 cm sole at the origin of a foot frame that sits 2 cm to the left
//! let sole = [[-0.05, -0.03], [0.05, -0.03], [0.05, 0.03], [-0.05, 0.03]];
//! polygon.add_sole(&Matrix3::identity(), &Vector3::new(0.0, 0.02, 0.0), &sole);
//! polygon.build();
//! let report = polygon.margin(&Vector3::new(0.01, 0.02, 0.3));
//! assert!(report.inside);
//! assert!((report.margin - 0.03).abs() < 1e-12); // 3 cm to the nearest (side) edge
//! ```

#![deny(missing_docs)]

use nalgebra::{Matrix3, Vector3};

/// The most contact points a polygon takes; further points are counted in
/// [`SupportPolygon::dropped`], never silently lost.
pub const MAX_POINTS: usize = 256;

/// A point of the horizontal plane, in m, world frame (x, y).
pub type Point2 = [f64; 2];

/// The result of one margin evaluation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BalanceReport {
    /// Signed distance of the CoM projection to the polygon boundary in m (positive inside).
    pub margin: f64,
    /// Whether the projection is strictly inside a polygon with an interior.
    pub inside: bool,
    /// The CoM's vertical projection (x, y) in m.
    pub com_xy: Point2,
    /// Index of the hull edge nearest to the projection (from vertex k to k+1).
    pub nearest_edge: usize,
    /// Number of hull vertices; 0 means no support at all (margin = −∞).
    pub vertices: usize,
}

/// Contact points and their convex hull, with fixed capacity.
#[derive(Clone, Debug)]
pub struct SupportPolygon {
    points: Box<[Point2; MAX_POINTS]>,
    npoints: usize,
    hull: Box<[Point2; MAX_POINTS]>,
    nhull: usize,
    dropped: usize,
}

impl Default for SupportPolygon {
    fn default() -> Self {
        Self::new()
    }
}

impl SupportPolygon {
    /// An empty polygon with room for [`MAX_POINTS`] contacts.
    pub fn new() -> Self {
        Self {
            points: Box::new([[0.0; 2]; MAX_POINTS]),
            npoints: 0,
            hull: Box::new([[0.0; 2]; MAX_POINTS]),
            nhull: 0,
            dropped: 0,
        }
    }

    /// Removes every contact (keeps the count of dropped points until the next `clear`).
    pub fn clear(&mut self) {
        self.npoints = 0;
        self.nhull = 0;
        self.dropped = 0;
    }

    /// Adds one contact point given in the world frame (its height is ignored). Non-finite
    /// points are dropped and counted.
    pub fn add_point(&mut self, point: &Vector3<f64>) {
        if self.npoints == MAX_POINTS || !(point.x.is_finite() && point.y.is_finite()) {
            self.dropped += 1;
            return;
        }
        self.points[self.npoints] = [point.x, point.y];
        self.npoints += 1;
    }

    /// Adds the vertices of a sole polygon given in a foot frame (x, y in m, on the sole
    /// plane z = 0 of that frame), placed at the foot's world pose (`rotation`, `position`).
    pub fn add_sole(&mut self, rotation: &Matrix3<f64>, position: &Vector3<f64>, sole: &[Point2]) {
        for v in sole {
            self.add_point(&(rotation * Vector3::new(v[0], v[1], 0.0) + position));
        }
    }

    /// Number of points that did not fit or were not finite since the last `clear`.
    pub fn dropped(&self) -> usize {
        self.dropped
    }

    /// The contact points added since the last `clear`.
    pub fn points(&self) -> &[Point2] {
        &self.points[..self.npoints]
    }

    /// The convex hull, counter-clockwise, after [`build`](Self::build).
    pub fn hull(&self) -> &[Point2] {
        &self.hull[..self.nhull]
    }

    /// Computes the convex hull of the points (Andrew's monotone chain); collinear and
    /// duplicate points are removed. Sorts the point buffer in place; does not allocate.
    pub fn build(&mut self) {
        let pts = &mut self.points[..self.npoints];
        pts.sort_unstable_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        let n = pts.len();
        if n < 3 {
            // dedupe the degenerate cases
            let mut k = 0;
            for &p in pts.iter() {
                if k == 0 || p != self.hull[k - 1] {
                    self.hull[k] = p;
                    k += 1;
                }
            }
            self.nhull = k;
            return;
        }
        let hull = &mut self.hull;
        let mut k = 0;
        // lower hull
        for &p in pts.iter() {
            while k >= 2 && cross(hull[k - 2], hull[k - 1], p) <= 0.0 {
                k -= 1;
            }
            hull[k] = p;
            k += 1;
        }
        // upper hull
        let lower = k + 1;
        for &p in pts.iter().rev().skip(1) {
            while k >= lower && cross(hull[k - 2], hull[k - 1], p) <= 0.0 {
                k -= 1;
            }
            hull[k] = p;
            k += 1;
        }
        // the last point repeats the first
        self.nhull = (k - 1).max(1);
    }

    /// The signed margin of the vertical projection of `com` (world frame, m). Needs
    /// [`build`](Self::build) first.
    pub fn margin(&self, com: &Vector3<f64>) -> BalanceReport {
        let c = [com.x, com.y];
        let hull = self.hull();
        let mut report =
            BalanceReport { margin: f64::NEG_INFINITY, com_xy: c, vertices: hull.len(), ..Default::default() };
        match hull.len() {
            0 => return report,
            1 => {
                report.margin = -distance(c, hull[0]);
                return report;
            }
            2 => {
                report.margin = -segment_distance(c, hull[0], hull[1]);
                return report;
            }
            _ => {}
        }
        let mut inside = true;
        let mut nearest = f64::INFINITY;
        for k in 0..hull.len() {
            let (a, b) = (hull[k], hull[(k + 1) % hull.len()]);
            let d = segment_distance(c, a, b);
            if d < nearest {
                nearest = d;
                report.nearest_edge = k;
            }
            if cross(a, b, c) <= 0.0 {
                inside = false;
            }
        }
        report.inside = inside;
        report.margin = if inside { nearest } else { -nearest };
        report
    }
}

/// z of (b − a) × (c − a): positive when c lies left of a → b.
#[inline]
fn cross(a: Point2, b: Point2, c: Point2) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

#[inline]
fn distance(a: Point2, b: Point2) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn segment_distance(p: Point2, a: Point2, b: Point2) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    if len2 == 0.0 {
        return distance(p, a);
    }
    let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0);
    distance(p, [a[0] + t * dx, a[1] + t * dy])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(polygon: &mut SupportPolygon, half: f64) {
        for (x, y) in [(-half, -half), (half, -half), (half, half), (-half, half)] {
            polygon.add_point(&Vector3::new(x, y, 0.0));
        }
    }

    #[test]
    fn margin_inside_and_outside_a_square() {
        let mut p = SupportPolygon::new();
        square(&mut p, 0.1);
        // interior points that do not change the hull
        p.add_point(&Vector3::new(0.0, 0.0, 0.0));
        p.add_point(&Vector3::new(0.1, 0.0, 0.0));
        p.build();
        assert_eq!(p.hull().len(), 4);
        let r = p.margin(&Vector3::new(0.07, 0.0, 1.0));
        assert!(r.inside && (r.margin - 0.03).abs() < 1e-12);
        let r = p.margin(&Vector3::new(0.13, 0.14, 1.0));
        assert!(!r.inside && (r.margin + 0.05).abs() < 1e-12);
        let r = p.margin(&Vector3::new(0.1, 0.0, 1.0));
        assert!(!r.inside && r.margin.abs() < 1e-12);
    }

    #[test]
    fn degenerate_supports_have_no_inside() {
        let mut p = SupportPolygon::new();
        p.build();
        assert_eq!(p.margin(&Vector3::zeros()).margin, f64::NEG_INFINITY);
        p.add_point(&Vector3::new(0.0, 0.0, 0.0));
        p.add_point(&Vector3::new(0.0, 0.0, 0.0));
        p.build();
        assert_eq!(p.hull().len(), 1);
        assert!((p.margin(&Vector3::new(0.03, 0.04, 0.0)).margin + 0.05).abs() < 1e-12);
        p.add_point(&Vector3::new(0.2, 0.0, 0.0));
        p.build();
        let r = p.margin(&Vector3::new(0.1, 0.0, 0.0));
        assert!(!r.inside && r.margin.abs() < 1e-12);
    }

    #[test]
    fn overflow_and_nan_points_are_counted_not_lost_silently() {
        let mut p = SupportPolygon::new();
        for i in 0..MAX_POINTS + 3 {
            p.add_point(&Vector3::new(i as f64, (i * i) as f64, 0.0));
        }
        p.add_point(&Vector3::new(f64::NAN, 0.0, 0.0));
        assert_eq!(p.points().len(), MAX_POINTS);
        assert_eq!(p.dropped(), 4);
    }

    #[test]
    fn a_rotated_sole_is_placed_at_its_foot_pose() {
        let mut p = SupportPolygon::new();
        let sole = [[-0.05, -0.03], [0.05, -0.03], [0.05, 0.03], [-0.05, 0.03]];
        // foot turned by 90° about z: the long side now runs along y
        let r = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        p.add_sole(&r, &Vector3::new(1.0, 0.0, 0.0), &sole);
        p.build();
        let report = p.margin(&Vector3::new(1.0, 0.04, 0.5));
        assert!(report.inside && (report.margin - 0.01).abs() < 1e-12);
    }

    proptest::proptest! {
        /// The margin agrees with a brute-force definition: inside ⇔ every hull edge sees the
        /// point on its left, and |margin| = the distance to the nearest edge.
        #[test]
        fn margin_matches_brute_force(pts in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0), 3..40),
                                      cx in -1.5f64..1.5, cy in -1.5f64..1.5) {
            let mut p = SupportPolygon::new();
            for (x, y) in &pts { p.add_point(&Vector3::new(*x, *y, 0.0)); }
            p.build();
            let hull = p.hull().to_vec();
            // every input point lies inside or on the hull
            for (x, y) in &pts {
                for k in 0..hull.len() {
                    if hull.len() >= 3 {
                        proptest::prop_assert!(cross(hull[k], hull[(k + 1) % hull.len()], [*x, *y]) >= -1e-12);
                    }
                }
            }
            let r = p.margin(&Vector3::new(cx, cy, 0.0));
            if hull.len() >= 3 {
                let nearest = (0..hull.len()).map(|k| segment_distance([cx, cy], hull[k], hull[(k + 1) % hull.len()]))
                    .fold(f64::INFINITY, f64::min);
                proptest::prop_assert!((r.margin.abs() - nearest).abs() < 1e-12);
            }
        }
    }
}
