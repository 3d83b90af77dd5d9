//! The trunk's tilt from an IMU, and what it says about the feet.
//!
//! The estimate places the robot by its joints with the root foot flat where the stance fixed
//! it. A foot that rolls onto an edge or lifts is invisible to the joints: the whole robot turns
//! about the edge and the joints do not move. An IMU on the trunk sees it: the vertical it
//! measures (in the trunk's frame) differs from the one the joints imply.
//!
//! # The filter
//! [`TiltFilter`] keeps the world's "up" direction `u` in the IMU body's frame. A vector fixed
//! in the world, seen from a body turning at angular velocity ω (body frame), moves as
//! `u̇ = −ω × u`: each sample turns `u` by the rotation vector `−ω·dt` (the gyro integrated
//! exactly over the step). Gyro bias makes that drift; the accelerometer corrects it: at rest
//! it measures the specific force `+g·u`, so `u` is pulled towards the measured direction by
//! the fraction `dt / (τ + dt)` (a first-order complementary filter of time constant τ: the
//! gyro for what is faster than τ, gravity for what is slower), renormalised. A sample whose
//! specific force is not within `accel_tolerance` of 1 g (a push, an impact) carries more than
//! gravity and corrects nothing. The first sample with a usable accelerometer sets `u`.
//! When the IMU gives its own orientation (roll and pitch of its fusion), that is taken instead
//! ([`ImuMeasurement::roll_pitch`]).
//!
//! # The correction
//! With `R` the IMU body's rotation as the joints place it, the measured up direction in that
//! world is `w = R·u`; the world as it is, seen from the estimate, is turned by the smallest
//! rotation `ΔR` that takes `w` to the vertical (its axis `w × z` is horizontal). Less a dead
//! band (sensor noise and servo compliance are not a rolling foot), `ΔR` turns the robot about
//! the pivot — the point of the soles in support that `ΔR` leaves lowest, the edge the foot
//! rolls on — and a sole point higher than `contact_height` above that pivot no longer
//! touches the floor: the support polygon shrinks to the edge, and the centre of mass moves
//! with the robot. [`TiltCorrection`] does that; the controller applies it to the measured
//! CoM and support polygon — the margin it reports and its balance guard acts on — not to its
//! kinematics nor to its solver's targets (the solver works in the world of its fixed root
//! foot, and the CoM's target stays the centre of the joints' support polygon: an IMU that
//! disagrees with the joints for another reason, frozen or mis-mounted, makes the guard hold
//! the CoM centred instead of chasing a turned polygon).

use aplomb_balance::SupportPolygon;
use aplomb_hal::ContactSet;
use aplomb_model::{BodyId, Data};
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use crate::controller::{Sole, Stance};

/// Standard gravity, m/s².
const G: f64 = 9.80665;

/// How the IMU's tilt is filtered and used.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TiltParams {
    /// Time constant τ of the accelerometer's correction, s.
    pub time_constant: f64,
    /// A specific force further than this fraction of g from 1 g corrects nothing.
    pub accel_tolerance: f64,
    /// A difference between the measured and the implied tilt below this, rad, is not a
    /// rolling foot (it is taken off every correction).
    pub dead_band: f64,
    /// A sole point higher than this above the pivot no longer touches the floor, m.
    pub contact_height: f64,
    /// Without a new sample for this long, s, the tilt is not used.
    pub stale_after: f64,
    /// Take the IMU's own roll and pitch when it gives them, instead of the filter.
    pub use_orientation: bool,
}

impl Default for TiltParams {
    fn default() -> Self {
        Self {
            time_constant: 0.5,
            accel_tolerance: 0.15,
            dead_band: 0.5f64.to_radians(),
            contact_height: 0.003,
            stale_after: 0.1,
            use_orientation: false,
        }
    }
}

