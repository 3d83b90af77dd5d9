//! Simulated position servos behind aplomb's servo-bus trait.
//!
//! `aplomb-hal-sim` is the in-process backend of [`aplomb_hal::ServoBus`]: N position servos,
//! each a saturated PD actuator (`τ = clamp(kp·(target − q) − kv·q̇, ±τmax)`, MuJoCo's
//! `<position>` actuator) driving an inertia with viscous damping, friction (MuJoCo
//! `frictionloss` semantics) and an external load torque the caller supplies, integrated at a
//! fixed internal step with MuJoCo's semi-implicit Euler scheme (implicit joint damping). The
//! readings carry what real servos add: encoder quantisation, noise from a seed,
//! command latency, hardware faults that latch and shut torque off, communication faults.
//!
//! It is **not** a multibody simulator: every servo is one joint with a fixed inertia. Coupling
//! between joints, contacts and falling belong to the caller's model (the controller's simulated
//! backend feeds gravity torques in through [`SimBus::step`]) or to MuJoCo in `hil-sim`. It does
//! not speak a wire protocol either; the emulators in `hil-sim` do.
//!
//! # Module tour
//! - [`params`]: [`ServoParams`] (per servo; defaults = ROBOTIS OP3's actuator as modelled in
//!   its MJCF: kp 21.1 N·m/rad, ±5 N·m, damping 1.084 N·m·s/rad, armature 0.045 kg·m²,
//!   frictionloss 0.03 N·m, 4096 counts/rev, position noise of a quarter count drawn from
//!   the seed) and [`SimParams`] (timestep, seed).
//! - [`servo`]: [`ServoSimState`] (what a replay needs) and [`step_servo`], the physics of one
//!   internal step as a free function.
//! - [`SimBus`]: the bus — [`ServoBus`](aplomb_hal::ServoBus) and
//!   [`ContactSource`](aplomb_hal::ContactSource) I/O, [`SimBus::step`] for simulated time,
//!   fault injection ([`CommFault`], [`SimBus::trip`], [`SimBus::inject_bus_fault`]).
//! - [`ManualClock`]: an [`aplomb_hal::Clock`] the simulator advances.
//! - [`SplitMix64`]: the deterministic noise source.
//!
//! Nothing allocates after [`SimBus::new`]: reads, writes and steps work in buffers sized there.
//!
//! # Example
//! A knee servo sagging under a constant 0.5 N·m gravity load, then rebooted after an
//! injected overload:
//! ```
//! use aplomb_hal::{Clock, ErrorKind, FaultFlags, ServoBus, ServoCommand};
//! use aplomb_hal_sim::{ServoParams, SimBus, SimParams};
//!
//! let params = ServoParams { frictionloss: 0.0, ..ServoParams::default() };
//! let mut bus = SimBus::uniform(SimParams::default(), &[7], params)?;
//! let clock = bus.clock();
//! bus.write_targets(&[ServoCommand::position(0.0)])?;
//! for _ in 0..250 {
//!     bus.step(0.008, &[-0.5])?; // 125 Hz controller ticks
//! }
//! assert_eq!(clock.now(), 2.0);
//! let sag = bus.state(0).position;
//! assert!((sag - (-0.5 / 21.1)).abs() < 1e-6); // load / kp
//!
//! bus.trip(7, FaultFlags::OVERLOAD)?; // in XM430's default shutdown mask
//! let mut readings = [Err(ErrorKind::NoResponse)];
//! bus.read_states(&mut readings)?;
//! let state = readings[0].unwrap();
//! assert!(state.fault.contains(FaultFlags::OVERLOAD) && !state.torque_enabled);
//! bus.reboot(7)?;
//! bus.set_torque(true)?;
//! bus.read_states(&mut readings)?;
//! assert!(readings[0].unwrap().fault.is_empty());
//! # Ok::<(), aplomb_hal_sim::SimError>(())
//! ```
//!
//! ## Limitations
//! - One degree of freedom per servo; the load inertia is constant (a robot's joint-space
//!   inertia changes with posture).
//! - The default friction is MuJoCo's soft friction loss, which creeps slowly under a residual
//!   torque; [`FrictionModel::Coulomb`] sticks exactly.
//! - The overload timer and the thermal model are plausible, not datasheet figures.
//! - Torque on/off and reboot act at once; only targets see [`ServoParams::latency`].

#![deny(missing_docs)]

mod bus;
mod clock;
mod noise;
pub mod params;
mod queue;
pub mod servo;

pub use bus::{CommFault, SimBus, SimError};
pub use clock::ManualClock;
pub use noise::SplitMix64;
pub use params::{FrictionModel, ServoParams, SimParams, DEFAULT_POSITION_NOISE};
pub use servo::{step_servo, ServoSimState};
