//! Parking-slot labels in the ps2.0 benchmark's model, in the JSON form the public
//! detectors read (DMPR-PS's `ps_json_label`, also read by GCN-Parking-Slot):
//!
//! ```json
//! { "marks": [[x, y, x2, y2, shape], ...], "slots": [[i, j, type, angle], ...] }
//! ```
//!
//! - `marks`: one marking point a row, in MATLAB's 1-based pixel coordinates (the centre
//!   of the top-left pixel is (1, 1); psvmark's is (0.5, 0.5), so psvmark = ps2.0 − 0.5).
//!   `(x2, y2)` is a second point along the mark's direction (into the slot); `shape` is
//!   0 for a T, 1 for an L. A row of two numbers (a mark without direction, as the
//!   benchmark's own `.mat` files give them) is read too.
//! - `slots`: the 1-based indices of a slot's two entrance marks, its type (psvmark writes
//!   1 perpendicular, 2 parallel, 3 slanted) and its angle in degrees (90 unless slanted);
//!   only the indices are needed, type and angle are optional when read.
//!
//! A file holding one mark or one slot as a flat list (`"marks": [x, y, x2, y2, s]`), as
//! the detectors' loaders also accept, is read too.

use crate::error::{Error, Result};
use crate::geometry::polygon::Point;
use crate::geometry::vector::{dot, line_angle_deg, sub, unit};
use crate::layout::marking_points::{MarkingPoint, PointShape, SlotKind};
use crate::layout::slots::Slot;
use crate::layout::{LayoutOptions, SceneLayout};
use serde_json::Value;
use std::path::Path;

/// The folder of a dataset that holds one ps2.0 slot file per image (`psvmark synth` writes it).
pub const SLOTS_DIR: &str = "slots";
/// MATLAB's pixel coordinates minus psvmark's.
const ONE_BASED: f64 = 0.5;
/// Larger than any label file of a 600 x 600 image; a bigger one is not read.
const MAX_FILE_BYTES: u64 = 4 << 20;

