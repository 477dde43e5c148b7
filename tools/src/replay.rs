//! `turret replay RUN`: rebuilds the law from `RUN/config.toml` and the recorded changes, feeds it every
//! recorded cycle in order and compares each command and alpha-hat with the recorded ones, bit for bit.
//!
//! The cycle's own rules are replayed too, not taken from the record: the record drives the controller's own
//! cycle core (`turret_cycle::CycleCore`), so a state whose sequence number is not above the last one is
//! rejected, the law's checks reject NaN/Inf and out-of-range states, the watchdog publishes the safe command
//! after `controller.watchdog_periods` cycles without a state, a stale cycle leaves the plant the last
//! command, and the boundary applies the schedule and the recorded changes, all by the same code. Only what
//! depends on a clock or a process the replay does not have (a state stamped after the controller's poll, a
//! late period, the plant's death) is an input, read from the record.

use crate::UsageError;
use ipc_types::{StateSample, state_flags};
use std::path::PathBuf;
use turret_config::live::{Schedule, changes_from_text, prepare};
use turret_config::{Config, LiveParams};
use turret_cycle::{CycleCore, Inputs, LiveChange};
use turret_law::{Measurement, SampledController, ShellLive};
use turret_telemetry::flags;
use turret_telemetry::inputs::{self, CycleRecord, InputsSpan, RunInputsError, input, read_run_inputs, verdict};

#[derive(Debug, clap::Args)]
#[command(long_about = "Replays a run's input record (RUN/inputs.bin, or a rotated run's segments \
                  inputs-NNNNNN.bin as one) through the law rebuilt from \
                  RUN/config.toml and the recorded changes, and compares every cycle's command, alpha-hat, \
                  verdict and flags with the recorded ones, bit for bit.\n\n\
                  Prints `replayed N cycles: identical`, or the first cycle that differs with the fields that \
                  differ and both values. Exit 0 identical, 1 on a difference or a damaged input (named by \
                  file and record, or a record whose oldest segments were deleted: replay needs it from cycle 0), 2 on \
                  bad arguments.")]
pub struct Args {
    /// Run directory (of `turret run`, `turret run --lockstep` or `turret sim`).
    pub run: PathBuf,
}

/// Trace flags that the law and the cycle's rules decide (the others are timing: misses, skips; a stale
/// cycle is an input kind already).
const COMPARED_FLAGS: u32 =
    flags::REJECTED_STATE | flags::SAFE_COMMAND | flags::GAIN_CAPPED | flags::SATURATED | flags::ALPHA_CLAMPED;

/// One field that differs: name, recorded, replayed.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldDiff {
    pub field: &'static str,
    pub recorded: String,
    pub replayed: String,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    pub cycle: u64,
    /// Record index in its file (inputs.bin, or the segment holding the cycle).
    pub record: u64,
    pub t_s: f64,
    pub fields: Vec<FieldDiff>,
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    Identical { cycles: u64 },
    Differs(Difference),
}

/// A record the replay cannot use (a change it cannot find or apply), named by record.
#[derive(Debug, Clone, PartialEq)]
pub struct Damaged {
    pub cycle: u64,
    pub record: u64,
    pub what: String,
}

/// The controller's cycle core, driven by recorded inputs.
#[derive(Debug)]
struct Replayer {
    core: CycleCore,
    /// The configuration as the recorded changes left it (each change is prepared against it).
    config: Config,
}

/// What the replay computes for one cycle: the core's record of it.
type Computed = CycleRecord;

impl Replayer {
    fn new(config: &Config) -> anyhow::Result<Self> {
        let law = SampledController::new(config).map_err(|e| UsageError(format!("control design: {e}")))?;
        let schedule = Schedule::of(config).map_err(|e| UsageError(format!("schedule: {e}")))?;
        Ok(Replayer { core: CycleCore::new(law, ShellLive::of(config), schedule), config: config.clone() })
    }

    /// The recorded cycle `r` through the core, with the inputs the record holds: the state (its kind says
    /// whether it was stamped after the poll or flagged DIVERGED), and the watchdog's two other inputs. A
    /// command the controller published is taken as sent (a failed publish is not in the record).
    fn step(&mut self, r: &CycleRecord, live: Option<&LiveParams>) -> Computed {
        let kind = r.input & input::KIND_MASK;
        let newest = (kind != input::NONE).then(|| {
            let flags = if kind == input::DIVERGED_STATE { state_flags::DIVERGED } else { 0 };
            StateSample { flags, ..StateSample::new(r.seq, r.seq, &Measurement::from_fields(&r.measurement)) }
        });
        let inputs = Inputs {
            newest,
            on_time: r.input & input::OWNER_LATE == 0,
            peer_dead: r.input & input::PEER_DEAD != 0,
            stamped_after_poll: kind == input::FUTURE_STATE,
            ..Inputs::default()
        };
        let change = live.map(|block| LiveChange { change_id: r.change_id, block });
        let decided = self.core.decide(inputs, change, &mut || None);
        let sent = decided.to_send().map(|_| Some(0));
        self.core.finish(decided, sent, |_, _, _| {}).input
    }
}

