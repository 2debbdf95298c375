//! Progress bars on a terminal; nothing when stderr is a pipe or a file
//! (indicatif hides itself there).

use indicatif::{ProgressBar, ProgressStyle};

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
