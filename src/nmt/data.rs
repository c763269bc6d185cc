//! Translation pairs from R2R (thesis section 4.4.2): the source is an instruction reduced to its
//! nouns and prepositions, the target the instruction itself; seeded, length-bucketed batches.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::r2r::{R2rEntry, tokenize};
use super::tagger::{Tagger, nouns_and_prepositions};
use super::vocab::{EOS, Vocab};

/// One instruction of one path, tokenised.
#[derive(Clone, Debug, PartialEq)]
pub struct Example {
    pub path_id: u64,
    pub instr_idx: usize,
    /// The nouns and prepositions of the instruction.
    pub source: Vec<String>,
    /// The instruction's tokens.
    pub target: Vec<String>,
}

/// Every non-empty instruction of `entries` with its source; instructions whose source is empty
/// (no noun or preposition) are skipped.
pub fn examples(entries: &[R2rEntry], tagger: &Tagger) -> Vec<Example> {
    let mut out = Vec::new();
    for e in entries {
        for (i, text) in e.instructions.iter().enumerate() {
            let target = tokenize(text);
            let source = nouns_and_prepositions(tagger, &target);
            if !source.is_empty() && !target.is_empty() {
                out.push(Example {
                    path_id: e.path_id,
                    instr_idx: i,
                    source,
                    target,
                });
            }
        }
    }
    out
}

/// `examples` and, for each, its source paired with the target of every other example of its path
/// (in path order, then the order of `examples`).
pub fn cross_targets(examples: Vec<Example>) -> Vec<Example> {
    let mut by_path: std::collections::BTreeMap<u64, Vec<usize>> = Default::default();
    for (i, e) in examples.iter().enumerate() {
        by_path.entry(e.path_id).or_default().push(i);
    }
    let mut out = examples.clone();
    for members in by_path.values() {
        for &i in members {
            for &j in members.iter().filter(|&&j| j != i) {
                out.push(Example {
                    target: examples[j].target.clone(),
                    ..examples[i].clone()
                });
            }
        }
    }
    out
}

/// The ids of a source phrase, at most `max_len` of them.
pub fn source_ids(vocab: &Vocab, words: &[String], max_len: usize) -> Vec<usize> {
    words.iter().take(max_len).map(|w| vocab.id(w)).collect()
}

/// The ids of a target, at most `max_len - 1` words, then `<EOS>`.
pub fn target_ids(vocab: &Vocab, words: &[String], max_len: usize) -> Vec<usize> {
    let mut ids: Vec<usize> = words
        .iter()
        .take(max_len.saturating_sub(1))
        .map(|w| vocab.id(w))
        .collect();
    ids.push(EOS);
    ids
}

/// The batches of one epoch: examples shuffled with `(seed, epoch)`, cut into pools of 32 batches,
/// each pool sorted by target length (so a batch pads little), and the batches shuffled again.
pub fn epoch_batches(lengths: &[usize], batch: usize, seed: u64, epoch: usize) -> Vec<Vec<usize>> {
    let batch = batch.max(1);
    let mut rng =
        ChaCha8Rng::seed_from_u64(seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let mut order: Vec<usize> = (0..lengths.len()).collect();
    order.shuffle(&mut rng);
    let mut batches = Vec::new();
    for pool in order.chunks(batch * 32) {
        let mut pool = pool.to_vec();
        pool.sort_by_key(|&i| lengths[i]);
        batches.extend(pool.chunks(batch).map(|c| c.to_vec()));
    }
    batches.shuffle(&mut rng);
    batches
}

/// Fixed batches (for evaluation): in order, `batch` at a time.
pub fn ordered_batches(n: usize, batch: usize) -> Vec<Vec<usize>> {
    (0..n)
        .collect::<Vec<_>>()
        .chunks(batch.max(1))
        .map(|c| c.to_vec())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_cover_every_example_once_and_are_seeded() {
        let lengths: Vec<usize> = (0..1000).map(|i| (i * 7919) % 53).collect();
        let a = epoch_batches(&lengths, 64, 3, 0);
        let mut all: Vec<usize> = a.iter().flatten().copied().collect();
        all.sort();
        assert_eq!(all, (0..1000).collect::<Vec<_>>());
        assert_eq!(a, epoch_batches(&lengths, 64, 3, 0));
        assert_ne!(a, epoch_batches(&lengths, 64, 3, 1));
        // Within a batch the lengths are sorted (one pool here holds every example).
        for b in &a {
            assert!(b.windows(2).all(|w| lengths[w[0]] <= lengths[w[1]]));
        }
    }

    #[test]
    fn cross_targets_pair_each_source_with_its_paths_other_instructions() {
        let ex = |path, i: usize, src: &str, tgt: &str| Example {
            path_id: path,
            instr_idx: i,
            source: vec![src.to_string()],
            target: vec![tgt.to_string()],
        };
        let all = cross_targets(vec![
            ex(7, 0, "door", "exit the door"),
            ex(7, 1, "stairs", "go up the stairs"),
            ex(9, 0, "sink", "stop at the sink"),
        ]);
        let pairs: Vec<(u64, usize, &str, &str)> = all
            .iter()
            .map(|e| {
                (
                    e.path_id,
                    e.instr_idx,
                    e.source[0].as_str(),
                    e.target[0].as_str(),
                )
            })
            .collect();
        assert_eq!(
            pairs,
            vec![
                (7, 0, "door", "exit the door"),
                (7, 1, "stairs", "go up the stairs"),
                (9, 0, "sink", "stop at the sink"),
                (7, 0, "door", "go up the stairs"),
                (7, 1, "stairs", "exit the door"),
            ]
        );
    }

    #[test]
    fn targets_end_with_eos_and_are_truncated() {
        let v = Vocab::from_words(
            ["<PAD>", "<UNK>", "<EOS>", "go", "left"]
                .iter()
                .map(|s| s.to_string())
                .collect(),
        );
        let w: Vec<String> = ["go", "left", "now"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(target_ids(&v, &w, 10), [3, 4, 1, EOS]);
        assert_eq!(target_ids(&v, &w, 2), [3, EOS]);
        assert_eq!(source_ids(&v, &w, 2), [3, 4]);
    }
}
