//! A part-of-speech tagger: the averaged perceptron (Collins 2002), with the feature set of
//! Honnibal's "A good part-of-speech tagger in about 200 lines of Python" (the basis of nltk's
//! `PerceptronTagger`), trained on Universal Dependencies English EWT's UPOS tags. The thesis reduces
//! each R2R instruction to its nouns and prepositions with it.

use std::collections::HashMap;
use std::path::Path;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::error::{Error, IoContext, Result};

/// A tagged sentence: (word, tag) pairs.
pub type Tagged = Vec<(String, String)>;

/// Reads the sentences of a CoNLL-U file with their UPOS tags (multi-word token lines and empty
/// nodes skipped).
pub fn read_conllu(path: &Path) -> Result<Vec<Tagged>> {
    let text = std::fs::read_to_string(path).at(path)?;
    let mut sentences = Vec::new();
    let mut current = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            if !current.is_empty() {
                sentences.push(std::mem::take(&mut current));
            }
            continue;
        }
        if line.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = line.split('\t').collect();
        if cols.len() != 10 {
            return Err(Error::format(
                path,
                format!(
                    "line {}: expected 10 tab-separated columns, found {}",
                    n + 1,
                    cols.len()
                ),
            ));
        }
        if cols[0].contains('-') || cols[0].contains('.') {
            continue;
        }
        current.push((cols[1].to_string(), cols[3].to_string()));
    }
    if !current.is_empty() {
        sentences.push(current);
    }
    Ok(sentences)
}

/// The averaged perceptron's weights: feature -> tag -> weight.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Tagger {
    pub tags: Vec<String>,
    weights: HashMap<String, Vec<(u16, f32)>>,
    /// Words that always had one tag in training (with enough occurrences): tagged directly.
    tagdict: HashMap<String, u16>,
}

/// Word normalisation: lower case, numbers and years folded.
fn normalize(word: &str) -> String {
    if word.contains('-') && !word.starts_with('-') {
        "!HYPHEN".into()
    } else if word.len() == 4 && word.chars().all(|c| c.is_ascii_digit()) {
        "!YEAR".into()
    } else if word.chars().next().is_some_and(|c| c.is_ascii_digit()) {
        "!DIGITS".into()
    } else {
        word.to_lowercase()
    }
}

fn suffix(s: &str, n: usize) -> &str {
    let start = s
        .char_indices()
        .rev()
        .nth(n.saturating_sub(1))
        .map_or(0, |(i, _)| i);
    &s[start..]
}

/// The features of position `i` (in the context padded with two start and two end markers).
fn features(i: usize, context: &[String], prev: &str, prev2: &str) -> Vec<String> {
    let i = i + 2;
    let w = &context[i];
    let first = w.chars().next().map(String::from).unwrap_or_default();
    vec![
        "bias".into(),
        format!("i suffix {}", suffix(w, 3)),
        format!("i pref1 {first}"),
        format!("i-1 tag {prev}"),
        format!("i-2 tag {prev2}"),
        format!("i tag+i-2 tag {prev} {prev2}"),
        format!("i word {w}"),
        format!("i-1 tag+i word {prev} {w}"),
        format!("i-1 word {}", context[i - 1]),
        format!("i-1 suffix {}", suffix(&context[i - 1], 3)),
        format!("i-2 word {}", context[i - 2]),
        format!("i+1 word {}", context[i + 1]),
        format!("i+1 suffix {}", suffix(&context[i + 1], 3)),
        format!("i+2 word {}", context[i + 2]),
    ]
}

fn context_of(words: &[String]) -> Vec<String> {
    let mut c = vec!["-START-".to_string(), "-START2-".to_string()];
    c.extend(words.iter().map(|w| normalize(w)));
    c.extend(["-END-".to_string(), "-END2-".to_string()]);
    c
}

impl Tagger {
    fn predict(&self, feats: &[String]) -> u16 {
        let mut scores = vec![0.0f32; self.tags.len()];
        for f in feats {
            if let Some(ws) = self.weights.get(f) {
                for &(t, w) in ws {
                    scores[t as usize] += w;
                }
            }
        }
        // Highest score, ties to the tag that sorts last (as nltk's max over (score, tag)).
        (0..self.tags.len())
            .max_by(|&a, &b| {
                scores[a]
                    .total_cmp(&scores[b])
                    .then(self.tags[a].cmp(&self.tags[b]))
            })
            .unwrap_or(0) as u16
    }

    /// Tags a tokenised sentence.
    pub fn tag(&self, words: &[String]) -> Vec<String> {
        let context = context_of(words);
        let (mut prev, mut prev2) = ("-START-".to_string(), "-START2-".to_string());
        let mut out = Vec::with_capacity(words.len());
        for (i, w) in words.iter().enumerate() {
            let t = match self.tagdict.get(w) {
                Some(&t) => t,
                None => self.predict(&features(i, &context, &prev, &prev2)),
            };
            let tag = self.tags[t as usize].clone();
            prev2 = std::mem::replace(&mut prev, tag.clone());
            out.push(tag);
        }
        out
    }

