//! How long library work reports what it is doing without printing: a pipeline or trainer takes a
//! `&dyn Progress` and sends it events; the command line draws them (progress bars on a terminal,
//! lines in a log file), tests and other callers pass [`Silent`].

/// Receives the events of a long task. Every method has an empty default, and all of them may be
/// called from worker threads.
pub trait Progress: Sync {
    /// A stage of `total` units named `what` begins (it replaces any unfinished one).
    fn start(&self, _what: &str, _total: u64) {}
    /// The same for a stage that sends [`detail`](Self::detail) lines of its own (a trainer's
    /// step lines), so a log needs no other lines of its progress.
    fn start_detailed(&self, what: &str, total: u64) {
        self.start(what, total);
    }
    /// `n` more units of the current stage are done.
    fn advance(&self, _n: u64) {}
    /// A short status of the current stage (a running loss), shown beside its progress.
    fn status(&self, _status: &str) {}
    /// The current stage is done.
    fn finish(&self) {}
    /// A line the user should always see: a warning, a resumed run, a per-epoch summary.
    fn info(&self, _line: &str) {}
    /// A periodic line for where no progress is drawn (output to a log file): "step 200/6000 ...".
    fn detail(&self, _line: &str) {}
}

/// Ignores every event.
#[derive(Clone, Copy, Debug, Default)]
pub struct Silent;

impl Progress for Silent {}
