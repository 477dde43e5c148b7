//! `turret set KEY=VALUE ...`: a live change of a running controller, over its `<prefix>/live` service.
//! The controller checks the set with the file's validation, applies it at one cycle boundary and answers
//! with that cycle; this side only finds the service, sends the text and prints the answer.

use crate::UsageError;
use crate::run::ipc_dir;
use ipc_types::live::{LiveRequest, LiveStatus, ProcIdentity, live_service_name, open_live_service};
use std::os::unix::fs::MetadataExt as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use turret_config::{Change, Config};

#[derive(Debug, clap::Args)]
#[command(long_about = "Changes targets and gains of a running controller without a restart. The controller \
                  checks the whole set with the configuration file's own validation, applies every key of it \
                  at the same cycle boundary and answers with that cycle; a refused set changes nothing.\n\n\
                  Live keys: scenario.reference1, scenario.reference2 (a whole reference as an inline table, or \
                  one of its fields), controller.gamma, k1, k2, lambda_cap_per_s, saturate, um_max_v, uc_max_v, \
                  alpha_hat_max, max_abs_angle_rad, max_abs_rate_rad_s, watchdog_periods, on_peer_loss. Other keys \
                  are refused with the reason (rt.*, plant.*, controller.law, a, b, q* need a restart).\n\n\
                  The change is recorded in the run (inputs.bin, the status's events, the report) and \
                  `turret replay` reproduces it.\n\n\
                  Who may: the user that runs the controller, root, and the members of rt.operator_group if the \
                  run names one. The request carries this process's pid and uid; the controller checks them in \
                  /proc and records them with the change or the refusal (docs/authorization.md).\n\n\
                  Example: turret set --run runs/r1 \\\n  'scenario.reference1={ kind = \"smooth-step\", from_rad = 5.0, \
                  to_rad = 2.0, start_s = 4.0, duration_s = 1.0 }' controller.gamma=400\n\n\
                  Exit 0 applied, 1 no answer or not applied (the run ended first), 2 refused or bad arguments \
                  (a key or value, no such run, not authorized).")]
pub struct Args {
    /// Changes, KEY=VALUE each: a dotted key as `turret config` prints it, VALUE a TOML value
    /// (`4.0`, `true`, `exit`, `{ kind = "constant", value_rad = 2.0 }`).
    #[arg(required = true, value_name = "KEY=VALUE")]
    pub changes: Vec<String>,
    /// The running run's directory (`turret run --out DIR`): its service-prefix and config.toml name the service.
    #[arg(long, value_name = "DIR", required_unless_present = "prefix", conflicts_with = "prefix")]
    pub run: Option<PathBuf>,
    /// The running controller's service prefix (a run's DIR/service-prefix; a controller started on its own
    /// uses rt.service_prefix).
    #[arg(long, value_name = "P")]
    pub prefix: Option<String>,
    /// iceoryx2's directory of the run (rt.ipc_root_dir), with --prefix; default: where `turret run` puts it.
    #[arg(long, value_name = "DIR", requires = "prefix")]
    pub ipc_root_dir: Option<String>,
    /// How long to wait for the controller's answer, s.
    #[arg(long, value_name = "S", default_value_t = 5.0)]
    pub timeout_s: f64,
}

/// The service prefix and iceoryx2 directory of the run `args` names.
fn address(args: &Args) -> anyhow::Result<(String, String)> {
    if let Some(dir) = &args.run {
        return run_address(dir);
    }
    let prefix = args.prefix.clone().unwrap_or_default();
    let root = match &args.ipc_root_dir {
        Some(r) => r.clone(),
        None => default_root("")?,
    };
    Ok((prefix, root))
}

/// The iceoryx2 directory `turret run` uses for a configured `rt.ipc_root_dir`.
fn default_root(configured: &str) -> anyhow::Result<String> {
    Ok(match ipc_dir::choose(configured, Path::new(ipc_dir::ICEORYX2_ROOT)).map_err(UsageError)? {
        ipc_dir::Choice::Keep => configured.to_string(),
        ipc_dir::Choice::PerUser { root, .. } => root,
    })
}

fn run_address(dir: &Path) -> anyhow::Result<(String, String)> {
    if !dir.is_dir() {
        return Err(UsageError(format!("--run {}: no such run directory", dir.display())).into());
    }
    let config_path = dir.join("config.toml");
    let config = match std::fs::read_to_string(&config_path) {
        Ok(text) => Config::from_toml_str(&text).map_err(|e| UsageError(format!("{}: {e}", config_path.display())))?,
        Err(e) => {
            return Err(UsageError(format!(
                "--run {}: no such run: cannot read {} ({e}); not a run directory of `turret run`, or its run \
                 has not started yet",
                dir.display(),
                config_path.display()
            ))
            .into());
        }
    };
    let prefix = turret_telemetry::run_service_prefix(dir, &config.rt.service_prefix).map_err(UsageError)?;
    Ok((prefix, default_root(&config.rt.ipc_root_dir)?))
}

