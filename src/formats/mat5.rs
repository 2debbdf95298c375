//! The numeric matrices of a MATLAB level-5 MAT-file (the format `save` writes by default,
//! as the ps2.0 benchmark ships its labels): the 128-byte header, then data elements, each
//! a matrix or a zlib-compressed matrix. Read: real, non-sparse numeric arrays of any
//! element type (MATLAB stores a double array of small integers as bytes), little- or
//! big-endian. Skipped: cells, structs, sparse, character and complex arrays.
//! Specification: MathWorks, "MAT-File Format", level 5 (the data types 1–16 below).

use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

const HEADER_BYTES: usize = 128;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
/// Array classes of numeric arrays (mxDOUBLE_CLASS .. mxUINT64_CLASS).
const NUMERIC_CLASSES: std::ops::RangeInclusive<u32> = 6..=15;
/// A MAT-file of slot labels is a few KB; nothing larger is inflated.
const MAX_BYTES: usize = 64 << 20;

/// A real matrix: `rows` x `columns`, values by row.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    pub rows: usize,
    pub columns: usize,
    values: Vec<f64>,
}

impl Matrix {
    pub fn row(&self, r: usize) -> &[f64] {
        &self.values[r * self.columns..(r + 1) * self.columns]
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
    big_endian: bool,
    path: &'a Path,
}

impl<'a> Reader<'a> {
    fn fail(&self, what: &str) -> Error {
        Error::invalid(self.path, format!("not a readable MAT-file: {what} at byte {}", self.at))
    }

    fn u32(&mut self) -> Result<u32> {
        let bytes: [u8; 4] = self.bytes.get(self.at..self.at + 4).and_then(|b| b.try_into().ok()).ok_or_else(|| self.fail("truncated"))?;
        self.at += 4;
        Ok(if self.big_endian { u32::from_be_bytes(bytes) } else { u32::from_le_bytes(bytes) })
    }

    /// The next data element: its type and its bytes (the small form packs up to 4 bytes
    /// into the tag); the reader moves past its padding to 8 bytes.
    fn element(&mut self) -> Result<(u32, &'a [u8])> {
        let first = self.u32()?;
        let (kind, size, small) = if first >> 16 != 0 { (first & 0xffff, (first >> 16) as usize, true) } else { (first, self.u32()? as usize, false) };
        let capacity = if small { 4 } else { size };
        if small && size > 4 {
            return Err(self.fail("a small element of more than 4 bytes"));
        }
        let data = self.bytes.get(self.at..self.at + size).ok_or_else(|| self.fail("an element past the end"))?;
        self.at += if small { 4 } else { capacity.div_ceil(8) * 8 };
        Ok((kind, data))
    }

    fn done(&self) -> bool {
        self.at + 8 > self.bytes.len()
    }
}

/// The values of a numeric data element of `kind`.
fn numbers(kind: u32, data: &[u8], big_endian: bool, reader: &Reader) -> Result<Vec<f64>> {
    macro_rules! read {
        ($t:ty) => {{
            const N: usize = std::mem::size_of::<$t>();
            data.chunks_exact(N)
                .map(|c| {
                    let b: [u8; N] = c.try_into().expect("chunks of N");
                    (if big_endian { <$t>::from_be_bytes(b) } else { <$t>::from_le_bytes(b) }) as f64
                })
                .collect()
        }};
    }
    Ok(match kind {
        1 => read!(i8),
        2 => read!(u8),
        3 => read!(i16),
        4 => read!(u16),
        5 => read!(i32),
        6 => read!(u32),
        7 => read!(f32),
        9 => read!(f64),
        12 => read!(i64),
        13 => read!(u64),
        other => return Err(reader.fail(&format!("numbers of data type {other}"))),
    })
}

/// The named numeric matrices of the MAT-file at `path`.
pub fn read_matrices(path: &Path) -> Result<BTreeMap<String, Matrix>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if bytes.len() > MAX_BYTES {
        return Err(Error::invalid(path, format!("is {} bytes; a MAT-file of labels is at most {MAX_BYTES}", bytes.len())));
    }
    parse_matrices(&bytes, path)
}

