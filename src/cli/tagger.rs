//! `train-tagger`: the part-of-speech tagger on UD English EWT.

use std::path::PathBuf;

use clap::Args;

use crate::error::Result;

#[derive(Debug, Args)]
pub struct TrainTaggerArgs {
    /// The UD English EWT folder (en_ewt-ud-{train,dev,test}.conllu).
    #[arg(long)]
    pub ewt: PathBuf,
    /// Output model (JSON).
    #[arg(long, default_value = "models/tagger.json")]
    pub out: PathBuf,
    /// Training passes.
    #[arg(long, default_value_t = 8)]
    pub iterations: usize,
    /// Shuffling seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn train_tagger(args: &TrainTaggerArgs) -> Result<()> {
    use crate::nmt::tagger::{Tagger, read_conllu};
    let train = read_conllu(&args.ewt.join("en_ewt-ud-train.conllu"))?;
    let dev = read_conllu(&args.ewt.join("en_ewt-ud-dev.conllu"))?;
    let test = read_conllu(&args.ewt.join("en_ewt-ud-test.conllu"))?;
    let start = std::time::Instant::now();
    let tagger = Tagger::train(&train, args.iterations, args.seed);
    println!(
        "trained on {} sentences in {:.1} s: accuracy dev {:.4}, test {:.4}",
        train.len(),
        start.elapsed().as_secs_f64(),
        tagger.accuracy(&dev),
        tagger.accuracy(&test)
    );
    tagger.save(&args.out)?;
    println!("tagger -> {}", args.out.display());
    Ok(())
}
