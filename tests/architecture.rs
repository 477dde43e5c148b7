//! The layering ARCHITECTURE.md states: the pure cores' normal dependency trees hold none of the shell's crates
//! (IPC, CLI, OS, error plumbing, JSON, histograms), so `turret sim`, the benches and any library user get the law
//! and the physics without them.

use std::process::Command;

const PURE: [&str; 3] = ["turret-law", "turret-physics", "turret-signals"];
const FORBIDDEN: [&str; 6] = ["iceoryx2", "clap", "nix", "anyhow", "serde_json", "hdrhistogram"];

/// Package names in `cargo tree -e normal -p <package>`.
fn tree(package: &str) -> Vec<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["tree", "--offline", "-e", "normal", "--prefix", "none", "--format", "{p}", "-p", package])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo tree runs");
    assert!(out.status.success(), "cargo tree -p {package}: {}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).expect("utf-8");
    text.lines().filter_map(|l| l.split_whitespace().next()).map(str::to_string).collect()
}

#[test]
fn the_pure_cores_depend_on_no_shell_crate() {
    for package in PURE {
        let deps = tree(package);
        assert_eq!(deps.first().map(String::as_str), Some(package), "{deps:?}");
        for bad in FORBIDDEN {
            assert!(!deps.iter().any(|d| d == bad), "{package} depends on {bad}: {deps:?}");
        }
    }
}

#[test]
fn the_signals_depend_on_nothing() {
    assert_eq!(tree("turret-signals"), ["turret-signals"]);
}
