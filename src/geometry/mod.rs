//! Geometry: polygons to masks and masks back to polygons.

pub mod polygonize;
pub mod raster;
