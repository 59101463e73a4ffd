//! Progress bars for the long CLI runs (`reproduce`, `bench`, `identify`, `doctor`), drawn on
//! stderr with indicatif. They draw only on a terminal: piped or in a test, stderr stays clean.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` steps of `what`, with the current step's name as its message.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    let style = ProgressStyle::with_template(&format!("{{spinner}} [{{elapsed_precise}}] {{bar:30}} {{pos}}/{{len}} {what}: {{msg}}"))
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    bar.set_style(style);
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    bar
}