#[derive(Debug, Clone, PartialEq)]
pub struct Ps2Mark {
    /// In psvmark's pixel coordinates.
    pub position: Point,
    /// Unit vector into the slot, when the file gives it.
    pub direction: Option<Point>,
    pub shape: Option<PointShape>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Ps2Slot {
    /// 0-based indices into `marks`.
    pub marks: [usize; 2],
    pub kind: Option<SlotKind>,
    pub angle_deg: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct Ps2Labels {
    pub marks: Vec<Ps2Mark>,
    pub slots: Vec<Ps2Slot>,
}

fn kind_code(kind: SlotKind) -> u8 {
    match kind {
        SlotKind::Perpendicular => 1,
        SlotKind::Parallel => 2,
        SlotKind::Slanted => 3,
    }
}

fn kind_of_code(code: f64) -> Option<SlotKind> {
    match code as i64 {
        1 => Some(SlotKind::Perpendicular),
        2 => Some(SlotKind::Parallel),
        3 => Some(SlotKind::Slanted),
        _ => None,
    }
}

/// The rows of `value`: a list of lists, or one flat list (a single row).
fn rows(value: Option<&Value>, key: &str, path: &Path) -> Result<Vec<Vec<f64>>> {
    let Some(value) = value else { return Ok(Vec::new()) };
    let list = value.as_array().ok_or_else(|| Error::invalid(path, format!("`{key}` is not a list")))?;
    let number = |v: &Value, row: usize| v.as_f64().filter(|n| n.is_finite()).ok_or_else(|| Error::invalid(path, format!("{key}[{row}] holds {v}, not a finite number")));
    if list.iter().all(Value::is_number) && !list.is_empty() {
        return Ok(vec![list.iter().map(|v| number(v, 0)).collect::<Result<_>>()?]);
    }
    list.iter()
        .enumerate()
        .map(|(row, r)| {
            let r = r.as_array().ok_or_else(|| Error::invalid(path, format!("{key}[{row}] is not a list of numbers")))?;
            r.iter().map(|v| number(v, row)).collect()
        })
        .collect()
}

impl Ps2Labels {
    pub fn from_json(text: &str, path: &Path) -> Result<Self> {
        let value: Value = serde_json::from_str(text.trim_start_matches('\u{feff}')).map_err(|error| Error::Json { path: path.to_path_buf(), error })?;
        let object = value.as_object().ok_or_else(|| Error::invalid(path, "is not a JSON object with `marks` and `slots`"))?;
        if !object.contains_key("marks") {
            return Err(Error::invalid(path, "has no `marks`: not a ps2.0 label file"));
        }
        Self::from_rows(rows(object.get("marks"), "marks", path)?, rows(object.get("slots"), "slots", path)?, path)
    }

    /// The benchmark's own MAT-file: `marks` (a row of x, y per mark, 1-based) and `slots`
    /// (a row of two 1-based mark indices, then type and angle).
    pub fn from_mat(path: &Path) -> Result<Self> {
        Self::from_matrices(super::mat5::read_matrices(path)?, path)
    }

    /// [`Self::from_mat`] of the matrices of a MAT-file; errors name `path`.
    pub fn from_matrices(matrices: std::collections::BTreeMap<String, super::mat5::Matrix>, path: &Path) -> Result<Self> {
        let rows_of = |name: &str| matrices.get(name).map_or_else(Vec::new, |m| (0..m.rows).map(|r| m.row(r).to_vec()).collect());
        if !matrices.contains_key("marks") {
            return Err(Error::invalid(path, "has no `marks` matrix: not a ps2.0 label file"));
        }
        Self::from_rows(rows_of("marks"), rows_of("slots"), path)
    }

    fn from_rows(mark_rows: Vec<Vec<f64>>, slot_rows: Vec<Vec<f64>>, path: &Path) -> Result<Self> {
        let mut marks = Vec::new();
        for (index, row) in mark_rows.into_iter().enumerate() {
            if row.len() < 2 {
                return Err(Error::invalid(path, format!("marks[{index}] has {} numbers; a mark has at least x and y", row.len())));
            }
            let position = [row[0] - ONE_BASED, row[1] - ONE_BASED];
            let direction = (row.len() >= 4).then(|| [row[2] - row[0], row[3] - row[1]]).and_then(|d| {
                let n = d[0].hypot(d[1]);
                (n > 1e-9).then(|| [d[0] / n, d[1] / n])
            });
            let shape = row.get(4).map(|&s| if s < 0.5 { PointShape::T } else { PointShape::L });
            marks.push(Ps2Mark { position, direction, shape });
        }
        let mut slots = Vec::new();
        for (index, row) in slot_rows.into_iter().enumerate() {
            if row.len() < 2 {
                return Err(Error::invalid(path, format!("slots[{index}] has {} numbers; a slot names two marks", row.len())));
            }
            let mark = |k: usize| {
                let one_based = row[k];
                let valid = one_based.fract() == 0.0 && one_based >= 1.0 && one_based <= marks.len() as f64;
                valid.then(|| one_based as usize - 1).ok_or_else(|| Error::invalid(path, format!("slots[{index}] names mark {one_based}; there are {} (counted from 1)", marks.len())))
            };
            let pair = [mark(0)?, mark(1)?];
            if pair[0] == pair[1] {
                return Err(Error::invalid(path, format!("slots[{index}] names mark {} twice", pair[0] + 1)));
            }
            slots.push(Ps2Slot { marks: pair, kind: row.get(2).and_then(|&c| kind_of_code(c)), angle_deg: row.get(3).copied() });
        }
        Ok(Self { marks, slots })
    }

    /// A `.mat` file of the benchmark, or a JSON file of the detectors.
    pub fn load(path: &Path) -> Result<Self> {
        if is_mat(path) {
            return Self::from_mat(path);
        }
        let size = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
        if size > MAX_FILE_BYTES {
            return Err(Error::invalid(path, format!("is {size} bytes; a ps2.0 label file is at most {MAX_FILE_BYTES}")));
        }
        Self::from_json(&crate::formats::read_text_file(path, "ps2.0 slot file")?, path)
    }

    /// The JSON text: every mark with its direction (a point 50 px along it; the entrance's
    /// normal, away from the image centre, where the mark has none) and shape (T unless known).
    pub fn to_json(&self) -> String {
        let round = |v: f64| (v * 100.0).round() / 100.0;
        let marks: Vec<Value> = self
            .marks
            .iter()
            .map(|mark| {
                let [x, y] = [mark.position[0] + ONE_BASED, mark.position[1] + ONE_BASED];
                let d = mark.direction.unwrap_or([0.0, 1.0]);
                let shape = if mark.shape == Some(PointShape::L) { 1 } else { 0 };
                serde_json::json!([round(x), round(y), round(x + 50.0 * d[0]), round(y + 50.0 * d[1]), shape])
            })
            .collect();
        let slots: Vec<Value> = self
            .slots
            .iter()
            .map(|slot| {
                let kind = slot.kind.unwrap_or(SlotKind::Perpendicular);
                serde_json::json!([slot.marks[0] + 1, slot.marks[1] + 1, kind_code(kind), round(slot.angle_deg.unwrap_or(90.0))])
            })
            .collect();
        let mut text = serde_json::to_string_pretty(&serde_json::json!({ "marks": marks, "slots": slots })).expect("numbers always serialize");
        text.push('\n');
        text
    }

    /// Writes it atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::atomic::write_atomic(path, self.to_json().as_bytes())
    }
}

impl Ps2Labels {
    /// Its marks and slots as a layout of an image of `width` x `height` at `cm_per_px`:
    /// a mark without direction points along its slot's separators, away from the image
    /// centre (where the aisle is); slots reach the default depth of their kind.
    pub fn to_layout(&self, width: u32, height: u32, cm_per_px: f64, options: &LayoutOptions) -> SceneLayout {
        let centre = [width as f64 / 2.0, height as f64 / 2.0];
        let mut directions: Vec<Option<Point>> = self.marks.iter().map(|m| m.direction).collect();
        for slot in &self.slots {
            let [p, q] = slot.marks.map(|k| self.marks[k].position);
            let normal = unit([-(q[1] - p[1]), q[0] - p[0]]);
            let middle = [(p[0] + q[0]) / 2.0, (p[1] + q[1]) / 2.0];
            let away = if dot(normal, [middle[0] - centre[0], middle[1] - centre[1]]) >= 0.0 { normal } else { [-normal[0], -normal[1]] };
            for k in slot.marks {
                directions[k].get_or_insert(away);
            }
        }
        let marking_points: Vec<MarkingPoint> = self
            .marks
            .iter()
            .zip(&directions)
            .map(|(mark, direction)| MarkingPoint { position: mark.position, direction: direction.unwrap_or([0.0, 1.0]), shape: mark.shape.unwrap_or(PointShape::T) })
            .collect();
        let slots = self
            .slots
            .iter()
            .map(|slot| {
                let [p, q] = slot.marks.map(|k| &marking_points[k]);
                let direction = unit([p.direction[0] + q.direction[0], p.direction[1] + q.direction[1]]);
                let entrance_cm = (q.position[0] - p.position[0]).hypot(q.position[1] - p.position[1]) * cm_per_px;
                let angle = line_angle_deg(sub(q.position, p.position), direction);
                let kind = slot.kind.unwrap_or(SlotKind::of_shape(entrance_cm, angle));
                let depth = if kind == SlotKind::Parallel { options.default_depth_cm.1 } else { options.default_depth_cm.0 } / cm_per_px;
                let along = |from: Point| [from[0] + direction[0] * depth, from[1] + direction[1] * depth];
                Slot { corners: [p.position, q.position, along(q.position), along(p.position)], kind, entrance_points: Some(slot.marks), depth_seen: false }
            })
            .collect();
        SceneLayout { width, height, cm_per_px, marking_points, slots, lanes: Vec::new() }
    }

