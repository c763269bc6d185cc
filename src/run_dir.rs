//! A training run's folder, shared by `train-detector` and `train-nmt`: numbered checkpoints
//! (`checkpoint-NNN/` with `model.bpk`, `optimizer.bpk` and `state.json`), each staged under a
//! hidden name and renamed into place once complete, the newest found again on resume and the
//! older ones removed; `metrics.csv`, a row per logged step or epoch, and `curves.png` drawn from
//! it; and model weights saved and loaded as burnpack or safetensors.

use std::path::{Path, PathBuf};

use burn::optim::ModuleOptimizer;
use burn::store::{BurnpackStore, ModuleSnapshot, SafetensorsStore};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, IoContext, Result};
use crate::plot::Chart;

/// The environment variable that makes a run kill itself (SIGKILL) at a named point, for the tests
/// of kill-and-resume: `POINT:N` kills the process the N-th time (from 1) it reaches `POINT`, one
/// of [`KILL_POINTS`].
pub const KILL_AT: &str = "WAYFINDER_KILL_AT";

/// The points [`KILL_AT`] can name: after an optimiser step; with a weights file staged; with a
/// checkpoint's model staged, then everything staged; with the outputs (model, `metrics.csv`,
/// `curves.png`) renamed into place but not the checkpoint; with the checkpoint committed; midway
/// through pruning old checkpoints.
pub const KILL_POINTS: [&str; 7] = [
    "step",
    "weights-staged",
    "checkpoint-model",
    "checkpoint-staged",
    "outputs-committed",
    "checkpoint-committed",
    "prune",
];

/// Kills the process here when [`KILL_AT`] names `point` and this is the asked hit of it.
pub(crate) fn kill_point(point: &str) {
    static HITS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let Ok(spec) = std::env::var(KILL_AT) else {
        return;
    };
    let Some((name, n)) = spec.split_once(':') else {
        return;
    };
    if name != point {
        return;
    }
    let hit = HITS.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
    if n.trim().parse() == Ok(hit) {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        // SAFETY: sends this process a signal; nothing is borrowed.
        unsafe {
            libc::kill(libc::getpid(), libc::SIGKILL);
        }
        std::process::abort();
    }
}

const PREFIX: &str = "checkpoint-";
/// How many checkpoints a run keeps: the newest and the one before, in case the newest is lost.
pub const KEEP: usize = 2;
const MODEL: &str = "model.bpk";
const OPTIMIZER: &str = "optimizer.bpk";
const STATE: &str = "state.json";

/// A row of `metrics.csv`.
pub trait MetricsRow: Sized {
    /// The column names, comma-separated.
    const HEADER: &'static str;
    /// The row's values, comma-separated, in the order of [`Self::HEADER`].
    fn csv(&self) -> String;
    /// The training curves of `rows`.
    fn chart(rows: &[Self]) -> Chart;
}

/// A run folder whose checkpoints are numbered (by step or epoch) with `digits` digits.
#[derive(Clone, Debug)]
pub struct RunDir {
    root: PathBuf,
    digits: usize,
    /// This process writes the folder (cleans it, prunes it); false for the other ranks of a
    /// data-parallel run, which only read it ([`RunDir::reader`]).
    writer: bool,
}

/// A checkpoint of a run: its number and its folder.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    pub number: usize,
    pub path: PathBuf,
}

impl RunDir {
    /// Opens the run folder `root`, creating it when needed; its checkpoints are
    /// `checkpoint-` and the number with `digits` digits. What a run killed midway was writing
    /// (a checkpoint being staged, a file not yet renamed into place) is removed.
    pub fn create(root: &Path, digits: usize) -> Result<Self> {
        std::fs::create_dir_all(root).at(root)?;
        crate::io::remove_stale(root)?;
        Ok(Self {
            root: root.to_path_buf(),
            digits,
            writer: true,
        })
    }

    /// The run folder as a rank that does not write it sees it (the other ranks of a
    /// data-parallel run: the root writes): created when needed, nothing removed, no prune on
    /// resuming. Another process's files being written are left alone: removing them as stale
    /// would pull the root's half-written files from under it.
    pub fn reader(root: &Path, digits: usize) -> Result<Self> {
        std::fs::create_dir_all(root).at(root)?;
        Ok(Self {
            root: root.to_path_buf(),
            digits,
            writer: false,
        })
    }

