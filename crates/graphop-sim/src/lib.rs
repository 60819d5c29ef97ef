//! Safe MuJoCo 2.2.2 model/data wrappers and the gymnasium-v5 locomotion environments.
//!
//! Layers, bottom up:
//! - [`runtime`]: the library version check and MuJoCo's error/warning handlers;
//! - [`Model`] (shared, read-only, `Send + Sync`) and [`Data`] (per thread, `Send`): the only
//!   place where `unsafe` meets MuJoCo;
//!
//! No `unsafe` leaves this crate's wrappers.

pub mod data;
pub mod error;
pub mod model;
pub mod runtime;

pub use data::{Contact, Data, SimWarning, WarningCounts};
pub use error::SimError;
pub use model::{JointType, Model, Transmission};
