//! Who may change the running controller (docs/authorization.md). iceoryx2 does not authenticate a client,
//! so a request names its sender (pid, effective uid) itself; the live thread (never the RT thread) checks
//! that claim against /proc/PID/status and lets through the controller's own user, root, and the members of
//! `rt.operator_group` when one is configured.

use ipc_types::live::ProcIdentity;
use turret_telemetry::inputs::{RequestOutcome, RequestRecord};

/// The rule: which uids and which group may change this run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Policy {
    /// The controller's effective uid.
    pub owner_uid: u32,
    /// `rt.operator_group` resolved: its name as configured and its gid.
    pub operators: Option<(String, u32)>,
}

impl Policy {
    /// The policy of this process with `rt.operator_group` = `group` (empty: none), the group looked up in
    /// `etc_group` (the text of /etc/group; a numeric gid needs no entry).
    pub fn new(owner_uid: u32, group: &str, etc_group: &str) -> Result<Policy, String> {
        if group.is_empty() {
            return Ok(Policy { owner_uid, operators: None });
        }
        let gid = match group.parse::<u32>() {
            Ok(gid) => gid,
            Err(_) => etc_group
                .lines()
                .find_map(|l| {
                    let mut f = l.split(':');
                    (f.next() == Some(group)).then(|| f.nth(1).and_then(|g| g.trim().parse::<u32>().ok()))?
                })
                .ok_or_else(|| {
                    format!(
                        "rt.operator_group {group:?}: no such group in /etc/group (create it, or give a numeric \
                         gid; groups of NSS services such as LDAP are not looked up)"
                    )
                })?,
        };
        Ok(Policy { owner_uid, operators: Some((group.to_string(), gid)) })
    }

    /// This process's policy for `rt.operator_group` = `group`.
    pub fn of_this_process(group: &str) -> Result<Policy, String> {
        let me = ProcIdentity::current().map_err(|e| format!("cannot tell the controller's own uid: {e}"))?;
        let etc = if group.is_empty() || group.parse::<u32>().is_ok() {
            String::new()
        } else {
            std::fs::read_to_string("/etc/group")
                .map_err(|e| format!("rt.operator_group {group:?}: /etc/group: {e}"))?
        };
        Self::new(me.uid_effective, group, &etc)
    }
}

/// A request's sender: what it claimed and what /proc said.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Requester {
    pub pid: u32,
    pub uid: u32,
    /// /proc/PID/status when it could be read, else why not.
    pub os: Result<ProcIdentity, String>,
}

impl Requester {
    /// Looks the claim up in /proc.
    pub fn check(pid: u32, uid: u32) -> Requester {
        Requester { pid, uid, os: ProcIdentity::of(pid) }
    }

    /// One line for the run's events: the claim and what the OS said of it.
    pub fn describe(&self) -> String {
        match &self.os {
            Ok(p) if p.uid_effective == self.uid => {
                format!("pid {} uid {} ({}, parent pid {}; uid checked in /proc)", self.pid, self.uid, p.name, p.ppid)
            }
            Ok(p) => {
                format!("pid {} claiming uid {} (/proc/{} says uid {})", self.pid, self.uid, self.pid, p.uid_effective)
            }
            Err(e) => format!("pid {} claiming uid {} (not checked: {e})", self.pid, self.uid),
        }
    }

    /// The inputs.bin record of this request.
    pub fn record(&self, outcome: RequestOutcome, cycle: u64, change_id: u32, reason: &str) -> RequestRecord {
        let os = self.os.as_ref().ok();
        RequestRecord {
            outcome,
            cycle,
            change_id,
            pid: self.pid,
            uid: self.uid,
            os_uid: os.map(|p| p.uid_effective),
            os_ppid: os.map(|p| p.ppid),
            reason: reason.to_string(),
        }
    }
}