/// [`read_matrices`] of a file's bytes; errors name `path`.
pub fn parse_matrices(bytes: &[u8], path: &Path) -> Result<BTreeMap<String, Matrix>> {
    let endian = bytes.get(126..128).ok_or_else(|| Error::invalid(path, "not a MAT-file: shorter than its 128-byte header"))?;
    let big_endian = match endian {
        b"IM" => false,
        b"MI" => true,
        _ => return Err(Error::invalid(path, "not a level-5 MAT-file (no endian mark in its header; MATLAB 7.3 files are HDF5 and not read)")),
    };
    let mut reader = Reader { bytes, at: HEADER_BYTES, big_endian, path };
    let mut matrices = BTreeMap::new();
    while !reader.done() {
        let (kind, data) = reader.element()?;
        let inflated;
        let (kind, data) = if kind == MI_COMPRESSED {
            let mut out = Vec::new();
            flate2::read::ZlibDecoder::new(data).take(MAX_BYTES as u64 + 1).read_to_end(&mut out).map_err(|e| Error::invalid(path, format!("a compressed element does not inflate: {e}")))?;
            if out.len() > MAX_BYTES {
                return Err(Error::invalid(path, "a compressed element inflates to more than 64 MB"));
            }
            inflated = out;
            let mut inner = Reader { bytes: &inflated, at: 0, big_endian, path };
            inner.element().map(|(k, d)| (k, d.to_vec()))?
        } else {
            (kind, data.to_vec())
        };
        if kind == MI_MATRIX
            && let Some((name, matrix)) = matrix(&data, big_endian, path)?
        {
            matrices.insert(name, matrix);
        }
    }
    Ok(matrices)
}

/// A miMATRIX element's name and values, when it is a real numeric 2-D array.
fn matrix(data: &[u8], big_endian: bool, path: &Path) -> Result<Option<(String, Matrix)>> {
    let mut reader = Reader { bytes: data, at: 0, big_endian, path };
    let (_, flags) = reader.element()?;
    let flags_reader = Reader { bytes: flags, at: 0, big_endian, path };
    let flags = numbers(6, flags.get(..4).ok_or_else(|| flags_reader.fail("array flags"))?, big_endian, &flags_reader)?[0] as u32;
    let (class, complex) = (flags & 0xff, flags & 0x800 != 0);
    let (dims_kind, dims) = reader.element()?;
    let dims = numbers(dims_kind, dims, big_endian, &reader)?;
    let (_, name) = reader.element()?;
    let name = String::from_utf8_lossy(name).into_owned();
    if !NUMERIC_CLASSES.contains(&class) || complex || dims.len() != 2 {
        return Ok(None);
    }
    // No dimension of a matrix in a file this size holds more values than the file has bytes.
    let most = (MAX_BYTES / 8) as f64;
    if dims.iter().any(|&d| !(0.0..=most).contains(&d) || d.fract() != 0.0) {
        return Err(reader.fail(&format!("`{name}` declares {} x {} values, over {most} a side", dims[0], dims[1])));
    }
    let (rows, columns) = match (dims[0] as usize, dims[1] as usize) {
        // An empty matrix is 0 x 0, however it is shaped: 10^6 rows of nothing are no rows.
        (rows, columns) if rows == 0 || columns == 0 => (0, 0),
        shape => shape,
    };
    let (kind, real) = reader.element()?;
    let column_major = numbers(kind, real, big_endian, &reader)?;
    if column_major.len() != rows * columns {
        return Err(reader.fail(&format!("`{name}` holds {} values for {rows} x {columns}", column_major.len())));
    }
    let values = (0..rows * columns).map(|i| column_major[(i % columns) * rows + i / columns]).collect();
    Ok(Some((name, Matrix { rows, columns, values })))
}

#[cfg(test)]
pub mod tests {
    use super::*;
    use std::io::Write;

    fn element(kind: u32, data: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend(kind.to_le_bytes());
        out.extend((data.len() as u32).to_le_bytes());
        out.extend(data);
        out.resize(out.len().div_ceil(8) * 8, 0);
        out
    }

