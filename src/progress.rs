//! Progress on the terminal, the one place that decides how: a bar where stderr is a
//! terminal; where it is not (CI, Slurm, Kubernetes logs: the bar would draw nothing) a plain
//! line when one is due — at most one per `every` of wall time, and whenever the caller says
//! the line matters (the last one).

use indicatif::{ProgressBar, ProgressStyle};
use std::sync::Mutex;
use std::time::{Duration, Instant};

pub struct Progress {
    pub bar: ProgressBar,
    plain: bool,
    every: Duration,
    last: Mutex<Instant>,
}

impl Progress {
    /// A bar of `len` steps drawn by `template` (indicatif's), or plain lines at most one per
    /// `every` (zero: one per update).
    pub fn new(len: u64, template: &str, every: Duration) -> Progress {
        let bar = ProgressBar::new(len);
        bar.set_style(ProgressStyle::with_template(template).expect("valid template").progress_chars("=> "));
        let plain = !std::io::IsTerminal::is_terminal(&std::io::stderr());
        Progress { bar, plain, every, last: Mutex::new(Instant::now()) }
    }

    /// Without a terminal: prints `line()` if one is due (`now` one, or `every` has passed
    /// since the last).
    pub fn line(&self, now: bool, line: impl FnOnce() -> String) {
        if !self.plain {
            return;
        }
        let mut last = self.last.lock().expect("progress lock");
        if due(*last, self.every, now, Instant::now()) {
            *last = Instant::now();
            eprintln!("{}", line());
        }
    }
}

/// Whether a plain line is due at `t`: asked for `now`, or `every` passed since `last`.
fn due(last: Instant, every: Duration, now: bool, t: Instant) -> bool {
    now || t.duration_since(last) >= every
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plain_line_is_due_every_period_or_when_asked_for() {
        let t0 = Instant::now();
        let s = Duration::from_secs;
        assert!(!due(t0, s(10), false, t0 + s(9)));
        assert!(due(t0, s(10), false, t0 + s(10)));
        assert!(due(t0, s(10), true, t0 + s(1)), "the last line always");
        assert!(due(t0, Duration::ZERO, false, t0), "one per update");
    }
}
