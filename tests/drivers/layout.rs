//! The payload layout as a foreign driver sees it equals the Rust one: the C header (compiled by the system C
//! compiler, `offsetof`/`sizeof` printed) and the Python kit's ctypes mirrors, field by field, against
//! `ipc_types::layout` (which ipc-types itself pins to the layout version); and the C life lock
//! (`drivers/c/turret_life.h`) against `turret_rt::life`: layout, path, and a C holder's death and orderly end
//! as the Rust watcher sees them.

use ipc_types::layout::Field;
use ipc_types::{CommandSample, Payload, StateSample};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;
use turret_rt::life::{Holder, LifeHold, LifeSegment, Role, Wait, layout, segment_path};
use turret_tests::{PATIENCE, TempDir, wait_until, workspace_root};

/// Compiles `src` (which may include the drivers' C headers) with the system C compiler as C `std`, warnings
/// as errors.
fn compile_c(tmp: &TempDir, name: &str, std: &str, src: &str) -> PathBuf {
    let c_file = tmp.join(format!("{name}.c"));
    std::fs::write(&c_file, src).unwrap();
    let exe = tmp.join(name);
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let out = Command::new(&cc)
        .arg(format!("-std={std}"))
        .args(["-Wall", "-Wextra", "-Werror", "-pthread", "-I"])
        .arg(workspace_root().join("drivers/c"))
        .arg(&c_file)
        .arg("-o")
        .arg(&exe)
        .output()
        .unwrap_or_else(|e| panic!("cannot run the C compiler `{cc}` (install gcc; .ci/run does): {e}"));
    assert!(out.status.success(), "{cc} failed on {name}.c:\n{}", String::from_utf8_lossy(&out.stderr));
    exe
}

/// `(struct, field, offset, size)` for both payloads, in declaration order.
fn rust_layout() -> Vec<(String, String, usize, usize)> {
    let rows = |s: &str, fields: &[Field]| -> Vec<(String, String, usize, usize)> {
        fields.iter().map(|f| (s.to_string(), f.name.to_string(), f.offset, f.size)).collect()
    };
    let mut v = rows("state", StateSample::FIELDS);
    v.extend(rows("command", CommandSample::FIELDS));
    v.push(("state".into(), "<sizeof>".into(), 0, std::mem::size_of::<StateSample>()));
    v.push(("command".into(), "<sizeof>".into(), 0, std::mem::size_of::<CommandSample>()));
    v
}

fn parse(text: &str) -> Vec<(String, String, usize, usize)> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("flag "))
        .map(|l| {
            let p: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(p.len(), 4, "bad line {l:?}");
            (p[0].to_string(), p[1].to_string(), p[2].parse().unwrap(), p[3].parse().unwrap())
        })
        .collect()
}

fn meta(text: &str) -> Vec<String> {
    text.lines().filter(|l| l.starts_with('#')).map(str::to_string).collect()
}

/// The `flag NAME VALUE` lines: the flag bits as the foreign side defines them.
fn flag_lines(text: &str) -> Vec<(String, u32)> {
    text.lines()
        .filter_map(|l| l.strip_prefix("flag "))
        .map(|l| {
            let (name, v) = l.split_once(' ').unwrap_or_else(|| panic!("bad flag line {l:?}"));
            (name.to_string(), v.parse().unwrap_or_else(|e| panic!("bad flag value in {l:?}: {e}")))
        })
        .collect()
}

/// Every state and command flag bit of the wire, by the names the C header and the Python kit give them.
fn expected_flags() -> Vec<(String, u32)> {
    use ipc_types::{command_flags as c, state_flags as s};
    [
        ("STATE_FROZEN", s::FROZEN),
        ("STATE_ROUND_TRIP_VALID", s::ROUND_TRIP_VALID),
        ("STATE_SAFE_APPLIED", s::SAFE_APPLIED),
        ("STATE_LOCKSTEP", s::LOCKSTEP),
        ("STATE_DIVERGED", s::DIVERGED),
        ("COMMAND_END_OF_RUN", c::END_OF_RUN),
        ("COMMAND_SAFE_COMMAND", c::SAFE_COMMAND),
    ]
    .into_iter()
    .map(|(n, v)| (n.to_string(), v))
    .collect()
}