    /// The marking points and slots of `layout`. The ps2.0 model knows a slot only by its two
    /// entrance marks, so a slot found between separators, without marking points, gets
    /// its entrance ends as marks (an existing mark within a pixel is reused), pointing
    /// along its sides, of unknown shape.
    pub fn from_layout(layout: &SceneLayout) -> Self {
        let mut marks: Vec<Ps2Mark> = layout.marking_points.iter().map(|p| Ps2Mark { position: p.position, direction: Some(p.direction), shape: Some(p.shape) }).collect();
        let mut mark_at = |position: Point, side_end: Point| {
            if let Some(k) = marks.iter().position(|m| (m.position[0] - position[0]).hypot(m.position[1] - position[1]) <= 1.0) {
                return k;
            }
            marks.push(Ps2Mark { position, direction: Some(unit(sub(side_end, position))), shape: None });
            marks.len() - 1
        };
        let slots = layout
            .slots
            .iter()
            .map(|slot| {
                let [a, b, c, d] = slot.corners;
                let pair = slot.entrance_points.unwrap_or_else(|| [mark_at(a, d), mark_at(b, c)]);
                Ps2Slot { marks: pair, kind: Some(slot.kind), angle_deg: Some(slot.angle_deg()) }
            })
            .collect();
        Self { marks, slots }
    }
}

fn is_mat(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("mat"))
}

