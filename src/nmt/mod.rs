//! The instruction generator (thesis section 4.4.2): Room-to-Room (R2R) instructions, R2R's
//! tokeniser and vocabulary, a part-of-speech tagger for the keyword sources, the GRU
//! encoder-decoder with its training and decoding, and corpus BLEU as nltk computes it.

pub mod bench;
pub mod bleu;
pub mod data;
pub mod gru;
mod host;
pub mod model;
pub mod r2r;
pub mod rerank;
pub mod tagger;
pub mod train;
pub mod translate;
pub mod vocab;

/// Joins tokens into a sentence: words spaced, no space before `, . ; : ! ? )` or after `(`, the
/// first letter upper-cased.
pub fn detokenize(words: &[String]) -> String {
    let mut s = String::new();
    for w in words {
        let closing = matches!(w.as_str(), "," | "." | ";" | ":" | "!" | "?" | ")");
        if !s.is_empty() && !closing && !s.ends_with('(') {
            s.push(' ');
        }
        s.push_str(w);
    }
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().chain(c).collect(),
        None => s,
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn detokenizes_punctuation() {
        let w: Vec<String> = [
            "walk", "past", "the", "sofa", ",", "then", "stop", "(", "here", ")", ".",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        assert_eq!(
            super::detokenize(&w),
            "Walk past the sofa, then stop (here)."
        );
        assert_eq!(super::detokenize(&[]), "");
    }
}