    /// [`RunDir::create`] for the root rank, [`RunDir::reader`] for the others.
    pub fn for_rank(root: &Path, digits: usize, root_rank: bool) -> Result<Self> {
        if root_rank {
            Self::create(root, digits)
        } else {
            Self::reader(root, digits)
        }
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.root
    }

    /// The folder of checkpoint `number`.
    pub fn checkpoint_path(&self, number: usize) -> PathBuf {
        self.root
            .join(format!("{PREFIX}{number:0width$}", width = self.digits))
    }

    /// Every `checkpoint-N` folder, complete or not, in increasing order of N.
    fn checkpoints(&self) -> Result<Vec<Checkpoint>> {
        let mut found = Vec::new();
        for entry in std::fs::read_dir(&self.root).at(&self.root)? {
            let entry = entry.at(&self.root)?;
            let name = entry.file_name().to_string_lossy().to_string();
            if let Some(number) = name.strip_prefix(PREFIX).and_then(|s| s.parse().ok()) {
                found.push(Checkpoint {
                    number,
                    path: entry.path(),
                });
            }
        }
        found.sort_by_key(|c| c.number);
        Ok(found)
    }

    /// The newest complete checkpoint (one with its `state.json`).
    pub fn latest(&self) -> Result<Option<Checkpoint>> {
        Ok(self
            .checkpoints()?
            .into_iter()
            .rev()
            .find(|c| c.path.join(STATE).exists()))
    }

    /// Where a run starts: with `resume`, its newest checkpoint (none in a fresh folder), after
    /// finishing the prune a run killed midway left undone (the writer only); without, none, and a
    /// folder that already holds a checkpoint is an error.
    pub fn resume_point(&self, resume: bool) -> Result<Option<Checkpoint>> {
        if resume && self.writer {
            self.prune()?;
        }
        let latest = self.latest()?;
        if latest.is_some() && !resume {
            return Err(Error::Invalid(format!(
                "{} already holds checkpoints: pass --resume to continue it, or choose another --out",
                self.root.display()
            )));
        }
        Ok(latest.filter(|_| resume))
    }

    /// Writes checkpoint `number`: the model as burnpack (which keeps the parameter ids that the
    /// optimiser's state is keyed by), the optimiser's state and `state`, with the run's `outputs`
    /// of that point (the model to use, the metrics). Everything is staged first, so that a write
    /// that fails changes nothing; then the outputs are renamed into place, then the checkpoint.
    /// A run killed before the checkpoint is in place redoes the steps after the previous one and
    /// writes the same outputs again.
    pub fn save_checkpoint<M: ModuleSnapshot>(
        &self,
        number: usize,
        model: &M,
        optimizer: &ModuleOptimizer,
        state: &impl Serialize,
        outputs: crate::io::StagedFiles,
    ) -> Result<()> {
        let staged = crate::io::StagedDir::new(&self.checkpoint_path(number))?;
        save_weights(model, &staged.path().join(MODEL))?;
        kill_point("checkpoint-model");
        let path = staged.path().join(OPTIMIZER);
        optimizer
            .save(&path)
            .map_err(|e| Error::format(&path, format!("{e:?}")))?;
        crate::io::write_json(&staged.path().join(STATE), state)?;
        kill_point("checkpoint-staged");
        outputs.commit()?;
        kill_point("outputs-committed");
        staged.commit()?;
        kill_point("checkpoint-committed");
        Ok(())
    }

    /// Removes every checkpoint but the [`KEEP`] newest complete ones (a folder a prune killed
    /// midway left without its `state.json` goes too).
    pub fn prune(&self) -> Result<()> {
        let keep = KEEP;
        let mut complete = 0;
        for c in self.checkpoints()?.into_iter().rev() {
            if c.path.join(STATE).exists() && complete < keep {
                complete += 1;
                continue;
            }
            // The state first: a prune cut short leaves an incomplete folder, never a checkpoint
            // that looks complete without its model.
            let state = c.path.join(STATE);
            if state.exists() {
                std::fs::remove_file(&state).at(&state)?;
                kill_point("prune");
            }
            std::fs::remove_dir_all(&c.path).at(&c.path)?;
        }
        Ok(())
    }

