//! The controller's live-change service `<prefix>/live` (request-response): `turret set` sends a change set
//! as text, the controller answers with the cycle at which it took effect, or why it was refused.
//!
//! The payloads are fixed-size and pointer-free like the samples; the text is UTF-8, one `key=value` per
//! line. The service has one server (the controller) and a few clients; as with the sample services, the
//! side that opens it checks that what it opened is exactly this contract's, so a service that another
//! process created first with other limits or payloads is refused, naming the setting.

use crate::{IpcError, Svc, foreign};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response::PortFactory as ReqResFactory;
use iceoryx2::service::static_config::request_response::StaticConfig as ReqResConfig;

/// Bytes of change text a request (and a refusal's reason) can carry.
pub const LIVE_TEXT_BYTES: usize = 2048;

/// One server (the controller); `turret set` clients, a few at once.
pub const LIVE_MAX_SERVERS: usize = 1;
/// Clients at once (each `turret set` is one, for the duration of its request).
pub const LIVE_MAX_CLIENTS: usize = 4;
/// The controller's node plus the clients'.
pub const LIVE_MAX_NODES: usize = 1 + LIVE_MAX_CLIENTS;
/// One change set in flight per client: `turret set` waits for its answer.
pub const LIVE_MAX_ACTIVE_REQUESTS: usize = 1;

/// `<prefix>/live`.
pub fn live_service_name(prefix: &str) -> String {
    format!("{prefix}/live")
}

/// A change set: `len` bytes of UTF-8 text in `text`, one `key=value` per line, and who sends it.
///
/// iceoryx2 does not authenticate a client, so `pid` and `uid` are the sender's own claim (`turret set`
/// fills them from its process); the controller checks them against /proc before it acts on them
/// (docs/authorization.md).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("turret::LiveRequest.v2")]
#[repr(C)]
pub struct LiveRequest {
    /// Bytes of `text` in use.
    pub len: u32,
    /// The sender's process id, as it claims.
    pub pid: u32,
    /// The sender's effective uid, as it claims.
    pub uid: u32,
    /// Zero.
    pub reserved: u32,
    /// The change set, UTF-8.
    pub text: [u8; LIVE_TEXT_BYTES],
}

/// What became of a change set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum LiveStatus {
    /// Applied at the boundary before cycle `cycle`; `text` holds the change set as recorded (values resolved).
    Applied = 0,
    /// Refused; nothing changed; `text` says which key and why.
    Refused = 1,
    /// Accepted but the run ended before the RT thread took it; nothing changed.
    NotApplied = 2,
}

/// The controller's answer.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("turret::LiveAnswer.v1")]
#[repr(C)]
pub struct LiveAnswer {
    /// A [`LiveStatus`] as u32.
    pub status: u32,
    /// Id of the change set in the run's record (inputs.bin, events), 0 when refused.
    pub change_id: u32,
    /// The first cycle that ran with the change.
    pub cycle: u64,
    /// Model time of that cycle, s (cycle * T).
    pub t_s: f64,
    /// Bytes of `text` in use.
    pub len: u32,
    /// Zero.
    pub reserved: u32,
    /// UTF-8: the recorded change set, or the refusal's reason.
    pub text: [u8; LIVE_TEXT_BYTES],
}

fn pack(text: &str) -> (u32, [u8; LIVE_TEXT_BYTES]) {
    let mut buf = [0u8; LIVE_TEXT_BYTES];
    // Cut at a character boundary so the text stays UTF-8.
    let mut n = text.len().min(LIVE_TEXT_BYTES);
    while !text.is_char_boundary(n) {
        n -= 1;
    }
    buf[..n].copy_from_slice(&text.as_bytes()[..n]);
    (n as u32, buf)
}

fn unpack(len: u32, text: &[u8; LIVE_TEXT_BYTES]) -> Result<&str, String> {
    let n = len as usize;
    if n > LIVE_TEXT_BYTES {
        return Err(format!("text length {n} > {LIVE_TEXT_BYTES}"));
    }
    std::str::from_utf8(&text[..n]).map_err(|e| format!("text is not UTF-8: {e}"))
}

impl LiveRequest {
    /// The request carrying `text`, sent by process `pid` of effective uid `uid`; None when it does not fit.
    pub fn new(text: &str, pid: u32, uid: u32) -> Option<LiveRequest> {
        if text.len() > LIVE_TEXT_BYTES {
            return None;
        }
        let (len, text) = pack(text);
        Some(LiveRequest { len, pid, uid, reserved: 0, text })
    }

    /// The change set's text, or why it is not readable.
    pub fn text(&self) -> Result<&str, String> {
        unpack(self.len, &self.text)
    }
}

impl LiveAnswer {
    /// An answer; a text longer than the payload is cut (it is a message for a person).
    pub fn new(status: LiveStatus, change_id: u32, cycle: u64, t_s: f64, text: &str) -> LiveAnswer {
        let (len, text) = pack(text);
        LiveAnswer { status: status as u32, change_id, cycle, t_s, len, reserved: 0, text }
    }

