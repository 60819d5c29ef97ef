//! The morphology-parameter splits of the GraphOp-WM benchmark (paper Section 6, Table
//! `tab:morphology_splits`), their generation and the evaluation metrics.
//!
//! - [`table`]: the table as data (`data/splits.toml`), validated.
//! - [`morphology`]: a variant's multipliers and overrides, its stable id, its MJCF edits.

pub mod error;
pub mod groups;
pub mod morphology;
pub mod quantity;
pub mod table;

pub use error::SplitsError;
pub use groups::{BodyGroup, FamilyGroups};
pub use morphology::{EditSource, Morphology, Override, PlannedEdit};
pub use quantity::{Multipliers, Quantity};
pub use table::{Composition, Corner, Interval, QuantitySpec, Side, SplitTable};