    /// Stages `metrics.csv` (a header, then a line per row) and `curves.png` into `files`.
    pub fn stage_metrics<R: MetricsRow>(
        &self,
        files: &mut crate::io::StagedFiles,
        rows: &[R],
    ) -> Result<()> {
        let mut csv = format!("{}\n", R::HEADER);
        for r in rows {
            csv.push_str(&r.csv());
            csv.push('\n');
        }
        files.write(&self.root.join("metrics.csv"), csv.as_bytes())?;
        let png = crate::io::encode_png(&R::chart(rows).render());
        files.write(&self.root.join("curves.png"), &png)
    }
}

impl Checkpoint {
    /// The checkpoint's model weights (burnpack), for [`load_weights`].
    pub fn model_path(&self) -> PathBuf {
        self.path.join(MODEL)
    }

    /// `optimizer` with the checkpoint's optimiser state.
    pub fn load_optimizer(&self, optimizer: ModuleOptimizer) -> Result<ModuleOptimizer> {
        let path = self.path.join(OPTIMIZER);
        optimizer
            .load(&path)
            .map_err(|e| Error::format(&path, format!("{e:?}")))
    }

    /// The run state saved with the checkpoint.
    pub fn state<S: DeserializeOwned>(&self) -> Result<S> {
        crate::io::read_json(&self.path.join(STATE))
    }
}

/// One column of `rows`: a series of a training curve.
pub fn column<R>(rows: &[R], value: impl Fn(&R) -> f64) -> Vec<f64> {
    rows.iter().map(value).collect()
}

/// How far a run at `done` (steps or epochs) of `total` goes in one invocation: to `total`, or
/// `stop_after` (at least one) more.
pub fn stop_at(done: usize, total: usize, stop_after: Option<usize>) -> usize {
    total.min(done.saturating_add(stop_after.unwrap_or(usize::MAX).max(1)))
}

fn is_burnpack(path: &Path) -> bool {
    path.extension().is_some_and(|e| e == "bpk")
}

/// Saves a module's parameters to `path` atomically: burnpack for a `.bpk` path, safetensors
/// otherwise.
pub fn save_weights<M: ModuleSnapshot>(model: &M, path: &Path) -> Result<()> {
    let mut files = crate::io::StagedFiles::default();
    stage_weights(&mut files, model, path)?;
    files.commit()
}

/// Stages a module's parameters for `path` into `files` (burnpack for a `.bpk` path, safetensors
/// otherwise).
pub fn stage_weights<M: ModuleSnapshot>(
    files: &mut crate::io::StagedFiles,
    model: &M,
    path: &Path,
) -> Result<()> {
    files.write_with(path, |tmp| {
        let saved = if is_burnpack(path) {
            model
                .save_into(&mut BurnpackStore::from_file(tmp).auto_extension(false))
                .map_err(|e| e.to_string())
        } else {
            model
                .save_into(&mut SafetensorsStore::from_file(tmp))
                .map_err(|e| e.to_string())
        };
        saved.map_err(|e| Error::format(path, e))
    })?;
    kill_point("weights-staged");
    Ok(())
}

/// Loads parameters saved by [`save_weights`] into `model` (burnpack for a `.bpk` path,
/// safetensors otherwise). A missing file is [`Error::Missing`] of `what`; a missing or misshapen
/// tensor is an error naming it.
pub fn load_weights<M: ModuleSnapshot>(model: &mut M, path: &Path, what: &str) -> Result<()> {
    if !path.is_file() {
        return Err(Error::Missing {
            path: path.to_path_buf(),
            what: what.into(),
        });
    }
    let result = if is_burnpack(path) {
        // Misfits are reported by `misfit`, briefly, not by the store.
        model
            .load_from(
                &mut BurnpackStore::from_file(path)
                    .validate(false)
                    .allow_partial(true),
            )
            .map_err(|e| e.to_string())
    } else {
        model
            .load_from(
                &mut SafetensorsStore::from_file(path)
                    .validate(false)
                    .allow_partial(true),
            )
            .map_err(|e| e.to_string())
    }
    .map_err(|e| Error::format(path, e))?;
    match misfit(&result) {
        Some(m) => Err(Error::format(path, m)),
        None => Ok(()),
    }
}

/// How [`misfit`] begins its account of weights whose shapes do not fit the model (a loader that
/// knows the model can say more after it).
pub const MISFIT: &str = "the weights do not fit the configuration";