impl TiltParams {
    /// Checks every value's range.
    pub fn check(&self) -> Result<(), String> {
        let positive = [
            ("time_constant", self.time_constant),
            ("accel_tolerance", self.accel_tolerance),
            ("contact_height", self.contact_height),
            ("stale_after", self.stale_after),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("tilt.{name} must be > 0, found {v}"));
            }
        }
        if !(self.dead_band.is_finite() && (0.0..0.5).contains(&self.dead_band)) {
            return Err(format!("tilt.dead_band must be in [0, 0.5) rad, found {}", self.dead_band));
        }
        Ok(())
    }
}

/// One IMU sample, in the frame of the body it is fixed on, SI units.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImuMeasurement {
    /// When it was taken, s (the controller's clock).
    pub time: f64,
    /// Angular velocity, rad/s.
    pub angular_velocity: [f64; 3],
    /// Specific force, m/s² (+g along the body's up axis when upright and still).
    pub specific_force: [f64; 3],
    /// The IMU's own roll and pitch, rad (`R = Rz(yaw)·Ry(pitch)·Rx(roll)`), when it has them.
    pub roll_pitch: Option<[f64; 2]>,
}

/// The complementary filter of the module doc: the world's up direction in the IMU body's
/// frame.
#[derive(Clone, Debug, Default)]
pub struct TiltFilter {
    up: Option<Vector3<f64>>,
    last: Option<f64>,
    /// Samples taken.
    pub samples: u64,
    /// Samples whose accelerometer was not used (beyond the tolerance, or not finite).
    pub accel_rejected: u64,
    /// Samples refused (a non-finite value, or time going back).
    pub refused: u64,
}

impl TiltFilter {
    /// Takes one sample.
    pub fn update(&mut self, m: &ImuMeasurement, params: &TiltParams) {
        let finite = m.time.is_finite()
            && m.angular_velocity.iter().chain(&m.specific_force).all(|x| x.is_finite())
            && m.roll_pitch.is_none_or(|rp| rp.iter().all(|x| x.is_finite()));
        if !finite || self.last.is_some_and(|t| m.time < t) {
            self.refused += 1;
            return;
        }
        self.samples += 1;
        let dt = self.last.map_or(0.0, |t| (m.time - t).min(params.stale_after));
        self.last = Some(m.time);
        if let (true, Some([roll, pitch])) = (params.use_orientation, m.roll_pitch) {
            // R = Rz·Ry·Rx: Rᵀ·z = (−sin p, sin r cos p, cos r cos p)
            self.up = Some(Vector3::new(-pitch.sin(), roll.sin() * pitch.cos(), roll.cos() * pitch.cos()));
            return;
        }
        let f = Vector3::from(m.specific_force);
        let gravity = (f.norm() - G).abs() <= params.accel_tolerance * G;
        if !gravity {
            self.accel_rejected += 1;
        }
        let measured = f / f.norm();
        self.up = match self.up {
            None if gravity => Some(measured),
            None => None,
            Some(up) => {
                let turned = Rotation3::new(-Vector3::from(m.angular_velocity) * dt) * up;
                let corrected =
                    if gravity { turned + (measured - turned) * (dt / (params.time_constant + dt)) } else { turned };
                corrected.try_normalize(1e-12).or(Some(turned))
            }
        };
    }

    /// The world's up direction in the IMU body's frame, once known and fresh at `now`.
    pub fn up(&self, now: f64, params: &TiltParams) -> Option<Vector3<f64>> {
        self.up.filter(|_| self.last.is_some_and(|t| now - t <= params.stale_after))
    }

    /// The body's tilt (angle between its up axis and the world's vertical), rad.
    pub fn tilt(&self) -> Option<f64> {
        self.up.map(|u| u.z.clamp(-1.0, 1.0).acos())
    }
}

/// The turn of the estimate that the IMU measures: `ΔR` about `pivot` (module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TiltCorrection {
    /// The rotation, world frame.
    pub rotation: Matrix3<f64>,
    /// The point it turns about (on the floor: the edge the robot rolls on), world frame, m.
    pub pivot: Vector3<f64>,
    /// Its angle, rad (the dead band taken off).
    pub angle: f64,
}

