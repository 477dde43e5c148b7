//! The plots of a run (being built).

use super::build::Report;
use super::load::RunData;
use std::path::PathBuf;

pub fn write_run_plots(_run: &RunData, _report: &Report) -> anyhow::Result<Vec<PathBuf>> {
    Ok(Vec::new())
}
