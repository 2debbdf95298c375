//! psvmark: labeling, training and reviewing segmentation of parking-slot and lane
//! markings on panoramic surround-view images (VH-HFCN, Wu et al.).
//!
//! Data flows one way: image + labels -> masks -> metrics -> report, and
//! image -> model -> prediction -> overlay / slots. The CLI and the app are thin
//! front ends over these modules.

#[cfg(feature = "app")]
pub mod app;
pub mod assets;
pub mod atomic;
pub mod classes;
pub mod convert;
pub mod dataset;
pub mod dataset_file;
pub mod error;
pub mod formats;
pub mod geometry;
pub mod ground_scale;
pub mod layout;
pub mod metrics;
pub mod model;
pub mod output_guard;
pub mod prelabel;
pub mod report;
pub mod review;
pub mod rig;
pub mod rng;
pub mod synth;
pub mod untrusted;

pub use classes::{ClassTable, NUM_CLASSES};
pub use error::{Error, Result};
