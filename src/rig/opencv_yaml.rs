//! OpenCV `FileStorage` YAML (`%YAML:1.0`, `!!opencv-matrix` nodes with rows, cols, dt and
//! data), as OpenCV's calibration tools write it, and the plain-YAML camera files of ROS's
//! `camera_calibration` (matrices as `{rows, cols, data}` without a tag).
//!
//! Written by hand: `%YAML:1.0` is not a valid YAML directive, so general YAML parsers
//! refuse these files before reading a key; what the calibration tools write is a flat
//! mapping of scalars and matrices, which this reads whole (flow sequences across lines,
//! quoted strings, comments) and nothing more.

use crate::{Error, Result};
use nalgebra::DMatrix;
use std::path::Path;

/// One top-level value of a FileStorage file.
#[derive(Clone, Debug, PartialEq)]
pub enum Node {
    Matrix(Matrix),
    Number(f64),
    Text(String),
    /// A flow sequence of numbers, `[ 1, 2, 3 ]`.
    Numbers(Vec<f64>),
}

/// An `!!opencv-matrix`: `dt` is OpenCV's element type code (`d` f64, `f` f32, `i` i32,
/// `u` u8, …); values are kept as f64.
#[derive(Clone, Debug, PartialEq)]
pub struct Matrix {
    pub rows: usize,
    pub cols: usize,
    pub dt: String,
    pub data: Vec<f64>,
}

impl Matrix {
    pub fn new(rows: usize, cols: usize, dt: &str, data: Vec<f64>) -> Self {
        Matrix { rows, cols, dt: dt.to_string(), data }
    }

    pub fn to_dmatrix(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.rows, self.cols, &self.data)
    }
}

/// The file's top-level keys in their order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FileStorage {
    pub entries: Vec<(String, Node)>,
}

impl FileStorage {
    pub fn read(path: &Path) -> Result<Self> {
        let text = crate::formats::read_text_file(path, "OpenCV YAML file")?;
        Self::parse(&text).map_err(|problem| Error::invalid(path, problem))
    }

    pub fn get(&self, key: &str) -> Option<&Node> {
        self.entries.iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }

    pub fn insert(&mut self, key: &str, node: Node) {
        match self.entries.iter_mut().find(|(k, _)| k == key) {
            Some(entry) => entry.1 = node,
            None => self.entries.push((key.to_string(), node)),
        }
    }

    /// The matrix under `key`, checked to have `rows` x `cols` elements (a 4x1 and a 1x4
    /// vector both pass as 4 elements when `rows * cols` matches and one of them is 1).
    pub fn matrix(&self, key: &str, rows: usize, cols: usize) -> std::result::Result<&Matrix, String> {
        match self.get(key) {
            Some(Node::Matrix(m)) => {
                let vector_ok = (rows == 1 || cols == 1) && (m.rows == 1 || m.cols == 1) && m.data.len() == rows * cols;
                if (m.rows == rows && m.cols == cols) || vector_ok {
                    Ok(m)
                } else {
                    Err(format!("`{key}` is {}x{}, expected {rows}x{cols}", m.rows, m.cols))
                }
            }
            Some(_) => Err(format!("`{key}` is not a matrix")),
            None => Err(format!("no `{key}` matrix")),
        }
    }

    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let lines: Vec<(usize, &str)> = text
            .lines()
            .enumerate()
            .map(|(i, line)| (i + 1, strip_comment(line)))
            .filter(|(_, line)| !line.trim().is_empty())
            .filter(|(_, line)| !line.starts_with('%') && line.trim() != "---" && line.trim() != "...")
            .collect();
        let mut storage = FileStorage::default();
        let mut i = 0;
        while i < lines.len() {
            let (number, line) = lines[i];
            if line.starts_with(' ') || line.starts_with('\t') {
                return Err(format!("line {number}: unexpected indentation"));
            }
            let (key, rest) = split_key(line).ok_or_else(|| format!("line {number}: expected `key: value`"))?;
            i += 1;
            let rest = rest.trim();
            let is_matrix_tag = rest.starts_with("!!opencv-matrix");
            if rest.is_empty() || is_matrix_tag {
                if !is_matrix_tag && rest.starts_with("!!") {
                    return Err(format!("line {number}: `{key}` has the unsupported type {rest}"));
                }
                let (fields, next) = read_block(&lines, i)?;
                i = next;
                storage.entries.push((key.to_string(), Node::Matrix(matrix_from_fields(key, number, &fields)?)));
            } else {
                let (value, next) = read_flow_value(&lines, i - 1, rest)?;
                i = next;
                storage.entries.push((key.to_string(), scalar_node(&value, number)?));
            }
        }
        Ok(storage)
    }

    /// The file as OpenCV writes it (`cv::FileStorage` with the `.yaml` extension).
    pub fn to_yaml(&self) -> String {
        let mut out = String::from("%YAML:1.0\n---\n");
        for (key, node) in &self.entries {
            match node {
                Node::Matrix(m) => {
                    out.push_str(&format!("{key}: !!opencv-matrix\n   rows: {}\n   cols: {}\n   dt: {}\n   data: [", m.rows, m.cols, m.dt));
                    let integer = matches!(m.dt.as_str(), "i" | "u" | "c" | "s" | "w");
                    let values: Vec<String> = m.data.iter().map(|v| if integer { format!("{}", *v as i64) } else { format_float(*v) }).collect();
                    for (j, value) in values.iter().enumerate() {
                        if j > 0 {
                            out.push(',');
                            out.push_str(if j % 4 == 0 { "\n       " } else { " " });
                        } else {
                            out.push(' ');
                        }
                        out.push_str(value);
                    }
                    out.push_str(" ]\n");
                }
                Node::Number(v) => out.push_str(&format!("{key}: {}\n", format_float(*v))),
                Node::Text(t) => out.push_str(&format!("{key}: \"{}\"\n", t.replace('\\', "\\\\").replace('"', "\\\""))),
                Node::Numbers(values) => {
                    let joined: Vec<String> = values.iter().map(|v| format_float(*v)).collect();
                    out.push_str(&format!("{key}: [ {} ]\n", joined.join(", ")));
                }
            }
        }
        out
    }
}

