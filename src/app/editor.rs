//! What the labeler is doing on the canvas: the tool, the shape being drawn, the
//! selection and the drag in progress. Plain data; the canvas turns pointer input
//! into changes of it.

use super::history::Snapshot;
use crate::classes::NUM_CLASSES;
use crate::formats::label_file::Point;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tool {
    Select,
    Polygon,
    LaneBand,
}

impl Tool {
    pub fn name(self) -> &'static str {
        match self {
            Tool::Select => "Select",
            Tool::Polygon => "Polygon",
            Tool::LaneBand => "Lane band",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Selection {
    pub region: usize,
    /// A vertex picked by clicking it, for Delete.
    pub vertex: Option<usize>,
}

#[derive(Debug, Clone)]
pub enum Drag {
    Vertex { region: usize, vertex: usize, before: Snapshot },
    Region { region: usize, last: Point, before: Snapshot },
    Pan,
}

/// Default lane-band width in cm (= px): painted lane lines are 10–20 cm wide.
pub const DEFAULT_BAND_WIDTH_CM: f64 = 15.0;

#[derive(Debug, Clone)]
pub struct Editor {
    pub tool: Tool,
    /// Vertices of the polygon being drawn, or centre-line points of the lane band.
    pub draft: Vec<Point>,
    pub selection: Option<Selection>,
    pub drag: Option<Drag>,
    /// Class index (1..=5) of the next region drawn.
    pub class: u8,
    /// Lane-band width in cm per class index, remembered across images.
    pub band_widths: [f64; NUM_CLASSES],
    /// The note being typed for a region (its id), saved when the field loses focus, so
    /// one note is one undo step rather than one per keystroke.
    pub note_draft: Option<(u64, String)>,
}

impl Default for Editor {
    fn default() -> Self {
        Self {
            tool: Tool::Polygon,
            draft: Vec::new(),
            selection: None,
            drag: None,
            class: 1,
            band_widths: [DEFAULT_BAND_WIDTH_CM; NUM_CLASSES],
            note_draft: None,
        }
    }
}

impl Editor {
    /// Switches tools; a drawing tool starts without a selection, so that the
    /// class keys then set the class of the next region only.
    pub fn set_tool(&mut self, tool: Tool) {
        if tool != self.tool {
            self.draft.clear();
            if tool != Tool::Select {
                self.selection = None;
            }
        }
        self.tool = tool;
    }

    /// Forgets everything that refers to the previous image's regions.
    pub fn reset_for_new_labels(&mut self) {
        self.draft.clear();
        self.selection = None;
        self.drag = None;
    }

    pub fn band_width(&self) -> f64 {
        self.band_widths[self.class as usize]
    }

    pub fn select(&mut self, region: Option<usize>) {
        self.selection = region.map(|region| Selection { region, vertex: None });
    }

    pub fn selected_region(&self) -> Option<usize> {
        self.selection.map(|s| s.region)
    }

    /// What the labeler can do next, for the status bar.
    pub fn next_step_hint(&self, class_name: &str) -> String {
        let n = self.draft.len();
        match self.tool {
            Tool::Polygon if n == 0 => format!("Polygon ({class_name}): click the first corner of the marking"),
            Tool::Polygon if n < 3 => format!("Polygon ({class_name}): click the next corner ({n} placed); Backspace removes the last, Esc cancels"),
            Tool::Polygon => format!(
                "Polygon ({class_name}, {n} corners): click the next corner, or close by clicking the first corner, double-click or Enter"
            ),
            Tool::LaneBand if n == 0 => format!(
                "Lane band ({class_name}, {:.0} cm wide): click the start of the lane's centre line",
                self.band_width()
            ),
            Tool::LaneBand => format!(
                "Lane band ({class_name}, {:.0} cm wide, {n} points): click along the centre line; Enter or double-click finishes, Esc cancels",
                self.band_width()
            ),
            Tool::Select if self.selection.is_none() => {
                "Select: click a region (again to cycle through overlapping ones); P draws a polygon, L a lane band".into()
            }
            Tool::Select => "Selected: drag a vertex, an edge midpoint (inserts a vertex) or the region; Shift+click deletes a vertex; 1–5 change the class; Delete removes".into(),
        }
    }
}
