//! R2R data, R2R's tokeniser and vocabulary, and BLEU against nltk.

use serde::Deserialize;
use wayfinder::nmt::{bleu, r2r, vocab::Vocab};

use crate::common::fixture;

#[derive(Deserialize)]
struct Excerpt {
    entries: serde_json::Value,
    tokens: Vec<Vec<Vec<String>>>,
    train_vocab_size: usize,
}

fn excerpt() -> Excerpt {
    serde_json::from_str(&std::fs::read_to_string(fixture("r2r_excerpt.json")).unwrap()).unwrap()
}

#[test]
fn reads_r2r_entries_and_tokenizes_as_r2r() {
    let ex = excerpt();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("R2R_excerpt.json");
    std::fs::write(&path, serde_json::to_vec(&ex.entries).unwrap()).unwrap();
    let entries = r2r::read_split(&path).unwrap();
    assert_eq!(entries.len(), 4);
    assert_eq!(
        (
            entries[0].scan.as_str(),
            entries[0].path_id,
            entries[0].path.len()
        ),
        ("vyrNrziPKCB", 5593, 5)
    );
    assert_eq!(entries[0].distance, Some(7.27));
    assert_eq!(entries[3].distance, None, "the test split has no distance");
    for (e, toks) in entries.iter().zip(&ex.tokens) {
        for (ins, t) in e.instructions.iter().zip(toks) {
            assert_eq!(&r2r::tokenize(ins), t, "{ins}");
        }
    }
}

#[test]
fn malformed_r2r_files_name_the_entry() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.json");
    std::fs::write(
        &path,
        br#"[{"scan":"s","path_id":7,"path":["a"],"heading":0,"instructions":["  "]}]"#,
    )
    .unwrap();
    let err = r2r::read_split(&path).unwrap_err().to_string();
    assert!(
        err.contains("bad.json") && err.contains("path_id 7") && err.contains("no instruction"),
        "{err}"
    );
    std::fs::write(&path, b"[{\"scan\": 3}]").unwrap();
    assert!(
        r2r::read_split(&path)
            .unwrap_err()
            .to_string()
            .contains("invalid JSON")
    );
}

#[test]
#[ignore = "needs ../shared/data/r2r"]
fn train_vocabulary_has_r2rs_991_entries() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/r2r");
    let train = r2r::read_split(&root.join("R2R_train.json")).unwrap();
    let toks: Vec<Vec<String>> = train
        .iter()
        .flat_map(|e| e.instructions.iter().map(|i| r2r::tokenize(i)))
        .collect();
    let vocab = Vocab::build(toks.iter().map(|t| t.as_slice()), 5);
    assert_eq!(vocab.len(), excerpt().train_vocab_size);
    assert_eq!(vocab.len(), 991);
}

#[derive(Deserialize)]
struct BleuCase {
    hypotheses: Vec<Vec<String>>,
    references: Vec<Vec<Vec<String>>>,
    bleu1: f64,
    bleu4: f64,
}

#[test]
fn corpus_bleu_equals_nltk() {
    let cases: Vec<BleuCase> =
        serde_json::from_str(&std::fs::read_to_string(fixture("bleu_reference.json")).unwrap())
            .unwrap();
    assert!(cases.len() >= 6);
    for c in cases {
        let b1 = bleu::corpus_bleu(&c.hypotheses, &c.references, &[1.0]);
        let b4 = bleu::corpus_bleu(&c.hypotheses, &c.references, &[0.25; 4]);
        assert!(
            (b1 - c.bleu1).abs() < 1e-12,
            "BLEU-1 {b1} vs nltk {}",
            c.bleu1
        );
        assert!(
            (b4 - c.bleu4).abs() < 1e-12,
            "BLEU-4 {b4} vs nltk {}",
            c.bleu4
        );
    }
}
