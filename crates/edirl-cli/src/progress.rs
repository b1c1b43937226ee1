//! Progress bars (indicatif) behind the library's `Progress` hook. Hidden with `--quiet`, `--json`, or when
//! standard error is not a terminal (indicatif's own check).

use indicatif::{ProgressBar, ProgressStyle};

pub struct Bar(pub ProgressBar);

impl Bar {
    pub fn new(total: u64, what: &str, quiet: bool) -> Self {
        if quiet {
            return Bar(ProgressBar::hidden());
        }
        let pb = ProgressBar::new(total);
        pb.set_style(
            ProgressStyle::with_template("{msg:>12} [{bar:36}] {pos}/{len} ({per_sec}, eta {eta})")
                .expect("static template")
                .progress_chars("=> "),
        );
        pb.set_message(what.to_string());
        Bar(pb)
    }

    pub fn finish(&self) {
        self.0.finish_and_clear();
    }
}

impl edirl_birl::Progress for Bar {
    fn inc(&self, n: u64) {
        self.0.inc(n);
    }
}