/// Shortest text that reads back as the same f64 (Rust's `{:?}`), in OpenCV's style for
/// whole numbers (`1.` rather than `1.0`).
fn format_float(value: f64) -> String {
    let text = format!("{value:?}");
    text.strip_suffix(".0").map(|t| format!("{t}.")).unwrap_or(text)
}

fn strip_comment(line: &str) -> &str {
    let mut quoted = false;
    for (i, c) in line.char_indices() {
        match c {
            '"' => quoted = !quoted,
            '#' if !quoted && (i == 0 || line[..i].ends_with(' ')) => return line[..i].trim_end(),
            _ => {}
        }
    }
    line.trim_end()
}

fn split_key(line: &str) -> Option<(&str, &str)> {
    let colon = line.find(": ").or_else(|| line.ends_with(':').then(|| line.len() - 1))?;
    let key = line[..colon].trim();
    (!key.is_empty()).then(|| (key.trim_matches('"'), &line[colon + 1..]))
}

/// A value that may be a flow sequence continued over several lines.
fn read_flow_value(lines: &[(usize, &str)], index: usize, first: &str) -> std::result::Result<(String, usize), String> {
    let mut value = first.to_string();
    let mut next = index + 1;
    if value.starts_with('[') {
        while !value.contains(']') {
            let Some((_, line)) = lines.get(next) else {
                return Err(format!("line {}: `[` is never closed", lines[index].0));
            };
            value.push(' ');
            value.push_str(line.trim());
            next += 1;
        }
    }
    Ok((value, next))
}

/// A nested mapping's field: its line number, key and value text.
type Field<'a> = (usize, &'a str, String);

/// The indented `key: value` lines of a nested mapping, and the index of the line after.
fn read_block<'a>(lines: &[(usize, &'a str)], start: usize) -> std::result::Result<(Vec<Field<'a>>, usize), String> {
    let mut fields = Vec::new();
    let mut i = start;
    while let Some(&(number, line)) = lines.get(i) {
        if !(line.starts_with(' ') || line.starts_with('\t')) {
            break;
        }
        let (key, rest) = split_key(line.trim_start()).ok_or_else(|| format!("line {number}: expected `key: value`"))?;
        let (value, next) = read_flow_value(lines, i, rest.trim())?;
        fields.push((number, key, value));
        i = next;
    }
    Ok((fields, i))
}

fn matrix_from_fields(key: &str, line: usize, fields: &[Field]) -> std::result::Result<Matrix, String> {
    let field = |name: &str| fields.iter().find(|(_, k, _)| *k == name);
    let count = |name: &str| -> std::result::Result<usize, String> {
        let (number, _, value) = field(name).ok_or_else(|| format!("line {line}: `{key}` has no `{name}`"))?;
        value.trim().parse().map_err(|_| format!("line {number}: `{key}.{name}` is not a count: {value}"))
    };
    let (rows, cols) = (count("rows")?, count("cols")?);
    let dt = field("dt").map_or("d".to_string(), |(_, _, v)| v.trim().trim_matches('"').to_string());
    let (number, _, data) = field("data").ok_or_else(|| format!("line {line}: `{key}` has no `data`"))?;
    let data = parse_numbers(data).map_err(|problem| format!("line {number}: `{key}.data`: {problem}"))?;
    if rows.checked_mul(cols) != Some(data.len()) {
        return Err(format!("line {number}: `{key}` is {rows}x{cols} but has {} values", data.len()));
    }
    Ok(Matrix { rows, cols, dt, data })
}

fn parse_numbers(text: &str) -> std::result::Result<Vec<f64>, String> {
    let inner = text.trim().strip_prefix('[').and_then(|t| t.strip_suffix(']')).ok_or_else(|| format!("expected [ … ], found {text}"))?;
    inner
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| parse_number(t).ok_or_else(|| format!("`{t}` is not a number")))
        .collect()
}