fn expected_meta() -> Vec<String> {
    vec![
        format!("# contract {}", ipc_types::CONTRACT_VERSION),
        format!("# layout {}", ipc_types::LAYOUT_VERSION),
        format!("# state {}", StateSample::TYPE_NAME),
        format!("# command {}", CommandSample::TYPE_NAME),
        format!("# timing {}", ipc_types::TIMING_NEXT_PERIOD),
    ]
}

#[test]
fn c_header_offsets_and_sizes_equal_the_rust_layout() {
    let tmp = TempDir::new("c_header");
    let mut src =
        String::from("#include <stdio.h>\n#include <stddef.h>\n#include \"turret_contract.h\"\nint main(void) {\n");
    src.push_str(
        "printf(\"# contract %d\\n# layout %d\\n# state %s\\n# command %s\\n# timing %s\\n\", \
         TURRET_CONTRACT_VERSION, TURRET_LAYOUT_VERSION, TURRET_STATE_TYPE_NAME, TURRET_COMMAND_TYPE_NAME, \
         TURRET_TIMING_NEXT_PERIOD);\n",
    );
    for (tag, c_struct, fields) in
        [("state", "TurretStateSample", StateSample::FIELDS), ("command", "TurretCommandSample", CommandSample::FIELDS)]
    {
        for f in fields {
            src.push_str(&format!(
                "printf(\"{tag} {n} %zu %zu\\n\", offsetof({c_struct}, {n}), sizeof((({c_struct} *)0)->{n}));\n",
                n = f.name
            ));
        }
    }
    for (tag, c_struct) in [("state", "TurretStateSample"), ("command", "TurretCommandSample")] {
        src.push_str(&format!("printf(\"{tag} <sizeof> 0 %zu\\n\", sizeof({c_struct}));\n"));
    }
    for (name, _) in expected_flags() {
        src.push_str(&format!("printf(\"flag {name} %u\\n\", (unsigned)TURRET_{name});\n"));
    }
    src.push_str("return 0;\n}\n");
    let exe = compile_c(&tmp, "layout", "c11", &src);
    let run = Command::new(&exe).output().unwrap();
    assert!(run.status.success());
    let text = String::from_utf8(run.stdout).unwrap();
    assert_eq!(meta(&text), expected_meta(), "versions or type names of the C header differ");
    assert_eq!(parse(&text), rust_layout(), "the C header's layout differs from ipc-types'");
    assert_eq!(flag_lines(&text), expected_flags(), "the C header's flag bits differ from ipc-types'");
}

