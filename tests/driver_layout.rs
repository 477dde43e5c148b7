//! The payload layout as a foreign driver sees it equals the Rust one: the C header (compiled by the system C
//! compiler, `offsetof`/`sizeof` printed) and the Python kit's ctypes mirrors, field by field, against
//! `ipc_types::layout` (which ipc-types itself pins to the layout version).

use ipc_types::layout::Field;
use ipc_types::{CommandSample, Payload, StateSample};
use std::process::Command;
use turret_tests::{TempDir, workspace_root};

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
        .filter(|l| !l.starts_with('#'))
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

fn expected_meta() -> Vec<String> {
    vec![
        format!("# contract {}", ipc_types::CONTRACT_VERSION),
        format!("# layout {}", ipc_types::LAYOUT_VERSION),
        format!("# state {}", StateSample::TYPE_NAME),
        format!("# command {}", CommandSample::TYPE_NAME),
    ]
}

#[test]
fn c_header_offsets_and_sizes_equal_the_rust_layout() {
    let tmp = TempDir::new("c_header");
    let header_dir = workspace_root().join("drivers/c");
    let mut src =
        String::from("#include <stdio.h>\n#include <stddef.h>\n#include \"turret_contract.h\"\nint main(void) {\n");
    src.push_str(
        "printf(\"# contract %d\\n# layout %d\\n# state %s\\n# command %s\\n\", TURRET_CONTRACT_VERSION, \
         TURRET_LAYOUT_VERSION, TURRET_STATE_TYPE_NAME, TURRET_COMMAND_TYPE_NAME);\n",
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
    src.push_str("return 0;\n}\n");
    let c_file = tmp.join("layout.c");
    std::fs::write(&c_file, src).unwrap();
    let exe = tmp.join("layout");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let out = Command::new(&cc)
        .args(["-std=c11", "-Wall", "-Werror", "-I"])
        .arg(&header_dir)
        .arg(&c_file)
        .arg("-o")
        .arg(&exe)
        .output()
        .unwrap_or_else(|e| panic!("cannot run the C compiler `{cc}` (install gcc; .ci/run does): {e}"));
    assert!(out.status.success(), "{cc} failed on the header:\n{}", String::from_utf8_lossy(&out.stderr));
    let run = Command::new(&exe).output().unwrap();
    assert!(run.status.success());
    let text = String::from_utf8(run.stdout).unwrap();
    assert_eq!(meta(&text), expected_meta(), "versions or type names of the C header differ");
    assert_eq!(parse(&text), rust_layout(), "the C header's layout differs from ipc-types'");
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
for tag, cls in (("state", t.StateSample), ("command", t.CommandSample)):
    for name, _ in cls._fields_:
        f = getattr(cls, name)
        print(tag, name, f.offset, f.size)
for tag, cls in (("state", t.StateSample), ("command", t.CommandSample)):
    print(tag, "<sizeof>", 0, ctypes.sizeof(cls))
"##;
    let out = Command::new("python3")
        .arg("-c")
        .arg(script)
        .env("PYTHONPATH", &kit)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3: {e}"));
    assert!(out.status.success(), "the Python kit failed to load:\n{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(meta(&text), expected_meta(), "versions or type names of the Python kit differ");
    assert_eq!(parse(&text), rust_layout(), "the Python kit's ctypes layout differs from ipc-types'");
}
