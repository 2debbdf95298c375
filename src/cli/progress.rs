//! Progress of the batch commands: bars on a terminal (nothing when stderr is a pipe or
//! a file; indicatif hides itself there), and the closing list of skipped files.

use indicatif::{ProgressBar, ProgressStyle};
use std::process::ExitCode;

pub fn bar(length: usize, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(length as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} {per_sec} eta {eta}")
            .expect("the template is valid")
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

/// Lists the files a batch skipped (each error names its file) on stderr. The exit code
/// is 1 when any was skipped, so scripts notice, though the other outputs were written.
pub fn finish_batch(skipped: &[psvmark::Error]) -> ExitCode {
    for unreadable in skipped {
        eprintln!("skipped {unreadable}");
    }
    if skipped.is_empty() {
        ExitCode::SUCCESS
    } else {
        eprintln!("{} file(s) could not be read and were skipped", skipped.len());
        ExitCode::FAILURE
    }
}
