//! The synchronous controller of aplomb.
//!
//! One [`Controller::tick`] is sense → start → estimate → solve (its targets first) → act →
//! record, each phase a method, in that order in `controller.rs`:
//! - **sense**: one group read per bus; every servo's reading is fresh data or a recorded
//!   error, never a stale value taken for fresh. A position is taken only when it is finite
//!   and within `reading_tolerance` of the joint's range (beyond it is a calibration error or
//!   a garbled reply, [`Event::OutOfRange`]); fault flags and repeated bus failures start the
//!   fault policy; a joint older than the watchdog's `stale_timeout` holds the robot;
//! - **start**: nothing is commanded until every servo has answered; then the measured pose
//!   (inside the range less its margin) is commanded, torque goes on where it was off, and the
//!   soft start ramps from there. A measured joint more than one step outside that range is
//!   refused ([`Event::StartRefused`]): nothing moves and torque is not touched;
//! - **estimate**: forward kinematics and centre of mass from the *measured* joints (never
//!   from the last command), the support polygon from measured contacts when the backend has
//!   them (a foot-sensor board's contacts are in their foot's frame and placed at its
//!   measured pose), otherwise from the soles of the stance at their measured pose, the
//!   margin, and the gravity torques (in double support the held foot carries its share of
//!   the weight by the lever rule on the CoM, or none when the measured contacts leave it
//!   unloaded; not by the measured split, since in a closed chain of servos the compensation
//!   itself sets the split and reading it back only echoes the last command); with a trunk IMU
//!   ([`Controller::attach_imu`], module [`tilt`]) the CoM and the support turn by the tilt
//!   the IMU measures beyond the one the joints imply (a rolling or lifting root foot); and the margin
//!   of the *extrapolated* CoM: ξ = c + ċ/ω₀ with ω₀ = √(g/h), ċ the estimated CoM's
//!   finite-difference velocity through a first-order low-pass (`velocity_filter`), h the
//!   CoM's height above the root sole. For an inverted pendulum on its support, ξ is the
//!   point the CoM comes to rest over if the support's centre of pressure is put there: with ξ
//!   inside the polygon the CoM can be stopped inside, with ξ outside it cannot (Hof,
//!   Gazendam & Sinke, *The condition for dynamic stability*, J. Biomech. 38, 2005). The
//!   static margin is blind to a CoM moving fast towards an edge until it is there;
//! - **targets**: with the guard on, a CoM target closer than `com_target_margin` plus the
//!   lead |ξ − c| to the edge of the stance's soles (at their measured pose; not of the
//!   measured contacts, which shrink towards the edge as a foot starts to roll and would pull
//!   the target out with them) is moved inside towards the soles' centre
//!   ([`Event::ComTargetClamped`]): a target beyond the edge is never asked of the solver, and
//!   a CoM moving fast is held back further, which slows it before the edge;
//! - **solve**: the priority cascade (held feet > locks > reach > centre of mass, or held
//!   feet > locks > centre of mass > trunk tilt > reach while the balance guard is engaged —
//!   the paper's eq. 16 and 17 orderings) from the measured posture, a few iterations per
//!   tick, posture attraction in the null space. The guard engages when the margin — the
//!   smaller of the static and the extrapolated one (`extrapolate`), or the static margin the
//!   reach-first solution would have — falls low, or when that
//!   solution would tilt the trunk (the root link) beyond a limit: with the CoM alone above
//!   it, a reach far beyond the robot still folds the trunk over in the CoM's null space (the
//!   CoM held, the robot on its feet, the trunk at 90°), so the guard also holds the trunk's
//!   tilt within the limit ([`GuardParams`]). The second ordering is solved only when it can
//!   change the answer;
//! - **act**: the command of the mode (solution plus servo sag compensation — gravity torque
//!   divided by the servo stiffness — through the soft start; the ramp to rest; the last
//!   command while holding), then the limits every command passes — no NaN, within
//!   `max_lead` of the measured position, within one step of the last command (velocity
//!   limit and `max_step`), inside the joint range less its margin — and one group write per
//!   bus, or torque off at the end of the policy;
//! - **record**: the [`TickRecord`] of it all, every buffer sized when the controller is built.
//!
//! It is not a scheduler (that is `aplomb-runtime`, which calls `tick` at a fixed rate), it
//! names no backend (it drives any [`Bus`], which every `aplomb_hal::ServoBus` is), and it
//! never allocates inside a tick.
//!
//! Calibration (zero offset, direction, gear ratio) lives in the backends, which report joint
//! radians; the controller's joint ↔ servo map ([`JointServo`]) routes joints to bus slots and
//! carries each servo's stiffness for sag compensation.
//!
//! # Example
//! ```
//! use aplomb_control::*;
//! use aplomb_hal_sim::{ServoParams, SimBus, SimParams};
//! use aplomb_model::*;
//! use nalgebra::{Isometry3, Vector3};
//!
//! // a one-joint arm on one simulated servo
//! let mut spec = ModelSpec { name: "arm".into(), ..Default::default() };
//! spec.bodies.push(BodySpec::fixed("base", None, Isometry3::identity()));
//! let mut link = BodySpec::fixed("link", Some("base"), Isometry3::identity());
//! link.joint = JointSpec::revolute("shoulder", Vector3::y()).with_limits(-2.0, 2.0);
//! link.inertial = Inertial::point(0.2, Vector3::new(0.1, 0.0, 0.0));
//! spec.bodies.push(link);
//! let model = spec.compile().unwrap();
//! let tip = model.body("link").unwrap();
//!
//! let spec = ControllerSpec {
//!     joints: vec![JointServo { bus: 0, slot: 0, stiffness: Some(21.1) }],
//!     bus_sizes: vec![1],
//!     soles: vec![],
//!     stances: vec![Stance { name: "base".into(), root: 0, held: vec![], soles: vec![] }],
//!     effectors: vec![Effector { name: "tip".into(), body: tip, point: Vector3::new(0.2, 0.0, 0.0) }],
//!     rest: vec![0.0],
//!     balance: false,
//!     params: ControlParams::default(),
//! };
//! let mut controller = Controller::new(model, spec).unwrap();
//! let mut bus = SimBus::uniform(SimParams::default(), &[1], ServoParams::default()).unwrap();
//! controller.set_effector_target(0, Some(Vector3::new(0.1, 0.0, -0.1732)));
//! for tick in 0..1500 {
//!     let record = controller.tick(&mut [&mut bus], None, tick as f64 * 0.002);
//!     assert!(record.q_command[0].abs() <= 2.0);
//!     bus.step(0.002, &[0.0]).unwrap();
//! }
//! let error = controller.record().reach_error[0];
//! assert!(error < 2e-3, "reach error {error}");
//! ```

#![deny(missing_docs)]

mod bus;
mod controller;
mod levels;
mod params;
mod record;
mod support;
pub mod tilt;

pub use bus::Bus;
pub use controller::{smoothstep, ControlError, Controller, ControllerSpec, Effector, JointServo, Sole, Stance};
pub use params::{ControlParams, FaultPolicy, GuardParams, SafetyParams};
pub use record::{Event, HoldReason, Mode, TickRecord, MAX_EVENTS};
pub use tilt::{ImuMeasurement, TiltCorrection, TiltFilter, TiltParams};
