//! The reports of aplomb runs: the one telemetry schema and the plots.
//!
//! - [`telemetry`]: one record per tick by name ([`Line`], `#[derive(Serialize)]`): JSON
//!   lines ([`write_json_line`]) and CSV ([`CsvWriter`], the same columns for every run),
//!   events as data with joint, bus and servo names ([`describe`] for a sentence).
//! - [`svg`]: line charts against time and the top view of the support polygon and the CoM;
//!   [`plots`]: the plots of a report folder ([`write_plots`]).
//!
//! It is not where runs happen (`aplomb-runtime` runs them and calls these writers) and it
//! never touches a bus: it turns [`aplomb_control::TickRecord`]s into files people and tools
//! read.

#![deny(missing_docs)]

pub mod plots;
pub mod svg;
pub mod telemetry;

pub use plots::{write_plots, PlotOptions};
pub use svg::{line_chart, support_plot};
pub use telemetry::{describe, describe_reason, error_name, write_json_line, CsvWriter, EventView, Line, Names};