impl TiltCorrection {
    /// The correction that turns the estimate `data` (joints only) so that body `body` has
    /// the measured up direction `up` (body frame); `None` within the dead band. The pivot is
    /// the lowest turned point of the soles in support (of the body origin `root` without
    /// soles).
    pub fn new(
        data: &Data,
        body: BodyId,
        up: &Vector3<f64>,
        soles: &[Sole],
        in_support: &[usize],
        root: BodyId,
        params: &TiltParams,
    ) -> Option<Self> {
        let w = data.body_rotation[body] * up;
        let angle = w.z.clamp(-1.0, 1.0).acos() - params.dead_band;
        if !angle.is_finite() || angle <= 0.0 {
            return None;
        }
        let axis = Unit::try_new(w.cross(&Vector3::z()), 1e-12)?;
        let rotation = Rotation3::from_axis_angle(&axis, angle).into_inner();
        let mut pivot = data.body_position[root];
        let mut lowest = f64::INFINITY;
        for_each_sole_point(data, soles, in_support, |p| {
            let z = (rotation * p).z;
            if z < lowest {
                (lowest, pivot) = (z, *p);
            }
        });
        Some(Self { rotation, pivot, angle })
    }

    /// A world point of the estimate, turned.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.pivot + self.rotation * (p - self.pivot)
    }

    /// A rotation of the estimate (world_from_body), turned.
    pub fn apply_rotation(&self, r: &Matrix3<f64>) -> Matrix3<f64> {
        self.rotation * r
    }

    /// Fills `polygon` with the support of the turned robot: the measured contacts when given
    /// (each at its foot's turned pose), otherwise the points of the soles in support that stay
    /// within `contact_height` of the pivot's height.
    pub fn build_polygon(
        &self,
        polygon: &mut SupportPolygon,
        data: &Data,
        soles: &[Sole],
        in_support: &[usize],
        contacts: Option<&ContactSet>,
        params: &TiltParams,
    ) {
        polygon.clear();
        match contacts {
            Some(contacts) => {
                for c in contacts.as_slice() {
                    let p = Vector3::from(c.position);
                    match c.sole.map(|s| soles.get(s as usize)) {
                        Some(Some(sole)) => polygon.add_point(
                            &self.apply(&(data.body_rotation[sole.body] * p + data.body_position[sole.body])),
                        ),
                        Some(None) => {}
                        // a world contact is where the floor is: it does not turn
                        None => polygon.add_point(&p),
                    }
                }
            }
            None => {
                let floor = self.pivot.z;
                for_each_sole_point(data, soles, in_support, |p| {
                    let turned = self.apply(p);
                    if turned.z <= floor + params.contact_height {
                        polygon.add_point(&turned);
                    }
                });
            }
        }
        polygon.build();
    }
}

fn for_each_sole_point(data: &Data, soles: &[Sole], in_support: &[usize], mut f: impl FnMut(&Vector3<f64>)) {
    for &s in in_support {
        let Some(sole) = soles.get(s) else { continue };
        let (r, t) = (data.body_rotation[sole.body], data.body_position[sole.body]);
        for v in &sole.vertices {
            f(&(r * v + t));
        }
    }
}

/// The controller's IMU: the body it is on, its filter, its parameters and the turned support
/// polygon of the last estimate.
#[derive(Clone, Debug)]
pub(crate) struct Imu {
    pub(crate) body: BodyId,
    pub(crate) filter: TiltFilter,
    pub(crate) params: TiltParams,
    pub(crate) polygon: SupportPolygon,
}

impl Imu {
    /// The support polygon of `stance` turned by `t` (kept for the margin; allocation-free).
    pub(crate) fn turned(
        &mut self,
        t: &TiltCorrection,
        data: &Data,
        soles: &[Sole],
        stance: &Stance,
        contacts: Option<&ContactSet>,
    ) -> &SupportPolygon {
        t.build_polygon(&mut self.polygon, data, soles, &stance.soles, contacts, &self.params);
        &self.polygon
    }

