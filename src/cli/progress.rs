//! The command line's renderer of the library's progress events: a bar per stage on a terminal,
//! and where stderr is not a terminal (a log file) no bars, but lines: the stage's own periodic
//! `detail` lines, or for a stage that sends none, its count at every tenth of the way and at its
//! end.

use std::io::IsTerminal;
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};

use crate::progress::Progress;

/// Draws stages as indicatif bars on stderr and prints `info` lines above them.
pub struct Bars {
    bar: Mutex<Option<ProgressBar>>,
    terminal: bool,
    /// Where stderr is not a terminal, the lines that stand for the bar.
    lines: Mutex<Option<Tenths>>,
}

/// A stage's progress as lines for a log: "decoding 235/2349" at every tenth of the way and at
/// its end, unless the stage reports its own `detail` lines (started with `start_detailed`, or
/// from its first such line).
#[derive(Debug)]
struct Tenths {
    what: String,
    total: u64,
    done: u64,
    /// The count at or past which the next line is due.
    next: u64,
    /// The stage sends `detail` lines of its own, so these stay quiet.
    own: bool,
}

impl Tenths {
    fn new(what: &str, total: u64) -> Self {
        Self {
            what: what.to_string(),
            total,
            done: 0,
            next: Self::step(total),
            own: false,
        }
    }

    fn step(total: u64) -> u64 {
        total.div_ceil(10).max(1)
    }

    /// `n` more units done: the line due, if any (one line however many tenths `n` covers).
    fn advance(&mut self, n: u64) -> Option<String> {
        self.done = (self.done + n).min(self.total);
        if self.own || self.total == 0 || self.done < self.next {
            return None;
        }
        let step = Self::step(self.total);
        while self.next <= self.done {
            self.next += step;
        }
        // The last line is the whole count.
        if self.next > self.total && self.done < self.total {
            self.next = self.total;
        }
        Some(format!("{} {}/{}", self.what, self.done, self.total))
    }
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
            lines: Mutex::new(None),
        }
    }

    /// Runs `f` on the current stage's log lines, where stderr is not a terminal and a stage is
    /// under way.
    fn with_lines<T>(&self, f: impl FnOnce(&mut Tenths) -> T) -> Option<T> {
        self.lines
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_mut()
            .map(f)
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
        if !self.terminal {
            *self.lines.lock().unwrap_or_else(|e| e.into_inner()) = Some(Tenths::new(what, total));
        }
    }

    fn start_detailed(&self, what: &str, total: u64) {
        self.start(what, total);
        self.with_lines(|t| t.own = true);
    }

    fn advance(&self, n: u64) {
        self.with_bar(|b| b.inc(n));
        if let Some(line) = self.with_lines(|t| t.advance(n)).flatten() {
            eprintln!("{line}");
        }
    }

    fn status(&self, status: &str) {
        self.with_bar(|b| b.set_message(status.to_string()));
    }

    fn finish(&self) {
        if let Some(b) = self.bar.lock().unwrap_or_else(|e| e.into_inner()).take() {
            b.finish_and_clear();
        }
        *self.lines.lock().unwrap_or_else(|e| e.into_inner()) = None;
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
            self.with_lines(|t| t.own = true);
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

#[cfg(test)]
mod tests {
    use super::Tenths;

    #[test]
    fn a_stage_without_its_own_lines_is_logged_at_every_tenth() {
        let mut t = Tenths::new("decoding", 100);
        let lines: Vec<String> = (0..15).filter_map(|_| t.advance(7)).collect();
        // 7, 14, ... 105 capped at 100: a line on first reaching 10, 20, ..., 100.
        let want: Vec<String> = [14, 21, 35, 42, 56, 63, 70, 84, 91, 100]
            .iter()
            .map(|n| format!("decoding {n}/100"))
            .collect();
        assert_eq!(lines, want);
        // One line for a jump over several tenths.
        let mut t = Tenths::new("views", 30);
        assert_eq!(t.advance(2), None);
        assert_eq!(t.advance(25).as_deref(), Some("views 27/30"));
        assert_eq!(t.advance(2), None);
        assert_eq!(t.advance(1).as_deref(), Some("views 30/30"));
        // A count that the tenths do not divide still ends on its whole.
        let mut t = Tenths::new("features", 46);
        let lines: Vec<String> = (0..46).filter_map(|_| t.advance(1)).collect();
        assert_eq!(lines.len(), 10);
        assert_eq!(lines[8], "features 45/46");
        assert_eq!(lines[9], "features 46/46");
        // Fewer than ten units: a line for each.
        let mut t = Tenths::new("x", 3);
        let lines: Vec<String> = (0..3).filter_map(|_| t.advance(1)).collect();
        assert_eq!(lines, ["x 1/3", "x 2/3", "x 3/3"]);
    }

    #[test]
    fn a_stage_with_its_own_lines_or_no_total_logs_none() {
        let mut t = Tenths::new("training", 100);
        t.own = true;
        assert!((0..20).all(|_| t.advance(10).is_none()));
        let mut t = Tenths::new("empty", 0);
        assert_eq!(t.advance(5), None);
    }
}
