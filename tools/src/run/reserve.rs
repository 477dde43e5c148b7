//! Core reservations: a `turret run` holds an exclusive `flock` on one file per core it uses
//! (`/tmp/turret-cores/cpu<N>.lock`, naming its pid, run directory and cores), so a second run on an
//! overlapping core is refused instead of silently sharing the cores at the same priorities.
//!
//! A lock held by `flock` dies with the last process holding it, so a crashed run can never block: its file
//! still names it, but the lock is free, and the next run takes it over (and says so). The lock descriptors
//! are inherited by the two RT processes, so the cores stay reserved while they run even if `turret` itself
//! is killed.

use std::fs::{File, OpenOptions};
use std::io::{Read as _, Seek as _, SeekFrom, Write as _};
use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};

/// Where the reservation files live: on every Linux machine, writable by every user (sticky, like /tmp), so
/// root's and an unprivileged user's runs see each other.
pub const DIR: &str = "/tmp/turret-cores";

/// What a reservation file says about its holder.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Holder {
    pub pid: Option<u32>,
    pub run_dir: String,
    pub cores: String,
}

impl Holder {
    fn parse(text: &str) -> Holder {
        let mut h = Holder::default();
        for line in text.lines() {
            match line.split_once('=') {
                Some(("pid", v)) => h.pid = v.trim().parse().ok(),
                Some(("run_dir", v)) => h.run_dir = v.to_string(),
                Some(("cores", v)) => h.cores = v.to_string(),
                _ => {}
            }
        }
        h
    }

    pub fn describe(&self) -> String {
        let pid = self.pid.map_or("an unknown pid".to_string(), |p| format!("pid {p}"));
        let dir = if self.run_dir.is_empty() { "(not written yet)" } else { self.run_dir.as_str() };
        format!("{pid}, run directory {dir}, cores {}", if self.cores.is_empty() { "?" } else { &self.cores })
    }
}

/// Cores of this machine written as a list, `0,1`.
pub fn core_list(cores: &[usize]) -> String {
    cores.iter().map(usize::to_string).collect::<Vec<_>>().join(",")
}

/// Cores held by this run; released (and the files emptied) on drop.
#[derive(Debug, Default)]
pub struct Reservation {
    held: Vec<(usize, File)>,
    /// One line per stale reservation taken over.
    pub taken_over: Vec<String>,
    /// Cores that another run holds and this one shares (--allow-shared-cores).
    pub shared: Vec<(usize, Holder)>,
}

#[derive(Debug)]
pub enum ReserveError {
    /// Another live run holds `core`.
    Held { core: usize, holder: Holder },
    /// The reservation directory or a file in it cannot be used.
    Io(String),
}

impl std::fmt::Display for ReserveError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ReserveError::Held { core, holder } => write!(
                f,
                "core {core} is reserved by a running `turret run` ({}): two real-time runs on one core measure \
                 each other; wait for it to end, choose other cores (rt.controller_cpu, rt.plant_cpu) or pass \
                 --allow-shared-cores",
                holder.describe()
            ),
            ReserveError::Io(msg) => f.write_str(msg),
        }
    }
}

fn io_err(what: &str, path: &Path, e: std::io::Error) -> ReserveError {
    ReserveError::Io(format!("core reservation: cannot {what} {}: {e}", path.display()))
}

/// The reservation directory, created world-writable and sticky when missing.
fn ensure_dir(dir: &Path) -> Result<(), ReserveError> {
    match std::fs::create_dir(dir) {
        Ok(()) => std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o1777))
            .map_err(|e| io_err("set the mode of", dir, e)),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(io_err("create", dir, e)),
    }
}

/// Opens (creating 0666 when missing) the file of one core. An existing file is opened without O_CREAT:
/// with fs.protected_regular, O_CREAT on another user's file in a sticky directory fails even for root.
fn open_core_file(path: &Path) -> Result<File, ReserveError> {
    let open = || OpenOptions::new().read(true).write(true).open(path);
    match open() {
        Ok(f) => Ok(f),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            match OpenOptions::new().read(true).write(true).create_new(true).open(path) {
                Ok(f) => {
                    let _ = f.set_permissions(std::fs::Permissions::from_mode(0o666));
                    Ok(f)
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => open().map_err(|e| io_err("open", path, e)),
                Err(e) => Err(io_err("create", path, e)),
            }
        }
        Err(e) => Err(io_err("open", path, e)),
    }
}

fn read_holder(f: &mut File) -> Holder {
    let mut text = String::new();
    let _ = f.seek(SeekFrom::Start(0)).and_then(|_| f.read_to_string(&mut text));
    Holder::parse(&text)
}