    /// Trains for `iterations` passes (sentences shuffled with `seed`), averaging the weights.
    pub fn train(sentences: &[Tagged], iterations: usize, seed: u64) -> Self {
        let mut tags: Vec<String> = sentences.iter().flatten().map(|(_, t)| t.clone()).collect();
        tags.sort();
        tags.dedup();
        let tag_id: HashMap<String, u16> = tags
            .iter()
            .enumerate()
            .map(|(i, t)| (t.clone(), i as u16))
            .collect();
        // Unambiguous frequent words (nltk: at least 20 occurrences, 97% one tag).
        let mut counts: HashMap<&str, HashMap<&str, usize>> = HashMap::new();
        for (w, t) in sentences.iter().flatten() {
            *counts
                .entry(w.as_str())
                .or_default()
                .entry(t.as_str())
                .or_default() += 1;
        }
        let mut tagdict = HashMap::new();
        for (w, ts) in &counts {
            let n: usize = ts.values().sum();
            let (best, &m) = ts
                .iter()
                .max_by_key(|(t, c)| (**c, std::cmp::Reverse(**t)))
                .expect("non-empty");
            if n >= 20 && m as f64 / n as f64 >= 0.97 {
                tagdict.insert(w.to_string(), tag_id[*best]);
            }
        }
        let n_tags = tags.len();
        let mut tagger = Tagger {
            tags,
            weights: HashMap::new(),
            tagdict,
        };
        // Dense per-feature rows while training: weights, running totals and last-update stamps.
        let mut w: HashMap<String, Vec<f32>> = HashMap::new();
        let mut totals: HashMap<String, Vec<f64>> = HashMap::new();
        let mut stamps: HashMap<String, Vec<u64>> = HashMap::new();
        let mut instances = 0u64;
        let mut order: Vec<usize> = (0..sentences.len()).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..iterations {
            for &si in &order {
                let s = &sentences[si];
                let words: Vec<String> = s.iter().map(|(w, _)| w.clone()).collect();
                let context = context_of(&words);
                let (mut prev, mut prev2) = ("-START-".to_string(), "-START2-".to_string());
                for (i, (word, gold)) in s.iter().enumerate() {
                    let gold_id = tag_id[gold];
                    let guess = match tagger.tagdict.get(word) {
                        Some(&t) => t,
                        None => {
                            let feats = features(i, &context, &prev, &prev2);
                            let mut scores = vec![0.0f32; n_tags];
                            for f in &feats {
                                if let Some(ws) = w.get(f) {
                                    for (s, v) in scores.iter_mut().zip(ws) {
                                        *s += v;
                                    }
                                }
                            }
                            let guess = (0..n_tags)
                                .max_by(|&a, &b| {
                                    scores[a]
                                        .total_cmp(&scores[b])
                                        .then(tagger.tags[a].cmp(&tagger.tags[b]))
                                })
                                .unwrap_or(0) as u16;
                            instances += 1;
                            if guess != gold_id {
                                for f in feats {
                                    let row =
                                        w.entry(f.clone()).or_insert_with(|| vec![0.0; n_tags]);
                                    let tot = totals
                                        .entry(f.clone())
                                        .or_insert_with(|| vec![0.0; n_tags]);
                                    let st = stamps.entry(f).or_insert_with(|| vec![0; n_tags]);
                                    for (t, delta) in
                                        [(gold_id as usize, 1.0f32), (guess as usize, -1.0)]
                                    {
                                        tot[t] += (instances - st[t]) as f64 * row[t] as f64;
                                        st[t] = instances;
                                        row[t] += delta;
                                    }
                                }
                            }
                            guess
                        }
                    };
                    prev2 = std::mem::replace(&mut prev, tagger.tags[guess as usize].clone());
                }
            }
            order.shuffle(&mut rng);
        }
        // Average, keeping the non-zero weights sparse.
        for (f, row) in w {
            let tot = &totals[&f];
            let st = &stamps[&f];
            let sparse: Vec<(u16, f32)> = (0..n_tags)
                .filter_map(|t| {
                    let total = tot[t] + (instances - st[t]) as f64 * row[t] as f64;
                    let avg = (total / instances.max(1) as f64) as f32;
                    (avg.abs() > 1e-4).then_some((t as u16, (avg * 1000.0).round() / 1000.0))
                })
                .collect();
            if !sparse.is_empty() {
                tagger.weights.insert(f, sparse);
            }
        }
        tagger
    }

    /// Token accuracy on tagged sentences.
    pub fn accuracy(&self, sentences: &[Tagged]) -> f64 {
        let (mut right, mut all) = (0usize, 0usize);
        for s in sentences {
            let words: Vec<String> = s.iter().map(|(w, _)| w.clone()).collect();
            for (guess, (_, gold)) in self.tag(&words).iter().zip(s) {
                right += (guess == gold) as usize;
                all += 1;
            }
        }
        right as f64 / all.max(1) as f64
    }

    /// Reads a saved tagger.
    pub fn load(path: &Path) -> Result<Self> {
        let path = &crate::shipped::resolve_shipped(path);
        let t: Tagger = crate::io::read_json(path)?;
        if t.tags.is_empty() {
            return Err(Error::format(path, "a tagger with no tags"));
        }
        Ok(t)
    }

    /// Saves the tagger as JSON (atomically).
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = serde_json::to_vec(self).map_err(|err| Error::Json {
            path: path.to_path_buf(),
            err,
        })?;
        crate::io::write_atomic(path, &bytes)
    }
}

/// The thesis's translation source: the nouns (NOUN, PROPN) and prepositions (ADP) of a sentence.
pub fn nouns_and_prepositions(tagger: &Tagger, words: &[String]) -> Vec<String> {
    tagger
        .tag(words)
        .iter()
        .zip(words)
        .filter(|(t, _)| matches!(t.as_str(), "NOUN" | "PROPN" | "ADP"))
        .map(|(_, w)| w.clone())
        .collect()
}
