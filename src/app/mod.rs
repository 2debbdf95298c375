//! The labeler's desktop app (egui / eframe): open a folder of PSV images, draw
//! and edit polygon regions, move on; every change is autosaved atomically.
//!
//! State lives in plain structs ([`session::Session`], [`editor::Editor`],
//! [`view::View`]); the panels and the canvas are `impl PsvApp` blocks, one per
//! file, that draw that state and turn input into [`actions::Action`]s and edits.

pub mod actions;
mod psv_app;
mod banner;
mod canvas;
pub mod document;
pub mod edit;
pub mod editor;
mod help;
pub mod history;
pub mod image_cache;
mod image_table;
pub mod jobs;
pub mod models;
mod model_panel;
mod numbers;
mod dataset_panel;
pub mod finetune_job;
mod finetune_panel;
mod compare_view;
mod prediction_layer;
pub mod review_actions;
mod review_panel;
pub mod reviewer;
mod image_list;
mod region_list;
pub mod region_painter;
pub mod rig_state;
mod rig_view;
pub mod session;
pub mod settings;
mod status_bar;
mod toolbar;
pub mod view;

pub use psv_app::{ImageFilter, ImageOrder, Mode, PsvApp};

use std::path::Path;

/// Opens the app window on `folder` and runs until it is closed.
/// `models` are checkpoints to add to the model list (`--model`); `rig` starts it in the
/// Rig view on that rig folder (`--rig`).
pub fn run(folder: Option<&Path>, models: &[std::path::PathBuf], rig: Option<&Path>) -> Result<(), String> {
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("psvmark")
            .with_app_id("psvmark")
            .with_inner_size([1400.0, 900.0])
            .with_drag_and_drop(true),
        ..Default::default()
    };
    let mut app = PsvApp::new(folder, settings::Settings::default_path()).with_models(models);
    if let Some(rig) = rig {
        app = app.with_rig(rig);
    }
    eframe::run_native("psvmark", options, Box::new(|_| Ok(Box::new(app)))).map_err(|e| e.to_string())
}
