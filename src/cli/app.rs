use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args, Default)]
pub struct AppArgs {
    /// Dataset folder (images/, labels/, masks/) or a folder of images; default: the bundled samples
    dir: Option<PathBuf>,
    /// A model checkpoint (.safetensors) to add to the reviewer's model list; repeatable
    #[arg(long = "model")]
    models: Vec<PathBuf>,
    /// Start in the Rig view on this folder (OpenCV calibrations or a rig file, and a frame per camera)
    #[arg(long)]
    rig: Option<PathBuf>,
}

/// Whether a window can be opened at all (an X11 or Wayland display is set).
pub fn has_display() -> bool {
    ["DISPLAY", "WAYLAND_DISPLAY"].iter().any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()))
}

#[cfg(feature = "app")]
pub fn run(args: AppArgs) -> anyhow::Result<ExitCode> {
    let dir = args.dir.unwrap_or_else(psvmark::assets::samples_dir);
    psvmark::app::run(Some(&dir), &args.models, args.rig.as_deref()).map_err(|e| anyhow::anyhow!("cannot open the app window: {e}"))?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(not(feature = "app"))]
pub fn run(_: AppArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("this psvmark was built without the app (cargo feature `app`); every other command works")
}
