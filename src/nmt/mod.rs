//! The instruction generator's data side (thesis section 4.4.2): Room-to-Room (R2R) instructions,
//! R2R's tokeniser and vocabulary, and corpus BLEU as nltk computes it. The GRU encoder-decoder
//! itself comes with `train-nmt`.

pub mod bleu;
pub mod r2r;
pub mod tagger;
pub mod vocab;
