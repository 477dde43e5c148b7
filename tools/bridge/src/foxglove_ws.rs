//! `turret bridge --foxglove [ADDR:PORT]`: the live run on a Foxglove WebSocket server (the protocol the
//! Foxglove app's *Foxglove WebSocket* connection speaks), from the official Foxglove SDK (crate `foxglove`,
//! feature `websocket` only).
//!
//! The channels are those of the MCAP recording: the same topics, schema names and JSON Schemas
//! (`turret_telemetry::channels::schema`), JSON messages, log times on the run's grid k T. So a live session and
//! an exported run look the same in the app, and one layout opens both. Events are also sent as `foxglove.Log`
//! on `/log` for the app's *Log* panel.
//!
//! With `--foxglove-set`, the app's parameters are the run's live keys: a change typed in the *Parameters*
//! panel runs `turret set --run DIR KEY=VALUE` (the same program, so exactly its validation and the
//! controller's), and the answer (applied or refused, with the reason) is shown as a status message and a log
//! line. Without the flag the server advertises no parameter capability and nothing from the network reaches
//! the run.

use crate::UsageError;
use foxglove::websocket::{
    AnyClient, Capability, GetParametersResponder, Parameter, ParameterHandler, ParameterValue, SetParametersResponder,
    Status,
};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, mpsc};
use turret_config::live::LIVE_KEYS;
use turret_telemetry::FaultKind;
use turret_telemetry::channels::{CHANNELS, EventMsg, LOG_TOPIC, LogMsg, grid_log_time_ns, schema};

/// The Foxglove app's default WebSocket address.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Messages queued per client before the oldest are dropped: at the default 100 Hz on three per-cycle
/// topics, about 10 s. A client that stalls loses its oldest samples; the bridge never waits for it.
const BACKLOG: usize = 3000;

/// What the parameter handler tells the bridge's loop (which holds the server handle) to publish.
enum Notice {
    Status(Status),
    Values(Vec<Parameter>),
    Event(EventMsg),
}

/// The server and its channels.
pub struct FoxgloveOut {
    /// Owned here for the server's life: the server and the channels hold only weak references to their
    /// context, and a client whose context has gone is never added as a sink, so it is advertised nothing.
    _ctx: Arc<Context>,
    server: Option<WebSocketServerHandle>,
    /// One per entry of `CHANNELS`.
    channels: Vec<Arc<RawChannel>>,
    log: Arc<RawChannel>,
    period_ns: u64,
    notices: mpsc::Receiver<Notice>,
    /// The newest log time sent, for the app's clock (the Time capability).
    newest_ns: u64,
    pub addr: String,
}

/// `ADDR:PORT` of `--foxglove`.
pub fn parse_addr(text: &str) -> Result<SocketAddr, UsageError> {
    text.parse().map_err(|e| {
        UsageError(format!("--foxglove {text}: expected ADDR:PORT, e.g. {DEFAULT_ADDR} or 0.0.0.0:8765 ({e})"))
    })
}

impl FoxgloveOut {
    /// Starts the server on `addr`. `set_run` (with `--foxglove-set`): the run directory whose live keys the
    /// app may change, and its configuration as TOML (the parameters' starting values).
    pub fn start(addr: SocketAddr, period_ns: u64, set_run: Option<(PathBuf, toml::Table)>) -> anyhow::Result<Self> {
        let ctx = Context::new();
        let json_channel = |topic: &str, (name, schema_text): (&str, String)| {
            ChannelBuilder::new(topic)
                .context(&ctx)
                .message_encoding("json")
                .schema(Schema::new(name, "jsonschema", schema_text.into_bytes()))
                .build_raw()
                .map_err(|e| anyhow::anyhow!("cannot declare the Foxglove channel {topic}: {e}"))
        };
        let mut channels = Vec::with_capacity(CHANNELS.len());
        for c in CHANNELS {
            channels.push(json_channel(&format!("/{c}"), schema(c).expect("every channel has a schema"))?);
        }
        let log = json_channel(LOG_TOPIC, LogMsg::schema())?;
        let (tx, notices) = mpsc::channel();
        let mut server = WebSocketServer::new()
            .name("turret bridge")
            .bind(addr.ip().to_string(), addr.port())
            .context(&ctx)
            .message_backlog_size(BACKLOG)
            .capabilities([Capability::Time]);
        if let Some((run_dir, table)) = set_run {
            server = server.parameter_handler(Arc::new(LiveKeys { run_dir, table: Arc::new(Mutex::new(table)), tx }));
        }
        let handle = server
            .start_blocking()
            .map_err(|e| anyhow::anyhow!("cannot start the Foxglove WebSocket server on {addr}: {e}"))?;
        let addr = format!("ws://{}:{}", addr.ip(), handle.port());
        Ok(Self { _ctx: ctx, server: Some(handle), channels, log, period_ns, notices, newest_ns: 0, addr })
    }