fn bits2(v: [f64; 2]) -> [u64; 2] {
    v.map(f64::to_bits)
}

fn compare(r: &CycleRecord, c: &Computed) -> Vec<FieldDiff> {
    let mut out = Vec::new();
    let mut diff = |field, recorded: String, replayed: String| out.push(FieldDiff { field, recorded, replayed });
    if r.schedule_set != c.schedule_set {
        let name = |s: u32| if s == 0 { "none".to_string() } else { format!("set {}", s - 1) };
        diff("schedule change", name(r.schedule_set), name(c.schedule_set));
    }
    if r.verdict != c.verdict {
        diff("verdict", verdict::name(r.verdict).into(), verdict::name(c.verdict).into());
    }
    if r.alpha_hat_start.to_bits() != c.alpha_hat_start.to_bits() {
        diff("alpha_hat (start)", format!("{:e}", r.alpha_hat_start), format!("{:e}", c.alpha_hat_start));
    }
    if bits2(r.u_v) != bits2(c.u_v) {
        for (i, name) in ["u_m", "u_c"].into_iter().enumerate() {
            if r.u_v[i].to_bits() != c.u_v[i].to_bits() {
                diff(name, format!("{:e}", r.u_v[i]), format!("{:e}", c.u_v[i]));
            }
        }
    }
    if r.alpha_hat_end.to_bits() != c.alpha_hat_end.to_bits() {
        diff("alpha_hat (end)", format!("{:e}", r.alpha_hat_end), format!("{:e}", c.alpha_hat_end));
    }
    if r.flags & COMPARED_FLAGS != c.flags & COMPARED_FLAGS {
        diff("flags", format!("{:#x}", r.flags & COMPARED_FLAGS), format!("{:#x}", c.flags & COMPARED_FLAGS));
    }
    out
}

/// Replays `inputs` through the law of `config` (pure: no files).
pub fn replay(config: &Config, inputs: &inputs::Inputs) -> anyhow::Result<Result<Verdict, Damaged>> {
    let mut rp = Replayer::new(config)?;
    for (i, r) in inputs.cycles.iter().enumerate() {
        let record = inputs.cycle_record_index[i];
        let live = if r.change_id == 0 {
            None
        } else {
            let Some(ch) = inputs.changes.iter().find(|c| c.change_id == r.change_id) else {
                return Ok(Err(Damaged {
                    cycle: r.cycle,
                    record,
                    what: format!("names change {} which is not recorded", r.change_id),
                }));
            };
            let prepared = changes_from_text(&ch.text).and_then(|set| prepare(config, &rp.config, &set));
            match prepared {
                Ok((after, block)) => {
                    rp.config = after;
                    Some(block)
                }
                Err(e) => {
                    return Ok(Err(Damaged {
                        cycle: r.cycle,
                        record,
                        what: format!("change {} ({}) does not apply: {e}", ch.change_id, ch.text.trim()),
                    }));
                }
            }
        };
        let computed = rp.step(r, live.as_ref());
        let fields = compare(r, &computed);
        if !fields.is_empty() {
            return Ok(Ok(Verdict::Differs(Difference { cycle: r.cycle, record, t_s: r.measurement[0], fields })));
        }
    }
    Ok(Ok(Verdict::Identical { cycles: inputs.cycles.len() as u64 }))
}

/// The dotted keys whose values differ between the recorded configuration text and `config`.
fn config_differences(recorded: &str, config: &Config) -> Vec<String> {
    fn flatten(prefix: &str, v: &toml::Value, out: &mut std::collections::BTreeMap<String, String>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                    flatten(&key, v, out);
                }
            }
            toml::Value::Array(a) if a.iter().any(|v| v.is_table()) => {
                for (i, v) in a.iter().enumerate() {
                    flatten(&format!("{prefix}[{i}]"), v, out);
                }
            }
            other => {
                out.insert(prefix.to_string(), other.to_string());
            }
        }
    }
    let now_text = config.to_toml_string();
    if recorded == now_text {
        return Vec::new();
    }
    let (Ok(a), Ok(b)) = (recorded.parse::<toml::Table>(), now_text.parse::<toml::Table>()) else {
        return vec!["(the recorded configuration is not readable TOML)".into()];
    };
    let (mut fa, mut fb) = (Default::default(), Default::default());
    flatten("", &toml::Value::Table(a), &mut fa);
    flatten("", &toml::Value::Table(b), &mut fb);
    let keys: std::collections::BTreeSet<&String> = fa.keys().chain(fb.keys()).collect();
    let none = "(absent)".to_string();
    // Where a run lived (its service names, iceoryx2 and output directories) is not what it computed:
    // `turret run` gives each launch a unique service prefix.
    let placement = ["rt.service_prefix", "rt.ipc_root_dir", "run.out_dir"];
    keys.into_iter()
        .filter(|k| !placement.contains(&k.as_str()))
        .filter(|k| fa.get(*k) != fb.get(*k))
        .map(|k| format!("`{k}` recorded {}, now {}", fa.get(k).unwrap_or(&none), fb.get(k).unwrap_or(&none)))
        .collect()
}

