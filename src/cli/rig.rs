use clap::{Args, Subcommand};
use psvmark::rig::Rig;
use psvmark::rig::calibrate::{PointsFile, calibrate_camera};
use psvmark::rig::import::{SURROUND_VIEW_LAYOUT, export_opencv_rig, import_opencv_rig};
use psvmark::rig::virtual_rig::virtual_car_rig;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct RigArgs {
    #[command(subcommand)]
    command: RigCommand,
}

#[derive(Subcommand)]
enum RigCommand {
    /// Build a rig file from four OpenCV calibration files (front/back/left/right.yaml, the
    /// layout of the surround-view-system-introduction project: 1200x1600 view, 1 cm/px)
    Import(ImportArgs),
    /// Write a rig's cameras back as OpenCV calibration files in the same layout (front/back/left/right.yaml)
    Export(ExportArgs),
    /// Fit each camera's ground homography to clicked points with known car-frame positions
    Calibrate(CalibrateArgs),
    /// Write the built-in virtual rig (the bundled default of `synth --rig`)
    Virtual(VirtualArgs),
    /// Print a rig's cameras, view and what each camera covers
    Show(ShowArgs),
}

#[derive(Args)]
struct ImportArgs {
    /// Folder with front.yaml, back.yaml, left.yaml, right.yaml (OpenCV FileStorage)
    #[arg(long)]
    opencv: PathBuf,
    /// Rig file to write (psvmark.rig JSON)
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
struct ExportArgs {
    /// The rig file; every camera must be placed by a ground homography
    #[arg(long)]
    rig: PathBuf,
    /// Folder for the four YAML files
    #[arg(long)]
    opencv: PathBuf,
}

#[derive(Args)]
struct CalibrateArgs {
    /// Clicked points (psvmark.rig-points JSON): per camera, frame pixels and ground cm
    #[arg(long)]
    points: PathBuf,
    /// The rig whose cameras to calibrate
    #[arg(long)]
    rig: PathBuf,
    /// Where to write the calibrated rig; default: replace --rig
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Args)]
struct VirtualArgs {
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
struct ShowArgs {
    rig: PathBuf,
}

pub fn run(args: RigArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        RigCommand::Import(args) => {
            let rig = import_opencv_rig(&args.opencv, &SURROUND_VIEW_LAYOUT)?;
            rig.save(&args.out)?;
            println!("wrote {} ({} cameras, view {}x{} at {} cm/px)", args.out.display(), rig.cameras.len(), rig.view.width_px, rig.view.height_px, rig.view.cm_per_px);
        }
        RigCommand::Export(args) => {
            export_opencv_rig(&Rig::load(&args.rig)?, &args.opencv, &SURROUND_VIEW_LAYOUT)?;
            println!("wrote front, back, left and right.yaml to {}", args.opencv.display());
        }
        RigCommand::Calibrate(args) => {
            let mut rig = Rig::load(&args.rig)?;
            let points = PointsFile::load(&args.points)?;
            for (name, camera_points) in &points.cameras {
                let index = rig.cameras.iter().position(|c| &c.name == name).ok_or_else(|| {
                    anyhow::anyhow!("{}: camera {name:?} is not in the rig {}", args.points.display(), args.rig.display())
                })?;
                let calibrated = calibrate_camera(&rig.cameras[index], camera_points).map_err(|problem| anyhow::anyhow!("{}: {problem}", args.points.display()))?;
                let errors: Vec<String> = calibrated.errors_px.iter().map(|e| format!("{e:.2}")).collect();
                println!("{name}: {} points, reprojection error (px) {} (rms {:.2})", errors.len(), errors.join(" "), calibrated.rms_px());
                rig.cameras[index] = calibrated.camera;
            }
            let out = args.out.unwrap_or(args.rig);
            rig.save(&out)?;
            println!("wrote {}", out.display());
        }
        RigCommand::Virtual(args) => {
            virtual_car_rig().save(&args.out)?;
            println!("wrote {}", args.out.display());
        }
        RigCommand::Show(args) => {
            let rig = Rig::load(&args.rig)?;
            let view = &rig.view;
            println!("view {}x{} px at {} cm/px; car x {}..{} cm, y {}..{} cm", view.width_px, view.height_px, view.cm_per_px, view.car_cm.x_min, view.car_cm.x_max, view.car_cm.y_min, view.car_cm.y_max);
            let table = psvmark::rig::StitchTable::build(&rig, view);
            for camera in &rig.cameras {
                let placement = match camera.placement {
                    psvmark::rig::Placement::Pose { position_cm, .. } => format!("pose at {position_cm:?} cm"),
                    psvmark::rig::Placement::Homography { .. } => "ground homography".to_string(),
                };
                println!("{}: {}x{}, {} lens, {placement}", camera.name, camera.image_size[0], camera.image_size[1], camera.lens.distortion.name());
            }
            for (a, b, pixels) in table.overlap_sizes() {
                println!("overlap {a}/{b}: {pixels} px");
            }
            println!("pixels outside the car that no camera sees: {}", table.holes());
        }
    }
    Ok(ExitCode::SUCCESS)
}
