//! Work over several processes. [`Ranks`] is this process's place among them: alone, one rank of an
//! MPI job (the `mpi` feature, started by `mpirun` or Slurm's `srun`), or one shard of a job array
//! (`--shard K/N`, no communication). Training averages gradients over MPI ranks with one
//! all-reduce per step ([`sum_gradients`]); batch work takes its contiguous part of the items
//! ([`Ranks::part`]) and the root merges.

use std::ops::Range;
use std::path::Path;

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};

use crate::error::{Error, Result};

/// Environment variables by which MPI launchers (Open MPI, PMI/PMIx as Slurm and MPICH set them)
/// tell a process the job's size.
const LAUNCHER_SIZE_VARS: [&str; 3] = ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE"];

enum Link {
    Alone,
    /// A shard of a job array: a rank and a size, and nothing to talk over.
    Shard,
    #[cfg(feature = "mpi")]
    Mpi {
        world: mpi::topology::SimpleCommunicator,
        // Finalises MPI when dropped, after `world`.
        _universe: mpi::environment::Universe,
    },
}

/// This process's rank among `size` processes.
pub struct Ranks {
    rank: usize,
    size: usize,
    link: Link,
    /// Seconds spent in [`sum_gradients`]'s all-reduce, and its calls.
    reduce: std::cell::Cell<(f64, usize)>,
}

impl Ranks {
    /// One process doing all the work.
    pub fn alone() -> Self {
        Self {
            rank: 0,
            size: 1,
            link: Link::Alone,
            reduce: Default::default(),
        }
    }

    /// Shard `k` of `n` of a job array (from `--shard K/N`): no communication; each shard writes
    /// its part and the last one to finish merges (see `merge_shards`).
    pub fn shard(k: usize, n: usize) -> Result<Self> {
        if n == 0 || k >= n {
            return Err(Error::Invalid(format!(
                "--shard {k}/{n}: K must be in 0..N and N at least 1"
            )));
        }
        Ok(Self {
            rank: k,
            size: n,
            link: if n == 1 { Link::Alone } else { Link::Shard },
            reduce: Default::default(),
        })
    }

    /// The job this process was started in: an MPI job when a launcher's variables say so (the
    /// `mpi` feature is needed then, unless the job has one process), else alone.
    pub fn from_env() -> Result<Self> {
        let launched = LAUNCHER_SIZE_VARS
            .iter()
            .find_map(|v| std::env::var(v).ok().map(|s| (*v, s)));
        let Some((var, size)) = launched else {
            return Ok(Self::alone());
        };
        let size: usize = size
            .trim()
            .parse()
            .map_err(|_| Error::Invalid(format!("{var}={size:?} is not a process count")))?;
        if size <= 1 {
            return Ok(Self::alone());
        }
        Self::mpi(var, size)
    }

    #[cfg(feature = "mpi")]
    fn mpi(var: &str, size: usize) -> Result<Self> {
        use mpi::traits::Communicator;
        let universe = mpi::initialize().ok_or_else(|| {
            Error::Invalid(format!(
                "{var}={size}, but MPI could not be initialised (already initialised?)"
            ))
        })?;
        let world = universe.world();
        let (rank, size) = (world.rank() as usize, world.size() as usize);
        Ok(Self {
            rank,
            size,
            link: Link::Mpi {
                world,
                _universe: universe,
            },
            reduce: Default::default(),
        })
    }

    #[cfg(not(feature = "mpi"))]
    fn mpi(var: &str, size: usize) -> Result<Self> {
        Err(Error::Invalid(format!(
            "started as one of {size} MPI processes ({var}), but this wayfinder was built without \
             MPI: build it with `cargo build --release --features mpi` (each process would \
             otherwise do the whole job and overwrite the others' outputs)"
        )))
    }

    pub fn rank(&self) -> usize {
        self.rank
    }

    pub fn size(&self) -> usize {
        self.size
    }

    /// Whether this process writes the job's outputs.
    pub fn is_root(&self) -> bool {
        self.rank == 0
    }

    /// Whether this is one rank of a running MPI job of several.
    pub fn is_mpi(&self) -> bool {
        !matches!(self.link, Link::Alone | Link::Shard)
    }

    /// Whether this is a shard of a job array (no communication).
    pub fn is_shard(&self) -> bool {
        matches!(self.link, Link::Shard)
    }

    /// The mean seconds of a step's gradient all-reduce so far (with its copies in and out), and
    /// the number of steps; `None` before the first.
    pub fn reduce_seconds(&self) -> Option<(f64, usize)> {
        let (s, n) = self.reduce.get();
        (n > 0).then(|| (s / n as f64, n))
    }

    /// This rank's contiguous part of `n` items: `[rank n / size, (rank + 1) n / size)`.
    pub fn part(&self, n: usize) -> Range<usize> {
        part(n, self.rank, self.size)
    }