/// Why the OS keeps user `uid` from the run's live service, or None when it does not: the run (its
/// directory's `service-prefix`, written by the user that runs it) or its iceoryx2 directory belongs to
/// another user, and iceoryx2 keeps its files owner-only, so only that user or root reach them
/// (docs/authorization.md).
fn foreign_run(run: Option<&Path>, root: &str, uid: u32) -> Option<String> {
    if uid == 0 {
        return None;
    }
    let root = if root.is_empty() { ipc_dir::ICEORYX2_ROOT } else { root };
    let owned = |p: &Path| std::fs::metadata(p).ok().map(|m| m.uid()).filter(|&o| o != uid);
    let (what, owner) = run
        .and_then(|d| owned(&d.join("service-prefix")).map(|o| (format!("the run {}", d.display()), o)))
        .or_else(|| owned(Path::new(root)).map(|o| (format!("iceoryx2's directory {root}"), o)))?;
    Some(format!(
        "not authorized: {what} belongs to uid {owner} and this is uid {uid}; iceoryx2 keeps a run's files \
         owner-only, so only uid {owner} or root can change it (docs/authorization.md); nothing was changed"
    ))
}

pub fn main(args: Args) -> anyhow::Result<()> {
    if !(args.timeout_s.is_finite() && args.timeout_s > 0.0) {
        return Err(UsageError(format!("--timeout-s {}: must be a positive number of seconds", args.timeout_s)).into());
    }
    // The syntax is checked here, so a typo never reaches the run; the controller checks the rest.
    for c in &args.changes {
        Change::parse(c).map_err(|e| UsageError(e.to_string()))?;
    }
    let text = args.changes.join("\n");
    // Who asks, as this process claims it; the controller checks the claim against /proc.
    let me = ProcIdentity::current().map_err(|e| anyhow::anyhow!("cannot tell who this process is: {e}"))?;
    let request = LiveRequest::new(&text, me.pid, me.uid_effective).ok_or_else(|| {
        UsageError(format!(
            "the change set is {} bytes; at most {} fit one request",
            text.len(),
            ipc_types::live::LIVE_TEXT_BYTES
        ))
    })?;
    let (prefix, root) = address(&args)?;
    let name = live_service_name(&prefix);
    let refused_by_os = |e: &dyn std::fmt::Display| {
        foreign_run(args.run.as_deref(), &root, me.uid_effective).map(|why| UsageError(format!("{why} ({e})")))
    };
    let node = ipc_types::create_node_in("turret-set", &root)
        .map_err(|e| refused_by_os(&e).map_or_else(|| anyhow::anyhow!("{e}"), anyhow::Error::from))?;
    let service = open_live_service(&node, &name, false).map_err(|e| {
        if let ipc_types::IpcError::Foreign { .. } = e {
            return UsageError(e.to_string());
        }
        refused_by_os(&e).unwrap_or_else(|| {
            UsageError(format!(
                "no such run: no controller serves `{name}` (iceoryx2 directory {}): is the run still running? ({e})",
                if root.is_empty() { ipc_dir::ICEORYX2_ROOT } else { &root }
            ))
        })
    })?;
    // The controller creates the service a moment before its server: a request sent in between reaches no one
    // and is lost. Send once the server is there (within the same timeout).
    let t0 = Instant::now();
    let timeout = Duration::from_secs_f64(args.timeout_s);
    {
        use iceoryx2::service::port_factory::PortFactory as _;
        while service.dynamic_config().number_of_servers() == 0 {
            if t0.elapsed() > timeout {
                anyhow::bail!(
                    "no answer from the controller on `{name}` within {} s: the service has no server (the \
                     controller is starting, or stopped without cleaning up)",
                    args.timeout_s
                );
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let client =
        service.client_builder().create().map_err(|e| anyhow::anyhow!("cannot create a client on `{name}`: {e:?}"))?;
    let pending = client.send_copy(request).map_err(|e| anyhow::anyhow!("cannot send to `{name}`: {e:?}"))?;
    let answer = loop {
        match pending.receive() {
            Ok(Some(a)) => break *a,
            Ok(None) => {}
            Err(e) => anyhow::bail!("receiving the answer on `{name}` failed: {e:?}"),
        }
        if t0.elapsed() > timeout {
            anyhow::bail!("no answer from the controller on `{name}` within {} s", args.timeout_s);
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let said = answer.text().unwrap_or("(unreadable text)").trim_end().to_string();
    match answer.status() {
        Some(LiveStatus::Applied) => {
            println!("applied at cycle {} (t = {} s), change {}:", answer.cycle, answer.t_s, answer.change_id);
            for line in said.lines() {
                println!("  {line}");
            }
            Ok(())
        }
        Some(LiveStatus::Refused) => Err(UsageError(format!("refused by the controller: {said}")).into()),
        Some(LiveStatus::NotApplied) => anyhow::bail!("not applied: {said}"),
        None => anyhow::bail!("the controller answered with status {}, which this turret does not know", answer.status),
    }
}