    /// A MAT-file of double matrices as MATLAB writes them: each compressed when `compress`,
    /// values stored as bytes when they are small integers (as MATLAB does), else as doubles.
    pub fn write_mat(matrices: &[(&str, usize, usize, Vec<f64>)], compress: bool) -> Vec<u8> {
        let mut file = vec![b' '; 116];
        file[..30].copy_from_slice(b"MATLAB 5.0 MAT-file, psvmark  ");
        file.extend([0u8; 8]);
        file.extend(0x0100u16.to_le_bytes());
        file.extend(b"IM");
        for (name, rows, columns, by_row) in matrices {
            let column_major: Vec<f64> = (0..rows * columns).map(|i| by_row[(i % rows) * columns + i / rows]).collect();
            let mut body = element(6, &[6u32.to_le_bytes(), 0u32.to_le_bytes()].concat());
            body.extend(element(5, &[(*rows as i32).to_le_bytes(), (*columns as i32).to_le_bytes()].concat()));
            body.extend(element(1, name.as_bytes()));
            if column_major.iter().all(|v| v.fract() == 0.0 && (0.0..=255.0).contains(v)) {
                body.extend(element(2, &column_major.iter().map(|&v| v as u8).collect::<Vec<_>>()));
            } else {
                body.extend(element(9, &column_major.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<_>>()));
            }
            let matrix = element(MI_MATRIX, &body);
            if compress {
                let mut encoder = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
                encoder.write_all(&matrix).unwrap();
                file.extend(element(MI_COMPRESSED, &encoder.finish().unwrap()));
            } else {
                file.extend(matrix);
            }
        }
        file
    }

    #[test]
    fn reads_plain_and_compressed_matrices_by_row() {
        let marks = vec![100.5, 300.0, 350.5, 300.0, 600.25, 301.0];
        for compress in [false, true] {
            let bytes = write_mat(&[("marks", 3, 2, marks.clone()), ("slots", 2, 4, vec![1.0, 2.0, 1.0, 90.0, 2.0, 3.0, 1.0, 90.0])], compress);
            let matrices = parse_matrices(&bytes, Path::new("a.mat")).unwrap();
            assert_eq!((matrices["marks"].rows, matrices["marks"].columns), (3, 2));
            assert_eq!(matrices["marks"].row(2), [600.25, 301.0]);
            assert_eq!(matrices["slots"].row(1), [2.0, 3.0, 1.0, 90.0], "small integers stored as bytes");
        }
    }

    #[test]
    fn broken_files_are_refused_with_the_reason() {
        let path = Path::new("b.mat");
        assert!(parse_matrices(b"short", path).unwrap_err().to_string().contains("shorter than its 128-byte header"));
        let mut hdf5 = vec![b' '; 128];
        hdf5[126..].copy_from_slice(b"xx");
        assert!(parse_matrices(&hdf5, path).unwrap_err().to_string().contains("HDF5"));
        let whole = write_mat(&[("marks", 1, 2, vec![1.5, 2.5])], false);
        for cut in [136, 150, whole.len() - 3] {
            assert!(parse_matrices(&whole[..cut], path).is_err(), "cut at {cut}");
        }
        let mut bad_zlib = write_mat(&[("marks", 1, 2, vec![1.5, 2.5])], true);
        let last = bad_zlib.len() - 9;
        bad_zlib[136..last].fill(0xAB);
        assert!(parse_matrices(&bad_zlib, path).unwrap_err().to_string().contains("does not inflate"));
    }

    #[test]
    fn absurd_shapes_are_refused_and_empty_ones_hold_no_rows() {
        // Found by fuzzing: 10^9 rows of no columns became 10^9 empty rows, 24 GB.
        let bytes = include_bytes!("../../fuzz/regressions/ps2_mat/a-billion-empty-rows.mat");
        let error = parse_matrices(bytes, Path::new("c.mat")).unwrap_err().to_string();
        assert!(error.contains("`marks` declares 1543962626 x -5 values, over 8388608 a side"), "{error}");
        let empty = parse_matrices(&write_mat(&[("slots", 1_000_000, 0, Vec::new())], false), Path::new("d.mat")).unwrap();
        assert_eq!((empty["slots"].rows, empty["slots"].columns), (0, 0));
        let error = parse_matrices(&write_mat(&[("marks", 9_000_000, 0, Vec::new())], false), Path::new("e.mat")).unwrap_err().to_string();
        assert!(error.contains("e.mat") && error.contains("`marks` declares 9000000 x 0 values, over 8388608 a side"), "{error}");
    }
}
