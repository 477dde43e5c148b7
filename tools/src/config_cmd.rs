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
    let Some(path) = file else { return Ok(Config::default()) };
    let text = std::fs::read_to_string(path)
        .map_err(|e| UsageError(format!("cannot read config file {}: {e}", path.display())))?;
    Config::from_toml_str(&text).map_err(|e| UsageError(format!("{}: {e}", path.display())).into())
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let config = load(args.file.as_deref())?;
    out!("{}", config.to_toml_string());
    Ok(())
}
