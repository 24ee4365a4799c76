//! Progress bars for long lab work (training, evaluation, experiments), on stderr. They draw
//! only on a terminal; in a pipe or a test they are silent, and the periodic summary lines the
//! commands print go through [`line()`] so they appear either way.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` units labelled `what` ("episodes", "test episodes", ...).
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    let style = ProgressStyle::with_template(
        "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} {msg} (eta {eta})",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_message(what.to_owned());
    bar
}

/// Prints `text` on stderr above `bar` (or plainly when the bar is hidden).
pub fn line(bar: &ProgressBar, text: &str) {
    bar.suspend(|| eprintln!("{text}"));
}