    /// This tick's correction of the estimate `data` in `stance`, when the filter has a fresh
    /// tilt that differs from the joints' by more than the dead band.
    pub(crate) fn correction(&self, data: &Data, soles: &[Sole], stance: &Stance, now: f64) -> Option<TiltCorrection> {
        let up = self.filter.up(now, &self.params)?;
        TiltCorrection::new(data, self.body, &up, soles, &stance.soles, stance.root, &self.params)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trunk turning about x at a constant rate from upright, its IMU still otherwise: the
    /// world's up in the body frame is Rx(θ)ᵀ·z = (0, sin θ, cos θ), θ = ω·t.
    fn sample(t: f64, rate: f64, bias: f64) -> ImuMeasurement {
        let theta = rate * t;
        ImuMeasurement {
            time: t,
            angular_velocity: [rate + bias, 0.0, 0.0],
            specific_force: [0.0, G * theta.sin(), G * theta.cos()],
            roll_pitch: Some([theta, 0.0]),
        }
    }

    #[test]
    fn the_filter_follows_an_analytic_tilt_and_the_accelerometer_bounds_the_gyro_bias() {
        let params = TiltParams::default();
        let (rate, dt) = (0.4, 0.005);
        for bias in [0.0, 0.05] {
            let mut f = TiltFilter::default();
            let mut worst: f64 = 0.0;
            for k in 0..=400 {
                let t = k as f64 * dt;
                f.update(&sample(t, rate, bias), &params);
                let truth = Vector3::new(0.0, (rate * t).sin(), (rate * t).cos());
                let up = f.up(t, &params).unwrap();
                worst = worst.max((up - truth).norm()); // the chord: the angle to first order
            }
            // without bias: exact integration and a consistent accelerometer
            // with 0.05 rad/s of bias: the steady error of a first-order filter is bias·τ
            let bound = if bias == 0.0 { 1e-9 } else { bias * params.time_constant * (1.0 + 1e-9) };
            assert!(worst <= bound, "bias {bias}: worst error {worst} rad > {bound}");
            assert!((f.tilt().unwrap() - rate * 2.0).abs() <= bound.max(1e-9));
        }
    }

    #[test]
    fn a_push_is_not_taken_for_gravity_and_a_gyro_alone_carries_the_tilt() {
        let params = TiltParams::default();
        let mut f = TiltFilter::default();
        f.update(&sample(0.0, 0.0, 0.0), &params);
        // 0.2 s turning at 1 rad/s while the accelerometer reads a 2 g push along y
        for k in 1..=40 {
            let t = k as f64 * 0.005;
            let mut m = sample(t, 1.0, 0.0);
            m.specific_force = [0.0, 2.0 * G, 0.0];
            f.update(&m, &params);
        }
        assert_eq!(f.accel_rejected, 40);
        assert!((f.tilt().unwrap() - 0.2).abs() < 1e-9, "{:?}", f.tilt());
        // stale after 0.1 s without a sample
        assert!(f.up(0.2 + 0.11, &params).is_none());
        // a non-finite sample is refused, not integrated
        f.update(
            &ImuMeasurement { time: 0.3, angular_velocity: [f64::NAN, 0.0, 0.0], ..sample(0.3, 0.0, 0.0) },
            &params,
        );
        assert_eq!(f.refused, 1);
        assert!((f.tilt().unwrap() - 0.2).abs() < 1e-9);
    }

    #[test]
    fn the_imu_s_own_orientation_is_taken_when_asked() {
        let params = TiltParams { use_orientation: true, ..TiltParams::default() };
        let mut f = TiltFilter::default();
        let (roll, pitch) = (0.1f64, -0.2f64);
        f.update(
            &ImuMeasurement {
                time: 0.0,
                specific_force: [0.0, 0.0, G],
                roll_pitch: Some([roll, pitch]),
                ..Default::default()
            },
            &params,
        );
        let r = Rotation3::from_euler_angles(roll, pitch, 0.3);
        let truth = r.inverse() * Vector3::z();
        assert!((f.up(0.0, &params).unwrap() - truth).norm() < 1e-12);
    }
}
