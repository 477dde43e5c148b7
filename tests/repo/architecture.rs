//! The layering ARCHITECTURE.md states: the pure cores' normal dependency trees hold none of the shell's crates
//! (IPC, CLI, OS, error plumbing, JSON, histograms), so `turret sim`, the benches and any library user get the law
//! and the physics without them; and its crate table lists every package of the workspace with its directory and
//! exactly the dependencies its Cargo.toml declares, so the table cannot drift from the manifests.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

const PURE: [&str; 4] = ["turret-law", "turret-physics", "turret-signals", "turret-config"];
const FORBIDDEN: [&str; 6] = ["iceoryx2", "clap", "nix", "anyhow", "serde_json", "hdrhistogram"];

fn cargo() -> Command {
    let mut c = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// The text of `cargo tree --offline --prefix none <args>`.
fn cargo_tree(args: &[&str]) -> String {
    let out = cargo().args(["tree", "--offline", "--prefix", "none"]).args(args).output().expect("cargo tree runs");
    assert!(out.status.success(), "cargo tree {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).expect("utf-8")
}

/// Package names in `cargo tree -e normal -p <package>`.
fn tree(package: &str) -> Vec<String> {
    let text = cargo_tree(&["-e", "normal", "--format", "{p}", "-p", package]);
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

/// Per package of the workspace's resolve along `edges` (`cargo tree -e <edges>`), the feature sets it is built
/// with (a package can be built twice, for the target and, under a proc-macro, for the host).
fn feature_sets(edges: &str) -> BTreeMap<String, BTreeSet<String>> {
    let text = cargo_tree(&["--workspace", "-e", edges, "--format", "{p}|{f}"]);
    let mut sets: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (p, f) in text.lines().filter_map(|l| l.split_once('|')) {
        sets.entry(p.to_string()).or_default().insert(f.trim_end_matches(" (*)").to_string());
    }
    sets
}

#[test]
fn the_main_job_s_build_and_the_tests_resolve_one_feature_set() {
    // README's main job builds `--bins`, its tests `--bins --tests`. A package of the binaries that the tests'
    // build resolves with other features (a dev-dependency turning on more) is compiled again, with all that
    // depends on it, by whichever of the two builds runs second: 28 crates, zenoh's among them, before
    // tools/bridge named the features below.
    let (bins, tests) = (feature_sets("normal"), feature_sets("normal,dev"));
    let differ: Vec<_> = bins
        .iter()
        .filter(|(p, f)| !tests.get(*p).is_some_and(|g| f.is_subset(g)))
        .map(|(p, f)| format!("{p}: {f:?} for the binaries, {:?} with the tests", tests.get(p)))
        .collect();
    assert!(
        differ.is_empty(),
        "packages of the binaries resolved with other features in the tests' build; name the features in \
         tools/bridge/Cargo.toml's feature-only block: {differ:#?}"
    );
    assert!(bins.keys().any(|p| p.starts_with("zenoh ")), "the resolve holds zenoh: {:?}", bins.keys().take(5));
}

/// One workspace package as its manifest declares it: directory (relative to the workspace root, with a
/// trailing '/'), `[dependencies]` and `[dev-dependencies]` by name.
#[derive(Debug, PartialEq, Eq)]
struct Declared {
    dir: String,
    normal: BTreeSet<String>,
    dev: BTreeSet<String>,
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent").to_path_buf()
}

/// Every workspace package, from `cargo metadata --no-deps` (the Cargo.toml files as cargo reads them).
fn declared() -> BTreeMap<String, Declared> {
    let out = cargo()
        .args(["metadata", "--offline", "--no-deps", "--format-version", "1"])
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "cargo metadata: {}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    let root = workspace_root().canonicalize().expect("the workspace root exists");
    let mut packages = BTreeMap::new();
    for p in meta["packages"].as_array().expect("packages") {
        let name = p["name"].as_str().expect("name").to_string();
        let manifest = Path::new(p["manifest_path"].as_str().expect("manifest_path"));
        let dir = manifest.parent().expect("manifest in a directory").canonicalize().expect("package directory");
        let dir = format!("{}/", dir.strip_prefix(&root).expect("package inside the workspace").display());
        let (mut normal, mut dev) = (BTreeSet::new(), BTreeSet::new());
        for d in p["dependencies"].as_array().expect("dependencies") {
            let dep = d["rename"].as_str().or(d["name"].as_str()).expect("dependency name").to_string();
            match d["kind"].as_str() {
                None => normal.insert(dep),
                Some("dev") => dev.insert(dep),
                Some(other) => panic!("{name}: a {other}-dependency {dep}, which the table has no column for"),
            };
        }
        packages.insert(name, Declared { dir, normal, dev });
    }
    packages
}

/// The backticked names of one table cell; "nothing" is the empty set.
fn names(cell: &str) -> BTreeSet<String> {
    if cell.trim() == "nothing" {
        return BTreeSet::new();
    }
    cell.split(',').map(|n| n.trim().trim_matches('`').to_string()).collect()
}

/// The rows of ARCHITECTURE.md's crate table (the first table after `## Crates`), as the manifest would read.
fn documented() -> BTreeMap<String, Declared> {
    let text = std::fs::read_to_string(workspace_root().join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    let section = text.split("\n## Crates\n").nth(1).expect("ARCHITECTURE.md has a `## Crates` section");
    let mut rows = BTreeMap::new();
    for line in section.lines().skip_while(|l| !l.starts_with('|')).take_while(|l| l.starts_with('|')).skip(2) {
        let cells: Vec<&str> = line.trim_matches('|').split(" | ").collect();
        assert_eq!(cells.len(), 4, "a crate row has 4 cells (crate and directory, is, depends on, tests): {line}");
        // "`name` (`dir/`)"
        let mut head = cells[0].split('`').filter(|s| !s.trim().is_empty() && s.trim() != "(" && s.trim() != ")");
        let (name, dir) = (head.next().expect("crate name"), head.next().expect("directory"));
        let row = Declared { dir: dir.to_string(), normal: names(cells[2]), dev: names(cells[3]) };
        assert!(rows.insert(name.to_string(), row).is_none(), "{name} has two rows");
    }
    rows
}

#[test]
fn the_crate_table_lists_every_package_with_the_dependencies_of_its_cargo_toml() {
    let (declared, documented) = (declared(), documented());
    let missing: Vec<_> = declared.keys().filter(|k| !documented.contains_key(*k)).collect();
    let extra: Vec<_> = documented.keys().filter(|k| !declared.contains_key(*k)).collect();
    assert!(missing.is_empty(), "packages without a row in ARCHITECTURE.md's crate table: {missing:?}");
    assert!(extra.is_empty(), "rows of ARCHITECTURE.md's crate table that are no workspace package: {extra:?}");
    for (name, manifest) in &declared {
        let row = &documented[name];
        assert_eq!(row.dir, manifest.dir, "{name}: the table's directory");
        for (what, doc, man) in
            [("depends on", &row.normal, &manifest.normal), ("and for its tests", &row.dev, &manifest.dev)]
        {
            let not_in_table: Vec<_> = man.difference(doc).collect();
            let not_in_manifest: Vec<_> = doc.difference(man).collect();
            assert!(
                not_in_table.is_empty() && not_in_manifest.is_empty(),
                "{name} ({}Cargo.toml), column `{what}`: in the manifest, not the table: {not_in_table:?}; \
                 in the table, not the manifest: {not_in_manifest:?}",
                manifest.dir
            );
        }
    }
}