    fn no_link(&self, what: &str) -> Error {
        Error::Invalid(format!(
            "{what} needs the ranks of one MPI job; shard {}/{} of a job array has none",
            self.rank, self.size
        ))
    }

    /// Sums `values` over the ranks, in place (every rank gets the same sums).
    #[cfg_attr(not(feature = "mpi"), allow(unused_variables))]
    pub fn all_reduce_sum<T: Summable>(&self, values: &mut [T]) -> Result<()> {
        match &self.link {
            Link::Alone => Ok(()),
            Link::Shard => Err(self.no_link("a sum over ranks")),
            #[cfg(feature = "mpi")]
            Link::Mpi { world, .. } => {
                use mpi::collective::SystemOperation;
                use mpi::traits::CommunicatorCollectives;
                let send = values.to_vec();
                world.all_reduce_into(&send[..], values, SystemOperation::sum());
                Ok(())
            }
        }
    }

    /// Every rank's `bytes`, in rank order, on the root; `None` elsewhere.
    pub fn gather(&self, bytes: &[u8]) -> Result<Option<Vec<Vec<u8>>>> {
        match &self.link {
            Link::Alone => Ok(Some(vec![bytes.to_vec()])),
            Link::Shard => Err(self.no_link("gathering results")),
            #[cfg(feature = "mpi")]
            Link::Mpi { world, .. } => {
                use mpi::datatype::PartitionMut;
                use mpi::traits::{Communicator, Root};
                let root = world.process_at_rank(0);
                let n = i32::try_from(bytes.len())
                    .map_err(|_| Error::Invalid("a rank's results exceed 2 GiB".into()))?;
                if self.rank != 0 {
                    root.gather_into(&n);
                    root.gather_varcount_into(bytes);
                    return Ok(None);
                }
                let mut counts = vec![0i32; self.size];
                root.gather_into_root(&n, &mut counts[..]);
                let displs: Vec<i32> = counts
                    .iter()
                    .scan(0, |acc, &c| {
                        let d = *acc;
                        *acc += c;
                        Some(d)
                    })
                    .collect();
                let total = counts.iter().map(|&c| c as usize).sum();
                let mut all = vec![0u8; total];
                {
                    let mut partition = PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
                    root.gather_varcount_into_root(bytes, &mut partition);
                }
                Ok(Some(
                    displs
                        .iter()
                        .zip(&counts)
                        .map(|(&d, &c)| all[d as usize..(d + c) as usize].to_vec())
                        .collect(),
                ))
            }
        }
    }

    /// Whether every rank passed `ok` (a collective: each rank calls it at the same point).
    pub fn all_ok(&self, ok: bool) -> Result<bool> {
        let mut v = [if ok { 0.0 } else { 1.0 }];
        self.all_reduce_sum(&mut v)?;
        Ok(v[0] == 0.0)
    }

    /// Ends every rank of the job with `code` (an error on one rank would otherwise leave the
    /// others waiting in their next collective forever). Returns only when there is no job.
    pub fn abort(&self, code: i32) {
        #[cfg(feature = "mpi")]
        if let Link::Mpi { world, .. } = &self.link {
            use mpi::traits::Communicator;
            world.abort(code);
        }
        let _ = code;
    }
}

/// Batch work split over `ranks`, whose job-array shards leave their parts in `parts_dir`.
pub struct Split<'a> {
    pub ranks: &'a Ranks,
    pub parts_dir: &'a Path,
}

impl Split<'_> {
    /// [`collect_parts`] of this process's `part`.
    pub fn collect(&self, part: &[u8]) -> Result<Option<Vec<Vec<u8>>>> {
        collect_parts(self.ranks, part, self.parts_dir)
    }
}

/// Every part of a sharded job's results, in rank order, where this process is to merge them, and
/// `None` where another does. Alone, `part` is the only one; under MPI the root gathers every
/// rank's. A shard of a job array (no communication) writes its part into `parts_dir`
/// (`K-of-N.part`, atomically), and the shard that finds the set complete claims it (renaming the
/// folder, which only one can do), reads it and removes it: the last shard to finish merges.
pub fn collect_parts(ranks: &Ranks, part: &[u8], parts_dir: &Path) -> Result<Option<Vec<Vec<u8>>>> {
    if !ranks.is_shard() {
        return ranks.gather(part);
    }
    let (k, n) = (ranks.rank(), ranks.size());
    let name = |i: usize| format!("{i}-of-{n}.part");
    std::fs::create_dir_all(parts_dir).map_err(|e| Error::io(parts_dir, e))?;
    crate::io::write_atomic(&parts_dir.join(name(k)), part)?;
    if !(0..n).all(|i| parts_dir.join(name(i)).exists()) {
        return Ok(None);
    }
    let mut claimed = parts_dir.as_os_str().to_owned();
    claimed.push(format!(".merging-{k}"));
    let claimed = std::path::PathBuf::from(claimed);
    if std::fs::rename(parts_dir, &claimed).is_err() {
        // Another shard completed the set at the same moment and merges it.
        return Ok(None);
    }
    let parts = (0..n)
        .map(|i| {
            let p = claimed.join(name(i));
            std::fs::read(&p).map_err(|e| Error::io(&p, e))
        })
        .collect::<Result<Vec<_>>>()?;
    std::fs::remove_dir_all(&claimed).map_err(|e| Error::io(&claimed, e))?;
    Ok(Some(parts))
}

