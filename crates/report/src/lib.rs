//! The reports of aplomb runs: the one telemetry schema and the plots.
//!
//! - [`telemetry`]: one record per tick by name ([`Line`], `#[derive(Serialize)]`): JSON
//!   lines ([`write_json_line`]) and CSV ([`CsvWriter`], the same columns for every run),
//!   events as data with joint, bus and servo names ([`describe`] for a sentence).
//! - [`mcap`]: the same records as an MCAP file for Foxglove ([`McapWriter`]): every body's
//!   transform, the support polygon and CoM as scene primitives, joints, margin, reach errors
//!   and events, one message per tick on each channel.
//! - [`svg`]: line charts against time and the top view of the support polygon and the CoM;
//!   [`plots`]: the plots of a report folder ([`write_plots`]).
//!
//! It is not where runs happen (`aplomb-runtime` runs them and calls these writers) and it
//! never touches a bus: it turns [`aplomb_control::TickRecord`]s into files people and tools
//! read.

#![deny(missing_docs)]

pub mod mcap;
pub mod plots;
pub mod svg;
pub mod telemetry;

pub use self::mcap::{Kinematics, McapWriter};
pub use plots::{write_plots, write_plots_with, PlotOptions};
pub use svg::{chart, line_chart, small_multiples, support_plot, Chart};
pub use telemetry::{describe, describe_reason, error_name, write_json_line, CsvWriter, EventView, Line, Names};