    /// Message `msg` (JSON) on channel `channel` (an entry of `CHANNELS`) about model time `t_s`.
    pub fn put<T: serde::Serialize>(&mut self, channel: &str, t_s: f64, msg: &T) -> anyhow::Result<()> {
        let i = CHANNELS.iter().position(|c| *c == channel).expect("a channel of CHANNELS");
        let log_ns = grid_log_time_ns(t_s, self.period_ns);
        let ch = &self.channels[i];
        // Serialising costs something only while a client is subscribed.
        if ch.has_sinks() {
            ch.log_with_meta(&serde_json::to_vec(msg)?, PartialMetadata::with_log_time(log_ns));
        }
        self.newest_ns = self.newest_ns.max(log_ns);
        Ok(())
    }

    /// Event `e` on `/events` and, as a `foxglove.Log`, on `/log`.
    pub fn event(&mut self, e: &EventMsg) -> anyhow::Result<()> {
        self.put("events", e.t_s, e)?;
        let log_ns = grid_log_time_ns(e.t_s, self.period_ns);
        if self.log.has_sinks() {
            self.log.log_with_meta(
                &serde_json::to_vec(&LogMsg::of_event(e, log_ns))?,
                PartialMetadata::with_log_time(log_ns),
            );
        }
        Ok(())
    }

    /// Once per poll: the app's clock, and what the parameter handler has to say.
    pub fn tick(&mut self) -> anyhow::Result<()> {
        let Some(server) = &self.server else { return Ok(()) };
        server.broadcast_time(self.newest_ns);
        let notices: Vec<Notice> = self.notices.try_iter().collect();
        for n in notices {
            match n {
                Notice::Status(s) => self.server.as_ref().expect("running").publish_status(s),
                Notice::Values(v) => self.server.as_ref().expect("running").publish_parameter_values(v),
                Notice::Event(mut e) => {
                    // On the time line where the run is now.
                    e.t_s = e.t_s.max(self.newest_ns as f64 * 1e-9);
                    self.event(&e)?;
                }
            }
        }
        Ok(())
    }

    /// Stops the server (its clients see the connection close).
    pub fn stop(&mut self) {
        if let Some(s) = self.server.take() {
            s.stop().wait_blocking();
        }
    }
}

impl Drop for FoxgloveOut {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The run's live keys as Foxglove parameters; a set runs `turret set`.
struct LiveKeys {
    run_dir: PathBuf,
    /// The run's configuration with the changes applied through this bridge.
    table: Arc<Mutex<toml::Table>>,
    tx: mpsc::Sender<Notice>,
}

/// The value at dotted `key` of `table`.
fn lookup<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    let mut parts = key.split('.');
    let mut cur = table.get(parts.next()?)?;
    for p in parts {
        cur = cur.as_table()?.get(p)?;
    }
    Some(cur)
}

fn set_at(table: &mut toml::Table, key: &str, value: toml::Value) {
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur = table;
    for p in &parts[..parts.len() - 1] {
        let entry = cur.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let Some(t) = entry.as_table_mut() else { return };
        cur = t;
    }
    cur.insert(parts[parts.len() - 1].to_string(), value);
}

/// A configuration value as a parameter: numbers and booleans as such, a reference (a table) as its inline
/// TOML text, which is what the app lets one edit and `turret set` reads back.
fn to_parameter(key: &str, v: &toml::Value) -> Parameter {
    match v {
        toml::Value::Float(f) => Parameter::float64(key, *f),
        toml::Value::Integer(i) => Parameter::integer(key, *i),
        toml::Value::Boolean(b) => Parameter::bool(key, *b),
        toml::Value::String(s) => Parameter::string(key, s.clone()),
        other => Parameter::string(key, other.to_string()),
    }
}

/// The `KEY=VALUE` argument of `turret set` for a parameter the app sent. A whole number sent for a key whose
/// value is a float is written as a float (the app sends 400 for 400.0).
fn to_change_arg(p: &Parameter, current: Option<&toml::Value>) -> Result<String, String> {
    let value = match &p.value {
        None => return Err(format!("{}: no value (a live key cannot be unset)", p.name)),
        Some(ParameterValue::Float64(f)) => format!("{f:?}"),
        Some(ParameterValue::Integer(i)) if matches!(current, Some(toml::Value::Float(_))) => format!("{i}.0"),
        Some(ParameterValue::Integer(i)) => i.to_string(),
        Some(ParameterValue::Bool(b)) => b.to_string(),
        Some(ParameterValue::String(s)) => s.trim().to_string(),
        Some(_) => return Err(format!("{}: arrays and maps are not live values", p.name)),
    };
    Ok(format!("{}={value}", p.name))
}

/// `turret` next to this binary (`turret bridge` runs `turret-bridge` from its own directory).
fn turret_exe() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|d| d.join("turret")))
        .unwrap_or_else(|| PathBuf::from("turret"))
}

