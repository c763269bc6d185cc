//! Inference weights prepared once: a convolution's weights with its batch normalisation folded
//! in, and their Winograd transforms, kept while the parameter tensors they were made from live
//! unchanged, so that a detection does not copy, fold and transform all of ResNet-101's 170 MB of
//! weights again (the mapper detects on thousands of views).
//!
//! A parameter is known by its `flex` storage. An entry holds a reference to that storage, so
//! `flex`, which writes into a buffer in place only when nothing else holds it, cannot change the
//! values under the entry: new values (an optimiser step, a loaded checkpoint) come in a new
//! buffer and miss. Entries whose storage nothing else holds any more are dropped at the next
//! lookup, and at most [`CAPACITY`] are kept (the least recently used go first).

use std::any::Any;
use std::sync::{Arc, Mutex, OnceLock};

use burn::backend::{BackendTensor, DispatchTensorKind};
use burn::tensor::Tensor;

use super::winograd::{self, Plan};

/// The most entries kept (ResNet-101 with its FPN, RPN and heads has about 120 convolutions).
pub const CAPACITY: usize = 1024;

/// A convolution's inference weights `[o, c, kh, kw]` (row-major) and bias, with their Winograd
/// transforms made on first use.
#[derive(Debug)]
pub struct Prepared {
    pub weight: Vec<f32>,
    pub bias: Option<Vec<f32>>,
    /// `[o, kh, kw]`.
    pub dims: [usize; 3],
    winograd: [OnceLock<Vec<f32>>; 2],
}

impl Prepared {
    pub fn new(weight: Vec<f32>, bias: Option<Vec<f32>>, dims: [usize; 3]) -> Self {
        Self {
            weight,
            bias,
            dims,
            winograd: Default::default(),
        }
    }

    /// The weights transformed for `plan` ([`winograd::transform`]), made the first time.
    pub fn winograd(&self, plan: Plan) -> &[f32] {
        let [o, kh, kw] = self.dims;
        let c = self.weight.len() / (o * kh * kw).max(1);
        self.winograd[plan as usize].get_or_init(|| winograd::transform(plan, &self.weight, o, c))
    }
}

/// Where a parameter's values lie: its storage (kept alive by the entry) and the tensor's
/// offset and length in it.
struct Source {
    storage: Arc<dyn Any + Send + Sync>,
    at: (usize, usize, usize),
}

/// The parameter tensors a [`Prepared`] is made from, in a fixed order; `None` inside when one
/// of them is not a contiguous `flex` tensor (then nothing is cached).
pub struct Key(Option<Vec<Source>>);

impl Default for Key {
    fn default() -> Self {
        Self(Some(Vec::new()))
    }
}

impl Key {
    /// The key with `t` added.
    pub fn with<const D: usize>(mut self, t: Tensor<D>) -> Self {
        let source = match t.into_dispatch().kind {
            DispatchTensorKind::Flex(BackendTensor::Float(f)) if f.is_contiguous() => {
                let storage = f.data_arc();
                let at = (
                    Arc::as_ptr(&storage) as *const () as usize,
                    f.layout().start_offset(),
                    f.layout().num_elements(),
                );
                Some(Source { storage, at })
            }
            _ => None,
        };
        self.0 = self.0.zip(source).map(|(mut v, s)| {
            v.push(s);
            v
        });
        self
    }

    /// The key with `t` added when there is one (and a marker when not, so that a convolution
    /// with a bias and one without never share an entry).
    pub fn with_opt<const D: usize>(self, t: Option<Tensor<D>>) -> Self {
        match t {
            Some(t) => self.with(t),
            None => {
                let mut key = self;
                if let Some(v) = &mut key.0 {
                    v.push(Source {
                        storage: Arc::new(()),
                        at: (0, 0, 0),
                    });
                }
                key
            }
        }
    }

    fn same(&self, sources: &[Source]) -> bool {
        self.0.as_ref().is_some_and(|v| {
            v.len() == sources.len() && v.iter().zip(sources).all(|(a, b)| a.at == b.at)
        })
    }
}

struct Entry {
    sources: Vec<Source>,
    prepared: Arc<Prepared>,
    used: u64,
}