/// The extensions of ps2.0 label files.
pub const PS2_EXTENSIONS: [&str; 2] = ["json", "mat"];

/// Whether `path` holds ps2.0 labels rather than psvmark's: a MAT-file, or a JSON object
/// with `marks`.
pub fn is_ps2_file(path: &Path) -> bool {
    if is_mat(path) {
        return path.is_file();
    }
    let Ok(text) = std::fs::read_to_string(path) else { return false };
    serde_json::from_str::<Value>(text.trim_start_matches('\u{feff}')).is_ok_and(|v| v.get("marks").is_some() && v.get("format").is_none())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels() -> Ps2Labels {
        Ps2Labels {
            marks: vec![
                Ps2Mark { position: [100.0, 299.5], direction: Some([0.0, 1.0]), shape: Some(PointShape::T) },
                Ps2Mark { position: [250.25, 299.5], direction: Some([0.6, 0.8]), shape: Some(PointShape::L) },
            ],
            slots: vec![Ps2Slot { marks: [0, 1], kind: Some(SlotKind::Slanted), angle_deg: Some(53.13) }],
        }
    }

    #[test]
    fn json_round_trip_keeps_marks_directions_shapes_and_slots() {
        let path = Path::new("a.json");
        let written = labels().to_json();
        let value: Value = serde_json::from_str(&written).unwrap();
        // 1-based on disk: psvmark's 100.0 is MATLAB's 100.5.
        assert_eq!(value["marks"][0], serde_json::json!([100.5, 300.0, 100.5, 350.0, 0]));
        assert_eq!(value["slots"][0], serde_json::json!([1, 2, 3, 53.13]));
        let read = Ps2Labels::from_json(&written, path).unwrap();
        assert_eq!(read.slots, labels().slots);
        for (a, b) in read.marks.iter().zip(&labels().marks) {
            assert_eq!((a.position, a.shape), (b.position, b.shape));
            let (d, e) = (a.direction.unwrap(), b.direction.unwrap());
            assert!((d[0] - e[0]).abs() < 1e-3 && (d[1] - e[1]).abs() < 1e-3, "{d:?} {e:?}");
        }
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("s.json");
        labels().save(&file).unwrap();
        assert!(is_ps2_file(&file));
        assert_eq!(Ps2Labels::load(&file).unwrap().slots.len(), 1);
    }

    #[test]
    fn the_detectors_flat_rows_and_marks_without_direction_are_read() {
        let one = Ps2Labels::from_json(r#"{"marks": [10.5, 20.5, 10.5, 60.5, 1], "slots": []}"#, Path::new("x")).unwrap();
        assert_eq!(one.marks[0].position, [10.0, 20.0]);
        assert_eq!(one.marks[0].shape, Some(PointShape::L));
        let bare = Ps2Labels::from_json(r#"{"marks": [[10, 20], [260, 20]], "slots": [[1, 2]]}"#, Path::new("x")).unwrap();
        assert_eq!((bare.marks[1].direction, bare.marks[1].shape), (None, None));
        assert_eq!(bare.slots[0], Ps2Slot { marks: [0, 1], kind: None, angle_deg: None });
    }

    #[test]
    fn slots_found_between_separators_get_their_entrance_ends_as_marks() {
        // Two slots side by side, sharing the separator at x = 350, opening downwards.
        let slot = |x0: f64, x1: f64| Slot::between_separators([[x0, 700.0], [x1, 700.0], [x1, 1200.0], [x0, 1200.0]], 1.0);
        let layout = SceneLayout { width: 1000, height: 1300, cm_per_px: 1.0, marking_points: Vec::new(), slots: vec![slot(100.0, 350.0), slot(350.0, 600.0)], lanes: Vec::new() };
        let labels = Ps2Labels::from_layout(&layout);
        assert_eq!(labels.slots.iter().map(|s| s.marks).collect::<Vec<_>>(), [[0, 1], [1, 2]], "the shared corner is one mark");
        assert_eq!(labels.marks.iter().map(|m| m.position).collect::<Vec<_>>(), [[100.0, 700.0], [350.0, 700.0], [600.0, 700.0]]);
        assert!(labels.marks.iter().all(|m| m.direction == Some([0.0, 1.0]) && m.shape.is_none()), "along the sides, into the slot");
        assert_eq!(labels.slots[0].kind, Some(SlotKind::Perpendicular));
    }

    #[test]
    fn a_layout_of_known_slots_goes_to_ps2_and_back() {
        // Two perpendicular slots from three T marks 250 px apart at 1 cm per pixel, the
        // marks' directions left out (as in the benchmark's .mat files).
        let bare = Ps2Labels::from_json(r#"{"marks": [[100.5, 700.5], [350.5, 700.5], [600.5, 700.5]], "slots": [[1, 2], [2, 3]]}"#, Path::new("x")).unwrap();
        let layout = bare.to_layout(1000, 1000, 1.0, &LayoutOptions::default());
        assert_eq!(layout.slots.len(), 2);
        for slot in &layout.slots {
            assert_eq!((slot.kind, slot.depth_seen), (SlotKind::Perpendicular, false));
            assert!(slot.corners[2][1] > 700.0 + 499.0, "the slots open away from the car, below: {slot:?}");
        }
        assert!(layout.marking_points.iter().all(|p| p.direction == [0.0, 1.0]), "{:?}", layout.marking_points);
        let again = Ps2Labels::from_layout(&layout);
        assert_eq!(again.slots.iter().map(|s| s.marks).collect::<Vec<_>>(), [[0, 1], [1, 2]]);
        assert_eq!(again.marks[2].position, [600.0, 700.0]);
    }

    #[test]
    fn the_benchmarks_mat_files_are_read() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("p.mat");
        let mat = super::super::mat5::tests::write_mat(&[("marks", 3, 2, vec![100.5, 700.5, 350.5, 700.5, 600.5, 700.5]), ("slots", 2, 4, vec![1.0, 2.0, 1.0, 90.0, 2.0, 3.0, 1.0, 90.0])], true);
        std::fs::write(&file, mat).unwrap();
        assert!(is_ps2_file(&file));
        let labels = Ps2Labels::load(&file).unwrap();
        assert_eq!(labels.marks.iter().map(|m| m.position).collect::<Vec<_>>(), [[100.0, 700.0], [350.0, 700.0], [600.0, 700.0]]);
        assert_eq!(labels.slots[1], Ps2Slot { marks: [1, 2], kind: Some(SlotKind::Perpendicular), angle_deg: Some(90.0) });
        std::fs::write(&file, super::super::mat5::tests::write_mat(&[("points", 1, 2, vec![1.0, 2.0])], false)).unwrap();
        assert!(Ps2Labels::load(&file).unwrap_err().to_string().contains("has no `marks` matrix"));
    }

    #[test]
    fn broken_files_name_the_problem() {
        let error = |text: &str| Ps2Labels::from_json(text, Path::new("p.json")).unwrap_err().to_string();
        assert!(error("[1]").contains("not a JSON object"));
        assert!(error(r#"{"slots": []}"#).contains("has no `marks`"));
        assert!(error(r#"{"marks": [[1]]}"#).contains("marks[0] has 1 numbers"));
        assert!(error(r#"{"marks": [[1, "a"]]}"#).contains("marks[0] holds \"a\""));
        assert!(error(r#"{"marks": [[1, 2]], "slots": [[1, 2]]}"#).contains("names mark 2; there are 1"));
        assert!(error(r#"{"marks": [[1, 2], [3, 4]], "slots": [[2, 2]]}"#).contains("names mark 2 twice"));
        assert!(error(r#"{"marks": [[1, 2], [3, 4]], "slots": [[0.5, 2]]}"#).contains("names mark 0.5"));
        // Found by fuzzing: mark 0 (one before the first) once overflowed the index in debug builds.
        assert!(error(r#"{"marks": [[1, 2], [3, 4]], "slots": [[0, 2]]}"#).contains("names mark 0; there are 2"));
        assert!(!is_ps2_file(Path::new("/nonexistent.json")));
    }
}