    /// The status, None for a value this version does not know.
    pub fn status(&self) -> Option<LiveStatus> {
        match self.status {
            0 => Some(LiveStatus::Applied),
            1 => Some(LiveStatus::Refused),
            2 => Some(LiveStatus::NotApplied),
            _ => None,
        }
    }

    /// The text, or why it is not readable.
    pub fn text(&self) -> Result<&str, String> {
        unpack(self.len, &self.text)
    }
}

/// Who a process is, as the kernel says in /proc/PID/status: what a request's self-reported pid and uid are
/// checked against.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcIdentity {
    /// The process.
    pub pid: u32,
    /// Parent process id (`PPid:`).
    pub ppid: u32,
    /// Real uid (`Uid:` field 1).
    pub uid_real: u32,
    /// Effective uid (`Uid:` field 2): what file permissions and the controller's check go by.
    pub uid_effective: u32,
    /// Effective gid (`Gid:` field 2).
    pub gid_effective: u32,
    /// The supplementary groups (`Groups:`).
    pub groups: Vec<u32>,
    /// The process's name (`Name:`, the kernel's 15-byte comm).
    pub name: String,
}

impl ProcIdentity {
    /// Parses the text of /proc/PID/status.
    pub fn parse(pid: u32, status: &str) -> Result<ProcIdentity, String> {
        let field = |key: &str| {
            status
                .lines()
                .find_map(|l| l.strip_prefix(key).and_then(|r| r.strip_prefix(':')))
                .map(str::trim)
                .ok_or_else(|| format!("/proc/{pid}/status has no `{key}:` line"))
        };
        let ids = |key: &str| -> Result<Vec<u32>, String> {
            field(key)?
                .split_whitespace()
                .map(|w| w.parse::<u32>().map_err(|e| format!("/proc/{pid}/status `{key}:` {w:?}: {e}")))
                .collect()
        };
        let second = |key: &str| -> Result<(u32, u32), String> {
            match ids(key)?[..] {
                [real, effective, ..] => Ok((real, effective)),
                _ => Err(format!("/proc/{pid}/status `{key}:` has fewer than two ids")),
            }
        };
        let (uid_real, uid_effective) = second("Uid")?;
        let (_, gid_effective) = second("Gid")?;
        let ppid = field("PPid")?.parse::<u32>().map_err(|e| format!("/proc/{pid}/status `PPid:`: {e}"))?;
        Ok(ProcIdentity {
            pid,
            ppid,
            uid_real,
            uid_effective,
            gid_effective,
            groups: ids("Groups")?,
            name: field("Name")?.to_string(),
        })
    }

    /// Reads /proc/PID/status: an error when there is no such process (or it cannot be read).
    pub fn of(pid: u32) -> Result<ProcIdentity, String> {
        if pid == 0 {
            return Err("pid 0 is no process".into());
        }
        let path = format!("/proc/{pid}/status");
        let text = std::fs::read_to_string(&path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => format!("no process {pid} exists"),
            _ => format!("cannot read {path}: {e}"),
        })?;
        Self::parse(pid, &text)
    }

    /// This process.
    pub fn current() -> Result<ProcIdentity, String> {
        let text = std::fs::read_to_string("/proc/self/status").map_err(|e| format!("/proc/self/status: {e}"))?;
        Self::parse(std::process::id(), &text)
    }
}

/// The live service's factory.
pub type LiveService = ReqResFactory<Svc, LiveRequest, (), LiveAnswer, ()>;