/// Whether `who` may change the run under `policy`: Err names why not.
pub fn authorize(policy: &Policy, who: &Requester) -> Result<(), String> {
    let p = who.os.as_ref().map_err(|e| {
        format!("not authorized: the request's sender (pid {}, uid {}) cannot be checked: {e}", who.pid, who.uid)
    })?;
    if p.uid_effective != who.uid {
        return Err(format!(
            "not authorized: the request claims uid {} but /proc/{} says that process runs as uid {}",
            who.uid, who.pid, p.uid_effective
        ));
    }
    if who.uid == policy.owner_uid || who.uid == 0 {
        return Ok(());
    }
    match &policy.operators {
        Some((_, gid)) if p.gid_effective == *gid || p.groups.contains(gid) => Ok(()),
        Some((name, gid)) => Err(format!(
            "not authorized: uid {} is neither the controller's uid {} nor root, nor a member of the operator \
             group {name} (gid {gid}, rt.operator_group)",
            who.uid, policy.owner_uid
        )),
        None => Err(format!(
            "not authorized: uid {} is neither the controller's uid {} nor root (rt.operator_group names no group)",
            who.uid, policy.owner_uid
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn proc(uid: u32, gid: u32, groups: &[u32]) -> ProcIdentity {
        ProcIdentity {
            pid: 500,
            ppid: 1,
            uid_real: uid,
            uid_effective: uid,
            gid_effective: gid,
            groups: groups.to_vec(),
            name: "turret".into(),
        }
    }

    fn who(uid: u32, os: Result<ProcIdentity, String>) -> Requester {
        Requester { pid: 500, uid, os }
    }

    #[test]
    fn owner_and_root_pass_others_only_through_the_operator_group() {
        let etc = "root:x:0:\nusers:x:100:\nturret-ops:x:1234:alice,bob\n";
        let plain = Policy::new(1000, "", etc).unwrap();
        let ops = Policy::new(1000, "turret-ops", etc).unwrap();
        assert_eq!(ops.operators, Some(("turret-ops".into(), 1234)));
        assert_eq!(Policy::new(1000, "77", "").unwrap().operators, Some(("77".into(), 77)));
        assert!(Policy::new(1000, "nope", etc).unwrap_err().contains("no such group"));

        assert!(authorize(&plain, &who(1000, Ok(proc(1000, 1000, &[])))).is_ok());
        assert!(authorize(&plain, &who(0, Ok(proc(0, 0, &[])))).is_ok());
        let e = authorize(&plain, &who(2000, Ok(proc(2000, 2000, &[1234])))).unwrap_err();
        assert!(e.contains("uid 2000 is neither the controller's uid 1000 nor root"), "{e}");
        // With the group: a member (supplementary or primary) passes, another user does not.
        assert!(authorize(&ops, &who(2000, Ok(proc(2000, 2000, &[1234])))).is_ok());
        assert!(authorize(&ops, &who(2000, Ok(proc(2000, 1234, &[])))).is_ok());
        let e = authorize(&ops, &who(3000, Ok(proc(3000, 3000, &[100])))).unwrap_err();
        assert!(e.contains("operator group turret-ops (gid 1234"), "{e}");
    }

    #[test]
    fn a_claim_the_os_contradicts_or_cannot_check_is_refused() {
        let plain = Policy::new(1000, "", "").unwrap();
        // A foreign process claiming the owner's uid: /proc says otherwise.
        let liar = who(1000, Ok(proc(2000, 2000, &[])));
        let e = authorize(&plain, &liar).unwrap_err();
        assert!(e.contains("claims uid 1000 but /proc/500 says that process runs as uid 2000"), "{e}");
        assert!(liar.describe().contains("/proc/500 says uid 2000"), "{}", liar.describe());
        let gone = who(1000, Err("no process 500 exists".into()));
        assert!(authorize(&plain, &gone).unwrap_err().contains("cannot be checked: no process 500"));
        let r = gone.record(RequestOutcome::Refused, 9, 0, "why");
        assert_eq!((r.pid, r.uid, r.os_uid, r.os_ppid, r.cycle), (500, 1000, None, None, 9));
    }

    #[test]
    fn this_process_checks_out_against_proc() {
        let me = ProcIdentity::current().unwrap();
        let r = Requester::check(me.pid, me.uid_effective);
        assert!(authorize(&Policy::of_this_process("").unwrap(), &r).is_ok());
        assert!(r.describe().contains("uid checked in /proc"), "{}", r.describe());
        let other = Requester::check(me.pid, me.uid_effective.wrapping_add(1));
        assert!(authorize(&Policy::of_this_process("").unwrap(), &other).is_err());
    }
}
