//! `turret config [FILE]`: the effective configuration, defaults filled in.

use crate::UsageError;
use std::path::{Path, PathBuf};
use turret_config::Config;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// TOML file to overlay on the embedded defaults (the paper's Section VI values).
    pub file: Option<PathBuf>,
}

/// Loads FILE over the defaults; a missing file or a refused key is a usage error naming it.
pub fn load(file: Option<&Path>) -> anyhow::Result<Config> {
    Config::load(file).map_err(|e| match file {
        // A parse or validation error names the key; say which file it is in.
        Some(path) if !e.key.is_empty() => UsageError(format!("{}: {e}", path.display())).into(),
        _ => UsageError(e.to_string()).into(),
    })
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let config = load(args.file.as_deref())?;
    out!("{}", config.to_toml_string());
    Ok(())
}
