use super::progress;
use super::report::{ReportOutputs, scored_or_listed};
use anyhow::Context;
use clap::Args;
use psvmark::ClassTable;
use psvmark::dataset::MaskFolder;
use psvmark::report::{self, agreement::agreement};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct AgreementArgs {
    /// First labeler: a dataset folder, a folder of label files (.json) or of index masks (.png)
    #[arg(long)]
    a: PathBuf,
    /// Second labeler, the same images
    #[arg(long)]
    b: PathBuf,
    #[command(flatten)]
    outputs: ReportOutputs,
    /// Class table (default: A's classes.json, else the bundled one)
    #[arg(long)]
    classes: Option<PathBuf>,
}

pub fn run(args: AgreementArgs) -> anyhow::Result<ExitCode> {
    let classes = match &args.classes {
        Some(path) => ClassTable::load(path)?,
        None => ClassTable::for_dataset(&args.a)?,
    };
    let (a, b) = (MaskFolder::open(&args.a)?, MaskFolder::open(&args.b)?);
    let bar = progress::bar(a.files.len().min(b.files.len()), "comparing");
    let result = agreement(&a, &b, &classes, &|| bar.inc(1));
    bar.finish_and_clear();
    let report = match scored_or_listed(result)? {
        Ok(report) => report,
        Err(code) => return Ok(code),
    };
    anyhow::ensure!(
        report.summary.images > 0,
        "{} and {} have no labelled image in common; nothing written",
        args.a.display(),
        args.b.display()
    );
    report::write_files(&report, &args.outputs.files(), &a, &b, &classes).context("writing the report")?;
    println!("{} images labelled by both: agreement mIoU {} %", report.summary.images, report::percent(report.summary.miou));
    for row in &report.classes {
        println!("  {:<14} IoU {} %", row.name, report::percent(row.iou));
    }
    let worst: Vec<String> = report.images.iter().take(5).map(|row| format!("{} ({} %)", row.stem, report::percent(row.miou))).collect();
    println!("most disagreement: {}", worst.join(", "));
    if !report.skipped.is_empty() {
        println!("{} image(s) labelled by only one of them (listed in the report)", report.skipped.len());
    }
    Ok(ExitCode::SUCCESS)
}
