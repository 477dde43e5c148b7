//! The kernel's preemption model, the first thing a real-time engineer checks: with `none` or `voluntary`
//! a task woken by its timer waits until the running kernel code yields (bulk I/O in a driver: milliseconds),
//! whatever its SCHED_FIFO priority; `full` and PREEMPT_RT preempt at once.

/// The model and where it was read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Preemption {
    /// `PREEMPT_RT`, `full`, `lazy`, `voluntary`, `none`, `none or voluntary` or `unknown`.
    pub model: String,
    /// Where it came from (debugfs, /sys/kernel/realtime, the boot log, `uname -v`).
    pub source: String,
}

impl Preemption {
    /// Whether this model preempts the kernel for a woken RT task at once ([`is_realtime_capable`]).
    pub fn is_realtime_capable(&self) -> bool {
        is_realtime_capable(&self.model)
    }
}

/// True for the models that preempt a running kernel path for a woken RT task at once. `lazy` defers
/// preemption for SCHED_OTHER only; an RT wake-up preempts as under `full`.
pub fn is_realtime_capable(model: &str) -> bool {
    matches!(model, "PREEMPT_RT" | "full" | "lazy")
}

/// The one warning line for a kernel that is not fully preemptible.
pub const NOT_PREEMPTIBLE_WARNING: &str = "the kernel is not fully preemptible: a woken real-time task waits \
    for the running kernel code to yield (under bulk I/O: milliseconds) whatever its priority; use a PREEMPT_RT \
    kernel or boot with preempt=full (docs/deployment.md)";

/// `none voluntary (full) lazy` -> `full` (debugfs marks the model in force with parentheses).
pub fn parse_debugfs(text: &str) -> Option<String> {
    let start = text.find('(')?;
    let end = text[start..].find(')')? + start;
    Some(text[start + 1..end].trim().to_string()).filter(|m| !m.is_empty())
}

/// `... Dynamic Preempt: voluntary` of the boot log.
pub fn parse_boot_log(text: &str) -> Option<String> {
    text.lines().rev().find_map(|l| {
        let i = l.find("Dynamic Preempt:")?;
        Some(l[i + "Dynamic Preempt:".len()..].trim().to_string()).filter(|m| !m.is_empty())
    })
}

/// From the kernel version string (`uname -v`): `PREEMPT_RT`, `PREEMPT_DYNAMIC` (chosen at boot: unknown
/// here), `PREEMPT` (full) or neither (none or voluntary, a build-time choice the string does not show).
pub fn parse_uname_version(v: &str) -> String {
    let words: Vec<&str> = v.split_whitespace().collect();
    if words.contains(&"PREEMPT_RT") {
        "PREEMPT_RT"
    } else if words.contains(&"PREEMPT_DYNAMIC") {
        "unknown"
    } else if words.contains(&"PREEMPT") {
        "full"
    } else {
        "none or voluntary"
    }
    .to_string()
}

/// The boot log's records from /dev/kmsg (root, or kernel.dmesg_restrict = 0), read without blocking.
fn boot_log() -> Option<String> {
    use nix::fcntl::{OFlag, open};
    use nix::sys::stat::Mode;
    let fd = open("/dev/kmsg", OFlag::O_RDONLY | OFlag::O_NONBLOCK | OFlag::O_CLOEXEC, Mode::empty()).ok()?;
    let mut text = String::new();
    let mut buf = [0u8; 8192];
    // One record per read; EAGAIN at the end of the buffer. Bounded in case records keep arriving.
    for _ in 0..100_000 {
        match nix::unistd::read(&fd, &mut buf) {
            Ok(n) if n > 0 => {
                let rec = String::from_utf8_lossy(&buf[..n]);
                if rec.contains("Preempt") {
                    text.push_str(&rec);
                }
            }
            Err(nix::errno::Errno::EPIPE) => continue, // overwritten records: skip on
            _ => break,
        }
    }
    Some(text)
}

/// Reads the preemption model: debugfs when mounted and readable, else /sys/kernel/realtime, else the boot
/// log, else `uname -v`, else `unknown`.
pub fn preemption() -> Preemption {
    let p = |model: String, source: &str| Preemption { model, source: source.to_string() };
    if let Some(m) = std::fs::read_to_string("/sys/kernel/debug/sched/preempt").ok().and_then(|t| parse_debugfs(&t)) {
        return p(m, "/sys/kernel/debug/sched/preempt");
    }
    if std::fs::read_to_string("/sys/kernel/realtime").is_ok_and(|t| t.trim() == "1") {
        return p("PREEMPT_RT".into(), "/sys/kernel/realtime");
    }
    // `uname -v`, as /proc shows it.
    let uname = std::fs::read_to_string("/proc/sys/kernel/version").ok().map(|v| v.trim().to_string());
    if let Some(v) = &uname
        && v.split_whitespace().any(|w| w == "PREEMPT_RT")
    {
        return p("PREEMPT_RT".into(), "uname -v");
    }
    if let Some(m) = boot_log().as_deref().and_then(parse_boot_log) {
        return p(m, "boot log (Dynamic Preempt)");
    }
    match uname {
        Some(v) => p(parse_uname_version(&v), "uname -v"),
        None => p("unknown".into(), "nothing readable"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_source_parses() {
        assert_eq!(parse_debugfs("none voluntary (full) lazy\n").as_deref(), Some("full"));
        assert_eq!(parse_debugfs("(none) voluntary full\n").as_deref(), Some("none"));
        assert_eq!(parse_debugfs("none voluntary full"), None);
        let log = "6,1,0,-;Linux version 6.18\n6,77,304604,-;Dynamic Preempt: none\n";
        assert_eq!(parse_boot_log(log).as_deref(), Some("none"));
        assert_eq!(parse_boot_log("nothing"), None);
        assert_eq!(parse_uname_version("#1 SMP PREEMPT_RT Tue"), "PREEMPT_RT");
        assert_eq!(parse_uname_version("#1 SMP PREEMPT_DYNAMIC @0"), "unknown");
        assert_eq!(parse_uname_version("#1 SMP PREEMPT Tue"), "full");
        assert_eq!(parse_uname_version("#1 SMP Tue"), "none or voluntary");
    }

    #[test]
    fn this_kernel_gives_an_answer() {
        let p = preemption();
        assert!(!p.model.is_empty() && !p.source.is_empty(), "{p:?}");
        assert_eq!(p.is_realtime_capable(), ["PREEMPT_RT", "full", "lazy"].contains(&p.model.as_str()));
    }
}
