//! Options both binaries take (RT_CONTRACT.md), the effective configuration, and the status file.

use std::path::{Path, PathBuf};
use turret_config::{Config, ConfigError};
use turret_telemetry::{ProcessStatus, status_file_name};

#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// TOML configuration; keys it does not set keep their embedded defaults (the paper's Section VI).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// No clocks: the plant advances one period per command (reproduces `turret sim --delay-samples 1`).
    #[arg(long)]
    pub lockstep: bool,
    /// Prefix of the iceoryx2 service names (overrides rt.service_prefix).
    #[arg(long, value_name = "P")]
    pub service_prefix: Option<String>,
    /// Run length, s (overrides run.duration_s).
    #[arg(long, value_name = "S")]
    pub duration_s: Option<f64>,
    /// Refuse to run (exit 2) when any RT setting cannot be applied (overrides rt.require_rt).
    #[arg(long)]
    pub require_rt: bool,
}

/// Reads the file (if any), applies the command-line overrides and validates the result.
pub fn effective_config(args: &CommonArgs) -> Result<Config, ConfigError> {
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
                key: String::new(),
                value: String::new(),
                rule: format!("cannot read configuration file {}: {e}", path.display()),
            })?;
            Config::from_toml_str(&text)?
        }
        None => Config::default(),
    };
    if let Some(p) = &args.service_prefix {
        config.rt.service_prefix = p.clone();
    }
    if let Some(d) = args.duration_s {
        config.run.duration_s = d;
    }
    if args.require_rt {
        config.rt.require_rt = true;
    }
    config.validate()?;
    Ok(config)
}

/// Refuses a CPU that does not exist, naming the key.
pub fn check_cpu(key: &str, cpu: usize) -> Result<(), ConfigError> {
    let n = crate::setup::online_cpus();
    if cpu >= n {
        return Err(ConfigError {
            key: key.to_string(),
            value: cpu.to_string(),
            rule: format!("CPU {cpu} does not exist: this machine has {n} online CPUs (0..={})", n - 1),
        });
    }
    Ok(())
}

/// Writes `<dir>/<process>-status.json`.
pub fn write_status(dir: &Path, status: &ProcessStatus) -> std::io::Result<()> {
    let path = dir.join(status_file_name(&status.process));
    let text = serde_json::to_string_pretty(status).map_err(std::io::Error::other)?;
    std::fs::write(&path, text + "\n")
}
