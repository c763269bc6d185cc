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

fn words(s: &str) -> Vec<String> {
    r2r::tokenize(s)
}

fn shipped_tagger() -> wayfinder::nmt::tagger::Tagger {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/tagger.json");
    wayfinder::nmt::tagger::Tagger::load(&path).unwrap()
}

#[test]
fn shipped_tagger_tags_instructions() {
    let t = shipped_tagger();
    let s = words("Walk past the table and stop at the door.");
    assert_eq!(
        t.tag(&s),
        [
            "VERB", "ADP", "DET", "NOUN", "CCONJ", "VERB", "ADP", "DET", "NOUN", "PUNCT"
        ]
    );
    let s = words("Go up the stairs and turn left into the kitchen.");
    let tags = t.tag(&s);
    assert_eq!(
        (tags[0].as_str(), tags[3].as_str(), tags[9].as_str()),
        ("VERB", "NOUN", "NOUN"),
        "{tags:?}"
    );
    // The thesis's translation source: nouns and prepositions only.
    assert_eq!(
        wayfinder::nmt::tagger::nouns_and_prepositions(
            &t,
            &words("Walk past the table and stop at the door.")
        ),
        ["past", "table", "at", "door"]
    );
}

#[test]
fn tagger_training_is_seeded_and_learns_a_toy_language() {
    use wayfinder::nmt::tagger::{Tagger, read_conllu};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("toy.conllu");
    let mut text = String::new();
    for (i, (a, b)) in [
        ("walk", "door"),
        ("go", "table"),
        ("walk", "chair"),
        ("turn", "door"),
    ]
    .iter()
    .cycle()
    .take(40)
    .enumerate()
    {
        text.push_str(&format!("# sent_id = {i}\n1\t{a}\t_\tVERB\t_\t_\t_\t_\t_\t_\n2\tto\t_\tADP\t_\t_\t_\t_\t_\t_\n3\tthe\t_\tDET\t_\t_\t_\t_\t_\t_\n4\t{b}\t_\tNOUN\t_\t_\t_\t_\t_\t_\n\n"));
    }
    std::fs::write(&path, text).unwrap();
    let sents = read_conllu(&path).unwrap();
    assert_eq!(sents.len(), 40);
    let (a, b) = (Tagger::train(&sents, 4, 3), Tagger::train(&sents, 4, 3));
    assert_eq!(
        serde_json::to_string(&a.tag(&words("turn to the chair"))).unwrap(),
        serde_json::to_string(&b.tag(&words("turn to the chair"))).unwrap()
    );
    assert_eq!(a.accuracy(&sents), 1.0);
    std::fs::write(&path, "1\tonly\tthree\tcolumns\n").unwrap();
    let err = read_conllu(&path).unwrap_err().to_string();
    assert!(
        err.contains("toy.conllu") && err.contains("line 1"),
        "{err}"
    );
}

#[test]
#[ignore = "needs ../shared/data/ud-ewt"]
fn shipped_tagger_accuracy_on_ewt_test() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/ud-ewt");
    let test = wayfinder::nmt::tagger::read_conllu(&root.join("en_ewt-ud-test.conllu")).unwrap();
    let acc = shipped_tagger().accuracy(&test);
    assert!(acc >= 0.93, "{acc}");
}
