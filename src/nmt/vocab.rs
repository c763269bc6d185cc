//! The vocabulary as R2R builds it (`utils.build_vocab`): `<PAD>`, `<UNK>`, `<EOS>`, then the train
//! words seen at least `min_count` times, most frequent first (ties in order of first appearance).

use std::collections::HashMap;

/// The special tokens, in R2R's order.
pub const SPECIALS: [&str; 3] = ["<PAD>", "<UNK>", "<EOS>"];
/// The index of `<PAD>`.
pub const PAD: usize = 0;
/// The index of `<UNK>`, which every unknown word maps to.
pub const UNK: usize = 1;
/// The index of `<EOS>`, which ends every target (and starts the decoder).
pub const EOS: usize = 2;

/// A word list and its index.
#[derive(Clone, Debug, PartialEq)]
pub struct Vocab {
    pub words: Vec<String>,
    index: HashMap<String, usize>,
}

impl Vocab {
    /// Builds the vocabulary of tokenised sentences.
    pub fn build<'a>(sentences: impl IntoIterator<Item = &'a [String]>, min_count: usize) -> Self {
        let mut counts: HashMap<&str, (usize, usize)> = HashMap::new();
        let mut order = 0;
        for s in sentences {
            for t in s {
                let e = counts.entry(t.as_str()).or_insert((0, order));
                e.0 += 1;
                order += 1;
            }
        }
        let mut kept: Vec<(&str, (usize, usize))> = counts
            .into_iter()
            .filter(|(_, (n, _))| *n >= min_count)
            .collect();
        // Python's Counter.most_common: by count, ties in insertion (first appearance) order.
        kept.sort_by(|a, b| b.1.0.cmp(&a.1.0).then(a.1.1.cmp(&b.1.1)));
        let words: Vec<String> = SPECIALS
            .iter()
            .map(|s| s.to_string())
            .chain(kept.into_iter().map(|(w, _)| w.to_string()))
            .collect();
        Self::from_words(words)
    }

    /// A vocabulary from its word list (e.g. read back from a model folder).
    pub fn from_words(words: Vec<String>) -> Self {
        let index = words
            .iter()
            .enumerate()
            .map(|(i, w)| (w.clone(), i))
            .collect();
        Self { words, index }
    }

    pub fn len(&self) -> usize {
        self.words.len()
    }

    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// The index of a word, `<UNK>`'s for an unknown one.
    pub fn id(&self, word: &str) -> usize {
        self.get(word).unwrap_or(UNK)
    }

    /// The id of a word of the vocabulary.
    pub fn get(&self, word: &str) -> Option<usize> {
        self.index.get(word).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn most_common_first_with_specials() {
        let s: Vec<Vec<String>> = [["go", "left", "go"], ["turn", "left", "go"]]
            .iter()
            .map(|x| x.iter().map(|w| w.to_string()).collect())
            .collect();
        let v = Vocab::build(s.iter().map(|x| x.as_slice()), 2);
        assert_eq!(v.words, ["<PAD>", "<UNK>", "<EOS>", "go", "left"]);
        assert_eq!((v.id("left"), v.id("turn"), v.id("nope")), (4, 1, 1));
    }
}