/// The run's input record, `inputs.bin` or its segments as one. Replay recomputes every cycle from cycle 0 (the
/// law's state is not checkpointed), so a record whose oldest segments were deleted is refused, naming the
/// cycles missing.
fn read_record(dir: &std::path::Path) -> anyhow::Result<(inputs::Inputs, Vec<InputsSpan>)> {
    let inputs_path = dir.join("inputs.bin");
    match read_run_inputs(&inputs_path) {
        Ok(found) => Ok(found),
        Err(RunInputsError::NotFound) => {
            anyhow::bail!("cannot read {}: no such file, nor segments inputs-NNNNNN.bin", inputs_path.display())
        }
        Err(RunInputsError::Damaged { file, error }) => anyhow::bail!("{}: {error}", dir.join(file).display()),
        Err(e @ RunInputsError::Missing { oldest: true, .. }) => {
            let keep = std::fs::read_to_string(dir.join("config.toml"))
                .ok()
                .and_then(|t| Config::from_toml_str(&t).ok())
                .map_or(String::new(), |c| format!(" = {}", c.run.trace_keep_segments));
            anyhow::bail!(
                "{}: {e}; replay recomputes every cycle from cycle 0 (the law's state is not checkpointed), so it \
                 cannot replay this record (run.trace_keep_segments{keep} keeps the newest only; 0 keeps all)",
                dir.display()
            )
        }
        Err(e) => anyhow::bail!("{}: {e}", dir.display()),
    }
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let dir = &args.run;
    if !dir.is_dir() {
        return Err(UsageError(format!("{}: no such run directory", dir.display())).into());
    }
    let config_path = dir.join("config.toml");
    let (inputs, spans) = read_record(dir)?;
    // The file a cycle's record is in (inputs.bin, or its segment).
    let file_of = |cycle: u64| {
        let span = spans.iter().rev().find(|s| s.first_cycle <= cycle).unwrap_or(&spans[0]);
        dir.join(&span.name)
    };
    let inputs_path = file_of(0);
    // `turret run` writes config.toml; a controller started on its own (beside a driver, say) only records
    // its configuration in inputs.bin, which is then the one to replay with.
    let (text, config_path) = match std::fs::read_to_string(&config_path) {
        Ok(text) => (text, config_path),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && inputs.config.is_some() => {
            println!("{} is missing: replaying with the configuration recorded in inputs.bin", config_path.display());
            (inputs.config.clone().unwrap_or_default(), inputs_path.clone())
        }
        Err(e) => return Err(anyhow::anyhow!("cannot read {}: {e}", config_path.display())),
    };
    let config = Config::from_toml_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", config_path.display()))?;
    if inputs.header.period_ns != config.rt.period_ns {
        anyhow::bail!(
            "{}: recorded with period {} ns, {} says rt.period_ns = {}",
            inputs_path.display(),
            inputs.header.period_ns,
            config_path.display(),
            config.rt.period_ns
        );
    }
    // The recorded configuration names what an edited config.toml changed; the replay still runs on
    // config.toml, as asked, and names the first cycle the edit changes.
    let edited = match &inputs.config {
        Some(recorded) => config_differences(recorded, &config),
        None => Vec::new(),
    };
    for d in &edited {
        println!("config.toml differs from the recorded configuration: {d}");
    }
    let verdict = replay(&config, &inputs)?;
    if !edited.is_empty()
        && let Ok(Verdict::Identical { cycles }) = verdict
    {
        anyhow::bail!(
            "{} is not the configuration that was run ({}), although all {cycles} cycles replay identically",
            config_path.display(),
            edited.join("; ")
        );
    }
    match verdict {
        Err(d) => anyhow::bail!("{}: record {}: {}", file_of(d.cycle).display(), d.record, d.what),
        Ok(Verdict::Identical { cycles }) => {
            println!("replayed {cycles} cycles: identical");
            Ok(())
        }
        Ok(Verdict::Differs(d)) => {
            println!(
                "replay differs at cycle {} (t = {} s, {} record {}):",
                d.cycle,
                d.t_s,
                file_of(d.cycle).display(),
                d.record
            );
            for f in &d.fields {
                println!("  {:<18} recorded {}, replayed {}", f.field, f.recorded, f.replayed);
            }
            anyhow::bail!(
                "replay of {} differs from the record at cycle {} ({})",
                dir.display(),
                d.cycle,
                d.fields.iter().map(|f| f.field).collect::<Vec<_>>().join(", ")
            )
        }
    }
}
