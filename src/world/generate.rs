//! Generating a world: houses drawn from a seed and written in Matterport's layout.

use std::path::Path;

use super::{House, HouseSummary, WorldConfig, write_house};
use crate::error::{Error, Result};
use crate::progress::Progress;

/// Generates `houses` houses from `seed` and writes them under `out`; returns their summaries.
/// Each house is a stage of `progress` (its viewpoints the units), and its summary an `info` line.
pub fn generate_world(
    out: &Path,
    seed: u64,
    houses: usize,
    config: &WorldConfig,
    progress: &dyn Progress,
) -> Result<Vec<HouseSummary>> {
    if houses == 0 {
        return Err(Error::Invalid("a world needs at least one house".into()));
    }
    let mut summaries = Vec::new();
    for index in 0..houses {
        let house = House::generate(seed, index, config);
        progress.start(&house.scan, house.viewpoints.len() as u64);
        let summary = write_house(&house, out, config, progress)?;
        progress.finish();
        // A house of storeys says how many it has: fewer than asked when no flights joined them.
        let storeys = if config.storeys > 1 {
            format!("{} of {} storeys, ", summary.storeys, config.storeys)
        } else {
            String::new()
        };
        progress.info(&format!(
            "{}: {storeys}{} rooms, {} viewpoints, {} edges, {} objects, {} annotations -> {}",
            summary.scan,
            summary.rooms,
            summary.viewpoints,
            summary.edges,
            summary.objects,
            summary.annotations,
            summary.dir.display()
        ));
        summaries.push(summary);
    }
    Ok(summaries)
}
