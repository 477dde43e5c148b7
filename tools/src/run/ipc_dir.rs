//! Where iceoryx2 keeps its registry for a run. A `/tmp/iceoryx2` that root created is mode 0750, so an
//! unprivileged user's processes cannot create their nodes there (`InternalError`). When the configuration
//! does not choose (`rt.ipc_root_dir` empty) and the global directory is not usable, the run uses a per-user
//! one: `$XDG_RUNTIME_DIR/turret-iceoryx2/` when that is the user's, else `/tmp/turret-<uid>/` (0700).

use nix::unistd::{AccessFlags, access};
use std::os::unix::fs::{DirBuilderExt as _, MetadataExt as _, PermissionsExt as _};
use std::path::{Path, PathBuf};

/// Our effective uid: the owner of /proc/self (nix's `Uid` needs a feature the workspace does not build).
fn euid() -> u32 {
    std::fs::metadata("/proc/self").map_or(u32::MAX, |m| m.uid())
}

/// iceoryx2 0.10's built-in root on Linux (`ICEORYX2_ROOT_PATH`). An iceoryx2 config file could move it; then
/// this check looks at the wrong place and, at worst, a process still fails naming its node error.
pub const ICEORYX2_ROOT: &str = "/tmp/iceoryx2/";

/// Why a directory cannot hold iceoryx2's registry for us, or None if it can.
pub fn unusable_because(root: &Path) -> Option<String> {
    let rwx = AccessFlags::R_OK | AccessFlags::W_OK | AccessFlags::X_OK;
    match std::fs::metadata(root) {
        Ok(m) if !m.is_dir() => Some(format!("{} is not a directory", root.display())),
        Ok(m) => {
            let mode = |m: &std::fs::Metadata| format!("owner uid {}, mode {:o}", m.uid(), m.mode() & 0o7777);
            if access(root, rwx).is_err() {
                return Some(format!("{} is not writable by uid {} ({})", root.display(), euid(), mode(&m)));
            }
            // iceoryx2 writes into its subdirectories (nodes/, services/), which another user may own.
            let entries = std::fs::read_dir(root).ok()?;
            for e in entries.flatten() {
                let p = e.path();
                if p.is_dir() && access(&p, rwx).is_err() {
                    let m = std::fs::metadata(&p).ok()?;
                    return Some(format!("{} is not writable by uid {} ({})", p.display(), euid(), mode(&m)));
                }
            }
            None
        }
        Err(_) => {
            // iceoryx2 creates it; that needs the parent.
            let parent = root.parent().unwrap_or(Path::new("/"));
            (access(parent, AccessFlags::W_OK | AccessFlags::X_OK).is_err())
                .then(|| format!("{} is missing and {} is not writable by us", root.display(), parent.display()))
        }
    }
}

/// A directory of ours alone: created 0700 when missing; refused when it exists but is another user's or
/// open to others (someone else could then plant files in our registry).
fn private_dir(dir: &Path) -> Result<(), String> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => return Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(format!("cannot create {}: {e}", dir.display())),
    }
    let m = std::fs::symlink_metadata(dir).map_err(|e| format!("cannot read {}: {e}", dir.display()))?;
    if !m.is_dir() || m.uid() != euid() || m.permissions().mode() & 0o077 != 0 {
        return Err(format!(
            "{} exists but is not a private directory of uid {} (owner uid {}, mode {:o})",
            dir.display(),
            euid(),
            m.uid(),
            m.permissions().mode() & 0o7777
        ));
    }
    Ok(())
}

/// The per-user directory: under $XDG_RUNTIME_DIR when it is ours, else /tmp/turret-<uid>.
pub fn per_user_dir(xdg_runtime_dir: Option<&str>) -> Result<PathBuf, String> {
    let uid = euid();
    let xdg = xdg_runtime_dir.filter(|d| d.starts_with('/')).map(PathBuf::from).filter(|d| {
        std::fs::metadata(d).is_ok_and(|m| m.is_dir() && m.uid() == uid && m.permissions().mode() & 0o077 == 0)
    });
    let dir = match xdg {
        Some(x) => x.join("turret-iceoryx2"),
        None => PathBuf::from(format!("/tmp/turret-{uid}")),
    };
    private_dir(&dir)?;
    Ok(dir)
}

/// What the run should do about `rt.ipc_root_dir`.
#[derive(Debug, PartialEq)]
pub enum Choice {
    /// Keep the configuration as it is.
    Keep,
    /// Use this directory (with a trailing slash, as iceoryx2 wants it), and say why in one line.
    PerUser { root: String, why: String },
}

/// For a configuration that leaves `rt.ipc_root_dir` empty: iceoryx2's global directory if usable, else the
/// per-user one; an error when neither can be used (the message names both causes and the fix).
pub fn choose(configured: &str, global_root: &Path) -> Result<Choice, String> {
    if !configured.is_empty() {
        return Ok(Choice::Keep);
    }
    let Some(why) = unusable_because(global_root) else { return Ok(Choice::Keep) };
    let xdg = std::env::var("XDG_RUNTIME_DIR").ok();
    match per_user_dir(xdg.as_deref()) {
        Ok(dir) => Ok(Choice::PerUser { root: format!("{}/", dir.display()), why }),
        Err(e) => Err(format!(
            "iceoryx2 cannot keep its state here: {why}, and no per-user directory is usable ({e}); \
             set rt.ipc_root_dir in a --config file to a directory you own"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_usable_directory_is_kept_and_a_configured_one_never_touched() {
        let d = std::env::temp_dir().join(format!("turret-ipcdir-{}", std::process::id()));
        std::fs::create_dir_all(d.join("nodes")).unwrap();
        assert_eq!(unusable_because(&d), None);
        assert_eq!(choose("", &d).unwrap(), Choice::Keep);
        assert_eq!(choose("/somewhere/", Path::new("/nonexistent/dir/x")).unwrap(), Choice::Keep);
        let file = d.join("plain");
        std::fs::write(&file, "").unwrap();
        assert!(unusable_because(&file).unwrap().contains("not a directory"));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_shared_per_user_dir_is_refused() {
        let d = std::env::temp_dir().join(format!("turret-ipcdir-open-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = private_dir(&d).unwrap_err();
        assert!(e.contains("not a private directory"), "{e}");
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o700)).unwrap();
        private_dir(&d).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }
}