fn live_attributes() -> [(&'static str, String); 3] {
    [
        ("turret.contract_version", crate::CONTRACT_VERSION.to_string()),
        ("turret.request", "turret::LiveRequest.v2".to_string()),
        ("turret.response", "turret::LiveAnswer.v1".to_string()),
    ]
}

/// Compares the live service's static configuration with the contract, naming the first setting that differs.
pub fn verify_live(service: &str, found: &ReqResConfig) -> Result<(), IpcError> {
    let checks: [(&str, usize, usize); 4] = [
        ("max_servers", LIVE_MAX_SERVERS, found.max_servers()),
        ("max_clients", LIVE_MAX_CLIENTS, found.max_clients()),
        ("max_nodes", LIVE_MAX_NODES, found.max_nodes()),
        ("max_active_requests_per_client", LIVE_MAX_ACTIVE_REQUESTS, found.max_active_requests_per_client()),
    ];
    for (setting, want, got) in checks {
        if want != got {
            return Err(foreign(service, &format!("QoS {setting}"), want, got));
        }
    }
    for (what, details, want) in [
        ("request", found.request_message_type_details(), ("turret::LiveRequest.v2", size_of::<LiveRequest>())),
        ("response", found.response_message_type_details(), ("turret::LiveAnswer.v1", size_of::<LiveAnswer>())),
    ] {
        let p = &details.payload;
        let name = p.type_name().to_string();
        if name != want.0 || p.size() != want.1 {
            return Err(foreign(
                service,
                &format!("{what} payload type"),
                format!("{} (size {})", want.0, want.1),
                format!("{name} (size {})", p.size()),
            ));
        }
    }
    Ok(())
}

/// Opens `<prefix>/live`: the controller creates it (`create = true`, opening an existing one only if it is
/// exactly the contract's), `turret set` only opens it (a missing service means no such run).
pub fn open_live_service(node: &Node<Svc>, name: &str, create: bool) -> Result<LiveService, IpcError> {
    let (service_name, verifier) = crate::name_and_verifier(name, &live_attributes())?;
    let bad = |e: String| IpcError::Service { service: name.to_string(), reason: e };
    let builder = node
        .service_builder(&service_name)
        .request_response::<LiveRequest, LiveAnswer>()
        .max_servers(LIVE_MAX_SERVERS)
        .max_clients(LIVE_MAX_CLIENTS)
        .max_nodes(LIVE_MAX_NODES)
        .max_active_requests_per_client(LIVE_MAX_ACTIVE_REQUESTS);
    let opened = if create {
        builder.open_or_create_with_attributes(&verifier).map_err(|e| format!("{e:?}"))
    } else {
        builder.open_with_attributes(&verifier).map_err(|e| format!("{e:?}"))
    };
    let service = opened.map_err(bad)?;
    verify_live(name, service.static_config())?;
    Ok(service)
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::service::attribute::{AttributeKey, AttributeValue};

    #[test]
    fn texts_round_trip_and_too_long_is_refused() {
        let r = LiveRequest::new("controller.gamma=50\nscenario.reference1.value_rad=2.0", 7, 8).unwrap();
        assert_eq!(r.text().unwrap(), "controller.gamma=50\nscenario.reference1.value_rad=2.0");
        assert_eq!((r.pid, r.uid), (7, 8));
        assert!(LiveRequest::new(&"x".repeat(LIVE_TEXT_BYTES + 1), 7, 8).is_none());
        let a = LiveAnswer::new(LiveStatus::Refused, 0, 0, 0.0, &"é".repeat(LIVE_TEXT_BYTES));
        assert!(a.text().unwrap().len() <= LIVE_TEXT_BYTES, "cut at a character boundary");
        assert_eq!(a.status(), Some(LiveStatus::Refused));
        let mut bad = a;
        bad.len = LIVE_TEXT_BYTES as u32 + 1;
        assert!(bad.text().is_err());
    }

    #[test]
    fn proc_status_is_parsed_and_this_process_is_found() {
        let text = "Name:\tturret\nUmask:\t0022\nState:\tS\nPPid:\t41\nUid:\t1000\t1001\t1000\t1000\n\
                    Gid:\t100\t101\t100\t100\nGroups:\t27 100 \n";
        let id = ProcIdentity::parse(42, text).unwrap();
        assert_eq!((id.pid, id.ppid, id.uid_real, id.uid_effective, id.gid_effective), (42, 41, 1000, 1001, 101));
        assert_eq!((id.groups, id.name.as_str()), (vec![27, 100], "turret"));
        assert!(ProcIdentity::parse(42, "Name:\tx\nPPid:\t1\n").unwrap_err().contains("Uid"));
        let me = ProcIdentity::of(std::process::id()).unwrap();
        assert_eq!(me, ProcIdentity::current().unwrap());
        assert!(ProcIdentity::of(0).is_err());
        assert!(ProcIdentity::of(u32::MAX).unwrap_err().contains("no process"));
    }

    #[test]
    fn a_foreign_live_service_is_refused_naming_the_setting() {
        let node = crate::create_node("live-test").unwrap();
        let name = format!("turret-test-live-{}/live", std::process::id());
        let sn = ServiceName::new(&name).unwrap();
        let mut spec = AttributeSpecifier::new();
        for (k, v) in live_attributes() {
            spec = spec
                .define(&AttributeKey::try_from(k).unwrap(), &AttributeValue::try_from(v.as_str()).unwrap())
                .unwrap();
        }
        // Same payloads and attributes, but two servers allowed: the one-server rule would be gone.
        let _foreign = node
            .service_builder(&sn)
            .request_response::<LiveRequest, LiveAnswer>()
            .max_servers(2)
            .max_clients(LIVE_MAX_CLIENTS)
            .max_nodes(LIVE_MAX_NODES)
            .max_active_requests_per_client(LIVE_MAX_ACTIVE_REQUESTS)
            .create_with_attributes(&spec)
            .unwrap();
        let e = open_live_service(&node, &name, true).unwrap_err();
        assert!(e.to_string().contains("QoS max_servers"), "{e}");
        let missing = format!("turret-test-live-none-{}/live", std::process::id());
        assert!(open_live_service(&node, &missing, false).is_err(), "open only: a missing service is an error");
    }
}
