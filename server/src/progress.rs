//! Progress bars for the long CLI runs (`reproduce`, `bench`, `identify`, `doctor`), drawn on
//! stderr with indicatif. They draw only on a terminal: piped or in a test, stderr stays clean.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` steps of `what`, with the current step's name as its message.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    ticking(len, what)
}

/// A bar of `len` counted as `counted` ("figures", "s bench soak"), ticking on its own.
fn ticking(len: u64, counted: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    let style = ProgressStyle::with_template(&format!(
        "{{spinner}} [{{elapsed_precise}}] {{bar:30}} {{pos}}/{{len}} {counted}: {{msg}}"
    ))
    .unwrap_or_else(|_| ProgressStyle::default_bar())
    .progress_chars("=> ");
    bar.set_style(style);
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    bar
}

/// A bar over named stages: [`Stages::next`] starts the next one (its name as the message).
#[derive(Debug)]
pub struct Stages {
    bar: ProgressBar,
    names: &'static [&'static str],
    at: usize,
}

impl Stages {
    pub fn new(names: &'static [&'static str], what: &str) -> Self {
        let bar = bar(names.len() as u64, what);
        bar.set_message(names.first().copied().unwrap_or(""));
        Self { bar, names, at: 0 }
    }

    /// The current stage is done; the next begins.
    pub fn next(&mut self) {
        self.at += 1;
        self.bar.inc(1);
        if let Some(name) = self.names.get(self.at) {
            self.bar.set_message(*name);
        }
    }

    /// Prints a line above the bar (a bar on a terminal would otherwise draw over it).
    pub fn println(&self, line: &str) {
        if self.bar.is_hidden() {
            println!("{line}");
        } else {
            self.bar.suspend(|| println!("{line}"));
        }
    }

    pub fn finish(self) {
        self.bar.finish_and_clear();
    }
}

/// A bar over a run of `seconds`, to be set with [`ProgressBar::set_position`] in whole seconds.
pub fn timed(seconds: f64, what: &str) -> ProgressBar {
    ticking(seconds.ceil().max(1.0) as u64, &format!("s {what}"))
}
