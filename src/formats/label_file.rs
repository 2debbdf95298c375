//! The psvmark polygon label file (SPEC §3), one per image: `labels/<stem>.json`.
//!
//! ```json
//! { "format": "psvmark.labels", "version": 1,
//!   "image": "../images/000001.png", "width": 1000, "height": 1000,
//!   "regions": [ { "id": 1, "class": "white_dashed", "points": [[x, y], ...], "note": "..." } ],
//!   "review": { "status": "unreviewed", "reviewer": null, "comment": null, "time": null } }
//! ```
//! Points are image pixel coordinates of a closed polygon (the last point connects
//! back to the first). Regions later in the list are drawn over earlier ones.
//! Keys this version does not know are kept verbatim when the file is re-saved.

use crate::atomic::write_atomic;
use crate::classes::ClassTable;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::collections::HashSet;
use std::path::{Component, Path, PathBuf};

pub const LABEL_FORMAT: &str = "psvmark.labels";
pub const LABEL_VERSION: u32 = 1;
/// Largest image a label may describe (16384 x 16384): its masks are allocated from the
/// label's size, so a corrupt size must fail here rather than exhaust memory.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 28;

pub type Point = [f64; 2];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelFile {
    pub format: String,
    pub version: u32,
    /// Image file name, relative to the folder of the label file.
    pub image: String,
    pub width: u32,
    pub height: u32,
    #[serde(default)]
    pub regions: Vec<Region>,
    /// The labeler marked the image as finished.
    #[serde(default, skip_serializing_if = "is_false")]
    pub done: bool,
    #[serde(default)]
    pub review: Review,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Region {
    pub id: u64,
    pub class: String,
    #[serde(deserialize_with = "points_of_two_numbers")]
    pub points: Vec<Point>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// Who made the region: absent for a human, `model:<name>` for a machine-made
    /// region that no labeler has edited or accepted yet.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    #[serde(default, skip_serializing_if = "is_false")]
    pub hidden: bool,
    #[serde(default, skip_serializing_if = "is_false")]
    pub locked: bool,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReviewStatus {
    #[default]
    Unreviewed,
    Accepted,
    Rejected,
}

impl ReviewStatus {
    /// The status as label files and the command line spell it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Unreviewed => "unreviewed",
            Self::Accepted => "accepted",
            Self::Rejected => "rejected",
        }
    }
}