/// Runs `turret set --run DIR ARGS...`: (applied, what it said).
fn turret_set(run_dir: &Path, args: &[String]) -> (bool, String) {
    match std::process::Command::new(turret_exe()).arg("set").arg("--run").arg(run_dir).args(args).output() {
        Ok(out) => {
            let said = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
            // `turret` prefixes its errors with "turret: error: "; the status names the command already.
            let said = said.trim().replace("turret: error: ", "");
            (out.status.success(), said)
        }
        Err(e) => (false, format!("cannot run {}: {e}", turret_exe().display())),
    }
}

impl ParameterHandler for LiveKeys {
    fn get(&self, _client: AnyClient, names: Vec<String>, _id: Option<String>, responder: GetParametersResponder) {
        let table = self.table.lock().unwrap_or_else(|p| p.into_inner());
        let wanted: Vec<&str> =
            if names.is_empty() { LIVE_KEYS.to_vec() } else { names.iter().map(|s| s.as_str()).collect() };
        let params = wanted.iter().filter_map(|k| Some(to_parameter(k, lookup(&table, k)?))).collect();
        responder.respond(params);
    }

    fn set(
        &self,
        _client: AnyClient,
        parameters: Vec<Parameter>,
        _id: Option<String>,
        responder: SetParametersResponder,
    ) {
        let (run_dir, table, tx) = (self.run_dir.clone(), self.table.clone(), self.tx.clone());
        // `turret set` waits for the controller's answer (up to its timeout): off the server's runtime.
        std::thread::spawn(move || {
            let current: Vec<Option<toml::Value>> = {
                let t = table.lock().unwrap_or_else(|p| p.into_inner());
                parameters.iter().map(|p| lookup(&t, &p.name).cloned()).collect()
            };
            let args: Result<Vec<String>, String> =
                parameters.iter().zip(&current).map(|(p, c)| to_change_arg(p, c.as_ref())).collect();
            let (applied, said) = match &args {
                Ok(args) => turret_set(&run_dir, args),
                Err(e) => (false, format!("refused by the bridge: {e}")),
            };
            let names = parameters.iter().map(|p| p.name.as_str()).collect::<Vec<_>>().join(", ");
            let values: Vec<Parameter> = {
                let mut t = table.lock().unwrap_or_else(|p| p.into_inner());
                if applied {
                    for a in args.iter().flatten() {
                        if let Ok(c) = turret_config::Change::parse(a) {
                            set_at(&mut t, &c.key, c.value);
                        }
                    }
                }
                // What the run has now: the new values, or after a refusal the old ones (the app shows them).
                parameters.iter().filter_map(|p| Some(to_parameter(&p.name, lookup(&t, &p.name)?))).collect()
            };
            let one_line = said.replace('\n', " ");
            let (status, kind) = if applied {
                (Status::info(format!("turret set {names}: {one_line}")), FaultKind::Change)
            } else {
                (Status::error(format!("turret set {names}: {one_line}")), FaultKind::Refused)
            };
            let event = EventMsg { t_s: 0.0, cycle: 0, process: "bridge".into(), kind: kind.into(), detail: one_line };
            let _ = tx.send(Notice::Status(status));
            let _ = tx.send(Notice::Event(event));
            // The requester gets the values back (when it asked with an id); every parameter subscriber too.
            let _ = tx.send(Notice::Values(values.clone()));
            responder.respond(values);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_round_trip_to_turret_set_arguments() {
        let t: toml::Table = toml::from_str(
            "[controller]\ngamma = 50.0\nwatchdog_periods = 3\nsaturate = true\non_peer_loss = \"safe\"\n\
             [scenario.reference1]\nkind = \"constant\"\nvalue_rad = 1.0\n",
        )
        .unwrap();
        let g = lookup(&t, "controller.gamma");
        assert_eq!(to_parameter("controller.gamma", g.unwrap()), Parameter::float64("controller.gamma", 50.0));
        let p = Parameter::integer("controller.gamma", 400);
        assert_eq!(to_change_arg(&p, g).unwrap(), "controller.gamma=400.0");
        let w = lookup(&t, "controller.watchdog_periods");
        assert_eq!(
            to_change_arg(&Parameter::integer("controller.watchdog_periods", 5), w).unwrap(),
            "controller.watchdog_periods=5"
        );
        assert_eq!(to_change_arg(&Parameter::float64("controller.k1", 1e-5), None).unwrap(), "controller.k1=1e-5");
        let r = to_parameter("scenario.reference1", lookup(&t, "scenario.reference1").unwrap());
        let Some(ParameterValue::String(text)) = &r.value else { panic!("{r:?}") };
        let c = turret_config::Change::parse(&format!("scenario.reference1={text}")).unwrap();
        assert_eq!(&c.value, lookup(&t, "scenario.reference1").unwrap());
        assert!(to_change_arg(&Parameter::empty("controller.k1"), None).is_err());
        let mut t2 = t.clone();
        set_at(&mut t2, "controller.gamma", toml::Value::Float(7.0));
        assert_eq!(lookup(&t2, "controller.gamma"), Some(&toml::Value::Float(7.0)));
        assert!(parse_addr("127.0.0.1:8765").is_ok());
        assert!(parse_addr("localhost").unwrap_err().0.contains("ADDR:PORT"));
    }
}
