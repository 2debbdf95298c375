use super::progress;
use anyhow::Context;
use clap::Args;
use psvmark::ClassTable;
use psvmark::dataset::MaskFolder;
use psvmark::formats::label_file::ReviewStatus;
use psvmark::report::{self, ReportError, ReportFiles, ReportOptions};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct ReportArgs {
    /// Labels: a dataset folder, a folder of polygon label files (.json) or of index masks (.png)
    #[arg(long)]
    labels: PathBuf,
    /// Predictions: a folder of index masks (.png) or of polygon label files (to compare two labelers)
    #[arg(long)]
    pred: PathBuf,
    #[command(flatten)]
    outputs: ReportOutputs,
    /// Skip and list unmatched, unreadable or mis-sized files instead of failing
    #[arg(long)]
    allow_missing: bool,
    /// Score only images whose labels have this review status (unreviewed, accepted, rejected)
    #[arg(long)]
    status: Option<ReviewStatus>,
    /// Class table (default: the dataset's classes.json, else the bundled one)
    #[arg(long)]
    classes: Option<PathBuf>,
}

/// The report files, shared by `report` and `eval`.
#[derive(Args)]
pub struct ReportOutputs {
    /// JSON report (full detail)
    #[arg(long)]
    pub out: PathBuf,
    /// CSV with one row per image
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Markdown summary in the paper's Table III layout
    #[arg(long)]
    pub md: Option<PathBuf>,
    /// Self-contained HTML page with charts
    #[arg(long)]
    pub html: Option<PathBuf>,
}

impl ReportOutputs {
    pub fn files(&self) -> ReportFiles<'_> {
        ReportFiles { json: Some(&self.out), csv: self.csv.as_deref(), markdown: self.md.as_deref(), html: self.html.as_deref() }
    }
}

pub fn run(args: ReportArgs) -> anyhow::Result<ExitCode> {
    let classes = match &args.classes {
        Some(path) => ClassTable::load(path)?,
        None => ClassTable::for_dataset(&args.labels)?,
    };
    let labels = MaskFolder::open(&args.labels)?;
    let predictions = MaskFolder::open(&args.pred)?;
    let bar = progress::bar(labels.files.len(), "scoring");
    let options = ReportOptions { allow_missing: args.allow_missing, status: args.status };
    let result = report::evaluate(&labels, &predictions, &classes, &options, &|| bar.inc(1));
    bar.finish_and_clear();
    let report = match scored_or_listed(result)? {
        Ok(report) => report,
        Err(code) => return Ok(code),
    };
    for skipped in &report.skipped {
        eprintln!("skipped {}: {}", skipped.stem, skipped.problem);
    }
    let status = args.status.map_or(String::new(), |status| format!(" with review status {}", status.name()));
    anyhow::ensure!(
        report.summary.images > 0,
        "no image was scored: {} has {} labelled image(s){status} and {} were skipped; nothing written",
        args.labels.display(),
        labels.files.len(),
        report.skipped.len()
    );
    report::write_files(&report, &args.outputs.files(), &labels, &predictions, &classes).context("writing the report")?;
    let s = &report.summary;
    println!(
        "{} images: mIoU {} %, pixel accuracy {} %, mean pixel accuracy {} %",
        s.images,
        report::percent(s.miou),
        report::percent(s.pixel_accuracy),
        report::percent(s.mean_pixel_accuracy)
    );
    Ok(ExitCode::SUCCESS)
}

/// The score, or exit code 1 once the files that could not be scored are listed on
/// stderr; an error that is not about one file stays an error.
pub fn scored_or_listed<T>(result: Result<T, ReportError>) -> anyhow::Result<Result<T, ExitCode>> {
    match result {
        Ok(report) => Ok(Ok(report)),
        Err(problems @ ReportError::Problems(_)) => {
            eprintln!("error: {problems}");
            Ok(Err(ExitCode::from(1)))
        }
        Err(ReportError::Input(error)) => Err(error.into()),
    }
}
