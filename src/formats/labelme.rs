//! LabelMe JSON import and export, in LabelMe's exact schema:
//! `version, flags, shapes[label, points, group_id, shape_type, flags, description],
//! imagePath, imageData, imageHeight, imageWidth`. Our five class names are the labels.

use crate::atomic::write_atomic;
use crate::classes::ClassTable;
use crate::error::{Error, Result};
use crate::formats::label_file::LabelFile;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::path::Path;

/// The LabelMe version we write (its schema has been stable since 4.x).
pub const LABELME_VERSION: &str = "5.5.0";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct LabelMeFile {
    pub version: String,
    #[serde(default)]
    pub flags: Map<String, Value>,
    pub shapes: Vec<LabelMeShape>,
    pub image_path: String,
    #[serde(default)]
    pub image_data: Option<String>,
    pub image_height: u32,
    pub image_width: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelMeShape {
    pub label: String,
    pub points: Vec<[f64; 2]>,
    #[serde(default)]
    pub group_id: Option<i64>,
    #[serde(default = "polygon")]
    pub shape_type: String,
    #[serde(default)]
    pub flags: Map<String, Value>,
    #[serde(default)]
    pub description: Option<String>,
}

fn polygon() -> String {
    "polygon".into()
}

pub fn read(path: &Path) -> Result<LabelMeFile> {
    let text = crate::formats::read_text_file(path, "LabelMe file")?;
    super::parse_json(&text, path)
}

pub fn write(path: &Path, file: &LabelMeFile) -> Result<()> {
    let mut text = serde_json::to_string_pretty(file).expect("LabelMe files always serialize");
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// LabelMe -> psvmark. Polygons and rectangles are taken; any other shape type,
/// or a label that is not one of our classes, is an error naming the shape.
/// `image` is the image reference to store in the psvmark label file.
pub fn to_label_file(labelme: &LabelMeFile, image: String, path: &Path, classes: &ClassTable) -> Result<LabelFile> {
    let mut file = LabelFile::new(image, labelme.image_width, labelme.image_height);
    for (index, shape) in labelme.shapes.iter().enumerate() {
        let points = match shape.shape_type.as_str() {
            "polygon" => shape.points.clone(),
            "rectangle" => match shape.points[..] {
                [[x0, y0], [x1, y1]] => vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]],
                _ => return Err(shape_error(path, index, format!("a rectangle needs 2 corner points, this one has {}", shape.points.len()))),
            },
            other => return Err(shape_error(path, index, format!("shape_type `{other}` cannot become a region (polygon and rectangle can)"))),
        };
        file.push_region(shape.label.clone(), points);
        file.regions.last_mut().expect("just pushed").note = shape.description.clone().filter(|d| !d.is_empty());
    }
    // The regions are the shapes in order: name a problem by its place in `shapes`.
    file.validate(path, classes).map_err(|error| match error {
        Error::InvalidRegion { index, problem, .. } => shape_error(path, index, problem),
        other => other,
    })?;
    Ok(file)
}

fn shape_error(path: &Path, index: usize, problem: String) -> Error {
    Error::InvalidRegion { path: path.to_path_buf(), list: "shapes", index, id: None, problem }
}

/// psvmark -> LabelMe; `image_path` is relative to the LabelMe file.
pub fn from_label_file(file: &LabelFile, image_path: String) -> LabelMeFile {
    LabelMeFile {
        version: LABELME_VERSION.into(),
        flags: Map::new(),
        shapes: file
            .regions
            .iter()
            .map(|r| LabelMeShape {
                label: r.class.clone(),
                points: r.points.clone(),
                group_id: None,
                shape_type: "polygon".into(),
                flags: Map::new(),
                description: Some(r.note.clone().unwrap_or_default()),
            })
            .collect(),
        image_path,
        image_data: None,
        image_height: file.height,
        image_width: file.width,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exports_the_exact_labelme_schema_and_reads_it_back() {
        let classes = ClassTable::default();
        let mut file = LabelFile::new("../images/a.png", 20, 10);
        file.push_region("yellow_dashed", vec![[1.0, 1.0], [5.0, 1.0], [5.0, 9.0]]);
        let lm = from_label_file(&file, "a.png".into());
        let json: Value = serde_json::to_value(&lm).unwrap();
        let keys: Vec<&str> = json.as_object().unwrap().keys().map(String::as_str).collect();
        assert_eq!(keys, ["version", "flags", "shapes", "imagePath", "imageData", "imageHeight", "imageWidth"]);
        let shape_keys: Vec<&str> = json["shapes"][0].as_object().unwrap().keys().map(String::as_str).collect();
        assert_eq!(shape_keys, ["label", "points", "group_id", "shape_type", "flags", "description"]);
        assert_eq!(json["shapes"][0]["shape_type"], "polygon");
        assert_eq!(json["imageData"], Value::Null);

        let back = to_label_file(&lm, "../images/a.png".into(), Path::new("a.json"), &classes).unwrap();
        assert_eq!(back.regions[0].points, file.regions[0].points);
        assert_eq!(back.regions[0].class, "yellow_dashed");
    }

    #[test]
    fn imports_rectangles_and_rejects_unknown_shapes_and_labels() {
        let classes = ClassTable::default();
        let text = r#"{"version":"5.2.1","flags":{},"shapes":[
            {"label":"parking_slot","points":[[1,2],[5,8]],"group_id":null,"shape_type":"rectangle","flags":{}},
            {"label":"white_solid","points":[[1,2]],"group_id":null,"shape_type":"point","flags":{}}],
            "imagePath":"a.jpg","imageData":null,"imageHeight":10,"imageWidth":10}"#;
        let lm: LabelMeFile = serde_json::from_str(text).unwrap();
        let err = to_label_file(&lm, "a.jpg".into(), Path::new("a.json"), &classes).unwrap_err().to_string();
        assert!(err.contains("a.json: shapes[1]: shape_type `point`"), "{err}");
        let mut only_rect = lm.clone();
        only_rect.shapes.truncate(1);
        let f = to_label_file(&only_rect, "a.jpg".into(), Path::new("a.json"), &classes).unwrap();
        assert_eq!(f.regions[0].points, vec![[1.0, 2.0], [5.0, 2.0], [5.0, 8.0], [1.0, 8.0]]);
        let mut one_corner = only_rect.clone();
        one_corner.shapes[0].points.truncate(1);
        let err = to_label_file(&one_corner, "a.jpg".into(), Path::new("a.json"), &classes).unwrap_err().to_string();
        assert!(err.contains("shapes[0]: a rectangle needs 2 corner points, this one has 1"), "{err}");
        only_rect.shapes[0].label = "cat".into();
        let err = to_label_file(&only_rect, "a.jpg".into(), Path::new("a.json"), &classes).unwrap_err().to_string();
        assert!(err.contains("shapes[0]: unknown class `cat`"), "{err}");
    }
}