/// What went wrong when weights were applied to a model, in a few hundred characters, or `None`
/// when every weight the model needs came and fitted: how many tensors differ in shape, the first
/// few with the file's and the model's shapes, or the first missing weight and how many are
/// missing.
pub fn misfit(result: &burn::store::ApplyResult) -> Option<String> {
    use burn::store::ApplyError;
    const SHOWN: usize = 3;
    if !result.errors.is_empty() {
        let shown: Vec<String> = result
            .errors
            .iter()
            .take(SHOWN)
            .map(|e| match e {
                ApplyError::ShapeMismatch {
                    path,
                    expected,
                    found,
                } => format!(
                    "`{path}` is {:?} in the file, {:?} in the model",
                    found.as_slice(),
                    expected.as_slice()
                ),
                ApplyError::DTypeMismatch {
                    path,
                    expected,
                    found,
                } => format!("`{path}` is {found:?} in the file, {expected:?} in the model"),
                other => {
                    let text = format!("{other:?}");
                    text.chars().take(160).collect()
                }
            })
            .collect();
        let more = result.errors.len().saturating_sub(SHOWN);
        return Some(format!(
            "{MISFIT}: {} of {} tensors differ ({}{})",
            result.errors.len(),
            result.errors.len() + result.applied.len(),
            shown.join("; "),
            if more > 0 {
                format!("; {more} more")
            } else {
                String::new()
            }
        ));
    }
    if result.applied.is_empty() {
        return Some("no weight of the file fits the model".into());
    }
    result.missing.first().map(|(key, _)| {
        format!(
            "missing weight `{key}` ({} missing in all)",
            result.missing.len()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_writer_removes_stale_files_and_prunes() {
        // Another process's file being written (`.NAME.PID.tmp`, PID not ours) and three complete
        // checkpoints: a reader (a rank that does not write) leaves both; the writer removes the
        // file and, resuming, keeps the two newest checkpoints.
        let dir = tempfile::tempdir().unwrap();
        let other = dir.path().join(".config.json.4194305.tmp");
        std::fs::write(&other, "{}").unwrap();
        let reader = RunDir::reader(dir.path(), 3).unwrap();
        for n in [1, 2, 3] {
            let p = reader.checkpoint_path(n);
            std::fs::create_dir_all(&p).unwrap();
            std::fs::write(p.join(STATE), "{}").unwrap();
        }
        assert_eq!(reader.resume_point(true).unwrap().unwrap().number, 3);
        assert!(other.exists(), "a reader removed another process's file");
        assert_eq!(reader.checkpoints().unwrap().len(), 3, "a reader pruned");
        let writer = RunDir::for_rank(dir.path(), 3, true).unwrap();
        assert!(!other.exists());
        assert_eq!(writer.resume_point(true).unwrap().unwrap().number, 3);
        assert_eq!(writer.checkpoints().unwrap().len(), 2);
    }

    #[test]
    fn checkpoints_are_found_newest_first_and_pruned() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path(), 3).unwrap();
        assert_eq!(run.resume_point(false).unwrap(), None);
        assert_eq!(run.resume_point(true).unwrap(), None);
        for n in [1, 2, 10] {
            let p = run.checkpoint_path(n);
            std::fs::create_dir_all(&p).unwrap();
            std::fs::write(p.join(STATE), "{}").unwrap();
        }
        // Incomplete: no state.json.
        std::fs::create_dir_all(run.checkpoint_path(11)).unwrap();
        assert!(run.checkpoint_path(10).ends_with("checkpoint-010"));
        let latest = run.latest().unwrap().unwrap();
        assert_eq!(latest.number, 10);
        let err = run.resume_point(false).unwrap_err().to_string();
        assert!(err.contains("--resume"), "{err}");
        // Resuming finishes a prune a killed run left undone.
        assert_eq!(run.resume_point(true).unwrap(), Some(latest));
        let left: Vec<usize> = run
            .checkpoints()
            .unwrap()
            .iter()
            .map(|c| c.number)
            .collect();
        assert_eq!(left, [2, 10], "the two newest complete ones");
    }

    #[test]
    fn a_run_stops_after_the_asked_count_or_at_the_end() {
        assert_eq!(stop_at(0, 10, None), 10);
        assert_eq!(stop_at(2, 10, Some(3)), 5);
        assert_eq!(stop_at(8, 10, Some(3)), 10);
        assert_eq!(stop_at(2, 10, Some(0)), 3);
    }
}
