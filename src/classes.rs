//! The class table (SPEC §2): index, name, colour and hotkey of every class.
//! `labels/classes.json` is the one place the classes are defined; it is compiled
//! in as the default, and a dataset may bring its own `classes.json`.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Number of classes, background included. Label masks hold values `0..NUM_CLASSES`.
pub const NUM_CLASSES: usize = 6;

const DEFAULT_TABLE_JSON: &str = include_str!("../labels/classes.json");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassInfo {
    pub index: u8,
    pub name: String,
    /// RGB colour for overlays; `None` for background (never painted).
    pub color: Option<[u8; 3]>,
    pub hotkey: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassTable {
    pub format: String,
    pub version: u32,
    pub classes: Vec<ClassInfo>,
}

impl Default for ClassTable {
    fn default() -> Self {
        Self::parse(DEFAULT_TABLE_JSON, Path::new("labels/classes.json"))
            .expect("the bundled labels/classes.json is valid")
    }
}

impl ClassTable {
    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::formats::read_text_file(path, "class table")?;
        Self::parse(&text, path)
    }

    /// The dataset's own `classes.json` when it has one, else the bundled table.
    pub fn for_dataset(dataset_dir: &Path) -> Result<Self> {
        let own = dataset_dir.join("classes.json");
        if own.is_file() { Self::load(&own) } else { Ok(Self::default()) }
    }

    /// The one class table of several datasets used together (a training mix, a pooled
    /// score); datasets with different tables are refused.
    pub fn for_datasets(dataset_dirs: &[std::path::PathBuf]) -> Result<Self> {
        let Some((first, others)) = dataset_dirs.split_first() else { return Ok(Self::default()) };
        let table = Self::for_dataset(first)?;
        for other in others {
            if Self::for_dataset(other)? != table {
                return Err(Error::invalid(other, format!("has another class table than {}; datasets used together need one", first.display())));
            }
        }
        Ok(table)
    }

    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let table: ClassTable = crate::formats::parse_json(text, path)?;
        table.validate(path)?;
        Ok(table)
    }

    fn validate(&self, path: &Path) -> Result<()> {
        if self.classes.len() != NUM_CLASSES {
            return Err(Error::invalid(
                path,
                format!("expected {NUM_CLASSES} classes (background + 5), found {}", self.classes.len()),
            ));
        }
        for (i, class) in self.classes.iter().enumerate() {
            if class.index as usize != i {
                return Err(Error::invalid(
                    path,
                    format!("class `{}` has index {}, expected {i} (classes must be listed in index order)", class.name, class.index),
                ));
            }
            if self.classes[..i].iter().any(|c| c.name == class.name) {
                return Err(Error::invalid(path, format!("class name `{}` appears twice", class.name)));
            }
        }
        Ok(())
    }

    pub fn index_of(&self, name: &str) -> Option<u8> {
        self.classes.iter().find(|c| c.name == name).map(|c| c.index)
    }

    pub fn name(&self, index: u8) -> &str {
        &self.classes[index as usize].name
    }

    pub fn color(&self, index: u8) -> Option<[u8; 3]> {
        self.classes.get(index as usize).and_then(|c| c.color)
    }

    /// The five marking classes (everything but background), in index order.
    pub fn markings(&self) -> impl Iterator<Item = &ClassInfo> {
        self.classes.iter().skip(1)
    }

    pub fn names(&self) -> Vec<String> {
        self.classes.iter().map(|c| c.name.clone()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundled_table_matches_the_public_psv_indices() {
        let t = ClassTable::default();
        let names: Vec<_> = t.names();
        assert_eq!(names, ["background", "parking_slot", "white_solid", "white_dashed", "yellow_solid", "yellow_dashed"]);
        assert_eq!(t.color(1), Some([230, 60, 60]));
        assert_eq!(t.color(0), None);
        assert_eq!(t.index_of("yellow_dashed"), Some(5));
        assert_eq!(t.markings().count(), 5);
    }

    #[test]
    fn rejects_out_of_order_and_duplicate_classes() {
        let mut t = ClassTable::default();
        t.classes.swap(1, 2);
        let text = serde_json::to_string(&t).unwrap();
        let err = ClassTable::parse(&text, Path::new("c.json")).unwrap_err().to_string();
        assert!(err.contains("c.json") && err.contains("index"), "{err}");

        let mut t = ClassTable::default();
        t.classes[2].name = "parking_slot".into();
        let text = serde_json::to_string(&t).unwrap();
        let err = ClassTable::parse(&text, Path::new("c.json")).unwrap_err().to_string();
        assert!(err.contains("twice"), "{err}");
    }

    #[test]
    fn datasets_used_together_share_one_table() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        std::fs::create_dir_all(&a).unwrap();
        std::fs::create_dir_all(&b).unwrap();
        assert_eq!(ClassTable::for_datasets(&[a.clone(), b.clone()]).unwrap(), ClassTable::default());
        let mut own = ClassTable::default();
        own.classes[1].color = Some([1, 2, 3]);
        std::fs::write(b.join("classes.json"), serde_json::to_string(&own).unwrap()).unwrap();
        let err = ClassTable::for_datasets(&[a.clone(), b.clone()]).unwrap_err().to_string();
        assert!(err.contains("has another class table than") && err.contains(&a.display().to_string()), "{err}");
    }
}
