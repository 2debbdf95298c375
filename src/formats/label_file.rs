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
use crate::formats::image_file::{MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::collections::HashSet;
use crate::dataset_file::{DatasetFile, without_parent_steps};
use std::path::{Component, Path, PathBuf};

pub const LABEL_FORMAT: &str = "psvmark.labels";
pub const LABEL_VERSION: u32 = 1;
/// Limits of one label file (the image it describes has the image limits: its masks are
/// allocated from the label's size, so a corrupt size must fail here rather than exhaust
/// memory); real PSV labels have tens of regions of tens of points.
/// Beyond them a file is broken or hostile, and is refused with the limit named (its size
/// limit is [`super::MAX_TEXT_FILE_BYTES`]).
pub const MAX_REGIONS: usize = 5_000;
pub const MAX_POLYGON_POINTS: usize = 100_000;
/// A vertex may lie far outside its image (synthetic lanes run on for a few image sizes
/// past the edge), but not a kilometre at 1 cm per pixel.
pub const MAX_COORDINATE: f64 = 100_000.0;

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
        let text = super::read_text_file(path, "label file")?;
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
        if self.width > MAX_IMAGE_SIDE || self.height > MAX_IMAGE_SIDE || u64::from(self.width) * u64::from(self.height) > MAX_IMAGE_PIXELS {
            return Err(Error::invalid(
                path,
                format!(
                    "image size {}x{} is over psvmark's limit of {MAX_IMAGE_SIDE} pixels a side and {} megapixels",
                    self.width,
                    self.height,
                    MAX_IMAGE_PIXELS / 1_000_000
                ),
            ));
        }
        if self.regions.len() > MAX_REGIONS {
            return Err(Error::invalid(path, format!("{} regions, over psvmark's limit of {MAX_REGIONS} per label file", self.regions.len())));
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
            if region.points.len() > MAX_POLYGON_POINTS {
                return Err(bad(format!("polygon has {} points, over psvmark's limit of {MAX_POLYGON_POINTS}", region.points.len())));
            }
            if let Some(p) = region.points.iter().position(|p| !p[0].is_finite() || !p[1].is_finite()) {
                return Err(bad(format!("point {p} is not a finite number: {:?}", region.points[p])));
            }
            if let Some(p) = region.points.iter().position(|p| p[0].abs() > MAX_COORDINATE || p[1].abs() > MAX_COORDINATE) {
                return Err(bad(format!("point {p} {:?} is beyond psvmark's limit of ±{MAX_COORDINATE} pixels", region.points[p])));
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

    /// The image this file labels: `image` taken from the label file's folder, with each
    /// `folder/..` step removed (`labels/../images/a.jpg` is `images/a.jpg`).
    pub fn image_path(&self, label_path: &Path) -> PathBuf {
        without_parent_steps(&label_path.parent().unwrap_or(Path::new(".")).join(&self.image))
    }

    /// `image_path`, only where it stays inside the dataset: the folder above the label
    /// file's folder (`labels/../images/a.jpg` is fine). An absolute path, one that climbs
    /// out with `..`, or a symbolic link leading out is refused, so that a label file made
    /// by someone else never makes psvmark read a file the user did not ask for. `Ok(None)`
    /// when the image is not there.
    pub fn confined_image_path(&self, label_path: &Path) -> Result<Option<PathBuf>> {
        confine_image(label_path, &self.image, &self.image_path(label_path), &[])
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

/// The check of `LabelFile::confined_image_path`, for any label format: `named` is the path
/// as the label file gives it, `resolved` that path taken from the label file's folder.
/// `also_allowed` are folders the user named for images (`convert --allow-images-in`): an
/// image in one of them is read wherever it lies, by a relative or an absolute path.
pub fn confine_image(label_path: &Path, named: &str, resolved: &Path, also_allowed: &[PathBuf]) -> Result<Option<PathBuf>> {
    let refuse = |why: &str| {
        Err(Error::invalid(
            label_path,
            format!("its image {named:?} {why}; psvmark reads a label file's image only inside its dataset folder, or in a folder named with --allow-images-in"),
        ))
    };
    let allowed: Vec<PathBuf> = also_allowed.iter().filter_map(|dir| dir.canonicalize().ok()).collect();
    let absolute = Path::new(named).is_absolute();
    let label_dir = label_path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let root = label_dir.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let (Ok(root), Ok(label_dir)) = (root.canonicalize(), label_dir.canonicalize()) else {
        return Ok(None);
    };
    // Lexically first (a path that climbs out is refused whether or not it exists), then
    // through the file system (symbolic links).
    let lexical = label_dir.join(named).components().try_fold(PathBuf::new(), |mut path, part| {
        match part {
            Component::ParentDir => path.pop().then_some(path),
            Component::CurDir => Some(path),
            other => {
                path.push(other);
                Some(path)
            }
        }
    });
    // The image folder the dataset's `dataset.json` names is part of the dataset too.
    let image_folder = DatasetFile::load(&root).ok().and_then(|file| file.images_dir(&root)).and_then(|dir| dir.canonicalize().ok());
    let in_allowed = |path: &Path| allowed.iter().any(|dir| path.starts_with(dir));
    // An absolute path is the label file's author's machine, not this dataset: only a
    // folder the user named makes it readable.
    let inside = |path: &Path| in_allowed(path) || (!absolute && (path.starts_with(&root) || image_folder.as_ref().is_some_and(|dir| path.starts_with(dir))));
    if !lexical.is_some_and(|p| inside(&p)) {
        return refuse(if absolute { "is an absolute path" } else { "lies outside the dataset folder" });
    }
    match resolved.canonicalize() {
        Ok(real) if inside(&real) => Ok(real.is_file().then_some(resolved.to_path_buf())),
        Ok(_) => refuse("is a link to a file outside the dataset folder"),
        Err(_) => Ok(None),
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
    fn images_outside_the_dataset_are_never_read() {
        let dir = tempfile::tempdir().unwrap();
        let (labels, images, outside) = (dir.path().join("ds/labels"), dir.path().join("ds/images"), dir.path().join("secret"));
        for d in [&labels, &images, &outside] {
            std::fs::create_dir_all(d).unwrap();
        }
        std::fs::write(images.join("a.jpg"), b"x").unwrap();
        std::fs::write(outside.join("b.jpg"), b"x").unwrap();
        let label_path = labels.join("a.json");
        let with = |image: &str| LabelFile::new(image, 1, 1).confined_image_path(&label_path);
        assert_eq!(with("../images/a.jpg").unwrap(), Some(images.join("a.jpg")));
        assert_eq!(with("../images/missing.jpg").unwrap(), None);
        let climbing = with("../../secret/b.jpg").unwrap_err().to_string();
        assert!(climbing.contains("a.json") && climbing.contains("lies outside the dataset folder"), "{climbing}");
        assert!(with("../../../../../../etc/hostname").unwrap_err().to_string().contains("outside the dataset"));
        let absolute = outside.join("b.jpg").display().to_string();
        assert!(with(&absolute).unwrap_err().to_string().contains("absolute path"));
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(outside.join("b.jpg"), images.join("link.jpg")).unwrap();
            assert!(with("../images/link.jpg").unwrap_err().to_string().contains("link to a file outside"));
        }
        // The image folder the dataset's dataset.json names is inside the dataset.
        std::fs::write(dir.path().join("ds/dataset.json"), r#"{"format":"psvmark.dataset","version":1,"images":"../secret"}"#).unwrap();
        assert_eq!(with("../../secret/b.jpg").unwrap(), Some(outside.join("b.jpg")));
        assert!(with("../../../../../../etc/hostname").unwrap_err().to_string().contains("outside the dataset"));
        // A folder the user named is readable, by a relative or an absolute path; nothing else is.
        let named = |image: &str| confine_image(&label_path, image, &LabelFile::new(image, 1, 1).image_path(&label_path), std::slice::from_ref(&outside));
        std::fs::remove_file(dir.path().join("ds/dataset.json")).unwrap();
        assert_eq!(named("../../secret/b.jpg").unwrap(), Some(outside.join("b.jpg")));
        assert_eq!(named(&absolute).unwrap(), Some(outside.join("b.jpg")));
        assert!(named("../../../../../../etc/hostname").unwrap_err().to_string().contains("--allow-images-in"));
        assert!(named("/etc/hostname").unwrap_err().to_string().contains("absolute path"));
        assert_eq!(named("../images/a.jpg").unwrap(), Some(images.join("a.jpg")));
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
            (base("").replace("\"width\":4", "\"width\":4294967295"), "image size 4294967295x4 is over psvmark's limit of 20000 pixels a side"),
            (base(r#"{"id":1,"class":"white_solid","points":[[0,0],[1,1],[1e300,0]]}"#), "point 2 [1e300, 0.0] is beyond psvmark's limit of ±100000 pixels"),
            (base(&format!(r#"{{"id":1,"class":"white_solid","points":[{}]}}"#, vec!["[1,1]"; 100_001].join(","))), "polygon has 100001 points, over psvmark's limit of 100000"),
            (
                base(&(1..=5001).map(|i| format!(r#"{{"id":{i},"class":"white_solid","points":[[0,0],[1,1],[2,0]]}}"#)).collect::<Vec<_>>().join(",")),
                "5001 regions, over psvmark's limit of 5000 per label file",
            ),
            (base("").replace(r#""regions""#, &format!(r#""deep":{}{},"regions""#, "[".repeat(200), "]".repeat(200))), "recursion limit exceeded"),
        ];
        for (text, expected) in cases {
            let err = parse(&text).unwrap_err().to_string();
            assert!(err.starts_with("labels/a.json: "), "{err}");
            assert!(err.contains(expected), "`{err}` lacks `{expected}`");
        }
    }

    #[test]
    fn a_label_file_over_the_size_limit_is_not_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge.json");
        let file = std::fs::File::create(&path).unwrap();
        file.set_len(super::super::MAX_TEXT_FILE_BYTES + 1).unwrap();
        let err = LabelFile::load(&path, &ClassTable::default()).unwrap_err().to_string();
        assert!(err.contains("huge.json") && err.contains("over psvmark's limit of 64 MB"), "{err}");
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
