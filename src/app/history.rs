//! Undo and redo for one image: whole snapshots of the editable part of a label
//! file. Labels are small (a few hundred regions), so snapshots stay cheap and
//! every edit, however complex, undoes exactly.

use crate::formats::label_file::{Region, Review};

#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    pub regions: Vec<Region>,
    pub done: bool,
    pub review: Review,
}

#[derive(Debug, Default)]
pub struct History {
    undo: Vec<Snapshot>,
    redo: Vec<Snapshot>,
}

impl History {
    /// Remembers `before`, the state an edit just replaced.
    pub fn record(&mut self, before: Snapshot) {
        self.undo.push(before);
        self.redo.clear();
    }

    /// The state to go back to; `current` becomes redoable.
    pub fn undo(&mut self, current: Snapshot) -> Option<Snapshot> {
        let previous = self.undo.pop()?;
        self.redo.push(current);
        Some(previous)
    }

    pub fn redo(&mut self, current: Snapshot) -> Option<Snapshot> {
        let next = self.redo.pop()?;
        self.undo.push(current);
        Some(next)
    }

    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty()
    }

    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(done: bool) -> Snapshot {
        Snapshot { regions: Vec::new(), done, review: Review::default() }
    }

    #[test]
    fn undo_redo_walks_back_and_forth_and_a_new_edit_drops_redo() {
        let mut h = History::default();
        h.record(state(false));
        assert_eq!(h.undo(state(true)), Some(state(false)));
        assert_eq!(h.redo(state(false)), Some(state(true)));
        h.undo(state(true));
        h.record(state(false));
        assert!(!h.can_redo());
        assert!(h.can_undo());
    }
}
