//! Room-to-Room (Anderson et al., CVPR 2018) splits and R2R's own tokeniser.

use std::path::Path;

use serde::Deserialize;

use crate::error::{Error, Result};

/// One R2R path with its instructions.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct R2rEntry {
    /// Path length in metres (absent in the test split).
    #[serde(default)]
    pub distance: Option<f64>,
    pub scan: String,
    pub path_id: u64,
    /// Viewpoint ids from start to goal (the test split has the start only).
    pub path: Vec<String>,
    /// Initial heading in radians.
    pub heading: f64,
    pub instructions: Vec<String>,
}

/// Reads an R2R split (`R2R_{train,val_seen,val_unseen,test}.json`), naming the file and the entry of
/// any problem.
pub fn read_split(path: &Path) -> Result<Vec<R2rEntry>> {
    let entries: Vec<R2rEntry> = crate::io::read_json(path)?;
    for (i, e) in entries.iter().enumerate() {
        if e.path.is_empty() {
            return Err(Error::format(
                path,
                format!("entry {i} (path_id {}): empty path", e.path_id),
            ));
        }
        if e.instructions.iter().all(|s| s.trim().is_empty()) {
            return Err(Error::format(
                path,
                format!("entry {i} (path_id {}): no instruction", e.path_id),
            ));
        }
    }
    Ok(entries)
}

/// R2R's tokeniser (`tasks/R2R/utils.py` `Tokenizer.split_sentence`): split around runs of non-word
/// characters (keeping them), strip and lower-case every piece, drop the empty ones, and split a piece
/// made only of punctuation into single characters unless it is only dots (`...` stays whole).
pub fn tokenize(sentence: &str) -> Vec<String> {
    let is_word = |c: char| c.is_alphanumeric() || c == '_';
    let mut pieces: Vec<String> = Vec::new();
    let mut current = String::new();
    let mut current_word: Option<bool> = None;
    for c in sentence.trim().chars() {
        let w = is_word(c);
        if current_word.is_some_and(|cw| cw != w) {
            pieces.push(std::mem::take(&mut current));
        }
        current.push(c);
        current_word = Some(w);
    }
    if !current.is_empty() {
        pieces.push(current);
    }
    let mut tokens = Vec::new();
    for piece in pieces {
        let p = piece.trim().to_lowercase();
        if p.is_empty() {
            continue;
        }
        if p.chars().all(|c| c.is_ascii_punctuation()) && !p.chars().all(|c| c == '.') {
            tokens.extend(p.chars().map(String::from));
        } else {
            tokens.push(p);
        }
    }
    tokens
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokenizes_as_r2r() {
        assert_eq!(
            tokenize("Exit the bedroom, cross the room to the left,. "),
            [
                "exit", "the", "bedroom", ",", "cross", "the", "room", "to", "the", "left", ",",
                "."
            ]
        );
        // Dots alone stay whole; a run with a space inside is one piece, as in R2R.
        assert_eq!(
            tokenize("Wait... there. (left)"),
            ["wait", "...", "there", ". (", "left", ")"]
        );
        assert_eq!(tokenize("it's 2nd"), ["it", "'", "s", "2nd"]);
        assert!(tokenize("   ").is_empty());
    }
}
