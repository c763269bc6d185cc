//! The `wayfinder` binary: parses the command line and hands it to the library.

use clap::Parser;

fn main() -> anyhow::Result<()> {
    wayfinder::keep_freed_memory();
    let cli = wayfinder::cli::Cli::parse();
    wayfinder::cli::run(cli)?;
    Ok(())
}