/// The numbers that [`Ranks::all_reduce_sum`] adds up.
#[cfg(feature = "mpi")]
pub trait Summable: Copy + mpi::datatype::Equivalence {}
/// The numbers that [`Ranks::all_reduce_sum`] adds up.
#[cfg(not(feature = "mpi"))]
pub trait Summable: Copy {}
impl Summable for f32 {}
impl Summable for f64 {}

/// `[rank n / size, (rank + 1) n / size)`: contiguous parts whose sizes differ by at most one.
pub fn part(n: usize, rank: usize, size: usize) -> Range<usize> {
    (rank * n / size)..((rank + 1) * n / size)
}

/// Reports (as `info`, on every rank's `progress`: the root's shows) the mean cost of a step's
/// gradient all-reduce of a data-parallel run.
pub fn report_reduce(ranks: &Ranks, progress: &dyn crate::progress::Progress, command: &str) {
    if let Some((seconds, steps)) = ranks.reduce_seconds() {
        progress.info(&format!(
            "{command}: the gradients' all-reduce over {} ranks took {:.1} ms a step ({steps} steps)",
            ranks.size(),
            seconds * 1e3
        ));
    }
}

/// Float parameters that train, in the module's visiting order (the same on every rank).
struct Trainable {
    params: Vec<(ParamId, Vec<usize>)>,
    /// Where gradients live (the parameters' device without autodiff).
    device: Option<Device>,
}

impl ModuleVisitor for Trainable {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if param.is_require_grad() {
            self.params.push((param.id, param.shape().to_vec()));
            self.device
                .get_or_insert_with(|| param.val().device().inner());
        }
    }
}

/// Sums `grads` over the ranks with one all-reduce, `extra` (the step's loss terms, counts) riding
/// in the same buffer; returns the summed gradients. The caller scales each rank's loss so that
/// the sum is the whole batch's gradient. A parameter keeps no gradient where no rank had one (as
/// in one process, where a batch that never reached a head leaves it out of the step). Alone it
/// returns `grads` as they are.
pub fn sum_gradients<M: Module>(
    ranks: &Ranks,
    model: &M,
    mut grads: GradientsParams,
    extra: &mut [f64],
) -> Result<GradientsParams> {
    if !ranks.is_mpi() {
        return Ok(grads);
    }
    let start = std::time::Instant::now();
    let mut visitor = Trainable {
        params: Vec::new(),
        device: None,
    };
    model.visit(&mut visitor);
    let (params, Some(device)) = (visitor.params, visitor.device) else {
        return Ok(grads);
    };
    let total: usize = params
        .iter()
        .map(|(_, s)| s.iter().product::<usize>())
        .sum();
    // [gradients..., one presence count per parameter..., extra...]: one all-reduce.
    let mut buffer = vec![0f32; total + params.len()];
    let mut offset = 0;
    for (k, (id, shape)) in params.iter().enumerate() {
        let n: usize = shape.iter().product();
        if let Some(g) = take_gradient(&mut grads, *id, shape.len()) {
            buffer[offset..offset + n].copy_from_slice(&g);
            buffer[total + k] = 1.0;
        }
        offset += n;
    }
    // The extra terms in f64: f32 would round a sum of token losses.
    let mut extras = extra.to_vec();
    ranks.all_reduce_sum(&mut buffer)?;
    // A second call for the few f64 terms.
    ranks.all_reduce_sum(&mut extras)?;
    extra.copy_from_slice(&extras);
    let mut summed = GradientsParams::new();
    let mut offset = 0;
    for (k, (id, shape)) in params.iter().enumerate() {
        let n: usize = shape.iter().product();
        if buffer[total + k] > 0.0 {
            let data = TensorData::new(buffer[offset..offset + n].to_vec(), shape.clone());
            register(&mut summed, *id, data, &device);
        }
        offset += n;
    }
    let (s, n) = ranks.reduce.get();
    ranks.reduce.set((s + start.elapsed().as_secs_f64(), n + 1));
    Ok(summed)
}

