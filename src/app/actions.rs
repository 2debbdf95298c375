//! Every keyboard action of the app, with its keys and the words the help
//! window and the tooltips show. This table is the one place keys are defined.

use egui::{Key, KeyboardShortcut, Modifiers};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    NextImage,
    PreviousImage,
    MarkDoneAndNext,
    Undo,
    Redo,
    Copy,
    CopyAll,
    Paste,
    Duplicate,
    Fit,
    OneToOne,
    SelectTool,
    PolygonTool,
    LaneBandTool,
    Class(u8),
    Finish,
    RemoveLastVertex,
    Cancel,
    Delete,
    Raise,
    Lower,
    ToggleHidden,
    ToggleLocked,
    ToggleOutline,
    ToggleLevels,
    Help,
}

pub struct Shortcut {
    pub action: Action,
    pub keys: &'static [KeyboardShortcut],
    pub description: &'static str,
}

const fn key(key: Key) -> KeyboardShortcut {
    KeyboardShortcut::new(Modifiers::NONE, key)
}

const fn ctrl(key: Key) -> KeyboardShortcut {
    KeyboardShortcut::new(Modifiers::COMMAND, key)
}

const CTRL_SHIFT: Modifiers = Modifiers { shift: true, ..Modifiers::COMMAND };

/// Most specific first: egui ignores extra Shift when matching, so Ctrl+Shift+Z
/// must be tried before Ctrl+Z.
pub const SHORTCUTS: &[Shortcut] = &[
    Shortcut { action: Action::Redo, keys: &[KeyboardShortcut::new(CTRL_SHIFT, Key::Z), ctrl(Key::Y)], description: "Redo" },
    Shortcut { action: Action::Undo, keys: &[ctrl(Key::Z)], description: "Undo" },
    Shortcut { action: Action::MarkDoneAndNext, keys: &[ctrl(Key::Enter)], description: "Mark the image done and go to the next one" },
    Shortcut { action: Action::CopyAll, keys: &[KeyboardShortcut::new(CTRL_SHIFT, Key::C)], description: "Copy every region of the image (to paste into the next frame)" },
    Shortcut { action: Action::Copy, keys: &[ctrl(Key::C)], description: "Copy the selected region" },
    Shortcut { action: Action::Paste, keys: &[ctrl(Key::V)], description: "Paste copied regions (also into another image)" },
    Shortcut { action: Action::Duplicate, keys: &[ctrl(Key::D)], description: "Duplicate the selected region" },
    Shortcut { action: Action::NextImage, keys: &[key(Key::D), key(Key::PageDown)], description: "Next image" },
    Shortcut { action: Action::PreviousImage, keys: &[key(Key::A), key(Key::PageUp)], description: "Previous image" },
    Shortcut { action: Action::Fit, keys: &[key(Key::F)], description: "Fit the image into the window" },
    Shortcut { action: Action::OneToOne, keys: &[key(Key::Num0)], description: "Zoom 1:1 (one image pixel per screen pixel)" },
    Shortcut { action: Action::SelectTool, keys: &[key(Key::V)], description: "Select / edit tool" },
    Shortcut { action: Action::PolygonTool, keys: &[key(Key::P)], description: "Polygon tool: click the corners of a marking" },
    Shortcut { action: Action::LaneBandTool, keys: &[key(Key::L)], description: "Lane-band tool: click along a lane's centre line" },
    Shortcut { action: Action::Class(1), keys: &[key(Key::Num1)], description: "Class 1 (selected region and next region)" },
    Shortcut { action: Action::Class(2), keys: &[key(Key::Num2)], description: "Class 2" },
    Shortcut { action: Action::Class(3), keys: &[key(Key::Num3)], description: "Class 3" },
    Shortcut { action: Action::Class(4), keys: &[key(Key::Num4)], description: "Class 4" },
    Shortcut { action: Action::Class(5), keys: &[key(Key::Num5)], description: "Class 5" },
    Shortcut { action: Action::Finish, keys: &[key(Key::Enter)], description: "Close the polygon / finish the lane band" },
    Shortcut { action: Action::RemoveLastVertex, keys: &[key(Key::Backspace)], description: "Remove the last vertex placed" },
    Shortcut { action: Action::Cancel, keys: &[key(Key::Escape)], description: "Cancel the drawing, else clear the selection" },
    Shortcut { action: Action::Delete, keys: &[key(Key::Delete)], description: "Delete the selected vertex, else the selected region" },
    Shortcut { action: Action::Raise, keys: &[key(Key::CloseBracket)], description: "Raise the selected region (drawn later)" },
    Shortcut { action: Action::Lower, keys: &[key(Key::OpenBracket)], description: "Lower the selected region (drawn earlier)" },
    Shortcut { action: Action::ToggleHidden, keys: &[key(Key::H)], description: "Hide / show the selected region" },
    Shortcut { action: Action::ToggleLocked, keys: &[key(Key::K)], description: "Lock / unlock the selected region" },
    Shortcut { action: Action::ToggleOutline, keys: &[key(Key::O)], description: "Outline only / filled regions" },
    Shortcut { action: Action::ToggleLevels, keys: &[key(Key::B)], description: "Show dark images brightened, as the model sees them / as they are" },
    Shortcut { action: Action::Help, keys: &[key(Key::F1), key(Key::Questionmark)], description: "Show all shortcuts" },
];

/// Mouse gestures, listed in the help window next to the keys.
pub const MOUSE_HELP: &[(&str, &str)] = &[
    ("Wheel", "Zoom at the cursor (up to 16x)"),
    ("Middle drag, Space + drag", "Pan"),
    ("Click (polygon tool)", "Add a vertex; click the first vertex or double-click to close"),
    ("Click (lane-band tool)", "Add a centre-line point; double-click to finish"),
    ("Click (select tool)", "Select the topmost region; click again to cycle through overlapping ones"),
    ("Drag a vertex / midpoint / region", "Move the vertex / insert a vertex / move the region"),
    ("Shift + click a vertex", "Delete the vertex"),
    ("Hold Alt", "Do not snap to other regions' vertices and edges"),
];

pub fn shortcut_of(action: Action) -> Option<&'static Shortcut> {
    SHORTCUTS.iter().find(|s| s.action == action)
}

/// Tooltip text for a button: what it does and its first key.
pub fn hint(ctx: &egui::Context, action: Action) -> String {
    match shortcut_of(action) {
        Some(s) => format!("{} ({})", s.description, ctx.format_shortcut(&s.keys[0])),
        None => String::new(),
    }
}

/// The actions pressed this frame, consumed so that no widget sees them too.
pub fn pressed(ctx: &egui::Context) -> Vec<Action> {
    if ctx.egui_wants_keyboard_input() {
        return Vec::new();
    }
    ctx.input_mut(|input| {
        let mut actions = Vec::new();
        // Platform copy/paste arrive as events instead of key presses.
        for event in &input.events {
            match event {
                egui::Event::Copy => actions.push(Action::Copy),
                egui::Event::Paste(_) => actions.push(Action::Paste),
                _ => {}
            }
        }
        for shortcut in SHORTCUTS {
            if shortcut.keys.iter().any(|k| input.consume_shortcut(k)) && !actions.contains(&shortcut.action) {
                actions.push(shortcut.action);
            }
        }
        actions
    })
}
