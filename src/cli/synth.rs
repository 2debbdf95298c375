use super::progress;
use anyhow::Context;
use clap::Args;
use psvmark::ClassTable;
use psvmark::rig::Rig;
use psvmark::synth::SceneRenderer;
use psvmark::synth::dataset::write_dataset_with;
use psvmark::synth::style::SynthStyle;
use psvmark::synth::through_rig::RigRenderer;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct SynthArgs {
    /// Output dataset folder
    #[arg(long)]
    out: PathBuf,
    /// Number of scenes
    #[arg(long, default_value_t = 100)]
    count: usize,
    /// Random seed; the same seed always gives the same dataset
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Image width and height in pixels (1000 = 10 m at 1 cm per pixel)
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(64..=4096))]
    size: u32,
    /// Build each scene in 3-D and see it through this camera rig's fisheye cameras and
    /// stitcher (slower, artefacts from geometry); without a path, the bundled virtual rig
    #[arg(long, value_name = "RIG", num_args = 0..=1)]
    rig: Option<Option<PathBuf>>,
    /// The look of the scenes: day (the generator's own), or night (dark, noisy, lamp-lit)
    #[arg(long, value_enum, default_value_t)]
    style: SynthStyle,
}

pub fn run(args: SynthArgs) -> anyhow::Result<ExitCode> {
    let classes = ClassTable::default();
    let renderer = match &args.rig {
        None => SceneRenderer::Flat { size: args.size },
        Some(path) => {
            let path = path.clone().unwrap_or_else(psvmark::assets::default_rig_path);
            let rig = Rig::load(&path)?;
            let renderer = RigRenderer::new(&rig, args.size).map_err(anyhow::Error::msg).with_context(|| format!("cannot render through {}", path.display()))?;
            SceneRenderer::Rig(Box::new(renderer))
        }
    };
    let bar = progress::bar(args.count, "rendering");
    write_dataset_with(&args.out, args.count, args.seed, &renderer, args.style, &classes, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let through = if args.rig.is_some() { " through the rig" } else { "" };
    println!("wrote {} scenes ({}x{}){through} to {}", args.count, args.size, args.size, args.out.display());
    Ok(ExitCode::SUCCESS)
}