#[test]
fn python_ctypes_mirrors_equal_the_rust_layout() {
    let kit = workspace_root().join("drivers/python");
    let script = r##"
import ctypes, sys
import turret_driver as t
print("# contract %d" % t.CONTRACT_VERSION)
print("# layout %d" % t.LAYOUT_VERSION)
print("# state %s" % t.StateSample.type_name())
print("# command %s" % t.CommandSample.type_name())
print("# timing %s" % t.TIMING)
for tag, cls in (("state", t.StateSample), ("command", t.CommandSample)):
    for name, _ in cls._fields_:
        f = getattr(cls, name)
        print(tag, name, f.offset, f.size)
for tag, cls in (("state", t.StateSample), ("command", t.CommandSample)):
    print(tag, "<sizeof>", 0, ctypes.sizeof(cls))
for name in sys.argv[1:]:
    print("flag", name, getattr(t, name))
"##;
    let out = Command::new("python3")
        .arg("-c")
        .arg(script)
        .args(expected_flags().into_iter().map(|(n, _)| n))
        .env("PYTHONPATH", &kit)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3: {e}"));
    assert!(out.status.success(), "the Python kit failed to load:\n{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(meta(&text), expected_meta(), "versions or type names of the Python kit differ");
    assert_eq!(parse(&text), rust_layout(), "the Python kit's ctypes layout differs from ipc-types'");
    assert_eq!(flag_lines(&text), expected_flags(), "the Python kit's flag bits differ from ipc-types'");
}

/// The C life lock's layout and segment path are the Rust ones, for prefixes with every kind of character.
#[test]
fn c_life_header_layout_and_path_equal_the_rust_ones() {
    let tmp = TempDir::new("c_life_layout");
    let src = r#"#include <stdio.h>
#include "turret_life.h"
int main(int argc, char **argv) {
    printf("version %zu\n", offsetof(TurretLifeSegment, version));
    printf("mutex_bytes_field %zu\n", offsetof(TurretLifeSegment, mutex_bytes));
    printf("mutex_bytes %zu\n", sizeof(pthread_mutex_t));
    printf("controller_slot %zu\n", offsetof(TurretLifeSegment, slots[TURRET_LIFE_ROLE_CONTROLLER]));
    printf("plant_slot %zu\n", offsetof(TurretLifeSegment, slots[TURRET_LIFE_ROLE_PLANT]));
    printf("holder_pid_in_slot %zu\n", offsetof(TurretLifeSlot, holder_pid));
    printf("releases %zu\n", offsetof(TurretLifeSegment, releases));
    for (int i = 1; i + 1 < argc; i += 2) {
        char path[128];
        turret_life_segment_path(path, sizeof path, argv[i], argv[i + 1]);
        printf("path %s\n", path);
    }
    return 0;
}
"#;
    let exe = compile_c(&tmp, "life_layout", "gnu11", src);
    let long = "p".repeat(40) + &"é".repeat(40);
    let cases: [(&str, &str); 5] = [
        ("", "turret/run-1"),
        ("/tmp/iceoryx2-other", "turret/run-1"),
        ("", "a.b c:d"),
        ("", "émission/ünï-😀_x"),
        ("", &long),
    ];
    let mut cmd = Command::new(&exe);
    for (root, prefix) in cases {
        cmd.arg(root).arg(prefix);
    }
    let run = cmd.output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let text = String::from_utf8(run.stdout).unwrap();
    let mut expected = vec![
        format!("version {}", layout::VERSION),
        format!("mutex_bytes_field {}", layout::MUTEX_BYTES_FIELD),
        format!("mutex_bytes {}", layout::MUTEX_BYTES),
        format!("controller_slot {}", layout::CONTROLLER_SLOT),
        format!("plant_slot {}", layout::PLANT_SLOT),
        format!("holder_pid_in_slot {}", layout::HOLDER_PID_IN_SLOT),
        format!("releases {}", layout::RELEASES),
    ];
    expected.extend(cases.iter().map(|(root, prefix)| format!("path {}", segment_path(root, prefix).display())));
    assert_eq!(text.lines().collect::<Vec<_>>(), expected, "the C life lock differs from turret_rt::life");
}

/// Removes the life segment a test made, also when it fails.
struct RemoveOnDrop(PathBuf);
impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// A C program that holds the plant's slot of `argv[1]`'s life segment, says so, and then either waits to be
/// killed (`hold`) or releases it in order when a line arrives on stdin (`release`).
const C_HOLDER: &str = r#"#include <stdio.h>
#include "turret_life.h"
int main(int argc, char **argv) {
    if (argc != 3) return 2;
    TurretLifeLock life;
    int err = turret_life_hold(&life, "", argv[1], TURRET_LIFE_ROLE_PLANT);
    if (err) {
        fprintf(stderr, "life lock %s: %s\n", life.path, strerror(err));
        return 1;
    }
    printf("held %d %s\n", (int)getpid(), life.path);
    fflush(stdout);
    if (strcmp(argv[2], "release") == 0) {
        char line[8];
        if (!fgets(line, sizeof line, stdin)) return 1;
        turret_life_release(&life);
        printf("released\n");
        return 0;
    }
    for (;;) pause();
}
"#;

/// Starts the C holder and reads its "held PID PATH" line.
fn start_c_holder(
    exe: &Path,
    prefix: &str,
    mode: &str,
) -> (std::process::Child, BufReader<std::process::ChildStdout>, i32) {
    let mut child = Command::new(exe)
        .args([prefix, mode])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let words: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(words.len(), 3, "the C holder did not hold its lock: {line:?}");
    assert_eq!(words[0], "held");
    let pid: i32 = words[1].parse().unwrap();
    assert_eq!(pid, child.id() as i32);
    assert_eq!(Path::new(words[2]), segment_path("", prefix), "the C holder's segment path");
    (child, out, pid)
}

/// A thread waiting on the plant's slot of `seg`, returned once it is blocked in that wait (so the release or
/// death that follows is one the wait sees happen, not one it finds done; either order would pass).
fn spawn_blocked_waiter<'scope>(
    s: &'scope std::thread::Scope<'scope, '_>,
    seg: &'scope LifeSegment,
    patience: Duration,
) -> std::thread::ScopedJoinHandle<'scope, Wait> {
    let (tid_tx, tid_rx) = std::sync::mpsc::channel();
    let waiter = s.spawn(move || {
        tid_tx.send(nix::unistd::gettid()).unwrap();
        seg.wait(Role::Plant, patience)
    });
    let tid = tid_rx.recv().unwrap();
    // /proc/self/task/TID/stat: "tid (comm) S ...": the state after the command's closing parenthesis.
    let sleeping = || {
        let stat = std::fs::read_to_string(format!("/proc/self/task/{tid}/stat")).unwrap_or_default();
        stat.rsplit_once(") ").is_some_and(|(_, rest)| rest.starts_with('S'))
    };
    wait_until("the waiter blocked on the plant's slot", PATIENCE, sleeping);
    waiter
}

