//! Options both binaries take (docs/design.md section 4), the effective configuration, and the status file.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use turret_config::{Config, ConfigError, Law};
use turret_telemetry::{ProcessStatus, status_file_name};

/// The options both RT binaries take (docs/design.md section 4, "Process conventions").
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

/// `--law`: the control law on every command line that takes one (`controller`, `turret run`, `turret sim`),
/// parsed straight into the configuration's own [`Law`] (one law-kind enum; turret-config, a pure core, has no
/// clap). `#[arg(long, value_parser = LawParser)] law: Option<Law>`.
#[derive(Debug, Clone, Copy)]
pub struct LawParser;

impl clap::builder::TypedValueParser for LawParser {
    type Value = Law;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<Law, clap::Error> {
        let names = clap::builder::PossibleValuesParser::new(self.possible_values().into_iter().flatten());
        let name = names.parse_ref(cmd, arg, value)?;
        // The possible values are Law::ALL's names, so the lookup cannot miss; if it did, clap's own error.
        Law::from_name(&name).ok_or_else(|| clap::Error::new(clap::error::ErrorKind::InvalidValue).with_cmd(cmd))
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = clap::builder::PossibleValue> + '_>> {
        Some(Box::new(Law::ALL.into_iter().map(|l| clap::builder::PossibleValue::new(l.as_str()).help(l.help()))))
    }
}

/// Reads the file (if any), applies the command-line overrides and validates the result.
pub fn effective_config(args: &CommonArgs) -> Result<Config, ConfigError> {
    let mut config = Config::load(args.config.as_deref())?;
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
    let text = serde_json::to_string_pretty(status).map_err(std::io::Error::other)? + "\n";
    let reserve = status_reserve_path(dir, &status.process);
    let first = std::fs::write(&path, &text);
    // A full disk: give the status the room reserved for it at start-up, and try again.
    let _ = std::fs::remove_file(&reserve);
    first.or_else(|_| std::fs::write(&path, &text))
}

/// Bytes set aside at start-up so the status file can still be written on a disk the run has filled.
pub const STATUS_RESERVE_BYTES: usize = 64 * 1024;

fn status_reserve_path(dir: &Path, process: &str) -> std::path::PathBuf {
    dir.join(format!(".{process}-status.reserve"))
}

/// Sets [`STATUS_RESERVE_BYTES`] aside in `dir` for `process`'s status file (`write_status` frees it).
pub fn reserve_status(dir: &Path, process: &str) -> std::io::Result<()> {
    std::fs::write(status_reserve_path(dir, process), vec![0u8; STATUS_RESERVE_BYTES])
}

/// A stop with its exit code (docs/design.md section 4: 1 failure, 2 usage or refusal) and the message for stderr.
#[derive(Debug)]
pub struct Fail {
    /// The exit code: 1 failure, 2 usage or refusal.
    pub code: u8,
    /// The one stderr line, without the program's name.
    pub msg: String,
}

/// A [`Fail`] with exit code `code` and message `msg`.
pub fn fail(code: u8, msg: impl Into<String>) -> Fail {
    Fail { code, msg: msg.into() }
}

/// A refused configuration (exit 2), the message naming what was wrong.
pub fn refused(e: impl std::fmt::Display) -> Fail {
    fail(2, format!("refused configuration: {e}"))
}

impl From<anyhow::Error> for Fail {
    fn from(e: anyhow::Error) -> Self {
        fail(1, format!("{e:#}"))
    }
}

/// The `main` of both binaries: clap parsing (a usage error exits 2 with every line prefixed by `name`, as
/// docs/design.md section 4 asks of all their stderr; --help/--version go to stdout with 0), then `run`, whose
/// [`Fail`] becomes one stderr line and the exit code. A panic on any thread aborts the process
/// ([`turret_os::panic`]).
pub fn run_main<A: clap::Parser>(name: &str, run: impl FnOnce(A) -> Result<u8, Fail>) -> ExitCode {
    turret_os::panic::abort_on_panic();
    let args = match A::try_parse() {
        Ok(a) => a,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let text = e.render().to_string();
            if code == 0 {
                print!("{text}");
            } else {
                for line in text.lines() {
                    eprintln!("{name}: {line}");
                }
            }
            return ExitCode::from(code);
        }
    };
    match run(args) {
        Ok(code) => ExitCode::from(code),
        Err(f) => {
            eprintln!("{name}: {}", f.msg);
            ExitCode::from(f.code)
        }
    }
}
