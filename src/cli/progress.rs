//! The command line's renderer of the library's progress events: a bar per stage on a terminal,
//! and where stderr is not a terminal (a log file) no bars, but the periodic `detail` lines.

use std::io::IsTerminal;
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};

use crate::progress::Progress;

/// Draws stages as indicatif bars on stderr and prints `info` lines above them.
pub struct Bars {
    bar: Mutex<Option<ProgressBar>>,
    terminal: bool,
}

impl Default for Bars {
    fn default() -> Self {
        Self::new()
    }
}

impl Bars {
    pub fn new() -> Self {
        Self {
            bar: Mutex::new(None),
            terminal: std::io::stderr().is_terminal(),
        }
    }

    fn with_bar(&self, f: impl FnOnce(&ProgressBar)) {
        if let Some(bar) = self.bar.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            f(bar);
        }
    }
}

/// A bar of `len` units labelled `what`.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:>12} [{bar:40.cyan/blue}] {pos}/{len} {elapsed_precise} eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

impl Progress for Bars {
    fn start(&self, what: &str, total: u64) {
        let mut slot = self.bar.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(old) = slot.take() {
            old.finish_and_clear();
        }
        *slot = Some(bar(total, what));
    }

    fn advance(&self, n: u64) {
        self.with_bar(|b| b.inc(n));
    }

    fn status(&self, status: &str) {
        self.with_bar(|b| b.set_message(status.to_string()));
    }

    fn finish(&self) {
        if let Some(b) = self.bar.lock().unwrap_or_else(|e| e.into_inner()).take() {
            b.finish_and_clear();
        }
    }

    fn info(&self, line: &str) {
        let slot = self.bar.lock().unwrap_or_else(|e| e.into_inner());
        // A hidden bar (stderr not a terminal) prints nothing of its own.
        match slot.as_ref() {
            Some(b) if !b.is_hidden() => b.println(line),
            _ => eprintln!("{line}"),
        }
    }

    fn detail(&self, line: &str) {
        if !self.terminal {
            self.info(line);
        }
    }
}

/// Bars on the root rank; the other ranks of an MPI job report nothing (the root's bars and lines
/// are the job's).
pub fn for_rank(ranks: &crate::parallel::Ranks) -> Box<dyn Progress> {
    if ranks.is_root() {
        Box::new(Bars::new())
    } else {
        Box::new(crate::progress::Silent)
    }
}