/// The protocol across languages, in one segment: the Rust side holds the controller's slot; a C plant killed
/// with -9 is seen dead (its pid) by the Rust watcher's wait, a second C plant takes the dead one's slot over
/// and its orderly release reads as a release, not a death, and leaves the file to the controller, whose own
/// orderly end then removes it.
#[test]
fn a_killed_c_holder_is_seen_dead_and_an_orderly_one_released() {
    let tmp = TempDir::new("c_life_hold");
    let exe = compile_c(&tmp, "life_holder", "gnu11", C_HOLDER);
    let prefix = format!("turret-test/c-life-{}", std::process::id());
    let path = segment_path("", &prefix);
    let _cleanup = RemoveOnDrop(path.clone());
    let _ = std::fs::remove_file(&path);
    let controller = LifeHold::acquire(&path, Role::Controller).expect("the controller's slot");
    let seg = LifeSegment::open(&path).unwrap();
    // Ample: the wait returns at the death or the release, this only bounds a broken test.
    let patience = Duration::from_secs(30);

    let (mut killed, _out, pid) = start_c_holder(&exe, &prefix, "hold");
    assert_eq!(seg.holder(Role::Plant), Holder::Held(pid));
    std::thread::scope(|s| {
        let waiter = spawn_blocked_waiter(s, &seg, patience);
        killed.kill().unwrap();
        assert_eq!(waiter.join().unwrap(), Wait::Died(pid), "a killed C holder is a death");
    });
    killed.wait().unwrap();
    assert_eq!(seg.holder(Role::Plant), Holder::Free, "made consistent by the waiter");

    let (mut orderly, mut out, pid2) = start_c_holder(&exe, &prefix, "release");
    assert_eq!(seg.holder(Role::Plant), Holder::Held(pid2));
    std::thread::scope(|s| {
        let waiter = spawn_blocked_waiter(s, &seg, patience);
        orderly.stdin.take().unwrap().write_all(b"go\n").unwrap();
        assert_eq!(waiter.join().unwrap(), Wait::Released, "an orderly C end is a release");
    });
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert_eq!(line, "released\n");
    assert!(orderly.wait().unwrap().success());
    assert_eq!(seg.releases(), 1);
    assert!(path.exists(), "the controller still holds its slot: the C plant left the file");
    controller.release();
    assert!(!path.exists(), "the last one out removes the file");
}
