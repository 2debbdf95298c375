//! Geometry: polygons to masks and masks back to polygons, and the polygon
//! helpers the labeling app edits with.

pub mod centre_line;
pub mod lane_band;
pub mod polygon;
pub mod polygonize;
pub mod raster;
pub mod vector;
