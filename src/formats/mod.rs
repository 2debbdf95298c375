//! File formats: our polygon labels, index masks, overlays and the interchange formats.

pub mod coco;
pub mod image_file;
pub mod label_file;
pub mod labelme;
pub mod mask_png;
pub mod overlay;
