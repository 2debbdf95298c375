//! The shortcut window (F1 or ?): every key from the action table and every mouse gesture.

use super::actions::{MOUSE_HELP, SHORTCUTS};
use super::psv_app::PsvApp;

impl PsvApp {
    pub(super) fn help_ui(&mut self, ctx: &egui::Context) {
        let mut open = self.help_open;
        egui::Window::new("Shortcuts").open(&mut open).collapsible(false).default_width(520.0).show(ctx, |ui| {
            egui::Grid::new("shortcut_grid").striped(true).num_columns(2).show(ui, |ui| {
                for shortcut in SHORTCUTS {
                    let keys: Vec<String> = shortcut.keys.iter().map(|k| ctx.format_shortcut(k)).collect();
                    ui.monospace(keys.join(", "));
                    ui.label(shortcut.description);
                    ui.end_row();
                }
                for (gesture, what) in MOUSE_HELP {
                    ui.monospace(*gesture);
                    ui.label(*what);
                    ui.end_row();
                }
            });
        });
        self.help_open = open;
    }
}
