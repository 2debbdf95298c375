//! Cameras to PSV image (paper §III): camera models in OpenCV's conventions, OpenCV
//! FileStorage YAML, the `psvmark.rig` file, the rig import of OpenCV calibrations, ground
//! calibration by homography, and the stitcher (a lookup table, then one remap per frame).
//!
//! Below `synth`, the CLI and the app, which all call it.

pub mod calibrate;
pub mod camera;
pub mod frames;
pub mod import;
pub mod opencv_yaml;
pub mod rig_file;
pub mod stitch;
pub mod virtual_rig;

pub use rig_file::{Camera, Placement, Rig, View};
pub use stitch::{CarFill, StitchTable};
