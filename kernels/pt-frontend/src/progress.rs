//! A progress bar on standard error: drawn only when it is a terminal, silent otherwise.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar whose stage, position and length may change.
pub struct Bar {
    bar: ProgressBar,
}

impl Bar {
    /// A hidden-when-not-a-terminal bar titled `what`.
    pub fn new(what: &str) -> Bar {
        let bar = ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr());
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix} {msg:>10} [{bar:30}] {human_pos}/{human_len} ({eta} left)",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_prefix(what.to_owned());
        Bar { bar }
    }

    /// Reports `done` of `total` (0 = unknown) in `stage`.
    pub fn set(&self, stage: &str, done: u64, total: u64) {
        self.bar.set_message(stage.to_owned());
        if total > 0 {
            self.bar.set_length(total);
        }
        self.bar.set_position(done);
    }

    /// Removes the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