/// The values of parameter `id`'s gradient (of `rank` dimensions), taken out of `grads`.
fn take_gradient(grads: &mut GradientsParams, id: ParamId, rank: usize) -> Option<Vec<f32>> {
    fn take<const D: usize>(grads: &mut GradientsParams, id: ParamId) -> Option<Vec<f32>> {
        let g = grads.remove::<D>(id)?;
        g.into_data().convert::<f32>().try_into_vec::<f32>().ok()
    }
    match rank {
        1 => take::<1>(grads, id),
        2 => take::<2>(grads, id),
        3 => take::<3>(grads, id),
        4 => take::<4>(grads, id),
        5 => take::<5>(grads, id),
        _ => None,
    }
}

fn register(grads: &mut GradientsParams, id: ParamId, data: TensorData, device: &Device) {
    match data.shape().len() {
        1 => grads.register(id, Tensor::<1>::from_data(data, device)),
        2 => grads.register(id, Tensor::<2>::from_data(data, device)),
        3 => grads.register(id, Tensor::<3>::from_data(data, device)),
        4 => grads.register(id, Tensor::<4>::from_data(data, device)),
        5 => grads.register(id, Tensor::<5>::from_data(data, device)),
        _ => {}
    }
}

/// Initialises every parameter of a freshly built `model` in its visiting order. Burn draws a lazy
/// parameter's initial values when it is first used, so the order of the first forward pass (or of
/// any first visit) decides which draws of the device's generator each parameter gets; a run that
/// must start from the same values whatever runs first (one process, or ranks that check their
/// replicas before the first step) initialises them here.
pub fn initialise_in_order<M: Module>(model: &M) {
    struct Touch;
    impl ModuleVisitor for Touch {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let _ = param.val();
        }
    }
    model.visit(&mut Touch);
}

/// A digest of every float parameter's bits and running statistics (FNV-1a over the values in
/// visiting order): equal on ranks that stayed identical.
pub fn parameter_digest<M: Module>(model: &M) -> u64 {
    struct Digest(u64);
    impl ModuleVisitor for Digest {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let values = param
                .val()
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .unwrap_or_default();
            for v in values {
                for b in v.to_bits().to_le_bytes() {
                    self.0 = (self.0 ^ b as u64).wrapping_mul(0x0100_0000_01b3);
                }
            }
        }
    }
    let mut d = Digest(0xcbf2_9ce4_8422_2325);
    model.visit(&mut d);
    d.0
}

/// Checks that every rank holds the same parameters (at `what`, e.g. "step 100"): the ranks
/// of a data-parallel run step the same optimiser on the same sums and must never drift apart.
pub fn check_replicas<M: Module>(ranks: &Ranks, model: &M, what: &str) -> Result<()> {
    if !ranks.is_mpi() {
        return Ok(());
    }
    let digest = parameter_digest(model);
    let same = ranks
        .gather(&digest.to_le_bytes())?
        .is_none_or(|all| all.iter().all(|d| d[..] == digest.to_le_bytes()));
    if !ranks.all_ok(same)? {
        return Err(Error::Invalid(format!(
            "data-parallel training: the ranks' parameters differ at {what} (rank {} digest {digest:016x})",
            ranks.rank()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_cover_the_items_once_in_order_and_differ_by_at_most_one() {
        for n in [0, 1, 2, 5, 7, 64, 65] {
            for size in 1..=5 {
                let parts: Vec<Range<usize>> = (0..size).map(|r| part(n, r, size)).collect();
                assert_eq!(parts[0].start, 0);
                assert_eq!(parts[size - 1].end, n);
                for w in parts.windows(2) {
                    assert_eq!(w[0].end, w[1].start);
                }
                let lens: Vec<usize> = parts.iter().map(|p| p.len()).collect();
                let (lo, hi) = (lens.iter().min().unwrap(), lens.iter().max().unwrap());
                assert!(hi - lo <= 1, "n {n} size {size}: {lens:?}");
            }
        }
        assert_eq!(part(5, 1, 2), 2..5);
    }

    #[test]
    fn a_shard_is_checked_and_cannot_talk() {
        assert!(Ranks::shard(2, 2).is_err());
        assert!(Ranks::shard(0, 0).is_err());
        let s = Ranks::shard(1, 3).unwrap();
        assert!(s.is_shard() && !s.is_mpi() && !s.is_root());
        assert_eq!(s.part(6), 2..4);
        assert!(s.all_reduce_sum(&mut [1.0f64]).is_err());
        let alone = Ranks::shard(0, 1).unwrap();
        let mut v = [2.5];
        alone.all_reduce_sum(&mut v).unwrap();
        assert_eq!(v, [2.5]);
        assert_eq!(alone.gather(b"x").unwrap(), Some(vec![b"x".to_vec()]));
    }
}