impl std::str::FromStr for ReviewStatus {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [Self::Unreviewed, Self::Accepted, Self::Rejected]
            .into_iter()
            .find(|status| status.name() == s)
            .ok_or_else(|| format!("unknown review status `{s}` (expected unreviewed, accepted or rejected)"))
    }
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Review {
    #[serde(default)]
    pub status: ReviewStatus,
    #[serde(default)]
    pub reviewer: Option<String>,
    #[serde(default)]
    pub comment: Option<String>,
    /// RFC 3339 time of the review.
    #[serde(default)]
    pub time: Option<String>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// Points as `[x, y]` pairs. Read as lists first: serde_json reports a three-number point
/// read straight into `[f64; 2]` as "trailing characters", as if the JSON were broken.
fn points_of_two_numbers<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<Vec<Point>, D::Error> {
    let lists = Vec::<Vec<f64>>::deserialize(deserializer)?;
    lists
        .into_iter()
        .enumerate()
        .map(|(index, list)| match list[..] {
            [x, y] => Ok([x, y]),
            _ => Err(serde::de::Error::custom(format!("point {index} has {} numbers, expected 2 (x, y)", list.len()))),
        })
        .collect()
}

fn is_false(b: &bool) -> bool {
    !*b
}

impl LabelFile {
    pub fn new(image: impl Into<String>, width: u32, height: u32) -> Self {
        Self {
            format: LABEL_FORMAT.into(),
            version: LABEL_VERSION,
            image: image.into(),
            width,
            height,
            regions: Vec::new(),
            done: false,
            review: Review::default(),
            extra: Map::new(),
        }
    }

    /// Reads and validates a label file; every problem names the file (and the region).
    pub fn load(path: &Path, classes: &ClassTable) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::parse(&text, path, classes)
    }

    pub fn parse(text: &str, path: &Path, classes: &ClassTable) -> Result<Self> {
        let file: LabelFile = crate::formats::parse_json(text, path)?;
        file.validate(path, classes)?;
        Ok(file)
    }

    pub fn validate(&self, path: &Path, classes: &ClassTable) -> Result<()> {
        if self.format != LABEL_FORMAT {
            return Err(Error::invalid(path, format!("`format` is `{}`, expected `{LABEL_FORMAT}`", self.format)));
        }
        if self.version == 0 || self.version > LABEL_VERSION {
            return Err(Error::invalid(
                path,
                format!("label format version {} is not supported (this psvmark reads up to {LABEL_VERSION})", self.version),
            ));
        }
        if self.width == 0 || self.height == 0 {
            return Err(Error::invalid(path, format!("image size {}x{} is empty", self.width, self.height)));
        }
        if u64::from(self.width) * u64::from(self.height) > MAX_IMAGE_PIXELS {
            return Err(Error::invalid(
                path,
                format!("image size {}x{} is larger than psvmark handles ({MAX_IMAGE_PIXELS} pixels)", self.width, self.height),
            ));
        }
        let mut ids = HashSet::new();
        for (index, region) in self.regions.iter().enumerate() {
            let bad = |problem: String| Error::InvalidRegion { path: path.to_path_buf(), list: "regions", index, id: Some(region.id), problem };
            match classes.index_of(&region.class) {
                None | Some(0) => {
                    let known = classes.markings().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ");
                    return Err(bad(format!("unknown class `{}` (known: {known})", region.class)));
                }
                Some(_) => {}
            }
            if region.points.len() < 3 {
                return Err(bad(format!("polygon has {} points, needs at least 3", region.points.len())));
            }
            if let Some(p) = region.points.iter().position(|p| !p[0].is_finite() || !p[1].is_finite()) {
                return Err(bad(format!("point {p} is not a finite number: {:?}", region.points[p])));
            }
            if !ids.insert(region.id) {
                return Err(bad(format!("duplicate region id {}", region.id)));
            }
        }
        Ok(())
    }

    /// The label must describe the image it belongs to.
    pub fn check_image_size(&self, path: &Path, width: u32, height: u32) -> Result<()> {
        if (self.width, self.height) != (width, height) {
            return Err(Error::invalid(
                path,
                format!("label says {}x{} but the image `{}` is {width}x{height}", self.width, self.height, self.image),
            ));
        }
        Ok(())
    }

    /// Writes pretty JSON atomically (the old file survives any failure).
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut text = serde_json::to_string_pretty(self).expect("label files always serialize");
        text.push('\n');
        write_atomic(path, text.as_bytes())
    }

    /// The image this label belongs to, resolved against the label file's folder.
    /// The image this file labels: `image` taken from the label file's folder, with each
    /// `folder/..` step removed (`labels/../images/a.jpg` is `images/a.jpg`).
    pub fn image_path(&self, label_path: &Path) -> PathBuf {
        let joined = label_path.parent().unwrap_or(Path::new(".")).join(&self.image);
        let mut path = PathBuf::new();
        for part in joined.components() {
            match part {
                Component::ParentDir if matches!(path.components().next_back(), Some(Component::Normal(_))) => {
                    path.pop();
                }
                other => path.push(other),
            }
        }
        path
    }

    /// An id no region uses: one past the largest, or the lowest free one when the
    /// largest is `u64::MAX`.
    pub fn next_region_id(&self) -> u64 {
        match self.regions.iter().map(|r| r.id).max() {
            None => 1,
            Some(max) => max.checked_add(1).unwrap_or_else(|| self.lowest_unused_id()),
        }
    }

    /// The lowest free id, for a file whose largest id is `u64::MAX`.
    fn lowest_unused_id(&self) -> u64 {
        let used: HashSet<u64> = self.regions.iter().map(|r| r.id).collect();
        (1..).find(|id| !used.contains(id)).expect("fewer regions than ids")
    }

    /// Appends a region with a fresh id and returns that id.
    pub fn push_region(&mut self, class: impl Into<String>, points: Vec<Point>) -> u64 {
        let id = self.next_region_id();
        self.regions.push(Region::new(id, class, points));
        id
    }

    /// Rasterises the visible and hidden regions alike into an index mask (SPEC §3).
    pub fn to_mask(&self, classes: &ClassTable) -> image::GrayImage {
        let regions = self.regions.iter().filter_map(|r| Some((r.points.as_slice(), classes.index_of(&r.class)?)));
        crate::geometry::raster::rasterize(self.width, self.height, regions)
    }
}

