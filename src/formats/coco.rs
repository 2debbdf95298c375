//! COCO segmentation export: one `annotations.json` with the five marking classes
//! as categories 1..=5, each region a polygon in `segmentation`, with `area`
//! (pixels the polygon covers under our rasterisation rule), `bbox` and `iscrowd: 0`.

use crate::classes::ClassTable;
use crate::formats::label_file::LabelFile;
use crate::geometry::raster::covered_pixels;
use serde_json::{Value, json};

/// One image of the export: its file name (relative to the COCO image root) and labels.
pub struct CocoImage<'a> {
    pub file_name: String,
    pub labels: &'a LabelFile,
}

pub fn export(images: &[CocoImage], classes: &ClassTable) -> Value {
    let categories: Vec<Value> =
        classes.markings().map(|c| json!({ "id": c.index, "name": c.name, "supercategory": "marking" })).collect();
    let mut annotations = Vec::new();
    let mut image_rows = Vec::new();
    for (image_index, image) in images.iter().enumerate() {
        let image_id = image_index + 1;
        let file = image.labels;
        image_rows.push(json!({ "id": image_id, "file_name": image.file_name, "width": file.width, "height": file.height }));
        for region in &file.regions {
            let Some(category_id) = classes.index_of(&region.class) else { continue };
            let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
            for p in &region.points {
                x0 = x0.min(p[0].clamp(0.0, file.width as f64));
                y0 = y0.min(p[1].clamp(0.0, file.height as f64));
                x1 = x1.max(p[0].clamp(0.0, file.width as f64));
                y1 = y1.max(p[1].clamp(0.0, file.height as f64));
            }
            annotations.push(json!({
                "id": annotations.len() + 1,
                "image_id": image_id,
                "category_id": category_id,
                "segmentation": [region.points.iter().flat_map(|p| [p[0], p[1]]).collect::<Vec<f64>>()],
                "area": covered_pixels(file.width, file.height, &region.points),
                "bbox": [x0, y0, x1 - x0, y1 - y0],
                "iscrowd": 0,
            }));
        }
    }
    json!({
        "info": { "description": "exported by psvmark", "version": env!("CARGO_PKG_VERSION") },
        "images": image_rows,
        "annotations": annotations,
        "categories": categories,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exports_categories_polygons_area_and_bbox() {
        let classes = ClassTable::default();
        let mut file = LabelFile::new("a.png", 10, 10);
        file.push_region("white_dashed", vec![[2.0, 2.0], [6.0, 2.0], [6.0, 5.0], [2.0, 5.0]]);
        let coco = export(&[CocoImage { file_name: "a.png".into(), labels: &file }], &classes);
        let ids: Vec<u64> = coco["categories"].as_array().unwrap().iter().map(|c| c["id"].as_u64().unwrap()).collect();
        assert_eq!(ids, [1, 2, 3, 4, 5]);
        assert_eq!(coco["categories"][2]["name"], "white_dashed");
        let a = &coco["annotations"][0];
        assert_eq!(a["category_id"], 3);
        assert_eq!(a["area"], 12);
        assert_eq!(a["bbox"], json!([2.0, 2.0, 4.0, 3.0]));
        assert_eq!(a["iscrowd"], 0);
        assert_eq!(a["segmentation"][0].as_array().unwrap().len(), 8);
        assert_eq!(coco["images"][0]["width"], 10);
    }
}