/// OpenCV writes `.Nan` and `.Inf` as YAML does; `1.` is a number too.
fn parse_number(text: &str) -> Option<f64> {
    match text {
        ".Nan" | ".nan" | ".NaN" => Some(f64::NAN),
        ".Inf" | ".inf" | "+.Inf" => Some(f64::INFINITY),
        "-.Inf" | "-.inf" => Some(f64::NEG_INFINITY),
        _ => text.parse().ok(),
    }
}

fn scalar_node(value: &str, line: usize) -> std::result::Result<Node, String> {
    let value = value.trim();
    if value.starts_with('[') {
        return parse_numbers(value).map(Node::Numbers).map_err(|problem| format!("line {line}: {problem}"));
    }
    if let Some(number) = parse_number(value) {
        return Ok(Node::Number(number));
    }
    let unquoted = value
        .strip_prefix('"')
        .and_then(|v| v.strip_suffix('"'))
        .map(|v| v.replace("\\\"", "\"").replace("\\\\", "\\"))
        .unwrap_or_else(|| value.to_string());
    Ok(Node::Text(unquoted))
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPENCV_FILE: &str = "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 3.0245305983229298e+02, 0., 4.9664001463163459e+02, 0.,\n       3.2074618594392325e+02, 3.3119980984361649e+02, 0., 0., 1. ]\nresolution: !!opencv-matrix\n   rows: 2\n   cols: 1\n   dt: i\n   data: [ 960, 640 ]\nscale_xy: !!opencv-matrix\n   rows: 2\n   cols: 1\n   dt: f\n   data: [ 6.99999988e-01, 8.00000012e-01 ]\n";

    #[test]
    fn reads_opencv_matrices() {
        let storage = FileStorage::parse(OPENCV_FILE).unwrap();
        let k = storage.matrix("camera_matrix", 3, 3).unwrap();
        assert_eq!(k.data[0], "3.0245305983229298e+02".parse::<f64>().unwrap());
        assert_eq!(k.data[8], 1.0);
        let resolution = storage.matrix("resolution", 2, 1).unwrap();
        assert_eq!((resolution.dt.as_str(), resolution.data.as_slice()), ("i", &[960.0, 640.0][..]));
        assert!(storage.matrix("scale_xy", 3, 1).unwrap_err().contains("expected 3x1"));
        assert!(storage.matrix("missing", 3, 1).unwrap_err().contains("no `missing`"));
    }

    #[test]
    fn round_trips_every_value_exactly() {
        let mut storage = FileStorage::parse(OPENCV_FILE).unwrap();
        storage.insert("rms", Node::Number(0.123456789012345));
        storage.insert("camera_name", Node::Text("front \"left\"".into()));
        storage.insert("flags", Node::Numbers(vec![1.0, 2.5]));
        let text = storage.to_yaml();
        assert!(text.starts_with("%YAML:1.0\n---\n"));
        assert_eq!(FileStorage::parse(&text).unwrap(), storage);
    }

    #[test]
    fn reads_ros_camera_files() {
        let ros = "image_width: 640\nimage_height: 480\ncamera_name: narrow_stereo\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [400, 0, 320, 0, 400, 240, 0, 0, 1]\ndistortion_model: equidistant  # a comment\ndistortion_coefficients:\n  rows: 1\n  cols: 4\n  data: [0.1, -0.01, 0.002, 0]\n";
        let storage = FileStorage::parse(ros).unwrap();
        assert_eq!(storage.get("distortion_model"), Some(&Node::Text("equidistant".into())));
        assert_eq!(storage.get("image_width"), Some(&Node::Number(640.0)));
        assert_eq!(storage.matrix("distortion_coefficients", 4, 1).unwrap().data, vec![0.1, -0.01, 0.002, 0.0]);
    }

    /// Every prefix of a real file, and the file with any one byte replaced by a character
    /// that matters to the syntax, parses or is refused; nothing panics.
    #[test]
    fn cut_or_damaged_files_never_panic() {
        let text = OPENCV_FILE;
        for end in (0..=text.len()).filter(|&i| text.is_char_boundary(i)) {
            let _ = FileStorage::parse(&text[..end]);
        }
        for at in (0..text.len()).filter(|&i| text.is_char_boundary(i) && text.is_char_boundary(i + 1)) {
            for replacement in ["[", "]", ":", " ", "\n", "\"", "#", "é", ",", "-", "!!", "\t"] {
                let damaged = format!("{}{replacement}{}", &text[..at], &text[at + 1..]);
                let _ = FileStorage::parse(&damaged);
            }
        }
    }

    #[test]
    fn names_the_line_of_a_broken_matrix() {
        let broken = OPENCV_FILE.replace("data: [ 960, 640 ]", "data: [ 960 ]");
        assert!(FileStorage::parse(&broken).unwrap_err().contains("`resolution` is 2x1 but has 1 values"));
        let unclosed = OPENCV_FILE.replace("data: [ 960, 640 ]", "data: [ 960, 640");
        assert!(FileStorage::parse(&unclosed).is_err());
        assert!(FileStorage::parse("just words\n").unwrap_err().contains("line 1"));
        let bad = OPENCV_FILE.replace("4.9664001463163459e+02", "abc");
        assert!(FileStorage::parse(&bad).unwrap_err().contains("`abc` is not a number"));
    }
}
