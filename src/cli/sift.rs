//! `sift` and `sift-match`: SIFT keypoints of an image, and the ratio-test matches of two.

use std::path::PathBuf;

use clap::Args;

use crate::error::{Error, Result};
use crate::sift::features_of_file;

#[derive(Debug, Args)]
pub struct SiftArgs {
    /// The image.
    pub image: PathBuf,
    /// Output JSON: {"keypoints": [...], "descriptors": [[u8; 128], ...]}.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct SiftMatchArgs {
    /// The query image.
    pub a: PathBuf,
    /// The train image.
    pub b: PathBuf,
    /// Lowe's ratio (thesis: 0.7).
    #[arg(long, default_value_t = 0.7)]
    pub ratio: f32,
    /// Print the matched pairs as JSON instead of the count.
    #[arg(long)]
    pub json: bool,
}

pub fn sift_cmd(args: &SiftArgs) -> Result<()> {
    let (keypoints, descriptors) = features_of_file(&args.image)?;
    #[derive(serde::Serialize)]
    struct Out<'a> {
        keypoints: &'a [crate::sift::Keypoint],
        descriptors: Vec<&'a [u8]>,
    }
    let out = Out {
        keypoints: &keypoints,
        descriptors: descriptors.iter().map(|d| &d[..]).collect(),
    };
    let bytes = serde_json::to_vec(&out).map_err(|err| Error::Json {
        path: args.out.clone(),
        err,
    })?;
    crate::io::write_atomic(&args.out, &bytes)?;
    println!("{} keypoints -> {}", keypoints.len(), args.out.display());
    Ok(())
}

pub fn sift_match_cmd(args: &SiftMatchArgs) -> Result<()> {
    if !(args.ratio > 0.0 && args.ratio <= 1.0) {
        return Err(Error::Invalid("--ratio must be in (0, 1]".into()));
    }
    let (fa, fb) = rayon::join(|| features_of_file(&args.a), || features_of_file(&args.b));
    let ((_, da), (_, db)) = (fa?, fb?);
    let matches = crate::sift::matching::ratio_matches(&da, &db, args.ratio);
    if args.json {
        println!("{}", serde_json::to_string(&matches).expect("serialisable"));
    } else {
        println!("{}", matches.len());
    }
    Ok(())
}
