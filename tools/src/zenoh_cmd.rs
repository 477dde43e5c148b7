//! `turret bridge` and `turret watch` run the `turret-bridge` binary (next to `turret`), so that only it links
//! Zenoh: the rest of the workspace builds and tests without Zenoh's dependency tree.

use anyhow::Context as _;
use std::ffi::OsString;
use std::os::unix::process::CommandExt as _;

/// Everything after `turret bridge` / `turret watch`, passed on unchanged (including --help).
#[derive(Debug, clap::Args)]
#[command(disable_help_flag = true)]
pub struct Args {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, value_name = "ARGS")]
    pub args: Vec<OsString>,
}

/// Replaces this process with `turret-bridge <sub> ARGS...` (its exit code is the command's).
pub fn exec(sub: &str, args: Args) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("cannot locate the turret executable")?;
    let dir = exe.parent().context("the turret executable has no parent directory")?;
    let bin = dir.join("turret-bridge");
    if !bin.is_file() {
        anyhow::bail!(
            "`turret-bridge` not found next to turret in {}: build it with cargo build --release --workspace --bins",
            dir.display()
        );
    }
    let err = std::process::Command::new(&bin).arg(sub).args(&args.args).exec();
    Err(err).with_context(|| format!("cannot run {}", bin.display()))
}