impl Entry {
    /// Whether the entry holds the last reference to one of its sources (that parameter is gone
    /// or has new values).
    fn stale(&self) -> bool {
        self.sources
            .iter()
            .any(|s| s.at.0 != 0 && Arc::strong_count(&s.storage) == 1)
    }
}

struct Cache {
    entries: Vec<Entry>,
    clock: u64,
    hits: u64,
}

static CACHE: Mutex<Cache> = Mutex::new(Cache {
    entries: Vec::new(),
    clock: 0,
    hits: 0,
});

/// The weights prepared from the parameters of `key`: the kept ones, or `build()`'s (kept for
/// next time when the key is known). `build` runs without the cache's lock held.
pub fn get(key: Key, build: impl FnOnce() -> Prepared) -> Arc<Prepared> {
    {
        let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
        cache.entries.retain(|e| !e.stale());
        cache.clock += 1;
        let clock = cache.clock;
        if let Some(e) = cache.entries.iter_mut().find(|e| key.same(&e.sources)) {
            e.used = clock;
            let prepared = Arc::clone(&e.prepared);
            cache.hits += 1;
            return prepared;
        }
    }
    let prepared = Arc::new(build());
    if let Some(sources) = key.0 {
        let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
        if cache.entries.len() >= CAPACITY
            && let Some(oldest) = (0..cache.entries.len()).min_by_key(|&i| cache.entries[i].used)
        {
            cache.entries.swap_remove(oldest);
        }
        let used = cache.clock;
        cache.entries.push(Entry {
            sources,
            prepared: Arc::clone(&prepared),
            used,
        });
    }
    prepared
}

/// Forgets every entry (the next detection prepares its weights again, as the first one does).
pub fn clear() {
    CACHE
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .entries
        .clear();
}

/// Entries kept and lookups answered from them so far (for tests and benchmarks).
pub fn stats() -> (usize, u64) {
    let cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
    (cache.entries.len(), cache.hits)
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, TensorData};

    use super::*;
    use crate::conv::prepare;

    fn tensor<const D: usize>(values: Vec<f32>, shape: [usize; D]) -> Tensor<D> {
        Tensor::from_data(TensorData::new(values, shape), &Device::flex())
    }

    #[test]
    fn kept_while_the_tensors_live_and_made_again_for_new_values() {
        let w = tensor(vec![1.0; 18], [2, 1, 3, 3]);
        let b = tensor(vec![0.5, -0.5], [2]);
        let first = prepare(w.clone(), Some(b.clone()));
        assert_eq!(
            (first.dims, first.bias.as_deref()),
            ([2, 3, 3], Some(&[0.5, -0.5][..]))
        );
        assert!(Arc::ptr_eq(&first, &prepare(w.clone(), Some(b.clone()))));
        // The same weights without a bias are another convolution.
        let plain = prepare(w.clone(), None);
        assert!(!Arc::ptr_eq(&first, &plain) && plain.bias.is_none());
        // New values, as an optimiser step makes them from the old ones (the entry holds the old
        // storage, so they cannot be written into it in place).
        let w = w + 1.0;
        let next = prepare(w.clone(), Some(b.clone()));
        assert!(!Arc::ptr_eq(&first, &next));
        assert!(next.weight.iter().all(|&v| v == 2.0));
        // The Winograd transform is made once and kept with the weights.
        let u = next.winograd(Plan::F2).as_ptr();
        assert_eq!(
            prepare(w.clone(), Some(b.clone()))
                .winograd(Plan::F2)
                .as_ptr(),
            u
        );
        // Once nothing else holds a parameter, its entries go at the next lookup.
        let gone = Arc::downgrade(&next);
        drop((w, first, plain, next));
        let _ = prepare(tensor(vec![3.0; 9], [1, 1, 3, 3]), None);
        assert!(
            gone.upgrade().is_none(),
            "entry of a dropped parameter kept"
        );
    }

    #[test]
    fn views_of_one_storage_are_told_apart() {
        let all = tensor((0..36).map(|v| v as f32).collect(), [4, 1, 3, 3]);
        let (a, b) = (all.clone().narrow(0, 0, 2), all.narrow(0, 2, 2));
        let (pa, pb) = (prepare(a, None), prepare(b, None));
        assert_eq!((pa.weight[0], pb.weight[0]), (0.0, 18.0));
    }
}