fn pid_alive(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// Takes every core of `cores` in ascending order (so two runs starting together cannot each take half).
/// With `allow_shared`, a core another run holds is recorded in `shared` instead of refused.
pub fn reserve(dir: &Path, cores: &[usize], allow_shared: bool) -> Result<Reservation, ReserveError> {
    let mut cores = cores.to_vec();
    cores.sort_unstable();
    cores.dedup();
    ensure_dir(dir)?;
    let mut r = Reservation::default();
    for core in cores {
        let path = dir.join(format!("cpu{core}.lock"));
        let mut f = open_core_file(&path)?;
        match f.try_lock() {
            Ok(()) => {
                let before = read_holder(&mut f);
                if let Some(pid) = before.pid {
                    let why = if pid_alive(pid) { "no longer holds it" } else { "is not running" };
                    r.taken_over.push(format!(
                        "core {core}: took over the stale reservation of {} (pid {pid} {why})",
                        before.describe()
                    ));
                }
                r.held.push((core, f));
            }
            Err(std::fs::TryLockError::WouldBlock) => {
                let holder = read_holder(&mut f);
                if allow_shared {
                    r.shared.push((core, holder));
                } else {
                    // Dropping `r` releases what was taken so far.
                    return Err(ReserveError::Held { core, holder });
                }
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io_err("lock", &path, e)),
        }
    }
    Ok(r)
}

impl Reservation {
    /// Writes the holder record (pid, run directory, all cores of the run) into each held file.
    /// Names the holder; `prefix` (the run's service prefix) lets `turret bridge --prefix` find the run.
    pub fn record(&mut self, run_dir: &Path, all_cores: &[usize], prefix: &str) -> std::io::Result<()> {
        let abs = std::path::absolute(run_dir).unwrap_or_else(|_| PathBuf::from(run_dir));
        let text = format!(
            "pid={}\nrun_dir={}\ncores={}\nprefix={prefix}\n",
            std::process::id(),
            abs.display(),
            core_list(all_cores)
        );
        for (_, f) in &mut self.held {
            f.set_len(0)?;
            f.seek(SeekFrom::Start(0))?;
            f.write_all(text.as_bytes())?;
        }
        Ok(())
    }

    /// Lets the RT processes inherit the locks, so the cores stay reserved as long as any of them runs.
    pub fn inherit_into_children(&self) -> std::io::Result<()> {
        use nix::fcntl::{F_GETFD, F_SETFD, FdFlag, fcntl};
        for (_, f) in &self.held {
            let flags = FdFlag::from_bits_truncate(fcntl(f, F_GETFD)?);
            fcntl(f, F_SETFD(flags - FdFlag::FD_CLOEXEC))?;
        }
        Ok(())
    }

    #[cfg(test)]
    pub fn cores(&self) -> Vec<usize> {
        self.held.iter().map(|(c, _)| *c).collect()
    }
}

impl Drop for Reservation {
    fn drop(&mut self) {
        // An emptied file means "ended cleanly": the next run has nothing to call stale.
        for (_, f) in &self.held {
            let _ = f.set_len(0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("turret-reserve-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_held_core_is_refused_naming_the_holder_and_released_on_drop() {
        let d = tmp("held");
        let mut a = reserve(&d, &[1, 0], false).unwrap();
        a.record(Path::new("/some/run"), &[0, 1], "p-1-a").unwrap();
        assert_eq!(a.cores(), [0, 1]);
        // flock is per open file description: a second open in this process conflicts like another process.
        let e = reserve(&d, &[1, 2], false).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("core 1") && msg.contains(&format!("pid {}", std::process::id())), "{msg}");
        assert!(msg.contains("/some/run") && msg.contains("cores 0,1"), "{msg}");
        // The failed attempt released core 2 again.
        drop(reserve(&d, &[2], false).unwrap());
        let shared = reserve(&d, &[0, 2], true).unwrap();
        assert_eq!(shared.cores(), [2]);
        assert_eq!(shared.shared.len(), 1);
        drop(shared);
        drop(a);
        let b = reserve(&d, &[0, 1], false).unwrap();
        assert!(b.taken_over.is_empty(), "a clean end leaves nothing stale: {:?}", b.taken_over);
        drop(b);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_stale_record_is_taken_over() {
        let d = tmp("stale");
        std::fs::create_dir_all(&d).unwrap();
        // pid_max is at most 2^22: this pid cannot exist.
        std::fs::write(d.join("cpu3.lock"), "pid=4194999\nrun_dir=/old/run\ncores=3\n").unwrap();
        let r = reserve(&d, &[3], false).unwrap();
        assert_eq!(r.taken_over.len(), 1);
        assert!(r.taken_over[0].contains("pid 4194999") && r.taken_over[0].contains("/old/run"), "{:?}", r.taken_over);
        drop(r);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
