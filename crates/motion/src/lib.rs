//! Motion correction for aplomb: reuse a joint-space motion on a robot of other proportions,
//! fixing its Cartesian discrepancies while keeping its character (Boulic & Mas sec. 3.2.5, 4.2).
#![deny(missing_docs)]

mod bvh;
mod correct;
mod error;
pub mod gait;
mod motion;
pub mod reduce;

pub use bvh::{Bvh, BvhChannel, BvhJoint, BvhMapping, ChannelMap, RootMap};
pub use correct::{
    base_offsets, Constraint, ConstraintSpec, Correction, CorrectionSpec, Corrector, CylinderSpec, PlaneSpec, Row,
    SphereSpec,
};
pub use error::MotionError;
pub use motion::Motion;