impl Region {
    pub fn new(id: u64, class: impl Into<String>, points: Vec<Point>) -> Self {
        Self {
            id,
            class: class.into(),
            points,
            note: None,
            source: None,
            hidden: false,
            locked: false,
            extra: Map::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn classes() -> ClassTable {
        ClassTable::default()
    }

    fn sample() -> LabelFile {
        let mut f = LabelFile::new("../images/a.png", 100, 80);
        f.push_region("parking_slot", vec![[1.0, 1.0], [10.0, 1.0], [10.0, 5.0]]);
        f.push_region("white_dashed", vec![[20.0, 0.0], [30.0, 0.0], [30.0, 80.0], [20.0, 80.0]]);
        f
    }

    fn parse(text: &str) -> Result<LabelFile> {
        LabelFile::parse(text, Path::new("labels/a.json"), &classes())
    }

    #[test]
    fn image_path_is_taken_from_the_label_folder_without_dot_dot_steps() {
        let label = LabelFile::new("../images/a.jpg", 10, 10);
        assert_eq!(label.image_path(Path::new("data/labels/a.json")), Path::new("data/images/a.jpg"));
        assert_eq!(label.image_path(Path::new("a.json")), Path::new("../images/a.jpg"));
        let absolute = LabelFile::new("/srv/psv/a.jpg", 10, 10);
        assert_eq!(absolute.image_path(Path::new("data/labels/a.json")), Path::new("/srv/psv/a.jpg"));
    }

    #[test]
    fn the_published_schema_describes_what_we_write() {
        let schema: Value = serde_json::from_str(include_str!("../../labels/label-file.schema.json")).unwrap();
        assert_eq!(schema["properties"]["format"]["const"], LABEL_FORMAT);
        assert_eq!(schema["properties"]["version"]["const"], LABEL_VERSION);
        let mut file = sample();
        file.done = true;
        file.regions[0].note = Some("n".into());
        file.regions[0].source = Some("model:x".into());
        file.regions[0].hidden = true;
        file.regions[0].locked = true;
        let written = serde_json::to_value(&file).unwrap();
        let keys = |v: &Value| v.as_object().unwrap().keys().cloned().collect::<std::collections::BTreeSet<_>>();
        let described = |path: &Value| keys(&path["properties"]);
        assert_eq!(keys(&written), described(&schema));
        assert_eq!(keys(&written["regions"][0]), described(&schema["properties"]["regions"]["items"]));
        assert_eq!(keys(&written["review"]), described(&schema["properties"]["review"]));
        let classes: Vec<String> = ClassTable::default().markings().map(|c| c.name.clone()).collect();
        assert_eq!(schema["properties"]["regions"]["items"]["properties"]["class"]["enum"], serde_json::json!(classes));
    }

    #[test]
    fn round_trips_through_disk() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        let f = sample();
        f.save(&path).unwrap();
        assert_eq!(LabelFile::load(&path, &classes()).unwrap(), f);
    }

    #[test]
    fn saving_again_keeps_every_digit_and_a_byte_order_mark_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        let mut f = sample();
        // Values whose shortest decimal form serde_json's fast float parser reads one unit off.
        f.regions[0].points[0] = [191.04237403202202, 0.1 + 0.2];
        f.save(&path).unwrap();
        let first = std::fs::read_to_string(&path).unwrap();
        LabelFile::load(&path, &classes()).unwrap().save(&path).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), first);
        assert_eq!(LabelFile::load(&path, &classes()).unwrap().regions[0].points[0], [191.04237403202202, 0.1 + 0.2]);

        std::fs::write(&path, format!("\u{feff}{first}")).unwrap();
        assert_eq!(LabelFile::load(&path, &classes()).unwrap(), LabelFile::parse(&first, &path, &classes()).unwrap());
    }

    #[test]
    fn keeps_unknown_keys_at_every_level() {
        let text = r#"{"format":"psvmark.labels","version":1,"image":"a.png","width":4,"height":4,
            "project":{"site":"B2"},
            "regions":[{"id":7,"class":"white_solid","points":[[0,0],[4,0],[4,4]],"confidence":0.5}],
            "review":{"status":"accepted","reviewer":"ann","comment":null,"time":null,"ticket":12}}"#;
        let f = parse(text).unwrap();
        let again: Value = serde_json::from_str(&serde_json::to_string(&f).unwrap()).unwrap();
        assert_eq!(again["project"]["site"], "B2");
        assert_eq!(again["regions"][0]["confidence"], 0.5);
        assert_eq!(again["review"]["ticket"], 12);
        assert_eq!(f.review.status, ReviewStatus::Accepted);
    }

    #[test]
    fn errors_name_file_region_and_problem() {
        let base = |regions: &str| {
            format!(r#"{{"format":"psvmark.labels","version":1,"image":"a.png","width":4,"height":4,"regions":[{regions}]}}"#)
        };
        let cases = [
            (base(r#"{"id":1,"class":"white_solid","points":[[0,0],[1,1]]}"#), "regions[0] (id 1): polygon has 2 points"),
            (base(r#"{"id":1,"class":"zebra","points":[[0,0],[1,1],[2,0]]}"#), "regions[0] (id 1): unknown class `zebra`"),
            (base(r#"{"id":1,"class":"background","points":[[0,0],[1,1],[2,0]]}"#), "unknown class `background`"),
            (
                base(r#"{"id":1,"class":"white_solid","points":[[0,0],[1,1],[2,0]]},{"id":1,"class":"white_solid","points":[[0,0],[1,1],[2,0]]}"#),
                "regions[1] (id 1): duplicate region id 1",
            ),
            (base(r#"{"id":1,"class":"white_solid","points":[[0,0],[1,null],[2,0]]}"#), "does not fit the format"),
            (base(r#"{"id":1,"class":"white_solid","points":[[0,0],[1,2,3],[2,0]]}"#), "does not fit the format: point 1 has 3 numbers, expected 2"),
            (base("").replace(r#""width":4"#, r#""width":"4""#), "does not fit the format: invalid type"),
            ("[]".to_string(), "does not fit the format"),
            ("{\"format\":".to_string(), "invalid JSON"),
            ("{\"format\" \"x\"}".to_string(), "invalid JSON"),
            (base("").replace("\"version\":1", "\"version\":9"), "version 9 is not supported"),
            (base("").replace("psvmark.labels", "labelme"), "`format` is `labelme`"),
            (base("").replace("\"width\":4", "\"width\":4294967295"), "image size 4294967295x4 is larger than psvmark handles"),
        ];
        for (text, expected) in cases {
            let err = parse(&text).unwrap_err().to_string();
            assert!(err.starts_with("labels/a.json: "), "{err}");
            assert!(err.contains(expected), "`{err}` lacks `{expected}`");
        }
    }

    #[test]
    fn next_region_id_survives_the_largest_id() {
        let mut f = sample();
        assert_eq!(f.next_region_id(), f.regions.iter().map(|r| r.id).max().unwrap() + 1);
        f.regions[0].id = u64::MAX;
        let fresh = f.next_region_id();
        assert!(f.regions.iter().all(|r| r.id != fresh), "id {fresh} is taken");
    }

    #[test]
    fn rejects_non_finite_points_built_in_memory() {
        let mut f = sample();
        f.regions[1].points[2] = [f64::NAN, 3.0];
        let err = f.validate(Path::new("x.json"), &classes()).unwrap_err().to_string();
        assert!(err.contains("regions[1] (id 2): point 2 is not a finite number"), "{err}");
    }

    #[test]
    fn checks_image_size() {
        let f = sample();
        assert!(f.check_image_size(Path::new("x.json"), 100, 80).is_ok());
        let err = f.check_image_size(Path::new("x.json"), 1000, 1000).unwrap_err().to_string();
        assert!(err.contains("label says 100x80 but the image `../images/a.png` is 1000x1000"), "{err}");
    }

    #[test]
    fn later_regions_are_drawn_over_earlier_ones() {
        let mut f = LabelFile::new("a.png", 10, 10);
        f.push_region("parking_slot", vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]);
        f.push_region("yellow_solid", vec![[2.0, 2.0], [4.0, 2.0], [4.0, 4.0], [2.0, 4.0]]);
        let mask = f.to_mask(&classes());
        assert_eq!(mask.get_pixel(3, 3)[0], 4);
        assert_eq!(mask.get_pixel(5, 5)[0], 1);
    }
}
